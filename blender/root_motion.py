"""Root motion for FBX and glTF exports: a baked copy of the bound armature's output.

The path's frame on every key frame of the motion bone, ``P_f`` (world; the path point
on the floor turned to its heading), is ``core.take_root.frames_on_path`` of the solve the
output was written from: the same frame the core route gives a BVH clip.

* ``ROOT_MOTION``: a new bone ``root`` (``core.take_root.root_name``), lined up with the
  world's axes at the world origin, parents the armature's top bones and carries
  ``P_f``: with ``M`` the object matrix (uniform scale ``s``) and ``R = M rest_root = s I``
  its rest in the world, its basis is ``R^-1 P_f R`` (the heading, the travel / ``s``).
  Each top bone keeps its armature-space pose ``A``: basis ``L^-1 A_root^-1 A`` with
  ``L = rest_root^-1 rest_top`` and ``A_root = rest_root basis_root``; every other bone
  keeps its basis, so every joint's world is the output's.
* ``IN_PLACE``: no new bone; each top bone's world becomes ``P_f^-1 W``: in armature
  space ``A' = M^-1 P_f^-1 M A``; the clip stays at the origin facing +X.

The copy (a new object, armature and action, every bone keyed in quaternions on the
motion bone's key frames) is what the exporter writes; the bound armature, its actions
and its binding are left as they were. ``exported`` removes the copy afterwards.
"""

from __future__ import annotations

import contextlib

import bpy
import numpy as np

from ..core.rotations import quat_from_linear
from ..core.solve import solve
from ..core.take_apply import IN_PLACE, ROOT_MOTION
from ..core.take_root import frames_on_path, root_name
from . import io, solver, timing

ROOT_LENGTH = 0.1  # m: the new root bone's length (display only)


def path_frames(ob) -> tuple[np.ndarray, np.ndarray]:
    """The motion bone's key frames (N,) and ``P_f`` (N, 4, 4) of the bound ``ob``.
    ValueError for a timed binding (Length: Curve, Speed, marks): its frames are the timed
    solve's (``blender.timing``), not written here yet."""
    if timing.active(ob):
        raise ValueError("a timed clip (Length: Curve, Speed or marks) is not written with "
                         "root motion yet")
    entry = solver.cached_binding(ob)
    _fingerprint, curve = solver.curve_fingerprint(ob)
    solved = solve(entry.path_binding, curve)
    return entry.frames, frames_on_path(entry.path_binding, solved, entry.fitted,
                                        len(entry.frames))


def _uniform_scale(matrix: np.ndarray, name: str) -> float:
    scales = np.linalg.norm(matrix[:3, :3], axis=0)
    if not np.allclose(scales, scales[0], rtol=1e-5):
        raise ValueError(f"the armature {name!r} is scaled unevenly "
                         f"({', '.join(f'{v:g}' for v in scales)}): root motion needs one "
                         "scale on every axis (apply the scale)")
    return float(scales[0])


def _root_rest(matrix: np.ndarray, scale: float) -> np.ndarray:
    """The root bone's rest (armature space, rigid): world axes at the world origin."""
    rest = np.eye(4)
    rest[:3, :3] = matrix[:3, :3].T / scale
    rest[:3, 3] = -rest[:3, :3] @ matrix[:3, 3] / scale
    return rest


def _add_root_bone(ob, rest: np.ndarray, length: float) -> str:
    """A new bone at ``rest`` parenting the top bones of ``ob`` (edit mode); its name."""
    from mathutils import Matrix

    name = root_name([bone.name for bone in ob.data.bones])
    tops = [bone.name for bone in ob.data.bones if bone.parent is None]
    view_layer = bpy.context.view_layer
    view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        edit_bones = ob.data.edit_bones
        root = edit_bones.new(name)
        root.head, root.tail = (0.0, 0.0, 0.0), (0.0, length, 0.0)
        root.matrix = Matrix(rest.tolist())
        for top in tops:
            edit_bones[top].parent = root
            edit_bones[top].use_connect = False
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    return name


def _bases(ob, bag, frames: np.ndarray) -> dict[str, np.ndarray]:
    return {bone.name: io.read_basis(ob, bag, bone.name, frames) for bone in ob.data.bones}


def _write_keys(ob, bag, frames: np.ndarray, bases: dict[str, np.ndarray]) -> None:
    """Location, quaternion and scale keys of every bone from its bases (N, 4, 4)."""
    writer = io.KeyWriter()
    for name, basis in bases.items():
        linear = basis[:, :3, :3]
        scales = np.linalg.norm(linear, axis=1)
        quaternions = quat_from_linear(linear / scales[:, None, :])
        io.write_bone_motion(ob, bag, name, frames, basis[:, :3, 3], quaternions,
                             writer=writer)
        for index in range(3):
            writer.write(bag, io.bone_path(name, "scale"), index, name, frames,
                         scales[:, index])


def baked_copy(ob, mode: str):
    """A new armature object with ``ob``'s output motion, with a root bone
    (``ROOT_MOTION``) or in place (``IN_PLACE``), in ``ob``'s collections."""
    if mode not in (ROOT_MOTION, IN_PLACE):
        raise ValueError(f"unknown root mode {mode!r}")
    settings = ob.mocap_path
    frames, on_path = path_frames(ob)
    _uniform_scale(np.array(ob.matrix_world), ob.name)
    output = io.channelbag(settings.output_action,
                           settings.output_action.slots.get(settings.source_slot))
    bases = _bases(ob, output, frames)
    suffix = "_root_motion" if mode == ROOT_MOTION else "_in_place"
    copy = bpy.data.objects.new(f"{ob.name}{suffix}", ob.data.copy())
    try:
        _bake(ob, copy, mode, frames, on_path, bases, f"{settings.output_action.name}{suffix}")
    except Exception:  # nothing half-made left behind
        _remove(copy)
        raise
    return copy


def _bake(ob, copy, mode: str, frames, on_path, bases, action_name: str) -> None:
    """Link ``copy`` beside ``ob``, give it the root bone (``ROOT_MOTION``) and key it."""
    matrix = np.array(ob.matrix_world)
    copy.matrix_world = ob.matrix_world
    for collection in ob.users_collection or [bpy.context.scene.collection]:
        collection.objects.link(copy)
    bpy.context.view_layer.update()  # builds the copy's pose
    tops = [bone.name for bone in ob.data.bones if bone.parent is None]
    poses = {top: io.rest_relative(ob.data.bones[top]) @ bases[top] for top in tops}
    if mode == IN_PLACE:
        inverse = np.linalg.inv(matrix)
        for top in tops:
            poses_new = inverse @ np.linalg.inv(on_path) @ matrix @ poses[top]
            bases[top] = np.linalg.inv(io.rest_relative(copy.data.bones[top])) @ poses_new
    else:
        scale = _uniform_scale(matrix, ob.name)
        name = _add_root_bone(copy, _root_rest(matrix, scale), ROOT_LENGTH / scale)
        rest = np.array(copy.data.bones[name].matrix_local)  # as Blender stored it
        world_rest = matrix @ rest
        bases[name] = np.linalg.inv(world_rest) @ on_path @ world_rest
        root_pose = rest @ bases[name]
        for top in tops:
            local = io.rest_relative(copy.data.bones[top])  # rest_root^-1 rest_top
            bases[top] = np.linalg.inv(local) @ np.linalg.inv(root_pose) @ poses[top]
    action = bpy.data.actions.new(action_name)
    copy.animation_data_create()
    copy.animation_data.action = action
    slot = copy.animation_data.action_slot
    if slot is None:
        slot = action.slots.new("OBJECT", copy.name)
        copy.animation_data.action_slot = slot
    _write_keys(copy, io.channelbag(action, slot, ensure=True), frames, bases)


def _remove(copy) -> None:
    """The copy's object, armature and action (when nothing else uses them)."""
    armature = copy.data
    action = copy.animation_data.action if copy.animation_data else None
    bpy.data.objects.remove(copy)
    if armature.users == 0:
        bpy.data.armatures.remove(armature)
    if action is not None and action.users == 0:
        bpy.data.actions.remove(action)


@contextlib.contextmanager
def exported(ob, mode: str):
    """``baked_copy(ob, mode)`` for the block, removed (object, armature, action) after."""
    copy = baked_copy(ob, mode)
    try:
        yield copy
    finally:
        _remove(copy)
