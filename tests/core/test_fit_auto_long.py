"""Auto on a long take: counts searched on at most ``AUTO_SEARCH_FRAMES`` evenly spaced
frames, the curve returned fitted on all of them; the fit's choice carried to its quality."""

from __future__ import annotations

import numpy as np

from core import bspline, fit
from core.fit import AUTO_SEARCH_FRAMES, BSplineSystem, auto_fit, fit_error, fit_through_ends
from core.fit_quality import BOUNDS
from core.rotations import yaw_quat
from core.sample_clip import make_walk_clip
from core.take import Take
from core.take_fit import FitSettings, fit_take
from core.track import RootTrack

LEG = 0.9  # m


def long_wander(count: int = 30_000) -> RootTrack:
    """A root weaving 2 m either side of a 40 m line, 30,000 frames."""
    x = np.linspace(0.0, 40.0, count)
    positions = np.stack((x, 2.0 * np.sin(x / 3.0), np.full(count, 0.93)), axis=1)
    return RootTrack(np.arange(count, dtype=float), positions, yaw_quat(np.zeros(count)))


def test_a_long_take_is_searched_on_few_frames_and_fitted_on_all(monkeypatch):
    track = long_wander()
    measured: list[int] = []
    real_error = fit.fit_error

    def recording(frames, curve, follow_height=False):
        measured.append(len(frames))
        return real_error(frames, curve, follow_height)

    monkeypatch.setattr(fit, "fit_error", recording)
    choice = auto_fit(track, LEG)
    assert choice.hugs
    full = [n for n in measured if n == len(track)]
    assert len(full) <= 2  # the found count (and the cap), confirmed on all frames
    assert all(n <= AUTO_SEARCH_FRAMES for n in measured if n != len(track))
    assert len(measured) > len(full)
    exact = fit_through_ends(track, choice.control_points, 4)
    np.testing.assert_array_equal(choice.curve.points, exact.points)
    rms, worst = real_error(track, choice.curve)
    assert rms <= BOUNDS.rms * LEG and worst <= BOUNDS.max * LEG


def test_the_fewest_on_the_searched_frames_is_the_fewest_on_all_here():
    track = long_wander()
    choice = auto_fit(track, LEG)
    fewer = fit_through_ends(track, choice.control_points - 1, 4)
    rms, worst = fit_error(track, fewer)
    assert rms > BOUNDS.rms * LEG or worst > BOUNDS.max * LEG


def test_the_path_carries_autos_choice_to_the_takes_quality(monkeypatch):
    searches = []
    real_auto = fit.auto_fit
    monkeypatch.setattr(fit, "auto_fit", lambda *a, **k: searches.append(1) or real_auto(*a, **k))
    fitted = fit_take(Take.of(make_walk_clip()), FitSettings())
    assert fitted.path.choice is not None
    assert fitted.path.choice.control_points == fitted.path.control_points
    assert fitted.quality.point_cap == fitted.path.choice.cap
    assert len(searches) == 1


def test_the_per_span_normal_equations_match_the_dense_basis():
    u = np.sort(np.random.default_rng(3).random(5000))
    u[[0, -1]] = 0.0, 1.0
    target = np.random.default_rng(4).normal(size=(len(u), 3))
    system = BSplineSystem.of(u, 17, 4, 0.0)
    assert system.span_starts is not None
    basis = bspline.basis_matrix(bspline.clamped_uniform_knots(17, 4), 4, u)
    np.testing.assert_allclose(system.normal, basis.T @ basis, rtol=0, atol=1e-9)
    np.testing.assert_allclose(system.right(target), basis.T @ target, rtol=0, atol=1e-9)
    shuffled = BSplineSystem.of(u[::-1], 17, 4, 0.0)  # unsorted: bincount
    assert shuffled.span_starts is None
    np.testing.assert_allclose(shuffled.normal, system.normal, rtol=0, atol=1e-9)


def test_a_given_count_at_the_cap_searches_once_for_the_advice(monkeypatch):
    """Apply refits at the file's count: its quality and the take's share one search."""
    count = 2000
    x = np.linspace(0.0, 5.0, count)
    positions = np.stack((x, 1.5 * np.sin(x * 8.0 * np.pi), np.full(count, 0.93)), axis=1)
    track = RootTrack(np.arange(count, dtype=float), positions, yaw_quat(np.zeros(count)))
    searches = []
    real_auto = fit.auto_fit
    monkeypatch.setattr(fit, "auto_fit", lambda *a, **k: searches.append(1) or real_auto(*a, **k))
    cap = fit.auto_point_cap(track, 10.0)
    path = fit.fit_path(track, control_points=cap, leg_length=10.0)
    assert not path.quality.hugs and path.quality.points_needed > cap
    assert path.choice is not None and path.choice.cap == cap
    again = fit.path_quality(track, path.curve, fit.AUTO, cap, 10.0, choice=path.choice)
    assert again.points_needed == path.quality.points_needed
    assert len(searches) == 1
