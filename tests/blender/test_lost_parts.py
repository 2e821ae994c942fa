"""A binding whose parts change under it: renamed bones, a path converted to a mesh, a
deleted source action (issue 13). Each scenario once broke with a raw message, left a
half-removed state, deleted the user's object or bound the bent output as a new source.

The motion is read back by evaluating the pose (``scene.frame_set``), as the user sees it.
"""

from __future__ import annotations

import re
from pathlib import Path

import bpy
import numpy as np
import pytest
from bpy_extras import anim_utils

OWNER_KEY = "mocap_path_owner"
FRAMES = range(1, 120, 7)


def import_walk(path: Path):
    assert bpy.ops.mocap_path.import_bvh(filepath=str(path)) == {"FINISHED"}
    ob = bpy.context.active_object
    assert ob.mocap_path.status == "LIVE", ob.mocap_path.status_message
    return ob


def channels(action) -> list[tuple[str, int, str, np.ndarray]]:
    """Every F-curve of the action's first slot: path, index, group and keys, in order."""
    bag = anim_utils.action_get_channelbag_for_slot(action, action.slots[0])
    out = []
    for fcurve in bag.fcurves:
        co = np.empty(2 * len(fcurve.keyframe_points), dtype=np.float32)
        fcurve.keyframe_points.foreach_get("co", co)
        out.append((fcurve.data_path, fcurve.array_index,
                    fcurve.group.name if fcurve.group else "", co))
    return out


def renamed(listed, mapping: dict[str, str]):
    """``channels`` as Blender's rename of the bones in ``mapping`` leaves them."""
    def bone(match):
        return f'pose.bones["{mapping.get(match.group(1), match.group(1))}"]'

    return [(re.sub(r'^pose\.bones\["([^"]*)"\]', bone, path), index,
             mapping.get(group, group), co) for path, index, group, co in listed]


def assert_same_channels(got, expected) -> None:
    assert [c[:3] for c in got] == [c[:3] for c in expected]
    for (path, index, _group, co), (_p, _i, _g, want) in zip(got, expected, strict=True):
        np.testing.assert_array_equal(co, want, err_msg=f"{path}[{index}]")


def root_track(ob, bone: str) -> np.ndarray:
    """World positions (F, 3) of a bone over ``FRAMES``, evaluated."""
    scene = bpy.context.scene
    positions = []
    for frame in FRAMES:
        scene.frame_set(frame)
        positions.append(np.array((ob.matrix_world @ ob.pose.bones[bone].matrix).translation))
    return np.array(positions)


def local_rotation(ob, bone: str) -> np.ndarray:
    """The bone's evaluated pose rotations (F, 4) over ``FRAMES``."""
    scene = bpy.context.scene
    out = []
    for frame in FRAMES:
        scene.frame_set(frame)
        out.append(np.array(ob.pose.bones[bone].matrix_basis.to_quaternion()))
    return np.array(out)


def bend(ob) -> None:
    points = ob.mocap_path.curve.data.splines[0].points
    x, y, z, w = points[-1].co
    points[-1].co = (x + 1.0, y, z, w)
    bpy.context.view_layer.update()


def motion_keys(ob, bone: str) -> np.ndarray:
    output = ob.mocap_path.output_action
    bag = anim_utils.action_get_channelbag_for_slot(output, output.slots[0])
    return np.concatenate([
        np.array([k.co[1] for k in bag.fcurves.find(f'pose.bones["{bone}"].location',
                                                    index=i).keyframe_points])
        for i in range(3)])


def rename(ob, mapping: dict[str, str]) -> None:
    """Rename bones as the user does (each name typed in the Bone properties); the
    viewport updates once afterwards."""
    for old, new in mapping.items():
        ob.data.bones[old].name = new
    bpy.context.view_layer.update()


def active(ob) -> None:
    for other in bpy.context.view_layer.objects:
        other.select_set(other == ob)
    bpy.context.view_layer.objects.active = ob


# ---------------------------------------------------------------------------------------
# Renamed bones
# ---------------------------------------------------------------------------------------


def test_a_renamed_motion_bone_is_followed_live_through_refit_and_remove(
        clean_scene, sample_walk_bvh):
    ob = import_walk(sample_walk_bvh)
    settings = ob.mocap_path
    source = settings.source_action
    before = channels(source)
    moving = root_track(ob, "Hips")  # the unedited path: the source's motion
    rename(ob, {"Hips": "Pelvis"})
    assert settings.status == "LIVE", settings.status_message
    assert settings.fitted_bone == "Pelvis" and settings.bone == "Pelvis"
    # the source's channels resolve again, renamed as Blender renames: keys untouched
    assert_same_channels(channels(source), renamed(before, {"Hips": "Pelvis"}))
    unbent = motion_keys(ob, "Pelvis")
    bend(ob)
    assert settings.status == "LIVE", settings.status_message
    assert not np.array_equal(motion_keys(ob, "Pelvis"), unbent)  # the re-solve runs
    active(ob)
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    assert settings.status == "LIVE" and settings.fitted_bone == "Pelvis"
    assert bpy.ops.mocap_path.remove_path() == {"FINISHED"}
    assert ob.animation_data.action == source
    assert_same_channels(channels(source), renamed(before, {"Hips": "Pelvis"}))
    np.testing.assert_allclose(root_track(ob, "Pelvis"), moving, atol=1e-5)
    assert np.ptp(moving[:, :2], axis=0).max() > 0.5  # the root walks


def test_a_bone_renamed_while_the_source_plays_renames_the_output_alike(
        clean_scene, sample_walk_bvh):
    """The source assigned back by hand: Blender renames its channels, so the output's
    are renamed alike, and Fit Path puts the output back on the renamed rig."""
    ob = import_walk(sample_walk_bvh)
    settings = ob.mocap_path
    bend(ob)
    output = settings.output_action
    bent = channels(output)
    ob.animation_data.action = settings.source_action
    rename(ob, {"Hips": "Pelvis"})
    assert settings.fitted_bone == "Pelvis", settings.status_message
    assert_same_channels(channels(output), renamed(bent, {"Hips": "Pelvis"}))
    active(ob)
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    assert ob.animation_data.action == output and settings.status == "LIVE"
    before = motion_keys(ob, "Pelvis")
    bend(ob)
    assert settings.status == "LIVE", settings.status_message
    assert not np.array_equal(motion_keys(ob, "Pelvis"), before)


def test_renamed_and_swapped_leg_bones_are_followed_in_every_setting(
        clean_scene, sample_walk_bvh):
    """Lock Feet on: contact rows, foot bones and locked leg bones name the feet; a
    swap of the two feet's names (in one step) keeps each foot its own keys."""
    ob = import_walk(sample_walk_bvh)
    settings = ob.mocap_path
    left_foot = local_rotation(ob, "LeftFoot")  # the source's (unlocked, unedited path)
    right_foot = local_rotation(ob, "RightFoot")
    settings.foot_bones = "LeftFoot,RightFoot"
    settings.lock_feet = True
    bend(ob)
    assert settings.status == "LIVE", settings.status_message
    assert {"LeftLeg", "RightFoot"} <= set(settings.locked_bones.split(","))
    rows = [(c.foot, c.frame_start, c.frame_end) for c in settings.contacts]
    source = settings.source_action
    before = channels(source)
    left_shin = ob.data.bones["LeftLeg"]
    # a swap through a spare name, and a rename, all before the viewport updates
    mapping = {"LeftFoot": "RightFoot", "RightFoot": "LeftFoot", "LeftLeg": "shin.L"}
    ob.data.bones["LeftFoot"].name = "swap"
    ob.data.bones["RightFoot"].name = "LeftFoot"
    ob.data.bones["swap"].name = "RightFoot"
    left_shin.name = "shin.L"
    bpy.context.view_layer.update()
    assert settings.status == "LIVE", settings.status_message
    assert settings.foot_bones == "RightFoot,LeftFoot"
    assert [(c.foot, c.frame_start, c.frame_end) for c in settings.contacts] == [
        (mapping[foot], first, last) for foot, first, last in rows]
    assert "shin.L" in settings.locked_bones.split(",")
    assert "LeftLeg" not in settings.locked_bones.split(",")
    assert_same_channels(channels(source), renamed(before, mapping))
    bend(ob)
    assert settings.status == "LIVE", settings.status_message
    active(ob)
    assert bpy.ops.mocap_path.remove_path() == {"FINISHED"}
    # the bone that was LeftFoot (now named RightFoot) plays LeftFoot's keys
    np.testing.assert_allclose(local_rotation(ob, "RightFoot"), left_foot, atol=1e-6)
    np.testing.assert_allclose(local_rotation(ob, "LeftFoot"), right_foot, atol=1e-6)


def test_a_rename_that_cannot_be_told_says_what_to_do_and_remove_still_moves_the_root(
        clean_scene, sample_walk_bvh):
    """A take with channels of a bone the rig lacks ('foot.L'): renaming LeftFoot to that
    name cannot be told from those channels. Broken, saying so; the motion bone's rename
    is followed all the same, so Remove restores a moving root."""
    assert bpy.ops.mocap_path.import_bvh(filepath=str(sample_walk_bvh), fit=False) == {
        "FINISHED"}
    ob = bpy.context.active_object
    take = ob.animation_data.action
    bag = anim_utils.action_get_channelbag_for_slot(take, take.slots[0])
    extra = bag.fcurves.new('pose.bones["foot.L"].location', index=0)
    extra.keyframe_points.insert(1.0, 0.5)
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    settings = ob.mocap_path
    moving = root_track(ob, "Hips")
    before = channels(take)
    rename(ob, {"Hips": "Pelvis", "LeftFoot": "foot.L"})
    assert settings.status == "BROKEN"
    message = settings.status_message
    assert "'LeftFoot'" in message and "cannot be told" in message
    assert "rename it back" in message
    assert settings.fitted_bone == "Pelvis"
    active(ob)
    assert bpy.ops.mocap_path.remove_path() == {"FINISHED"}
    assert ob.animation_data.action == take and not settings.is_bound
    # the certain rename is made, the unclear one left: keys untouched either way
    assert_same_channels(channels(take), renamed(before, {"Hips": "Pelvis"}))
    np.testing.assert_allclose(root_track(ob, "Pelvis"), moving, atol=1e-5)


def test_a_rename_with_no_record_says_rename_it_back_and_then_is_live(
        clean_scene, sample_walk_bvh):
    """Renamed while the armature played neither action: nothing tells the new name."""
    ob = import_walk(sample_walk_bvh)
    settings = ob.mocap_path
    output = settings.output_action
    ob.animation_data.action = None
    rename(ob, {"Hips": "Pelvis"})
    bend(ob)
    assert settings.status == "BROKEN"
    assert "rename it back to 'Hips'" in settings.status_message
    assert "bpy_prop_collection" not in settings.status_message
    active(ob)
    with pytest.raises(RuntimeError, match="rename it back to 'Hips'"):
        bpy.ops.mocap_path.fit_path()
    rename(ob, {"Pelvis": "Hips"})
    assert settings.status == "LIVE", settings.status_message
    ob.animation_data.action = output
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}


# ---------------------------------------------------------------------------------------
# The path curve converted to a mesh
# ---------------------------------------------------------------------------------------


def convert_to_mesh(curve_object) -> None:
    """Object > Convert > Mesh, as in the viewport: the object stays, its type changes."""
    active(curve_object)
    assert bpy.ops.object.convert(target="MESH") == {"FINISHED"}
    bpy.context.view_layer.update()
    assert curve_object.type == "MESH"


def test_a_path_converted_to_a_mesh_breaks_and_remove_leaves_the_mesh(
        clean_scene, sample_walk_bvh):
    ob = import_walk(sample_walk_bvh)
    settings = ob.mocap_path
    source = settings.source_action
    moving = root_track(ob, "Hips")
    path = settings.curve
    name = path.name
    convert_to_mesh(path)
    assert settings.status == "BROKEN"
    assert "mesh" in settings.status_message and "Remove Path" in settings.status_message
    active(ob)
    with pytest.raises(RuntimeError, match="mesh"):
        bpy.ops.mocap_path.reset_path()
    assert bpy.ops.mocap_path.remove_path() == {"FINISHED"}
    assert name in bpy.data.objects and bpy.data.objects[name].type == "MESH"
    assert OWNER_KEY not in bpy.data.objects[name]
    assert {o.name for o in bpy.data.objects} == {ob.name, name}  # the ghost went
    # (the converted curve's data is left orphaned by Blender's Convert itself)
    assert all(curve.users == 0 for curve in bpy.data.curves)
    assert [a.name for a in bpy.data.actions] == [source.name]
    assert ob.animation_data.action == source and not settings.is_bound
    assert settings.status == "NONE"
    np.testing.assert_allclose(root_track(ob, "Hips"), moving, atol=1e-5)
    assert not bpy.ops.mocap_path.remove_path.poll()  # nothing left to remove: mesh kept


def test_fit_path_after_a_conversion_makes_a_new_curve_and_leaves_the_mesh(
        clean_scene, sample_walk_bvh):
    ob = import_walk(sample_walk_bvh)
    settings = ob.mocap_path
    path = settings.curve
    ghost = settings.ghost
    convert_to_mesh(path)
    active(ob)
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    assert settings.status == "LIVE", settings.status_message
    assert settings.curve is not None and settings.curve != path
    assert settings.curve.type == "CURVE" and settings.ghost == ghost
    assert path.type == "MESH" and path.name in bpy.data.objects and OWNER_KEY not in path
    before = motion_keys(ob, "Hips")
    bend(ob)
    assert settings.status == "LIVE" and not np.array_equal(motion_keys(ob, "Hips"), before)
    path.location.x += 1.0  # the user's mesh now: moving it moves nothing
    bpy.context.view_layer.update()
    assert settings.status == "LIVE"


# ---------------------------------------------------------------------------------------
# The source action deleted
# ---------------------------------------------------------------------------------------


def test_a_deleted_source_breaks_fit_refuses_and_remove_keeps_the_bent_motion(
        clean_scene, sample_walk_bvh):
    ob = import_walk(sample_walk_bvh)
    settings = ob.mocap_path
    bend(ob)
    output = settings.output_action
    bent = channels(output)
    bent_track = root_track(ob, "Hips")
    path, ghost = settings.curve, settings.ghost
    ours = (path.name, ghost.name)
    bpy.data.actions.remove(settings.source_action)
    bpy.context.view_layer.update()
    assert settings.status == "BROKEN"
    message = settings.status_message
    assert "source action was deleted" in message and "Undo" in message
    assert "Remove Path" in message
    bend(ob)  # a drag now: still broken, nothing written
    assert settings.status == "BROKEN" and settings.status_message == message
    assert_same_channels(channels(output), bent)
    active(ob)
    with pytest.raises(RuntimeError, match="does not bind the bent output"):
        bpy.ops.mocap_path.fit_path()
    assert settings.output_action == output and settings.curve == path
    assert settings.source_action is None and len(bpy.data.actions) == 1
    with pytest.raises(RuntimeError, match="source action was deleted"):
        bpy.ops.mocap_path.bake()
    assert len(bpy.data.actions) == 1  # no baked copy half-made
    assert bpy.ops.mocap_path.remove_path() == {"FINISHED"}
    assert not set(ours) & {o.name for o in bpy.data.objects}
    assert [o.name for o in bpy.data.objects] == [ob.name] and len(bpy.data.curves) == 0
    assert not settings.is_bound and settings.status == "NONE"
    assert ob.animation_data.action == output  # the bent motion, kept
    assert_same_channels(channels(output), bent)
    np.testing.assert_allclose(root_track(ob, "Hips"), bent_track, atol=1e-6)
    # now an ordinary take: Fit Path binds it
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    assert settings.source_action == output and settings.status == "LIVE"
