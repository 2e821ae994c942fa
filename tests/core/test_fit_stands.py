"""A fitted path does not fold back where the root stands (core.fit's standing rows)."""

from __future__ import annotations

import numpy as np
import pytest

from core.fit import FOLD_SHARE, fit_path, standing_frames
from core.progress import standing_runs, walking_pace
from core.sample_tracks import walk_track
from core.timing_path import stretched_curve, timing_fit
from core.track import RootTrack

FPS = 30.0
POINTS = 16  # the bench's fit of the 2.5 s walk (bench.cycle.fit_curve): a fold on main


@pytest.fixture(scope="module")
def walk():
    """The generated walk (2.5 s, a 1.2 s stop, 2.5 s), its leg and its stop's frames."""
    track, leg = walk_track(fps=FPS)
    runs = standing_runs(track.positions, FPS, leg)
    assert len(runs) == 1, runs
    return track, leg, runs[0]


def _over_stop(curve, track, stop) -> tuple[float, float]:
    """The curve's horizontal arc length over the stop's frames and its chord there."""
    start, end = stop
    u = np.linspace(track.time_parameter[start], track.time_parameter[end - 1], 400)
    points = curve.evaluate(u, 0)[0][:, :2]
    arc = float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())
    return arc, float(np.linalg.norm(points[-1] - points[0]))


def _root_path(track, stop) -> float:
    start, end = stop
    return float(np.linalg.norm(np.diff(track.positions[start:end, :2], axis=0), axis=1).sum())


def test_the_time_fit_folds_back_at_the_stop_without_the_frame_rate(walk):
    """The cause: a time-parameterized fit with points to spare overshoots the stop and
    comes back (its arc over the stop well above the root's own travel there)."""
    track, leg, stop = walk
    curve = fit_path(track, 3, POINTS, 4, method="BSPLINE", leg_length=leg).curve
    arc, chord = _over_stop(curve, track, stop)
    assert arc > 2.0 * _root_path(track, stop)
    assert arc - chord > FOLD_SHARE * leg


@pytest.mark.parametrize("method", ["BSPLINE", "AUTO"])
def test_a_fit_given_the_frame_rate_stays_put_at_the_stop(walk, method):
    track, leg, stop = walk
    fit = fit_path(track, 3, POINTS, 4, method=method, leg_length=leg, fps=FPS)
    arc, chord = _over_stop(fit.curve, track, stop)
    assert arc <= _root_path(track, stop) + 0.01 * leg  # no more than the root's own travel
    assert arc - chord < FOLD_SHARE * leg
    assert fit.quality.hugs  # RMS <= 3%, max <= 10% of a leg


def test_a_fit_that_does_not_fold_is_left_as_it_is(walk):
    """Auto's few points slide through the stop without doubling back: the same curve."""
    track, leg, _ = walk
    plain = fit_path(track, leg_length=leg)
    held = fit_path(track, leg_length=leg, fps=FPS)
    assert held.control_points == plain.control_points
    np.testing.assert_array_equal(held.curve.points, plain.curve.points)


def test_ends_stay_exact_with_the_standing_rows(walk):
    track, leg, _ = walk
    curve = fit_path(track, 3, POINTS, 4, method="AUTO", leg_length=leg, fps=FPS).curve
    ends = curve.evaluate(np.array([0.0, 1.0]), 0)[0]
    np.testing.assert_allclose(ends[:, :2], track.positions[[0, -1], :2], atol=1e-9)


def test_standing_frames_are_the_stop_s_core(walk):
    track, leg, (start, end) = walk
    stands = standing_frames(track, FPS, leg)
    frames = np.rint(stands.u * (len(track) - 1)).astype(int)
    assert start <= frames.min() and frames.max() < end
    assert len(frames) > 0.5 * (end - start)
    assert standing_frames(track, None, leg) is None


def _stretched(track: RootTrack, factor: float) -> RootTrack:
    """``track`` with its ground travel stretched by ``factor`` about its first frame
    (``core.retime.scale_travel``'s stretch)."""
    start = track.positions[0, :2]
    positions = track.positions.copy()
    positions[:, :2] = start + factor * (positions[:, :2] - start)
    return RootTrack(track.frames, positions, track.rotations)


def test_the_timing_fit_given_the_pace_stays_put_at_the_stop(walk):
    """The add-on's timing fit (``timing_fit`` with the source's walking pace) holds the
    curve still at the stop as Fit Path does; without the pace it folds back."""
    track, leg, stop = walk
    pace = walking_pace(track.positions, FPS)
    held, _ = _over_stop(timing_fit(leg, FPS, pace=pace)(track), track, stop)
    assert held <= _root_path(track, stop) + 0.01 * leg
    plain, _ = _over_stop(timing_fit(leg, FPS)(track), track, stop)
    assert plain > 2.0 * _root_path(track, stop)


@pytest.mark.parametrize("factor", [0.5, 1.07, 1.9])
def test_the_timing_fit_s_stands_are_scale_free(walk, factor):
    """A track stretched by ``k`` about its first frame walks ``k`` times as fast: Fit
    Path's stands (a speed in legs a second) change with it, the timing fit's (in the
    track's own pace) do not, so its held fit is the held fit stretched (what
    ``BuildCache(scale_free=True)`` multiplies by)."""
    track, leg, _ = walk
    pace = walking_pace(track.positions, FPS)
    stretched = _stretched(track, factor)
    assert walking_pace(stretched.positions, FPS) == pytest.approx(factor * pace, rel=1e-12)
    own = standing_frames(track, FPS, leg)
    scaled = standing_frames(stretched, FPS, factor * leg)
    np.testing.assert_array_equal(scaled.u, own.u)
    if factor != 1.07:  # in legs a second the stop is another: shorter, or the walk too
        absolute = standing_frames(stretched, FPS, leg)
        assert absolute is None or not np.array_equal(absolute.u, own.u)
    fit = timing_fit(leg, FPS, pace=pace)
    curve = fit(track)
    start = track.positions[0, :2]
    np.testing.assert_allclose(fit(stretched).points,
                               stretched_curve(curve, start, factor).points, atol=1e-9)
