"""Path fitting: polynomial recovery, error reporting, B-spline conversion, bad input."""

import warnings

import numpy as np
import pytest

from core.fit import fit_bspline, fit_path, fit_polynomial, polynomial_to_nurbs
from core.rotations import yaw_quat
from core.track import RootTrack


def make_track(positions, frames=None):
    positions = np.asarray(positions, dtype=float)
    frames = np.arange(len(positions)) if frames is None else frames
    return RootTrack(frames, positions, yaw_quat(np.zeros(len(positions))))


def cubic_positions(count=400):
    t = np.linspace(0.0, 1.0, count)
    x = 3 * t**3 - 2 * t**2 + 5 * t
    y = -t**3 + 4 * t**2
    return np.stack((x, y, np.full(count, 0.95)), axis=1), t


def test_a_pause_is_not_a_fit_error():
    t = np.linspace(0, 1, 300)
    x = np.clip(t * 3 - 1, 0, 1) * 4  # stands, walks 4 m along x, stands
    positions = np.stack((x, np.zeros_like(x), np.ones_like(x)), axis=1)
    fit = fit_path(make_track(positions), degree=3, control_points=6, method="POLYNOMIAL")
    time_matched = np.abs(fit.curve.evaluate(t, 0)[0][:, 0] - x)
    # the geometry is right: most frames sit on the path whatever their timing
    assert fit.rms < 0.25 * np.sqrt(np.mean(time_matched**2))


def test_known_polynomial_is_recovered_exactly():
    positions, _ = cubic_positions()
    track = make_track(positions)
    polynomial, notes = fit_polynomial(track, degree=3)
    assert notes == []
    u = np.linspace(0, 1, 50)
    expected = cubic_positions(50)[0]
    assert np.allclose(polynomial.evaluate(u)[:, :2], expected[:, :2], atol=1e-12)
    assert np.allclose(polynomial.evaluate(u)[:, 2], 0.0)  # on the ground plane
    fit = fit_path(track, degree=3, control_points=6, order=4, method="POLYNOMIAL")
    assert fit.rms < 1e-10 and fit.max < 1e-10
    assert fit.conversion_error < 1e-10  # degree < order: exact


def test_fit_error_is_reported_correctly():
    positions, t = cubic_positions(2000)
    lateral = 0.1 * np.sin(2 * np.pi * 40 * t)  # high-frequency sway no cubic can follow
    positions[:, 1] += lateral
    fit = fit_path(make_track(positions), degree=3, control_points=8, method="POLYNOMIAL")
    assert fit.rms == pytest.approx(0.1 / np.sqrt(2), rel=0.15)
    # the same numbers, measured independently: brute-force closest point on the curve
    dense = fit.curve.evaluate_reference(np.linspace(0, 1, 20001))
    gaps = positions[:, None, :2] - dense[None, ::1, :2]
    distance = np.sqrt((gaps**2).sum(axis=2).min(axis=1))
    assert fit.rms == pytest.approx(np.sqrt(np.mean(distance**2)), rel=1e-4)
    assert fit.max == pytest.approx(distance.max(), rel=1e-4)
    assert fit.max == pytest.approx(0.1, rel=0.15)


def test_follow_height_fits_the_vertical_axis():
    positions, t = cubic_positions()
    positions[:, 2] = 1.0 + 2.0 * t  # walking up a slope
    ground = fit_path(make_track(positions), degree=3, control_points=6, method="POLYNOMIAL")
    sloped = fit_path(make_track(positions), degree=3, control_points=6, follow_height=True,
                      method="POLYNOMIAL")
    assert np.allclose(ground.curve.points[:, 2], 0.0)
    assert sloped.max < 1e-9
    assert sloped.curve.points[-1, 2] == pytest.approx(3.0)


def test_high_degree_conversion_reports_its_error():
    positions, t = cubic_positions()
    positions[:, 1] += 0.3 * np.sin(6 * t)
    path, _ = fit_polynomial(make_track(positions), degree=8)
    curve, error = polynomial_to_nurbs(path, control_points=12, order=4)
    dense = np.linspace(0, 1, 999)
    measured = np.linalg.norm(curve.evaluate(dense, 0)[0] - path.evaluate(dense), axis=1).max()
    assert 0 < error and measured <= error * 1.05


def test_direct_bspline_follows_a_turning_walk_closer_than_a_cubic():
    angle = np.linspace(0, np.pi / 2, 600)
    corner = np.where(angle < np.pi / 4, 0, 1)
    positions = np.stack((np.cos(angle) * 5, np.sin(angle) * 5 + corner * 0.0, np.ones(600)), 1)
    positions[:, 0] += np.where(angle > 1.0, -(angle - 1.0) * 3, 0)  # a sharpish turn
    track = make_track(positions)
    cubic = fit_path(track, degree=3, control_points=8, method="POLYNOMIAL")
    direct = fit_path(track, control_points=8, method="BSPLINE")
    assert direct.rms < 0.5 * cubic.rms


def test_degree_clamped_with_a_warning():
    positions, _ = cubic_positions(5)
    with pytest.warns(UserWarning, match="clamped to 4"):
        fit = fit_path(make_track(positions), degree=9, control_points=4, method="POLYNOMIAL")
    assert fit.degree == 4


def test_bezier_fit_is_the_same_curve():
    positions, _ = cubic_positions()
    track = make_track(positions)
    nurbs = fit_path(track, degree=3, control_points=7, method="POLYNOMIAL")
    bezier = fit_path(track, degree=3, control_points=7, curve_type="BEZIER", method="POLYNOMIAL")
    u = np.linspace(0, 1, 100)
    assert np.allclose(nurbs.curve.evaluate(u, 0)[0], bezier.curve.evaluate(u, 0)[0], atol=1e-10)


@pytest.mark.parametrize(
    ("frames", "message"),
    [(0, "at least 3 frames"), (1, "at least 3 frames"), (2, "at least 3 frames")],
)
def test_too_few_frames(frames, message):
    with pytest.raises(ValueError, match=message):
        make_track(np.zeros((frames, 3)) + np.arange(frames)[:, None])


def test_bad_input_messages():
    positions, _ = cubic_positions(50)
    track = make_track(positions)
    with pytest.raises(ValueError, match="never moves"):
        make_track(np.ones((10, 3)))
    bad = positions.copy()
    bad[7, 1] = np.nan
    with pytest.raises(ValueError, match="NaN or infinite.*index 7"):
        make_track(bad)
    bad[7, 1] = np.inf
    with pytest.raises(ValueError, match="NaN or infinite"):
        make_track(bad)
    with pytest.raises(ValueError, match="degree 0 is out of range"):
        fit_path(track, degree=0, method="POLYNOMIAL")
    with pytest.raises(ValueError, match="order 9 is out of range"):
        fit_path(track, order=9, control_points=12, method="POLYNOMIAL")
    with pytest.raises(ValueError, match="fewer than the order"):
        fit_path(track, control_points=3, order=4, method="POLYNOMIAL")
    with pytest.raises(ValueError, match="at most 50 control points"):
        fit_bspline(track, control_points=60)
    with pytest.raises(ValueError, match="strictly increasing"):
        make_track(positions, frames=np.zeros(50))


def test_fit_returns_no_nan_on_near_static_motion():
    rng = np.random.default_rng(1)
    positions = np.ones((200, 3)) + rng.normal(scale=1e-3, size=(200, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fit = fit_path(make_track(positions), degree=3, control_points=4, method="POLYNOMIAL")
    assert np.all(np.isfinite(fit.curve.points))


def test_a_root_that_only_bobs_up_and_down_gets_no_path():
    t = np.linspace(0, 1, 100)
    positions = np.stack((np.zeros_like(t), np.zeros_like(t), 1 + 0.3 * np.sin(9 * t)), 1)
    with pytest.raises(ValueError, match="does not travel"):
        fit_path(make_track(positions), degree=3, control_points=4, method="POLYNOMIAL")
