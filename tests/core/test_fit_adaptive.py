"""Auto's adaptive knots (``core.adaptive_knots``): where no uniform count within the cap
hugs, the frames' curve parameter is corrected to each frame's closest point and smoothed,
and the fit hugs within the cap, on a plain clamped uniform NURBS; the fit's parameter
frames go to the binding, which reads the path at each frame's parameter. A track that
hugs with uniform knots within the cap keeps them, exactly. A path file's recorded count
refits to the curve Auto picked. The shared-clip tests skip without ../shared/mocap."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from core import adaptive_knots, bspline
from core.curves import NurbsCurve
from core.fit import (
    AUTO_SEARCH_FRAMES,
    MAX_CONTROL_POINTS,
    _adaptive_through_ends,
    _through_ends_at,
    auto_fit,
    auto_point_cap,
    fit_path,
    fit_through_ends,
)
from core.fit_quality import BOUNDS
from core.sample_tracks import turned, walk_track
from core.solve import bind, solve
from core.track import RootTrack
from tests.core.test_fit_auto import closest_distances, misses_bounds, shared_track

DANCE = "cmu_94_01_indian_dance_long.bvh"
FPS = 30.0  # walk_track's frame rate: Auto holds the curve still at its pause


@pytest.fixture(scope="module")
def walk():
    return walk_track()


def uniform_needs(track: RootTrack, leg: float) -> int:
    """The fewest uniform-knot points whose fit through the ends hugs (0: none to 64)."""
    moving = track.from_motion_start()
    for count in range(4, MAX_CONTROL_POINTS + 1):
        if not misses_bounds(moving, fit_through_ends(moving, count), leg):
            return count
    return 0


def assert_hugs_everywhere(track: RootTrack, curve, leg: float) -> None:
    """Within the bounds by the global closest point too (not only the fit's own local
    projection), the ends on the root's first and last ground positions."""
    distance = closest_distances(track, curve)
    assert np.sqrt(np.mean(distance**2)) <= BOUNDS.rms * leg
    assert distance.max() <= BOUNDS.max * leg
    ends = curve.evaluate(np.array([0.0, 1.0]), derivatives=0)[0][:, :2]
    assert np.allclose(ends, track.positions[[0, -1], :2], rtol=0.0, atol=1e-9 * leg)


@pytest.mark.parametrize("fps", [None, FPS])
def test_a_u_turn_uniform_knots_cannot_follow_within_the_cap_hugs_within_it(walk, fps):
    track, leg = walk
    u_turn = turned(track, 180.0, 0.3)
    cap = auto_point_cap(u_turn, leg)
    assert uniform_needs(u_turn, leg) > cap  # the fit before: Poor at the cap
    choice = auto_fit(u_turn, leg, fps=fps)
    assert choice.hugs and choice.adaptive and choice.control_points <= cap
    assert_hugs_everywhere(u_turn, choice.curve, leg)
    path = fit_path(u_turn, leg_length=leg, fps=fps)
    assert path.quality.hugs and path.quality.good and path.quality.points_needed == 0


@pytest.mark.parametrize("fps", [None, FPS])
def test_a_track_uniform_knots_hug_within_the_cap_keeps_them(walk, fps):
    """A 90 degree turn on a 0.2 m circle hugs with uniform knots at its cap (adaptive
    ones would need fewer), the straight walk at 4: both keep the uniform fit, exactly."""
    track, leg = walk
    for hugged in (track, turned(track, 90.0, 0.2)):
        choice = auto_fit(hugged, leg, fps=fps)
        assert choice.hugs and not choice.adaptive
        assert choice.control_points == uniform_needs(hugged, leg)
        expected = fit_through_ends(hugged, choice.control_points, fps=fps, leg_length=leg)
        if misses_bounds(hugged, expected, leg):  # hugging first: the fit without stands
            expected = fit_through_ends(hugged, choice.control_points)
        np.testing.assert_array_equal(choice.curve.points, expected.points)


def test_the_adaptive_path_is_a_plain_clamped_uniform_nurbs(walk):
    """What Blender holds: Endpoint on, no Bezier knots, unit weights; the curve is the
    clamped uniform B-spline of its points (the adaptivity is in the frames' parameter)."""
    track, leg = walk
    choice = auto_fit(turned(track, 180.0, 0.3), leg)
    assert choice.adaptive
    curve = choice.curve
    assert isinstance(curve, NurbsCurve)
    assert curve.endpoint and not curve.bezier and not curve.cyclic and not curve.is_rational
    u = np.linspace(0.0, 1.0, 101)
    knots = bspline.clamped_uniform_knots(len(curve.points), curve.order)
    np.testing.assert_allclose(curve.evaluate(u, derivatives=0)[0],
                               bspline.evaluate(curve.points, knots, curve.order, u),
                               rtol=0.0, atol=1e-12)


def test_each_frames_parameter_stays_near_its_time_and_rises(walk):
    """The hug measure finds a frame's path point by descent from its normalized time: the
    kept parameter strays at most ``SHIFT`` spans (and the smoothing's box) from it, runs
    from 0 to 1, never falls, and does move."""
    track, _leg = walk
    tight = turned(track, 90.0, 0.2)
    for count in (5, 7, 9):
        _curve, kept = _adaptive_through_ends(tight, count, 4, False, 0.0, 1e-6)
        spans = adaptive_knots.knot_spans(count, 4)
        assert kept.shape == (adaptive_knots.SAMPLES_PER_SPAN * spans + 1,)
        v = adaptive_knots.frame_parameter(tight.frames, kept)
        reach = (adaptive_knots.SHIFT + adaptive_knots.CORRECTED_SPANS) / spans
        assert np.abs(v - tight.time_parameter).max() <= reach
        assert v[0] == 0.0 and v[-1] == 1.0 and np.all(np.diff(v) >= 0.0)
        assert np.abs(v - tight.time_parameter).max() > 0.1 / spans  # it does move


def test_a_smoothed_parameter_spreads_a_jump_and_never_falls():
    """A closest point that jumps across a sharp turn (and back a little) becomes a ramp
    over ``CORRECTED_SPANS`` of a span: non-decreasing, from 0 to 1."""
    u = np.linspace(0.0, 1.0, 1001)
    jumped = u.copy()
    jumped[500:] += 0.05
    jumped[520:540] -= 0.02  # a frame beside the apex projects back
    jumped = np.clip(jumped, 0.0, 1.0)
    spans = 10
    v = adaptive_knots.smoothed_parameter(jumped, spans)
    assert v[0] == 0.0 and v[-1] == 1.0 and np.all(np.diff(v) >= 0.0)
    width = adaptive_knots.CORRECTED_SPANS * len(u) / spans
    assert np.diff(v).max() <= 0.05 / width + 2.0 / len(u)  # spread over the box
    assert np.diff(jumped).max() > 0.04  # it was a jump


def test_parameter_frames_read_back_the_parameter():
    """``frame_parameter`` of the kept frames gives the parameter back between them (to
    the time share that makes it rise strictly and the linear interpolation), 0 before
    the first frame and 1 after the last, on any subset of the frames."""
    frames = np.arange(100, 1101, dtype=float)
    u = (frames - frames[0]) / (frames[-1] - frames[0])
    v = u + 0.03 * np.sin(2 * np.pi * 3 * u)  # rises: slope 1 +- 0.57
    kept = adaptive_knots.parameter_frames(v, u, frames, 12)
    assert np.all(np.diff(kept) > 0.0) and kept[0] == frames[0] and kept[-1] == frames[-1]
    back = adaptive_knots.frame_parameter(frames, kept)
    assert np.abs(back - v).max() <= adaptive_knots.TIME_SHARE * 0.03 + 1e-3
    subset = frames[::7]
    np.testing.assert_array_equal(adaptive_knots.frame_parameter(subset, kept), back[::7])
    assert adaptive_knots.frame_parameter(np.array([0.0, 5000.0]), kept).tolist() == [0.0, 1.0]


def test_the_binding_reads_the_path_at_the_fits_parameter(walk):
    """With the fit's parameter frames, every mode's frame sits on the path where the fit
    put it: the residual is within the fit's error; at the frames' normalized time the
    adaptive fit's point lags or leads the root along the path. The unedited path gives
    the motion back exactly either way."""
    track, leg = walk
    u_turn = turned(track, 180.0, 0.3)
    path = fit_path(u_turn, leg_length=leg, fps=FPS)
    assert path.parameter_frames is not None
    for mode in ("TIME", "ARC_LENGTH", "PROJECTED"):
        read = bind(u_turn, path.curve, mode, fps=FPS, parameter_frames=path.parameter_frames)
        timed = bind(u_turn, path.curve, mode, fps=FPS)
        if mode == "TIME":
            at_fit, at_time = (np.linalg.norm(path.curve.evaluate(b.u_time, 0)[0][:, :2]
                                              - u_turn.positions[:, :2], axis=1)
                               for b in (read, timed))
            assert at_fit.max() <= BOUNDS.max * leg
            assert at_time.max() > 4.0 * at_fit.max()  # 0.46 legs against 0.09
        solved = solve(read, path.curve)
        np.testing.assert_allclose(solved.positions, u_turn.positions, rtol=0, atol=1e-9)


def test_unsorted_parameters_fit_as_if_sorted():
    """The least squares is the same in any sample order (``BSplineSystem`` sums sorted
    parameters per knot span, others per sample)."""
    rng = np.random.default_rng(5)
    u = np.concatenate(([0.0], np.sort(rng.random(400)), [1.0]))
    target = np.column_stack((np.cos(3 * u), np.sin(5 * u), np.zeros_like(u)))
    inner = 1 + rng.permutation(len(u) - 2)
    shuffled = np.concatenate(([0], inner, [len(u) - 1]))
    sorted_fit = _through_ends_at(u, target, 9, 4, False, 0.0, 1e-6)
    shuffled_fit = _through_ends_at(u[shuffled], target[shuffled], 9, 4, False, 0.0, 1e-6)
    np.testing.assert_allclose(shuffled_fit.points, sorted_fit.points, rtol=0.0, atol=1e-9)


def test_a_long_take_with_a_u_turn_is_fitted_adaptively_on_all_frames():
    """Over ``AUTO_SEARCH_FRAMES`` frames: the parameters found on the searched frames,
    interpolated to all of them, give a curve that hugs on all of them."""
    track, leg = walk_track(fps=1500.0)
    u_turn = turned(track, 180.0, 0.3)
    assert len(u_turn) > AUTO_SEARCH_FRAMES
    choice = auto_fit(u_turn, leg)
    assert choice.adaptive and choice.hugs
    assert not misses_bounds(u_turn, choice.curve, leg)
    assert misses_bounds(u_turn, fit_through_ends(u_turn, choice.control_points), leg)


@pytest.mark.parametrize("fps", [None, FPS])
def test_a_recorded_count_refits_to_the_curve_auto_picked(walk, fps):
    """A path file records Auto's count and ``apply`` fits that count again: the same
    adaptive curve (the motion bound to it comes back exactly), on a short and a long
    take; a count that hugs with uniform knots refits to the uniform fit; a count that
    misses with both (too few for the U-turn) to the uniform one, as Auto would fit it."""
    track, leg = walk
    long_track = walk_track(fps=1500.0)[0]
    for u_turn in (turned(track, 180.0, 0.3), turned(long_track, 180.0, 0.3)):
        picked = fit_path(u_turn, leg_length=leg, fps=fps)
        again = fit_path(u_turn, control_points=picked.control_points, leg_length=leg, fps=fps)
        assert picked.choice.adaptive
        np.testing.assert_array_equal(again.curve.points, picked.curve.points)
        fewer = fit_path(u_turn, control_points=4, leg_length=leg, fps=fps)
        uniform = fit_through_ends(u_turn, 4, fps=fps, leg_length=leg if fps else None)
        np.testing.assert_array_equal(fewer.curve.points, uniform.points)
    straight = fit_path(track, control_points=6, leg_length=leg)
    np.testing.assert_array_equal(straight.curve.points, fit_through_ends(track, 6).points)


# --- the shared clips ------------------------------------------------------------------------


@pytest.mark.shared
def test_the_long_dance_hugs_within_its_cap(shared_clip):
    """The 30 s dance wound round a small floor: uniform knots miss at its cap (RMS 5.6%,
    max 32.9% of a leg at 31 points); adaptive knots hug within the cap, and its recorded
    count refits to the same curve and parameter frames."""
    shared_clip(DANCE)  # skips without ../shared/mocap
    track, leg = shared_track(DANCE)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        path = fit_path(track, leg_length=leg)
        again = fit_path(track, control_points=path.control_points, leg_length=leg)
    cap = auto_point_cap(track, leg)
    assert misses_bounds(track, fit_through_ends(track, cap), leg)
    assert path.choice.adaptive and path.control_points <= cap
    assert path.quality.hugs and path.quality.good
    assert path.quality.verdict.startswith("Good fit")
    assert_hugs_everywhere(track, path.curve, leg)
    np.testing.assert_array_equal(again.curve.points, path.curve.points)
    np.testing.assert_array_equal(again.parameter_frames, path.parameter_frames)


@pytest.mark.shared
def test_auto_hugs_every_shared_clip(shared_mocap_dir):
    from tests.core.test_fit_auto import SHARED_CLIPS

    assert SHARED_CLIPS
    for name in SHARED_CLIPS:
        track, leg = shared_track(name)
        assert auto_fit(track, leg).hugs, name


@pytest.mark.shared
@pytest.mark.parametrize(("index", "sideways"), [(10, -2.0), (14, 2.0)])
def test_the_long_dances_adaptive_path_holds_edits_read_at_its_parameter(
        shared_clip, index, sideways):
    """The long dance's Auto curve (29 points, adaptive) with point 10 (14) dragged two
    legs right (left): every mode holds within issue 12's 1.3x when the binding reads
    the fit's parameter frames; read at the frames' normalized time instead, PROJECTED's
    descent starts up to half a span from the fit's own point and lands elsewhere round
    the dancer's hairpins: 1.86x (1.85x)."""
    from bench import edits
    from tests.core.test_edit_robustness import TARGET, check, drag_point, prepared

    shared_clip(DANCE)  # skips without ../shared/mocap
    edit = drag_point(index, sideways, 0.0)
    check(DANCE, edit, TARGET)
    clip, body, curve, _bindings = prepared(DANCE)
    timed = bind(clip.track, curve, "PROJECTED", fps=clip.fps)
    edited = NurbsCurve(edit[1](curve.points, clip.leg_length), order=curve.order)
    solved = solve(timed, edited)
    assert edits.one_frame_ratio(body, solved.positions, solved.rotations).ratio > TARGET
