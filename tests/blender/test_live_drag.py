"""Live drags (issue 17): a drag step shows the frame on screen on the pose bones and
writes no key; the whole clip's keys come once, when the drag settles, the frame
changes or the file is saved, and undo, Remove and Bake see that whole clip.

Drags run as in the UI (``solver.LIVE_DRAGS = True``): a control point moved, then
``view_layer.update()``; the settle timer's one shot is run by hand. "The whole solve"
is a forced re-solve with live drags off (what headless re-solves do), compared key for
key (values, handles, interpolation) on every F-curve of the output, and pose for pose
(every bone's world matrix, read without a frame change).
"""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np
import pytest
from bpy_extras import anim_utils


@pytest.fixture
def live_drags(clean_scene, addon):
    """The add-on package, drags as in the UI."""
    mp = addon.module()
    mp.blender.solver.LIVE_DRAGS = True
    yield mp
    mp.blender.solver.LIVE_DRAGS = None


def bound_walk(path: Path, lock_feet: bool, degrees: float = 60.0, **import_options):
    """The clip imported with Mocap Path's importer, its path bent ``degrees`` (the points
    after the middle one turned about it), Lock Feet as asked: the armature."""
    assert bpy.ops.mocap_path.import_bvh(filepath=str(path), **import_options) == {"FINISHED"}
    ob = bpy.context.active_object
    settings = ob.mocap_path
    assert settings.status == "LIVE", settings.status_message
    points = settings.curve.data.splines[0].points
    middle = len(points) // 2
    px, py = points[middle].co[0], points[middle].co[1]
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    for point in list(points)[middle + 1:]:
        x, y, z, w = point.co
        point.co = (px + c * (x - px) - s * (y - py), py + s * (x - px) + c * (y - py), z, w)
    settings.lock_feet = lock_feet  # a settings change: the whole clip, at once
    bpy.context.view_layer.update()
    assert settings.status == "LIVE", settings.status_message
    assert not settings.feet_pending
    return ob


def middle_frame(settings) -> int:
    return round((settings.fitted_frame_start + settings.fitted_frame_end) / 2)


def drag(ob, frame: float, share: float) -> None:
    """A drag step on ``frame`` (a subframe too): the last but one control point moved
    sideways by ``share`` of the path's length."""
    scene = bpy.context.scene
    if scene.frame_current_final != frame:
        scene.frame_set(int(frame), subframe=frame - int(frame))
    point = ob.mocap_path.curve.data.splines[0].points[-2]
    x, y, z, w = point.co
    point.co = (x, y + share * ob.mocap_path.original_length, z, w)
    bpy.context.view_layer.update()


def pose_now(ob) -> np.ndarray:
    """World matrices (B, 4, 4) of every bone as evaluated now (no frame change)."""
    bpy.context.view_layer.update()
    world = np.array(ob.matrix_world)
    return np.array([world @ np.array(bone.matrix) for bone in ob.pose.bones])


def action_keys(action, slot_identifier: str) -> dict:
    """(data_path, index) -> co, both handles and interpolation of every key."""
    bag = anim_utils.action_get_channelbag_for_slot(action, action.slots[slot_identifier])
    keys = {}
    for fcurve in bag.fcurves:
        points = fcurve.keyframe_points
        parts = []
        for attribute in ("co", "handle_left", "handle_right"):
            values = np.empty(2 * len(points), dtype=np.float32)
            points.foreach_get(attribute, values)
            parts.append(values)
        interpolation = np.empty(len(points), dtype=np.int32)
        points.foreach_get("interpolation", interpolation)
        keys[fcurve.data_path, fcurve.array_index] = np.concatenate(
            parts + [interpolation.astype(np.float32)])
    return keys


def output_keys(ob) -> dict:
    return action_keys(ob.mocap_path.output_action, ob.mocap_path.source_slot)


def whole_solve(mp, ob) -> tuple[dict, np.ndarray]:
    """The output keys and the pose on screen of a forced whole re-solve (what a drag
    must complete to); the binding is left that way."""
    live = mp.blender.solver.LIVE_DRAGS
    mp.blender.solver.LIVE_DRAGS = False
    try:
        assert mp.blender.solver.resolve(ob)
    finally:
        mp.blender.solver.LIVE_DRAGS = live
    return output_keys(ob), pose_now(ob)


def assert_same_keys(got: dict, expected: dict) -> None:
    """Every F-curve alike: the same channels, every key's value, handles and
    interpolation equal (both are the same float32 write of the same solve)."""
    assert set(got) == set(expected)
    stale = [key for key in expected if not np.array_equal(got[key], expected[key])]
    assert not stale, f"stale channels: {stale[:5]}"


def assert_drag_changed(before: dict, after: dict) -> None:
    assert any(not np.array_equal(before[key], after[key]) for key in after), \
        "the drag moved nothing"


# ---------------------------------------------------------------------------------------
# the drag: the frame on screen, on the pose bones
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("lock_feet", [False, True], ids=["unlocked", "feet_locked"])
def test_a_drag_shows_the_whole_solves_pose_and_writes_no_key(sample_walk_bvh, live_drags,
                                                              lock_feet):
    mp = live_drags
    handlers = mp.blender.handlers
    ob = bound_walk(sample_walk_bvh, lock_feet)
    settings = ob.mocap_path
    frame = middle_frame(settings)
    bpy.context.scene.frame_set(frame)
    before, before_pose = output_keys(ob), pose_now(ob)
    probe = bpy.data.objects.new("probe", None)
    bpy.context.scene.collection.objects.link(probe)
    for step, share in enumerate((0.3, -0.2, 0.25)):
        drag(ob, frame, share)
        assert settings.status == "LIVE", settings.status_message
        assert settings.feet_pending and handlers.has_pending()
        assert bpy.app.timers.is_registered(handlers._on_settled)
        assert handlers.on_frame_change_or_save in bpy.app.handlers.frame_change_pre
        assert "when you stop" in mp.ui.panel.pending_text(settings)
        assert_same_keys(output_keys(ob), before)  # not a key written
        live_pose = pose_now(ob)
        assert np.abs(live_pose - before_pose).max() > 0.05, "the drag moved nothing"
        probe.location.x += 1.0  # another update: the pose on screen stays
        bpy.context.view_layer.update()
        np.testing.assert_array_equal(pose_now(ob), live_pose)
        length = settings.edited_length
        whole, whole_pose = whole_solve(mp, ob)
        np.testing.assert_allclose(live_pose, whole_pose, atol=1e-4, err_msg=f"step {step}")
        assert settings.edited_length == pytest.approx(length, abs=1e-9)
        assert_drag_changed(before, whole)
        before = whole
        assert not settings.feet_pending  # the whole solve wrote everything
    # and the settle completes it exactly
    drag(ob, frame, 0.1)
    assert_same_keys(output_keys(ob), before)
    assert handlers._on_settled() is None  # the timer's one shot, run by hand
    assert not settings.feet_pending and not handlers.has_pending()
    assert mp.ui.panel.pending_text(settings) is None
    settled, settled_pose = output_keys(ob), pose_now(ob)
    assert_drag_changed(before, settled)
    whole, whole_pose = whole_solve(mp, ob)
    assert_same_keys(settled, whole)
    np.testing.assert_allclose(settled_pose, whole_pose, atol=1e-6)


@pytest.mark.parametrize("interpolation", ["LINEAR", "CONSTANT"])
def test_a_drag_between_keys_or_on_a_subframe_shows_their_blend(sample_walk_bvh, live_drags,
                                                                interpolation):
    """A clip keyed on twos (30 fps keys in a 60 fps scene): between two keys the pose is
    their segment's, linear or constant, and the subframes of a drag show it too."""
    mp = live_drags
    ob = clip_keyed_on_twos(sample_walk_bvh, interpolation)
    settings = ob.mocap_path
    assert settings.status == "LIVE", settings.status_message
    first, last = round(settings.fitted_frame_start), round(settings.fitted_frame_end)
    for step, frame in enumerate(np.linspace(first + 2, last - 2, 4)):
        frame = float(round(frame)) + (0.5 if step % 2 else 0.0)
        if step % 2 == 0 and round(frame) % 2 == first % 2:
            frame += 1.0  # between two keys
        keys = output_keys(ob)
        drag(ob, frame, (-1) ** step * 0.2)
        assert settings.feet_pending
        assert_same_keys(output_keys(ob), keys)  # shown, not written
        live_pose = pose_now(ob)
        np.testing.assert_allclose(live_pose, whole_solve(mp, ob)[1], atol=1e-4,
                                   err_msg=f"frame {frame}")
    assert_settles_to_the_whole_solve(mp, ob)


def clip_keyed_on_twos(bvh_path: Path, interpolation: str, handle_type: str | None = None):
    """The clip keyed on every other frame (its 30 fps into a 60 fps scene), every key
    set to ``interpolation`` (and ``handle_type`` handles), then fitted: Live."""
    bpy.context.scene.render.fps = 60
    before = set(bpy.data.objects)
    bpy.ops.import_anim.bvh(filepath=str(bvh_path), global_scale=0.01,
                            use_fps_scale=True, update_scene_fps=False,
                            update_scene_duration=False)
    (ob,) = set(bpy.data.objects) - before
    bpy.context.view_layer.objects.active = ob
    action = ob.animation_data.action
    bag = anim_utils.action_get_channelbag_for_slot(action, ob.animation_data.action_slot)
    for fcurve in bag.fcurves:
        for point in fcurve.keyframe_points:
            point.interpolation = interpolation
            if handle_type is not None:
                point.handle_left_type = point.handle_right_type = handle_type
        fcurve.update()
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    assert ob.mocap_path.status == "LIVE", ob.mocap_path.status_message
    return ob


def assert_settles_to_the_whole_solve(mp, ob) -> None:
    """After a last drag step, the settle writes the keys a forced whole solve writes."""
    keys = output_keys(ob)
    drag(ob, bpy.context.scene.frame_current_final, 0.1)
    assert ob.mocap_path.feet_pending
    assert_same_keys(output_keys(ob), keys)
    mp.blender.handlers._on_settled()
    settled = output_keys(ob)
    assert_drag_changed(keys, settled)
    assert_same_keys(settled, whole_solve(mp, ob)[0])


def test_a_drag_on_a_frame_outside_the_fitted_range_shows_the_whole_pose(sample_walk_bvh,
                                                                        live_drags):
    """Outside the fitted frames the motion is the nearest end moved rigidly: shown live
    too (and with Lock Feet, which does not reach there, the drag writes the whole clip)."""
    mp = live_drags
    assert bpy.ops.mocap_path.import_bvh(filepath=str(sample_walk_bvh), fit=False) \
        == {"FINISHED"}
    ob = bpy.context.active_object
    settings = ob.mocap_path
    settings.frame_start, settings.frame_end = 40, 150  # of the keys 1-189
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    assert settings.status == "LIVE", settings.status_message
    for frame, share in ((10, 0.3), (175, -0.3)):
        keys = output_keys(ob)
        drag(ob, frame, share)
        assert settings.feet_pending
        assert_same_keys(output_keys(ob), keys)
        np.testing.assert_allclose(pose_now(ob), whole_solve(mp, ob)[1], atol=1e-4,
                                   err_msg=f"frame {frame}")
    assert_settles_to_the_whole_solve(mp, ob)
    settings.lock_feet = True
    keys = output_keys(ob)
    drag(ob, 10, 0.3)
    assert_drag_changed(keys, output_keys(ob))  # not shown live: the whole clip
    np.testing.assert_allclose(pose_now(ob), whole_solve(mp, ob)[1], atol=1e-4)


# ---------------------------------------------------------------------------------------
# the completion: settle, frame change, save; undo, Remove, Bake
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("lock_feet", [False, True], ids=["unlocked", "feet_locked"])
@pytest.mark.parametrize("how", ["settle", "frame_change", "save"])
def test_the_settle_a_frame_change_or_a_save_writes_the_whole_clip_exactly(
        sample_walk_bvh, live_drags, tmp_path, lock_feet, how):
    mp = live_drags
    handlers = mp.blender.handlers
    ob = bound_walk(sample_walk_bvh, lock_feet)
    settings = ob.mocap_path
    frame = middle_frame(settings)
    drag(ob, frame, 0.3)
    drag(ob, frame, 0.35)
    assert settings.feet_pending
    before = output_keys(ob)
    shown = frame
    if how == "settle":
        assert handlers._on_settled() is None
    elif how == "frame_change":
        shown = frame + 7
        bpy.context.scene.frame_set(shown)  # scrubbing: the whole clip first
    else:
        path = tmp_path / "dragged.blend"
        assert bpy.ops.wm.save_as_mainfile(filepath=str(path)) == {"FINISHED"}
    assert not settings.feet_pending and not handlers.has_pending()
    completed, completed_pose = output_keys(ob), pose_now(ob)
    assert_drag_changed(before, completed)
    assert bpy.context.scene.frame_current == shown
    whole, whole_pose = whole_solve(mp, ob)
    assert_same_keys(completed, whole)  # no key stale, on any F-curve
    np.testing.assert_allclose(completed_pose, whole_pose, atol=1e-6)
    if how == "save":  # the file holds the whole clip
        name = ob.name
        assert bpy.ops.wm.open_mainfile(filepath=str(path)) == {"FINISHED"}
        ob = bpy.data.objects[name]
        assert not ob.mocap_path.feet_pending and not handlers.has_pending()
        assert_same_keys(output_keys(ob), whole)
        return
    # playback after the drag costs nothing extra: the frame watch goes (by a timer)
    handlers._unwatch_frames()
    assert handlers.on_frame_change_or_save not in bpy.app.handlers.frame_change_pre
    keys = output_keys(ob)
    for playing in range(shown, shown + 5):
        bpy.context.scene.frame_set(playing)
    assert_same_keys(output_keys(ob), keys)


@pytest.mark.parametrize("lock_feet", [False, True], ids=["unlocked", "feet_locked"])
def test_undo_steps_see_the_whole_clip(sample_walk_bvh, live_drags, lock_feet):
    """A step pushed after the completion holds the whole clip; a step pushed while a
    drag was pending (an object-mode move pushes at once) is written whole after undo."""
    mp = live_drags
    handlers = mp.blender.handlers
    ob = bound_walk(sample_walk_bvh, lock_feet)
    name, frame = ob.name, middle_frame(ob.mocap_path)
    bpy.ops.ed.undo_push(message="bound")
    bpy.ops.ed.undo_push(message="bound")
    drag(ob, frame, 0.3)
    handlers._on_settled()
    completed = output_keys(ob)
    bpy.ops.ed.undo_push(message="dragged, settled")
    drag(ob, frame, -0.3)
    assert ob.mocap_path.feet_pending
    bpy.ops.ed.undo_push(message="dragged, pending")
    handlers._on_settled()
    bpy.ops.ed.undo_push(message="dragged again, settled")

    assert bpy.ops.ed.undo() == {"FINISHED"}  # back to the pending step
    ob = bpy.data.objects[name]
    assert ob.mocap_path.feet_pending and handlers.has_pending()
    assert_same_keys(output_keys(ob), completed)  # as stored: the keys before that drag
    assert bpy.app.timers.is_registered(handlers._on_settled)
    handlers._on_settled()
    assert not ob.mocap_path.feet_pending
    restored = output_keys(ob)
    assert_drag_changed(completed, restored)
    assert_same_keys(restored, whole_solve(mp, ob)[0])

    # the step after the first completion holds it (undo re-reads the curve, and the
    # handler shows it live: the keys stay the step's until that settles too)
    assert bpy.ops.ed.undo() == {"FINISHED"}
    ob = bpy.data.objects[name]
    assert_same_keys(output_keys(ob), completed)
    handlers._on_settled()
    assert not ob.mocap_path.feet_pending
    assert_same_keys(output_keys(ob), completed)
    assert_same_keys(completed, whole_solve(mp, ob)[0])


def place_point(ob, co) -> None:
    """A drag step that puts the last but one control point at ``co`` (x, y, z, w)."""
    ob.mocap_path.curve.data.splines[0].points[-2].co = co
    bpy.context.view_layer.update()


@pytest.mark.parametrize("lock_feet", [False, True], ids=["unlocked", "feet_locked"])
def test_remove_path_while_pending_keeps_the_whole_clip_an_nla_strip_plays(
        sample_walk_bvh, live_drags, lock_feet):
    mp = live_drags
    ob = bound_walk(sample_walk_bvh, lock_feet)
    settings = ob.mocap_path
    output, slot = settings.output_action, settings.source_slot
    bpy.context.scene.frame_set(middle_frame(settings))
    fitted = tuple(settings.curve.data.splines[0].points[-2].co)
    dragged = (fitted[0], fitted[1] + 0.3 * settings.original_length, *fitted[2:])
    place_point(ob, dragged)
    expected = whole_solve(mp, ob)[0]  # the whole clip on the dragged path
    place_point(ob, fitted)
    unbent = whole_solve(mp, ob)[0]
    assert_drag_changed(unbent, expected)
    place_point(ob, dragged)  # live: the keys are the unbent ones until completed
    assert settings.feet_pending
    assert_same_keys(output_keys(ob), unbent)
    track = ob.animation_data.nla_tracks.new()
    strip = track.strips.new("kept", 1, output)  # an NLA strip keeps the output
    strip.action_slot = ob.animation_data.action_slot
    strip.mute = True
    assert bpy.ops.mocap_path.remove_path() == {"FINISHED"}
    assert not settings.feet_pending and not mp.blender.handlers.has_pending()
    assert output.name in bpy.data.actions
    assert_same_keys(action_keys(output, slot), expected)


@pytest.mark.parametrize("lock_feet", [False, True], ids=["unlocked", "feet_locked"])
def test_bake_while_pending_bakes_the_whole_clip(sample_walk_bvh, live_drags, lock_feet):
    mp = live_drags
    ob = bound_walk(sample_walk_bvh, lock_feet)
    settings = ob.mocap_path
    before = output_keys(ob)
    drag(ob, middle_frame(settings), 0.3)
    assert settings.feet_pending
    assert bpy.ops.mocap_path.bake(keep_binding=True) == {"FINISHED"}
    assert not settings.feet_pending
    baked = bpy.data.actions[f"{settings.source_action.name}_baked"]
    baked_keys = action_keys(baked, settings.source_slot)
    whole = whole_solve(mp, ob)[0]
    assert_drag_changed(before, whole)
    assert_same_keys(baked_keys, whole)


@pytest.mark.parametrize("influence", [1.0, 0.5])
def test_a_drag_over_nla_strips_shows_the_blend_the_keys_give(sample_walk_bvh, live_drags,
                                                              influence):
    """The output played over an NLA strip of the source: replacing it whole, a drag is
    shown live; blended at half influence, the frame on screen is the keys' blend, so
    each drag step writes the whole clip."""
    mp = live_drags
    ob = bound_walk(sample_walk_bvh, lock_feet=False)
    settings = ob.mocap_path
    data = ob.animation_data
    strip = data.nla_tracks.new().strips.new("source", 1, settings.source_action)
    strip.action_slot = settings.source_action.slots[settings.source_slot]
    data.action_influence = influence
    frame = middle_frame(settings)
    for step, share in enumerate((0.3, -0.2)):
        keys = output_keys(ob)
        drag(ob, frame, share)
        if influence == 1.0:
            assert settings.feet_pending
            assert_same_keys(output_keys(ob), keys)  # shown, not written
        else:
            assert not settings.feet_pending
            assert_drag_changed(keys, output_keys(ob))
        np.testing.assert_allclose(pose_now(ob), whole_solve(mp, ob)[1], atol=1e-4,
                                   err_msg=f"step {step}")
