"""Mocap Path benchmark (issue 6): speed against the original method, quality on real clips.

Sections: speed, quality on the shared clips (edits), the fit at default settings
(``bench/fit.py``), foot sliding, plug-ins.

    .venv/bin/python bench/run.py          # full: 1k/10k/100k frames, all clips, RESULTS.md
    .venv/bin/python bench/run.py --quick  # CI: 1k/10k frames, 3 clips, stdout only

Markdown goes to stdout; the full run also writes ``bench/RESULTS.md`` (``--output``
chooses another file, also for ``--quick``). The exit status is non-zero only when a
section raises or a correctness check (baseline reproduction, identity) fails, never
because something is slow: targets are reported as met / not met.

Length: Curve (issue 14, ``bench/cycle.py``): loops and a time warp on the shared walks
and runs along an S-curve and the fitted path scaled; ``--quick`` measures two clips.

Timing (issue 15, ``bench/timing.py``): a mark at half the fitted curve and its end on
given frames, Length: Curve and Clip, with Lock Feet; ``--quick``: two clips, Curve.

Plug-in sections: if ``bench/blender_latency.py`` or ``bench/batch_route.py`` exists, its
``run(quick: bool)`` is called. It may return a ``bench.report.Section``, a ``Table``, a
list of Tables, or a list of rows as dicts (column name -> value), rendered as one table;
``None`` or ``[]`` adds nothing.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
import traceback
from pathlib import Path

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent
if str(BENCH) in sys.path:
    sys.path.remove(str(BENCH))
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from bench.report import Section, Table, machine  # noqa: E402

PLUGINS = ("blender_latency", "batch_route")


def _as_section(name: str, value: object) -> Section | None:
    """Whatever a plug-in returned, as a section (see the module docstring)."""
    if value is None:
        return None
    if isinstance(value, Section):
        return value
    section = Section(name.replace("_", " ").capitalize())
    if isinstance(value, Table):
        section.tables.append(value)
    elif isinstance(value, list | tuple):
        if not value:
            return None
        if all(isinstance(v, Table) for v in value):
            section.tables.extend(value)
        elif all(isinstance(v, dict) for v in value):
            headers = list(dict.fromkeys(k for row in value for k in row))
            table = Table(section.title, headers)
            for row in value:
                table.add(*(row.get(h) for h in headers))
            section.tables.append(table)
        else:
            raise TypeError(f"bench/{name}.py run() returned rows of unexpected types")
    else:
        raise TypeError(f"bench/{name}.py run() returned {type(value).__name__}")
    return section


def _plugins(quick: bool, errors: list[str]) -> list[Section]:
    sections = []
    for name in PLUGINS:
        if not (BENCH / f"{name}.py").is_file():
            title = name.replace("_", " ").capitalize()
            note = (
                f"Not measured: `bench/{name}.py` is not in the tree yet (hook in `bench/run.py`)."
            )
            sections.append(Section(title, text=[note]))
            continue
        try:
            module = importlib.import_module(f"bench.{name}")
            section = _as_section(name, module.run(quick))
        except Exception:
            errors.append(f"bench/{name}.py:\n{traceback.format_exc()}")
            section = Section(name.replace("_", " ").capitalize(), text=["**ERROR** (see stderr)."])
        if section is not None:
            sections.append(section)
    return sections


def _optional(module: str, title: str, errors: list[str], run) -> Section | None:
    """The section ``run(bench.<module>)`` makes, or a note when that module cannot be
    imported (a part not in the tree yet) or fails (its traceback kept for stderr)."""
    try:
        bench_module = importlib.import_module(f"bench.{module}")
    except ImportError as exc:
        return Section(title, text=[f"Not measured: {exc}."])
    try:
        return run(bench_module)
    except Exception:
        errors.append(f"bench/{module}.py:\n{traceback.format_exc()}")
        return Section(title, text=["**ERROR** (see stderr)."])


def _feet(quick: bool, quality_state: dict, errors: list[str]) -> Section | None:
    """Foot slide columns, when ``core.contacts`` and ``core.foot_lock`` are usable."""
    return _optional("feet", "Foot sliding", errors, lambda feet: feet.run(quick, quality_state))


CYCLE_TITLE = "Walk any curve to its end (Length: Curve)"


def _cycle(quick: bool, errors: list[str]) -> Section | None:
    """Length: Curve on the shared walks and runs (issue 14): ``bench/cycle.py``."""
    return _optional("cycle", CYCLE_TITLE, errors, lambda cycle: cycle.run(quick))


TIMING_TITLE = "Timing along the path (marks and speed)"


def _timing(quick: bool, errors: list[str]) -> Section | None:
    """Marks met on the shared walks (issue 15): ``bench/timing.py``."""
    return _optional("timing", TIMING_TITLE, errors, lambda timing: timing.run(quick))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes and 3 clips (CI)")
    parser.add_argument("--output", type=Path, help="Markdown file to write")
    args = parser.parse_args(argv)
    output = args.output or (None if args.quick else BENCH / "RESULTS.md")
    started = time.perf_counter()
    errors: list[str] = []
    failed_checks: list[str] = []
    sections: list[Section] = []

    from bench import allocator, quality, speed
    from bench import fit as fit_bench

    steady = allocator.steady_malloc()

    info = Section("Machine")
    info.text = [f"- **{key}**: {value}" for key, value in machine(str(REPO))]
    info.text.append(f"- **mode**: {'--quick' if args.quick else 'full'}")
    info.text += [
        "",
        "Times are wall clock, best of repeats (medians where shown); speed ratios come from "
        "runs interleaved round by round in this one process, so machine load hits both "
        "sides alike. Targets are reported as met / NOT met and never fail the run. Lengths "
        "in the quality section are metres, Z up; tolerances are fractions of the clip's leg "
        "length (hip height). Definitions: `bench/quality.py`, `bench/metrics.py`; the "
        "baseline: `bench/baseline.py`.",
        "",
        "C heap: " + ("glibc's mmap and trim thresholds fixed for the run (`bench/allocator.py`"
                      " says why)." if steady else "the allocator's defaults."),
    ]
    sections.append(info)
    print(info.markdown(), flush=True)

    timings: list[tuple[str, float]] = []

    def attempt(label: str, fn):
        start = time.perf_counter()
        try:
            return fn()
        except Exception:
            errors.append(f"{label}:\n{traceback.format_exc()}")
            section = Section(label, text=["**ERROR** (see stderr)."])
            sections.append(section)
            print(section.markdown(), flush=True)
            return None
        finally:
            timings.append((label, time.perf_counter() - start))

    speed_out = attempt("Speed", lambda: speed.run(args.quick))
    if speed_out:
        section, state = speed_out
        if not state["reproduction_ok"]:
            failed_checks.append("the baseline does not reproduce the core motion")
        sections.append(section)
        print(section.markdown(), flush=True)

    quality_out = attempt("Quality on the shared clips", lambda: quality.run(args.quick))
    quality_state: dict = {}
    if quality_out:
        section, quality_state = quality_out
        if not quality_state["ok"]:
            failed_checks.append("identity error above float precision on a clip")
        sections.append(section)
        print(section.markdown(), flush=True)

    fit_out = attempt("Fit at default settings", lambda: fit_bench.run(args.quick))
    if fit_out:
        sections.append(fit_out[0])
        print(fit_out[0].markdown(), flush=True)

    feet_section = attempt("Foot sliding", lambda: _feet(args.quick, quality_state, errors))
    if feet_section is not None:
        sections.append(feet_section)
        print(feet_section.markdown(), flush=True)

    cycle_section = attempt("Length: Curve", lambda: _cycle(args.quick, errors))
    if cycle_section is not None:
        sections.append(cycle_section)
        print(cycle_section.markdown(), flush=True)

    from bench import robustness

    robust = attempt("Edit robustness", lambda: robustness.run(args.quick, quality_state))
    if robust is not None:
        sections.append(robust)
        print(robust.markdown(), flush=True)

    timing_section = attempt("Timing", lambda: _timing(args.quick, errors))
    if timing_section is not None:
        sections.append(timing_section)
        print(timing_section.markdown(), flush=True)

    for section in attempt("Plug-ins", lambda: _plugins(args.quick, errors)) or []:
        sections.append(section)
        print(section.markdown(), flush=True)

    if quality_state.get("defaults"):
        section = Section("Defaults (computed from the numbers above)")
        section.text = list(quality_state["defaults"])
        section.tables.append(quality_state["defaults_table"])
        sections.append(section)
        print(section.markdown(), flush=True)

    elapsed = time.perf_counter() - started
    status = Section("Run")
    status.text = [f"- wall time: {elapsed:.1f} s"]
    status.text += [f"  - {label}: {seconds:.1f} s" for label, seconds in timings]
    status.text += [f"- **CHECK FAILED**: {message}" for message in failed_checks]
    status.text += [f"- **ERROR** in {e.splitlines()[0]}" for e in errors]
    sections.append(status)
    print(status.markdown(), flush=True)
    for error in errors:
        print(error, file=sys.stderr)

    if output is not None:
        header = [
            "# Mocap Path benchmark results\n",
            f"Written by `bench/run.py{' --quick' if args.quick else ''}` "
            "(`make bench`). Ratios are measured side by side in this one run; times are the "
            "best of repeats unless marked median.\n",
        ]
        output.write_text("\n".join(header + [s.markdown() for s in sections]), encoding="utf-8")
        print(f"wrote {output}", file=sys.stderr)
    if errors:
        return 1
    return 2 if failed_checks else 0


if __name__ == "__main__":
    sys.exit(main())
