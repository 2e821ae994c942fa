"""Auto's adaptive knots (``core.adaptive_knots``, behind ``core.fit.AUTO_ADAPTIVE_KNOTS``:
off by default, on in this module but for the test that they are off by default): where
no uniform count within the cap hugs, the frames' curve parameter is spread by the path
and corrected to each frame's closest point, and the fit hugs within the cap, on a plain
clamped uniform NURBS; a track that hugs with uniform knots within the cap keeps them,
exactly. A path file's recorded count refits to the curve Auto picked. The shared-clip
tests skip without ../shared/mocap."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from core import adaptive_knots, bspline, fit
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
from core.track import RootTrack
from tests.core.test_fit_auto import closest_distances, misses_bounds, shared_track

DANCE = "cmu_94_01_indian_dance_long.bvh"
FPS = 30.0  # walk_track's frame rate: Auto holds the curve still at its pause


@pytest.fixture(scope="module")
def walk():
    return walk_track()


DEFAULT_ADAPTIVE = fit.AUTO_ADAPTIVE_KNOTS  # as imported, before the fixture turns it on


@pytest.fixture(autouse=True)
def adaptive(monkeypatch):
    """Adaptive knots on (the test that they are off by default sets them back)."""
    monkeypatch.setattr(fit, "AUTO_ADAPTIVE_KNOTS", True)


def test_adaptive_knots_are_off_by_default(walk, monkeypatch):
    """Off (``AUTO_ADAPTIVE_KNOTS``: the edit grid on the long dance): the U-turn that
    uniform knots cannot hug within the cap gets the cap's uniform fit, at Auto's count and
    at a recorded one."""
    assert DEFAULT_ADAPTIVE is False
    monkeypatch.setattr(fit, "AUTO_ADAPTIVE_KNOTS", DEFAULT_ADAPTIVE)
    track, leg = walk
    u_turn = turned(track, 180.0, 0.3)
    cap = auto_point_cap(u_turn, leg)
    choice = auto_fit(u_turn, leg)
    assert not choice.adaptive and not choice.hugs and choice.control_points == cap
    np.testing.assert_array_equal(choice.curve.points, fit_through_ends(u_turn, cap).points)
    again = fit_path(u_turn, control_points=cap, leg_length=leg)
    np.testing.assert_array_equal(again.curve.points, choice.curve.points)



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


def test_each_frames_parameter_stays_within_half_a_span_of_its_time(walk):
    """The binding and the hug measure find a frame's path point by descent from its
    normalized time: the fitted parameter never strays beyond ``SHIFT`` spans of it."""
    track, leg = walk
    tight = turned(track, 90.0, 0.2)
    for count in (5, 7, 9):
        _curve, v = _adaptive_through_ends(tight, count, 4, False, 0.0, 1e-6, leg)
        spans = adaptive_knots.knot_spans(count, 4)
        assert np.abs(v - tight.time_parameter).max() <= adaptive_knots.SHIFT / spans + 1e-12
        assert v[0] == 0.0 and v[-1] == 1.0
        assert np.abs(v - tight.time_parameter).max() > 0.1 / spans  # it does move


def test_the_parameter_runs_faster_where_the_path_turns(walk):
    """Per unit of time, more of the parameter (more knots) goes to the turn's frames than
    to the straight frames either side of it."""
    track, leg = walk
    tight = turned(track, 90.0, 0.4)
    origin = track.positions[0]
    forward = track.positions[-1, :2] - origin[:2]
    along = (track.positions[:, :2] - origin[:2]) @ (forward / np.linalg.norm(forward))
    in_turn = (along > 1.5) & (along < 1.5 + 0.4 * np.pi / 2)  # turned()'s start, arc
    u = tight.time_parameter
    v = adaptive_knots.complexity_parameter(u, tight.positions, leg, 3)
    rate = np.gradient(v, u)
    before = along < 1.0
    assert rate[in_turn].mean() > 1.2 * rate[before].mean()
    assert np.all(np.diff(v) >= 0.0)  # spread, never reordered


def test_unsorted_parameters_fit_as_if_sorted():
    """The least squares is the same in any sample order: corrected (unsorted) parameters
    are sorted first and summed per knot span."""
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
    """The 30 s dance wound round a small floor: uniform knots miss at its cap of 31
    (RMS 5.6%, max 32.9% of a leg); adaptive knots hug within the cap, and its recorded
    count refits to the same curve."""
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


@pytest.mark.shared
def test_auto_hugs_every_shared_clip(shared_mocap_dir):
    from tests.core.test_fit_auto import SHARED_CLIPS

    assert SHARED_CLIPS
    for name in SHARED_CLIPS:
        track, leg = shared_track(name)
        assert auto_fit(track, leg).hugs, name
