"""The report JSON of a batch ``apply``: what was done to a clip, measured."""

from __future__ import annotations

import numpy as np

from ..core.skeleton import forward_kinematics
from . import feet as feet_io
from . import io


def clip_report(ob, clip, scene, source_bag, output_bag, timings: dict[str, float]) -> dict:
    settings = ob.mocap_path
    frames = io.bone_key_frames(source_bag, settings.fitted_bone)
    matrix = np.array(ob.matrix_world)
    before = (matrix @ io.pose_matrices(ob, source_bag, settings.fitted_bone, frames))[:, :3, 3]
    after = (matrix @ io.pose_matrices(ob, output_bag, settings.fitted_bone, frames))[:, :3, 3]
    speed_before = np.linalg.norm(np.diff(before[:, :2], axis=0), axis=1)
    speed_after = np.linalg.norm(np.diff(after[:, :2], axis=0), axis=1)
    return {
        "frames": int(clip.num_frames),
        "fps": round(1.0 / clip.frame_time, 6),
        "motion_bone": settings.fitted_bone,
        "fitted_frames": [settings.fitted_frame_start, settings.fitted_frame_end],
        "progress": settings.progress,
        "orientation": settings.orientation,
        "fit": {"rms": settings.fit_rms, "max": settings.fit_max, "units": "m"},
        "path_length": {"original": settings.original_length, "new": settings.edited_length},
        "root_travel": {"original": float(speed_before.sum()), "new": float(speed_after.sum())},
        "timings_s": {name: round(value, 4) for name, value in timings.items()},
    }


def feet_metrics(ob, bag, fps: float) -> dict:
    """Per foot: contact intervals (frames) and the foot slide during them in ``bag``."""
    settings = ob.mocap_path
    frames = io.bone_key_frames(bag, settings.fitted_bone)
    skeleton = io.armature_skeleton(ob)
    world = forward_kinematics(skeleton, io.read_all_basis(ob, bag, frames),
                               np.array(ob.matrix_world))
    legs = feet_io.find_legs(ob, skeleton, settings.fitted_bone, world, settings)
    result = {}
    for leg in legs:
        name = skeleton.names[leg.ankle]
        rows = [(c.frame_start, c.frame_end) for c in settings.contacts if c.foot == name]
        intervals = [(int(np.searchsorted(frames, a - 1e-4)),
                      int(np.searchsorted(frames, b + 1e-4, side="right")) - 1) for a, b in rows]
        slide = feet_io.slide(world, leg, intervals, fps)
        result[name] = {
            "contacts": [list(row) for row in rows],
            "contact_frames": int(sum(b - a + 1 for a, b in rows)),
            "leg_length": leg.leg_length,
            "slide": {key: slide[key] for key in ("mean", "max", "mean_pct", "max_pct",
                                                  "skating_ratio") if key in slide},
        }
    return result
