"""Latency inside Blender (the bpy module), measured side by side in one process.

* Drag: one control-point move -> ``view_layer.update()`` -> the handler re-solves and
  rewrites the motion bone's F-curves; then Blender re-evaluates the changed action on
  the next update. Three comparisons, each like for like:
  - the handler alone (re-solve + write) against Blender's bulk write of the same keys
    as the issue spells it: ``keyframe_points.add`` + ``foreach_set('co')`` +
    ``update()`` into emptied F-curves (of a scratch action, same counts and values);
  - the handler against the strictest floor: a rewrite in place of the existing keys
    (``foreach_set('co')`` + ``update()`` on the same F-curves, no ``add``);
  - the whole drag, Blender's re-evaluation included, against that rewrite followed
    by ``view_layer.update()`` (what any key write costs before it is seen).
  With Lock Feet on, as in the UI (``solver.LIVE_DRAGS = True``), the scene on the
  clip's middle frame: a drag locks and writes the frame on screen; the settle timer then
  locks and measures the whole clip once (timed on its own). For reference, a drag that
  locks and measures the whole clip on every step (what headless re-solves do).
* Playback: ``scene.frame_set`` on a bound armature against the same armature unbound.
* Batch: ``apply`` of one clip against Blender's BVH import + BVH export of it alone.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SHARED = REPO.parent / "shared" / "mocap"
LONG_CLIP = "cmu_94_01_indian_dance_long.bvh"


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


def _clips(quick: bool, folder: Path) -> list[tuple[str, Path]]:
    from core import bvh, sample_clip

    clips = []
    long_clip = SHARED / LONG_CLIP
    if long_clip.is_file():
        clips.append((f"{LONG_CLIP} (3,602 frames)", long_clip))
        source = bvh.parse_bvh(long_clip)
    else:
        source = sample_clip.make_walk_clip()
        path = folder / "sample.bvh"
        bvh.write_bvh(path, source)
        clips.append((f"sample walk ({source.num_frames} frames)", path))
    if not quick:
        import numpy as np

        repeats = -(-10_000 // source.num_frames)
        motion = np.tile(source.motion, (repeats, 1))[:10_000]
        path = folder / "long_10k.bvh"
        bvh.write_bvh(path, bvh.with_motion(source, motion))
        clips.append(("the same clip tiled to 10,000 frames", path))
    return clips


def _drag_row(name: str, path: Path, repeats: int) -> dict:
    import bpy
    import numpy as np

    from bench import allocator
    from mocap_path.blender import bind, bvh_import, handlers, io, lifecycle, solver

    ob, clip, _ = bvh_import.import_clip(str(path), 0.0, bpy.context.scene)
    bind.fit(ob, bpy.context.scene)
    settings = ob.mocap_path
    points = settings.curve.data.splines[0].points
    index = len(points) // 2

    def drag(step: int) -> None:
        co = list(points[index].co)
        co[0] += 0.01 if step % 2 else -0.01
        points[index].co = co
        bpy.context.view_layer.update()

    handler_seconds = []
    resolve_changed = handlers.resolve_changed

    def timed_resolve(depsgraph):
        started = time.perf_counter()
        try:
            return resolve_changed(depsgraph)
        finally:
            handler_seconds.append(time.perf_counter() - started)

    handlers.resolve_changed = timed_resolve  # the handler looks it up on each call
    try:
        drag(0)
        handler_seconds.clear()
        faults = allocator.minor_faults()
        edit_ms = _median_ms(drag, repeats)
        faults = (allocator.minor_faults() - faults) / repeats
        handler_ms = 1e3 * statistics.median(handler_seconds)
    finally:
        handlers.resolve_changed = resolve_changed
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
    locked_ms = settle_ms = whole_ms = live_faults = None
    if settings.contacts:
        scene = bpy.context.scene
        settings.lock_feet = True
        fitted = range(round(settings.fitted_frame_start), round(settings.fitted_frame_end) + 1)
        scene.frame_set(fitted[len(fitted) // 2])  # the frame on screen while dragging
        solver.LIVE_DRAGS = True  # as in the UI: that frame live, the clip once it stops
        try:
            drag(0)
            live_faults = allocator.minor_faults()
            locked_ms = _median_ms(drag, repeats)
            live_faults = (allocator.minor_faults() - live_faults) / repeats
            settle_seconds = []
            for step in range(repeats):
                drag(step)
                started = time.perf_counter()
                handlers.complete_pending()  # what the settle timer runs
                settle_seconds.append(time.perf_counter() - started)
            settle_ms = 1e3 * statistics.median(settle_seconds)
            solver.LIVE_DRAGS = False  # headless: the whole clip locked and measured
            drag(0)
            whole_ms = _median_ms(drag, repeats)
        finally:
            solver.LIVE_DRAGS = None
        settings.lock_feet = False
    scene = bpy.context.scene
    frames = list(range(scene.frame_start, min(scene.frame_end, scene.frame_start + 200)))

    def playback(_step: int) -> None:
        for frame in frames:
            scene.frame_set(frame)

    bound_ms = _median_ms(playback, 3) / len(frames)
    lifecycle.remove(ob)
    unbound_ms = _median_ms(playback, 3) / len(frames)
    bpy.data.objects.remove(ob)
    return {
        "clip": name,
        "frames": clip.num_frames,
        "drag, end to end (ms)": round(edit_ms, 2),
        "handler: re-solve + write (ms)": round(handler_ms, 2),
        "bulk write: add + set + update (ms)": round(recipe_ms, 2),
        "handler / bulk write": round(handler_ms / recipe_ms, 2),
        "rewrite in place: set + update (ms)": round(floor_ms, 2),
        "handler / rewrite": round(handler_ms / floor_ms, 2),
        "rewrite + view-layer update (ms)": round(floor_seen_ms, 2),
        "drag / (rewrite + update)": round(edit_ms / floor_seen_ms, 2),
        "drag, feet locked: live (ms)": _ms(locked_ms),
        "settle: whole lock + measure (ms)": _ms(settle_ms),
        "drag, feet locked: whole clip each step (ms)": _ms(whole_ms),
        "page faults a drag (unlocked / live feet)":
            f"{faults:.0f} / {'-' if live_faults is None else f'{live_faults:.0f}'}",
        "targets": _verdicts(clip.num_frames, edit_ms, handler_ms / recipe_ms, locked_ms),
        "frame_set bound / unbound": round(bound_ms / unbound_ms, 3),
    }


def _ms(value: float | None):
    return "-" if value is None else round(value, 2)


def _verdicts(frames: int, drag_ms: float, ratio: float, locked_ms: float | None) -> str:
    """The issues' targets: <= 10 ms at 3.6k frames, <= 25 ms at 10k, <= 2x the bulk
    write; the same time limits with Lock Feet on."""
    from bench.report import verdict

    limit = 10.0 if frames <= 4000 else 25.0
    text = (f"≤ {limit:g} ms: {verdict(drag_ms <= limit)}; "
            f"≤ 2× bulk write: {verdict(ratio <= 2.0)}")
    if locked_ms is not None:
        text += f"; feet locked ≤ {limit:g} ms: {verdict(locked_ms <= limit)}"
    return text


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


def run(quick: bool = False):
    """The drag/playback table and the batch table."""
    _setup()
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        clips = _clips(quick, folder)
        drag_rows = [_drag_row(title, path, 7 if quick else 25) for title, path in clips]
        batch_rows = [_batch_row(*clips[0], folder)]
    return [
        _table("Drag latency in Blender (median)", drag_rows),
        _table("Batch apply per clip", batch_rows),
    ]


def _table(title: str, rows: list[dict]):
    from bench.report import Table

    table = Table(title, list(rows[0]))
    for row in rows:
        table.add(*row.values())
    return table
