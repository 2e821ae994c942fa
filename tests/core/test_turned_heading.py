"""PROJECTED through a reversal the root turns through: the root's rotation rides on a
frame direction of its own (``PathBinding.heading_distance``, ``core.solve``)."""

from dataclasses import replace

import numpy as np
import pytest

from bench.metrics import run_drift, runs, standing_mask
from core.arc_length import ArcLengthTable
from core.curves import NurbsCurve
from core.fit import fit_path
from core.rotations import yaw_quat
from core.solve import bind, solve, stretched_binding
from core.timing_path import stretched_curve
from core.track import RootTrack
from tests.core.test_held_reversals import assert_reproduces_and_moves_rigidly
from tests.core.test_path_window import jump_ratio

FPS = 60


def turnaround(stand=2.0, gap=0.1):
    """Out 3 m along +X at 1 m/s, ``stand`` s on the spot turning half a turn to the
    right (eased), back 3 m, stepping ``gap`` m to the left over the first 0.5 m: the
    path (9 points, cubic) doubles back turning left, the actor turns right through it
    (the jumps clip's turnaround); and that path."""
    t = np.arange(int((6.0 + stand) * FPS)) / FPS
    ease = np.clip((t - 3.0) / stand, 0.0, 1.0)
    x = np.minimum(t, 3.0) - np.clip(t - 3.0 - stand, 0.0, 3.0)
    y = gap * np.clip(t - 3.0 - stand, 0.0, 0.5) / 0.5
    positions = np.stack((x, y, np.full_like(t, 0.95)), axis=1)
    yaw = -np.pi * ease * ease * (3.0 - 2.0 * ease)
    track = RootTrack(np.arange(len(t)), positions, yaw_quat(yaw))
    return track, fit_path(track, degree=3, control_points=9, method="POLYNOMIAL").curve


def opened_right(curve, metres=1.0, index=3):
    """``curve`` with control point ``index`` (before the apex) moved ``metres`` left:
    the outbound leg bows left, so the path turns right into the return (the cusp
    opened the other way, as the jumps clip's point 6 dragged two legs)."""
    points = curve.points.copy()
    points[index, 1] += metres
    return NurbsCurve(points, order=curve.order)


def yaw_steps(rotations):
    """Absolute yaw change per frame (radians) of rotations (N, 4)."""
    return np.abs(np.diff(np.unwrap(2.0 * np.arctan2(rotations[:, 3], rotations[:, 0]))))


def test_the_turnaround_is_turned_through_and_gets_its_own_heading():
    track, curve = turnaround()
    binding = bind(track, curve, "PROJECTED", fps=FPS)
    assert len(binding.path.held) == 0 and len(binding.path.turned) == 1
    assert binding.heading_distance is not None
    inside = ((binding.distance > binding.path.turned[0, 0])
              & (binding.distance < binding.path.turned[0, 1]))
    # over the stand the progress is held and the heading moves on at Arc Length's pace
    stand = runs(standing_mask(track.positions, FPS))[0]
    held = binding.distance[stand[0]:stand[1]]
    assert np.ptp(held) < 1e-9
    assert np.ptp(binding.heading_distance[stand[0]:stand[1]]) > 0.1
    assert inside.any()
    # other modes, and PROJECTED without a frame rate, keep one distance
    assert bind(track, curve, "ARC_LENGTH", fps=FPS).heading_distance is None
    assert bind(track, curve, "PROJECTED").heading_distance is None


def test_opening_the_turnaround_the_other_way_spreads_the_bodys_turn():
    """The edit turns the path right where the bound one doubles back left, so the frame
    turns a whole turn more relative to the body (the source's -180 degrees become
    -540: the edit's own doing). Held over the stand, the frame's half turn landed on the
    frames after it: the body turned 6.1 degrees a frame at frame 308 (the source's
    largest 2.25), the root, hand and head 3.58x their largest source steps. With the
    heading at Arc Length's pace through the turnaround: 4.25 degrees a frame, 2.33x."""
    track, curve = turnaround()
    binding = bind(track, curve, "PROJECTED", fps=FPS)
    solved = solve(binding, opened_right(curve))
    assert np.degrees(yaw_steps(solved.rotations).max()) < 5.0
    assert jump_ratio(track, solved) < 2.8


def test_the_positions_keep_the_held_frame_so_a_stand_drifts_as_in_the_source():
    """The root's position rides on the frame at the held progress, as without a heading
    of its own: every edit leaves the same positions, the stand moved rigidly."""
    track, curve = turnaround()
    binding = bind(track, curve, "PROJECTED", fps=FPS)
    for edited in (opened_right(curve), opened_right(curve, -1.0, 5)):
        solved = solve(binding, edited)
        alone = solve(replace(binding, heading_distance=None), edited)
        np.testing.assert_array_equal(solved.positions, alone.positions)
        np.testing.assert_array_equal(solved.frame_rotations, alone.frame_rotations)
        for start, stop in runs(standing_mask(track.positions, FPS)):
            assert run_drift(solved.positions, start, stop) == pytest.approx(
                run_drift(track.positions, start, stop), abs=1e-9)


@pytest.mark.parametrize("orientation", ["HEADING", "TANGENT"])
def test_a_turnaround_binding_reproduces_its_track_and_a_rigid_move_changes_no_step(
        orientation):
    track, curve = turnaround()
    binding = bind(track, curve, "PROJECTED", orientation, fps=FPS)
    assert binding.heading_distance is not None
    assert_reproduces_and_moves_rigidly(binding, track, curve)


def test_a_turnaround_solved_on_some_frames_equals_the_whole_solve_there():
    track, curve = turnaround()
    binding = bind(track, curve, "PROJECTED", fps=FPS)
    edited = opened_right(curve)
    frames = np.arange(150, 400, 7)
    whole, some = solve(binding, edited), solve(binding, edited, frames)
    np.testing.assert_allclose(some.positions, whole.positions[frames], atol=1e-12)
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", some.rotations,
                                                whole.rotations[frames])), 1.0, atol=1e-12)
    alone = bind(track, curve, "PROJECTED", fps=FPS, frames=frames)
    np.testing.assert_allclose(alone.heading_distance, binding.heading_distance[frames])
    np.testing.assert_allclose(alone.residual_rotation, binding.residual_rotation[frames])


def test_a_stretched_turnaround_binding_is_the_stretched_track_bound_again():
    """``stretched_binding`` stretches the heading's distances with the progress: the
    same motion as binding the stretched track to the stretched curve (windows of 0.3 m,
    as in test_held_reversals: exact where the two windows are one). At 1.4x or 1.5x
    the progress itself differs by about a centimetre after the stand, with or without
    a heading of its own: ``progress.hold_standing`` eases out over a whole number of
    frames, which rounds differently there."""
    track, curve = turnaround()
    factor, about, window = 1.25, track.positions[0], 0.3
    moved = track.positions.copy()
    moved[:, :2] = about[:2] + factor * (moved[:, :2] - about[:2])
    long_track = RootTrack(track.frames, moved, track.rotations)
    long_curve = stretched_curve(curve, about, factor)
    base = bind(track, curve, "PROJECTED", heading_window=window, fps=FPS)
    assert base.heading_distance is not None and base.point_window == window
    table = ArcLengthTable.for_curve(curve).stretched(factor)
    stretched = stretched_binding(base, factor, about, table)
    fresh = bind(long_track, long_curve, "PROJECTED", heading_window=window * factor, fps=FPS)
    np.testing.assert_allclose(stretched.heading_distance, fresh.heading_distance, atol=1e-9)
    edited = opened_right(long_curve, factor)
    got, want = solve(stretched, edited), solve(fresh, edited)
    np.testing.assert_allclose(got.positions, want.positions, atol=1e-8)
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", got.rotations, want.rotations)),
                               1.0, atol=1e-9)
