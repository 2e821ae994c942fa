"""Length: Curve, Speed and Marks in the add-on (issues 14 and 15): the output's keys and
frame range follow the curve, marks are met, a keyed Speed retimes, failures are Broken
with the message and write nothing; live drags, undo, save and reload, Bake and Remove
as for any binding.

The clip is the generated walk (``sample_walk_bvh``: 2.5 s of walking, then a 1.2 s
stop), imported and fitted with Mocap Path's importer.
"""

from __future__ import annotations

import sys
from pathlib import Path

import bpy
import numpy as np
import pytest
from bpy_extras import anim_utils

from core.arc_length import ArcLengthTable
from tests.blender.test_live_drag import (  # noqa: F401 - live_drags is a fixture
    action_keys,
    assert_same_keys,
    drag,
    live_drags,
    output_keys,
    pose_now,
    whole_solve,
)

ADDON_MODULE = "bl_ext.mocap_dev.mocap_path"


@pytest.fixture
def mp(clean_scene, addon):
    """The add-on package; re-solves write the whole clip at once (headless)."""
    return addon.module()


def bound_walk(path: Path):
    """The walk imported and fitted: the armature."""
    assert bpy.ops.mocap_path.import_bvh(filepath=str(path)) == {"FINISHED"}
    ob = bpy.context.active_object
    assert ob.mocap_path.status == "LIVE", ob.mocap_path.status_message
    return ob


def walk_fitted_after_reading_its_source(path: Path):
    """The walk imported, its source action's keys read, then fitted: (armature, keys)."""
    assert bpy.ops.mocap_path.import_bvh(filepath=str(path), fit=False) == {"FINISHED"}
    ob = bpy.context.active_object
    source_keys = action_keys(ob.animation_data.action, ob.animation_data.action_slot.identifier)
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    return ob, source_keys


def assert_remove_restores(ob, source_keys: dict) -> None:
    """Remove puts the source action back on the armature with exactly its keys."""
    source, slot = ob.mocap_path.source_action, ob.mocap_path.source_slot
    assert bpy.ops.mocap_path.remove_path() == {"FINISHED"}
    assert ob.animation_data.action == source
    got = action_keys(source, slot)
    assert got.keys() == source_keys.keys()
    assert all(np.array_equal(got[k], source_keys[k]) for k in got)


def channelbag(action, slot_identifier: str):
    return anim_utils.action_get_channelbag_for_slot(action, action.slots[slot_identifier])


def key_range(keys: dict) -> tuple[float, float]:
    """First and last key frame over the bones' channels."""
    frames = [co[0:len(co) // 7 * 2:2] for (path, _), co in keys.items()
              if path.startswith("pose.bones[")]
    return min(f.min() for f in frames), max(f.max() for f in frames)


def bone_frames(keys: dict) -> set[tuple[float, float]]:
    """The key frame range of every bone channel (first, last)."""
    ranges = set()
    for (path, _), co in keys.items():
        if path.startswith("pose.bones["):
            frames = co[0:len(co) // 7 * 2:2]
            ranges.add((float(frames[0]), float(frames[-1])))
    return ranges


def scale_curve(ob, factor: float) -> None:
    """The path's control points scaled ``factor`` about its first one, on the ground."""
    points = ob.mocap_path.curve.data.splines[0].points
    x0, y0 = points[0].co[0], points[0].co[1]
    for point in points:
        x, y, z, w = point.co
        point.co = (x0 + factor * (x - x0), y0 + factor * (y - y0), z, w)
    bpy.context.view_layer.update()


def curve_samples(ob, count: int = 4000) -> tuple[np.ndarray, np.ndarray]:
    """Points (count, 3) along the path curve, world, and their arc lengths (count,)."""
    curve = sys.modules[ADDON_MODULE].blender.io.read_curve(ob.mocap_path.curve)
    table = ArcLengthTable.for_curve(curve)
    s = np.linspace(0.0, table.length, count)
    points = np.asarray(curve.evaluate(table.u_of_s(s), 0)[0], dtype=float)
    return points, s


def root_on(ob, frame: int) -> np.ndarray:
    """The motion bone's world head position on ``frame``."""
    bpy.context.scene.frame_set(frame)
    bone = ob.pose.bones[ob.mocap_path.fitted_bone]
    return np.array(ob.matrix_world @ bone.matrix)[:3, 3]


def distance_along(ob, position: np.ndarray) -> float:
    """Arc length of the curve point horizontally closest to ``position``."""
    points, s = curve_samples(ob)
    return float(s[np.argmin(np.linalg.norm(points[:, :2] - position[:2], axis=1))])


def curve_end(ob) -> np.ndarray:
    points, _ = curve_samples(ob, 2)
    return points[-1]


def last_frame(ob) -> int:
    return int(round(key_range(output_keys(ob))[1]))


# ---------------------------------------------------------------------------------------
# Length
# ---------------------------------------------------------------------------------------


def test_length_curve_walks_a_curve_twice_as_long_to_its_end(mp, sample_walk_bvh):
    ob = bound_walk(sample_walk_bvh)
    settings = ob.mocap_path
    source = settings.source_action
    source_keys = action_keys(source, settings.source_slot)
    clip_last = last_frame(ob)
    scale_curve(ob, 2.0)
    assert last_frame(ob) == clip_last  # Length: Clip, the default: the clip's own frames
    settings.length = "CURVE"
    assert settings.status == "LIVE", settings.status_message
    keys = output_keys(ob)
    first, last = key_range(keys)
    assert last > clip_last + 0.5 * (clip_last - first)  # loops added: far longer
    assert len(bone_frames(keys)) == 1  # every bone keyed over the same, new range
    leg = settings.fit_leg_length
    gap = np.linalg.norm(root_on(ob, int(last))[:2] - curve_end(ob)[:2])
    assert gap <= settings.fit_end_gap + 0.25 * leg
    assert not any(not np.array_equal(source_keys[k], v)
                   for k, v in action_keys(source, settings.source_slot).items())
    assert action_keys(source, settings.source_slot).keys() == source_keys.keys()


def test_length_curve_takes_longer_strides_and_meets_a_mark(mp, sample_walk_bvh):
    """A curve about three times as long: the stretch is above 1, its stride share taken in
    longer strides (``core.timing.stride_share``, off the feet touching down); the
    add-on's scale-free cache measures it exactly: the end is reached and a mark met
    to the timing's tolerance."""
    ob = bound_walk(sample_walk_bvh)
    settings = ob.mocap_path
    settings.length = "CURVE"
    scale_curve(ob, 3.08)  # ten loops, their strides 2.5% longer (3.12: eleven, shorter)
    assert settings.status == "LIVE", settings.status_message
    timed = mp.blender.solver.cached_binding(ob).timed.timed
    assert timed.stride_scale > 1.0 and timed.travel_scale > 1.0
    assert timed.track_scale * timed.stride_scale == pytest.approx(timed.travel_scale)
    leg = settings.fit_leg_length
    gap = np.linalg.norm(root_on(ob, last_frame(ob))[:2] - curve_end(ob)[:2])
    assert gap <= settings.fit_end_gap + 0.25 * leg
    bpy.context.scene.frame_set(60)
    assert bpy.ops.mocap_path.mark_add() == {"FINISHED"}
    settings.marks[0].frame = 56  # sooner: a faster segment, still longer strides
    assert settings.status == "LIVE", settings.status_message
    timed = mp.blender.solver.cached_binding(ob).timed.timed
    assert timed.stride_scale > 1.0
    assert abs(timed.mark_distances[0] - settings.marks[0].distance) <= (
        1e-4 * settings.edited_length)
    assert abs(distance_along(ob, root_on(ob, 56)) - settings.marks[0].distance) < 0.15 * leg


def test_length_curve_shrinks_with_the_curve_and_clip_is_todays(mp, sample_walk_bvh):
    ob = bound_walk(sample_walk_bvh)
    settings = ob.mocap_path
    clip_keys = output_keys(ob)
    settings.length = "CURVE"
    scale_curve(ob, 2.0)
    longer = last_frame(ob)
    scale_curve(ob, 0.5)  # back to the fitted length
    assert last_frame(ob) < longer
    settings.length = "CLIP"  # the source's keys again, bent as before
    assert settings.status == "LIVE", settings.status_message
    got = output_keys(ob)
    assert got.keys() == clip_keys.keys()
    worst = max(np.abs(got[k] - clip_keys[k]).max() for k in got)
    assert worst < 1e-4


def test_scene_end_follows_the_output(mp, sample_walk_bvh):
    ob = bound_walk(sample_walk_bvh)
    settings = ob.mocap_path
    settings.length = "CURVE"
    settings.set_scene_end = True
    scale_curve(ob, 2.0)
    assert bpy.context.scene.frame_end == last_frame(ob)


def test_a_clip_with_nothing_to_loop_is_broken_and_writes_nothing(mp, sample_walk_bvh):
    ob = bound_walk(sample_walk_bvh)
    settings = ob.mocap_path
    # the walk cut to its stop: nothing to loop (Frames Start/End, refit)
    settings.frame_start = int(settings.fitted_frame_end) - 30
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    before = output_keys(ob)
    settings.length = "CURVE"
    assert settings.status == "BROKEN"
    assert "loop" in settings.status_message
    assert set(output_keys(ob)) == set(before)
    assert all(np.array_equal(output_keys(ob)[k], before[k]) for k in before)


def ankle_positions(ob, feet, frames) -> dict[str, np.ndarray]:
    """World positions (F, 3) of the ``feet`` bones' heads on scene ``frames``."""
    scene = bpy.context.scene
    out = {name: np.empty((len(frames), 3)) for name in feet}
    for row, frame in enumerate(frames):
        scene.frame_set(int(frame))
        world = np.array(ob.matrix_world)
        for name in feet:
            out[name][row] = (world @ np.array(ob.pose.bones[name].matrix))[:3, 3]
    return out


def plant_drift(ob, contacts: dict[str, list[tuple[int, int]]]) -> float:
    """The largest horizontal drift of a planted ankle from where its contact began, over
    every contact ``{ankle bone: [(first, last) scene frames]}`` (test_feet's measure)."""
    frames = sorted({f for rows in contacts.values() for a, b in rows for f in range(a, b + 1)})
    at = {frame: row for row, frame in enumerate(frames)}
    positions = ankle_positions(ob, list(contacts), frames)
    worst = 0.0
    for foot, rows in contacts.items():
        for first, last in rows:
            inside = positions[foot][[at[f] for f in range(first, last + 1)], :2]
            worst = max(worst, float(np.linalg.norm(inside - inside[0], axis=1).max()))
    return worst


def source_contacts(settings) -> dict[str, list[tuple[int, int]]]:
    """The binding's contact rows, by ankle bone (scene frames)."""
    rows: dict[str, list[tuple[int, int]]] = {}
    for row in settings.contacts:
        rows.setdefault(row.foot, []).append((row.frame_start, row.frame_end))
    return rows


def timed_contacts(mp, ob) -> dict[str, list[tuple[int, int]]]:
    """The timed motion's contacts (carried through its loops and warp), by ankle bone,
    on the output's scene frames."""
    entry = mp.blender.solver.cached_binding(ob).timed
    motion, first = entry.timed.motion, entry.timed.first_frame
    return {motion.skeleton.names[leg.ankle]: [(first + int(a), first + int(b)) for a, b in c]
            for leg, c in zip(motion.legs, motion.contacts, strict=True)}


def test_lock_feet_with_length_curve_keeps_planted_feet_planted(mp, sample_walk_bvh):
    ob = bound_walk(sample_walk_bvh)
    settings = ob.mocap_path
    leg = settings.fit_leg_length
    source = plant_drift(ob, source_contacts(settings))  # the fitted path: the source
    settings.length = "CURVE"
    scale_curve(ob, 2.0)
    assert settings.status == "LIVE", settings.status_message
    unlocked_keys = output_keys(ob)
    contacts = timed_contacts(mp, ob)
    assert sum(len(rows) for rows in contacts.values()) > len(settings.contacts)  # loops
    unlocked = plant_drift(ob, contacts)
    settings.lock_feet = True
    assert settings.status == "LIVE", settings.status_message
    assert timed_contacts(mp, ob) == contacts  # the same timed motion, locked
    locked_keys = output_keys(ob)
    assert locked_keys.keys() == unlocked_keys.keys()
    assert key_range(locked_keys) == key_range(unlocked_keys)
    changed = {path.split('"')[1] for path, _ in locked_keys
               if not np.array_equal(locked_keys[path, _], unlocked_keys[path, _])}
    assert {"LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg",
            "RightFoot"} <= changed  # the legs' keys, written over the timed frames
    locked = plant_drift(ob, contacts)
    print(f"\nplant drift, legs: source {source / leg:.4f}, timed unlocked "
          f"{unlocked / leg:.4f}, locked {locked / leg:.4f}")
    assert locked <= source + 0.01 * leg
    assert locked < unlocked
    # the panel's figures are those of this lock
    assert 0.0 < settings.slide_after <= settings.slide_before * 2.0
    gap = np.linalg.norm(root_on(ob, last_frame(ob))[:2] - curve_end(ob)[:2])
    assert gap <= settings.fit_end_gap + 0.25 * leg  # still walks the curve to its end
    settings.lock_feet = False  # the timed result unlocked again, exactly
    assert_same_keys(output_keys(ob), unlocked_keys)


def test_lock_feet_with_length_curve_removed_restores_the_source(mp, sample_walk_bvh):
    ob, source_keys = walk_fitted_after_reading_its_source(sample_walk_bvh)
    settings = ob.mocap_path
    settings.lock_feet = True
    settings.length = "CURVE"
    scale_curve(ob, 2.0)
    assert settings.status == "LIVE", settings.status_message
    assert_remove_restores(ob, source_keys)
    assert len(bpy.data.actions) == 1


def test_add_mark_then_move_it_is_met_and_shown_on_the_timeline(mp, sample_walk_bvh):
    ob = bound_walk(sample_walk_bvh)
    settings = ob.mocap_path
    scene = bpy.context.scene
    scene.frame_set(40)
    assert bpy.ops.mocap_path.mark_add() == {"FINISHED"}
    assert settings.status == "LIVE", settings.status_message
    assert len(settings.marks) == 1 and settings.marks[0].frame == 40
    markers = [m for m in scene.timeline_markers if m.name.startswith("mocap_path")]
    assert [(m.frame) for m in markers] == [40]
    # the character is there on frame 40 already: the mark is met as it is
    leg = settings.fit_leg_length
    assert abs(distance_along(ob, root_on(ob, 40)) - settings.marks[0].distance) < 0.15 * leg
    settings.marks[0].frame = 50  # later: the clip slows down to be there then
    assert settings.status == "LIVE", settings.status_message
    assert [m.frame for m in scene.timeline_markers if m.name.startswith("mocap_path")] == [50]
    assert abs(distance_along(ob, root_on(ob, 50)) - settings.marks[0].distance) < 0.15 * leg
    ob.name = "Walker"  # renamed: its markers follow on the next sync
    settings.marks[0].frame = 52
    assert [m.name for m in scene.timeline_markers] == ["mocap_path: Walker #1"]
    assert bpy.ops.mocap_path.mark_remove() == {"FINISHED"}
    assert not [m for m in scene.timeline_markers if m.name.startswith("mocap_path")]


def test_a_mark_the_rate_cannot_meet_is_broken_with_the_speed(mp, sample_walk_bvh):
    ob = bound_walk(sample_walk_bvh)
    settings = ob.mocap_path
    before = output_keys(ob)
    mark = settings.marks.add()
    mark["distance"], mark["frame"] = 0.5 * settings.edited_length, 20  # far too soon
    settings.marks_length = settings.edited_length
    mark.frame = 20  # the update: a re-solve
    assert settings.status == "BROKEN"
    assert "cannot be met" in settings.status_message
    assert "x its rate" in settings.status_message
    got = output_keys(ob)
    assert got.keys() == before.keys()
    assert all(np.array_equal(got[k], before[k]) for k in before)
    panel = mp.ui.panel
    assert any("x its rate" in line for line in [" ".join(panel.timing_problem(settings))])


def test_dragging_keeps_the_marks_frames_and_stretches_their_distance(mp, sample_walk_bvh):
    ob = bound_walk(sample_walk_bvh)
    settings = ob.mocap_path
    settings.length = "CURVE"
    bpy.context.scene.frame_set(60)
    assert bpy.ops.mocap_path.mark_add() == {"FINISHED"}
    distance = settings.marks[0].distance
    length = settings.edited_length
    scale_curve(ob, 1.15)  # the mark 15% further on the same frame: 15% faster
    assert settings.status == "LIVE", settings.status_message
    assert settings.marks[0].frame == 60
    assert settings.marks[0].distance == pytest.approx(
        distance * settings.edited_length / length, rel=1e-4)
    leg = settings.fit_leg_length
    assert abs(distance_along(ob, root_on(ob, 60)) - settings.marks[0].distance) < 0.15 * leg


def test_keyed_speed_changes_the_timing(mp, sample_walk_bvh):
    ob = bound_walk(sample_walk_bvh)
    settings = ob.mocap_path
    settings.length = "CURVE"
    even = last_frame(ob)
    settings.speed = 0.8  # slower everywhere: more frames to the curve's end
    slow = last_frame(ob)
    assert slow > even + 5
    settings.speed = 1.0
    settings.keyframe_insert("speed", frame=1)
    settings.speed = 0.5
    settings.keyframe_insert("speed", frame=40)
    bpy.context.view_layer.update()  # the handler sees the keys (in the output action)
    assert settings.status == "LIVE", settings.status_message
    keyed = last_frame(ob)
    assert keyed > slow  # half speed from frame 40 on
    assert ("mocap_path.speed", 0) in output_keys(ob)
    # a key edited on the F-curve (as in the Graph Editor): only the action changes
    fcurve = channelbag(settings.output_action, settings.source_slot).fcurves.find(
        "mocap_path.speed")
    fcurve.keyframe_points[1].co = (40.0, 0.35)
    fcurve.update()
    bpy.context.view_layer.update()
    assert settings.status == "LIVE", settings.status_message
    assert last_frame(ob) > keyed


# ---------------------------------------------------------------------------------------
# Lifecycle
# ---------------------------------------------------------------------------------------


def test_remove_restores_the_source_exactly(mp, sample_walk_bvh):
    ob, source_keys = walk_fitted_after_reading_its_source(sample_walk_bvh)
    settings = ob.mocap_path
    settings.length = "CURVE"
    scale_curve(ob, 2.0)
    bpy.context.scene.frame_set(60)
    assert bpy.ops.mocap_path.mark_add() == {"FINISHED"}
    assert settings.status == "LIVE", settings.status_message
    assert_remove_restores(ob, source_keys)
    assert not settings.is_bound and len(settings.marks) == 0
    assert not [m for m in bpy.context.scene.timeline_markers
                if m.name.startswith("mocap_path")]
    assert len(bpy.data.actions) == 1


def test_bake_keeps_the_timed_clip(mp, sample_walk_bvh):
    ob = bound_walk(sample_walk_bvh)
    settings = ob.mocap_path
    settings.length = "CURVE"
    scale_curve(ob, 2.0)
    keys = output_keys(ob)
    assert bpy.ops.mocap_path.bake() == {"FINISHED"}
    baked = bpy.data.actions[f"{settings.source_action.name}_baked"]
    got = action_keys(baked, settings.source_slot)
    assert got.keys() == keys.keys()
    assert all(np.array_equal(got[k], keys[k]) for k in keys)


@pytest.mark.parametrize("lock_feet", [False, True], ids=["unlocked", "feet locked"])
def test_undo_brings_back_the_shorter_clip(mp, sample_walk_bvh, lock_feet):
    ob = bound_walk(sample_walk_bvh)
    name = ob.name
    ob.mocap_path.lock_feet = lock_feet
    ob.mocap_path.length = "CURVE"
    bpy.ops.ed.undo_push(message="curve length")
    bpy.ops.ed.undo_push(message="curve length")
    short = output_keys(ob)
    scale_curve(ob, 2.0)
    bpy.ops.ed.undo_push(message="stretched")
    assert last_frame(ob) > key_range(short)[1]
    assert bpy.ops.ed.undo() == {"FINISHED"}
    ob = bpy.data.objects[name]
    got = output_keys(ob)
    assert got.keys() == short.keys()
    assert all(np.array_equal(got[k], short[k]) for k in short)
    assert ob.mocap_path.status == "LIVE" and ob.mocap_path.lock_feet == lock_feet
    scale_curve(ob, 2.0)  # live again after undo
    assert ob.mocap_path.status == "LIVE", ob.mocap_path.status_message
    assert last_frame(ob) > key_range(short)[1]
    if lock_feet:  # still locked
        assert ob.mocap_path.slide_after <= 2.0 * ob.mocap_path.slide_before


def test_save_and_reload_stay_timed_and_live(mp, sample_walk_bvh, tmp_path):
    ob = bound_walk(sample_walk_bvh)
    name = ob.name
    settings = ob.mocap_path
    settings.length = "CURVE"
    scale_curve(ob, 2.0)
    bpy.context.scene.frame_set(60)
    assert bpy.ops.mocap_path.mark_add() == {"FINISHED"}
    keys = output_keys(ob)
    path = tmp_path / "timed.blend"
    assert bpy.ops.wm.save_as_mainfile(filepath=str(path)) == {"FINISHED"}
    assert bpy.ops.wm.open_mainfile(filepath=str(path)) == {"FINISHED"}
    ob = bpy.data.objects[name]
    settings = ob.mocap_path
    assert settings.length == "CURVE" and len(settings.marks) == 1
    got = output_keys(ob)
    assert all(np.array_equal(got[k], keys[k]) for k in keys)
    assert mp.blender.solver.resolve(ob)  # rebuilt from the stored binding: the same keys
    again = output_keys(ob)
    worst = max(np.abs(again[k] - keys[k]).max() for k in keys)
    assert worst < 1e-4
    scale_curve(ob, 0.9)  # 1.8 x the fitted length: fewer frames
    assert settings.status == "LIVE", settings.status_message
    assert last_frame(ob) < key_range(keys)[1]


# ---------------------------------------------------------------------------------------
# Live drags (issue 17's design): the frame on screen during the drag, the whole clip after
# ---------------------------------------------------------------------------------------


@pytest.fixture(params=[False, True], ids=["unlocked", "feet_locked"])
def live_timed(sample_walk_bvh, live_drags, request):
    """A Length: Curve binding on a path twice the fitted length (Lock Feet off and on),
    drags as in the UI, the whole clip written: (add-on package, armature)."""
    mp = live_drags
    ob = bound_walk(sample_walk_bvh)
    ob.mocap_path.lock_feet = request.param
    ob.mocap_path.length = "CURVE"  # a settings change: the whole clip at once
    scale_curve(ob, 2.0)  # a drag step
    assert ob.mocap_path.feet_pending
    assert mp.blender.handlers._on_settled() is None
    assert not ob.mocap_path.feet_pending
    assert ob.mocap_path.status == "LIVE", ob.mocap_path.status_message
    return mp, ob


def test_a_drag_shows_the_timed_pose_and_writes_no_key(live_timed):
    mp, ob = live_timed
    settings = ob.mocap_path
    before = output_keys(ob)
    drag(ob, 150, 0.3)
    assert settings.feet_pending and settings.status == "LIVE", settings.status_message
    assert_same_keys(output_keys(ob), before)  # no key written
    shown = pose_now(ob)
    whole, whole_pose = whole_solve(mp, ob)
    assert any(not np.array_equal(before[k], whole[k]) for k in whole)  # the drag moved it
    np.testing.assert_allclose(shown, whole_pose, atol=1e-4)


def locked_curve_walk(mp, sample_walk_bvh):
    """The sample walk bound with Lock Feet and Length: Curve on its curve scaled 2x,
    settled (its whole lock written), on frame 150: ready for drag steps."""
    ob = bound_walk(sample_walk_bvh)
    settings = ob.mocap_path
    settings.lock_feet = True
    settings.length = "CURVE"
    scale_curve(ob, 2.0)
    assert mp.blender.handlers._on_settled() is None
    bpy.context.scene.frame_set(150)
    return ob


def test_locked_drag_steps_show_the_whole_lock_as_the_stretch_and_loops_change(
        sample_walk_bvh, live_drags):
    """With Lock Feet on, the drag steps that keep the timing's times reuse what the lock
    window read of them (``core.timed_lock.key_window``), the stretch moving: each step
    shows the whole lock's pose on that frame, also after a step that changes the loop
    count (other times: a window of its own) and back, and as a re-solve from nothing."""
    mp = live_drags
    ob = locked_curve_walk(mp, sample_walk_bvh)
    settings = ob.mocap_path
    windows = mp.core.timed_lock._KEY_WINDOWS
    windows.clear()
    frame_counts, made = [], []
    for factor in (1.0005, 0.9995, 1.35, 1.0005, 0.75, 1.0 / 0.75):
        scale_curve(ob, factor)  # a drag step
        assert settings.feet_pending and settings.status == "LIVE", settings.status_message
        shown = pose_now(ob)
        frame_counts.append(len(mp.blender.solver.cached_binding(ob).timed.cached.frames))
        made.append({id(w) for store in windows.values() for w in store.values()})
        _whole, whole_pose = whole_solve(mp, ob)  # the whole lock (no window)
        np.testing.assert_allclose(shown, whole_pose, atol=1e-4, err_msg=f"x{factor}")
    assert len(set(frame_counts)) >= 3  # the loops and frame count changed on the way
    assert frame_counts[1] == frame_counts[0] and made[1] == made[0]  # the window kept
    assert frame_counts[-1] == frame_counts[-3] and made[-1] == made[-2]  # and kept back
    mp.blender.solver.clear_cache()  # and from nothing kept of the drag
    windows.clear()
    scale_curve(ob, 1.002)
    shown = pose_now(ob)
    np.testing.assert_allclose(shown, whole_solve(mp, ob)[1], atol=1e-4)


def assert_timed_root_is_fresh(mp, ob) -> None:
    """The timed root's track the solve bound (kept across a drag's steps) is the one a
    new computation makes of the timing: its frames, stretched positions and rotations,
    with the binding's progress mode."""
    entry = mp.blender.solver.cached_binding(ob)
    te = entry.timed
    track = te.track
    world, _ = mp.core.timing_path.timed_root_arrays(te.timed)
    frames = entry.timing.first_frame + np.arange(len(world), dtype=float)
    fresh = mp.core.track.RootTrack(frames, world[:, :3, 3], te.timed.track.rotations)
    for name in ("frames", "positions", "rotations"):
        np.testing.assert_array_equal(getattr(track, name), getattr(fresh, name), name)
    assert te.binding().progress == ob.mocap_path.progress


def test_drag_steps_keep_the_timed_roots_rotations_and_match_a_fresh_track(
        sample_walk_bvh, live_drags):
    """A drag step that keeps the timing's times (only the travel's stretch moves) makes
    the timed root's track from the one made for the same played track (its rotations
    normalized once): equal to a new track's, also after the loop count changes and back,
    and after the progress mode changes."""
    mp = live_drags
    ob = locked_curve_walk(mp, sample_walk_bvh)
    settings = ob.mocap_path
    counts, rotations = [], []
    for factor in (1.0005, 0.9995, 1.35, 1.0 / 1.35):
        scale_curve(ob, factor)  # a drag step
        assert settings.status == "LIVE", settings.status_message
        te = mp.blender.solver.cached_binding(ob).timed
        counts.append(len(te.cached.frames))
        rotations.append(te.track.rotations)
        assert_timed_root_is_fresh(mp, ob)
    assert counts[0] == counts[1] and rotations[1] is rotations[0]  # kept for the times
    assert counts[2] != counts[1]  # the loops changed: a track of their own
    assert counts[3] == counts[1]
    for progress in ("ARC_LENGTH", "TIME", "PROJECTED"):
        settings.progress = progress
        assert settings.status == "LIVE", settings.status_message
        scale_curve(ob, 1.0005)
        assert_timed_root_is_fresh(mp, ob)


@pytest.mark.parametrize("how", ["settle", "frame_change", "save"])
def test_the_whole_timed_clip_follows_a_drag_that_stretches_it(live_timed, tmp_path, how):
    mp, ob = live_timed
    settings = ob.mocap_path
    longer = last_frame(ob)
    scale_curve(ob, 0.7)  # a drag step: 1.4 x the fitted path
    assert settings.feet_pending
    assert last_frame(ob) == longer  # the keys wait
    if how == "settle":
        assert mp.blender.handlers._on_settled() is None
    elif how == "frame_change":
        bpy.context.scene.frame_set(bpy.context.scene.frame_current + 3)
    else:
        assert bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "d.blend")) == {"FINISHED"}
    assert not settings.feet_pending
    completed = output_keys(ob)
    assert last_frame(ob) < longer
    whole, _ = whole_solve(mp, ob)
    assert_same_keys(completed, whole)
    # and what a re-solve from nothing writes (no build, fit or measure kept from the
    # drag's steps): the caches only spare work
    mp.blender.solver.clear_cache()
    fresh, _ = whole_solve(mp, ob)
    assert_same_keys(completed, fresh)
