"""Path frames at the window's scale: no jump where an edit moves a reversal, the window
grows with the root's speed, rigid edits change no step, straight past the ends."""

import numpy as np
import pytest

from core.arc_length import ArcLengthTable
from core.curves import NurbsCurve
from core.fit import fit_path
from core.path_window import WindowedPath
from core.rotations import quat_to_matrix, yaw_quat
from core.solve import TURN_SECONDS, bind, default_heading_window, root_speed, solve
from core.track import RootTrack

MODES = ["TIME", "ARC_LENGTH", "PROJECTED"]
# Points carried by the root, as a body's joints are: the root, a hand, the head (metres).
BODY = np.array([[0.0, 0.0, 0.0], [0.0, 0.5, 0.5], [0.3, -0.2, 0.9]])


def ease(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def out_and_back(speed=1.0, fps=60):
    """Out 3 m along +X at ``speed`` m/s, a 1 s turn on the spot, back 2 m: a smooth
    source whose cubic polynomial path doubles back (a cusp) where it turns."""
    out, back = 3.0 / speed, 2.0 / speed
    t = np.arange(int((out + back + 1.0) * fps)) / fps
    x = speed * (np.minimum(t, out) - np.clip(t - out - 1.0, 0.0, back))
    positions = np.stack((x, 0.02 * np.sin(2 * np.pi * t), np.full_like(t, 0.95)), axis=1)
    return RootTrack(np.arange(len(t)), positions, yaw_quat(np.pi * ease(t - out)))


def largest_steps(positions, rotations):
    """Largest one-frame move of each body point (B,)."""
    points = positions[:, None] + np.einsum("nij,bj->nbi", quat_to_matrix(rotations), BODY)
    return np.linalg.norm(np.diff(points, axis=0), axis=2).max(axis=0)


def jump_ratio(track, solved):
    """Worst body point's largest one-frame move, re-solved over source."""
    source = largest_steps(track.positions, track.rotations)
    return float((largest_steps(solved.positions, solved.rotations) / source).max())


def scaled(curve, factor):
    points = curve.points[0] + factor * (curve.points - curve.points[0])
    points[:, 2] = curve.points[:, 2]
    return NurbsCurve(points, order=curve.order)


@pytest.mark.parametrize("mode", ["ARC_LENGTH", "PROJECTED"])
def test_a_reversal_the_edit_moves_turns_the_body_over_the_window(mode):
    """Scaled to 0.6, the polynomial's cusp comes 1.2 m before the turn on the spot: the
    walker must turn there. The chord frame (the mean tangent) flipped half a turn in one
    frame at the cusp (24x the source's largest move); the mean of the chord's angle
    turns over the window."""
    track = out_and_back()
    fit = fit_path(track, degree=3, control_points=9, method="POLYNOMIAL")
    binding = bind(track, fit.curve, mode)
    assert jump_ratio(track, solve(binding, scaled(fit.curve, 0.6))) < 2.0
    identity = solve(binding, fit.curve)
    assert np.abs(identity.positions - track.positions).max() < 1e-9


def test_the_window_grows_with_the_roots_speed():
    """Running at 3 m/s, a half-leg window turns the body half a turn in 0.16 s where
    the scaled path doubles back; given the fps, the window is the path covered in
    TURN_SECONDS at the root's (99th percentile) speed."""
    fps = 60.0
    track = out_and_back(speed=3.0, fps=int(fps))
    fit = fit_path(track, degree=3, control_points=9, method="POLYNOMIAL")
    binding = bind(track, fit.curve, "ARC_LENGTH", fps=fps)
    assert jump_ratio(track, solve(binding, scaled(fit.curve, 0.6))) < 2.0
    assert binding.heading_window == pytest.approx(TURN_SECONDS * 3.0, rel=0.02)
    assert root_speed(track, fps) == pytest.approx(3.0, rel=0.01)
    table = ArcLengthTable.for_curve(fit.curve)
    assert default_heading_window(0.95, table) == pytest.approx(0.475)  # no speed: half a leg


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("orientation", ["HEADING", "TANGENT"])
def test_turning_or_moving_the_whole_path_changes_no_step(mode, orientation):
    track = out_and_back()
    fit = fit_path(track, degree=3, control_points=9, method="POLYNOMIAL")
    binding = bind(track, fit.curve, mode, orientation, fps=60.0)
    angle = np.radians(30.0)
    turn = np.array([[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0],
                     [0.0, 0.0, 1.0]])
    pivot = fit.curve.points[0]
    moved = NurbsCurve((fit.curve.points - pivot) @ turn.T + pivot + (1.5, -0.7, 0.0), order=4)
    solved = solve(binding, moved)
    expected = (track.positions - pivot) @ turn.T + pivot + (1.5, -0.7, 0.0)
    assert np.abs(solved.positions - expected).max() < 1e-9
    relative = quat_to_matrix(solved.rotations) @ np.swapaxes(quat_to_matrix(track.rotations), 1, 2)
    assert np.abs(relative - turn).max() < 1e-9
    steps = np.linalg.norm(np.diff(solved.positions, axis=0), axis=1)
    source = np.linalg.norm(np.diff(track.positions, axis=0), axis=1)
    assert np.abs(steps - source).max() < 1e-9


def test_frames_a_window_past_the_end_run_straight_along_the_end_chord():
    """A hook at the end (the last control point pulled 3 cm sideways) does not turn the
    continuation: past the end the frame runs along the chord over the last window."""
    x = np.linspace(0.0, 5.0, 8)
    points = np.stack((x, np.zeros(8), np.zeros(8)), axis=1)
    points[-1, 1] = 0.03
    curve = NurbsCurve(points, order=4)
    table = ArcLengthTable.for_curve(curve)
    window = 0.5
    path = WindowedPath.of(curve, table, window)
    end = curve.evaluate(np.array([1.0]), 0)[0][0]
    chord = end - curve.evaluate(table.u_of_s(np.array([table.length - window])), 0)[0][0]
    chord /= np.linalg.norm(chord)
    beyond = table.length + np.array([1.5, 2.0, 4.0]) * window
    origins, directions = path.at(beyond)
    np.testing.assert_allclose(directions, np.broadcast_to(chord, (3, 3)), atol=1e-12)
    np.testing.assert_allclose(origins, end + (beyond - table.length)[:, None] * chord,
                               atol=1e-12)
    tangent = curve.evaluate(np.array([1.0]), 1)[1][0]
    assert np.degrees(np.arccos(tangent[0] / np.linalg.norm(tangent))) > 2.0  # hooked


def test_the_frame_turns_no_faster_than_the_swing_over_the_window():
    """At an exact cusp (a path straight out and straight back) the chord vanishes and
    its direction flips; the frame heading turns half a turn over about a window, never
    faster than pi per window of arc length."""
    points = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [2.0, 0, 0], [1.0, 0, 0],
                       [0.0, 0, 0]])
    curve = NurbsCurve(points, order=2)
    table = ArcLengthTable.for_curve(curve)
    window = 0.4
    s = np.linspace(0.0, table.length, 4001)
    _, directions = WindowedPath.of(curve, table, window).at(s)
    heading = np.unwrap(np.arctan2(directions[:, 1], directions[:, 0]))
    assert abs(heading[-1] - heading[0]) == pytest.approx(np.pi, abs=1e-9)
    rate = np.abs(np.diff(heading) / np.diff(s))
    assert rate.max() < 1.05 * np.pi / window
    turning = s[np.flatnonzero(rate > 1e-9)]
    assert turning.max() - turning.min() < 2.2 * window  # turns near the cusp only


def test_the_window_grows_with_the_roots_distance_from_the_path(shared_clip):
    """The jump clip's cubic polynomial runs over half a leg from the jumper (90th
    percentile). Bent 90 degrees, the frame turned under him and swung him round a path
    point that far away (1.51x the source's largest move with windows of half a leg
    and the speed alone); every window is at least OFFSET_WINDOWS x his usual distance
    from the path."""
    from bench import clips as clip_io
    from bench import edits
    from core.fit import default_control_points
    from core.solve import OFFSET_WINDOWS, default_point_window, root_height, root_offset

    clip = clip_io.load(shared_clip("cmu_01_01_forward_jumps_turnaround"))
    points = default_control_points(clip.track, 4, units_per_metre=1.0, fps=clip.fps,
                                    method="POLYNOMIAL")
    curve = fit_path(clip.track, 3, points, 4, method="POLYNOMIAL").curve
    binding = bind(clip.track, curve, "PROJECTED", fps=clip.fps)
    body = edits.Body.of(clip)
    solved = solve(binding, NurbsCurve(edits.bend(curve.points, clip.leg_length), order=4))
    assert edits.one_frame_ratio(body, solved.positions, solved.rotations).ratio < 1.3
    table = ArcLengthTable.for_curve(curve)
    raw = bind(clip.track, curve, "PROJECTED").distance  # the projection, before the hold
    offset = root_offset(clip.track, curve, table, raw)
    assert offset > 0.5 * clip.leg_length  # a poor fit: the case in point
    height = root_height(clip.track, curve)
    assert binding.point_window == pytest.approx(OFFSET_WINDOWS * offset)
    assert default_point_window(height, table) == pytest.approx(0.5 * height)


def hairpin(side, gap=0.1):
    """Out 3 m along +X and back 3 m, the return ``side`` (+1 left, -1 right) ``gap`` m
    off: a reversal whose turning sense is the sign of that offset."""
    points = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0.5 * gap * side, 0],
                       [2, gap * side, 0], [1, gap * side, 0], [0, gap * side, 0]], float)
    return NurbsCurve(points, order=4)


def headings(path, distance):
    direction = path.at(distance)[1]
    return np.unwrap(np.arctan2(direction[:, 1], direction[:, 0]))


@pytest.mark.parametrize("gap", [None, 0.4], ids=["narrow", "wide"])
def test_an_edit_that_flips_a_reversals_side_keeps_the_bound_turning_sense(gap):
    """The bound path turns right through its reversal (half a turn), the edited one's
    return lies left: on its own its heading turns left, a whole turn away from the bound
    heading after the reversal; given the bound path it turns right as well, so the
    frame never strays far from the bound one and ends the same way.

    Wide (the return 0.4 m off, a 1 m window): the chords dip under the reversal's
    threshold only near the apex (0.27 of their arc at least), where the heading has
    swung through only part of its half turn; the whole turn is told on the swing between
    the chords either side that do not span the reversal."""
    window = 1.0
    shape = () if gap is None else (gap,)
    bound, edited = hairpin(-1.0, *shape), hairpin(1.0, *shape)
    bound_table, edited_table = ArcLengthTable.for_curve(bound), ArcLengthTable.for_curve(edited)
    bound_path = WindowedPath.of(bound, bound_table, window)
    distance = np.linspace(0.0, min(bound_table.length, edited_table.length), 400)
    reference = headings(bound_path, distance)
    assert reference[-1] - reference[0] == pytest.approx(-np.pi, abs=0.3)  # turns right
    alone = headings(WindowedPath.of(edited, edited_table, window), distance)
    assert np.abs(alone - reference).max() > 1.5 * np.pi  # a whole turn apart: the spin
    kept = headings(WindowedPath.of(edited, edited_table, window, reference=bound_path),
                    distance)
    assert np.abs(kept - reference).max() < 0.5 * np.pi
    assert abs(kept[-1] - reference[-1]) < 0.1


def test_the_bound_path_as_its_own_reference_changes_nothing():
    window = 1.0
    curve = hairpin(-1.0)
    table = ArcLengthTable.for_curve(curve)
    path = WindowedPath.of(curve, table, window)
    again = WindowedPath.of(curve, table, window, reference=path)
    np.testing.assert_array_equal(again.samples, path.samples)


@pytest.mark.parametrize("mode", MODES)
def test_a_solve_on_the_bound_curve_may_take_the_bindings_own_path(mode):
    """``solve(..., on_bound=True)`` on the curve the track was bound to reuses the
    binding's windowed path instead of making it again: the same frames, bit for bit
    (the whole track and a few frames alone)."""
    track = out_and_back()
    fit = fit_path(track, degree=3, control_points=9, method="POLYNOMIAL")
    table = ArcLengthTable.for_curve(fit.curve)
    binding = bind(track, fit.curve, mode, fps=60)
    assert binding.path is not None
    for frames in (None, np.array([0, 100, len(track) - 1])):
        made = solve(binding, fit.curve, frames, table=table)
        reused = solve(binding, fit.curve, frames, table=table, on_bound=True)
        for name in ("positions", "rotations", "parameters", "frame_rotations"):
            np.testing.assert_array_equal(getattr(reused, name), getattr(made, name))


def step_back_then_walk(fps=60):
    """Facing +X throughout: 0.6 m forward in 1 s, 0.5 m back in 1 s (a step back
    without turning), then on at 1.2 m/s for 4.5 s; a 2 cm sway. The fitted path runs
    to and fro over a stretch shorter than the heading's window (1.2 m), which does
    not turn through it."""
    t = np.arange(int(6.5 * fps)) / fps
    walk = np.clip(t - 2.0, 0.0, None)
    x = (0.6 * ease(t) - 0.5 * ease(t - 1.0)
         + 1.2 * (walk - 0.3 * (1.0 - np.exp(-walk / 0.3))))
    positions = np.stack((x, 0.02 * np.sin(2 * np.pi * t), np.full_like(t, 0.95)), axis=1)
    return RootTrack(np.arange(len(t)), positions, yaw_quat(0.05 * np.sin(2 * np.pi * t))), t


def kicking_foot(track, t, positions, rotations):
    """A foot 0.5 m under the root that swings 0.25 m forward slowly (0.8 s) and back
    fast (0.2 s) each second, carried by the root ``positions``/``rotations`` (N, 3)."""
    phase = np.mod(t, 1.0)
    swing = 0.25 * np.where(phase < 0.8, ease(phase / 0.8), 1.0 - ease((phase - 0.8) / 0.2))
    offset = np.stack((swing, np.zeros_like(t), np.full_like(t, -0.5)), axis=1)
    return positions + np.einsum("nij,nj->ni", quat_to_matrix(rotations), offset)


def start_dragged_back(curve, metres):
    points = np.array(curve.points, dtype=float)
    points[0, 0] -= metres
    return NurbsCurve(points, order=curve.order)


@pytest.mark.parametrize("mode", ["ARC_LENGTH", "PROJECTED"])
def test_a_to_and_fro_an_edit_moves_under_a_walk_does_not_walk_the_root_back(mode):
    """The start dragged back 0.6-2.5 m moves the path's to-and-fro (0.5 m back without
    a turn) to the arc lengths where the walker walks on at 1.2 m/s. The frame origin
    (the mean over the half-leg point window) ran back along it at full speed under a
    heading that holds: the re-solved root walked back at 0.9x the walker's forward
    speed (twice the progress speed relative to the bound frame), and a fast backward
    kick of the foot with it (1.32x its largest source move in ARC_LENGTH, 1.35x in
    PROJECTED, the start 1 m back). The origin now blends into the heading window's
    mean there (``core.path_window._origins``): the root slows to about a halt
    (at worst -0.10x), the foot stays within the bound."""
    import warnings

    fps = 60
    track, t = step_back_then_walk(fps)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        curve = fit_path(track, degree=3, control_points=10).curve
    binding = bind(track, curve, mode, fps=fps)
    walking = t[:-1] > 2.5
    forward = np.diff(track.positions[:, 0])[walking]
    for metres in (0.6, 1.0, 1.8, 2.5):
        solved = solve(binding, start_dragged_back(curve, metres))
        assert (np.diff(solved.positions[:, 0])[walking] / forward).min() > -0.25, metres
    foot = kicking_foot(track, t, track.positions, track.rotations)
    solved = solve(binding, start_dragged_back(curve, 1.0))
    moved = kicking_foot(track, t, solved.positions, solved.rotations)
    largest = np.linalg.norm(np.diff(foot, axis=0), axis=1).max()
    assert np.linalg.norm(np.diff(moved, axis=0), axis=1).max() < 1.3 * largest
    identity = solve(binding, curve)
    assert np.abs(identity.positions - track.positions).max() < 1e-9



@pytest.mark.parametrize("mode", MODES)
def test_turning_or_moving_a_path_that_runs_to_and_fro_changes_no_step(mode):
    """The origins' blend (engaged on this path's to-and-fro) is made of chords and
    means alone: a rigid move of the whole path moves the motion rigidly."""
    import warnings

    track, _ = step_back_then_walk()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        curve = fit_path(track, degree=3, control_points=10).curve
    binding = bind(track, curve, mode, fps=60.0)
    angle = np.radians(-130.0)
    turn = np.array([[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0],
                     [0.0, 0.0, 1.0]])
    pivot = curve.points[3]
    moved = NurbsCurve((curve.points - pivot) @ turn.T + pivot + (-2.0, 0.4, 0.0), order=4)
    solved = solve(binding, moved)
    expected = (track.positions - pivot) @ turn.T + pivot + (-2.0, 0.4, 0.0)
    assert np.abs(solved.positions - expected).max() < 1e-9
    relative = quat_to_matrix(solved.rotations) @ np.swapaxes(quat_to_matrix(track.rotations), 1, 2)
    assert np.abs(relative - turn).max() < 1e-9
