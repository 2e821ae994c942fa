"""Batch BVH to BVH on a long take: the core route against Blender's own BVH importer.

A shared clip (``cmu_94_01_indian_dance_long``, 3,602 frames; the generated walk when the
shared clips are absent) is tiled, its root's floor travel chained tile to tile, into a
100,000-frame take (10,000 with ``--quick``) in a temporary folder. Each command runs as
a user runs it, in its own process, timed from start to exit (Python start-up included);
peak memory is the child's own peak resident set (``VmHWM``, written by
``bench.peak_child`` at its exit: ``wait4``'s ``ru_maxrss`` carries the bench process's own
peak into every child, see there). Side by side in one run:

* ``bpy.ops.import_anim.bvh`` of the take alone (the operator call, timed inside a bpy
  process, with the options ``blender.bvh_import`` uses), once;
* ``batch.py fit TAKE.bvh --out PATH.json`` and ``batch.py apply TAKE.bvh --path BENT.json
  --out OUT.bvh --feet lock``, on the core route (``--via auto`` picks it), best of the
  rounds;
* the same ``fit`` through Blender (``--via blender``), once, for the before-and-after
  (not with ``--quick``).

Targets (issue 16): ``fit`` at most 0.1x and ``apply --feet lock`` at most 0.2x the
import; peak memory at most 1.2 GB and 1.5 GB.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.peak_child import PEAK_FILE
from bench.report import Section, Table, verdict

REPO = Path(__file__).resolve().parent.parent
BATCH = REPO / "batch.py"
SHARED = Path(os.environ.get("MOCAP_PATH_SHARED_MOCAP", REPO.parent / "shared" / "mocap"))
LONG_CLIP = "cmu_94_01_indian_dance_long.bvh"
FULL_FRAMES, QUICK_FRAMES = 100_000, 10_000
FIT_RATIO, APPLY_RATIO = 0.1, 0.2  # of Blender's import
FIT_MEMORY, APPLY_MEMORY = 1.2e9, 1.5e9  # bytes

IMPORT_SCRIPT = """
import sys, time
import bpy
from core import bvh
from core.units import guess_scale
clip = bvh.parse_bvh(sys.argv[1])
scale, _unit = guess_scale(clip.skeleton)
del clip
started = time.perf_counter()
bpy.ops.import_anim.bvh(filepath=sys.argv[1], global_scale=scale, frame_start=1,
                        use_fps_scale=False, update_scene_fps=False,
                        update_scene_duration=False, rotate_mode="NATIVE")
print("seconds", time.perf_counter() - started)
"""


def tiled_take(source: Path, frames: int, target: Path) -> str:
    """Write ``frames`` frames of ``source`` repeated, each tile's root moved on by the
    previous tiles' floor travel (BVH X and Z). Returns what was tiled."""
    from core import bvh

    clip = bvh.parse_bvh(source)
    root = bvh.motion_joint(clip)
    columns = dict((axis, column) for axis, column in clip.skeleton.position_columns(root))
    motion = clip.motion
    travel = np.zeros(motion.shape[1])
    for axis in (0, 2):
        if axis in columns:
            travel[columns[axis]] = motion[-1, columns[axis]] - motion[0, columns[axis]]
    tiles = -(-frames // len(motion))
    steps = np.arange(tiles)[:, None, None] * travel
    table = (motion[None] + steps).reshape(-1, motion.shape[1])[:frames]
    bvh.write_bvh(target, bvh.with_motion(clip, table))
    return f"{source.name} ({len(motion)} frames) x {frames / len(motion):.1f}"


def run_child(command: list[str], cwd: Path) -> tuple[float, float, str]:
    """Wall seconds and peak resident memory (bytes) of one Python child, its stdout.

    ``command`` is ``[python, SCRIPT | -c CODE, ARGS...]``; it runs under
    ``bench.peak_child``, which writes the child's own peak."""
    with tempfile.TemporaryDirectory(prefix="mocap_bench_peak_") as scratch:
        peak_file = Path(scratch) / "peak"
        environment = {**os.environ, "PYTHONPATH": str(REPO), PEAK_FILE: str(peak_file)}
        wrapped = [command[0], "-m", "bench.peak_child", *command[1:]]
        with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
            started = time.perf_counter()
            process = subprocess.Popen(wrapped, cwd=cwd, stdout=out, stderr=err,
                                       env=environment)
            process.wait()
            elapsed = time.perf_counter() - started
            out.seek(0)
            err.seek(0)
            stdout = out.read().decode(errors="replace")
            stderr = err.read().decode(errors="replace")
        if process.returncode != 0:
            raise RuntimeError(f"{' '.join(map(str, command))} exited {process.returncode}:\n"
                               f"{stderr[-2000:]}")
        if not peak_file.is_file():
            raise RuntimeError(f"{' '.join(map(str, command))} did not report its peak memory")
        return elapsed, float(peak_file.read_text()), stdout


def _bent_path(folder: Path) -> Path:
    """The take's fitted path, its points after the middle one turned 90 degrees left."""
    sys.path.insert(0, str(REPO))
    from bench.speed import bend_points
    from core import path_json
    from core.curves import NurbsCurve

    curve, fit = path_json.read_path_file(folder / "path.json")
    bent = NurbsCurve(bend_points(curve.points), order=curve.order, weights=curve.weights)
    target = folder / "bent.json"
    path_json.write_json_atomic(target, path_json.make_document(bent, fit))
    return target


def run(quick: bool) -> Section:
    section = Section("Batch BVH to BVH on a long take (core route against Blender's import)")
    frames = QUICK_FRAMES if quick else FULL_FRAMES
    rounds = 2
    python = sys.executable
    with tempfile.TemporaryDirectory(prefix="mocap_bench_take_") as name:
        folder = Path(name)
        take = folder / "take.bvh"
        source = SHARED / LONG_CLIP
        if not source.is_file():
            from core import bvh, sample_clip

            source = folder / "walk.bvh"
            bvh.write_bvh(source, sample_clip.make_walk_clip())
        tiled = tiled_take(source, frames, take)
        size = take.stat().st_size
        fit = [python, str(BATCH), "fit", "take.bvh", "--out", "path.json", "--jobs", "1"]
        apply = [python, str(BATCH), "apply", "take.bvh", "--path", "bent.json", "--out",
                 "out.bvh", "--feet", "lock", "--jobs", "1"]
        results: dict[str, list[tuple[float, float]]] = {"import": [], "fit": [], "apply": []}
        seconds, memory, stdout = run_child([python, "-c", IMPORT_SCRIPT, "take.bvh"], folder)
        results["import"].append((float(stdout.split("seconds")[-1]), memory))
        for _ in range(rounds):
            results["fit"].append(run_child(fit, folder)[:2])
            if not (folder / "bent.json").exists():
                _bent_path(folder)
            results["apply"].append(run_child(apply, folder)[:2])
        blender_fit = None if quick else run_child(
            [python, str(BATCH), "fit", "take.bvh", "--out", "path_blender.json", "--via",
             "blender", "--jobs", "1"], folder)[:2]
    best = {key: (min(t for t, _m in values), max(m for _t, m in values))
            for key, values in results.items()}
    base = best["import"][0]
    table = Table(
        f"{frames:,} frames ({tiled}; {size / 1e6:.0f} MB of BVH), seconds and peak memory",
        ["run", "seconds", "x Blender's import", "target", "peak memory GB", "memory target",
         "met"])
    table.add("Blender: bpy.ops.import_anim.bvh alone", base, 1.0, None,
              best["import"][1] / 1e9, None, None)
    for key, label, ratio, limit in (
            ("fit", "batch.py fit (core route)", FIT_RATIO, FIT_MEMORY),
            ("apply", "batch.py apply --feet lock (core route)", APPLY_RATIO, APPLY_MEMORY)):
        seconds, memory = best[key]
        met = seconds <= ratio * base and memory <= limit
        table.add(label, seconds, seconds / base, f"<= {ratio}x", memory / 1e9,
                  f"<= {limit / 1e9:.1f}", verdict(met) if frames == FULL_FRAMES else
                  "(targets: 100k frames)")
    if blender_fit is not None:  # (left out of --quick: it takes longer than the import)
        table.add("batch.py fit --via blender (the route before), once", blender_fit[0],
                  blender_fit[0] / base, None, blender_fit[1] / 1e9, None, None)
    table.notes = [
        f"Core-route times are the best of {rounds} rounds, each a whole process run "
        "(Python start-up, reading, fitting or solving and locking, writing); the import "
        "is the operator call alone, once, in a bpy process (its start-up and the add-on "
        "not counted). Peak memory: the process's own largest resident set (VmHWM). "
        "Ratios come from this one run, so the machine's load hits every row alike.",
    ]
    section.tables.append(table)
    section.text = [
        "`fit` and `apply` of a .bvh clip written as .json or .bvh run on the core alone "
        "(`core.bvh` reads and writes the motion table in bulk, `core.take_*` fit, solve and "
        "lock the feet); `tests/blender/test_batch_core.py` holds both routes to the same "
        "result.",
    ]
    return section
