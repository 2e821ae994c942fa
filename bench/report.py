"""Tables, timing and machine description shared by the benchmark sections."""

from __future__ import annotations

import datetime as _dt
import gc
import os
import platform
import statistics
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib import metadata

import numpy as np

Cell = str | int | float | None


@dataclass
class Table:
    """A Markdown table with a title and optional notes printed under it."""

    title: str
    headers: list[str]
    rows: list[list[Cell]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def add(self, *cells: Cell) -> None:
        if len(cells) != len(self.headers):
            raise ValueError(f"{self.title}: {len(cells)} cells for {len(self.headers)} columns")
        self.rows.append(list(cells))

    def markdown(self) -> str:
        lines = [f"### {self.title}", ""]
        lines.append("| " + " | ".join(self.headers) + " |")
        lines.append("|" + "|".join("---" for _ in self.headers) + "|")
        for row in self.rows:
            lines.append("| " + " | ".join(fmt(c) for c in row) + " |")
        if self.notes:
            lines.append("")
            lines.extend(self.notes)
        return "\n".join(lines) + "\n"


@dataclass
class Section:
    """A titled group of tables with an optional paragraph above them."""

    title: str
    tables: list[Table] = field(default_factory=list)
    text: list[str] = field(default_factory=list)

    def markdown(self) -> str:
        parts = [f"## {self.title}\n"]
        if self.text:
            parts.append("\n".join(self.text) + "\n")
        parts.extend(t.markdown() for t in self.tables)
        return "\n".join(parts)


def fmt(value: Cell) -> str:
    """Compact cell text: 3-4 significant digits, scientific for tiny numbers."""
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        v = float(value)
        if not np.isfinite(v):
            return str(v)
        if v == 0.0:
            return "0"
        a = abs(v)
        if a < 1e-3 or a >= 1e6:
            return f"{v:.2e}"
        if a < 10:
            return f"{v:.3g}" if a < 1 else f"{v:.3f}".rstrip("0").rstrip(".")
        if a < 1000:
            return f"{v:.1f}"
        return f"{v:.0f}"
    return str(value)


def targets_summary(misses: Sequence[Sequence[str]], rows: str, issue: int) -> str:
    """One sentence: how many of the rows (``misses``: per row, the targets it missed)
    meet every target of ``issue``, and which targets were missed how often."""
    counts = {name: sum(name in row for row in misses) for row in misses for name in row}
    refused = counts.pop("refused", 0)
    parts = []
    if counts:
        parts.append("missed " + ", ".join(
            f"{name} ({count})" for name, count in sorted(counts.items())))
    if refused:
        parts.append(f"refused with a message ({refused})")
    return (f"{sum(not row for row in misses)} of {len(misses)} {rows} rows meet every "
            f"target of issue {issue}" + (": " + "; ".join(parts) if parts else "") + ".")


def verdict(met: bool) -> str:
    return "met" if met else "NOT met"


@dataclass
class Timing:
    """Wall-clock samples of one operation, seconds."""

    samples: list[float] = field(default_factory=list)
    estimated: bool = False

    @property
    def best(self) -> float:
        return min(self.samples)

    @property
    def median(self) -> float:
        return statistics.median(self.samples)

    @property
    def ms(self) -> float:
        return 1e3 * self.best

    @property
    def median_ms(self) -> float:
        return 1e3 * self.median


def sample(fn: Callable[[], object], repeats: int, timing: Timing | None = None) -> Timing:
    """Time ``fn`` ``repeats`` times (each call measured alone), appending to ``timing``."""
    timing = timing or Timing()
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        timing.samples.append(time.perf_counter() - start)
    return timing


def timed(fn: Callable[[], object], repeats: int = 7, warmup: int = 1) -> Timing:
    """Best-of and median over ``repeats`` calls after ``warmup`` calls, GC paused."""
    for _ in range(warmup):
        fn()
    gc.collect()
    enabled = gc.isenabled()
    gc.disable()
    try:
        return sample(fn, repeats)
    finally:
        if enabled:
            gc.enable()


def side_by_side(
    fns: Sequence[Callable[[], object]], rounds: int, repeats: Sequence[int]
) -> list[Timing]:
    """Interleave the operations round by round, so slow drifts of the machine hit all alike.

    Operations called more than once a round (the fast ones) get one warm-up call first.
    """
    for fn, count in zip(fns, repeats):
        if count > 1:
            fn()
    timings = [Timing() for _ in fns]
    for _ in range(rounds):
        for fn, timing, count in zip(fns, timings, repeats):
            gc.collect()
            sample(fn, count, timing)
    return timings


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as handle:
            for line in handle:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "not installed"


def git_state(repo: str) -> str:
    """Commit and the tracked files changed in the working tree (others edit concurrently)."""
    try:
        commit = subprocess.run(
            ["git", "-C", repo, "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        changed = subprocess.run(
            ["git", "-C", repo, "status", "--porcelain", "--", "core"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.split("\n")
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    files = sorted(line[3:] for line in changed if line.strip())
    if not files:
        return f"{commit}, core/ clean"
    return f"{commit}; core/ differs from it in: {', '.join(files)}"


def machine(repo: str | None = None) -> list[tuple[str, str]]:
    """What the numbers were measured on (bpy's version from its metadata, not imported)."""
    try:
        load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:
        load = "unknown"
    return [
        ("date", _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")),
        ("CPU", cpu_model()),
        ("cores", f"{os.cpu_count()} logical (affinity: {len(os.sched_getaffinity(0))})"),
        ("load average at start", load),
        ("OS", platform.platform()),
        ("Python", platform.python_version()),
        ("numpy", np.__version__),
        ("bpy", _version("bpy")),
        ("git", git_state(repo) if repo else "unknown"),
    ]
