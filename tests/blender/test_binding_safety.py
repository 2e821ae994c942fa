"""Safety of a live binding: panel edits after the fit, the animator's own keys, failures.

Regression tests for problems found in review: each scenario once changed the motion
or left data behind.
"""

import importlib
from pathlib import Path

import bpy
import numpy as np
import pytest


def import_walk(path: Path):
    assert bpy.ops.mocap_path.import_bvh(filepath=str(path)) == {"FINISHED"}
    ob = bpy.context.active_object
    assert ob.mocap_path.status == "LIVE", ob.mocap_path.status_message
    return ob


def keys(action, path: str, index: int) -> np.ndarray:
    from bpy_extras import anim_utils

    bag = anim_utils.action_get_channelbag_for_slot(action, action.slots[0])
    fcurve = bag.fcurves.find(path, index=index)
    co = np.empty(2 * len(fcurve.keyframe_points), dtype=np.float32)
    fcurve.keyframe_points.foreach_get("co", co)
    return co


def motion(ob) -> np.ndarray:
    settings = ob.mocap_path
    return np.concatenate([keys(settings.output_action, 'pose.bones["Hips"].location', i)
                           for i in range(3)])


def bend(ob) -> None:
    points = ob.mocap_path.curve.data.splines[0].points
    x, y, z, w = points[-1].co
    points[-1].co = (x + 1.0, y, z, w)
    bpy.context.view_layer.update()


def test_fit_settings_changed_after_the_fit_do_not_move_the_bound_motion(
    clean_scene, sample_walk_bvh
):
    ob = import_walk(sample_walk_bvh)
    bend(ob)
    before = motion(ob)
    settings = ob.mocap_path
    settings.curve_type = "BEZIER"
    settings.order = 3
    settings.bone = "LeftUpLeg"
    settings.progress = "PROJECTED"  # a live setting: forces a re-solve with the above
    assert settings.status == "LIVE"
    np.testing.assert_array_equal(motion(ob), before)


def test_a_forced_re_solve_keeps_the_animators_own_keys(clean_scene, sample_walk_bvh):
    ob = import_walk(sample_walk_bvh)
    settings = ob.mocap_path
    from bpy_extras import anim_utils

    bag = anim_utils.action_get_channelbag_for_slot(settings.output_action,
                                                   settings.output_action.slots[0])
    arm = bag.fcurves.find('pose.bones["LeftArm"].rotation_euler', index=0)
    arm.keyframe_points[10].co[1] += 0.5
    arm.update()
    edited = keys(settings.output_action, 'pose.bones["LeftArm"].rotation_euler', 0)
    settings.progress = "ARC_LENGTH"
    settings.lock_feet = True
    settings.lock_feet = False
    np.testing.assert_array_equal(
        keys(settings.output_action, 'pose.bones["LeftArm"].rotation_euler', 0), edited)


def test_a_failed_first_fit_leaves_nothing_behind(clean_scene, sample_walk_bvh):
    assert bpy.ops.mocap_path.import_bvh(filepath=str(sample_walk_bvh), fit=False) == {"FINISHED"}
    ob = bpy.context.active_object
    source = ob.animation_data.action
    before = ({o.name for o in bpy.data.objects}, {a.name for a in bpy.data.actions},
              {c.name for c in bpy.data.curves})
    ob.mocap_path.lock_feet = True
    ob.mocap_path.foot_bones = "LeftFoot,Nope"
    with pytest.raises(RuntimeError, match="Nope"):
        bpy.ops.mocap_path.fit_path()
    after = ({o.name for o in bpy.data.objects}, {a.name for a in bpy.data.actions},
             {c.name for c in bpy.data.curves})
    assert after == before
    assert ob.animation_data.action == source and not ob.mocap_path.is_bound


def test_reset_restores_order_and_endpoint_and_edits_to_them_re_solve(clean_scene, sample_walk_bvh):
    ob = import_walk(sample_walk_bvh)
    settings = ob.mocap_path
    original = motion(ob)
    spline = settings.curve.data.splines[0]
    spline.order_u = 3
    spline.use_endpoint_u = False
    bpy.context.view_layer.update()
    assert not np.array_equal(motion(ob), original)  # the motion follows the visible curve
    assert bpy.ops.mocap_path.reset_path() == {"FINISHED"}
    spline = settings.curve.data.splines[0]
    assert spline.order_u == 4 and spline.use_endpoint_u
    np.testing.assert_allclose(motion(ob), original, atol=1e-5)


def test_a_duplicated_armature_does_not_steal_or_destroy_the_original_path(
    clean_scene, sample_walk_bvh, addon_module_name
):
    ob = import_walk(sample_walk_bvh)
    curve = ob.mocap_path.curve
    copy = ob.copy()
    copy.data = ob.data.copy()
    copy.animation_data.action = ob.mocap_path.output_action.copy()
    bpy.context.scene.collection.objects.link(copy)
    bend(ob)
    assert ob.mocap_path.status == "LIVE"
    solver = importlib.import_module(f"{addon_module_name}.blender.solver")
    with pytest.raises(ValueError, match="shares the path"):
        solver.resolve(copy)
    bpy.context.view_layer.objects.active = copy
    assert bpy.ops.mocap_path.remove_path() == {"FINISHED"}
    assert ob.mocap_path.curve == curve and curve.name in bpy.data.objects
    bend(ob)
    assert ob.mocap_path.status == "LIVE"


def test_contacts_show_on_the_timeline_as_markers(clean_scene, sample_walk_bvh):
    ob = import_walk(sample_walk_bvh)
    scene = bpy.context.scene
    scene.timeline_markers.new("the animator's", frame=5)
    rows = [(c.foot, c.frame_start, c.frame_end) for c in ob.mocap_path.contacts]
    assert rows
    assert bpy.ops.mocap_path.contacts_to_markers() == {"FINISHED"}
    assert bpy.ops.mocap_path.contacts_to_markers() == {"FINISHED"}  # replaced, not doubled
    ours = sorted((m.name, m.frame) for m in scene.timeline_markers if m.name.startswith("MP "))
    expected = sorted([(f"MP {foot} down", a) for foot, a, _ in rows]
                      + [(f"MP {foot} up", b) for foot, _, b in rows])
    assert ours == expected
    assert bpy.ops.mocap_path.contacts_to_markers(clear=True) == {"FINISHED"}
    assert [m.name for m in scene.timeline_markers] == ["the animator's"]


def test_fit_on_a_duplicate_sharing_the_output_leaves_the_original_alone(clean_scene,
                                                                        sample_walk_bvh):
    """Alt+D (or Shift+D without Duplicate Action) shares the output action: Fit Path on
    the duplicate gives it its own, and dragging its path never moves the original."""
    ob = import_walk(sample_walk_bvh)
    bend(ob)
    before = motion(ob)
    duplicate = ob.copy()  # shares the action, like Alt+D
    bpy.context.scene.collection.objects.link(duplicate)
    assert duplicate.mocap_path.output_action == ob.mocap_path.output_action
    bpy.context.view_layer.objects.active = duplicate
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    assert duplicate.mocap_path.output_action != ob.mocap_path.output_action
    assert duplicate.animation_data.action == duplicate.mocap_path.output_action
    bend(duplicate)
    assert duplicate.mocap_path.status == "LIVE", duplicate.mocap_path.status_message
    np.testing.assert_array_equal(motion(ob), before)
    assert ob.mocap_path.status == "LIVE"
    source = ob.mocap_path.source_action
    assert bpy.ops.mocap_path.remove_path() == {"FINISHED"}  # on the duplicate
    assert source.use_fake_user  # the original's binding still keeps its source
    np.testing.assert_array_equal(motion(ob), before)


@pytest.mark.parametrize("lost", ["curve", "output"])
def test_fit_path_mends_a_deleted_curve_or_output(clean_scene, sample_walk_bvh, lost):
    ob = import_walk(sample_walk_bvh)
    settings = ob.mocap_path
    if lost == "curve":  # deleted in the viewport: out of every collection
        for collection in list(settings.curve.users_collection):
            collection.objects.unlink(settings.curve)
    else:
        bpy.data.actions.remove(settings.output_action)
    bend(ob)
    assert settings.status == "BROKEN"
    bpy.context.view_layer.objects.active = ob
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    assert settings.status == "LIVE", settings.status_message
    assert settings.curve.users_collection and settings.output_action is not None
    assert ob.animation_data.action == settings.output_action
    before = motion(ob)
    bend(ob)
    assert settings.status == "LIVE", settings.status_message
    assert not np.array_equal(motion(ob), before)  # live again


def _second_take(source):
    take = source.copy()
    take.name = "second_take"
    curve = take.layers[0].strips[0].channelbag(take.slots[0]).fcurves.find(
        'pose.bones["Hips"].location', index=0)
    for key in curve.keyframe_points:  # a different take: shifted sideways
        key.co.y += 1.0
    curve.update()
    return take


def test_fit_path_refuses_another_take_and_changes_nothing(clean_scene, sample_walk_bvh):
    """A bound armature playing another take: Fit Path says how to bind it and leaves
    the binding (edited path, output, source and its fake user) exactly as it was."""
    ob = import_walk(sample_walk_bvh)
    settings = ob.mocap_path
    bend(ob)
    source, output, curve = settings.source_action, settings.output_action, settings.curve
    edited = np.array([tuple(p.co) for p in curve.data.splines[0].points])
    before = motion(ob)
    take = _second_take(source)
    ob.animation_data.action = take
    bpy.context.view_layer.objects.active = ob
    with pytest.raises(RuntimeError, match="Remove Path"):
        bpy.ops.mocap_path.fit_path()
    assert (settings.source_action, settings.output_action, settings.curve) == (
        source, output, curve)
    assert source.use_fake_user and settings.status == "LIVE"
    np.testing.assert_array_equal(
        [tuple(p.co) for p in curve.data.splines[0].points], edited)
    np.testing.assert_array_equal(motion(ob), before)
    # the way the message gives: Remove Path, assign the take, Fit Path
    assert bpy.ops.mocap_path.remove_path() == {"FINISHED"}
    ob.animation_data.action = take
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    assert settings.source_action == take and settings.status == "LIVE"


def test_fit_path_with_the_source_reassigned_puts_the_output_back(clean_scene,
                                                                 sample_walk_bvh):
    """Playing the source again (assigned by hand): Fit Path refits with the output on,
    the animator's own keys in it kept."""
    ob = import_walk(sample_walk_bvh)
    settings = ob.mocap_path
    output = settings.output_action
    bag = output.layers[0].strips[0].channelbag(output.slots[0])
    hand = bag.fcurves.new('pose.bones["LeftHand"].location', index=0)
    hand.keyframe_points.insert(10.0, 0.25)
    ob.animation_data.action = settings.source_action
    bpy.context.view_layer.objects.active = ob
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    assert settings.output_action == output and ob.animation_data.action == output
    kept = output.layers[0].strips[0].channelbag(output.slots[0]).fcurves.find(
        'pose.bones["LeftHand"].location', index=0)
    assert kept is not None and kept.evaluate(10.0) == pytest.approx(0.25)
    before = motion(ob)
    bend(ob)
    assert not np.array_equal(motion(ob), before)  # the drag drives what plays


def test_changing_the_scene_frame_rate_later_does_not_move_the_motion(clean_scene,
                                                                     sample_walk_bvh):
    """The binding keeps the frame rate it was fitted at (the standing hold and the
    contacts count seconds at it): a later change of the scene's rate changes nothing."""
    ob = import_walk(sample_walk_bvh)
    ob.mocap_path.lock_feet = True  # its blends count seconds too
    bend(ob)
    before = motion(ob)
    legs = keys(ob.mocap_path.output_action, 'pose.bones["LeftLeg"].rotation_euler', 0).copy()
    scene = bpy.context.scene
    scene.render.fps = 24 if scene.render.fps != 24 else 30
    points = ob.mocap_path.curve.data.splines[0].points
    x, y, z, w = points[1].co
    points[1].co = (x + 1e-3, y, z, w)  # a drag there and back: a re-solve
    bpy.context.view_layer.update()
    points[1].co = (x, y, z, w)
    bpy.context.view_layer.update()
    np.testing.assert_allclose(motion(ob), before, atol=1e-6)
    np.testing.assert_allclose(
        keys(ob.mocap_path.output_action, 'pose.bones["LeftLeg"].rotation_euler', 0), legs,
        atol=1e-6)


def test_curves_keep_endpoint_off(clean_scene, addon):
    """A path JSON's "endpoint": false reaches the Blender curve (it was always on)."""
    from core.curves import NurbsCurve

    io = addon.module().blender.io
    points = np.array([[0.0, 0, 0], [1, 0, 0], [2, 1, 0], [3, 1, 0], [4, 0, 0]])
    for endpoint in (True, False):
        data = io.new_curve_data("path", NurbsCurve(points, order=4, endpoint=endpoint))
        assert data.splines[0].use_endpoint_u == endpoint
        curve_object = bpy.data.objects.new("path", data)
        assert io.read_curve(curve_object).endpoint == endpoint


def test_two_bindings_on_one_take_leave_its_fake_user_as_it_was(clean_scene, sample_walk_bvh):
    assert bpy.ops.mocap_path.import_bvh(filepath=str(sample_walk_bvh), fit=False) == {
        "FINISHED"}
    first = bpy.context.active_object
    take = first.animation_data.action
    had = take.use_fake_user
    second = first.copy()  # plays the same take
    bpy.context.scene.collection.objects.link(second)
    for ob in (first, second):
        bpy.context.view_layer.objects.active = ob
        assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    for ob in (first, second):
        bpy.context.view_layer.objects.active = ob
        assert bpy.ops.mocap_path.remove_path() == {"FINISHED"}
    assert take.use_fake_user == had


def test_clear_messages_for_a_reversed_range_a_lost_spline_and_a_stretched_rig(
        clean_scene, sample_walk_bvh):
    ob = import_walk(sample_walk_bvh)
    settings = ob.mocap_path
    settings.frame_start, settings.frame_end = 100, 50
    with pytest.raises(RuntimeError, match="after its end"):
        bpy.ops.mocap_path.fit_path()
    settings.frame_start = settings.frame_end = 0
    # every spline type is followed as Blender draws it (a Poly too, as Follow Curve
    # needs); a curve whose spline was deleted says so, and Reset mends it
    settings.curve.data.splines[0].type = "POLY"
    bpy.context.view_layer.update()
    assert settings.status == "LIVE", settings.status_message
    points = np.array([tuple(p.co)[:3] for p in settings.curve.data.splines[0].points])
    polyline = np.linalg.norm(np.diff(points, axis=0), axis=1).sum()
    assert settings.edited_length == pytest.approx(polyline, rel=1e-5)
    settings.curve.data.splines[0].type = "NURBS"
    bpy.context.view_layer.update()
    assert settings.status == "LIVE", settings.status_message
    settings.curve.data.splines.remove(settings.curve.data.splines[0])
    bpy.context.view_layer.update()
    assert settings.status == "BROKEN" and "has no spline" in settings.status_message
    assert bpy.ops.mocap_path.reset_path() == {"FINISHED"}
    assert settings.status == "LIVE", settings.status_message
    ob.scale = (1.0, 1.0, 2.0)
    bpy.context.view_layer.update()
    settings.lock_feet = True
    assert settings.status == "BROKEN" and "scaled alike" in settings.status_message
