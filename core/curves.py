"""The curves the animator drags: rational B-splines (Blender NURBS), cubic Beziers and
polylines (Blender Poly splines, e.g. the Draw tool's).

All are parameterized on ``u`` in [0, 1], exactly as Blender samples them (uniform
in knot space for NURBS, uniform per segment for Bezier and Poly), so what Blender
draws is what the motion follows. ``evaluate(u, derivatives)`` returns the point and
its first ``derivatives`` derivatives with respect to ``u``, each (Q, 3).

``cyclic`` (Blender's *Cyclic U*): the curve is closed. A cyclic Bezier or Poly has one
more segment, from the last point back to the first; a cyclic NURBS is the B-spline of
its K points with the first ``k - 1`` repeated after the last, on Blender's knots
(periodic uniform ones unless Endpoint or Bezier knots are on). ``u`` = 0 and 1 are then
the same point.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from . import bspline


def _power_basis_inverse(order: int) -> np.ndarray:
    """Inverse Vandermonde (k, k) mapping values at Chebyshev nodes of [0, 1] to t^m terms."""
    nodes = 0.5 - 0.5 * np.cos(np.pi * (np.arange(order) + 0.5) / order)
    return np.linalg.inv(np.vander(nodes, order, increasing=True)), nodes


def _knots(count: int, order: int, endpoint: bool, bezier: bool = False,
           cyclic: bool = False) -> np.ndarray:
    """Knots of a NURBS of ``count`` points with Blender's flags: clamped or unclamped
    uniform (a cyclic curve: unclamped on its points and the first ``k - 1`` again), and
    Blender's own knots (``bspline.blender_knots``) with Bezier knots or Endpoint on a
    cyclic curve."""
    if bezier or (cyclic and endpoint):
        return bspline.blender_knots(count, order, endpoint, bezier, cyclic)
    if cyclic:
        return bspline.unclamped_uniform_knots(count + order - 1, order)
    make = bspline.clamped_uniform_knots if endpoint else bspline.unclamped_uniform_knots
    return make(count, order)


@lru_cache(maxsize=64)
def _breakpoints(count: int, order: int, endpoint: bool, bezier: bool = False,
                 cyclic: bool = False) -> np.ndarray:
    knots = _knots(count, order, endpoint, bezier, cyclic)
    start, end = bspline.knot_domain(knots, order)
    inside = knots[(knots >= start) & (knots <= end)]
    return (np.unique(inside) - start) / (end - start)


@lru_cache(maxsize=64)
def _piece_matrix(count: int, order: int, endpoint: bool, bezier: bool = False,
                  cyclic: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Per knot span s (uniform spans of [0, 1], t in [0, 1] within a span): the (k, k)
    matrix from the span's k control points to its power-basis coefficients, as
    (S, k, k) ``[s, m, r]`` (coefficient m, point ``first[s] + r``), and ``first`` (S,).

    From the basis at Chebyshev nodes of each span; a span sees only its k points, so
    memory and time are O(S k^2), linear in the point count.
    """
    knots = _knots(count, order, endpoint, bezier, cyclic)
    spans = len(_breakpoints(count, order, endpoint, bezier, cyclic)) - 1
    inverse, nodes = _power_basis_inverse(order)
    start, end = bspline.knot_domain(knots, order)
    u = ((np.arange(spans)[:, None] + nodes) / spans).ravel()
    knot_spans, values = bspline.basis_functions(knots, order, start + u * (end - start))
    first = knot_spans.reshape(spans, order)[:, 0] - order + 1
    local = inverse @ values.reshape(spans, order, order)  # (S, k nodes, k points) -> (S, m, r)
    local.flags.writeable = False
    first.flags.writeable = False
    return local, first


def _evaluate_pieces(
    coefficients: np.ndarray, u: np.ndarray, derivatives: int, lowest: int = 0
) -> list[np.ndarray]:
    """Values and u-derivatives of a piecewise polynomial on uniform pieces of [0, 1].

    ``coefficients`` (k, D, S): piece j is ``sum_m c[m, :, j] t^m`` with ``t = u S - j``.
    Horner's rule on all parameters at once; each derivative brings a factor S.
    ``lowest``: the derivatives from this one up only (each level is computed on its own).
    """
    order, _, count = coefficients.shape
    scaled = np.asarray(u, dtype=float) * count
    index = np.clip(scaled.astype(np.intp), 0, count - 1)
    t = scaled - index
    local = np.take(coefficients, index, axis=2)
    results = []
    powers = np.arange(order, dtype=float)
    factor = np.ones(order)
    for level in range(derivatives + 1):
        if level < lowest:
            factor = factor * np.maximum(powers - level, 0.0)
            continue
        if level >= order:
            results.append(np.zeros((len(t), coefficients.shape[1])))
            continue
        # a factor of 1 is left out (x * 1.0 is x): the point's Horner has none
        top = factor[order - 1]
        value = local[order - 1].copy() if top == 1.0 else top * local[order - 1]
        for m in range(order - 2, level - 1, -1):
            value *= t
            value += local[m] if factor[m] == 1.0 else factor[m] * local[m]
        results.append(value.T if level == 0 else value.T * float(count) ** level)
        factor = factor * np.maximum(powers - level, 0.0)
    return results


def _as_points(points: np.ndarray, name: str, minimum: int) -> np.ndarray:
    array = np.array(points, dtype=float)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{name} must be an (N, 3) array, got shape {array.shape}")
    if len(array) < minimum:
        raise ValueError(f"{name} needs at least {minimum} points, got {len(array)}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} contains NaN or infinite coordinates")
    return array


def _check_blender_flags(count: int, order: int, endpoint: bool, bezier: bool,
                         cyclic: bool) -> None:
    """Refuse the point counts for which Blender draws no curve with these flags (it
    shows the control polygon instead): measured against its own sampling."""
    if bezier and order > 2 and cyclic and count % (order - 1):
        raise ValueError(f"a cyclic NURBS with Bezier knots and order {order} needs a "
                         f"multiple of {order - 1} points, got {count}")
    if bezier and order > 2 and not (cyclic or endpoint) and count <= order:
        raise ValueError(f"a NURBS with Bezier knots and order {order} needs more than "
                         f"{order} points without Endpoint, got {count}")


@dataclass(frozen=True)
class NurbsCurve:
    """Uniform rational B-spline: ``points`` (K, 3), ``weights`` (K,), ``order`` k.

    ``endpoint=True`` is Blender's *Endpoint* (clamped knots: the curve starts and
    ends on the first and last points); ``bezier=True`` its *Bezier* knots (interior
    knots repeated ``k - 1`` times: the curve runs through every ``k - 1``-th point);
    ``cyclic`` its *Cyclic*. The knots are Blender's (``bspline.blender_knots``).
    """

    points: np.ndarray
    order: int = 4
    weights: np.ndarray | None = None
    endpoint: bool = True
    cyclic: bool = False
    bezier: bool = False
    knots: np.ndarray = field(init=False, repr=False)
    _pieces: np.ndarray = field(init=False, repr=False, compare=False)
    _rational: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        points = _as_points(self.points, "NURBS control points", 2)
        bspline.check_order(self.order, len(points))
        weights = np.ones(len(points)) if self.weights is None else np.array(self.weights, float)
        if weights.shape != (len(points),) or not np.all(np.isfinite(weights)):
            raise ValueError("NURBS weights must be one finite number per control point")
        if np.any(weights <= 0.0):
            raise ValueError("NURBS weights must be positive")
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "weights", weights)
        object.__setattr__(self, "cyclic", bool(self.cyclic))
        object.__setattr__(self, "bezier", bool(self.bezier))
        _check_blender_flags(len(points), self.order, self.endpoint, self.bezier, self.cyclic)
        object.__setattr__(self, "_rational", bool(np.any(weights != weights[0])))
        object.__setattr__(self, "knots", _knots(*self._layout()))
        object.__setattr__(self, "_pieces", self._power_coefficients())

    def _layout(self) -> tuple[int, int, bool, bool, bool]:
        """The key of the knots and the per-span matrices: points, order and flags."""
        return len(self.points), self.order, self.endpoint, self.bezier, self.cyclic

    def _wrapped(self, values: np.ndarray) -> np.ndarray:
        """Per-point ``values`` of the evaluated B-spline (the first ``k - 1`` again at the
        end when cyclic)."""
        return np.concatenate((values, values[: self.order - 1])) if self.cyclic else values

    def _power_coefficients(self) -> np.ndarray:
        """Polynomial coefficients per knot span (k, D, S) of (x w, y w, z w, w).

        Linear in the control points through per-span matrices that depend only on the
        point count, order and Endpoint (cached): a drag costs one small product per span.
        Non-rational curves keep only (x, y, z): no division when evaluating.
        """
        local, first = _piece_matrix(*self._layout())
        points, weights = self._wrapped(self.points), self._wrapped(self.weights)
        control = points
        if self.is_rational:
            control = np.hstack((points * weights[:, None], weights[:, None]))
        gathered = control[first[:, None] + np.arange(self.order)]  # (S, k, D)
        return np.ascontiguousarray(np.einsum("smr,srd->mds", local, gathered))

    @property
    def is_rational(self) -> bool:
        """Whether the weights differ (found once: the curve is never written)."""
        return self._rational

    def _knot_parameter(self, u: np.ndarray) -> tuple[np.ndarray, float]:
        start, end = bspline.knot_domain(self.knots, self.order)
        return start + np.asarray(u, dtype=float) * (end - start), end - start

    def breakpoints(self) -> np.ndarray:
        """Parameters u of the knots inside the domain (span ends), sorted."""
        return _breakpoints(*self._layout()).copy()

    def evaluate(self, u: np.ndarray, derivatives: int = 1) -> list[np.ndarray]:
        """Point and derivatives d^i C / du^i (up to 2) at ``u`` (Q,), each (Q, 3)."""
        values = _evaluate_pieces(self._pieces, u, derivatives)
        return _rational_derivatives(values) if self.is_rational else values

    def evaluate_reference(self, u: np.ndarray) -> np.ndarray:
        """Points by Cox-de Boor directly (slow, independent check of ``evaluate``)."""
        t, _ = self._knot_parameter(u)
        points, weights = self._wrapped(self.points), self._wrapped(self.weights)
        homogeneous = np.hstack((points * weights[:, None], weights[:, None]))
        values = bspline.evaluate(homogeneous, self.knots, self.order, t)
        return values[:, :3] / values[:, 3:]


def _rational_derivatives(values: list[np.ndarray]) -> list[np.ndarray]:
    """Derivatives of ``A / w`` from those of homogeneous ``(A, w)`` (up to second)."""
    numerator = [v[:, :3] for v in values]
    weight = [v[:, 3:] for v in values]
    point = numerator[0] / weight[0]
    result = [point]
    if len(values) > 1:
        first = (numerator[1] - weight[1] * point) / weight[0]
        result.append(first)
    if len(values) > 2:
        second = (numerator[2] - 2.0 * weight[1] * first - weight[2] * point) / weight[0]
        result.append(second)
    return result


@dataclass(frozen=True)
class BezierCurve:
    """Blender cubic Bezier: per point ``co``, ``left`` and ``right`` handles (P, 3).

    Segment i runs from ``co[i]`` through handles ``right[i]``, ``left[i+1]`` to
    ``co[i+1]``; each segment covers an equal share of u in [0, 1]. ``cyclic``: one more
    segment, from ``co[-1]`` through ``right[-1]``, ``left[0]`` to ``co[0]``.
    """

    co: np.ndarray
    left: np.ndarray
    right: np.ndarray
    cyclic: bool = False
    _pieces: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        co = _as_points(self.co, "Bezier points", 2)
        left = _as_points(self.left, "Bezier left handles", 2)
        right = _as_points(self.right, "Bezier right handles", 2)
        if not (co.shape == left.shape == right.shape):
            raise ValueError("Bezier points and handles must have the same count")
        object.__setattr__(self, "co", co)
        object.__setattr__(self, "left", left)
        object.__setattr__(self, "right", right)
        object.__setattr__(self, "cyclic", bool(self.cyclic))
        p0, p1, p2, p3 = np.moveaxis(self.segments(), 1, 0)
        pieces = np.stack((p0, 3 * (p1 - p0), 3 * (p0 - 2 * p1 + p2), p3 - p0 + 3 * (p1 - p2)))
        pieces = np.ascontiguousarray(pieces.transpose(0, 2, 1))
        object.__setattr__(self, "_pieces", pieces)

    @property
    def segment_count(self) -> int:
        return len(self.co) - 1 + int(self.cyclic)

    def segments(self) -> np.ndarray:
        """Bernstein control points (S, 4, 3) of each segment."""
        if self.cyclic:
            ahead = np.roll(np.arange(len(self.co)), -1)
            return np.stack((self.co, self.right, self.left[ahead], self.co[ahead]), axis=1)
        return np.stack((self.co[:-1], self.right[:-1], self.left[1:], self.co[1:]), axis=1)

    def breakpoints(self) -> np.ndarray:
        return np.linspace(0.0, 1.0, self.segment_count + 1)

    def evaluate(self, u: np.ndarray, derivatives: int = 1) -> list[np.ndarray]:
        """Point and derivatives with respect to u (up to 2) at ``u`` (Q,), each (Q, 3)."""
        return _evaluate_pieces(self._pieces, u, derivatives)


@dataclass(frozen=True)
class PolyCurve:
    """Blender Poly spline: straight segments through ``points`` (P, 3), each covering
    an equal share of u in [0, 1] (the point count of the Draw tool's strokes, not their
    lengths, sets u: arc length is what the motion follows). ``cyclic``: one more
    segment, from the last point back to the first. The second derivative is zero.
    """

    points: np.ndarray
    cyclic: bool = False
    _pieces: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        points = _as_points(self.points, "Poly points", 2)
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "cyclic", bool(self.cyclic))
        ends = np.vstack((points, points[:1])) if self.cyclic else points
        pieces = np.stack((ends[:-1], np.diff(ends, axis=0)))  # (2, S, 3): start, step
        object.__setattr__(self, "_pieces", np.ascontiguousarray(pieces.transpose(0, 2, 1)))

    @property
    def segment_count(self) -> int:
        return len(self.points) - 1 + int(self.cyclic)

    def breakpoints(self) -> np.ndarray:
        return np.linspace(0.0, 1.0, self.segment_count + 1)

    def evaluate(self, u: np.ndarray, derivatives: int = 1) -> list[np.ndarray]:
        """Point and derivatives with respect to u at ``u`` (Q,), each (Q, 3)."""
        return _evaluate_pieces(self._pieces, u, derivatives)


Curve = NurbsCurve | BezierCurve | PolyCurve


def is_closed(curve) -> bool:
    """Whether ``curve`` is cyclic (closed): its arc length wraps round."""
    return bool(getattr(curve, "cyclic", False))


def evaluate_ground(curve: Curve, u: np.ndarray, derivatives: int = 1) -> list[np.ndarray]:
    """The x and y (Q, 2) of ``curve.evaluate(u, derivatives)``, the same numbers: a
    polynomial curve (a non-rational NURBS, a Bezier, a Poly) evaluates its x and y pieces
    alone (Horner's rule is per coordinate: a third less work); a rational one whole."""
    if not _is_polynomial(curve):
        return [value[:, :2] for value in curve.evaluate(u, derivatives)]
    return _evaluate_pieces(np.ascontiguousarray(curve._pieces[:, :2]), u, derivatives)


def speed(curve: Curve, u: np.ndarray) -> np.ndarray:
    """``|dC/du|`` (Q,) at ``u``, the numbers of ``np.linalg.norm(curve.evaluate(u)[1],
    axis=1)``: a polynomial curve evaluates its first derivative alone, and the norm sums
    the squared coordinates in the same order, column by column."""
    if _is_polynomial(curve):
        first = _evaluate_pieces(curve._pieces, u, 1, lowest=1)[0].T
    else:
        first = curve.evaluate(u, derivatives=1)[1].T
    return np.sqrt(first[0] * first[0] + first[1] * first[1] + first[2] * first[2])


def _is_polynomial(curve) -> bool:
    """A curve of ours evaluated from its power pieces alone (no weights to divide by)."""
    return type(curve) in (BezierCurve, PolyCurve) or (
        type(curve) is NurbsCurve and not curve.is_rational)


def nurbs_to_bezier(curve: NurbsCurve) -> BezierCurve:
    """Exact cubic Bezier of a clamped, non-rational, order-4 NURBS."""
    if (curve.order != 4 or not curve.endpoint or curve.is_rational or curve.cyclic
            or curve.bezier):
        raise ValueError(
            "only a non-rational cubic NURBS (order 4) with Endpoint on converts exactly to "
            "Bezier: set the order to 4"
        )
    segments = bspline.bezier_segments(curve.points, curve.knots, curve.order)
    co = np.vstack((segments[:, 0], segments[-1:, 3]))
    right = np.vstack((segments[:, 1], 2 * segments[-1:, 3] - segments[-1:, 2]))
    left = np.vstack((2 * segments[:1, 0] - segments[:1, 1], segments[:, 2]))
    return BezierCurve(co=co, left=left, right=right)


def sample(curve: Curve, count: int) -> np.ndarray:
    """Points (count, 3) at uniform u, e.g. for drawing or tests."""
    return curve.evaluate(np.linspace(0.0, 1.0, count), derivatives=0)[0]
