"""B-spline, NURBS and Bezier curves: basis properties, exactness, derivatives."""

import numpy as np
import pytest

from core import bspline, curves
from core.curves import BezierCurve, NurbsCurve, nurbs_to_bezier

RNG = np.random.default_rng(7)


@pytest.mark.parametrize("order", [2, 3, 4, 5, 6])
def test_partition_of_unity_and_end_interpolation(order):
    count = order + 5
    knots = bspline.clamped_uniform_knots(count, order)
    u = np.linspace(0.0, 1.0, 301)
    basis = bspline.basis_matrix(knots, order, u)
    assert np.allclose(basis.sum(axis=1), 1.0, atol=1e-13)
    assert np.all(basis >= -1e-15)
    curve = NurbsCurve(RNG.normal(size=(count, 3)), order=order)
    ends = curve.evaluate(np.array([0.0, 1.0]), derivatives=0)[0]
    assert np.allclose(ends, curve.points[[0, -1]], atol=1e-12)


@pytest.mark.parametrize("order", [2, 3, 4, 6])
@pytest.mark.parametrize("endpoint", [True, False])
def test_fast_evaluation_matches_cox_de_boor(order, endpoint):
    weights = RNG.uniform(0.5, 2.0, size=9)
    curve = NurbsCurve(RNG.normal(size=(9, 3)), order=order, weights=weights, endpoint=endpoint)
    u = RNG.random(500)
    assert np.allclose(curve.evaluate(u, 0)[0], curve.evaluate_reference(u), atol=1e-11)


@pytest.mark.parametrize("rational", [False, True])
def test_derivatives_match_finite_differences(rational):
    weights = RNG.uniform(0.5, 2.0, size=8) if rational else None
    curve = NurbsCurve(RNG.normal(size=(8, 3)), order=4, weights=weights)
    u = np.linspace(0.05, 0.95, 50)
    h = 1e-6
    point, first, second = curve.evaluate(u, derivatives=2)
    plus = curve.evaluate(u + h, 0)[0]
    minus = curve.evaluate(u - h, 0)[0]
    assert np.allclose(first, (plus - minus) / (2 * h), atol=1e-5 * np.abs(first).max())
    assert np.allclose(second, (plus - 2 * point + minus) / h**2, atol=2e-3 * np.abs(second).max())


def test_rational_quadratic_is_an_exact_quarter_circle():
    points = np.array([[1.0, 0, 0], [1.0, 1.0, 0], [0, 1.0, 0]])
    curve = NurbsCurve(points, order=3, weights=[1.0, np.sqrt(0.5), 1.0])
    samples = curve.evaluate(np.linspace(0, 1, 101), 0)[0]
    assert np.allclose(np.linalg.norm(samples, axis=1), 1.0, atol=1e-13)


def test_bspline_to_bezier_is_exact():
    curve = NurbsCurve(RNG.normal(size=(9, 3)), order=4)
    bezier = nurbs_to_bezier(curve)
    assert bezier.segment_count == curve.points.shape[0] - 3
    u = np.linspace(0.0, 1.0, 777)
    for ours, theirs in zip(curve.evaluate(u, 2), bezier.evaluate(u, 2), strict=True):
        assert np.allclose(ours, theirs, atol=1e-10 * max(1.0, np.abs(ours).max()))


def test_bezier_evaluation_is_bernstein():
    co = RNG.normal(size=(3, 3))
    left = co + RNG.normal(size=(3, 3))
    right = co + RNG.normal(size=(3, 3))
    curve = BezierCurve(co, left, right)
    t = 0.3
    p0, p1, p2, p3 = co[1], right[1], left[2], co[2]
    expected = (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t**2 * p2 + t**3 * p3
    assert np.allclose(curve.evaluate(np.array([0.5 + t / 2]), 0)[0][0], expected)


def test_bad_curves_raise_clear_errors():
    with pytest.raises(ValueError, match="order 7 is out of range"):
        NurbsCurve(np.zeros((8, 3)), order=7)
    with pytest.raises(ValueError, match="fewer than the order"):
        NurbsCurve(np.zeros((3, 3)), order=4)
    with pytest.raises(ValueError, match="NaN"):
        NurbsCurve(np.full((5, 3), np.nan))
    with pytest.raises(ValueError, match="positive"):
        NurbsCurve(np.zeros((5, 3)), weights=[1, 1, 0, 1, 1])
    with pytest.raises(ValueError, match="cubic"):
        nurbs_to_bezier(NurbsCurve(np.zeros((5, 3)), order=3))


@pytest.mark.parametrize("endpoint", [True, False])
def test_memory_is_linear_in_the_control_points(endpoint):
    """A 2,000-point NURBS is built with per-span matrices (S, k, k), not a dense point by
    span one: the dense way allocated ~0.7 GB here (15.9 GB for 10,000 points)."""
    import tracemalloc

    count = 2000
    points = np.column_stack((np.arange(count) * 0.01, np.sin(np.arange(count) * 0.01),
                              np.zeros(count)))
    curves._piece_matrix.cache_clear()
    tracemalloc.start()
    try:
        curve = curves.NurbsCurve(points, order=4, endpoint=endpoint)
        _size, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 20 * count * 4 * 4 * 8, peak  # a few (S, k, k) arrays, not S * K
    u = np.linspace(0.0, 1.0, 101)
    np.testing.assert_allclose(curve.evaluate(u, 0)[0], curve.evaluate_reference(u), atol=1e-9)
