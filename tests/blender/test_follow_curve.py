"""Follow Curve: the armature walks a curve the animator made (a Bezier, a Poly as the
Draw tool makes it, a NURBS), starting at its start facing along it; a drag of that
curve re-solves; Remove keeps it and restores the source; Fit Path goes back to the
fitted path; bad input is refused with a clear message and nothing made."""

from __future__ import annotations

import math
import re
from pathlib import Path

import bpy
import numpy as np
import pytest

START = np.array([3.0, 2.0, 0.0])  # every test curve starts here heading +X, straight 4 m


def import_walk(path: Path):
    assert bpy.ops.mocap_path.import_bvh(filepath=str(path), fit=False) == {"FINISHED"}
    return bpy.context.active_object


def link(name: str, data):
    curve_object = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(curve_object)
    return curve_object


def bezier_curve(name="Route"):
    data = bpy.data.curves.new(name, "CURVE")
    data.dimensions = "3D"
    spline = data.splines.new("BEZIER")
    spline.bezier_points.add(2)
    for point, co, left, right in zip(
            spline.bezier_points,
            [START, START + (4, 0, 0), START + (6, 3, 0)],
            [START - (1, 0, 0), START + (3, 0, 0), START + (6, 2, 0)],
            [START + (1, 0, 0), START + (5, 0, 0), START + (6, 4, 0)], strict=True):
        point.handle_left_type = point.handle_right_type = "FREE"
        point.co, point.handle_left, point.handle_right = co, left, right
    return link(name, data)


def nurbs_curve(name="Route", cyclic=False):
    data = bpy.data.curves.new(name, "CURVE")
    data.dimensions = "3D"
    spline = data.splines.new("NURBS")
    points = [START, START + (2, 0, 0), START + (4, 0, 0), START + (6, 2, 0),
              START + (6, 5, 0)]
    spline.points.add(len(points) - 1)
    for point, co in zip(spline.points, points, strict=True):
        point.co = (*co, 1.0)
    spline.order_u = 4
    spline.use_endpoint_u = True
    return link(name, data)


def drawn_poly(name="Drawn"):
    """A Poly spline drawn with the Draw tool (``curve.draw``, Curve Type Poly): 4 m along
    +X from START, then a quarter turn left of radius 2 m."""
    data = bpy.data.curves.new(name, "CURVE")
    data.dimensions = "3D"
    curve_object = link(name, data)
    bpy.context.view_layer.objects.active = curve_object
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.context.scene.tool_settings.curve_paint_settings.curve_type = "POLY"
    keys = bpy.types.OperatorStrokeElement.bl_rna.properties.keys()
    stroke = []
    along = [START + (x, 0, 0) for x in np.linspace(0.0, 4.0, 21)]
    turn = [START + (4 + 2 * math.sin(a), 2 - 2 * math.cos(a), 0)
            for a in np.linspace(0.0, math.pi / 2, 16)[1:]]
    for index, location in enumerate(along + turn):
        element = {"name": "", "location": tuple(location), "mouse": (index * 4.0, 0.0),
                   "mouse_event": (index * 4.0, 0.0), "pressure": 1.0, "size": 0.0,
                   "time": index * 0.02, "is_start": index == 0, "x_tilt": 0.0,
                   "y_tilt": 0.0}
        stroke.append({key: value for key, value in element.items() if key in keys})
    assert bpy.ops.curve.draw(wait_for_input=False, stroke=stroke) == {"FINISHED"}
    bpy.ops.object.mode_set(mode="OBJECT")
    spline = data.splines[0]
    assert spline.type == "POLY" and len(spline.points) > 10
    return curve_object


def square_ring(side: float):
    """A closed Poly square of ``side`` metres from START, counter-clockwise."""
    data = bpy.data.curves.new("Ring", "CURVE")
    spline = data.splines.new("POLY")
    corners = [START, START + (side, 0, 0), START + (side, side, 0), START + (0, side, 0)]
    spline.points.add(3)
    for point, co in zip(spline.points, corners, strict=True):
        point.co = (*co, 1.0)
    spline.use_cyclic_u = True
    return link("Ring", data)


def select_for_follow(ob, curve_object) -> None:
    for other in bpy.context.view_layer.objects:
        other.select_set(False)
    if curve_object is not None:
        curve_object.select_set(True)
    ob.select_set(True)
    bpy.context.view_layer.objects.active = ob


def follow(ob, curve_object):
    select_for_follow(ob, curve_object)
    assert bpy.ops.mocap_path.follow_curve() == {"FINISHED"}
    settings = ob.mocap_path
    assert settings.status == "LIVE", settings.status_message
    assert settings.curve == curve_object
    return settings


def root_ground(ob, frames) -> np.ndarray:
    """The motion bone's world ground position (N, 2) on ``frames``."""
    scene = bpy.context.scene
    bone = ob.mocap_path.fitted_bone
    positions = []
    for frame in frames:
        scene.frame_set(int(frame))
        positions.append(np.array(ob.matrix_world @ ob.pose.bones[bone].head)[:2])
    return np.array(positions)


def curve_samples(curve_object, count=2000) -> np.ndarray:
    """Ground points (count, 2) along the object's first spline, as the core reads it."""
    import importlib

    io = importlib.import_module("bl_ext.mocap_dev.mocap_path.blender.io")
    curve = io.read_curve(curve_object)
    return curve.evaluate(np.linspace(0.0, 1.0, count), 0)[0][:, :2]


def output_frames(ob) -> np.ndarray:
    """The key frames of the output's motion-bone X location."""
    from bpy_extras import anim_utils

    settings = ob.mocap_path
    action = settings.output_action
    bag = anim_utils.action_get_channelbag_for_slot(action, action.slots[0])
    fcurve = bag.fcurves.find(f'pose.bones["{settings.fitted_bone}"].location', index=0)
    co = np.empty(2 * len(fcurve.keyframe_points), dtype=np.float32)
    fcurve.keyframe_points.foreach_get("co", co)
    return co[0::2]


def output_keys(ob) -> np.ndarray:
    from bpy_extras import anim_utils

    settings = ob.mocap_path
    action = settings.output_action
    bag = anim_utils.action_get_channelbag_for_slot(action, action.slots[0])
    path = f'pose.bones["{settings.fitted_bone}"].location'
    values = []
    for index in range(3):
        fcurve = bag.fcurves.find(path, index=index)
        co = np.empty(2 * len(fcurve.keyframe_points), dtype=np.float32)
        fcurve.keyframe_points.foreach_get("co", co)
        values.append(co)
    return np.concatenate(values)


def assert_walks_the_curve(ob, curve_object) -> None:
    """The first fitted frame on the curve's start, the next second heading along it (+X),
    and every frame near the curve."""
    settings = ob.mocap_path
    first, last = int(settings.fitted_frame_start), int(settings.fitted_frame_end)
    frames = np.arange(first, last + 1, 5)
    ground = root_ground(ob, frames)
    assert np.linalg.norm(ground[0] - START[:2]) < 0.05, ground[0]
    step = ground[6] - ground[0]  # one second on
    assert abs(math.degrees(math.atan2(step[1], step[0]))) < 10.0, step
    samples = curve_samples(curve_object)
    off = np.linalg.norm(ground[:, None] - samples[None], axis=2).min(axis=1)
    assert np.percentile(off, 90) < 0.15, off  # the actor's own sway off the path
    assert not any(o.name == f"{ob.name}_path" for o in bpy.data.objects)
    assert settings.ghost is not None and settings.ghost.name in bpy.data.objects


@pytest.mark.parametrize("make", [bezier_curve, drawn_poly, nurbs_curve],
                         ids=["bezier", "drawn_poly", "nurbs"])
def test_follow_curve_walks_the_animators_curve_from_its_start(clean_scene, sample_walk_bvh,
                                                               make):
    ob = import_walk(sample_walk_bvh)
    source = ob.animation_data.action
    route = make()
    settings = follow(ob, route)
    assert ob.animation_data.action == settings.output_action != source
    assert_walks_the_curve(ob, route)
    assert settings.edited_length > 4.0


def test_dragging_the_followed_curve_re_solves(clean_scene, sample_walk_bvh):
    ob = import_walk(sample_walk_bvh)
    route = nurbs_curve()
    follow(ob, route)
    before = output_keys(ob)
    point = route.data.splines[0].points[-1]
    x, y, z, w = point.co
    point.co = (x + 2.0, y - 1.0, z, w)
    bpy.context.view_layer.update()
    assert ob.mocap_path.status == "LIVE", ob.mocap_path.status_message
    assert not np.array_equal(output_keys(ob), before)
    route.location = (0.0, 1.0, 0.0)  # moving the curve object moves the motion
    bpy.context.view_layer.update()
    moved = root_ground(ob, [int(ob.mocap_path.fitted_frame_start)])[0]
    assert np.linalg.norm(moved - (START[:2] + (0.0, 1.0))) < 0.05


def test_remove_keeps_the_users_curve_and_restores_the_source(clean_scene, sample_walk_bvh):
    ob = import_walk(sample_walk_bvh)
    source = ob.animation_data.action
    had_fake_user = source.use_fake_user
    objects = {o.name for o in bpy.data.objects}
    actions = {a.name for a in bpy.data.actions}
    route = bezier_curve()
    points = [tuple(p.co) for p in route.data.splines[0].bezier_points]
    follow(ob, route)
    select_for_follow(ob, None)
    assert bpy.ops.mocap_path.remove_path() == {"FINISHED"}
    assert route.name in bpy.data.objects and route.data.name in bpy.data.curves
    assert [tuple(p.co) for p in route.data.splines[0].bezier_points] == points
    assert "mocap_path_followed" not in route and "mocap_path_owner" not in route
    assert {o.name for o in bpy.data.objects} == objects | {route.name}
    assert {a.name for a in bpy.data.actions} == actions
    assert ob.animation_data.action == source and source.use_fake_user == had_fake_user
    assert not ob.mocap_path.is_bound


def test_fit_path_after_follow_goes_back_to_the_fitted_path(clean_scene, sample_walk_bvh):
    ob = import_walk(sample_walk_bvh)
    route = nurbs_curve()
    points = [tuple(p.co) for p in route.data.splines[0].points]
    follow(ob, route)
    assert not bpy.ops.mocap_path.reset_path.poll()
    with pytest.raises(RuntimeError, match="your curve 'Route'"):
        bpy.ops.mocap_path.reset_path()
    import importlib

    lifecycle = importlib.import_module("bl_ext.mocap_dev.mocap_path.blender.lifecycle")
    with pytest.raises(ValueError, match="Reset leaves it as it is"):
        lifecycle.reset(ob)  # scripts too
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    settings = ob.mocap_path
    assert settings.curve.name == f"{ob.name}_path" and settings.status == "LIVE"
    assert [tuple(p.co) for p in route.data.splines[0].points] == points
    assert "mocap_path_followed" not in route
    point = route.data.splines[0].points[-1]
    before = output_keys(ob)
    point.co = (0.0, 0.0, 0.0, 1.0)  # the user's curve drives nothing now
    bpy.context.view_layer.update()
    np.testing.assert_array_equal(output_keys(ob), before)


def test_a_closed_curve_keeps_the_character_walking_round_it(clean_scene, sample_walk_bvh):
    ob = import_walk(sample_walk_bvh)
    ring = square_ring(1)
    settings = follow(ob, ring)
    assert settings.edited_length == pytest.approx(4.0, rel=1e-5)
    assert settings.original_length > 4.5  # the clip walks further than once round
    frames = np.arange(int(settings.fitted_frame_start), int(settings.fitted_frame_end) + 1, 3)
    ground = root_ground(ob, frames)
    low, high = START[:2] - 0.35, START[:2] + 1.0 + 0.35
    assert np.all((ground >= low) & (ground <= high)), ground  # never walks off the ring


def nothing_made(before) -> None:
    after = ({o.name for o in bpy.data.objects}, {a.name for a in bpy.data.actions},
             {c.name for c in bpy.data.curves})
    assert after == before


@pytest.mark.parametrize("case", ["no spline", "one point", "one place", "a mesh"])
def test_bad_curves_are_refused_and_nothing_is_made(clean_scene, sample_walk_bvh, case):
    ob = import_walk(sample_walk_bvh)
    source = ob.animation_data.action
    if case == "a mesh":
        target = link("Route", bpy.data.meshes.new("Route"))
    else:
        data = bpy.data.curves.new("Route", "CURVE")
        if case != "no spline":
            spline = data.splines.new("POLY")
            spline.points.add(0 if case == "one point" else 2)
            for point in spline.points:
                point.co = (1.0, 1.0, 0.0, 1.0)
        target = link("Route", data)
    before = ({o.name for o in bpy.data.objects}, {a.name for a in bpy.data.actions},
              {c.name for c in bpy.data.curves})
    select_for_follow(ob, target)
    words = {"no spline": "'Route' has no spline", "one point": "1 point(s): a path needs "
             "at least 2", "one place": "no length", "a mesh": "Select a curve to follow"}
    with pytest.raises(RuntimeError, match=re.escape(words[case])):
        bpy.ops.mocap_path.follow_curve()
    nothing_made(before)
    assert ob.animation_data.action == source and not ob.mocap_path.is_bound


def test_follow_curve_needs_a_curve_selected(clean_scene, sample_walk_bvh):
    ob = import_walk(sample_walk_bvh)
    select_for_follow(ob, None)
    assert not bpy.ops.mocap_path.follow_curve.poll()
    with pytest.raises(RuntimeError, match="Select a curve to follow as well"):
        bpy.ops.mocap_path.follow_curve()
    assert not ob.mocap_path.is_bound


def test_the_fitted_path_itself_is_not_followed(clean_scene, sample_walk_bvh):
    ob = import_walk(sample_walk_bvh)
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    settings = ob.mocap_path
    path = settings.curve
    select_for_follow(ob, path)
    with pytest.raises(RuntimeError, match="is the fitted path of"):
        bpy.ops.mocap_path.follow_curve()
    assert settings.curve == path and path.name in bpy.data.objects


def test_follow_curve_walks_round_blenders_nurbs_circle(clean_scene, sample_walk_bvh):
    ob = import_walk(sample_walk_bvh)
    bpy.ops.curve.primitive_nurbs_circle_add(radius=1.5, location=(3.0, 2.0, 0.0))
    circle = bpy.context.active_object  # order 3, Cyclic, Endpoint, Bezier knots
    spline = circle.data.splines[0]
    assert spline.use_cyclic_u and spline.use_bezier_u and spline.use_endpoint_u
    settings = follow(ob, circle)
    assert settings.edited_length == pytest.approx(3 * math.pi, rel=1e-5)
    frames = np.arange(int(settings.fitted_frame_start), int(settings.fitted_frame_end) + 1, 3)
    radius = np.linalg.norm(root_ground(ob, frames) - (3.0, 2.0), axis=1)
    assert np.percentile(np.abs(radius - 1.5), 90) < 0.15, radius  # round it, all the clip


def test_two_armatures_follow_one_curve_and_remove_keeps_it_for_the_other(
        clean_scene, sample_walk_bvh):
    first = import_walk(sample_walk_bvh)
    second = import_walk(sample_walk_bvh)
    route = bezier_curve()
    for ob in (first, second):
        follow(ob, route)
    before = [output_keys(ob) for ob in (first, second)]
    route.data.splines[0].bezier_points[-1].co.x += 1.0
    bpy.context.view_layer.update()
    for ob, keys in zip((first, second), before, strict=True):
        assert ob.mocap_path.status == "LIVE", ob.mocap_path.status_message
        assert not np.array_equal(output_keys(ob), keys)
    select_for_follow(first, None)
    assert bpy.ops.mocap_path.remove_path() == {"FINISHED"}
    assert route.get("mocap_path_followed") and second.mocap_path.curve == route
    route.data.splines[0].bezier_points[-1].co.x += 1.0
    kept = output_keys(second)
    bpy.context.view_layer.update()
    assert second.mocap_path.status == "LIVE" and not np.array_equal(output_keys(second), kept)
    select_for_follow(second, None)
    assert bpy.ops.mocap_path.remove_path() == {"FINISHED"}
    assert route.name in bpy.data.objects and "mocap_path_followed" not in route


def test_lock_feet_and_a_save_and_reload_keep_following(clean_scene, sample_walk_bvh,
                                                          tmp_path):
    ob = import_walk(sample_walk_bvh)
    settings = follow(ob, drawn_poly())
    settings.lock_feet = True
    assert settings.status == "LIVE", settings.status_message
    assert settings.slide_after <= settings.slide_before + 1e-9
    assert_walks_the_curve(ob, settings.curve)
    path = tmp_path / "followed.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    ob = bpy.data.objects["walk"]
    route = bpy.data.objects["Drawn"]
    assert ob.mocap_path.curve == route and route.get("mocap_path_followed")
    before = output_keys(ob)
    point = route.data.splines[0].points[5]  # 1 m in (the clip walks 5 m of its 7)
    point.co = (point.co[0], point.co[1] + 0.5, point.co[2], 1.0)
    bpy.context.view_layer.update()
    assert ob.mocap_path.status == "LIVE", ob.mocap_path.status_message
    assert not np.array_equal(output_keys(ob), before)


def test_a_live_drag_of_the_followed_curve_shows_the_whole_solves_pose(
        clean_scene, sample_walk_bvh, addon):
    mp = addon.module()
    mp.blender.solver.LIVE_DRAGS = True  # drags as in the UI: the frame on screen only
    try:
        ob = import_walk(sample_walk_bvh)
        route = drawn_poly()
        settings = follow(ob, route)
        bpy.context.scene.frame_set(90)
        before = output_keys(ob)
        head = np.array(ob.pose.bones[settings.fitted_bone].head)
        point = route.data.splines[0].points[8]
        point.co = (point.co[0], point.co[1] + 0.6, point.co[2], 1.0)
        bpy.context.view_layer.update()
        assert settings.status == "LIVE" and settings.feet_pending
        np.testing.assert_array_equal(output_keys(ob), before)  # not a key written
        shown = np.array(ob.pose.bones[settings.fitted_bone].head)
        assert np.linalg.norm(shown - head) > 0.05, "the drag moved nothing"
        mp.blender.handlers._on_settled()  # the settle timer's one shot, by hand
        assert not settings.feet_pending
        settled = output_keys(ob)
        assert not np.array_equal(settled, before)
        mp.blender.solver.LIVE_DRAGS = False
        assert mp.blender.solver.resolve(ob)
        np.testing.assert_array_equal(output_keys(ob), settled)  # the whole solve's keys
        bpy.context.scene.frame_set(90)
        np.testing.assert_allclose(ob.pose.bones[settings.fitted_bone].head, shown, atol=1e-4)
    finally:
        mp.blender.solver.LIVE_DRAGS = None


def test_undo_of_follow_curve_leaves_the_armature_and_the_curve_as_they_were(
        clean_scene, sample_walk_bvh):
    ob = import_walk(sample_walk_bvh)
    name = ob.name
    route = bezier_curve()
    bpy.ops.ed.undo_push(message="before")
    bpy.ops.ed.undo_push(message="before")
    follow(ob, route)
    bpy.ops.ed.undo_push(message="followed")
    assert bpy.ops.ed.undo() == {"FINISHED"}
    ob, route = bpy.data.objects[name], bpy.data.objects["Route"]
    assert not ob.mocap_path.is_bound and "mocap_path_followed" not in route
    assert not any(o.name.startswith(f"{name}_path") for o in bpy.data.objects)


def test_length_curve_walks_the_followed_curve_to_its_end(clean_scene, sample_walk_bvh):
    ob = import_walk(sample_walk_bvh)
    route = drawn_poly()  # 7.1 m: longer than the 5 m the actor walks
    settings = follow(ob, route)
    settings.length = "CURVE"
    assert settings.status == "LIVE", settings.status_message
    last = int(round(settings.output_action.frame_range[1]))
    end = curve_samples(route)[-1]
    assert np.linalg.norm(root_ground(ob, [last])[0] - end) < 0.3  # at the curve's end


def test_length_curve_walks_round_a_closed_curve_through_the_scene(clean_scene,
                                                                    sample_walk_bvh):
    """Length: Curve on a closed curve, which has no end: the character keeps walking
    round it, at the clip's own pace, until the scene's end frame (moved later: it walks
    on)."""
    ob = import_walk(sample_walk_bvh)
    ring = square_ring(1.5)
    settings = follow(ob, ring)
    first, clip_end = int(settings.fitted_frame_start), int(settings.fitted_frame_end)
    scene = bpy.context.scene
    scene.frame_end = first + 3 * (clip_end - first)  # three times the clip's frames
    settings.length = "CURVE"
    bpy.context.view_layer.update()
    assert settings.status == "LIVE", settings.status_message

    def walked(last: int) -> float:
        frames = np.arange(first, last + 1)
        ground = root_ground(ob, frames)
        return float(np.linalg.norm(np.diff(ground, axis=0), axis=1).sum())

    assert output_frames(ob)[-1] == scene.frame_end  # the output runs to the scene's end frame
    clip_walk = settings.original_length
    # about three times the clip's own walk (its pace kept: loops, a warp within 10%)
    assert walked(scene.frame_end) == pytest.approx(3 * clip_walk, rel=0.25)
    assert walked(scene.frame_end) > 2 * 6.0  # more than twice round the 6 m ring
    frames = np.arange(first, scene.frame_end + 1, 3)
    ground = root_ground(ob, frames)
    low, high = START[:2] - 0.35, START[:2] + 1.5 + 0.35
    assert np.all((ground >= low) & (ground <= high)), ground  # never walks off the ring
    scene.frame_end += 60
    bpy.context.view_layer.update()
    assert output_frames(ob)[-1] == scene.frame_end
