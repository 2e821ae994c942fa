"""Root motion for game engines, on an applied take's BVH.

The path's own frame on every frame, ``P_f``: the path point the solve used, put on the
floor (z = 0), turned to the path's heading (its yaw only, whatever the orientation
mode), in Blender's world. Frames outside the fitted range (a leading T-pose) keep the nearest
end's frame.

* ``--root-motion``: a new ROOT joint at floor level (``root``) carries ``P_f`` (position
  and a turn about the up axis), and the file's ROOT becomes its child with its motion
  relative to it, ``P_f^-1 W_f``: Unreal, Unity and Godot read the new root's travel as
  root motion. Every joint's world is the same as without it.
* ``--in-place``: the file's ROOT gets ``P_f^-1 W_f`` and nothing carries the travel: the
  clip stays at the origin facing +X (Blender's; BVH +X) for engines that move it.
"""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np

from . import bvh
from .frames import heading_components
from .rotations import quat_rotate, quat_to_matrix
from .skeleton import inverse_similarity
from .take import Take

ROOT_NAME = "root"
ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")


def path_frames(result) -> np.ndarray:
    """``P_f`` (N, 4, 4) of an applied take (``core.take_apply.TakeResult``)."""
    return frames_on_path(result.binding, result.solved, result.fit.fitted,
                          len(result.fit.world))


def frames_on_path(binding, solved, fitted: slice, count: int) -> np.ndarray:
    """``P_f`` (``count``, 4, 4) of a solve: ``binding`` the ``core.solve.PathBinding``,
    ``solved`` its ``SolvedMotion`` on the ``fitted`` frames of ``count``: the path point
    (the solved position less the bound residual, turned with the frame) on the floor,
    turned to its heading; the nearest end's frame outside the fitted range."""
    point = solved.positions - quat_rotate(solved.frame_rotations, binding.residual_translation)
    forward = quat_to_matrix(solved.frame_rotations)[:, :, 0]
    cosine, sine = heading_components(forward)
    on_path = np.zeros((len(point), 4, 4))
    on_path[:, 0, 0], on_path[:, 1, 0] = cosine, sine
    on_path[:, 0, 1], on_path[:, 1, 1] = -sine, cosine
    on_path[:, 2, 2] = on_path[:, 3, 3] = 1.0
    on_path[:, :2, 3] = point[:, :2]
    frames = np.empty((count, 4, 4))
    frames[fitted] = on_path
    frames[: fitted.start] = on_path[0]  # outside the fitted range: the nearest end's
    frames[fitted.stop :] = on_path[-1]
    return frames


def root_name(names, name: str = ROOT_NAME) -> str:
    """``name``, with ``_motion`` added until no joint of ``names`` has it (in any case)."""
    taken = {existing.lower() for existing in names}
    while name.lower() in taken:
        name += "_motion"
    return name


def root_world(take: Take, result) -> np.ndarray:
    """World transforms (N, 4, 4) of the file's ROOT joint after the apply."""
    root = 0
    if result.fit.joint == root:
        return result.world
    return take.world([root])[root]


def _to_bvh(take: Take, world: np.ndarray) -> np.ndarray:
    """Blender-world rigid transforms as transforms of the file's space (units, +Y up):
    ``M^-1 P M`` for the object matrix ``M``."""
    matrix = take.object_matrix
    return inverse_similarity(matrix) @ world @ matrix


def _relative_to(take: Take, frames: np.ndarray, world: np.ndarray) -> np.ndarray:
    """A joint's world ``W`` (object matrix included) relative to the path frames, in the
    file's space: ``M^-1 P^-1 W``."""
    return inverse_similarity(take.object_matrix) @ (inverse_similarity(frames) @ world)


def _check_root(take: Take, what: str) -> None:
    skeleton = take.clip.skeleton
    roots = np.flatnonzero(skeleton.parents < 0)
    if len(roots) != 1:
        raise ValueError(f"{what} needs one ROOT joint; the file has {len(roots)}")
    channels = set(skeleton.channels[0])
    if not set(ROOT_CHANNELS) <= channels:
        raise ValueError(f"{what} needs the ROOT joint {skeleton.names[0]!r} to have position "
                         "and rotation channels on every axis")


def _set_root(clip: bvh.BvhClip, joint: int, local: np.ndarray) -> bvh.BvhClip:
    """``clip`` with ``joint``'s channels set from BVH-space local transforms (N, 4, 4)."""
    rotation = local[:, :3, :3] / np.linalg.norm(local[:, :3, :3], axis=1, keepdims=True)
    clip = bvh.set_joint_rotations(clip, joint, rotation, nearest_existing=True)
    return bvh.set_joint_positions(clip, joint, local[:, :3, 3])


def in_place(take: Take, result) -> bvh.BvhClip:
    """The applied clip with the path's travel removed from its ROOT joint."""
    _check_root(take, "--in-place")
    frames = path_frames(result)
    return _set_root(result.clip, 0, _relative_to(take, frames, root_world(take, result)))


def with_root_joint(take: Take, result, name: str = ROOT_NAME) -> bvh.BvhClip:
    """The applied clip under a new ROOT joint ``name`` carrying the path's frame."""
    _check_root(take, "--root-motion")
    clip = result.clip
    skeleton = clip.skeleton
    name = root_name(skeleton.names, name)
    frames = path_frames(result)
    own = _to_bvh(take, frames)
    local = _relative_to(take, frames, root_world(take, result))
    grown = bvh.BvhSkeleton(
        names=[name, *skeleton.names],
        parents=np.concatenate(([-1], np.where(skeleton.parents < 0, 0, skeleton.parents + 1))),
        offsets=np.vstack((np.zeros(3), skeleton.offsets)),
        channels=[ROOT_CHANNELS, *skeleton.channels],
        end_sites={joint + 1: offset for joint, offset in skeleton.end_sites.items()},
    )
    motion = np.hstack((np.zeros((clip.num_frames, len(ROOT_CHANNELS))), clip.motion))
    formats = None if clip.column_formats is None else \
        (clip.number_format,) * len(ROOT_CHANNELS) + tuple(clip.column_formats)
    grown_clip = replace(clip, skeleton=grown, motion=motion, column_formats=formats,
                         hierarchy_text=_wrapped_hierarchy(clip, name, grown))
    grown_clip = _set_root(grown_clip, 1, local)
    rotation = own[:, :3, :3]
    grown_clip = bvh.set_joint_rotations(grown_clip, 0, rotation)  # continuous headings
    return bvh.set_joint_positions(grown_clip, 0, own[:, :3, 3])


def _wrapped_hierarchy(clip: bvh.BvhClip, name: str, skeleton: bvh.BvhSkeleton) -> str:
    """The file's HIERARCHY text inside a new ROOT ``name``: its lines kept, one tab
    deeper, its ROOT now a JOINT (a hierarchy written otherwise is written afresh)."""
    newline = clip.newline
    lines = clip.hierarchy_text.splitlines(keepends=True)
    if not lines or lines[0].split() != ["HIERARCHY"]:
        return bvh.format_hierarchy(skeleton, newline)
    body = []
    rooted = False
    for line in lines[1:]:
        if not rooted and line.split(None, 1)[:1] == ["ROOT"]:
            line = re.sub(r"\bROOT\b", "JOINT", line, count=1)
            rooted = True
        body.append("\t" + line if line.strip() else line)
    if not rooted:
        return bvh.format_hierarchy(skeleton, newline)
    if body and not body[-1].endswith(("\n", "\r")):
        body[-1] += newline
    head = [f"HIERARCHY{newline}", f"ROOT {name}{newline}", f"{{{newline}",
            f"\tOFFSET 0.000000 0.000000 0.000000{newline}",
            f"\tCHANNELS {len(ROOT_CHANNELS)} {' '.join(ROOT_CHANNELS)}{newline}"]
    return "".join(head + body) + f"}}{newline}"
