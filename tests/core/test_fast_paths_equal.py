"""The re-solve's shortcuts give the numbers of the plain formulas they replace, bit for
bit: Horner's rule without its factors of 1 (``core.curves._evaluate_pieces``), the speed
from the first derivative alone (``core.curves.speed``), the inverse arc length with its
per-interval slope terms (``ArcLengthTable.u_of_s``) and the heading's quotients without
their fills and sign flips where there are none (``core.frames``)."""

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from numpy.polynomial import polynomial as P

from core import curves
from core.arc_length import ArcLengthTable
from core.curves import BezierCurve, NurbsCurve, PolyCurve, nurbs_to_bezier
from core.frames import heading_components, heading_halves
from core.solve import _past_the_ends

RNG = np.random.default_rng(23)
_RELATIVE_ZERO = 1e-9


def reference_pieces(coefficients, u, derivatives):
    """``_evaluate_pieces`` by another formula: each piece's polynomial and its
    derivatives by ``numpy.polynomial`` (power sums, not Horner's rule)."""
    order, dimensions, count = coefficients.shape
    scaled = np.asarray(u, dtype=float) * count
    index = np.clip(scaled.astype(np.intp), 0, count - 1)
    t = scaled - index
    results = []
    for level in range(derivatives + 1):
        value = np.zeros((len(t), dimensions))
        for piece in np.unique(index):
            rows = index == piece
            for axis in range(dimensions):
                series = P.polyder(coefficients[:, axis, piece], level) if level else \
                    coefficients[:, axis, piece]
                value[rows, axis] = P.polyval(t[rows], series)
        results.append(value * float(count) ** level)
    return results


def reference_u_of_s(table, s, iterations=2):
    """``ArcLengthTable.u_of_s`` as it was: the slope's terms and floor per query."""
    s = np.clip(np.asarray(s, dtype=float), 0.0, table.length)
    index = np.clip(np.searchsorted(table.s, s, side="right") - 1, 0, len(table.s) - 2)
    s0, inverse_chord, a1, a2, a3, b1, b2, b3, u0, width = np.take(
        table._inverse_coefficients[:10], index, axis=1)
    offset = s - s0
    fraction = offset * inverse_chord
    t = np.clip(((b3 * fraction + b2) * fraction + b1) * fraction, 0.0, 1.0)
    floor = 1e-3 / np.maximum(inverse_chord, 1e-300)
    for _ in range(iterations):
        value = ((a3 * t + a2) * t + a1) * t - offset
        slope = np.maximum((3.0 * a3 * t + 2.0 * a2) * t + a1, floor)
        t = np.clip(t - value / slope, 0.0, 1.0)
    return u0 + t * width


def reference_heading_components(tangents):
    norm = np.hypot(tangents[:, 0], tangents[:, 1])
    valid = norm > _RELATIVE_ZERO * max(float(norm.max(initial=0.0)), 1e-300)
    safe = np.where(valid, norm, 1.0)
    cosine = np.where(valid, tangents[:, 0] / safe, 1.0)
    sine = np.where(valid, tangents[:, 1] / safe, 0.0)
    if not valid.all():
        index = np.where(valid, np.arange(len(valid)), -1)
        index = np.maximum.accumulate(index)
        index[index < 0] = int(np.argmax(valid)) if valid.any() else 0
        cosine = cosine[index] if valid.any() else np.ones_like(cosine)
        sine = sine[index] if valid.any() else np.zeros_like(sine)
    return cosine, sine


def reference_heading_halves(cosine, sine):
    w = 1.0 + cosine
    norm = np.sqrt(w * w + sine * sine)
    half_turn = norm < 1e-12
    safe = np.where(half_turn, 1.0, norm)
    w = np.where(half_turn, 0.0, w / safe)
    z = np.where(half_turn, 1.0, sine / safe)
    if len(w) > 1:
        flips = np.concatenate(([0], np.cumsum(w[1:] * w[:-1] + z[1:] * z[:-1] < 0)))
        sign = 1.0 - 2.0 * (flips % 2)
        w, z = w * sign, z * sign
    return w, z


def curves_of_every_kind():
    points = np.cumsum(RNG.normal(size=(11, 3)), axis=0)
    nurbs = NurbsCurve(points, order=4)
    yield NurbsCurve(points, order=2)
    yield NurbsCurve(points, order=3)
    yield nurbs
    yield NurbsCurve(points, order=6)
    yield NurbsCurve(points, order=4, endpoint=False)
    yield NurbsCurve(points, order=4, cyclic=True)
    yield NurbsCurve(points, order=4, weights=RNG.uniform(0.5, 2.0, 11))
    yield nurbs_to_bezier(nurbs)
    yield PolyCurve(points)
    yield BezierCurve(points, points - 0.2, points + 0.3, cyclic=True)


CURVES = list(curves_of_every_kind())
U = np.concatenate((RNG.random(3000), [0.0, 1.0, 0.5, 1e-300, 1.0 - 1e-16]))


@pytest.mark.parametrize("curve", CURVES, ids=lambda c: type(c).__name__)
@pytest.mark.parametrize("derivatives", [0, 1, 2, 3])
def test_horner_without_unit_factors_is_the_plain_polynomial(curve, derivatives):
    """The pieces' values and derivatives are their polynomials' (to rounding), and the
    derivatives asked from ``lowest`` up alone are those of the whole evaluation, bit for
    bit."""
    fast = curves._evaluate_pieces(curve._pieces, U, derivatives)
    plain = reference_pieces(curve._pieces, U, derivatives)
    for mine, theirs in zip(fast, plain, strict=True):
        scale = max(float(np.abs(theirs).max()), 1.0)
        np.testing.assert_allclose(mine, theirs, rtol=0.0, atol=1e-12 * scale)
    for lowest in range(derivatives + 1):
        alone = curves._evaluate_pieces(curve._pieces, U, derivatives, lowest=lowest)
        assert len(alone) == derivatives + 1 - lowest
        for mine, theirs in zip(alone, fast[lowest:], strict=True):
            assert np.array_equal(mine, theirs)


@pytest.mark.parametrize("curve", CURVES, ids=lambda c: type(c).__name__)
def test_speed_is_the_norm_of_the_first_derivative(curve):
    assert np.array_equal(curves.speed(curve, U),
                          np.linalg.norm(curve.evaluate(U, derivatives=1)[1], axis=1))


@pytest.mark.parametrize("curve", CURVES, ids=lambda c: type(c).__name__)
def test_inverse_arc_length_is_the_plain_newton(curve):
    table = ArcLengthTable.for_curve(curve)
    s = np.concatenate((RNG.uniform(-1.0, table.length + 1.0, 5000), table.s,
                        [0.0, table.length]))
    for iterations in (0, 1, 2, 4):
        assert np.array_equal(table.u_of_s(s, iterations), reference_u_of_s(table, s,
                                                                             iterations))


def test_inverse_arc_length_of_a_table_with_standing_intervals():
    """Intervals of no length (a curve that stops): the slope's floor of 1/chord 0."""
    table = ArcLengthTable(np.linspace(0.0, 1.0, 6), np.array([0.0, 1.0, 1.0, 1.0, 2.5, 3.0]),
                           np.array([5.0, 0.0, 0.0, 0.0, 7.0, 2.0]))
    s = np.linspace(-0.5, 3.5, 801)
    assert np.array_equal(table.u_of_s(s), reference_u_of_s(table, s))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), count=st.integers(1, 200),
       standing=st.floats(0.0, 1.0), reverse=st.booleans())
@example(seed=0, count=1, standing=1.0, reverse=False)
@example(seed=1, count=50, standing=0.0, reverse=True)
def test_heading_shortcuts_are_the_plain_heading(seed, count, standing, reverse):
    rng = np.random.default_rng(seed)
    tangents = rng.normal(size=(count, 3))
    tangents[rng.random(count) < standing] = 0.0  # some (or all) frames stand
    if reverse:  # a heading turning through 180 degrees: half turns and sign flips
        angle = np.linspace(0.0, 3.0 * np.pi, count)
        tangents[:, 0], tangents[:, 1] = np.cos(angle), np.sin(angle)
        tangents[::7, 0], tangents[::7, 1] = -1.0, 0.0
    cosine, sine = heading_components(tangents)
    plain_cosine, plain_sine = reference_heading_components(tangents)
    assert np.array_equal(cosine, plain_cosine) and np.array_equal(sine, plain_sine)
    w, z = heading_halves(cosine, sine)
    plain_w, plain_z = reference_heading_halves(cosine, sine)
    assert np.array_equal(w, plain_w) and np.array_equal(z, plain_z)


def reference_compose_heading(tangent, point, binding, turning=None):
    """``core.solve._compose_heading`` as it was: stacked quaternion columns."""
    cosine, sine = reference_heading_components(tangent)
    residual = binding.residual_translation
    positions = point.copy()
    positions[:, 0] += cosine * residual[:, 0] - sine * residual[:, 1]
    positions[:, 1] += sine * residual[:, 0] + cosine * residual[:, 1]
    positions[:, 2] += residual[:, 2]
    w0, z0 = reference_heading_halves(cosine, sine)
    zero = np.zeros_like(w0)
    frames = np.stack((w0, zero, zero, z0), axis=1)
    if turning is not None and turning is not tangent:
        w0, z0 = reference_heading_halves(*reference_heading_components(turning))
    w, x, y, z = binding.residual_rotation.T
    rotations = np.stack(
        (w0 * w - z0 * z, w0 * x - z0 * y, w0 * y + z0 * x, w0 * z + z0 * w), axis=1)
    return positions, rotations, frames


def reference_curve_points(curve, table, distance):
    """``core.solve._path_points`` with a heading window of 0 without its shortcut for
    distances all on the curve (every point through ``_past_the_ends``)."""
    u = table.u_of_s(distance)
    point, direction = curve.evaluate(u, derivatives=1)
    return _past_the_ends(point, direction, distance, table.length), direction, u


def bound_walk(count=800):
    from core.rotations import yaw_quat
    from core.solve import bind
    from core.track import RootTrack

    t = np.linspace(0.0, 1.0, count)
    positions = np.stack((12.0 * t, 2.0 * np.sin(2 * np.pi * t), 0.9 + 0.02 * np.sin(60 * t)), 1)
    track = RootTrack(np.arange(count, dtype=float), positions,
                      yaw_quat(2.0 * np.pi * t + 0.3 * np.sin(40 * t)))
    points = np.stack((np.linspace(0, 12, 8), 2.0 * np.sin(np.linspace(0, 2 * np.pi, 8)),
                       np.zeros(8)), axis=1)
    curve = NurbsCurve(points)
    return bind(track, curve, "ARC_LENGTH", heading_window=0.0), curve


def test_heading_composition_is_the_stacked_formula():
    from core.solve import _compose_heading

    binding, curve = bound_walk()
    bent = NurbsCurve(curve.points + RNG.normal(scale=0.5, size=curve.points.shape))
    table = ArcLengthTable.for_curve(bent)
    point, tangent, _ = reference_curve_points(bent, table, binding.distance)
    turning = np.roll(tangent, 40, axis=0)  # a heading of its own (a turned binding's)
    for other in (None, tangent, turning):
        for mine, theirs in zip(_compose_heading(tangent, point.copy(), binding, other),
                                reference_compose_heading(tangent, point.copy(), binding,
                                                          other), strict=True):
            assert np.array_equal(mine, theirs)


@pytest.mark.parametrize("shift", [0.0, -3.0, 4.0, np.nan])
def test_curve_points_on_and_past_the_ends_are_the_plain_ones(shift):
    from core.solve import _path_points

    binding, curve = bound_walk()
    table = ArcLengthTable.for_curve(curve)
    distance = binding.distance.copy()
    distance[:5] += shift  # 0: every frame on the curve; else some before its start
    distance[-5:] -= shift  # ... and past its end
    for mine, theirs in zip(_path_points(curve, table, distance, 0.0),
                            reference_curve_points(curve, table, distance), strict=True):
        assert np.array_equal(mine, theirs, equal_nan=True)


def reference_table(curve, subdivisions=None, nodes=6):
    """``ArcLengthTable.for_curve`` as it was: the quadrature laid out for every curve,
    the speed the norm of the whole evaluation's derivative."""
    spans = curve.breakpoints()
    if subdivisions is None:
        subdivisions = max(8, -(-256 // max(len(spans) - 1, 1)))
    fractions = np.linspace(0.0, 1.0, subdivisions + 1)[:-1]
    starts = (spans[:-1, None] + np.diff(spans)[:, None] * fractions).ravel()
    u = np.append(starts, spans[-1])
    widths = np.diff(u)
    gauss_nodes, gauss_weights = np.polynomial.legendre.leggauss(nodes)
    samples = u[:-1, None] + widths[:, None] * (gauss_nodes + 1.0) / 2.0
    inside = (u[:-1] + 1e-9 * widths, u[1:] - 1e-9 * widths)
    queries = np.concatenate((samples.ravel(), *inside))
    speeds = np.linalg.norm(curve.evaluate(queries, derivatives=1)[1], axis=1)
    piece_speed = speeds[: samples.size].reshape(samples.shape)
    start_speed, end_speed = np.split(speeds[samples.size:], 2)
    pieces = piece_speed @ gauss_weights * widths / 2.0
    s = np.concatenate(([0.0], np.cumsum(pieces)))
    return ArcLengthTable(u=u, s=s, speed=np.append(start_speed, end_speed[-1]),
                          end_speed=end_speed)


def reference_inverse_coefficients(table):
    """The first ten rows of ``ArcLengthTable._inverse_coefficients`` as they were."""
    width = np.diff(table.u)
    chord = np.diff(table.s)
    m0 = table.speed[:-1] * width
    m1 = table._end_speed * width
    positive = chord > 0.0
    inverse_chord = np.where(positive, 1.0 / np.where(positive, chord, 1.0), 0.0)
    n0 = np.clip(np.where(m0 > 0.0, chord / np.where(m0 > 0.0, m0, 1.0), 0.0), 0.0, 3.0)
    n1 = np.clip(np.where(m1 > 0.0, chord / np.where(m1 > 0.0, m1, 1.0), 0.0), 0.0, 3.0)
    return np.stack((table.s[:-1], inverse_chord, m0, 3.0 * chord - 2.0 * m0 - m1,
                     m0 + m1 - 2.0 * chord, n0, 3.0 - 2.0 * n0 - n1, n0 + n1 - 2.0,
                     table.u[:-1], width))


@pytest.mark.parametrize("curve", CURVES, ids=lambda c: type(c).__name__)
@pytest.mark.parametrize("subdivisions", [None, 3])
def test_arc_length_table_is_the_plain_quadrature(curve, subdivisions):
    for _ in range(2):  # the second from the cached layout
        table = ArcLengthTable.for_curve(curve, subdivisions)
        plain = reference_table(curve, subdivisions)
        for name in ("u", "s", "speed", "end_speed"):
            assert np.array_equal(getattr(table, name), getattr(plain, name)), name
        assert table.u.flags.writeable  # the table's own copy, not the cached layout
        assert np.array_equal(table._inverse_coefficients[:10],
                              reference_inverse_coefficients(plain))


def test_inverse_coefficients_of_standing_intervals_are_the_masked_ones():
    table = ArcLengthTable(np.linspace(0.0, 1.0, 6), np.array([0.0, 1.0, 1.0, 1.0, 2.5, 3.0]),
                           np.array([5.0, 0.0, 0.0, 0.0, 7.0, 2.0]))
    assert np.array_equal(table._inverse_coefficients[:10],
                          reference_inverse_coefficients(table))


def test_curves_of_one_layout_share_the_quadrature_and_the_slope_rows_are_per_interval():
    from core.arc_length import _quadrature

    points = np.cumsum(RNG.normal(size=(9, 3)), axis=0)
    ArcLengthTable.for_curve(NurbsCurve(points))
    hits = _quadrature.cache_info().hits
    table = ArcLengthTable.for_curve(NurbsCurve(points + 1.0))  # an edit: same breakpoints
    assert _quadrature.cache_info().hits == hits + 1
    rows = table._inverse_coefficients
    assert rows.shape == (13, len(table.u) - 1)
    assert np.array_equal(rows[10], 1e-3 / np.maximum(rows[1], 1e-300))
    assert np.array_equal(rows[11], 2.0 * rows[3]) and np.array_equal(rows[12], 3.0 * rows[4])
