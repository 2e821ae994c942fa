"""Any curve: Poly, Bezier and NURBS (open and cyclic) evaluated and measured against
analytic shapes, closed curves wrapping in the solve, and the follow transform that puts
the clip's first frame on a drawn curve's start, facing along it."""

from __future__ import annotations

import numpy as np
import pytest

from core.arc_length import ArcLengthTable
from core.curves import BezierCurve, NurbsCurve, PolyCurve, is_closed
from core.fit import fit_path
from core.follow import check_drawn, follow, follow_transform
from core.rotations import quat_multiply, yaw_quat
from core.solve import bind, solve
from core.track import RootTrack

PARABOLA_LENGTH = (2 * np.sqrt(5) + np.arcsinh(2)) / 4  # y = x^2, x in [0, 1]


def walk(count=400, length=6.0, sway=0.03, heading=0.0, start=(0.0, 0.0)):
    """A straight walk of ``length`` m heading ``heading`` rad, with sway and bobbing."""
    t = np.linspace(0.0, 1.0, count)
    local = np.stack((length * t, sway * np.sin(2 * np.pi * 6 * t)), 1)
    cosine, sine = np.cos(heading), np.sin(heading)
    ground = local @ np.array([[cosine, sine], [-sine, cosine]]) + start
    height = 0.95 + 0.02 * np.sin(2 * np.pi * 12 * t)
    yaw = heading + 0.1 * np.sin(2 * np.pi * 6 * t)
    return RootTrack(np.arange(count) + 1.0, np.column_stack((ground, height)), yaw_quat(yaw))


def square(side=1.0):
    return np.array([[0, 0, 0], [side, 0, 0], [side, side, 0], [0, side, 0]], float)


def distance_to_polyline(points, vertices, closed):
    """Each point's ground distance (N,) to the nearest segment of the polyline
    ``vertices`` (heights left out: the walk bobs)."""
    points, vertices = points * [1, 1, 0], vertices * [1, 1, 0]
    ends = np.vstack((vertices, vertices[:1])) if closed else vertices
    a, b = ends[:-1], ends[1:]
    ab = b - a
    t = np.clip(np.einsum("nsd,sd->ns", points[:, None] - a, ab)
                / np.einsum("sd,sd->s", ab, ab), 0.0, 1.0)
    nearest = a + t[..., None] * ab
    return np.linalg.norm(points[:, None] - nearest, axis=2).min(axis=1)


# --- evaluation and arc length -----------------------------------------------------------

def test_poly_runs_straight_between_its_points_uniform_in_u():
    points = np.array([[0, 0, 0], [3, 0, 0], [3, 4, 0]], float)
    curve = PolyCurve(points)
    np.testing.assert_allclose(curve.evaluate(np.array([0.0, 0.5, 1.0]), 0)[0], points)
    np.testing.assert_allclose(curve.evaluate(np.array([0.25]), 0)[0], [[1.5, 0, 0]])
    value, first, second = curve.evaluate(np.array([0.25, 0.75]), 2)
    np.testing.assert_allclose(first, [[6, 0, 0], [0, 8, 0]])  # a segment per half of u
    np.testing.assert_array_equal(second, 0.0)
    table = ArcLengthTable.for_curve(curve)
    assert table.length == pytest.approx(7.0, rel=1e-12)
    s = np.linspace(0.0, 7.0, 15)
    on = curve.evaluate(table.u_of_s(s), 0)[0]
    expected = np.where(s[:, None] <= 3, [1, 0, 0] * s[:, None],
                        [3, 0, 0] + [0, 1, 0] * (s[:, None] - 3))
    np.testing.assert_allclose(on, expected, atol=1e-9)


def test_cyclic_poly_closes_with_a_segment_back_to_the_first_point():
    curve = PolyCurve(square(2.0), cyclic=True)
    assert is_closed(curve) and curve.segment_count == 4
    np.testing.assert_allclose(curve.evaluate(np.array([0.875]), 0)[0], [[0, 1, 0]])
    assert ArcLengthTable.for_curve(curve).length == pytest.approx(8.0, rel=1e-12)
    assert ArcLengthTable.for_curve(PolyCurve(square(2.0))).length == pytest.approx(6.0)


def test_bezier_parabola_has_its_analytic_arc_length():
    # y = x^2 on [0, 1] as a cubic: the quadratic (0,0), (0.5,0), (1,1) degree-elevated
    co = np.array([[0, 0, 0], [1, 1, 0]], float)
    right = np.array([[1 / 3, 0, 0], [4 / 3, 4 / 3, 0]])
    left = np.array([[-1 / 3, 0, 0], [2 / 3, 1 / 3, 0]])
    curve = BezierCurve(co, left, right)
    x = curve.evaluate(np.linspace(0, 1, 11), 0)[0]
    np.testing.assert_allclose(x[:, 1], x[:, 0] ** 2, atol=1e-12)
    assert ArcLengthTable.for_curve(curve).length == pytest.approx(PARABOLA_LENGTH, rel=1e-8)


def test_cyclic_bezier_circle_closes_and_is_about_two_pi_long():
    k = 4 / 3 * (np.sqrt(2) - 1)  # Blender's Bezier circle: four points, handles k r long
    angles = np.arange(4) * np.pi / 2
    co = np.column_stack((np.cos(angles), np.sin(angles), 0 * angles))
    tangent = np.column_stack((-np.sin(angles), np.cos(angles), 0 * angles))
    curve = BezierCurve(co, co - k * tangent, co + k * tangent, cyclic=True)
    assert curve.segment_count == 4
    ends = curve.evaluate(np.array([0.0, 1.0]), 1)
    np.testing.assert_allclose(ends[0][0], ends[0][1], atol=1e-12)
    np.testing.assert_allclose(ends[1][0], ends[1][1], atol=1e-12)  # smooth at the seam
    radius = np.linalg.norm(curve.evaluate(np.linspace(0, 1, 401), 0)[0], axis=1)
    assert np.abs(radius - 1).max() < 3e-4
    assert ArcLengthTable.for_curve(curve).length == pytest.approx(2 * np.pi, rel=3e-4)
    open_curve = BezierCurve(co, co - k * tangent, co + k * tangent)
    assert ArcLengthTable.for_curve(open_curve).length == pytest.approx(1.5 * np.pi, rel=3e-4)


def test_nurbs_of_order_two_is_its_polyline_and_order_three_the_parabola():
    points = np.array([[0, 0, 0], [3, 0, 0], [3, 4, 0]], float)
    line = NurbsCurve(points, order=2)
    assert ArcLengthTable.for_curve(line).length == pytest.approx(7.0, rel=1e-12)
    parabola = NurbsCurve(np.array([[0, 0, 0], [0.5, 0, 0], [1, 1, 0]]), order=3)
    x = parabola.evaluate(np.linspace(0, 1, 11), 0)[0]
    np.testing.assert_allclose(x[:, 1], x[:, 0] ** 2, atol=1e-12)
    assert ArcLengthTable.for_curve(parabola).length == pytest.approx(PARABOLA_LENGTH,
                                                                       rel=1e-8)


def test_cyclic_nurbs_is_the_periodic_b_spline_of_its_points():
    closed_square = NurbsCurve(square(2.0), order=2, cyclic=True)
    assert ArcLengthTable.for_curve(closed_square).length == pytest.approx(8.0, rel=1e-12)
    angles = np.arange(6) * np.pi / 3
    hexagon = np.column_stack((np.cos(angles), np.sin(angles), 0 * angles))
    for endpoint in (False, True):  # Endpoint on: Blender's knots, no longer periodic
        curve = NurbsCurve(hexagon, order=4, endpoint=endpoint, cyclic=True)
        value, first, second = curve.evaluate(np.array([0.0, 1.0]), 2)
        np.testing.assert_allclose(value[0], value[1], atol=1e-12)  # closed
        inside = np.linspace(0, 1, 50)[:-1]  # the reference's spans end short of u = 1
        np.testing.assert_allclose(curve.evaluate(inside, 0)[0],
                                   curve.evaluate_reference(inside), atol=1e-12)
        if not endpoint:
            # the uniform cubic at a knot: (P0 + 4 P1 + P2) / 6, and C2 round the seam
            np.testing.assert_allclose(value[0], (hexagon[0] + 4 * hexagon[1] + hexagon[2])
                                       / 6, atol=1e-12)
            for derivative in (first, second):
                np.testing.assert_allclose(derivative[0], derivative[1], atol=1e-9)
    # six-fold symmetric: length 6 x one span's
    table = ArcLengthTable.for_curve(NurbsCurve(hexagon, order=4, endpoint=False, cyclic=True))
    assert table.s_of_u(np.array([1 / 6]))[0] == pytest.approx(table.length / 6, rel=1e-8)


def test_blenders_nurbs_circle_is_a_circle_of_length_two_pi():
    # Add > Curve > Nurbs Circle: order 3, Cyclic, Endpoint and Bezier knots, the square's
    # corners weighted 1 / sqrt(2): a rational quadratic, exactly a circle
    corners = np.array([[0, -1], [-1, -1], [-1, 0], [-1, 1], [0, 1], [1, 1], [1, 0], [1, -1]],
                       float)
    weights = np.where(np.abs(corners).sum(axis=1) == 2, np.sqrt(0.5), 1.0)
    circle = NurbsCurve(np.column_stack((2 * corners, np.zeros(8))), order=3,
                        weights=weights, endpoint=True, bezier=True, cyclic=True)
    radius = np.linalg.norm(circle.evaluate(np.linspace(0, 1, 1001), 0)[0], axis=1)
    np.testing.assert_allclose(radius, 2.0, rtol=1e-12)
    assert ArcLengthTable.for_curve(circle).length == pytest.approx(4 * np.pi, rel=1e-8)
    np.testing.assert_allclose(circle.evaluate(np.array([0.0]), 0)[0], [[0, -2, 0]],
                               atol=1e-12)  # it starts on the first point, as Blender's


def test_blender_knots_for_each_flag():
    from core.bspline import blender_knots

    def whole(*args):
        knots = blender_knots(*args)
        return (knots * (knots[-1] / np.diff(np.unique(knots)).min())).round(12).tolist()

    assert whole(5, 3, False, False, False) == [0, 1, 2, 3, 4, 5, 6, 7]
    assert whole(5, 3, True, False, False) == [0, 0, 0, 1, 2, 3, 3, 3]
    assert whole(5, 3, True, True, False) == [0, 0, 0, 1, 1, 2, 2, 2]
    assert whole(5, 3, False, True, False) == [0, 0, 1, 1, 2, 2, 3, 3]
    assert whole(4, 3, False, False, True) == list(range(9))
    # cyclic with Endpoint: one first knot, then k - 1; the last 2k - 1 repeat the first
    # spacings in order (on as few points as the order, repeating knots just written)
    assert whole(4, 3, True, False, True) == [0, 1, 1, 2, 3, 4, 4, 5, 6]
    assert whole(4, 4, True, False, True) == [0, 1, 1, 1, 2, 3, 3, 3, 4, 5, 5]


@pytest.mark.parametrize("flags, words", [
    (dict(order=3, bezier=True, cyclic=True, count=5), "needs a multiple of 2 points"),
    (dict(order=4, bezier=True, endpoint=False, count=4), "needs more than 4 points"),
])
def test_nurbs_flags_blender_draws_no_curve_for_are_refused(flags, words):
    count = flags.pop("count")
    points = np.column_stack((np.arange(count), np.arange(count) % 2, np.zeros(count)))
    with pytest.raises(ValueError, match=words):
        NurbsCurve(points.astype(float), **flags)


def test_a_curve_with_no_length_is_refused():
    with pytest.raises(ValueError, match="no length"):
        check_drawn(PolyCurve(np.ones((3, 3))))


# --- closed curves wrap in the solve -------------------------------------------------------

@pytest.mark.parametrize("progress", ["ARC_LENGTH", "PROJECTED"])
@pytest.mark.parametrize("window", [None, 0.0])
def test_a_clip_longer_than_a_closed_curve_keeps_walking_round_it(progress, window):
    track = walk(length=6.0, sway=0.0)
    fitted = fit_path(track, method="AUTO").curve
    binding = bind(track, fitted, progress, heading_window=window, fps=30.0)
    ring = PolyCurve(square(1.125) + [4.0, -1.0, 0.0], cyclic=True)  # 4.5 m: 1.3 times
    solved = follow(binding, ring)
    off = distance_to_polyline(solved.positions, ring.points, closed=True)
    corner_cut = 0.3 if window is None else 1e-6  # the windowed frame rounds the corners
    assert np.percentile(off, 90) < corner_cut
    assert off.max() < 0.05 + corner_cut
    steps = np.linalg.norm(np.diff(solved.positions[:, :2], axis=0), axis=1)
    assert steps.max() < 3 * np.median(steps)  # no jump where the arc length wraps
    opened = solve(binding, PolyCurve(ring.points))  # open: runs off the end instead
    assert distance_to_polyline(opened.positions[-20:], ring.points,
                                closed=True).max() > 0.5


def test_a_closed_curve_wraps_twice_round():
    track = walk(length=6.0, sway=0.0)
    binding = bind(track, fit_path(track, method="AUTO").curve, "ARC_LENGTH",
                   heading_window=0.0)
    ring = PolyCurve(square(0.75), cyclic=True)  # 3 m round: twice
    solved = follow(binding, ring)
    assert binding.distance[-1] > 2 * 3.0 - 0.1
    off = distance_to_polyline(solved.positions, ring.points, closed=True)
    assert off.max() < 1e-6
    wrapped = np.mod(binding.distance, 3.0)
    np.testing.assert_allclose(solved.parameters,
                               ArcLengthTable.for_curve(ring).u_of_s(wrapped), atol=1e-12)


# --- the follow transform --------------------------------------------------------------------

DRAWN = {  # each runs straight along +Y from (2, 5) for 3 m or more, then turns left
    "POLY": PolyCurve(np.array([[2.0, 5.0, 0.0], [2.0, 9.0, 0.0], [-3.0, 12.0, 0.0]])),
    "BEZIER": BezierCurve(np.array([[2.0, 5.0, 0.0], [2.0, 8.0, 0.0], [-3.0, 12.0, 0.0]]),
                          np.array([[2.0, 3.0, 0.0], [2.0, 7.0, 0.0], [-1.0, 12.0, 0.0]]),
                          np.array([[2.0, 6.0, 0.0], [2.0, 10.0, 0.0], [-5.0, 12.0, 0.0]])),
    "NURBS": NurbsCurve(np.array([[2.0, 5.0, 0.0], [2.0, 7.0, 0.0], [2.0, 9.0, 0.0],
                                  [-1.0, 12.0, 0.0], [-3.0, 12.0, 0.0]]), order=3),
}


@pytest.mark.parametrize("progress", ["ARC_LENGTH", "PROJECTED"])
@pytest.mark.parametrize("kind", sorted(DRAWN))
def test_follow_puts_the_first_frame_on_the_curve_start_facing_along_it(kind, progress):
    track = walk(heading=0.6, start=(-4.0, 1.0))  # heading 34 degrees, off the origin
    fitted = fit_path(track, method="AUTO").curve
    binding = bind(track, fitted, progress, fps=30.0)
    drawn = DRAWN[kind]
    solved = follow(binding, drawn)
    start, tangent = (v[0] for v in drawn.evaluate(np.array([0.0]), 1))
    # the path point on the curve's start (Projected: its smoothing starts 2 cm in)
    near = 1e-9 if progress == "ARC_LENGTH" else 0.03
    exact = 1e-9 if progress == "ARC_LENGTH" else 1e-4  # the fitted path is not quite straight
    assert binding.distance[0] <= near
    path_start = drawn.evaluate(solved.parameters[:1], 0)[0][0]
    assert np.linalg.norm(path_start - start) <= near + 1e-9
    # the frame facing along the curve (+Y here), the root where the actor stood
    frame_heading = 2 * np.arctan2(solved.frame_rotations[0, 3], solved.frame_rotations[0, 0])
    assert np.angle(np.exp(1j * (frame_heading - np.arctan2(tangent[1], tangent[0])))) \
        == pytest.approx(0.0, abs=1e-9)
    transform = follow_transform(binding, fitted, drawn)
    fitted_heading = 2 * np.arctan2(*solve(binding, fitted).frame_rotations[0, [3, 0]])
    assert transform.angle == pytest.approx(np.pi / 2 - fitted_heading, abs=exact)
    assert transform.angle == pytest.approx(np.pi / 2 - 0.6, abs=2e-3)  # the fit sways
    # (the frames' origins are the path's mean point over a window: microns off a curve)
    np.testing.assert_allclose(transform.points(fitted.evaluate(np.array([0.0]), 0)[0]),
                               [start], atol=1e-5)
    # frame 0 is the source's frame 0 moved rigidly by the follow transform
    moved = transform.points(track.positions[:1])[0]
    assert np.linalg.norm(solved.positions[0] - moved) < exact
    turned = transform.rotations(track.rotations[:1])[0]
    assert abs(np.dot(turned, solved.rotations[0])) == pytest.approx(1.0, abs=exact)
    # ... and the clip then walks along the curve, as far as the actor walked
    path = drawn.evaluate(solved.parameters, 0)[0]
    walked = np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1).sum()
    assert walked == pytest.approx(binding.distance[-1] - binding.distance[0], rel=0.02)


def test_the_follow_transform_of_the_fitted_curve_itself_is_the_identity():
    track = walk(heading=-1.0)
    fitted = fit_path(track, method="AUTO").curve
    binding = bind(track, fitted, "PROJECTED", fps=30.0)
    transform = follow_transform(binding, fitted, fitted)
    assert transform.angle == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(transform.points(track.positions), track.positions, atol=1e-12)
    yaw = quat_multiply(yaw_quat(np.array([0.0])), track.rotations[:1])
    np.testing.assert_allclose(transform.rotations(track.rotations[:1]), yaw, atol=1e-12)
