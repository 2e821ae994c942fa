"""Binding and re-solving: identity, speed kept, standing still, path frames."""

import numpy as np
import pytest

from core.arc_length import ArcLengthTable
from core.curves import NurbsCurve
from core.fit import fit_bspline, fit_path
from core.frames import path_frames
from core.rotations import quat_multiply, quat_rotate, yaw_quat
from core.solve import bind, solve, stretched_binding
from core.timing_path import stretched_curve
from core.track import RootTrack

MODES = ["TIME", "ARC_LENGTH", "PROJECTED"]


def walk(count=600, length=6.0, sway=0.03, seed=0):
    """A straight walk along +X with lateral sway, bobbing and yaw wobble."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, count)
    positions = np.stack(
        (length * t, sway * np.sin(2 * np.pi * 6 * t), 0.95 + 0.02 * np.sin(2 * np.pi * 12 * t)), 1
    )
    yaw = 0.1 * np.sin(2 * np.pi * 6 * t) + rng.normal(scale=1e-3, size=count)
    tilt = quat_multiply(yaw_quat(yaw), np.array([np.cos(0.05), np.sin(0.05), 0, 0]))
    return RootTrack(np.arange(count) + 1.0, positions, tilt)


def arc_curve(radius, angle, points=16):
    """A B-spline circular arc from the origin heading +X, turning left."""
    theta = np.linspace(0, angle, 400)
    samples = np.stack((radius * np.sin(theta), radius * (1 - np.cos(theta)), 0 * theta), 1)
    track = RootTrack(np.arange(400), samples, yaw_quat(theta))
    return fit_bspline(track, points, follow_height=True, smoothing=0.0)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("orientation", ["HEADING", "TANGENT"])
@pytest.mark.parametrize("curve_type", ["NURBS", "BEZIER"])
def test_identity_unedited_curve_reproduces_the_motion(mode, orientation, curve_type):
    track = walk()
    fit = fit_path(track, degree=3, control_points=8, curve_type=curve_type, method="POLYNOMIAL")
    solved = solve(bind(track, fit.curve, mode, orientation), fit.curve)
    scale = np.abs(track.positions).max()
    assert np.abs(solved.positions - track.positions).max() < 1e-9 * scale
    dots = np.abs(np.sum(solved.rotations * track.rotations, axis=1))
    assert np.abs(dots - 1).max() < 1e-12


def speed_along(positions):
    return np.linalg.norm(np.diff(positions[:, :2], axis=0), axis=1)


@pytest.mark.parametrize("mode", ["ARC_LENGTH", "PROJECTED"])
def test_straight_walk_onto_an_arc_of_the_same_length_keeps_speed(mode):
    track = walk(sway=0.0)
    fit = fit_path(track, degree=1, control_points=4, method="POLYNOMIAL")
    length = ArcLengthTable.for_curve(fit.curve).length
    arc = arc_curve(radius=length / (np.pi / 2), angle=np.pi / 2)
    solved = solve(bind(track, fit.curve, mode), arc)
    before = speed_along(track.positions)
    after = speed_along(solved.positions)
    assert np.abs(after / before - 1).max() < 0.005
    end = arc.evaluate(np.array([1.0]), 0)[0][0]
    assert np.linalg.norm(solved.positions[-1, :2] - end[:2]) < 1e-3 * length


def test_twice_as_long_path_keeps_speed_in_arc_length_and_doubles_it_in_time():
    track = walk(sway=0.0)
    fit = fit_path(track, degree=1, control_points=4, method="POLYNOMIAL")
    longer = NurbsCurve(fit.curve.points * np.array([2.0, 1.0, 1.0]), order=fit.curve.order)
    before = speed_along(track.positions)
    arc_length = solve(bind(track, fit.curve, "ARC_LENGTH"), longer)
    time = solve(bind(track, fit.curve, "TIME"), longer)
    assert np.abs(speed_along(arc_length.positions) / before - 1).max() < 1e-6
    assert np.abs(speed_along(time.positions) / before - 2).max() < 1e-6


def test_past_the_end_continues_straight_along_the_end_tangent():
    track = walk(sway=0.0)
    fit = fit_path(track, degree=1, control_points=4, method="POLYNOMIAL")
    shorter = NurbsCurve(fit.curve.points * np.array([0.5, 1.0, 1.0]), order=4)
    solved = solve(bind(track, fit.curve, "ARC_LENGTH"), shorter)
    assert np.all(np.isfinite(solved.positions))
    assert np.abs(speed_along(solved.positions) / speed_along(track.positions) - 1).max() < 1e-6
    assert solved.positions[-1, 0] == pytest.approx(track.positions[-1, 0], abs=1e-9)


def stop_and_go(count_walk=120, count_stand=60, fps=60):
    """Walk 2 s, stand 1 s (tiny sway), walk 2 s, along +X at 1 m/s."""
    t_walk = np.arange(count_walk) / fps
    first = t_walk
    stand = np.full(count_stand, first[-1] + 1 / fps)
    second = stand[-1] + 1 / fps + t_walk
    x = np.concatenate((first, stand, second))
    count = len(x)
    standing = np.zeros(count, bool)
    standing[count_walk : count_walk + count_stand] = True
    y = np.where(standing, 0.002 * np.sin(np.arange(count) * 0.3), 0.0)
    positions = np.stack((x, y, np.full(count, 0.95)), axis=1)
    return RootTrack(np.arange(count), positions, yaw_quat(np.zeros(count))), standing


def bend_left_90(curve, pivot_fraction=0.5):
    """Rotate the control points after the pivot by 90 degrees about the pivot point."""
    points = curve.points.copy()
    pivot_index = int(round(pivot_fraction * (len(points) - 1)))
    pivot = points[pivot_index].copy()
    rotation = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    points[pivot_index + 1 :] = (points[pivot_index + 1 :] - pivot) @ rotation.T + pivot
    return NurbsCurve(points, order=curve.order)


def standing_drift(positions, standing):
    segment = positions[standing, :2]
    return np.linalg.norm(segment - segment[0], axis=1).max()


def test_projected_progress_keeps_a_standing_actor_still_where_arc_length_slides():
    track, standing = stop_and_go()
    fit = fit_path(track, degree=3, control_points=9, method="POLYNOMIAL")
    bent = bend_left_90(fit.curve)
    source = standing_drift(track.positions, standing)
    projected = standing_drift(solve(bind(track, fit.curve, "PROJECTED"), bent).positions, standing)
    arc_length = standing_drift(
        solve(bind(track, fit.curve, "ARC_LENGTH"), bent).positions, standing
    )
    assert projected <= source + 1e-3  # stays within the source's own sway
    assert arc_length > 10 * (source + 1e-3)  # the original method's failure, reproduced


def test_zero_tangent_keeps_the_last_heading():
    tangents = np.array([[1.0, 1.0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 5.0], [-1.0, 0, 0]])
    matrices, quats = path_frames(tangents, "HEADING")
    assert np.all(np.isfinite(matrices)) and np.all(np.isfinite(quats))
    assert np.allclose(matrices[1], matrices[0]) and np.allclose(matrices[3], matrices[0])
    assert np.allclose(matrices[4][:, 0], [-1, 0, 0])
    forward = quat_rotate(quats, np.array([1.0, 0, 0]))
    assert np.allclose(forward, matrices[:, :, 0])
    matrices, _ = path_frames(np.zeros((4, 3)), "TANGENT")
    assert np.allclose(matrices, np.eye(3))


def test_heading_frames_do_not_pitch_but_tangent_frames_do():
    tangents = np.array([[1.0, 0, 1.0]])
    heading, _ = path_frames(tangents, "HEADING")
    tangent, _ = path_frames(tangents, "TANGENT")
    assert np.allclose(heading[0], np.eye(3))
    assert np.allclose(tangent[0][:, 0], np.array([1, 0, 1]) / np.sqrt(2))


def test_bad_modes():
    track = walk()
    fit = fit_path(track, control_points=6, method="POLYNOMIAL")
    with pytest.raises(ValueError, match="unknown progress mode"):
        bind(track, fit.curve, "SPEED")
    with pytest.raises(ValueError, match="unknown orientation"):
        bind(track, fit.curve, "TIME", "ROLL")


def out_and_back(fps=60):
    """Walk 3 m along +X, stand 1 s, turn round and walk 2 m back: a polynomial path
    doubles back here, its tangent flipping through the pause."""
    t = np.arange(int(7 * fps)) / fps
    x = np.interp(t, [0, 3, 4, 7], [0.0, 3.0, 3.0, 1.0])
    y = 0.02 * np.sin(2 * np.pi * t)
    positions = np.stack((x, y, np.full_like(t, 0.95)), axis=1)
    heading = np.where(t < 3.5, 0.0, np.pi)
    return RootTrack(np.arange(len(t)), positions, yaw_quat(heading))


@pytest.mark.parametrize("mode", ["ARC_LENGTH", "PROJECTED"])
def test_smoothed_heading_keeps_the_root_from_jumping_where_the_path_doubles_back(mode):
    track = out_and_back()
    fit = fit_path(track, degree=3, control_points=9, method="POLYNOMIAL")
    bent = bend_left_90(fit.curve)
    source_step = speed_along(track.positions).max()
    smooth = solve(bind(track, fit.curve, mode), bent)
    assert speed_along(smooth.positions).max() < 3.0 * source_step
    if mode == "ARC_LENGTH":  # the point tangent flips through the pause: the root jumps
        plain = solve(bind(track, fit.curve, mode, heading_window=0.0), bent)
        assert speed_along(plain.positions).max() > 10.0 * source_step
    identity = solve(bind(track, fit.curve, mode), fit.curve)
    assert np.abs(identity.positions - track.positions).max() < 1e-9


def test_chord_frames_are_the_tangent_on_a_straight_path():
    track = walk(sway=0.0)
    fit = fit_path(track, degree=1, control_points=4, method="POLYNOMIAL")
    smooth = bind(track, fit.curve, "ARC_LENGTH")
    plain = bind(track, fit.curve, "ARC_LENGTH", heading_window=0.0)
    assert smooth.heading_window > 0.0
    assert np.allclose(smooth.residual_translation, plain.residual_translation, atol=1e-9)


def test_projected_holds_a_standing_run_rigidly_and_stays_continuous():
    """With the clip's fps, PROJECTED holds the standing second still: the bent result
    there is the source moved rigidly (its own sway, nothing more), the walk around it
    keeps its speed and no frame jumps."""
    fps = 30.0
    track, standing = stop_and_go(fps=fps)
    sway = np.where(standing, 0.02 * np.sin(np.arange(len(standing)) * 0.08), 0.0)
    positions = track.positions + np.stack(  # slow sway along the path too
        (sway, 0.5 * sway, np.zeros(len(standing))), axis=1)  # 2 cm
    track = RootTrack(track.frames, positions, track.rotations)
    fit = fit_path(track, degree=3, control_points=9, method="POLYNOMIAL")
    bent = bend_left_90(fit.curve)
    held = bind(track, fit.curve, "PROJECTED", fps=fps)
    loose = bind(track, fit.curve, "PROJECTED")
    inside = np.flatnonzero(standing)[6:-6]  # clear of the detection window's edges
    assert np.ptp(held.distance[inside]) == 0.0  # one path point for the whole run
    assert np.ptp(loose.distance[inside]) > 0.01  # the projection follows the sway
    solved = solve(held, bent).positions
    pairwise = np.linalg.norm(solved[inside, None, :2] - solved[None, inside, :2], axis=2)
    source = np.linalg.norm(positions[inside, None, :2] - positions[None, inside, :2], axis=2)
    assert np.abs(pairwise - source).max() < 1e-9  # rigid: every distance kept
    identity = solve(held, fit.curve).positions
    assert np.abs(identity - positions).max() < 1e-9
    step = np.linalg.norm(np.diff(solved, axis=0), axis=1)
    source_step = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    assert step.max() < 1.3 * source_step.max()  # eased in and out: no pop
    walking = ~standing[1:] & ~standing[:-1]
    assert np.median(np.abs(step[walking] - source_step[walking])) < 0.02 * np.median(
        source_step[walking])


def test_standing_runs_scale_with_the_root_height():
    fps = 30.0
    track, standing = stop_and_go(fps=fps)
    from core.progress import standing_runs

    runs = standing_runs(track.positions, fps, 0.95)
    assert len(runs) == 1
    start, stop = runs[0]
    first, last = np.flatnonzero(standing)[[0, -1]]
    assert abs(start - first) <= 8 and abs(stop - 1 - last) <= 8
    inches = standing_runs(track.positions / 0.0254, fps, 0.95 / 0.0254)
    assert inches == runs  # the same rule in any unit


def test_standing_hold_counts_seconds_not_keys():
    """A clip keyed every other frame holds and eases over the same seconds as the full
    clip (the window and blend are times, not key counts)."""
    fps = 30.0
    track, standing = stop_and_go(fps=fps)
    sway = np.where(standing, 0.02 * np.sin(np.arange(len(standing)) * 0.08), 0.0)
    positions = track.positions + np.stack((sway, 0.5 * sway, 0.0 * sway), axis=1)
    track = RootTrack(track.frames, positions, track.rotations)
    fit = fit_path(track, degree=3, control_points=9, method="POLYNOMIAL")

    def eased_seconds(clip):
        held = bind(clip, fit.curve, "PROJECTED", fps=fps).distance
        loose = bind(clip, fit.curve, "PROJECTED").distance
        changed = clip.frames[np.flatnonzero(held != loose)]
        return (changed.max() - changed.min()) / fps

    half = RootTrack(track.frames[::2], track.positions[::2], track.rotations[::2])
    assert abs(eased_seconds(half) - eased_seconds(track)) < 0.1


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("orientation", ["HEADING", "TANGENT"])
def test_solving_some_frames_gives_the_whole_solves_values_there(mode, orientation):
    """A drag solves the frames on screen alone: positions, rotations and path frames
    equal the whole solve's there (quaternions up to sign)."""
    track = walk()
    fit = fit_path(track, degree=3, control_points=8, method="POLYNOMIAL")
    binding = bind(track, fit.curve, mode, orientation)
    points = fit.curve.points.copy()
    points[4:] += (0.3, 0.8, 0.0)  # a drag
    edited = NurbsCurve(points, order=fit.curve.order, weights=fit.curve.weights)
    whole = solve(binding, edited)
    for frames in (np.arange(250, 262), np.array([0]), np.array([599]), np.arange(600)):
        part = solve(binding, edited, frames)
        np.testing.assert_allclose(part.positions, whole.positions[frames], atol=1e-12)
        for name in ("rotations", "frame_rotations"):
            dots = np.abs(np.sum(getattr(part, name) * getattr(whole, name)[frames], axis=1))
            np.testing.assert_allclose(dots, 1.0, atol=1e-12)
        np.testing.assert_array_equal(part.parameters, whole.parameters[frames])
        assert part.path_length == whole.path_length


def test_solving_some_frames_takes_indices_not_a_mask():
    track = walk()
    fit = fit_path(track, degree=3, control_points=8, method="POLYNOMIAL")
    binding = bind(track, fit.curve)
    with pytest.raises(TypeError, match="not a mask"):
        solve(binding, fit.curve, np.arange(600) < 10)


def test_projected_progress_ramps_where_the_closest_point_hops():
    """Walking straight 0.3 m beside a path with a 4 cm notch, the closest point hops
    over the notch and the speed limit made it glide at 1.5x the root's speed, starting
    and stopping within a frame (on an edited path that turned the frame fast enough to
    jerk the body). Given the fps, the progress is averaged over SMOOTH_SECONDS: it
    ramps, never changing its rate by more than a small share of the root's speed a
    frame, and stays monotone."""
    fps = 60.0
    t = np.arange(int(6 * fps)) / fps
    positions = np.stack((t, np.full_like(t, -0.3), np.full_like(t, 0.95)), axis=1)
    track = RootTrack(np.arange(len(t)), positions, yaw_quat(np.zeros(len(t))))
    x = np.array([0.0, 1, 2, 2.9, 2.95, 3.0, 3.05, 3.1, 4, 5, 6])
    y = np.array([0.0, 0, 0, 0, 0.04, 0.04, 0.04, 0, 0, 0, 0])
    curve = NurbsCurve(np.stack((x, y, np.zeros_like(x)), axis=1), order=2)
    raw = np.diff(bind(track, curve, "PROJECTED").distance) * fps  # m/s; the root: 1 m/s
    assert raw.max() > 1.5 and np.abs(np.diff(raw)).max() > 0.5  # the glide, reproduced
    rate = np.diff(bind(track, curve, "PROJECTED", fps=fps).distance) * fps
    assert rate.max() < 1.3
    assert np.abs(np.diff(rate)).max() < 0.2
    assert rate.min() >= 0.0


def turning_walk(count=480, fps=60):
    """A walk turning left through 150 degrees on a 3 m radius, swaying, never standing."""
    t = np.linspace(0.0, 1.0, count)
    theta = 2.6 * t
    sway = 0.03 * np.sin(2 * np.pi * 7 * t)
    positions = np.stack(((3.0 - sway) * np.sin(theta), 3.0 - (3.0 - sway) * np.cos(theta),
                          0.95 + 0.02 * np.sin(2 * np.pi * 14 * t)), axis=1)
    return RootTrack(np.arange(count, dtype=float), positions, yaw_quat(theta + 0.1 * sway))


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("orientation", ["HEADING", "TANGENT"])
@pytest.mark.parametrize("factor", [0.9, 1.07, 1.6])
def test_a_stretched_binding_is_the_stretched_track_bound_to_the_stretched_curve(
        mode, orientation, factor):
    """``stretched_binding`` of a track's binding is the binding of the track and its
    (floor) curve both stretched on the ground about its first position, through windows
    ``factor`` times as long: re-solved on an edited curve, the same root motion (a
    Length: Curve drag binds the timed root once and stretches it on every step)."""
    track = turning_walk()
    curve = fit_path(track, 3, 10, 4).curve
    assert np.ptp(curve.points[:, 2]) == 0.0  # on the floor
    about = track.positions[0]
    moved = track.positions.copy()
    moved[:, :2] = about[:2] + factor * (moved[:, :2] - about[:2])
    long_track = RootTrack(track.frames, moved, track.rotations)
    long_curve = stretched_curve(curve, about, factor)
    window = 0.2  # under half the root's height: the origins' window is this one too
    base = bind(track, curve, mode, orientation, heading_window=window, fps=60.0)
    table = ArcLengthTable.for_curve(curve).stretched(factor)
    stretched = stretched_binding(base, factor, about, table)
    fresh = bind(long_track, long_curve, mode, orientation, heading_window=window * factor,
                 fps=60.0)
    np.testing.assert_allclose(stretched.distance, fresh.distance, atol=1e-9)
    np.testing.assert_allclose(stretched.residual_translation, fresh.residual_translation,
                               atol=1e-9)
    assert stretched.point_window == pytest.approx(fresh.point_window)
    edited = bend_left_90(long_curve, 0.6)
    got, want = solve(stretched, edited), solve(fresh, edited)
    np.testing.assert_allclose(got.positions, want.positions, atol=1e-8)
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", got.rotations, want.rotations)),
                               1.0, atol=1e-9)
    on_own = solve(stretched, long_curve, table=table, on_bound=True)
    np.testing.assert_allclose(on_own.positions, long_track.positions, atol=1e-8)
    np.testing.assert_allclose(on_own.frame_rotations, solve(base, curve).frame_rotations,
                               atol=1e-12)  # the path frames are kept
