"""The only module that knows Blender's data layout: channelbags, rest matrices, curves.

Reads a bone's world motion from F-curves in bulk (``foreach_get``, no ``frame_set``),
writes re-solved channels back in bulk, and converts curve objects to and from
``core.curves``. Pose math: for a bone with parent ``p``,
``pose_b = pose_p @ (rest_p^-1 @ rest_b) @ basis_b`` and ``world_b = object @ pose_b``,
with ``basis = T(location) R(rotation)`` (scale is kept at the source's value).
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np
from bpy_extras import anim_utils

from ..core import rotations
from ..core.curves import BezierCurve, NurbsCurve, PolyCurve
from ..core.skeleton import Skeleton

EULER_MODES = rotations.EULER_ORDERS


class MotionError(ValueError):
    """The armature or its action cannot be used; the message says what to change."""


# --- actions and F-curves -----------------------------------------------------------------


def channelbag(action: bpy.types.Action, slot, ensure: bool = False):
    """The channelbag of ``slot`` in ``action`` (Blender 4.4+ slotted actions)."""
    if slot is None:
        if not action.slots:
            if not ensure:
                return None
            slot = action.slots.new("OBJECT", "Slot")
        else:
            slot = action.slots[0]
    if not ensure:
        return anim_utils.action_get_channelbag_for_slot(action, slot)
    ensure_channelbag = getattr(anim_utils, "action_ensure_channelbag_for_slot", None)
    if ensure_channelbag is not None:  # Blender 5.0
        return ensure_channelbag(action, slot)
    layer = action.layers[0] if action.layers else action.layers.new("Layer")  # 4.5
    strip = layer.strips[0] if layer.strips else layer.strips.new(type="KEYFRAME")
    return strip.channelbag(slot, ensure=True)


def bone_path(bone_name: str, prop: str) -> str:
    return f'pose.bones["{bpy.utils.escape_identifier(bone_name)}"].{prop}'


def read_keys(fcurve) -> tuple[np.ndarray, np.ndarray]:
    """Key frames and values (K,) of an F-curve, in bulk."""
    co = np.empty(2 * len(fcurve.keyframe_points), dtype=np.float32)
    fcurve.keyframe_points.foreach_get("co", co)
    return co[0::2].astype(float), co[1::2].astype(float)


def _curve_values(fcurve, frames: np.ndarray) -> np.ndarray:
    """Values of an F-curve at ``frames``: the keys themselves when they line up."""
    key_frames, values = read_keys(fcurve)
    if len(key_frames) == len(frames) and np.allclose(key_frames, frames, atol=1e-4):
        return values
    return np.array([fcurve.evaluate(frame) for frame in frames])


def _channel_values(bag, bone_name, prop, count, frames, default):
    values = np.tile(np.asarray(default, dtype=float), (len(frames), 1))
    if bag is None:
        return values
    for index in range(count):
        fcurve = bag.fcurves.find(bone_path(bone_name, prop), index=index)
        if fcurve is not None and len(fcurve.keyframe_points):
            values[:, index] = _curve_values(fcurve, frames)
    return values


def scale_values(ob, bag, bone_name: str, frames: np.ndarray) -> np.ndarray:
    """The bone's scale (N, 3) at ``frames`` from the action (its pose value unkeyed)."""
    return _channel_values(bag, bone_name, "scale", 3, frames, ob.pose.bones[bone_name].scale)


def bone_key_frames(bag, bone_name: str) -> np.ndarray:
    """Sorted frames keyed on any location or rotation channel of the bone."""
    frames = []
    for prop in ("location", "rotation_quaternion", "rotation_euler"):
        for index in range(4):
            fcurve = bag.fcurves.find(bone_path(bone_name, prop), index=index)
            if fcurve is not None and len(fcurve.keyframe_points):
                frames.append(read_keys(fcurve)[0])
    if not frames:
        return np.zeros(0)
    return np.unique(np.round(np.concatenate(frames), 4))


def read_basis(ob, bag, bone_name: str, frames: np.ndarray) -> np.ndarray:
    """Local basis matrices (N, 4, 4) of a pose bone at ``frames`` from the action."""
    pose_bone = ob.pose.bones[bone_name]
    location = _channel_values(bag, bone_name, "location", 3, frames, pose_bone.location)
    mode = pose_bone.rotation_mode
    if mode == "QUATERNION":
        quat = _channel_values(
            bag, bone_name, "rotation_quaternion", 4, frames, pose_bone.rotation_quaternion
        )
        rotation = rotations.quat_to_matrix(quat)
    elif mode in EULER_MODES:
        euler = _channel_values(
            bag, bone_name, "rotation_euler", 3, frames, pose_bone.rotation_euler
        )
        rotation = rotations.euler_to_matrix(euler, mode)
    else:
        raise MotionError(
            f"bone {bone_name!r} uses {mode} rotation: set it to Quaternion or an Euler order"
        )
    scale = _channel_values(bag, bone_name, "scale", 3, frames, pose_bone.scale)
    basis = np.zeros((len(frames), 4, 4))
    basis[:, :3, :3] = rotation * scale[:, None, :]
    basis[:, :3, 3] = location
    basis[:, 3, 3] = 1.0
    return basis


def rest_relative(bone) -> np.ndarray:
    """Rest matrix (4, 4) of a bone relative to its parent's rest (armature space if root)."""
    rest = np.array(bone.matrix_local)
    if bone.parent is None:
        return rest
    return np.linalg.inv(np.array(bone.parent.matrix_local)) @ rest


def pose_matrices(ob, bag, bone_name: str, frames: np.ndarray) -> np.ndarray:
    """Armature-space pose matrices (N, 4, 4) of a bone, its parents' F-curves included."""
    bone = ob.data.bones[bone_name]
    own = rest_relative(bone) @ read_basis(ob, bag, bone_name, frames)
    if bone.parent is None:
        return own
    return pose_matrices(ob, bag, bone.parent.name, frames) @ own


# --- the motion bone ----------------------------------------------------------------------


def find_motion_bone(ob, bag) -> str | None:
    """Topmost bone (breadth first) whose location F-curves actually move."""
    size = max(ob.dimensions) or 1.0
    queue = [bone for bone in ob.data.bones if bone.parent is None]
    while queue:
        for bone in queue:
            for index in range(3):
                fcurve = bag.fcurves.find(bone_path(bone.name, "location"), index=index)
                if fcurve is None or len(fcurve.keyframe_points) < 2:
                    continue
                if np.ptp(read_keys(fcurve)[1]) > 1e-4 * size:
                    return bone.name
        queue = [child for bone in queue for child in bone.children]
    return None


def leading_rest_frames(ob, bag, bone_name: str, frames: np.ndarray) -> int:
    """1 when the first frame is a T-pose, else 0.

    Many CMU conversions put a rest pose (every rotation zero) before the motion: the
    motion bone's rotation is zero there and jumps to frame 1 far more than it ever
    changes between later frames.
    """
    if len(frames) < 4:
        return 0
    rotation = read_basis(ob, bag, bone_name, frames)[:, :3, :3]
    if not np.allclose(rotation[0], np.eye(3), atol=1e-5):
        return 0
    change = np.arccos(np.clip((np.einsum("nij,nij->n", rotation[1:], rotation[:-1]) - 1) / 2,
                               -1.0, 1.0))
    typical = np.percentile(change[1:], 95)
    return int(change[0] > max(5.0 * typical, np.radians(2.0)))


@dataclass(frozen=True)
class WorldTrack:
    """World matrices (N, 4, 4) of the motion bone at key ``frames`` (N,)."""

    frames: np.ndarray
    matrices: np.ndarray

    @property
    def positions(self) -> np.ndarray:
        return self.matrices[:, :3, 3]

    @property
    def quaternions(self) -> np.ndarray:
        return rotations.quat_from_linear(self.matrices[:, :3, :3])


def read_world_track(ob, bag, bone_name: str, object_matrix: np.ndarray) -> WorldTrack:
    """The motion bone's world motion at its key frames, in bulk."""
    frames = bone_key_frames(bag, bone_name)
    if len(frames) < 3:
        raise MotionError(
            f"bone {bone_name!r} has {len(frames)} keyed frame(s): a path needs at least 3"
        )
    return WorldTrack(frames, object_matrix @ pose_matrices(ob, bag, bone_name, frames))


CONSTANT = 0  # 'CONSTANT' in the keyframe interpolation enum (raw value for foreach_set)
LINEAR = 1  # 'LINEAR'
VECTOR_HANDLE = 2  # 'VECTOR' in the handle type enum


class KeyWriter:
    """Writes whole F-curves of keys in bulk, remembering what it wrote.

    A channel whose values are the ones this writer last put there (in the same action,
    on an F-curve still holding that many keys) is left alone: a drag that moves the
    path sideways does not touch the vertical channels. Curves whose keys are all
    linear or constant get vector handles, which describe the straight segments exactly
    (handles matter there for nothing, not even extrapolation) and are the cheapest for
    ``fcurve.update()`` to recompute. ``forget()`` makes the next write unconditional
    (after anything else wrote keys).
    """

    def __init__(self) -> None:
        self.written: dict[tuple[int, str, int], np.ndarray] = {}

    def forget(self, prefix: str = "") -> None:
        """Drop what was written on data paths starting with ``prefix`` (all by default)."""
        for key in [key for key in self.written if key[1].startswith(prefix)]:
            del self.written[key]

    def write(self, bag, data_path: str, index: int, group: str, frames: np.ndarray,
              values: np.ndarray) -> None:
        """Keys ``(frames[i], values[i])`` on channel ``data_path[index]``, created if missing."""
        co = np.empty(2 * len(frames), dtype=np.float32)
        co[0::2] = frames
        co[1::2] = values
        key = (bag.id_data.session_uid, data_path, index)
        previous = self.written.get(key)
        fcurve = bag.fcurves.find(data_path, index=index)
        if fcurve is None:
            fcurve = new_fcurve(bag, data_path, index, group)
            previous = None
        points = fcurve.keyframe_points
        if len(points) != len(frames):
            points.clear()
            points.add(len(frames))
            points.foreach_set("interpolation", np.full(len(frames), LINEAR, np.int32))
            previous = None
        elif previous is not None and np.array_equal(previous, co):
            return
        if previous is None:
            _vector_handles_if_linear(points)
        points.foreach_set("co", co)
        fcurve.update()
        self.written[key] = co


def new_fcurve(bag, data_path: str, index: int, group: str):
    """A new F-curve in the bone's group (``group_name`` is 5.0's; 4.5 sets the group)."""
    try:
        return bag.fcurves.new(data_path, index=index, group_name=group)
    except TypeError:  # Blender 4.5: fcurves.new(data_path, index) only
        fcurve = bag.fcurves.new(data_path, index=index)
        fcurve.group = bag.groups.get(group) or bag.groups.new(group)
        return fcurve


def _vector_handles_if_linear(points) -> None:
    """Vector handles when every key is linear or constant (an eased end key takes the
    linear extrapolation's slope from its handle: those curves keep theirs)."""
    count = len(points)
    interpolation = np.empty(count, dtype=np.int32)
    points.foreach_get("interpolation", interpolation)
    if count and np.all((interpolation == LINEAR) | (interpolation == CONSTANT)):
        handles = np.full(count, VECTOR_HANDLE, dtype=np.int32)
        points.foreach_set("handle_left_type", handles)
        points.foreach_set("handle_right_type", handles)


def pose_of_basis(basis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Locations (N, 3) and rotation quaternions (N, 4) of basis matrices (N, 4, 4).

    The rotation goes through a quaternion, an orthonormal matrix: near gimbal lock the
    Euler split of a merely column-normalized one amplifies float32 noise (up to radians).
    """
    quaternions = rotations.quat_from_linear(basis[:, :3, :3])
    return basis[:, :3, 3], quaternions


def write_bone_motion(
    ob, bag, bone_name: str, frames: np.ndarray, locations: np.ndarray,
    quaternions: np.ndarray, euler_reference=None, write_location: bool = True,
    writer: KeyWriter | None = None,
) -> None:
    """Write location (N, 3) and rotation (N, 4 quaternions) keys on ``frames`` (N,).

    Rotations go out in the bone's rotation mode: quaternions made sign-continuous, or
    Euler angles continuous from ``euler_reference`` (the first key's triple).
    """
    writer = writer or KeyWriter()
    group = bone_name
    for index in range(3 if write_location else 0):
        writer.write(bag, bone_path(bone_name, "location"), index, group, frames,
                     locations[:, index])
    mode = ob.pose.bones[bone_name].rotation_mode
    if mode == "QUATERNION":
        prop, values = "rotation_quaternion", rotations.quat_make_continuous(quaternions)
    else:
        prop, values = "rotation_euler", rotations.quat_to_euler(quaternions, mode,
                                                                 euler_reference)
    for index in range(values.shape[1]):
        writer.write(bag, bone_path(bone_name, prop), index, group, frames, values[:, index])


# --- the pose a drag shows: pose bones, not keys -----------------------------------------
#
# After any key change Blender copies the whole changed action for evaluation (about 12 ms
# at 10,000 frames), so a drag step that touched one key would still cost the take's
# length. A drag shows one frame: its pose goes on the pose bones, which Blender keeps
# until it evaluates the animation again (a frame change, an edit of the action), and the
# keys are written whole once the drag stops.


def bone_channels(ob, bag, bone_name: str, key_count: int, location: bool = True):
    """The bone's location (if ``location``) and rotation F-curves, in its rotation mode:
    ``[(property, axis, fcurve)]``; None when one is missing, holds another number of
    keys than ``key_count``, is muted or has modifiers (its keys are not what shows)."""
    prop = _rotation_property(ob, bone_name)
    axes = 4 if prop == "rotation_quaternion" else 3
    channels = [("location", axis) for axis in range(3 if location else 0)]
    channels += [(prop, axis) for axis in range(axes)]
    found = []
    for name, axis in channels:
        fcurve = bag.fcurves.find(bone_path(bone_name, name), index=axis)
        if (fcurve is None or len(fcurve.keyframe_points) != key_count or fcurve.mute
                or len(fcurve.modifiers)):
            return None
        found.append((name, axis, fcurve))
    return found


def key_values(channels, indices: np.ndarray) -> np.ndarray:
    """Values (K, C) of the keys at ``indices`` (K,) on ``channels`` (``bone_channels``)."""
    points = [fcurve.keyframe_points for _name, _axis, fcurve in channels]
    return np.array([[channel[index].co[1] for channel in points]
                     for index in np.asarray(indices).tolist()])


def motion_values(ob, bone_name: str, channels, indices: np.ndarray, locations: np.ndarray,
                  quaternions: np.ndarray) -> np.ndarray:
    """Channel values (K, 3 + 3|4) of a location (K, 3) and rotation (K, 4) per key, the
    rotation in the bone's mode nearest the key it stands for (the Euler triple, or the
    quaternion sign: the pose is the whole write's, its angles may differ by a turn)."""
    current = key_values(channels, indices)[:, 3:]
    mode = ob.pose.bones[bone_name].rotation_mode
    if mode == "QUATERNION":
        values = np.where((np.sum(quaternions * current, axis=1) < 0)[:, None],
                          -quaternions, quaternions)
    else:
        values = rotations.quat_to_euler_near(quaternions, mode, current)
    return np.concatenate((locations, values), axis=1)


def rotation_values(ob, bones: dict, source_keys: dict[str, list[np.ndarray]],
                    indices: np.ndarray) -> dict[str, np.ndarray]:
    """Rotation channel values (K, 3|4) of leg bones on the keys at ``indices`` (K,): the
    source's, or the new rotation where ``bones`` (``{name: (key indices, bases)}``, the
    indices within ``indices``) has one, nearest the source key it replaces."""
    indices = np.asarray(indices, dtype=np.int64)
    keys = {name: [co.reshape(-1, 2)[indices].ravel() for co in source_keys[name]]
            for name in bones}
    local = {name: (np.searchsorted(indices, at), new) for name, (at, new) in bones.items()}
    _replace_rotations(ob, local, keys)
    return {name: np.stack([co[1::2] for co in channel_keys], axis=1).astype(float)
            for name, channel_keys in keys.items()}


def show_pose(ob, shown: list[tuple[str, list, np.ndarray]], indices: np.ndarray,
              frame: float) -> bool:
    """Put on the pose bones what their F-curves will show at ``frame`` once they hold
    ``values`` on the keys at ``indices``: ``shown`` lists ``(bone, channels, values
    (K, C))`` (``bone_channels``). One key: its values; two around ``frame``: their
    segment, linear ``v0 + t (v1 - v0)`` with ``t = (frame - f0) / (f1 - f0)`` or constant
    (``v0``). No key is touched.

    Returns False, writing nothing, when that cannot be known here: a key is not on the
    frame it should be, or a segment eases (its handles come with the whole write).
    """
    indices = np.asarray(indices, dtype=np.int64).tolist()
    poses = []
    for bone_name, channels, values in shown:
        blended = np.empty(len(channels))
        for column, (_name, _axis, fcurve) in enumerate(channels):
            points = fcurve.keyframe_points
            first = points[indices[0]]
            if len(indices) == 1:
                if abs(first.co[0] - frame) > 1e-4:
                    return False
                blended[column] = values[0, column]
                continue
            start, end = first.co[0], points[indices[1]].co[0]
            if not start < frame < end:
                return False
            if first.interpolation == "CONSTANT":
                blended[column] = values[0, column]
            elif first.interpolation == "LINEAR":
                share = (frame - start) / (end - start)
                blended[column] = values[0, column] + share * (values[1, column]
                                                               - values[0, column])
            else:
                return False
        poses.append((bone_name, channels, blended))
    for bone_name, channels, blended in poses:
        pose_bone = ob.pose.bones[bone_name]
        by_property: dict[str, list[tuple[int, float]]] = {}
        for (name, axis, _fcurve), value in zip(channels, blended.tolist(), strict=True):
            by_property.setdefault(name, []).append((axis, value))
        for name, pairs in by_property.items():
            vector = list(getattr(pose_bone, name))
            for axis, value in pairs:
                vector[axis] = value
            setattr(pose_bone, name, vector)
    return True


def first_euler(bag, bone_name: str):
    """The bone's Euler values at its first key, the reference for continuity."""
    values = []
    for index in range(3):
        fcurve = bag.fcurves.find(bone_path(bone_name, "rotation_euler"), index=index)
        if fcurve is None or not len(fcurve.keyframe_points):
            return None
        values.append(fcurve.keyframe_points[0].co[1])
    return np.array(values, dtype=float)


# --- curves -------------------------------------------------------------------------------


def read_curve(curve_object) -> NurbsCurve | BezierCurve | PolyCurve:
    """The first spline of a curve object as a core curve in world coordinates (Cyclic U
    kept). Raises ``MotionError`` naming the curve when it cannot be followed."""
    data = curve_object.data
    if not data.splines:
        raise MotionError(f"curve {curve_object.name!r} has no spline: draw or add one")
    spline = data.splines[0]
    if spline.type not in {"BEZIER", "NURBS", "POLY"}:
        raise MotionError(f"curve {curve_object.name!r} is a {spline.type.title()} spline: "
                          "set its type to NURBS, Bezier or Poly")
    matrix = np.array(curve_object.matrix_world)
    count = len(spline.bezier_points if spline.type == "BEZIER" else spline.points)
    if count < 2:
        raise MotionError(f"curve {curve_object.name!r}: its first spline has {count} "
                          "point(s): a path needs at least 2")
    cyclic = bool(spline.use_cyclic_u)
    if spline.type == "BEZIER":
        arrays = []
        for attribute in ("co", "handle_left", "handle_right"):
            flat = np.empty(3 * count, dtype=np.float32)
            spline.bezier_points.foreach_get(attribute, flat)
            arrays.append(_transform(matrix, flat.reshape(count, 3)))
        return BezierCurve(*arrays, cyclic=cyclic)
    flat = np.empty(4 * count, dtype=np.float32)
    spline.points.foreach_get("co", flat)
    homogeneous = flat.reshape(count, 4).astype(float)
    if spline.type == "POLY":
        return PolyCurve(_transform(matrix, homogeneous[:, :3]), cyclic=cyclic)
    try:
        return NurbsCurve(
            _transform(matrix, homogeneous[:, :3]),
            order=min(spline.order_u, count),
            weights=homogeneous[:, 3],
            endpoint=spline.use_endpoint_u,
            cyclic=cyclic,
            bezier=spline.use_bezier_u,
        )
    except ValueError as error:
        raise MotionError(f"curve {curve_object.name!r}: {error}") from error


def _transform(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points.astype(float) @ matrix[:3, :3].T + matrix[:3, 3]


def curve_points_array(curve) -> np.ndarray:
    """Flat float array describing a core curve, for storage and comparison."""
    if isinstance(curve, BezierCurve):
        return np.hstack((curve.co, curve.left, curve.right)).ravel()
    if isinstance(curve, PolyCurve):
        return curve.points.ravel()
    return np.hstack((curve.points, curve.weights[:, None])).ravel()


def new_curve_data(name: str, curve) -> bpy.types.Curve:
    """A 3D curve datablock holding ``curve`` (world coordinates, object at identity)."""
    data = bpy.data.curves.new(name, type="CURVE")
    data.dimensions = "3D"
    data.resolution_u = 16
    if isinstance(curve, BezierCurve):
        spline = data.splines.new("BEZIER")
        spline.bezier_points.add(len(curve.co) - 1)
        for point in spline.bezier_points:
            point.handle_left_type = "FREE"
            point.handle_right_type = "FREE"
    elif isinstance(curve, PolyCurve):
        spline = data.splines.new("POLY")
        spline.points.add(len(curve.points) - 1)
    else:
        spline = data.splines.new("NURBS")
        spline.points.add(len(curve.points) - 1)
        spline.order_u = curve.order
        spline.use_endpoint_u = bool(curve.endpoint)
        spline.use_bezier_u = bool(curve.bezier)
    spline.use_cyclic_u = bool(curve.cyclic)
    set_curve_points(data, curve)
    return data


def set_curve_points(data: bpy.types.Curve, curve) -> None:
    """Overwrite the first spline's points with a core curve of the same size."""
    spline = data.splines[0]
    if isinstance(curve, BezierCurve):
        for attribute, values in (
            ("co", curve.co),
            ("handle_left", curve.left),
            ("handle_right", curve.right),
        ):
            spline.bezier_points.foreach_set(attribute, values.astype(np.float32).ravel())
    elif isinstance(curve, PolyCurve):
        homogeneous = np.hstack((curve.points, np.ones((len(curve.points), 1))))
        spline.points.foreach_set("co", homogeneous.astype(np.float32).ravel())
    else:
        homogeneous = np.hstack((curve.points, curve.weights[:, None]))
        spline.points.foreach_set("co", homogeneous.astype(np.float32).ravel())
    data.update_tag()


# --- whole-skeleton poses (export, preview, foot work) -------------------------------------


def all_pose_matrices(ob, bag, frames: np.ndarray) -> dict[str, np.ndarray]:
    """Armature-space pose matrices (N, 4, 4) of every bone, parents before children."""
    poses: dict[str, np.ndarray] = {}
    for bone in ob.data.bones:  # Blender lists parents before their children
        own = rest_relative(bone) @ read_basis(ob, bag, bone.name, frames)
        poses[bone.name] = own if bone.parent is None else poses[bone.parent.name] @ own
    return poses


def changed_bones(source_bag, output_bag) -> set[str]:
    """Bones whose F-curves differ between two channelbags."""
    changed = set()
    for fcurve in output_bag.fcurves:
        if not fcurve.data_path.startswith("pose.bones["):
            continue
        name = fcurve.data_path.split('"')[1]
        other = source_bag.fcurves.find(fcurve.data_path, index=fcurve.array_index)
        if other is None:
            changed.add(name)
            continue
        ours, theirs = read_keys(fcurve), read_keys(other)
        if len(ours[0]) != len(theirs[0]) or not (
            np.array_equal(ours[0], theirs[0]) and np.array_equal(ours[1], theirs[1])
        ):
            changed.add(name)
    return changed


def armature_skeleton(ob):
    """The armature as a ``core.skeleton.Skeleton`` (bone order: parents first)."""
    bones = list(ob.data.bones)
    index = {bone.name: i for i, bone in enumerate(bones)}
    parents = [index[bone.parent.name] if bone.parent else -1 for bone in bones]
    rest = np.stack([rest_relative(bone) for bone in bones])
    return Skeleton(tuple(bone.name for bone in bones), np.array(parents), rest)


def read_all_basis(ob, bag, frames: np.ndarray) -> np.ndarray:
    """Local basis (N, J, 4, 4) of every bone at ``frames``, bones in armature order."""
    return np.stack([read_basis(ob, bag, bone.name, frames) for bone in ob.data.bones], axis=1)


def rotation_keys(ob, bag, bone_name: str) -> list[np.ndarray]:
    """The bone's rotation F-curve keys as flat float32 ``co`` arrays, one per channel."""
    mode = ob.pose.bones[bone_name].rotation_mode
    prop, count = ("rotation_quaternion", 4) if mode == "QUATERNION" else ("rotation_euler", 3)
    keys = []
    for index in range(count):
        fcurve = bag.fcurves.find(bone_path(bone_name, prop), index=index)
        if fcurve is None:
            raise MotionError(f"bone {bone_name!r} has no {prop} keys to lock the foot with")
        co = np.empty(2 * len(fcurve.keyframe_points), dtype=np.float32)
        fcurve.keyframe_points.foreach_get("co", co)
        keys.append(co)
    return keys


def write_rotation_frames(ob, bag, bones: dict, source_keys: dict[str, list[np.ndarray]],
                          writer: KeyWriter | None = None) -> None:
    """Write bones' rotation keys: the source's, with some keys replaced.

    ``bones``: ``{bone name: (key indices (M,), bases (M, 4, 4))}`` giving the new
    rotations; each takes the Euler triple (or quaternion sign) nearest the source key it
    replaces, so the curves stay continuous. Bones sharing a rotation mode convert in
    one pass.
    """
    writer = writer or KeyWriter()
    keys = {name: [co.copy() for co in source_keys[name]] for name in bones}
    _replace_rotations(ob, bones, keys)
    for name, channel_keys in keys.items():
        for axis, co in enumerate(channel_keys):
            writer.write(bag, bone_path(name, _rotation_property(ob, name)), axis, name,
                         co[0::2], co[1::2])


def _rotation_property(ob, name: str) -> str:
    return ("rotation_quaternion" if ob.pose.bones[name].rotation_mode == "QUATERNION"
            else "rotation_euler")


def _replace_rotations(ob, bones: dict, keys: dict[str, list[np.ndarray]]) -> None:
    """Put the bones' new rotations (``{name: (indices, bases)}``) into ``keys``
    (``{name: [co (2K,) per channel]}``, float32 frame/value pairs) at their indices,
    each nearest the value it replaces."""
    by_mode: dict[str, list[str]] = {}
    for name, (indices, _basis) in bones.items():
        if len(indices):
            by_mode.setdefault(ob.pose.bones[name].rotation_mode, []).append(name)
    for mode, names in by_mode.items():
        current = np.concatenate([
            np.stack([co[1::2][bones[name][0]] for co in keys[name]], axis=1) for name in names
        ]).astype(float)
        # Through a quaternion, an orthonormal rotation: the foot's basis carries float32
        # rest matrices (1e-7 off), which a direct Euler split near gimbal lock amplifies.
        linear = np.concatenate([bones[name][1][:, :3, :3] for name in names])
        quats = rotations.quat_from_linear(linear)
        if mode == "QUATERNION":
            values = np.where((np.sum(quats * current, axis=1) < 0)[:, None], -quats, quats)
        else:
            values = rotations.quat_to_euler_near(quats, mode, current)
        start = 0
        for name in names:
            indices = bones[name][0]
            for axis, co in enumerate(keys[name]):
                co[1::2][indices] = values[start:start + len(indices), axis]
            start += len(indices)


def copy_bone_keys(source_bag, output_bag, bone_name: str) -> None:
    """Give a bone in ``output_bag`` exactly the source's keys again."""
    prefix = f'pose.bones["{bpy.utils.escape_identifier(bone_name)}"].'
    for fcurve in source_bag.fcurves:
        if not fcurve.data_path.startswith(prefix):
            continue
        target = output_bag.fcurves.find(fcurve.data_path, index=fcurve.array_index)
        if target is None:
            continue
        count = len(fcurve.keyframe_points)
        co = np.empty(2 * count, dtype=np.float32)
        fcurve.keyframe_points.foreach_get("co", co)
        if len(target.keyframe_points) != count:
            target.keyframe_points.clear()
            target.keyframe_points.add(count)
        target.keyframe_points.foreach_set("co", co)
        for attribute in ("handle_left", "handle_right"):
            fcurve.keyframe_points.foreach_get(attribute, co)
            target.keyframe_points.foreach_set(attribute, co)
        for attribute in ("interpolation", "handle_left_type", "handle_right_type"):
            values = np.empty(count, dtype=np.int32)
            fcurve.keyframe_points.foreach_get(attribute, values)
            target.keyframe_points.foreach_set(attribute, values)
        # No fcurve.update(): it would recompute the copied handles (exact copy wanted).
