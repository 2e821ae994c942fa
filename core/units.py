"""A BVH file's units and frame rate as the import sets them up.

Scale: the file's unit is guessed from the skeleton's standing height (centimetres,
inches, CMU units or metres). Frame rate: the scene's ``fps / fps_base`` made from the
file's frame time, a whole number of frames per second when the frame time is within
0.1 % of one (``Frame Time: .0083333`` is 120 fps, not 120.0048).
"""

from __future__ import annotations

import numpy as np

KNOWN_UNITS = {"metres": 1.0, "centimetres": 0.01, "inches": 0.0254, "CMU units": 0.056444}
STANDING_HEIGHT = 1.7  # metres, a typical adult


def guess_scale(skeleton) -> tuple[float, str]:
    """Metres per file unit of a ``core.bvh.BvhSkeleton``: the known unit that makes the
    rest pose about 1.7 m across.

    The largest extent of the rest pose is the height, or the arm span in a T-pose;
    both are about a person's height.
    """
    rest = skeleton.rest_positions()
    ends = [rest[j] + offset for j, offset in skeleton.end_sites.items()]
    points = np.vstack([rest] + [np.asarray(ends).reshape(-1, 3)])
    height = float(np.ptp(points, axis=0).max()) or 1.0
    name = min(KNOWN_UNITS, key=lambda unit: abs(np.log(height * KNOWN_UNITS[unit] /
                                                         STANDING_HEIGHT)))
    return KNOWN_UNITS[name], name


def scene_rate(frame_time: float) -> tuple[int, float]:
    """The scene's ``(fps, fps_base)`` for a file's frame time (seconds)."""
    fps = 1.0 / frame_time
    rounded = round(fps)
    if abs(fps - rounded) < 1e-3 * fps:
        return rounded, 1.0
    return max(1, round(fps)), round(fps) / fps


def scene_fps(frame_time: float) -> float:
    """Frames per second the scene plays a file of ``frame_time`` at (``fps / fps_base``)."""
    fps, base = scene_rate(frame_time)
    return fps / base
