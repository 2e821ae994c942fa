"""Latency inside Blender (the bpy module), measured side by side in one process.

* Drag against take length: the 3,602-frame dance (or the sample walk without the shared
  clips) and the same clip tiled to 10,000, 36,020 and 100,000 frames. A drag step is one
  control-point move -> ``view_layer.update()`` (the handler runs, then Blender
  evaluates what it wrote); median of the steps, the scene on the base clip's middle
  frame (in a tiled clip, that frame of its middle copy: the same motion on screen at
  every length). As in the UI (``solver.LIVE_DRAGS = True``): a drag shows the frame on screen,
  and once it stops the settle timer writes the whole clip (``handlers.complete_pending``
  then ``view_layer.update()``, timed on its own: the completion). With and without
  Lock Feet; for reference, the whole re-solve on every step (what headless re-solves
  do). Target (issue 17): a drag on 36,020 frames at most 1.5x one on the 3,602 it is
  tiled from.
* The whole-clip write (headless re-solves, and the completion), like for like:
  - the handler (re-solve + write) against Blender's bulk write of the same keys as the
    issue spells it: ``keyframe_points.add`` + ``foreach_set('co')`` + ``update()`` into
    emptied F-curves (of a scratch action, same counts and values);
  - the handler against the strictest floor: a rewrite in place of the existing keys
    (``foreach_set('co')`` + ``update()`` on the same F-curves, no ``add``);
  - the whole step, Blender's re-evaluation included, against that rewrite followed
    by ``view_layer.update()`` (what any key write costs before it is seen).
* Playback: ``scene.frame_set`` on a bound armature just after a drag and its completion,
  against the same armature unbound.
* Batch: ``apply`` of one clip against Blender's BVH import + BVH export of it alone.
* Length: Curve (issue 14): a walk (``CURVE_CLIP``, or the sample walk without the shared
  clips) bound with Length: Curve, its path at the clip's own length and scaled 3x about
  its start (loops added), dragged as the take-length rows are (the middle control point
  1 cm and back: the frame count stays) and pulled (the end point 1 cm further each
  step: a new length every step, a new frame count every few), the scene on the output's
  middle frame; beside it the same take with Length: Clip, the completion, and the drag
  with Lock Feet on (the walk's contacts). Target:
  the drag targets met at the clip's own length, 10 ms (issue 14: a curve 3x the
  clip's path stays within them).

Run alone: ``python -m bench.blender_latency [--quick] [--frames 3602,36020]``, or the
Length: Curve table alone: ``python -m bench.blender_latency --only curve``.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SHARED = REPO.parent / "shared" / "mocap"
LONG_CLIP = "cmu_94_01_indian_dance_long.bvh"
CURVE_CLIP = "cmu_02_01_walk_straight.bvh"  # a walk that loops: Length: Curve
CURVE_SCALES = (1.0, 3.0)  # the path at the clip's own length, and 3x
DRAG_TARGET_MS = 10.0  # issues 3 and 5 at the clip's own length (3.6k frames)


def _median_ms(function, repeats: int) -> float:
    samples = []
    for index in range(repeats):
        started = time.perf_counter()
        function(index)
        samples.append(time.perf_counter() - started)
    return 1e3 * statistics.median(samples)


def _setup():
    from bench import allocator

    allocator.steady_malloc()  # again when run alone; see bench/allocator.py
    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="mocap_bench_"))
    sys.path.insert(0, str(REPO))
    import batch

    batch.load_addon()


TILED = (10_000, 36_020, 100_000)  # lengths the clip is tiled to (full mode)
SLOW_REPEATS = 9  # whole-clip steps (completion, whole re-solve): they cost 0.1-1 s at 100k


def _clips(quick: bool, folder: Path, lengths=None) -> tuple[list[tuple[str, Path]], int]:
    """The base clip and (full mode) the same tiled to ``lengths`` frames (``TILED``), and
    the base clip's length."""
    from core import bvh, sample_clip

    long_clip = SHARED / LONG_CLIP
    if long_clip.is_file():
        base = (f"{LONG_CLIP} (3,602 frames)", long_clip)
        source = bvh.parse_bvh(long_clip)
    else:
        source = sample_clip.make_walk_clip()
        path = folder / "sample.bvh"
        bvh.write_bvh(path, source)
        base = (f"sample walk ({source.num_frames} frames)", path)
    if lengths is None:
        lengths = (source.num_frames,) + (() if quick else TILED)
    clips = [base] if source.num_frames in lengths else []
    import numpy as np

    for count in lengths:
        if count == source.num_frames:
            continue
        repeats = -(-count // source.num_frames)
        motion = np.tile(source.motion, (repeats, 1))[:count]
        path = folder / f"tiled_{count}.bvh"
        bvh.write_bvh(path, bvh.with_motion(source, motion))
        clips.append((f"the same clip tiled to {count:,} frames", path))
    return clips, source.num_frames


@dataclass
class _Take:
    """One clip imported and bound, its path's middle control point the one dragged."""

    name: str
    frames: int
    ob: object
    points: object
    index: int

    def drag(self, step: int) -> None:
        """A drag step: the control point moved 1 cm and back, then the view layer."""
        import bpy

        co = list(self.points[self.index].co)
        co[0] += 0.01 if step % 2 else -0.01
        self.points[self.index].co = co
        bpy.context.view_layer.update()


def _bind(name: str, path: Path) -> _Take:
    import bpy

    from mocap_path.blender import bind, bvh_import

    ob, clip, _ = bvh_import.import_clip(str(path), 0.0, bpy.context.scene)
    bind.fit(ob, bpy.context.scene)
    points = ob.mocap_path.curve.data.splines[0].points
    return _Take(name, clip.num_frames, ob, points, len(points) // 2)


def _interleaved(takes: list[_Take], step, count: int) -> list[list[float]]:
    """``step(take, round)`` timed for every take, round by round (machine load hits
    every length alike): seconds, per take."""
    seconds = [[] for _ in takes]
    for round_ in range(count):
        for take, samples in zip(takes, seconds, strict=True):
            samples.append(step(take, round_))
    return seconds


def _drag_rows(clips: list[tuple[str, Path]], repeats: int, base_frames: int):
    """The drag measures of every clip, bound side by side in one scene and dragged in
    turn on one frame on screen (the base clip's middle: the same motion, contacts and
    lock window at every length, only the length differs); then each clip's whole-write
    comparisons and playback."""
    import bpy

    from bench import allocator
    from mocap_path.blender import handlers, solver

    scene = bpy.context.scene
    takes = [_bind(name, path) for name, path in clips]
    scene.frame_start = 1
    scene.frame_set(1 + base_frames // 2)  # the frame on screen while dragging
    slow = min(repeats, SLOW_REPEATS)
    handler_seconds: list[float] = []
    resolve_changed = handlers.resolve_changed

    def timed_resolve(depsgraph):
        started = time.perf_counter()
        try:
            return resolve_changed(depsgraph)
        finally:
            handler_seconds.append(time.perf_counter() - started)

    def drag(take: _Take, round_: int) -> tuple[float, float, int]:
        """A drag step: seconds, the handler's seconds, page faults."""
        handler_seconds.clear()
        faults = allocator.minor_faults()
        started = time.perf_counter()
        take.drag(round_)
        elapsed = time.perf_counter() - started
        return elapsed, sum(handler_seconds), allocator.minor_faults() - faults

    def completion(take: _Take, round_: int) -> tuple[float, float, int]:
        """A drag step, then (timed) what the settle timer runs and Blender's
        evaluation of the whole write."""
        take.drag(round_)
        started = time.perf_counter()
        handlers.complete_pending()
        bpy.context.view_layer.update()
        return time.perf_counter() - started, 0.0, 0

    def medians(samples: list[list[tuple]]) -> list[tuple[float, float, float]]:
        return [tuple(1e3 * statistics.median(column) if axis < 2 else statistics.mean(column)
                      for axis, column in enumerate(zip(*per_take)))
                for per_take in samples]

    measured: dict[str, list] = {}
    handlers.resolve_changed = timed_resolve  # the handler looks it up on each call
    try:
        for locked in (False, True):
            for take in takes:
                take.ob.mocap_path.lock_feet = locked and bool(take.ob.mocap_path.contacts)
            solver.LIVE_DRAGS = True  # as in the UI: the frame on screen, the rest later
            for take in takes:
                take.drag(0)
            measured[f"live {locked}"] = medians(_interleaved(takes, drag, repeats))
            measured[f"completion {locked}"] = medians(_interleaved(takes, completion, slow))
            handlers.complete_pending()
            solver.LIVE_DRAGS = False  # headless: the whole clip every step
            measured[f"whole {locked}"] = medians(
                _interleaved(takes, drag, slow if locked else repeats))
    finally:
        solver.LIVE_DRAGS = None
        handlers.resolve_changed = resolve_changed
    rows, comparisons = [], []
    for number, take in enumerate(takes):
        settings = take.ob.mocap_path
        settings.lock_feet = False
        comparisons.append(_whole_write_row(take.name, take.frames, settings,
                                            measured["whole False"][number], repeats))
        rows.append(_drag_row(take, {key: values[number] for key, values in measured.items()},
                              bool(settings.contacts)))
    for number, (take, row) in enumerate(zip(takes, rows, strict=True)):
        others = [(other.ob, list(other.ob.users_collection)) for other in takes[number + 1:]]
        for ob, collections in others:  # out of the scene: only this take plays
            for collection in collections:
                collection.objects.unlink(ob)
        row["frame_set bound / unbound"] = _playback_ratio(take)
        for ob, collections in others:
            for collection in collections:
                collection.objects.link(ob)
        bpy.data.objects.remove(take.ob)
    return rows, comparisons


def _drag_row(take: _Take, measured: dict, has_feet: bool) -> dict:
    def ms(key: str, axis: int = 0, digits: int = 2):
        return round(measured[key][axis], digits) if has_feet or "False" in key else "-"

    unlocked, feet = measured["live False"], measured["live True"]
    return {
        "clip": take.name,
        "frames": take.frames,
        "drag (ms)": ms("live False"),
        "handler (ms)": ms("live False", 1),
        "completion after the drag (ms)": ms("completion False", 0, 1),
        "drag, feet locked (ms)": ms("live True"),
        "handler, feet locked (ms)": ms("live True", 1),
        "completion, feet locked (ms)": ms("completion True", 0, 1),
        "whole re-solve each step (ms)": ms("whole False", 0, 1),
        "whole, feet locked, each step (ms)": ms("whole True", 0, 1),
        "page faults a drag (unlocked / feet)":
            f"{unlocked[2]:.0f} / {f'{feet[2]:.0f}' if has_feet else '-'}",
    }


def _playback_ratio(take: _Take) -> float:
    """``frame_set`` on the armature just after a drag and its completion (the timer
    then drops the frame watch), against the same armature unbound."""
    import bpy

    from mocap_path.blender import handlers, lifecycle, solver

    scene = bpy.context.scene
    solver.LIVE_DRAGS = True
    try:
        take.drag(1)
        handlers.complete_pending()
        handlers._unwatch_frames()
    finally:
        solver.LIVE_DRAGS = None
    frames = list(range(scene.frame_start, min(take.frames, scene.frame_start + 200)))

    def playback(_step: int) -> None:
        for frame in frames:
            scene.frame_set(frame)

    bound_ms = _median_ms(playback, 3)
    lifecycle.remove(take.ob)
    return round(bound_ms / _median_ms(playback, 3), 3)


def _whole_write_row(name: str, frames: int, settings, whole: tuple, repeats: int) -> dict:
    """The whole re-solve's write against Blender's own writes of the same keys."""
    import bpy
    import numpy as np

    from mocap_path.blender import io

    step_ms, handler_ms = whole[0], whole[1]
    bag = io.channelbag(
        settings.output_action, settings.output_action.slots.get(settings.source_slot)
    )
    curves = [
        fc
        for fc in bag.fcurves
        if f'["{settings.bone}"]' in fc.data_path and not fc.data_path.endswith("scale")
    ]
    keys = [np.empty(2 * len(fc.keyframe_points), np.float32) for fc in curves]
    for fcurve, co in zip(curves, keys, strict=True):
        fcurve.keyframe_points.foreach_get("co", co)

    def floor(step: int) -> None:
        for fcurve, co in zip(curves, keys, strict=True):
            co[1::2] += 1e-6 if step % 2 else -1e-6
            fcurve.keyframe_points.foreach_set("co", co)
            fcurve.update()

    floor_ms = _median_ms(floor, repeats)

    def floor_seen(step: int) -> None:
        floor(step)
        bpy.context.view_layer.update()

    floor_seen_ms = _median_ms(floor_seen, repeats)
    recipe_ms = _recipe_write_ms(curves, keys, repeats)
    return {
        "clip": name,
        "frames": frames,
        "whole step, end to end (ms)": round(step_ms, 2),
        "handler: re-solve + write (ms)": round(handler_ms, 2),
        "bulk write: add + set + update (ms)": round(recipe_ms, 2),
        "handler / bulk write": round(handler_ms / recipe_ms, 2),
        "rewrite in place: set + update (ms)": round(floor_ms, 2),
        "handler / rewrite": round(handler_ms / floor_ms, 2),
        "rewrite + view-layer update (ms)": round(floor_seen_ms, 2),
        "step / (rewrite + update)": round(step_ms / floor_seen_ms, 2),
    }


def _ms(value, digits: int = 2):
    return "-" if value is None or value is False else round(value, digits)


def _targets(rows: list[dict]) -> None:
    """The issues' targets, in a column: issue 17, a drag on 36,020 frames at most 1.5x
    one on the 3,602 it is tiled from (with and without Lock Feet: the ratio to the base
    row goes in its own columns); issues 3 and 5, at most 10 ms at 3.6k frames and 25 ms
    at 10k, with Lock Feet too."""
    from bench.report import verdict

    base = rows[0]
    for row in rows:
        texts = []
        for column, label in (("drag (ms)", ""), ("drag, feet locked (ms)", "feet locked ")):
            value = row[column]
            if value == "-":
                row[f"{column.split(' (')[0]} / first row"] = "-"
                continue
            ratio = value / base[column] if base[column] != "-" else None
            row[f"{column.split(' (')[0]} / first row"] = "-" if ratio is None else round(ratio, 2)
            if row["frames"] <= 10_000:
                limit = 10.0 if row["frames"] <= 4000 else 25.0
                texts.append(f"{label}≤ {limit:g} ms: {verdict(value <= limit)}")
            elif row["frames"] == 10 * base["frames"] and ratio is not None:
                texts.append(f"{label}≤ 1.5× first row: {verdict(ratio <= 1.5)}")
        row["targets"] = "; ".join(texts) or "-"


def _recipe_write_ms(curves, keys, repeats: int) -> float:
    """The issue's bulk write of the same keys (``keyframe_points.add`` /
    ``foreach_set('co')`` / ``update()``) into emptied F-curves of a scratch action."""
    import bpy
    import numpy as np

    from mocap_path.blender import io

    action = bpy.data.actions.new("mocap_bench_scratch")
    try:
        slot = action.slots.new("OBJECT", "scratch")
        bag = io.channelbag(action, slot, ensure=True)
        scratch = [bag.fcurves.new(fc.data_path, index=fc.array_index) for fc in curves]
        linear = [np.ones(len(co) // 2, np.int32) for co in keys]

        def write(step: int) -> None:
            for fcurve, co, interpolation in zip(scratch, keys, linear, strict=True):
                co[1::2] += 1e-6 if step % 2 else -1e-6
                points = fcurve.keyframe_points
                points.clear()
                points.add(len(co) // 2)
                points.foreach_set("co", co)
                points.foreach_set("interpolation", interpolation)
                fcurve.update()

        return _median_ms(write, repeats)
    finally:
        bpy.data.actions.remove(action)


def _batch_row(name: str, path: Path, folder: Path) -> dict:
    import bpy

    import batch
    from core import path_json

    path_file = folder / "path.json"
    fit_args = batch.build_parser().parse_args(["fit", str(path), "--out", str(path_file)])
    batch.fit_clip(path, path_file, fit_args)
    curve, fit = path_json.read_path_file(path_file)
    path_json.write_json_atomic(
        path_file, path_json.make_document(batch.bend_curve(curve, 90), fit)
    )
    out = folder / "out.bvh"
    apply_args = batch.build_parser().parse_args(
        ["apply", str(path), "--path", str(path_file), "--out", str(out)]
    )
    started = time.perf_counter()
    batch.apply_clip(path, path_file, out, apply_args)
    apply_s = time.perf_counter() - started
    batch._fresh_scene()
    started = time.perf_counter()
    bpy.ops.import_anim.bvh(filepath=str(path))
    bpy.ops.export_anim.bvh(filepath=str(folder / "blender.bvh"))
    plain_s = time.perf_counter() - started
    return {
        "clip": name,
        "batch apply (s)": round(apply_s, 3),
        "Blender import + export alone (s)": round(plain_s, 3),
        "ratio": round(apply_s / plain_s, 2),
    }


def _scale_path(points, base: list[tuple], factor: float) -> None:
    """The path's control points ``base`` scaled ``factor`` about the first, on the
    ground."""
    x0, y0 = base[0][0], base[0][1]
    for point, (x, y, z, w) in zip(points, base, strict=True):
        point.co = (x0 + factor * (x - x0), y0 + factor * (y - y0), z, w)


def _curve_rows(folder: Path, repeats: int) -> list[dict]:
    """The Length: Curve drag rows (module docstring)."""
    import bpy

    from core import bvh, sample_clip
    from mocap_path.blender import handlers, solver

    path = SHARED / CURVE_CLIP
    name = CURVE_CLIP
    if not path.is_file():
        path, name = folder / "walk.bvh", "sample walk"
        bvh.write_bvh(path, sample_clip.make_walk_clip())
    take = _bind(name, path)
    settings = take.ob.mocap_path
    scene = bpy.context.scene
    base = [tuple(point.co) for point in take.points]
    end = take.points[len(take.points) - 1]

    def step(_take, round_: int) -> float:
        started = time.perf_counter()
        take.drag(round_)
        return time.perf_counter() - started

    def pull(_take, round_: int) -> float:
        x, y, z, w = end.co
        end.co = (x + 0.01, y, z, w)
        started = time.perf_counter()
        bpy.context.view_layer.update()
        return time.perf_counter() - started

    def completion(_take, round_: int) -> float:
        take.drag(round_)
        started = time.perf_counter()
        handlers.complete_pending()
        bpy.context.view_layer.update()
        return time.perf_counter() - started

    def median_ms(function, count: int) -> float:
        return round(1e3 * statistics.median(_interleaved([take], function, count)[0]), 2)

    rows = []
    try:
        for factor in CURVE_SCALES:
            measured = {}
            for length in ("CLIP", "CURVE"):
                solver.LIVE_DRAGS = None
                settings.length = length
                _scale_path(take.points, base, factor)
                bpy.context.view_layer.update()
                solver.resolve(take.ob)
                entry = solver.cached_binding(take.ob)
                frames = (len(entry.timed.cached.frames) if length == "CURVE"
                          else len(entry.frames))
                scene.frame_set(int(scene.frame_start + frames // 2))
                solver.LIVE_DRAGS = True
                take.drag(0)  # the first step after a settings change
                measured[length] = (frames, median_ms(step, repeats))
                if length == "CURVE":
                    measured["pull"] = median_ms(pull, repeats)
                    measured["completion"] = median_ms(completion, min(repeats, SLOW_REPEATS))
                    handlers.complete_pending()
                    solver.LIVE_DRAGS = None
                    settings.lock_feet = bool(settings.contacts)
                    solver.resolve(take.ob)
                    solver.LIVE_DRAGS = True
                    take.drag(0)
                    measured["locked"] = (median_ms(step, repeats) if settings.lock_feet
                                          else "-")
                    handlers.complete_pending()
                    solver.LIVE_DRAGS = None
                    settings.lock_feet = False
                handlers.complete_pending()
            curve_frames, curve_ms = measured["CURVE"]
            rows.append({
                "clip": name,
                "path × the clip's": factor,
                "frames (Clip / Curve)": f"{measured['CLIP'][0]} / {curve_frames}",
                "drag, Length: Clip (ms)": measured["CLIP"][1],
                "drag, Length: Curve (ms)": curve_ms,
                "pulled, Length: Curve (ms)": measured["pull"],
                "Curve / Clip": round(curve_ms / max(measured["CLIP"][1], 1e-9), 2),
                "completion, Length: Curve (ms)": round(measured["completion"], 1),
                "drag, Length: Curve, feet locked (ms)": measured["locked"],
                "target": f"≤ {DRAG_TARGET_MS:g} ms: "
                          f"{_verdict(max(curve_ms, measured['pull']) <= DRAG_TARGET_MS)}"
                          + ("" if measured["locked"] == "-" else
                             f"; feet locked: {_verdict(measured['locked'] <= DRAG_TARGET_MS)}"),
            })
    finally:
        solver.LIVE_DRAGS = None
        bpy.data.objects.remove(take.ob)
    return rows


def _verdict(met: bool) -> str:
    from bench.report import verdict

    return verdict(met)


CURVE_TITLE = "Drag on a Length: Curve binding (median, as in the UI)"


def run(quick: bool = False, lengths=None, only: str | None = None):
    """The drag table, the whole-write table, the batch table and the Length: Curve
    table (``only="curve"``: that one alone)."""
    _setup()
    repeats = 7 if quick else 25
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        if only == "curve":
            return [_table(CURVE_TITLE, _curve_rows(folder, repeats))]
        clips, base_frames = _clips(quick, folder, lengths)
        drag_rows, write_rows = _drag_rows(clips, repeats, base_frames)
        _targets(drag_rows)
        batch_rows = [_batch_row(*clips[0], folder)]
        curve_rows = _curve_rows(folder, repeats)
    return [
        _table("Drag latency against take length (median, as in the UI)", drag_rows),
        _table("The whole-clip write (headless re-solves, the completion), median", write_rows),
        _table("Batch apply per clip", batch_rows),
        _table(CURVE_TITLE, curve_rows),
    ]


def _table(title: str, rows: list[dict]):
    from bench.report import Table

    table = Table(title, list(rows[0]))
    for row in rows:
        table.add(*row.values())
    return table


def main(argv=None) -> None:
    import argparse

    parser = argparse.ArgumentParser(description="Drag latency inside Blender")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--frames", help="comma-separated clip lengths (the base clip's "
                        "own length for it), e.g. 3602,36020")
    parser.add_argument("--only", choices=("curve",),
                        help="only the Length: Curve table")
    args = parser.parse_args(argv)
    lengths = None if args.frames is None else tuple(int(n) for n in args.frames.split(","))
    for table in run(args.quick, lengths, args.only):
        print(table.markdown(), flush=True)


if __name__ == "__main__":
    main()
