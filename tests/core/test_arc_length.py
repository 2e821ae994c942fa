"""Arc-length tables against closed forms; the inverse round trip."""

import numpy as np

from core.arc_length import ArcLengthTable
from core.curves import NurbsCurve


def test_rational_quarter_circle_length():
    curve = NurbsCurve(
        np.array([[2.0, 0, 0], [2.0, 2.0, 0], [0, 2.0, 0]]),
        order=3,
        weights=[1.0, np.sqrt(0.5), 1.0],
    )
    table = ArcLengthTable.for_curve(curve)
    assert abs(table.length - np.pi) / np.pi < 1e-7
    # s(u) against the exact angle of the point (radius 2)
    u = np.linspace(0, 1, 57)
    points = curve.evaluate(u, 0)[0]
    exact = 2.0 * np.arctan2(points[:, 1], points[:, 0])
    assert np.allclose(table.s_of_u(u), exact, rtol=1e-7, atol=1e-9)


def test_helix_length_with_non_uniform_speed():
    radius, pitch = 1.5, 0.4
    def speed(u):  # helix at angle theta = 4 pi u^2: non-constant speed
        dtheta = 8 * np.pi * u
        return dtheta * np.hypot(radius, pitch)
    table = ArcLengthTable.from_speed(speed, np.linspace(0, 1, 9))
    exact = 4 * np.pi * np.hypot(radius, pitch)
    assert abs(table.length - exact) / exact < 1e-7
    u = np.linspace(0, 1, 100)
    assert np.allclose(table.s_of_u(u), 4 * np.pi * u**2 * np.hypot(radius, pitch), rtol=1e-7,
                       atol=1e-9)


def test_inverse_round_trip():
    rng = np.random.default_rng(3)
    curve = NurbsCurve(rng.normal(size=(10, 3)) * 5, order=4)
    table = ArcLengthTable.for_curve(curve)
    u = rng.random(2000)
    assert np.abs(table.u_of_s(table.s_of_u(u)) - u).max() < 1e-12
    s = rng.random(2000) * table.length
    assert np.abs(table.s_of_u(table.u_of_s(s)) - s).max() < 1e-9 * table.length
    # against the brute-force polyline length
    dense = curve.evaluate(np.linspace(0, 1, 200001), 0)[0]
    polyline = np.linalg.norm(np.diff(dense, axis=0), axis=1).sum()
    assert abs(polyline - table.length) / table.length < 1e-6


def test_bezier_with_unequal_segments_is_exact_on_both_sides_of_a_joint():
    """A drawn Bezier whose segments differ in length has a parametric speed that jumps
    at each point (each segment gets an equal share of u): s(u) and its inverse must use
    each segment's own speed at its ends, not the next segment's."""
    from core.curves import BezierCurve

    co = np.array([[0.0, 0, 0], [10.0, 0, 0], [11.0, 0, 0], [20.0, 0, 0]])
    step = np.diff(co, axis=0) / 3.0
    right = np.vstack((co[:-1] + step, co[-1:] + step[-1:]))
    left = np.vstack((co[:1] - step[:1], co[1:] - step))
    curve = BezierCurve(co=co, left=left, right=right)  # straight, uniform speed per segment
    table = ArcLengthTable.for_curve(curve)
    u = np.linspace(0.0, 1.0, 3001)
    exact = curve.evaluate(u, 0)[0][:, 0]  # on a straight line along +x, s = x
    assert np.abs(table.s_of_u(u) - exact).max() < 1e-9 * table.length
    s = np.linspace(0.0, table.length, 3001)
    points = curve.evaluate(table.u_of_s(s), 0)[0][:, 0]
    assert np.abs(points - s).max() < 1e-9 * table.length
