"""Drags on a Length: Curve binding reuse what a step shares with the one before (the
build's plays and held frames per times, the timed root's linear parts per rotations):
every step, whether its frame count stays or changes, after a Speed change or a cache
dropped (undo, file load), shows the pose a whole re-solve gives."""

from __future__ import annotations

import bpy
import numpy as np

from tests.blender.test_live_drag import live_drags, pose_now, whole_solve  # noqa: F401
from tests.blender.test_timing import live_timed, scale_curve  # noqa: F401 - a fixture


def frame_count(mp, ob) -> int:
    return len(mp.blender.solver.cached_binding(ob).timed.cached.frames)


def assert_shows_the_whole_solve(mp, ob) -> None:
    assert ob.mocap_path.feet_pending and ob.mocap_path.status == "LIVE", \
        ob.mocap_path.status_message
    shown = pose_now(ob)
    _keys, whole_pose = whole_solve(mp, ob)
    np.testing.assert_allclose(shown, whole_pose, atol=1e-4)


def test_drag_steps_show_the_whole_solve_as_the_frame_count_stays_and_changes(live_timed):
    mp, ob = live_timed
    bpy.context.scene.frame_set(150)
    counts = [frame_count(mp, ob)]
    # a hair (the count stays: the kept plays serve), twice, then a stride step and more
    for factor in (1.0002, 0.9998, 1.03, 1.0002, 0.96):
        scale_curve(ob, factor)  # a drag step: the frame on screen only
        counts.append(frame_count(mp, ob))
        assert_shows_the_whole_solve(mp, ob)
    steps = np.diff(counts)
    assert (steps == 0).any() and (steps != 0).any(), counts  # both cases were met


def test_a_drag_after_a_speed_change_or_a_dropped_cache_shows_the_whole_solve(live_timed):
    mp, ob = live_timed
    bpy.context.scene.frame_set(120)
    scale_curve(ob, 1.0002)
    assert_shows_the_whole_solve(mp, ob)
    ob.mocap_path.speed = 1.1  # a settings change: re-solved whole, other times
    scale_curve(ob, 0.9998)
    assert_shows_the_whole_solve(mp, ob)
    mp.blender.solver.clear_cache()  # what undo and a file load do
    scale_curve(ob, 1.0002)
    assert_shows_the_whole_solve(mp, ob)


def test_the_timed_roots_linear_parts_are_kept_by_their_bytes(live_drags):
    """``solver._linear_parts``: kept (the same arrays) for the same rotations, made
    afresh for others (equal to making them unkept), not kept for an untimed binding's
    (``keep`` False), forgotten with the caches."""
    solver = live_drags.blender.solver
    solver.clear_cache()
    angle = np.linspace(0.0, 1.0, 20)
    linear = np.zeros((20, 3, 3))
    linear[:, 0, 0] = linear[:, 1, 1] = np.cos(angle)
    linear[:, 0, 1], linear[:, 1, 0] = -np.sin(angle), np.sin(angle)
    linear[:, 2, 2] = 1.0
    parent = np.broadcast_to(np.eye(4), (20, 4, 4))
    kept = solver._linear_parts(linear, parent, keep=True)
    assert solver._linear_parts(linear.copy(), parent, keep=True) is kept
    assert kept[1] and kept[3]  # rigid, one parent matrix
    scaled = 2.0 * linear
    other = solver._linear_parts(scaled, parent, keep=True)
    assert other is not kept and not other[1]
    fresh = solver._linear_parts(scaled, parent)
    np.testing.assert_array_equal(other[0], fresh[0])
    assert solver._linear_parts(scaled, parent) is not fresh  # unkept: made each time
    solver.clear_cache()
    assert solver._linear_parts(linear, parent, keep=True) is not kept
