"""Root tracks of the generated walk (``core.sample_clip``) for fit tests and the bench.

* ``walk_track``: the walk's motion joint in Blender's frame (Z up, metres), with its
  leg length (thigh + shin): straight, with a standing pause in the middle.
* ``turned``: the same track carried round a left turn: forward distance ``d`` along the
  walk becomes arc length along a path that runs straight for ``start``, turns through
  ``degrees`` on a circle of radius ``radius``, then runs straight; the sideways sway
  stays sideways to the path and the facing turns with it.
* ``with_leading_jump``: a first frame put before the track at ``offset`` from its start,
  unrotated: the T-pose frame some conversions write with a root position of its own.
"""

from __future__ import annotations

import numpy as np

from . import bvh, skeleton
from .fit_quality import mean_leg_length
from .rotations import quat_from_matrix, quat_multiply, yaw_quat
from .sample_clip import make_walk_clip
from .track import RootTrack

CM = 0.01  # the walk's BVH unit, metres


def walk_track(seed: int = 0, fps: float = 30.0) -> tuple[RootTrack, float]:
    """The generated walk's root track (Z up, metres) and its mean leg length (m)."""
    clip = make_walk_clip(seed=seed, fps=fps)
    skel, basis = bvh.from_bvh(clip)
    top = bvh.bvh_object_matrix(CM)
    world = skeleton.forward_kinematics(skel, basis, top)
    motion = bvh.motion_joint(clip)
    track = RootTrack(np.arange(len(world), dtype=float), world[:, motion, :3, 3],
                      quat_from_matrix(world[:, motion, :3, :3]))
    return track, mean_leg_length(skel, motion, skeleton.rest_pose(skel, top))


def turned(track: RootTrack, degrees: float = 90.0, radius: float = 1.5,
           start: float = 1.5) -> RootTrack:
    """``track`` carried round a left turn (lengths in the track's units, see the doc)."""
    origin = track.positions[0]
    forward = track.positions[-1, :2] - origin[:2]
    forward = np.append(forward / np.linalg.norm(forward), 0.0)
    left = np.cross([0.0, 0.0, 1.0], forward)
    offset = track.positions - origin
    along, side = offset @ forward, offset @ left
    total = np.radians(degrees)
    angle = np.clip(along - start, 0.0, radius * total) / radius
    after = np.maximum(along - start - radius * total, 0.0)
    centre = (np.minimum(along, start)[:, None] * forward
              + radius * (np.sin(angle)[:, None] * forward
                          + (1.0 - np.cos(angle))[:, None] * left)
              + after[:, None] * (np.cos(total) * forward + np.sin(total) * left))
    sideways = -np.sin(angle)[:, None] * forward + np.cos(angle)[:, None] * left
    positions = origin + centre + side[:, None] * sideways
    positions[:, 2] = track.positions[:, 2]
    rotations = quat_multiply(yaw_quat(angle), track.rotations)
    return RootTrack(track.frames, positions, rotations)


def with_leading_jump(track: RootTrack, offset) -> RootTrack:
    """``track`` with an unrotated first frame at ``track.positions[0] + offset``."""
    first = track.positions[:1] + np.asarray(offset, dtype=float)
    return RootTrack(
        np.concatenate(([track.frames[0] - 1.0], track.frames)),
        np.vstack((first, track.positions)),
        np.vstack(([[1.0, 0.0, 0.0, 0.0]], track.rotations)),
    )
