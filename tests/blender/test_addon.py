"""The add-on end to end in real bpy: import, bind, live edits, undo, save, bake, remove.

Every test starts from ``clean_scene`` (factory-empty file, the add-on enabled as the
extension ``bl_ext.mocap_dev.mocap_path``) and drives it through ``bpy.ops`` the way a
user would. The motion is read back by evaluating the pose (``scene.frame_set`` and
``ob.matrix_world @ pose_bone.matrix``), not through the add-on's own F-curve readers.

Clips: ``cmu_02_01_walk_straight.bvh`` from ../shared/mocap when present, else the
procedural walk of ``core.sample_clip`` (the tests that need a particular real clip skip
without the shared data).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np
import pytest
from bpy_extras import anim_utils

SHARED_MOCAP_DIR = Path(__file__).resolve().parents[2].parent / "shared" / "mocap"
WALK_CLIP = "cmu_02_01_walk_straight.bvh"
OPS = ("fit_path", "reset_path", "bake", "remove_path")
PATH_OPS = ("reset_path", "bake", "remove_path")  # need a binding


# ---------------------------------------------------------------------------------------
# Clips and fixtures
# ---------------------------------------------------------------------------------------


def _write_generated_walk(path: Path) -> Path:
    try:
        from core.bvh import write_bvh
        from core.sample_clip import make_walk_clip
    except ImportError as error:  # the generator is optional for these tests
        pytest.skip(f"core.sample_clip not usable: {error}")
    write_bvh(path, make_walk_clip())
    return path


@pytest.fixture(scope="session")
def generated_bvh(tmp_path_factory) -> Path:
    """The procedural walk (19 joints, Hips root, cm, 30 fps) written once per session."""
    return _write_generated_walk(tmp_path_factory.mktemp("clips") / "generated_walk.bvh")


@pytest.fixture(scope="session")
def walk_bvh(tmp_path_factory) -> Path:
    """A short real walk (CMU 02_01, 344 frames) or, without the shared data, the generated one."""
    real = SHARED_MOCAP_DIR / WALK_CLIP
    if real.is_file():
        return real
    return _write_generated_walk(tmp_path_factory.mktemp("fallback") / "generated_walk.bvh")


@pytest.fixture
def mp(clean_scene, addon):
    """The add-on package (``blender.solver``, ``blender.handlers``, ``operators`` ...)."""
    return addon.module()


@dataclass
class Bound:
    """An armature bound through Fit Path, with what it looked like before."""

    name: str
    bone: str
    slot: str
    source_name: str
    source_keys: dict  # every F-curve of the source action, snapshot before Fit Path
    frames: np.ndarray  # every keyed frame of the clip
    leg: float  # a leg length in world units (tolerance scale)

    @property
    def ob(self):
        return bpy.data.objects[self.name]  # looked up again: undo and reload replace it

    @property
    def settings(self):
        return self.ob.mocap_path

    @property
    def curve(self):
        return self.settings.curve

    @property
    def fitted_frames(self) -> np.ndarray:
        s = self.settings
        inside = (self.frames >= s.fitted_frame_start) & (self.frames <= s.fitted_frame_end)
        return self.frames[inside]


def import_bvh(path: Path, fit: bool = True):
    """``mocap_path.import_bvh`` as the user runs it; returns the new armature."""
    assert bpy.ops.mocap_path.import_bvh(filepath=str(path), fit=fit) == {"FINISHED"}
    ob = bpy.context.active_object
    assert ob is not None and ob.type == "ARMATURE"
    return ob


def bind(ob) -> Bound:
    """Snapshot the source action, run Fit Path on ``ob``, return the :class:`Bound`."""
    adt = ob.animation_data
    source, slot = adt.action, adt.action_slot.identifier
    keys = action_keys(source, slot)
    bpy.context.view_layer.objects.active = ob
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    settings = ob.mocap_path
    assert settings.status == "LIVE", settings.status_message
    bone = settings.bone
    first, last = source.frame_range
    return Bound(
        ob.name, bone, slot, source.name, keys, np.arange(round(first), round(last) + 1),
        leg_length(ob, bone),
    )


@pytest.fixture
def bound(clean_scene, walk_bvh) -> Bound:
    """The walk imported without a path, then bound with Fit Path."""
    return bind(import_bvh(walk_bvh, fit=False))


# ---------------------------------------------------------------------------------------
# Reading Blender state
# ---------------------------------------------------------------------------------------


def fcurve_keys(fcurve) -> np.ndarray:
    """Everything about the keys of one F-curve: co, both handles, interpolation."""
    points = fcurve.keyframe_points
    parts = []
    for attribute in ("co", "handle_left", "handle_right"):
        values = np.empty(2 * len(points), dtype=np.float32)
        points.foreach_get(attribute, values)
        parts.append(values)
    interpolation = np.empty(len(points), dtype=np.int32)
    points.foreach_get("interpolation", interpolation)
    parts.append(interpolation.astype(np.float32))
    return np.concatenate(parts)


def action_keys(action, slot_identifier: str) -> dict[tuple[str, int], np.ndarray]:
    """(data_path, index) -> keys, for every F-curve of the action's slot."""
    bag = anim_utils.action_get_channelbag_for_slot(action, action.slots[slot_identifier])
    assert bag is not None, f"{action.name} has no channelbag for {slot_identifier}"
    return {(fc.data_path, fc.array_index): fcurve_keys(fc) for fc in bag.fcurves}


def changed_channels(before: dict, after: dict) -> set[tuple[str, int]]:
    assert set(before) == set(after), "F-curves were added or removed"
    return {key for key in before if not np.array_equal(before[key], after[key])}


def motion_channels(bone: str) -> set[str]:
    return {
        f'pose.bones["{bone}"].{prop}'
        for prop in ("location", "rotation_euler", "rotation_quaternion")
    }


def all_action_keys() -> dict:
    """Every F-curve of every slot of every action in the file."""
    out = {}
    for action in bpy.data.actions:
        for slot in action.slots:
            for (path, index), keys in action_keys(action, slot.identifier).items():
                out[(action.name, slot.identifier, path, index)] = keys
    return out


def bone_world(ob, bone: str, frames) -> tuple[np.ndarray, np.ndarray]:
    """World positions (N, 3) and rotations (N, 3, 3) of a bone, by evaluating the pose."""
    scene = bpy.context.scene
    positions, rotations = [], []
    for frame in frames:
        scene.frame_set(int(frame))
        matrix = np.array(ob.matrix_world @ ob.pose.bones[bone].matrix)
        positions.append(matrix[:3, 3])
        rotation = matrix[:3, :3]
        rotations.append(rotation / np.linalg.norm(rotation, axis=0))
    return np.array(positions), np.array(rotations)


def leg_length(ob, bone: str) -> float:
    """Rest height of the motion bone above the lowest joint, in world units."""
    bones = ob.data.bones
    lowest = min(min(b.head_local.z, b.tail_local.z) for b in bones)
    return (bones[bone].head_local.z - lowest) * min(ob.matrix_world.to_scale())


def datablock_names() -> dict[str, set[str]]:
    return {
        kind: {d.name for d in getattr(bpy.data, kind)}
        for kind in ("objects", "actions", "curves", "armatures", "collections")
    }


def nurbs_points(curve_object) -> np.ndarray:
    points = curve_object.data.splines[0].points
    flat = np.empty(4 * len(points), dtype=np.float32)
    points.foreach_get("co", flat)
    return flat.reshape(-1, 4).astype(float)


def move_point(curve_object, index: int, delta) -> None:
    """Drag one control point by ``delta`` (curve local = world: the curve is at identity)."""
    point = curve_object.data.splines[0].points[index]
    x, y, z, w = point.co
    point.co = (x + delta[0], y + delta[1], z + delta[2], w)
    bpy.context.view_layer.update()  # what the viewport does after a drag step


def bend(curve_object, delta) -> None:
    """Bend the second half of the path: the last point moves by ``delta``, the others by
    ``delta * t**2`` with t rising from 0 at the middle point to 1 at the end."""
    points = curve_object.data.splines[0].points
    count = len(points)
    for i, point in enumerate(points):
        x, y, z, w = point.co
        weight = max(0.0, 2.0 * i / (count - 1) - 1.0) ** 2
        point.co = (x + weight * delta[0], y + weight * delta[1], z + weight * delta[2], w)
    bpy.context.view_layer.update()


def sideways(curve_object) -> np.ndarray:
    """Unit horizontal vector across the last span of the control polygon."""
    points = nurbs_points(curve_object)
    along = points[-1, :2] - points[-2, :2]
    along /= np.linalg.norm(along)
    return np.array([-along[1], along[0], 0.0])


def project_on_path(curve, positions: np.ndarray, samples: int = 4000):
    """Arc length (N,) and horizontal distance (N,) of each position's nearest path point."""
    polyline = curve.evaluate(np.linspace(0.0, 1.0, samples), derivatives=0)[0][:, :2]
    segments = np.diff(polyline, axis=0)
    lengths = np.linalg.norm(segments, axis=1)
    cumulative = np.concatenate(([0.0], np.cumsum(lengths)))
    offset = positions[:, None, :2] - polyline[None, :-1]
    t = np.clip(np.sum(offset * segments, axis=2) / np.sum(segments**2, axis=1), 0.0, 1.0)
    distance = np.linalg.norm(offset - t[..., None] * segments, axis=2)
    nearest = np.argmin(distance, axis=1)
    rows = np.arange(len(positions))
    return cumulative[nearest] + t[rows, nearest] * lengths[nearest], distance[rows, nearest]


def ops_call(name: str, **kwargs):
    """Run ``bpy.ops.mocap_path.<name>``; an ERROR report comes back as RuntimeError."""
    return getattr(bpy.ops.mocap_path, name)(**kwargs)


def assert_error(name: str, match: str, **kwargs) -> None:
    """The operator reports an error (bpy raises it as RuntimeError 'Error: ...')."""
    with pytest.raises(RuntimeError, match=match) as info:
        ops_call(name, **kwargs)
    assert str(info.value).startswith("Error:"), info.value


def assert_poll_fails(name: str, message: str) -> None:
    operator = getattr(bpy.ops.mocap_path, name)
    assert not operator.poll(), f"{name}.poll() passed"
    with pytest.raises(RuntimeError, match=r"\.poll\(\)") as info:
        operator()
    assert message in str(info.value), f"{name}: {info.value}"


class ReportSink:
    """Stands in for the operator instance only to collect ``self.report()`` calls.

    bpy turns an ERROR report into a RuntimeError and drops the return value, so the
    real ``execute`` is called on this sink to see that it returns CANCELLED.
    """

    def __init__(self, **properties):
        self.reports: list[tuple[set[str], str]] = []
        self.__dict__.update(properties)

    def report(self, kind, message) -> None:
        self.reports.append((set(kind), message))


# ---------------------------------------------------------------------------------------
# Import BVH and the binding it makes
# ---------------------------------------------------------------------------------------


def _assert_binding(ob, source_name: str, bone: str) -> None:
    settings = ob.mocap_path
    assert settings.status == "LIVE", settings.status_message
    assert settings.is_bound
    assert settings.bone == bone
    curve, ghost = settings.curve, settings.ghost
    assert curve is not None and ghost is not None and curve != ghost
    assert curve.type == "CURVE" and ghost.type == "CURVE"
    assert curve.name.startswith(ob.name)
    assert ghost.name.startswith(ob.name)
    spline = curve.data.splines[0]
    assert len(curve.data.splines) == 1
    assert spline.type == "NURBS" and spline.use_endpoint_u
    assert np.allclose(np.array(curve.matrix_world), np.eye(4))
    assert set(curve.users_collection) == set(ob.users_collection)
    assert set(ghost.users_collection) == set(ob.users_collection)
    assert ghost.hide_select
    assert ghost.data != curve.data
    assert np.allclose(nurbs_points(ghost), nurbs_points(curve))
    # actions: the output is assigned, the source kept aside with a fake user
    source, output = settings.source_action, settings.output_action
    assert source.name == source_name
    assert output is not None and output != source
    assert ob.animation_data.action == output
    assert ob.animation_data.action_slot.identifier == settings.source_slot
    assert source.use_fake_user
    assert settings.fit_rms >= 0.0 and settings.original_length > 0.0


def test_import_cmu_clip_binds(clean_scene, shared_clip):
    path = shared_clip(WALK_CLIP)
    # import into a collection of its own: the path must land next to the armature
    collection = bpy.data.collections.new("Mocap")
    clean_scene.collection.children.link(collection)
    bpy.context.view_layer.active_layer_collection = (
        bpy.context.view_layer.layer_collection.children["Mocap"]
    )
    ob = import_bvh(path)
    assert list(ob.users_collection) == [collection]
    _assert_binding(ob, path.stem, "Hips")
    settings = ob.mocap_path
    assert settings.curve.name == f"{ob.name}_path"
    assert settings.fitted_frame_start == 2  # frame 1 is a T-pose: left out of the fit
    assert settings.fitted_frame_end == 344
    assert clean_scene.render.fps == 120 and clean_scene.render.fps_base == 1.0
    assert (clean_scene.frame_start, clean_scene.frame_end) == (1, 344)

    # the source action is untouched: equal to a second import of the same file
    source = settings.source_action
    fresh = import_bvh(path, fit=False)
    theirs = action_keys(fresh.animation_data.action, fresh.animation_data.action_slot.identifier)
    ours = action_keys(source, settings.source_slot)
    assert not changed_channels(theirs, ours)
    assert not fresh.mocap_path.is_bound


def test_import_bandai_finds_hips_under_static_root(clean_scene, shared_clip):
    path = shared_clip("bandai2_walk_turn_left_normal_007.bvh")
    ob = import_bvh(path)
    settings = ob.mocap_path
    assert ob.data.bones["Hips"].parent.name == "joint_Root"
    _assert_binding(ob, path.stem, "Hips")
    assert settings.fitted_frame_start == 1  # no T-pose in this clip
    # everything but the motion bone's channels is the source's, the static root included
    output = action_keys(settings.output_action, settings.source_slot)
    source = action_keys(settings.source_action, settings.source_slot)
    changed = changed_channels(source, output)
    assert {path for path, _ in changed} <= motion_channels("Hips")


def test_import_generated_clip_binds(clean_scene, generated_bvh):
    ob = import_bvh(generated_bvh)
    _assert_binding(ob, generated_bvh.stem, "Hips")
    assert clean_scene.render.fps == 30


# ---------------------------------------------------------------------------------------
# Live edits
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("edit", ["end_point", "bend"])
@pytest.mark.parametrize("progress", ["PROJECTED", "ARC_LENGTH"])
def test_dragging_the_end_moves_motion_bone(bound, mp, progress, edit):
    settings = bound.settings
    settings.progress = progress
    frames = bound.fitted_frames
    before, _ = bone_world(bound.ob, bound.bone, frames)
    original = mp.blender.io.read_curve(bound.curve)
    shift = 0.3 * settings.original_length
    delta = shift * sideways(bound.curve)
    if edit == "end_point":
        move_point(bound.curve, -1, delta)  # points[-1].co = ..., then an update
    else:
        bend(bound.curve, delta)
    assert settings.status == "LIVE", settings.status_message
    after, _ = bone_world(bound.ob, bound.bone, frames)
    edited = mp.blender.io.read_curve(bound.curve)
    end_before = original.evaluate(np.array([1.0]), derivatives=0)[0][0]
    end_after = edited.evaluate(np.array([1.0]), derivatives=0)[0][0]
    assert np.linalg.norm(end_after - end_before) == pytest.approx(shift, rel=1e-5)

    # the last fitted frame sits as near the new end as it sat near the old one, plus
    # the length the path gained (progress keeps the distance along the path)
    gained = settings.edited_length - settings.original_length
    assert gained > 0.0
    near_before = np.linalg.norm(before[-1, :2] - end_before[:2])
    near_after = np.linalg.norm(after[-1, :2] - end_after[:2])
    assert near_after <= near_before + gained + 0.02 * settings.original_length
    assert near_after < np.linalg.norm(before[-1, :2] - end_after[:2])  # it went along
    if edit == "bend":  # a smooth bend gains little length: the root goes most of the way
        assert np.linalg.norm(after[-1] - before[-1]) > 0.5 * shift

    # the speed along the path is kept: each frame is as far along the new path as it
    # was along the old one, and as far to the side
    along_before, side_before = project_on_path(original, before)
    along_after, side_after = project_on_path(edited, after)
    assert np.abs(along_after - along_before).max() < 0.01 * settings.original_length
    assert np.abs(side_after - side_before).max() < 0.01 * settings.original_length
    # the first frame is (almost) where it was: the start of the path did not move
    assert np.linalg.norm(after[0] - before[0]) < 0.01 * shift

    # only the motion bone's channels were rewritten; all others equal the source
    output = action_keys(settings.output_action, bound.slot)
    changed = changed_channels(bound.source_keys, output)
    assert (f'pose.bones["{bound.bone}"].location', 0) in changed
    assert {path for path, _ in changed} <= motion_channels(bound.bone)
    # and the source action is still the snapshot
    assert not changed_channels(bound.source_keys, action_keys(settings.source_action, bound.slot))


# 90 degrees turns CMU's T-pose frame to ZYX gimbal lock (bone Y is world up): the
# Euler keys written there must still give the rotation.
@pytest.mark.parametrize("degrees", [70.0, 90.0, -135.0])
def test_moving_curve_object_moves_motion_rigidly(bound, degrees):
    before, rot_before = bone_world(bound.ob, bound.bone, bound.frames)
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # about Z
    offset = np.array([2.0, -1.0, 0.0])
    matrix = np.eye(4)
    matrix[:3, :3], matrix[:3, 3] = rotation, offset
    bound.curve.matrix_world = matrix.T.tolist()  # mathutils takes rows
    bpy.context.view_layer.update()
    after, rot_after = bone_world(bound.ob, bound.bone, bound.frames)
    expected = before @ rotation.T + offset
    assert np.abs(after - expected).max() < 1e-4 * bound.leg
    assert np.abs(rot_after - rotation @ rot_before).max() < 1e-4


def test_fit_twice_refits_in_place(bound):
    names = datablock_names()
    curve_name, ghost_name = bound.curve.name, bound.settings.ghost.name
    output_name = bound.settings.output_action.name
    fitted = nurbs_points(bound.curve)
    move_point(bound.curve, 1, (0.5, 0.5, 0.0))
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    assert bpy.ops.mocap_path.fit_path() == {"FINISHED"}
    settings = bound.settings
    assert datablock_names() == names  # one curve, one ghost, one output, no orphans
    assert all(curve.users for curve in bpy.data.curves)
    assert (settings.curve.name, settings.ghost.name) == (curve_name, ghost_name)
    assert settings.output_action.name == output_name
    assert bound.ob.animation_data.action == settings.output_action
    assert np.allclose(nurbs_points(settings.curve), fitted, atol=1e-6)  # the refit path
    assert settings.status == "LIVE"
    # the refit binding is live: an edit still moves the motion bone
    before, _ = bone_world(bound.ob, bound.bone, bound.fitted_frames[-1:])
    move_point(settings.curve, -1, 0.5 * sideways(settings.curve))
    after, _ = bone_world(bound.ob, bound.bone, bound.fitted_frames[-1:])
    assert np.linalg.norm(after - before) > 0.2


def test_progress_and_orientation_resolve_live(bound):
    settings = bound.settings
    frames = bound.fitted_frames
    # a sloped, bent path: TANGENT then pitches the character, HEADING does not
    move_point(bound.curve, 1, 0.2 * settings.original_length * sideways(bound.curve))
    move_point(bound.curve, -1, (0.0, 0.0, 0.3 * settings.original_length))
    base, base_rot = bone_world(bound.ob, bound.bone, frames)
    results = {}
    for prop, value in (("progress", "ARC_LENGTH"), ("progress", "TIME"),
                        ("orientation", "TANGENT")):
        setattr(settings, prop, value)  # what the panel's dropdown does: no update() call
        results[value] = bone_world(bound.ob, bound.bone, frames)
        assert settings.status == "LIVE", settings.status_message
        setattr(settings, prop, {"progress": "PROJECTED", "orientation": "HEADING"}[prop])
        back, back_rot = bone_world(bound.ob, bound.bone, frames)
        assert np.abs(back - base).max() < 1e-6 * bound.leg, f"{value}: not re-solved back"
        assert np.abs(back_rot - base_rot).max() < 1e-5
    assert np.abs(results["ARC_LENGTH"][0] - base).max() > 1e-5 * bound.leg
    assert np.abs(results["TIME"][0] - base).max() > 1e-2 * bound.leg  # path got longer
    assert np.abs(results["TANGENT"][1] - base_rot).max() > 1e-2  # pitched


# ---------------------------------------------------------------------------------------
# Remove, bake, a deleted curve
# ---------------------------------------------------------------------------------------


def _assert_source_restored(bound: Bound, had_fake_user: bool = False) -> None:
    ob = bound.ob
    source = bpy.data.actions[bound.source_name]
    assert ob.animation_data.action == source
    assert ob.animation_data.action_slot.identifier == bound.slot
    assert not changed_channels(bound.source_keys, action_keys(source, bound.slot))
    assert source.use_fake_user == had_fake_user
    settings = ob.mocap_path
    assert not settings.is_bound
    assert settings.curve is None and settings.ghost is None and settings.output_action is None
    assert settings.status == "NONE" and settings.status_message == ""
    assert len(settings.original_points) == 0


@pytest.mark.parametrize("had_fake_user", [False, True])
def test_remove_path_restores_source_exactly(clean_scene, walk_bvh, had_fake_user):
    ob = import_bvh(walk_bvh, fit=False)
    ob.animation_data.action.use_fake_user = had_fake_user
    names_before_fit = datablock_names()
    bone = _find_root(ob)
    first, last = ob.animation_data.action.frame_range
    some_frames = [round(first), round((first + last) / 2), round(last)]
    source_pose = bone_world(ob, bone, some_frames)
    bound = bind(ob)
    move_point(bound.curve, -1, 0.5 * sideways(bound.curve))
    move_point(bound.curve, 1, (0.3, 0.0, 0.0))
    assert bpy.ops.mocap_path.remove_path() == {"FINISHED"}
    _assert_source_restored(bound, had_fake_user)
    assert datablock_names() == names_before_fit  # curve, ghost and output are gone
    assert len(bpy.data.curves) == 0  # no orphan curve data
    # and the pose is the source's again
    restored = bone_world(bound.ob, bone, some_frames)
    assert np.array_equal(restored[0], source_pose[0])
    assert np.array_equal(restored[1], source_pose[1])


def test_bake_keeping_the_binding(bound):
    settings = bound.settings
    move_point(bound.curve, -1, 0.5 * sideways(bound.curve))
    edited = action_keys(settings.output_action, bound.slot)
    actions = set(bpy.data.actions)
    assert bpy.ops.mocap_path.bake(keep_binding=True) == {"FINISHED"}
    (baked,) = set(bpy.data.actions) - actions
    assert baked.name == f"{bound.source_name}_baked"
    assert baked.use_fake_user
    assert not changed_channels(edited, action_keys(baked, bound.slot))
    assert settings.status == "LIVE" and bound.ob.animation_data.action == settings.output_action
    # the bake is standalone: further edits change the output, not the bake
    move_point(bound.curve, -1, -1.0 * sideways(bound.curve))
    assert changed_channels(edited, action_keys(settings.output_action, bound.slot))
    assert not changed_channels(edited, action_keys(baked, bound.slot))


def test_bake_dropping_the_binding(bound):
    move_point(bound.curve, -1, 0.5 * sideways(bound.curve))
    edited, edited_rot = bone_world(bound.ob, bound.bone, bound.frames)
    names = datablock_names()
    assert bpy.ops.mocap_path.bake(keep_binding=False) == {"FINISHED"}
    ob, settings = bound.ob, bound.settings
    assert not settings.is_bound and settings.curve is None and settings.output_action is None
    baked = ob.animation_data.action
    assert baked.name == f"{bound.source_name}_baked" and baked.use_fake_user
    assert ob.animation_data.action_slot.identifier == bound.slot
    after = datablock_names()
    assert after["objects"] == {bound.name}
    assert after["curves"] == set()
    assert after["actions"] == names["actions"] - {f"{bound.source_name}_path"} | {baked.name}
    assert not changed_channels(
        bound.source_keys, action_keys(bpy.data.actions[bound.source_name], bound.slot)
    )
    position, rotation = bone_world(ob, bound.bone, bound.frames)
    assert np.abs(position - edited).max() < 1e-6 * bound.leg
    assert np.abs(rotation - edited_rot).max() < 1e-5


@pytest.mark.parametrize("how", ["operator", "data_api"])
def test_deleted_curve_breaks_binding_and_remove_restores(bound, how):
    curve = bound.curve
    if how == "operator":  # the viewport's Delete
        for ob in bpy.context.view_layer.objects:
            ob.select_set(ob == curve)
        bpy.context.view_layer.objects.active = curve
        assert bpy.ops.object.delete() == {"FINISHED"}
    else:
        bpy.data.objects.remove(curve)
    bpy.context.view_layer.update()
    bpy.context.view_layer.objects.active = bound.ob
    settings = bound.settings
    assert settings.status == "BROKEN"
    assert "deleted" in settings.status_message and "Remove Path" in settings.status_message
    assert_error("bake", "curve was deleted")
    assert_error("reset_path", "curve was deleted")
    assert bpy.ops.mocap_path.remove_path() == {"FINISHED"}
    _assert_source_restored(bound)
    assert datablock_names()["objects"] == {bound.name}
    if how == "operator":
        assert len(bpy.data.curves) == 0
    # with bpy.data.objects.remove the curve *data* is orphaned by Blender itself, as
    # for any object removed that way; the add-on never held a pointer to it.


# ---------------------------------------------------------------------------------------
# Identity: an unedited path reproduces the source, whatever the rotation mode / object
# ---------------------------------------------------------------------------------------


def _import_plain(mp, path: Path, rotate_mode: str):
    """Blender's own BVH importer (no path), at the add-on's guessed scale."""
    scale, _unit = mp.blender.bvh_import.guess_scale(mp.core.bvh.parse_bvh(path).skeleton)
    before = set(bpy.data.objects)
    assert bpy.ops.import_anim.bvh(
        filepath=str(path), global_scale=scale, rotate_mode=rotate_mode,
        use_fps_scale=False, update_scene_fps=False, update_scene_duration=False,
    ) == {"FINISHED"}
    (ob,) = set(bpy.data.objects) - before
    return ob


def _find_root(ob) -> str:
    bag = anim_utils.action_get_channelbag_for_slot(
        ob.animation_data.action, ob.animation_data.action_slot
    )
    for bone in ob.data.bones:  # parents first; the first with moving location keys
        for index in range(3):
            fc = bag.fcurves.find(f'pose.bones["{bone.name}"].location', index=index)
            if fc is None:
                continue
            co = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)
            fc.keyframe_points.foreach_get("co", co)
            if np.ptp(co[1::2]) > 0:
                return bone.name
    raise AssertionError("no moving bone")


def _reorder_euler(ob, bone: str, order: str) -> None:
    """Rewrite the bone's Euler keys in another rotation order (same rotations)."""
    import mathutils

    pose_bone = ob.pose.bones[bone]
    old = pose_bone.rotation_mode
    assert old != order and old != "QUATERNION"
    bag = anim_utils.action_get_channelbag_for_slot(
        ob.animation_data.action, ob.animation_data.action_slot
    )
    fcurves = [bag.fcurves.find(f'pose.bones["{bone}"].rotation_euler', index=i) for i in range(3)]
    count = len(fcurves[0].keyframe_points)
    values = np.empty((3, 2 * count), dtype=np.float32)
    for i, fc in enumerate(fcurves):
        fc.keyframe_points.foreach_get("co", values[i])
    previous = None
    for k in range(count):
        matrix = mathutils.Euler(values[:, 2 * k + 1].tolist(), old).to_matrix()
        euler = matrix.to_euler(order, previous) if previous else matrix.to_euler(order)
        values[:, 2 * k + 1] = euler[:]
        previous = euler
    for i, fc in enumerate(fcurves):
        fc.keyframe_points.foreach_set("co", values[i])
        fc.update()
    pose_bone.rotation_mode = order


TRANSFORMS = {
    "identity": None,
    "moved_turned_scaled": ((1.0, 2.0, 0.5), (0.0, 0.0, 0.6), (1.5, 1.5, 1.5)),
    "tilted_nonuniform": ((-3.0, 1.0, 0.2), (0.2, 0.1, -0.5), (1.5, 1.2, 0.8)),
}


@pytest.mark.parametrize(
    "rotation, transform",
    [
        ("NATIVE", "identity"),
        ("XYZ", "identity"),
        ("YZX", "identity"),
        ("QUATERNION", "identity"),
        ("NATIVE", "moved_turned_scaled"),
        ("QUATERNION", "tilted_nonuniform"),
    ],
)
def test_unedited_path_reproduces_source(mp, walk_bvh, rotation, transform):
    ob = _import_plain(mp, walk_bvh, "QUATERNION" if rotation == "QUATERNION" else "NATIVE")
    bone = _find_root(ob)
    if rotation not in ("NATIVE", "QUATERNION"):
        if ob.pose.bones[bone].rotation_mode == rotation:
            pytest.skip(f"the clip's native order is already {rotation}")
        _reorder_euler(ob, bone, rotation)
    expected_mode = {"NATIVE": ob.pose.bones[bone].rotation_mode}.get(rotation, rotation)
    if TRANSFORMS[transform]:
        ob.location, ob.rotation_euler, ob.scale = TRANSFORMS[transform]
        bpy.context.view_layer.update()
    frames = np.arange(round(ob.animation_data.action.frame_range[0]),
                       round(ob.animation_data.action.frame_range[1]) + 1)
    source, source_rot = bone_world(ob, bone, frames)
    bound = bind(ob)
    assert bound.bone == bone
    assert ob.pose.bones[bone].rotation_mode == expected_mode
    solved, solved_rot = bone_world(ob, bone, frames)
    leg = leg_length(ob, bone)
    assert np.abs(solved - source).max() < 1e-4 * leg  # every frame, T-pose included
    assert np.abs(solved_rot - source_rot).max() < 1e-4
    # rotation channels are written in the bone's own mode (no stray channels)
    output = action_keys(ob.mocap_path.output_action, bound.slot)
    assert set(output) == set(bound.source_keys)


@pytest.mark.parametrize("order", ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"])
def test_euler_keys_at_gimbal_lock(mp, walk_bvh, order):
    """Written Euler keys give back the rotation even at and near gimbal lock.

    The solved rotations carry float32-level noise (they come from float32 keys); near a
    middle-axis angle of 90 degrees a careless Euler split turns that into radians.
    """
    ob = import_bvh(walk_bvh, fit=False)
    bone = _find_root(ob)
    pose_bone = ob.pose.bones[bone]
    pose_bone.rotation_mode = order
    rotations = mp.core.rotations
    rng = np.random.default_rng(7)
    offsets = np.array([0.0, 1e-8, -1e-7, 1e-6, -1e-5, 1e-4, 1e-3, 0.0, -2e-7])
    angles = rng.uniform(-np.pi, np.pi, (len(offsets), 3))
    middle = "XYZ".index(order[1])
    angles[:, middle] = np.where(np.arange(len(offsets)) % 2, -1.0, 1.0) * np.pi / 2 + offsets
    wanted = rotations.euler_to_matrix(angles, order)
    noisy = (wanted + rng.normal(scale=6e-8, size=wanted.shape)).astype(np.float32)
    basis = np.zeros((len(offsets), 4, 4))
    basis[:, :3, :3] = noisy
    basis[:, 3, 3] = 1.0
    frames = np.arange(1.0, len(offsets) + 1.0)
    bag = anim_utils.action_get_channelbag_for_slot(
        ob.animation_data.action, ob.animation_data.action_slot
    )
    mp.blender.io.write_bone_motion(ob, bag, bone, frames, *mp.blender.io.pose_of_basis(basis))
    for frame, rotation in zip(frames, wanted):
        bpy.context.scene.frame_set(int(frame))
        got = np.array(pose_bone.matrix_basis)[:3, :3]
        assert np.abs(got - rotation).max() < 1e-5, f"frame {frame}"


def test_transformed_armature_follows_edit(mp, walk_bvh):
    ob = _import_plain(mp, walk_bvh, "NATIVE")
    ob.location, ob.rotation_euler, ob.scale = TRANSFORMS["moved_turned_scaled"]
    bpy.context.view_layer.update()
    bound = bind(ob)
    frames = bound.fitted_frames
    before, _ = bone_world(ob, bound.bone, frames)
    end_before = nurbs_points(bound.curve)[-1, :3]
    shift = 0.3 * bound.settings.original_length
    bend(bound.curve, shift * sideways(bound.curve))
    after, _ = bone_world(ob, bound.bone, frames)
    end_after = nurbs_points(bound.curve)[-1, :3]
    gained = bound.settings.edited_length - bound.settings.original_length
    assert np.linalg.norm(after[-1] - before[-1]) > 0.5 * shift
    near_before = np.linalg.norm(before[-1, :2] - end_before[:2])
    near_after = np.linalg.norm(after[-1, :2] - end_after[:2])
    assert near_after <= near_before + gained + 0.02 * bound.settings.original_length
    assert np.linalg.norm(after[0] - before[0]) < 0.01 * shift
    # the root's height is the source's: the path lies on the object's floor
    assert np.abs(after[:, 2] - before[:, 2]).max() < 0.01 * bound.leg


# ---------------------------------------------------------------------------------------
# Undo, redo, save and reload
# ---------------------------------------------------------------------------------------


def test_undo_redo_of_a_curve_edit(bound):
    frames = bound.fitted_frames
    fitted_points = nurbs_points(bound.curve)
    before, _ = bone_world(bound.ob, bound.bone, frames)
    bpy.ops.ed.undo_push(message="before edit")
    bpy.ops.ed.undo_push(message="before edit")
    delta = 0.3 * bound.settings.original_length * sideways(bound.curve)
    move_point(bound.curve, -1, delta)
    edited_points = nurbs_points(bound.curve)
    edited, _ = bone_world(bound.ob, bound.bone, frames)
    assert np.abs(edited - before).max() > 0.1 * bound.leg
    bpy.ops.ed.undo_push(message="drag point")

    assert bpy.ops.ed.undo() == {"FINISHED"}
    assert np.allclose(nurbs_points(bound.curve), fitted_points)
    undone, _ = bone_world(bound.ob, bound.bone, frames)
    assert np.abs(undone - before).max() < 1e-6 * bound.leg
    assert bound.settings.status == "LIVE"

    assert bpy.ops.ed.redo() == {"FINISHED"}
    assert np.allclose(nurbs_points(bound.curve), edited_points)
    redone, _ = bone_world(bound.ob, bound.bone, frames)
    assert np.abs(redone - edited).max() < 1e-6 * bound.leg

    # after undo the binding is still live: the same drag gives the same motion
    assert bpy.ops.ed.undo() == {"FINISHED"}
    move_point(bound.curve, -1, delta)
    again, _ = bone_world(bound.ob, bound.bone, frames)
    assert np.abs(again - edited).max() < 1e-5 * bound.leg


def test_save_reopen_stays_live(bound, mp, tmp_path):
    frames = bound.fitted_frames
    move_point(bound.curve, -1, 0.3 * bound.settings.original_length * sideways(bound.curve))
    edited, _ = bone_world(bound.ob, bound.bone, frames)
    path = tmp_path / "bound.blend"
    assert bpy.ops.wm.save_as_mainfile(filepath=str(path)) == {"FINISHED"}
    assert bpy.ops.wm.open_mainfile(filepath=str(path)) == {"FINISHED"}
    assert not mp.blender.solver._cache  # load_post dropped the cached arrays
    assert mp.blender.handlers.on_depsgraph_update in bpy.app.handlers.depsgraph_update_post
    assert hasattr(mp.blender.handlers.on_depsgraph_update, "_bpy_persistent")  # @persistent
    settings = bound.settings
    assert settings.status == "LIVE" and settings.is_bound
    reopened, _ = bone_world(bound.ob, bound.bone, frames)
    assert np.abs(reopened - edited).max() < 1e-6 * bound.leg
    # drag back to the fitted path: the handler re-solves from the stored binding
    fitted = np.array([tuple(p.co) for p in settings.original_points])
    move_point(bound.curve, -1, fitted[-1] - nurbs_points(bound.curve)[-1, :3])
    assert np.allclose(nurbs_points(bound.curve)[:, :3], fitted, atol=1e-6)
    assert settings.status == "LIVE"
    back, _ = bone_world(bound.ob, bound.bone, bound.frames)
    source = bpy.data.actions[bound.source_name]
    bound.ob.animation_data.action = source  # compare with the raw source pose
    raw, _ = bone_world(bound.ob, bound.bone, bound.frames)
    assert np.abs(back - raw).max() < 1e-4 * bound.leg


# ---------------------------------------------------------------------------------------
# Handler cost and playback
# ---------------------------------------------------------------------------------------


class _Spy:
    """A depsgraph_update_post handler that runs ``resolve_changed`` first, and records."""

    def __init__(self, handlers_module):
        self.resolve_changed = handlers_module.resolve_changed
        self.calls: list[tuple[int, int]] = []  # (updates seen, bindings rewritten)

    def __call__(self, scene, depsgraph):
        self.calls.append((len(depsgraph.updates), self.resolve_changed(depsgraph)))

    def __enter__(self):
        bpy.app.handlers.depsgraph_update_post.insert(0, self)
        return self

    def __exit__(self, *exc):
        bpy.app.handlers.depsgraph_update_post.remove(self)


def test_handler_without_bindings_writes_nothing(clean_scene, mp, walk_bvh):
    ob = import_bvh(walk_bvh, fit=False)  # an armature with a mocap action, no path
    mesh = bpy.data.objects.new("Box", bpy.data.meshes.new("Box"))
    clean_scene.collection.objects.link(mesh)
    bpy.context.view_layer.update()
    names, keys = datablock_names(), all_action_keys()
    with _Spy(mp.blender.handlers) as spy:
        mesh.location.x += 1.0
        bpy.context.view_layer.update()
        ob.location.y += 1.0
        bpy.context.view_layer.update()
    assert len(spy.calls) == 2 and all(updates for updates, _ in spy.calls)
    assert [rewritten for _, rewritten in spy.calls] == [0, 0]
    assert datablock_names() == names
    assert not changed_channels(keys, all_action_keys())
    assert not mp.blender.solver._cache
    assert not ob.mocap_path.is_bound and ob.mocap_path.status == "NONE"


def test_handler_only_resolves_touched_bindings(bound, mp):
    mesh = bpy.data.objects.new("Box", bpy.data.meshes.new("Box"))
    bpy.context.scene.collection.objects.link(mesh)
    bpy.context.view_layer.update()
    keys = all_action_keys()
    with _Spy(mp.blender.handlers) as spy:
        mesh.location.x += 1.0  # unrelated
        bpy.context.view_layer.update()
        unrelated = list(spy.calls)
        assert not changed_channels(keys, all_action_keys())
        move_point(bound.curve, -1, 0.2 * sideways(bound.curve))  # the path
    assert unrelated and [rewritten for _, rewritten in unrelated] == [0]
    assert [rewritten for _, rewritten in spy.calls[len(unrelated):]] == [1]
    assert changed_channels(keys, all_action_keys())


def test_playback_runs_no_add_on_code(bound, addon_module_name):
    for name in ("frame_change_pre", "frame_change_post"):
        ours = [
            function for function in getattr(bpy.app.handlers, name)
            if getattr(function, "__module__", "").startswith(addon_module_name)
        ]
        assert not ours, f"{name}: {ours}"
    move_point(bound.curve, -1, 0.2 * sideways(bound.curve))
    keys = all_action_keys()
    status = (bound.settings.status, bound.settings.edited_length)
    for frame in bound.frames[::7]:
        bpy.context.scene.frame_set(int(frame))
    assert not changed_channels(keys, all_action_keys())
    assert (bound.settings.status, bound.settings.edited_length) == status


# ---------------------------------------------------------------------------------------
# Operators on bad context and bad data
# ---------------------------------------------------------------------------------------


def test_operators_poll_without_an_armature(clean_scene):
    bpy.context.view_layer.objects.active = None
    for name in OPS:
        assert_poll_fails(name, "Select an armature with a mocap action")
    mesh = bpy.data.objects.new("Box", bpy.data.meshes.new("Box"))
    clean_scene.collection.objects.link(mesh)
    bpy.context.view_layer.objects.active = mesh
    for name in OPS:
        assert_poll_fails(name, "Select an armature with a mocap action")
    assert len(bpy.data.curves) == 0 and len(bpy.data.actions) == 0


def test_operators_poll_armature_without_action(clean_scene):
    ob = bpy.data.objects.new("Rig", bpy.data.armatures.new("Rig"))
    clean_scene.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    for name in OPS:
        assert_poll_fails(name, "'Rig' has no action: import or assign a mocap clip first")
    ob.animation_data_create()  # animation data but still no action
    assert_poll_fails("fit_path", "'Rig' has no action")


def test_path_operators_need_a_binding(clean_scene, walk_bvh):
    ob = import_bvh(walk_bvh, fit=False)
    assert bpy.ops.mocap_path.fit_path.poll()
    for name in PATH_OPS:
        assert_poll_fails(name, f"'{ob.name}' has no path: press Fit Path first")


def test_import_poll_outside_object_mode(clean_scene, walk_bvh):
    import_bvh(walk_bvh, fit=False)
    assert bpy.ops.object.mode_set(mode="POSE") == {"FINISHED"}
    assert_poll_fails("import_bvh", "Switch to Object Mode to import")
    bpy.ops.object.mode_set(mode="OBJECT")
    assert bpy.ops.mocap_path.import_bvh.poll()


def _flatten_locations(ob, keep=()) -> None:
    """Make every location F-curve constant, except the (bone, index) pairs in ``keep``."""
    bag = anim_utils.action_get_channelbag_for_slot(
        ob.animation_data.action, ob.animation_data.action_slot
    )
    for fc in bag.fcurves:
        if not fc.data_path.endswith(".location"):
            continue
        if (fc.data_path.split('"')[1], fc.array_index) in keep:
            continue
        co = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)
        fc.keyframe_points.foreach_get("co", co)
        co[1::2] = co[1]
        fc.keyframe_points.foreach_set("co", co)
        fc.update()


def _assert_fit_fails_cleanly(mp, ob, match: str) -> None:
    names, keys = datablock_names(), all_action_keys()
    action = ob.animation_data.action
    assert bpy.ops.mocap_path.fit_path.poll()  # the data is wrong, not the context
    assert_error("fit_path", match)
    sink = ReportSink()
    result = mp.operators.fit_path.MOCAP_PATH_OT_fit_path.execute(sink, bpy.context)
    assert result == {"CANCELLED"}
    assert [kind for kind, _ in sink.reports] == [{"ERROR"}]
    assert sink.reports[0][1].startswith("Fit Path: ")
    assert datablock_names() == names and not changed_channels(keys, all_action_keys())
    settings = ob.mocap_path
    assert not settings.is_bound and settings.status == "NONE"
    assert settings.curve is None and settings.ghost is None and settings.output_action is None
    assert ob.animation_data.action == action
    assert not action.use_fake_user


def test_fit_static_motion_fails_cleanly(clean_scene, mp, walk_bvh):
    ob = import_bvh(walk_bvh, fit=False)
    _flatten_locations(ob)  # every bone keeps its location: the clip goes nowhere
    _assert_fit_fails_cleanly(mp, ob, "no bone of .* moves")


def test_fit_vertical_only_motion_fails_cleanly(clean_scene, mp, walk_bvh):
    ob = import_bvh(walk_bvh, fit=False)
    bone = _find_root(ob)
    # keep only the bone-local channel that maps to world up: a jump on the spot
    rest = np.array(ob.data.bones[bone].matrix_local)[:3, :3]
    up = int(np.argmax(np.abs(rest[2])))
    _flatten_locations(ob, keep={(bone, up)})
    _assert_fit_fails_cleanly(mp, ob, "does not travel")


def test_fit_action_without_channels_fails_cleanly(clean_scene, mp, walk_bvh):
    ob = import_bvh(walk_bvh, fit=False)
    ob.animation_data.action = bpy.data.actions.new("Empty")
    _assert_fit_fails_cleanly(mp, ob, "has no animation")


def test_import_static_clip_imports_without_a_path(clean_scene, tmp_path, walk_bvh):
    """Import still imports a clip that cannot take a path; it warns and makes no path."""
    lines = walk_bvh.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.strip().startswith("Frame Time")) + 1
    first = lines[start].split()
    frames = sum(1 for line in lines[start:] if line.strip())
    # repeat the first frame: the root (first 3 values) never moves
    static = tmp_path / "static.bvh"
    static.write_text("\n".join(lines[:start] + [" ".join(first)] * frames) + "\n")
    ob = import_bvh(static)
    assert not ob.mocap_path.is_bound
    assert len(bpy.data.curves) == 0 and len(bpy.data.actions) == 1


@pytest.mark.parametrize("content", [None, "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0\n"])
def test_import_bad_file_creates_nothing(clean_scene, tmp_path, content):
    path = tmp_path / "clip.bvh"
    if content is not None:
        path.write_text(content)
    names = datablock_names()
    assert_error("import_bvh", "not found" if content is None else "OFFSET", filepath=str(path))
    assert datablock_names() == names


def test_linked_armature_is_rejected(clean_scene, walk_bvh, tmp_path):
    ob = import_bvh(walk_bvh)  # bound in the library file
    name = ob.name
    library = tmp_path / "library.blend"
    assert bpy.ops.wm.save_as_mainfile(filepath=str(library)) == {"FINISHED"}
    assert bpy.ops.wm.read_homefile(use_empty=True) == {"FINISHED"}  # keeps the add-on
    with bpy.data.libraries.load(str(library), link=True) as (_source, linked):
        linked.objects = [name]
    (ob,) = linked.objects
    assert ob.library is not None and ob.mocap_path.is_bound
    output = ob.mocap_path.output_action
    keys = action_keys(output, ob.mocap_path.source_slot)
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    bpy.context.view_layer.update()  # the handler sees the new object and leaves it alone
    settings = ob.mocap_path
    assert (settings.status, settings.status_message) == ("LIVE", "")
    assert not changed_channels(keys, action_keys(output, settings.source_slot))
    names = datablock_names()
    for op in OPS:
        assert_poll_fails(op, "is linked from a library and read-only: make it local first")
    assert datablock_names() == names


# ---------------------------------------------------------------------------------------
# Adaptive knots
# ---------------------------------------------------------------------------------------


@pytest.fixture(scope="session")
def u_turn_bvh(tmp_path_factory) -> Path:
    """The generated walk side-stepped round a U-turn: Auto fits it with adaptive knots."""
    from core.bvh import write_bvh
    from core.sample_clip import make_u_turn_clip

    path = tmp_path_factory.mktemp("clips") / "u_turn.bvh"
    write_bvh(path, make_u_turn_clip())
    return path


def test_fit_path_keeps_the_adaptive_fits_parameter_frames(clean_scene, mp, u_turn_bvh):
    """Fit Path stores the adaptive fit's parameter frames (float32), the binding reads
    the path at them (each fitted frame's parameter, not its normalized time), the
    unedited path gives the source back, and Remove Path clears them."""
    from core.adaptive_knots import SAMPLES_PER_SPAN, frame_parameter

    bound = bind(import_bvh(u_turn_bvh, fit=False))
    settings = bound.settings
    spans = settings.fitted_control_points - settings.fitted_order + 1
    assert len(settings.parameter_frames) == SAMPLES_PER_SPAN * spans + 1
    kept = mp.blender.binding.parameter_frames(settings)
    assert np.all(np.diff(kept) > 0.0)
    assert kept[0] == settings.fitted_frame_start and kept[-1] == settings.fitted_frame_end
    entry = mp.blender.solver.cached_binding(bound.ob)
    fitted = entry.frames[entry.fitted]
    np.testing.assert_allclose(entry.path_binding.u_time, frame_parameter(fitted, kept))
    normalized = (fitted - fitted[0]) / (fitted[-1] - fitted[0])
    assert np.abs(entry.path_binding.u_time - normalized).max() > 0.01
    frames = bound.fitted_frames
    solved, _ = bone_world(bound.ob, bound.bone, frames)
    bound.ob.animation_data.action = bpy.data.actions[bound.source_name]
    raw, _ = bone_world(bound.ob, bound.bone, frames)
    assert np.abs(solved - raw).max() < 1e-4 * bound.leg
    bound.ob.animation_data.action = settings.output_action
    assert bpy.ops.mocap_path.remove_path() == {"FINISHED"}
    assert len(bound.settings.parameter_frames) == 0
