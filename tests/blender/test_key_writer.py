"""The bulk key writer behind every re-solve: skipped channels, forced rewrites, handles."""

from pathlib import Path

import bpy
import numpy as np
import pytest
from bpy_extras import anim_utils


@pytest.fixture
def io(clean_scene, addon):
    return addon.module().blender.io


def output_bag(ob):
    action = ob.mocap_path.output_action
    return anim_utils.action_get_channelbag_for_slot(action, ob.animation_data.action_slot)


def values(fcurve) -> np.ndarray:
    co = np.empty(2 * len(fcurve.keyframe_points), dtype=np.float32)
    fcurve.keyframe_points.foreach_get("co", co)
    return co[1::2]


def handle_types(fcurve) -> set[str]:
    return {key.handle_left_type for key in fcurve.keyframe_points} | {
        key.handle_right_type for key in fcurve.keyframe_points}


def import_walk(path: Path):
    assert bpy.ops.mocap_path.import_bvh(filepath=str(path)) == {"FINISHED"}
    ob = bpy.context.active_object
    assert ob.mocap_path.status == "LIVE", ob.mocap_path.status_message
    return ob


def test_same_values_are_not_rewritten_until_forgotten(io, sample_walk_bvh):
    ob = import_walk(sample_walk_bvh)
    bag = output_bag(ob)
    path = 'pose.bones["Hips"].location'
    fcurve = bag.fcurves.find(path, index=2)
    frames = np.arange(1.0, len(fcurve.keyframe_points) + 1.0)
    wanted = np.linspace(0.0, 1.0, len(frames))
    writer = io.KeyWriter()
    writer.write(bag, path, 2, "Hips", frames, wanted)
    assert np.allclose(values(fcurve), wanted, atol=1e-6)
    fcurve.keyframe_points[3].co.y = 9.0  # someone else changes a key
    writer.write(bag, path, 2, "Hips", frames, wanted)
    assert fcurve.keyframe_points[3].co.y == 9.0  # unchanged values: left alone
    writer.write(bag, path, 2, "Hips", frames, wanted + 1.0)
    assert np.allclose(values(fcurve), wanted + 1.0, atol=1e-6)  # new values: written
    fcurve.keyframe_points[3].co.y = 9.0
    writer.forget('pose.bones["Hips"]')
    writer.write(bag, path, 2, "Hips", frames, wanted + 1.0)
    assert np.allclose(values(fcurve), wanted + 1.0, atol=1e-6)


def test_eased_keys_keep_their_handles_and_extrapolation(io, sample_walk_bvh):
    """An eased (Sine) end key takes linear extrapolation's slope from its handle: a
    curve with any non-linear key keeps its handles, and so its values outside the keys."""
    ob = import_walk(sample_walk_bvh)
    bag = output_bag(ob)
    frames = np.arange(1.0, 11.0)
    fcurve = bag.fcurves.new('pose.bones["Hips"].scale', index=2)
    fcurve.keyframe_points.add(len(frames))
    values = 1.0 + 0.1 * np.sin(frames)
    for key, frame, value in zip(fcurve.keyframe_points, frames, values, strict=True):
        key.co = (frame, value)
        key.interpolation = "SINE"
    fcurve.extrapolation = "LINEAR"
    fcurve.update()
    outside = [-5.0, 0.0, 12.0, 20.0]
    before = [fcurve.evaluate(f) for f in outside]
    io.KeyWriter().write(bag, 'pose.bones["Hips"].scale', 2, "Hips", frames, values)
    assert handle_types(fcurve) == {"AUTO_CLAMPED"}
    assert np.allclose([fcurve.evaluate(f) for f in outside], before, atol=1e-6)


def test_a_deleted_channel_is_written_again(io, sample_walk_bvh):
    ob = import_walk(sample_walk_bvh)
    bag = output_bag(ob)
    path = 'pose.bones["Hips"].location'
    frames = np.arange(1.0, 21.0)
    writer = io.KeyWriter()
    writer.write(bag, path, 2, "Hips", frames, np.zeros(len(frames)))
    bag.fcurves.remove(bag.fcurves.find(path, index=2))
    writer.write(bag, path, 2, "Hips", frames, np.zeros(len(frames)))
    fcurve = bag.fcurves.find(path, index=2)
    assert fcurve is not None and len(fcurve.keyframe_points) == len(frames)
    assert fcurve.group is not None and fcurve.group.name == "Hips"  # in the bone's group


def test_linear_keys_get_vector_handles_bezier_keys_keep_theirs(io, sample_walk_bvh):
    ob = import_walk(sample_walk_bvh)
    bag = output_bag(ob)
    frames = np.arange(1.0, 11.0)
    linear = bag.fcurves.new('pose.bones["Hips"].scale', index=0)
    bezier = bag.fcurves.new('pose.bones["Hips"].scale', index=1)
    for fcurve, interpolation in ((linear, "LINEAR"), (bezier, "BEZIER")):
        fcurve.keyframe_points.add(len(frames))
        for key, frame in zip(fcurve.keyframe_points, frames, strict=True):
            key.co = (frame, 1.0)
            key.interpolation = interpolation
            key.handle_left_type = key.handle_right_type = "AUTO_CLAMPED"
    writer = io.KeyWriter()
    for index in range(2):
        writer.write(bag, 'pose.bones["Hips"].scale', index, "Hips", frames,
                     1.0 + 0.1 * np.sin(frames))
    assert handle_types(linear) == {"VECTOR"}
    assert handle_types(bezier) == {"AUTO_CLAMPED"}
    # the Bezier curve still passes through every key, its handles recomputed
    assert np.allclose([bezier.evaluate(f) for f in frames], 1.0 + 0.1 * np.sin(frames),
                       atol=1e-6)


def test_a_forced_resolve_rewrites_what_a_drag_would_skip(io, sample_walk_bvh):
    """Panel changes force every channel out again, whatever the last drag wrote."""
    ob = import_walk(sample_walk_bvh)
    settings = ob.mocap_path
    points = settings.curve.data.splines[0].points
    x, y, z, w = points[-1].co
    points[-1].co = (x + 0.5, y + 0.5, z, w)  # sideways: the height channel stays
    bpy.context.view_layer.update()
    fcurves = [fc for fc in output_bag(ob).fcurves if fc.data_path.startswith('pose.bones["Hips"]')
               and not fc.data_path.endswith("scale")]
    solved = [values(fc).copy() for fc in fcurves]
    for fcurve in fcurves:
        fcurve.keyframe_points[5].co.y += 3.0  # the animator edits the output by hand
    settings.progress = settings.progress  # a panel edit (same value): forced re-solve
    for fcurve, wanted in zip(fcurves, solved, strict=True):
        assert np.allclose(values(fcurve), wanted, atol=1e-5), fcurve.data_path


@pytest.mark.parametrize("order", ["XYZ", "ZYX"])
def test_leg_keys_near_gimbal_lock_from_slightly_skewed_bases(io, sample_walk_bvh, order):
    """Lock Feet's foot bases carry float32 rest matrices (about 1e-7 off orthonormal):
    near gimbal lock the keys written from them must still give the rotation."""
    from core import rotations

    ob = import_walk(sample_walk_bvh)
    bone = "LeftFoot"
    ob.pose.bones[bone].rotation_mode = order
    bag = output_bag(ob)
    keys = io.rotation_keys(ob, bag, bone) if bag.fcurves.find(
        io.bone_path(bone, "rotation_euler"), index=0) else None
    if keys is None:
        pytest.skip("the sample's foot has no Euler keys")
    count = len(keys[0]) // 2
    rng = np.random.default_rng(5)
    indices = np.arange(0, count, 7)
    middle = "XYZ".index(order[1])
    angles = rng.uniform(-np.pi, np.pi, (len(indices), 3))
    angles[:, middle] = np.pi / 2 - rng.choice([1e-3, 1e-4, 1e-5, 3e-6], len(indices))
    wanted = rotations.euler_to_matrix(angles, order)
    basis = np.zeros((len(indices), 4, 4))
    basis[:, :3, :3] = wanted + rng.normal(scale=1e-7, size=wanted.shape)
    basis[:, 3, 3] = 1.0
    io.write_rotation_frames(ob, bag, {bone: (indices, basis)}, {bone: keys})
    written = np.stack([values(bag.fcurves.find(io.bone_path(bone, "rotation_euler"),
                                                  index=axis))[indices] for axis in range(3)],
                       axis=1).astype(float)
    got = rotations.euler_to_matrix(written, order)
    angle = np.arccos(np.clip((np.einsum("nij,nij->n", got, wanted) - 1.0) / 2.0, -1.0, 1.0))
    assert np.degrees(angle).max() < 0.01  # float32 keys; a direct split errs by degrees
