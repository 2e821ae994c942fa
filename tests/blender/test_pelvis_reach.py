"""Lock Feet in Blender where a planted foot lies beyond the leg's reach: the pelvis
offset (core.pelvis_reach) reaches the output root, so the plants hold.

Time progress on the generated walk's path scaled 1.8x: the body runs 1.8x as far in
the same time, and holding a planted foot needs more than the leg's reach plus the
root offset's cap (0.15 legs). The add-on writes the motion bone from the lock's
changes (blender/feet.py), pelvis offset included, with no code of its own.
"""

from __future__ import annotations

import bpy
import numpy as np

from tests.blender.test_feet import (
    assert_plants_hold,
    contacts_of,
    evaluate,
    frames_of,
    import_bvh,
    leg_length,
)

FAR = 1.8


def scale_points(curve_object, factor: float) -> None:
    """The control points scaled horizontally about the first one."""
    points = list(curve_object.data.splines[0].points)
    x0, y0 = points[0].co[0], points[0].co[1]
    for point in points[1:]:
        x, y, z, w = point.co
        point.co = (x0 + factor * (x - x0), y0 + factor * (y - y0), z, w)
    bpy.context.view_layer.update()


def test_lock_feet_holds_a_foot_beyond_reach_by_moving_the_hips(clean_scene, sample_walk_bvh):
    ob = import_bvh(sample_walk_bvh)
    settings = ob.mocap_path
    contacts, frames = contacts_of(settings), frames_of(settings)
    settings.progress = "TIME"
    scale_points(settings.curve, FAR)
    assert settings.status == "LIVE", settings.status_message
    loose = evaluate(ob, ["Hips"], frames)["Hips"]
    settings.lock_feet = True
    assert settings.status == "LIVE", settings.status_message
    assert_plants_hold(ob, contacts, frames)
    hips = evaluate(ob, ["Hips"], frames)["Hips"]
    moved = np.linalg.norm(hips - loose, axis=1).max() / leg_length(ob, "LeftFoot")
    assert moved > 0.15 + 0.01  # beyond the root offset's cap: the pelvis offset
