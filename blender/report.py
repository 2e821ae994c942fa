"""The report JSON of a batch ``apply``: what was done to a clip, measured.

One document per clip (``REPORT_FORMAT``). Lengths are metres (Blender's world after the
import, Z up), times seconds, frames the scene's frame numbers; the units of every field
are written into the document (``UNITS``). The foot contacts are listed once, per foot
(``contacts``); the slide during them is measured on the source, on the new path
unlocked and (with ``--feet lock``) locked (``feet``, filled in by the batch from
``feet_metrics``).
"""

from __future__ import annotations

import numpy as np

from ..core.skeleton import forward_kinematics
from . import feet as feet_io
from . import io

REPORT_FORMAT = "mocap-path-report/1"
UNITS = {
    "length": "m",
    "time": "s",
    "frames": "scene frame numbers; contact intervals [first, last], both planted",
    "fps": "frames per second: the nearest common rate to 1 / frame_time_s (fps_exact)",
    "slide.mean, slide.max": "m per frame (the planted point's horizontal step)",
    "slide.mean_per_s, slide.max_per_s": "m per second (per frame x fps)",
    "slide.mean_pct, slide.max_pct": "% of the foot's leg_length per frame",
    "slide.max_drift": "m from where the contact started; max_drift_pct: % of leg_length",
    "slide.skating_ratio": "share (0-1) of contact steps over skate_threshold (m per frame)",
}
_SLIDE_KEYS = ("steps", "mean", "max", "mean_pct", "max_pct", "max_drift", "max_drift_pct",
               "skating_ratio", "skate_threshold")
# NTSC rates (n * 1000 / 1001), besides the whole numbers, that a frame time can stand for
_NTSC_BASES = (24, 30, 48, 60, 120, 240)


def nominal_fps(frame_time: float) -> float:
    """The frame rate a frame time (s) stands for: a whole number (30, 120) or an NTSC
    rate (29.97, 59.94) whose frame time is within 1e-4 relative or 5 us of it (BVH files
    write frame times to 5-7 digits: 0.033333 is 30.00003 fps), else ``1 / frame_time``
    to 3 decimals."""
    exact = 1.0 / frame_time
    whole = max(1.0, float(round(exact)))
    candidates = [whole, *(n * 1000.0 / 1001.0 for n in _NTSC_BASES)]
    best = min(candidates, key=lambda rate: abs(1.0 / rate - frame_time))
    if abs(1.0 / best - frame_time) <= max(1e-4 * frame_time, 5e-6):
        return int(best) if best == whole else round(best, 3)
    return round(exact, 3)


def clip_report(ob, clip, scene, source_bag, output_bag, timings: dict[str, float]) -> dict:
    settings = ob.mocap_path
    frames = io.bone_key_frames(source_bag, settings.fitted_bone)
    matrix = np.array(ob.matrix_world)
    before = (matrix @ io.pose_matrices(ob, source_bag, settings.fitted_bone, frames))[:, :3, 3]
    after = (matrix @ io.pose_matrices(ob, output_bag, settings.fitted_bone, frames))[:, :3, 3]
    speed_before = np.linalg.norm(np.diff(before[:, :2], axis=0), axis=1)
    speed_after = np.linalg.norm(np.diff(after[:, :2], axis=0), axis=1)
    return {
        "format": REPORT_FORMAT,
        "units": dict(UNITS),
        "frames": int(clip.num_frames),
        "fps": nominal_fps(clip.frame_time),
        "fps_exact": 1.0 / clip.frame_time,
        "frame_time_s": clip.frame_time,
        "motion_bone": settings.fitted_bone,
        "fitted_frames": [settings.fitted_frame_start, settings.fitted_frame_end],
        "progress": settings.progress,
        "orientation": settings.orientation,
        "fit": {"rms": settings.fit_rms, "max": settings.fit_max},
        "path_length": {"original": settings.original_length, "new": settings.edited_length},
        "root_travel": {"original": float(speed_before.sum()), "new": float(speed_after.sum())},
        "timings_s": {name: round(value, 4) for name, value in timings.items()},
        "contacts": contacts(ob, source_bag),
    }


def bound_legs(ob, bag):
    """The bound motion's key frames, world matrices (N, B, 4, 4) in ``bag`` and legs."""
    settings = ob.mocap_path
    frames = io.bone_key_frames(bag, settings.fitted_bone)
    skeleton = io.armature_skeleton(ob)
    world = forward_kinematics(skeleton, io.read_all_basis(ob, bag, frames),
                               np.array(ob.matrix_world))
    legs = feet_io.find_legs(ob, skeleton, settings.fitted_bone, world, settings)
    return frames, skeleton, world, legs


def _rows(settings, foot: str) -> list[tuple[float, float]]:
    return [(c.frame_start, c.frame_end) for c in settings.contacts if c.foot == foot]


def contact_intervals(settings, foot: str, frames: np.ndarray) -> list[tuple[int, int]]:
    """The foot's contacts as (first, last) indices into the key ``frames``."""
    return [(int(np.searchsorted(frames, a - 1e-4)),
             int(np.searchsorted(frames, b + 1e-4, side="right")) - 1)
            for a, b in _rows(settings, foot)]


def contacts(ob, bag) -> dict:
    """Per foot (ankle bone): its contact intervals, their frame count and its leg length."""
    settings = ob.mocap_path
    _frames, skeleton, _world, legs = bound_legs(ob, bag)
    result = {}
    for leg in legs:
        rows = _rows(settings, skeleton.names[leg.ankle])
        result[skeleton.names[leg.ankle]] = {
            "intervals": [list(row) for row in rows],
            "frame_count": int(sum(b - a + 1 for a, b in rows)),
            "leg_length": leg.leg_length,
        }
    return result


def feet_metrics(ob, bag, fps: float) -> dict:
    """Per foot: the foot slide during its contacts in ``bag`` (``core.contacts.foot_slide``),
    per frame and per second (``fps``: the scene's frame rate)."""
    settings = ob.mocap_path
    frames, skeleton, world, legs = bound_legs(ob, bag)
    result = {}
    for leg in legs:
        intervals = contact_intervals(settings, skeleton.names[leg.ankle], frames)
        slide = feet_io.slide(world, leg, intervals, fps)
        kept = {key: slide[key] for key in _SLIDE_KEYS if key in slide}
        kept["mean_per_s"] = slide["mean"] * fps
        kept["max_per_s"] = slide["max"] * fps
        result[skeleton.names[leg.ankle]] = {"slide": kept}
    return result
