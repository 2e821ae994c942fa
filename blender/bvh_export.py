"""Write the re-solved motion back into the input BVH's own layout.

Blender's BVH exporter writes Blender's axes and its own channels; this writer keeps
the input's hierarchy, joint names, channel layout, rotation orders, units and frame
time, and rewrites only the channels of the bones whose keys changed, so the result
diffs against the input. Axes: Blender (x, y, z) = BVH (x, -z, y) * scale.
"""

from __future__ import annotations

import numpy as np

from ..core import bvh
from . import io


def _to_bvh_space(matrices: np.ndarray, scale: float) -> np.ndarray:
    """Blender world transforms (..., 4, 4) expressed in BVH axes and units."""
    converted = matrices.copy()
    converted[..., :3, :3] = bvh.BVH_TO_Z_UP.T @ matrices[..., :3, :3] @ bvh.BVH_TO_Z_UP
    converted[..., :3, 3] = matrices[..., :3, 3] @ bvh.BVH_TO_Z_UP / scale
    return converted


def retargeted_clip(clip: bvh.BvhClip, ob, source_bag, output_bag, scale: float) -> bvh.BvhClip:
    """``clip`` with the channels of every bone changed in ``output_bag`` rewritten."""
    changed = io.changed_bones(source_bag, output_bag)
    skeleton = clip.skeleton
    joints = [j for j, name in enumerate(skeleton.names) if name in changed]
    if not joints:
        return clip
    frames = np.arange(clip.num_frames, dtype=float) + 1.0
    poses = io.all_pose_matrices(ob, output_bag, frames)
    object_matrix = np.array(ob.matrix_world)
    rest_positions = skeleton.rest_positions()
    world_bvh: dict[int, np.ndarray] = {}

    def joint_world(j: int) -> np.ndarray:
        if j not in world_bvh:
            name = skeleton.names[j]
            rest_world = object_matrix @ np.array(ob.data.bones[name].matrix_local)
            delta = object_matrix @ poses[name] @ np.linalg.inv(rest_world)
            rest = np.eye(4)
            rest[:3, 3] = rest_positions[j]
            world_bvh[j] = _to_bvh_space(delta, scale) @ rest
        return world_bvh[j]

    result = clip
    for j in joints:
        parent = skeleton.parents[j]
        local = joint_world(j) if parent < 0 else np.linalg.solve(joint_world(parent),
                                                                   joint_world(j))
        rotation = local[:, :3, :3] / np.linalg.norm(local[:, :3, :3], axis=1, keepdims=True)
        result = bvh.set_joint_rotations(result, j, rotation, nearest_existing=True)
        if skeleton.has_position(j):
            result = bvh.set_joint_positions(result, j, local[:, :3, 3])
    return result
