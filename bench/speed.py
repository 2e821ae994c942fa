"""Speed: re-solve onto an edited path against the plain baseline, fit and bind times, memory.

The clip is synthetic and the same at every size (a 60 m wandering walk with sway, bob
and yaw wobble, sampled with N frames), so times differ only by the frame count. The
path is the paper's: a cubic polynomial fit turned into a 16-point cubic NURBS; the edit
bends it 90 degrees (the control points after the middle one rotated about it).
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import tracemalloc
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench import baseline
from bench.metrics import rotation_angle
from bench.report import Section, Table, Timing, side_by_side, timed, verdict
from core.arc_length import ArcLengthTable
from core.curves import NurbsCurve
from core.fit import fit_path
from core.frames import path_frames
from core.progress import PROGRESS_MODES
from core.rotations import yaw_quat
from core.solve import PathBinding, _path_points, bind, solve
from core.track import RootTrack

REPO = Path(__file__).resolve().parent.parent
CONTROL_POINTS = 16
DEGREE = 3
ORDER = 4
BASELINE_LIMIT_S = 60.0
# Targets from issue 6.
TARGET_RATIO_10K = 100.0
TARGET_RESOLVE_10K_MS = 2.0
TARGET_RESOLVE_100K_MS = 30.0
TARGET_FIT_10K_MS = 10.0


def synthetic_track(count: int, fps: float = 30.0) -> RootTrack:
    """A wandering 60 m walk (N frames), root 0.95 m up, yaw following the path."""
    t = np.linspace(0.0, 1.0, count)
    x = 60.0 * t
    y = 6.0 * np.sin(2 * np.pi * 1.5 * t) + 0.03 * np.sin(2 * np.pi * 80 * t)
    z = 0.95 + 0.02 * np.sin(2 * np.pi * 160 * t)
    heading = np.arctan2(np.gradient(y), np.gradient(x)) + 0.1 * np.sin(2 * np.pi * 80 * t)
    return RootTrack(np.arange(count, dtype=float), np.stack((x, y, z), 1), yaw_quat(heading))


def bend_points(points: np.ndarray, angle: float = np.pi / 2) -> np.ndarray:
    """Control points after the middle one rotated by ``angle`` (left) about it."""
    points = np.array(points, dtype=float)
    pivot = (len(points) - 1) // 2
    c, s = np.cos(angle), np.sin(angle)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    points[pivot + 1 :] = (points[pivot + 1 :] - points[pivot]) @ rotation.T + points[pivot]
    return points


@dataclass
class Case:
    """One size: track, fitted curve, edited control points, core and baseline bindings."""

    count: int
    track: RootTrack
    curve: NurbsCurve
    edited: np.ndarray
    bindings: dict[str, PathBinding]
    baseline_binding: baseline.BaselineBinding
    windowed: PathBinding  # PROJECTED with the add-on's default path frames

    @classmethod
    def make(cls, count: int) -> Case:
        track = synthetic_track(count)
        curve = fit_path(track, DEGREE, CONTROL_POINTS, ORDER, method="POLYNOMIAL").curve
        # tangent frames (heading_window=0): the same math as the baseline
        bindings = {mode: bind(track, curve, mode, heading_window=0.0) for mode in PROGRESS_MODES}
        base = baseline.bind(
            track.positions, track.rotations, track.time_parameter, curve.points, ORDER
        )
        windowed = bind(track, curve, "PROJECTED")
        return cls(count, track, curve, bend_points(curve.points), bindings, base, windowed)

    def core_resolve(self, mode: str = "ARC_LENGTH"):
        """What a control-point move costs: the curve from the new points, then solve."""
        return solve(self.bindings[mode], NurbsCurve(self.edited, order=ORDER))

    def baseline_resolve(self, search: str = "linear"):
        return baseline.solve(self.baseline_binding, self.edited, ORDER, search=search)


def _rounds(count: int, quick: bool) -> tuple[int, int]:
    """(rounds, core calls per round)."""
    if count >= 100_000:
        return 3, 10
    return (3, 10) if quick else (5, 20)


def resolve_table(cases: list[Case], quick: bool) -> tuple[Table, dict[int, dict[str, float]]]:
    table = Table(
        "Re-solve onto the bent path: core vs plain baseline (ARC_LENGTH progress)",
        [
            "frames",
            "core ms (min)",
            "core ms (median)",
            "baseline ms (min)",
            "ratio",
            "baseline+bisect ms",
            "ratio vs bisect",
            "targets",
        ],
    )
    results: dict[int, dict[str, float]] = {}
    per_frame: dict[str, float] = {}
    for case in cases:
        rounds, repeats = _rounds(case.count, quick)
        estimate = {
            search: per_frame[search] * case.count for search in per_frame
        }  # from the previous size, per frame
        run_linear = estimate.get("linear", 0.0) <= BASELINE_LIMIT_S
        run_bisect = estimate.get("bisect", 0.0) <= BASELINE_LIMIT_S
        fns = [case.core_resolve]
        counts = [repeats]
        if run_linear:
            fns.append(lambda c=case: c.baseline_resolve("linear"))
            counts.append(1)
        if run_bisect:
            fns.append(lambda c=case: c.baseline_resolve("bisect"))
            counts.append(1)
        timings = side_by_side(fns, rounds, counts)
        core = timings[0]
        rest = iter(timings[1:])
        linear = next(rest) if run_linear else Timing([estimate["linear"]], estimated=True)
        bisect = next(rest) if run_bisect else Timing([estimate["bisect"]], estimated=True)
        per_frame = {"linear": linear.best / case.count, "bisect": bisect.best / case.count}
        ratio = linear.best / core.best
        targets = []
        if case.count == 10_000:
            targets.append(f"ratio ≥ {TARGET_RATIO_10K:g}×: {verdict(ratio >= TARGET_RATIO_10K)}")
            met = core.ms <= TARGET_RESOLVE_10K_MS
            targets.append(f"≤ {TARGET_RESOLVE_10K_MS:g} ms: {verdict(met)}")
        if case.count == 100_000:
            met = core.ms <= TARGET_RESOLVE_100K_MS
            targets.append(f"≤ {TARGET_RESOLVE_100K_MS:g} ms: {verdict(met)}")
        mark = " (estimated from the smaller size)"
        table.add(
            case.count,
            core.ms,
            core.median_ms,
            f"{linear.ms:.1f}{mark if linear.estimated else ''}",
            f"{ratio:.0f}×",
            f"{bisect.ms:.1f}{mark if bisect.estimated else ''}",
            f"{bisect.best / core.best:.0f}×",
            "; ".join(targets) or "–",
        )
        results[case.count] = {
            "core_ms": core.ms,
            "baseline_ms": linear.ms,
            "ratio": ratio,
            "bisect_ratio": bisect.best / core.best,
        }
    table.notes = [
        "Core: `NurbsCurve(edited points)` + `solve(binding, curve)`; baseline: the same "
        "edit through `bench/baseline.py` (Euler table of 1000 steps, per-frame linear scan, "
        "de Boor in Python floats). Both measured in alternating rounds in this one process; "
        f"best of {_rounds(1000, quick)[0]} rounds (3 at 100k), core {_rounds(1000, quick)[1]} "
        "calls per round (10 at 100k), baseline 1. 'baseline+bisect' replaces only the linear "
        "scan by `bisect`: the rest of the gap is the per-frame Python loop itself.",
        f"Baseline runs are skipped and estimated per frame from the smaller size only if they "
        f"would take over {BASELINE_LIMIT_S:g} s.",
        "The core bindings here use tangent path frames (`heading_window=0`), the baseline's "
        "own math; the add-on's default path frames are timed in the next table.",
    ]
    return table, results


def modes_table(cases: list[Case], quick: bool) -> Table:
    table = Table(
        "Core re-solve by progress mode (curve build + solve, ms, best of repeats)",
        ["frames", *PROGRESS_MODES, "PROJECTED, default path frames", "of which curve build"],
    )
    for case in cases:
        repeats = 7 if case.count >= 100_000 else (15 if quick else 30)
        row = [
            timed(lambda c=case, m=mode: c.core_resolve(m), repeats).ms for mode in PROGRESS_MODES
        ]
        windowed = timed(
            lambda c=case: solve(c.windowed, NurbsCurve(c.edited, order=ORDER)), repeats).ms
        build = timed(lambda c=case: NurbsCurve(c.edited, order=ORDER), repeats).ms
        table.add(case.count, *row, windowed, build)
    table.notes = [
        "Tangent path frames (`heading_window=0`) but in the 'default path frames' column: "
        "the add-on's frames (`core.path_window`: the path's mean point and mean heading "
        "over the window, sampled once per curve, one gather a frame).",
    ]
    return table


def fit_table(cases: list[Case], quick: bool) -> Table:
    table = Table(
        f"Fit and bind times (ms, best of repeats; {CONTROL_POINTS} control points)",
        [
            "frames",
            f"fit POLYNOMIAL deg {DEGREE}",
            "fit BSPLINE",
            *(f"bind {m}" for m in PROGRESS_MODES),
            f"target fit ≤ {TARGET_FIT_10K_MS:g} ms at 10k",
        ],
    )
    for case in cases:
        repeats = 5 if case.count >= 100_000 else (7 if quick else 15)
        track = case.track
        poly = timed(
            lambda t=track: fit_path(t, DEGREE, CONTROL_POINTS, ORDER, method="POLYNOMIAL"),
            repeats,
        )
        spline = timed(
            lambda t=track: fit_path(t, DEGREE, CONTROL_POINTS, ORDER, method="BSPLINE"), repeats
        )
        binds = [
            timed(lambda t=track, c=case.curve, m=mode: bind(t, c, m), repeats).ms
            for mode in PROGRESS_MODES
        ]
        target = "–"
        if case.count == 10_000:
            target = verdict(max(poly.ms, spline.ms) <= TARGET_FIT_10K_MS)
        table.add(case.count, poly.ms, spline.ms, *binds, target)
    return table


_CHILD = r"""
import json, sys
from pathlib import Path
import numpy as np
sys.path.insert(0, sys.argv[1])
from core.curves import NurbsCurve
from core.solve import PathBinding, solve
folder = Path(sys.argv[2])
meta = json.loads((folder / "meta.json").read_text())
arrays = {name: np.load(folder / f"{name}.npy") for name in meta["arrays"]}
binding = PathBinding(
    frames=arrays["frames"], progress=meta["progress"], orientation=meta["orientation"],
    u_time=arrays["u_time"], distance=arrays["distance"],
    residual_translation=arrays["residual_translation"],
    residual_rotation=arrays["residual_rotation"], original_length=meta["original_length"])
points = arrays["edited"]
small = PathBinding(**{k: (v[:64] if isinstance(v, np.ndarray) else v)
                       for k, v in binding.__dict__.items()})
solve(small, NurbsCurve(points, order=4))  # warm up code paths, not memory
def status(key):
    with open("/proc/self/status") as handle:
        for line in handle:
            if line.startswith(key + ":"):
                return int(line.split()[1])
try:  # reset the peak resident set (VmHWM) to the current one
    with open("/proc/self/clear_refs", "w") as handle:
        handle.write("5")
    reset = True
except OSError:
    reset = False
before, rss = status("VmHWM"), status("VmRSS")
solved = solve(binding, NurbsCurve(points, order=4))
after = status("VmHWM")
print(json.dumps({"before": before, "rss": rss, "after": after, "reset": reset}))
"""


def _maxrss_delta(case: Case, mode: str) -> dict[str, int]:
    """ru_maxrss of a fresh process around one solve, binding loaded from .npy files."""
    binding = case.bindings[mode]
    arrays = {
        "frames": binding.frames,
        "u_time": binding.u_time,
        "distance": binding.distance,
        "residual_translation": binding.residual_translation,
        "residual_rotation": binding.residual_rotation,
        "edited": case.edited,
    }
    with tempfile.TemporaryDirectory(prefix="mocap_path_bench_") as folder:
        for name, array in arrays.items():
            np.save(Path(folder) / f"{name}.npy", np.ascontiguousarray(array))
        meta = {
            "arrays": list(arrays),
            "progress": binding.progress,
            "orientation": binding.orientation,
            "original_length": binding.original_length,
        }
        (Path(folder) / "meta.json").write_text(json.dumps(meta))
        out = subprocess.run(
            [sys.executable, "-c", _CHILD, str(REPO), folder],
            check=True,
            capture_output=True,
            text=True,
            timeout=120,
        )
    return json.loads(out.stdout.strip().splitlines()[-1])


def memory_table(case: Case) -> Table:
    table = Table(
        f"Peak memory of one {case.count:,}-frame re-solve (curve build + solve)",
        [
            "progress",
            "tracemalloc peak MiB",
            "bytes / frame",
            "× output size",
            "peak RSS delta MiB (subprocess)",
        ],
    )
    for mode in PROGRESS_MODES:
        case.core_resolve(mode)  # warm up
        tracemalloc.start()
        solved = case.core_resolve(mode)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        output = solved.positions.nbytes + solved.rotations.nbytes + solved.parameters.nbytes
        rss = _maxrss_delta(case, mode)
        delta = (rss["after"] - rss["rss"]) / 1024
        rss_text = f"{delta:.1f}" if rss["reset"] else f"{delta:.1f} (peak not reset: lower bound)"
        table.add(mode, peak / 2**20, peak / case.count, peak / output, rss_text)
    table.notes = [
        "tracemalloc counts numpy's buffers allocated during the call (its result included). "
        "The subprocess loads the binding from .npy files, warms up on 64 frames, resets its "
        "peak resident set to the current one (`/proc/self/clear_refs` = 5), solves once and "
        "reports the peak (`VmHWM`, what `ru_maxrss` reports, but per process image: the "
        "child's `ru_maxrss` inherits the forking parent's peak) minus the resident set "
        f"before. Output = positions + rotations + parameters = {8 * 8} bytes per frame.",
        f"Resident set of this benchmark process so far: "
        f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB (ru_maxrss).",
    ]
    return table


def reproduction_table(cases: list[Case]) -> tuple[Table, bool]:
    """Does the baseline make the same motion as the core, to the baseline's own accuracy?"""
    table = Table(
        "Baseline reproduces the core motion (max difference / path length)",
        ["frames", "progress", "curve", "position", "rotation (rad)", "baseline vs source"],
    )
    ok = True
    for case in cases:
        length = case.bindings["ARC_LENGTH"].original_length
        for mode in ("TIME", "ARC_LENGTH"):
            base_binding = baseline.bind(
                case.track.positions,
                case.track.rotations,
                case.track.time_parameter,
                case.curve.points,
                ORDER,
                progress=mode,
            )
            for name, points in (("unedited", case.curve.points), ("bent 90°", case.edited)):
                core = solve(case.bindings[mode], NurbsCurve(points, order=ORDER))
                positions, rotations = baseline.solve(base_binding, points, ORDER)
                position = float(np.abs(positions - core.positions).max()) / length
                angle = float(rotation_angle(rotations, core.rotations).max())
                source = float(np.abs(positions - case.track.positions).max()) / length
                ok &= position < 1e-4 and angle < 1e-4
                vs_source = source if name == "unedited" else "–"
                table.add(case.count, mode, name, position, angle, vs_source)
    table.notes = [
        "The baseline's arc length is Euler (chord sums, du = 1e-3) with linear "
        "interpolation, so on an edited path it agrees with the core to that accuracy "
        "(~1e-6 of the length); on the unedited path it reproduces the source by "
        "construction. Pass mark: < 1e-4 of the path length and < 1e-4 rad: "
        + ("passed." if ok else "FAILED."),
    ]
    return table, ok


def reference_positions(binding: PathBinding, points: np.ndarray) -> np.ndarray:
    """Root positions on the edited curve with a near-exact arc-length table (65536 pieces)."""
    curve = NurbsCurve(points, order=ORDER)
    spans = len(curve.breakpoints()) - 1
    table = ArcLengthTable.for_curve(curve, subdivisions=max(8, 65536 // spans))
    point, tangent, _ = _path_points(curve, table, binding.distance, binding.heading_window)
    rotation, _ = path_frames(tangent, binding.orientation)
    return point + np.einsum("nij,nj->ni", rotation, binding.residual_translation)


def accuracy_table(case: Case, quick: bool) -> Table:
    """Speed at equal accuracy: the baseline with a finer Euler table."""
    table = Table(
        f"Accuracy and speed at {case.count:,} frames (bent path, ARC_LENGTH)",
        ["implementation", "re-solve ms (min)", "× core", "max position error / path length"],
    )
    binding = case.bindings["ARC_LENGTH"]
    length = binding.original_length
    reference = reference_positions(binding, case.edited)
    steps_list = (1000, 10_000)
    bindings = {
        steps: baseline.bind(
            case.track.positions,
            case.track.rotations,
            case.track.time_parameter,
            case.curve.points,
            ORDER,
            steps=steps,
        )
        for steps in steps_list
    }
    fns = [case.core_resolve] + [
        lambda b=bindings[steps], n=steps: baseline.solve(b, case.edited, ORDER, steps=n)
        for steps in steps_list
    ]
    timings = side_by_side(fns, 1 if quick else 2, [10] + [1] * len(steps_list))
    core_error = np.abs(case.core_resolve().positions - reference).max() / length
    table.add("core (Gauss–Legendre table, Hermite inverse)", timings[0].ms, "1×", core_error)
    for steps, timing in zip(steps_list, timings[1:]):
        positions, _ = baseline.solve(bindings[steps], case.edited, ORDER, steps=steps)
        error = np.abs(positions - reference).max() / length
        ratio = timing.best / timings[0].best
        table.add(f"baseline, {steps} Euler steps, linear scan", timing.ms, f"{ratio:.0f}×", error)
    table.notes = [
        "A separate side-by-side measurement from the table above (so its ratio differs by "
        "the machine's noise). "
        "Reference: the core's formulas with a 65536-piece arc-length table. The baseline's "
        "chord sums converge as du²; its linear scan grows with the table, so matching the "
        "core's accuracy costs it proportionally more.",
    ]
    return table


def run(quick: bool) -> tuple[Section, dict]:
    sizes = (1_000, 10_000) if quick else (1_000, 10_000, 100_000)
    cases = [Case.make(n) for n in sizes]
    section = Section("Speed")
    section.text = [
        f"Synthetic clip (60 m wandering walk) at {', '.join(f'{n:,}' for n in sizes)} frames; "
        f"path: cubic polynomial fit as a {CONTROL_POINTS}-point cubic NURBS; edit: the points "
        "after the middle one rotated 90° left about it.",
    ]
    reproduction, ok = reproduction_table(cases[:2])
    resolve, results = resolve_table(cases, quick)
    section.tables = [
        resolve,
        modes_table(cases, quick),
        fit_table(cases, quick),
        accuracy_table(cases[0] if quick else next(c for c in cases if c.count == 10_000), quick),
        memory_table(cases[-1]),
        reproduction,
    ]
    return section, {"resolve": results, "reproduction_ok": ok}
