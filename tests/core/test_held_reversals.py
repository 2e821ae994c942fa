"""Reversals the motion does not turn through are held (``core.held_reversals``)."""

import numpy as np
import pytest

from core.arc_length import ArcLengthTable
from core.curves import NurbsCurve
from core.fit import fit_path, fit_through_ends
from core.progress import SPEED_LIMIT
from core.rotations import yaw_quat
from core.solve import bind, solve, stretched_binding
from core.timing_path import stretched_curve
from core.track import RootTrack
from tests.core.test_path_window import jump_ratio, largest_steps, scaled

FPS = 60
MODES = ["TIME", "ARC_LENGTH", "PROJECTED"]  # every mode holds (PROJECTED: core.held_pace)
HOLDING = ["TIME", "ARC_LENGTH"]  # ... and, on the hand-drawn hairpin, turns under 1 degree a frame
# Points carried by the root, as a body's joints are: the root, a hand, the head (metres).


def hairpin(side, gap=0.1, turn=0.0):
    """Out 3 m along +X and back 3 m, the return ``side`` (+1 left, -1 right) ``gap`` m
    off, the return leg turned ``turn`` radians about the apex: a reversal whose
    turning sense is the sign of that offset."""
    points = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0.5 * gap * side, 0],
                       [2, gap * side, 0], [1, gap * side, 0], [0, gap * side, 0]], float)
    apex = points[3].copy()
    c, s = np.cos(turn), np.sin(turn)
    back = points[4:] - apex
    points[4:, 0] = apex[0] + c * back[:, 0] - s * back[:, 1]
    points[4:, 1] = apex[1] + s * back[:, 0] + c * back[:, 1]
    return NurbsCurve(points, order=4)


def side_stepper(facing_turn=0.0):
    """A dancer stepping along ``hairpin(-1)`` at 1 m/s, out and back, facing +Y the
    whole way (the root's heading turns ``facing_turn`` radians, eased, at the apex): it
    moves sideways and does not turn where its path doubles back."""
    curve = hairpin(-1.0)
    table = ArcLengthTable.for_curve(curve)
    t = np.arange(int(table.length * FPS)) / FPS
    positions = curve.evaluate(table.u_of_s(np.minimum(t, table.length)), 0)[0]
    positions[:, 2] = 0.95
    ease = np.clip(t / t[-1] * 2.0 - 0.5, 0.0, 1.0)
    yaw = 0.5 * np.pi + facing_turn * ease * ease * (3.0 - 2.0 * ease)
    return RootTrack(np.arange(len(t)), positions, yaw_quat(yaw)), curve


def frame_headings(solved):
    w, z = solved.frame_rotations[:, 0], solved.frame_rotations[:, 3]
    return np.unwrap(2.0 * np.arctan2(z, w))


@pytest.mark.parametrize("mode", HOLDING)
def test_an_edit_that_widens_a_held_reversal_and_flips_its_sense_does_not_whip(mode):
    """The side-stepper's path doubles back to the right (0.1 m); the edit's returns
    0.6 m to the left: through a 1 m window its chord stays over ``REVERSAL_CHORD`` (not
    a reversal there, so its sense is not matched to the bound one's) and its heading
    swings left, a whole turn from the bound right swing. A frame that swings with the
    path puts that turn on the body: the dancer spins a whole turn (3.5 degrees a
    frame, the hand 4.1x its largest source step). Held, the frame loses the swing's
    nearest odd half turns either way: the body turns 0.6 degrees a frame at most, 0.7
    rad in all (the widened hairpin's chords), the hand 1.38x (crossing the wider gap)."""
    track, curve = side_stepper()
    binding = bind(track, curve, mode, heading_window=1.0, fps=FPS)
    solved = solve(binding, hairpin(1.0, gap=0.6))
    heading = np.unwrap(2.0 * np.arctan2(solved.rotations[:, 3], solved.rotations[:, 0]))
    assert np.ptp(heading) < 1.0  # the dancer still faces about the way it did
    assert np.abs(np.diff(heading)).max() < np.radians(1.0)
    assert jump_ratio(track, solved) < 1.5


@pytest.mark.parametrize("mode", MODES)
def test_a_held_reversal_follows_a_turn_of_the_path_past_it(mode):
    """The return leg turned 0.2 rad about the apex: the held frame past the reversal
    turns 0.2 rad with it (the residual heading kept, so the body faces 0.2 rad round)."""
    track, curve = side_stepper()
    binding = bind(track, curve, mode, fps=FPS)
    bound = frame_headings(solve(binding, curve))
    turned = frame_headings(solve(binding, hairpin(-1.0, turn=0.2)))
    assert np.ptp(bound) < 0.5  # held: the frame does not swing half a turn
    assert turned[-1] - turned[0] - (bound[-1] - bound[0]) == pytest.approx(0.2, abs=0.02)


@pytest.mark.parametrize("mode", MODES)
def test_a_walker_that_turns_back_with_its_path_still_turns_the_frame(mode):
    """Out 3 m, a half turn on the spot, back 2 m: the walker turns with the path, so
    the reversal is not held and the frame swings half a turn through it."""
    t = np.arange(6 * FPS) / FPS
    ease = np.clip(t - 3.0, 0.0, 1.0)
    x = np.minimum(t, 3.0) - np.clip(t - 4.0, 0.0, 2.0)
    positions = np.stack((x, 0.02 * np.sin(2 * np.pi * t), np.full_like(t, 0.95)), axis=1)
    track = RootTrack(np.arange(len(t)), positions,
                      yaw_quat(np.pi * ease * ease * (3.0 - 2.0 * ease)))
    fit = fit_path(track, degree=3, control_points=9, method="POLYNOMIAL")
    binding = bind(track, fit.curve, mode, fps=FPS)
    assert binding.path.held is not None and len(binding.path.held) == 0
    heading = frame_headings(solve(binding, fit.curve))
    assert abs(heading[-1] - heading[0]) == pytest.approx(np.pi, abs=0.3)


def test_a_dancer_that_turns_through_a_reversal_is_not_held():
    """Facing +Y out and -Y back (a half turn at the apex): it turns with the path."""
    track, curve = side_stepper(facing_turn=np.pi)
    binding = bind(track, curve, "ARC_LENGTH", fps=FPS)
    assert len(binding.path.held) == 0
    held_track, _ = side_stepper()
    assert len(bind(held_track, curve, "ARC_LENGTH", fps=FPS).path.held) == 1


@pytest.mark.parametrize("mode", MODES)
def test_a_held_binding_reproduces_its_track_and_a_rigid_move_changes_no_step(mode):
    track, curve = side_stepper()
    binding = bind(track, curve, mode, fps=FPS)
    assert len(binding.path.held) == 1
    assert_reproduces_and_moves_rigidly(binding, track, curve)


def assert_reproduces_and_moves_rigidly(binding, track, curve) -> None:
    """``binding`` of ``track`` to ``curve`` gives the track back on the curve (on the
    bound curve's path and on one made afresh), and the curve turned 0.7 rad and moved
    changes no step of the motion."""
    for on_bound in (False, True):
        same = solve(binding, curve, on_bound=on_bound)
        np.testing.assert_allclose(same.positions, track.positions, atol=1e-9)
        np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", same.rotations,
                                                    track.rotations)), 1.0, atol=1e-12)
    c, s = np.cos(0.7), np.sin(0.7)
    points = curve.points @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    moved = NurbsCurve(points + np.array([4.0, -2.0, 0.0]), order=4)
    steps = largest_steps(*_pose(solve(binding, moved)))
    np.testing.assert_allclose(steps, largest_steps(track.positions, track.rotations),
                               rtol=1e-6)


def _pose(solved):
    return solved.positions, solved.rotations


@pytest.mark.parametrize("mode", MODES)
def test_a_stretched_held_binding_is_the_stretched_track_bound_again(mode):
    """``stretched_binding`` keeps the held reversals (their curve parameters, the arc
    length past an end times the factor): the same motion as binding the stretched
    track to the stretched curve."""
    track, curve = side_stepper()
    factor, about = 1.4, track.positions[0]
    # PROJECTED's root is on its path: its origins' window is half the root's height
    # unless the heading's is shorter, and that one does not stretch (exact only where
    # the two windows are one, as in test_solve's stretched binding)
    window = 0.3 if mode == "PROJECTED" else 1.0
    moved = track.positions.copy()
    moved[:, :2] = about[:2] + factor * (moved[:, :2] - about[:2])
    long_track = RootTrack(track.frames, moved, track.rotations)
    long_curve = stretched_curve(curve, about, factor)
    base = bind(track, curve, mode, heading_window=window, fps=FPS)
    assert len(base.path.held) == 1
    assert base.point_window == window
    table = ArcLengthTable.for_curve(curve).stretched(factor)
    stretched = stretched_binding(base, factor, about, table)
    fresh = bind(long_track, long_curve, mode, heading_window=window * factor, fps=FPS)
    edited = hairpin(1.0, gap=0.6 * factor)
    got, want = solve(stretched, edited), solve(fresh, edited)
    np.testing.assert_allclose(got.positions, want.positions, atol=1e-8)
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", got.rotations, want.rotations)),
                               1.0, atol=1e-9)


def test_a_projected_side_stepper_does_not_spin_where_an_edit_flips_its_reversal():
    """PROJECTED holds the side-stepper's reversal too (``core.held_pace``): the edit
    that widens it and flips its sense (the whip test above) turns the dancer 0.7 rad
    in all, the hand 1.96x its largest source step. Swinging with the path (PROJECTED
    unheld) the frame turned a whole turn (6.28 rad, 5.6 degrees a frame, 3.77x)."""
    track, curve = side_stepper()
    binding = bind(track, curve, "PROJECTED", heading_window=1.0, fps=FPS)
    assert len(binding.path.held) == 1
    solved = solve(binding, hairpin(1.0, gap=0.6))
    heading = np.unwrap(2.0 * np.arctan2(solved.rotations[:, 3], solved.rotations[:, 0]))
    assert np.ptp(heading) < 1.0
    assert np.abs(np.diff(heading)).max() < np.radians(2.0)
    assert jump_ratio(track, solved) < 2.5


def rounding_side_stepper(radius=0.1, leg=3.0):
    """Out ``leg`` m along +X at 1 m/s, round a half circle of ``radius`` to the right,
    back ``leg`` m, facing +Y the whole way; and its path fitted with 8 points, which
    cuts the apex short: the root's closest point stalls there while the root goes
    round it."""
    return pausing_side_stepper(seconds=0.0, radius=radius, leg=leg)


@pytest.mark.parametrize("shift", [-0.5, 0.5])
def test_projected_progress_does_not_stall_through_a_held_hairpin(shift):
    """The first control point moved ``shift`` m along the path: every arc length moves
    by about that much, the hairpin's to other frames. The projection stalls at the
    apex (the frame origin with it) while the root still goes round; held, an edit that
    puts those frames on a straight leg moved the origin at the projection's pace on top
    of the residual's motion: 1.75x (1.69x) the source's largest step (1.84x, 1.90x
    swinging unheld). Blended into ARC_LENGTH's progress through the held reversal
    (``core.held_pace``): 1.48x, ARC_LENGTH's own 1.46x (1.39x)."""
    track, curve = rounding_side_stepper()
    binding = bind(track, curve, "PROJECTED", fps=FPS)
    assert len(binding.path.held) == 1
    moved = curve.points.copy()
    moved[0, 0] += shift
    solved = solve(binding, NurbsCurve(moved, order=4))
    assert jump_ratio(track, solved) < 1.6


def pausing_side_stepper(before=0.6, seconds=0.6, radius=0.1, leg=3.0):
    """``rounding_side_stepper`` standing still for ``seconds`` ``before`` m short of the
    apex (none with ``seconds`` 0: the rounding side-stepper itself), and its path fitted
    with 8 points: its arc length at the frame's time runs on through the stand (a knot
    span is about 1.3 s)."""
    total = 2 * leg + np.pi * radius
    t = np.arange(int((total + seconds) * FPS)) / FPS
    stop = leg - before
    s = np.minimum(np.where(t < stop, t, np.maximum(t - seconds, stop)), total)
    turn = np.clip(s - leg, 0.0, np.pi * radius) / radius
    x = np.minimum(s, leg) + radius * np.sin(turn) - np.clip(s - leg - np.pi * radius, 0.0, leg)
    y = -radius * (1.0 - np.cos(turn))
    positions = np.stack((x, y, np.full_like(x, 0.95)), axis=1)
    track = RootTrack(np.arange(len(x)), positions, yaw_quat(np.full(len(x), 0.5 * np.pi)))
    return track, fit_through_ends(track, 8, 4)  # uniform knots: Auto at 8 would adapt


@pytest.mark.parametrize("seconds", [0.3, 0.6])
def test_projected_progress_stands_with_the_root_beside_a_held_hairpin(seconds):
    """The fitted curve's arc length goes on through the stand before the hairpin (in the
    held reversal's ease), which ``core.progress.hold_standing`` holds at its middle
    frame's distance: blended into it there, the progress caught up with it after the
    stand at 1.60x (1.66x) the root's step, past Projected's own speed limit. Over the
    stand and a knot span either side the blend gives way to the projection
    (``core.held_pace.standing_weights``): 1.32x, at the hairpin."""
    track, curve = pausing_side_stepper(seconds=seconds)
    binding = bind(track, curve, "PROJECTED", fps=FPS)
    assert len(binding.path.held) == 1
    root = np.linalg.norm(np.diff(track.positions[:, :2], axis=0), axis=1)
    moving = root > 1e-6
    assert (np.diff(binding.distance)[moving] / root[moving]).max() <= SPEED_LIMIT


@pytest.mark.parametrize("seconds", [0.3, 0.6])
def test_a_held_hairpin_past_the_edited_end_with_a_stand_before_it_does_not_jump(seconds):
    """The path scaled to 0.4 about its start (2.31 m long): the stand comes to the
    edited end and the hairpin after it (2.79-3.03 m) past it, on the straight
    continuation. The progress that caught up after the stand at 1.6x the root's step
    stepped the body there 2.36x (2.46x) its largest source step (frame 186, 2.53 m);
    standing with the root, 1.77x (frame 187)."""
    track, curve = pausing_side_stepper(seconds=seconds)
    binding = bind(track, curve, "PROJECTED", fps=FPS)
    edited = scaled(curve, 0.4)
    assert ArcLengthTable.for_curve(edited).length < binding.distance[-1] - 3.0
    assert jump_ratio(track, solve(binding, edited)) < 2.0


def test_a_side_stepper_standing_by_its_held_hairpin_keeps_the_bindings_invariants():
    """``side_stepper`` standing half a second at frame 150, by its held hairpin (the
    blend gives way to the projection there: 0.13 m of progress): the binding still
    reproduces the track, a rigid move of the path changes no step, and its stretch is
    the stretched track bound again (the time parameters, the knots and the standing
    runs are the stretched track's)."""
    track, curve = side_stepper()
    frames = np.concatenate((np.arange(150), np.full(30, 150), np.arange(150, len(track))))
    track = RootTrack(np.arange(len(frames)), track.positions[frames], track.rotations[frames])
    binding = bind(track, curve, "PROJECTED", heading_window=0.3, fps=FPS)
    assert len(binding.path.held) == 1
    same = solve(binding, curve)
    np.testing.assert_allclose(same.positions, track.positions, atol=1e-9)
    c, s = np.cos(0.7), np.sin(0.7)
    points = curve.points @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    steps = largest_steps(*_pose(solve(binding, NurbsCurve(points + [4.0, -2.0, 0.0], order=4))))
    np.testing.assert_allclose(steps, largest_steps(track.positions, track.rotations),
                               rtol=1e-6)
    factor, about = 1.4, track.positions[0]
    moved = track.positions.copy()
    moved[:, :2] = about[:2] + factor * (moved[:, :2] - about[:2])
    fresh = bind(RootTrack(track.frames, moved, track.rotations),
                 stretched_curve(curve, about, factor), "PROJECTED",
                 heading_window=0.3 * factor, fps=FPS)
    stretched = stretched_binding(binding, factor, about,
                                  ArcLengthTable.for_curve(curve).stretched(factor))
    np.testing.assert_allclose(stretched.distance, fresh.distance, atol=1e-8)
    edited = hairpin(1.0, gap=0.6 * factor)
    np.testing.assert_allclose(solve(stretched, edited).positions,
                               solve(fresh, edited).positions, atol=1e-8)
