"""B-spline machinery: knot vectors, vectorized Cox-de Boor basis, knot insertion.

A B-spline of order ``k`` (degree ``k - 1``) with ``K`` control points uses ``K + k``
knots. Blender's NURBS with *Endpoint* on use the clamped uniform knot vector
``[0]*k, 1/(K-k+1), ..., [1]*k``; with Endpoint off, the uniform vector
``0, 1/(K+k-1), ..., 1`` whose valid domain is ``[t[k-1], t[K]]``.
"""

from __future__ import annotations

import numpy as np

MIN_ORDER = 2
MAX_ORDER = 6


def check_order(order: int, point_count: int) -> None:
    """Raise ``ValueError`` unless ``order`` is in range and there are enough points."""
    if not MIN_ORDER <= order <= MAX_ORDER:
        raise ValueError(f"curve order {order} is out of range: use {MIN_ORDER} to {MAX_ORDER}")
    if point_count < order:
        raise ValueError(
            f"{point_count} control points are fewer than the order {order}: "
            f"use at least {order} control points or a lower order"
        )


def clamped_uniform_knots(point_count: int, order: int) -> np.ndarray:
    """Clamped uniform knots (K + k,) on [0, 1] (Blender NURBS, Endpoint on)."""
    spans = point_count - order + 1
    interior = np.arange(1, spans) / spans
    return np.concatenate((np.zeros(order), interior, np.ones(order)))


def unclamped_uniform_knots(point_count: int, order: int) -> np.ndarray:
    """Uniform knots (K + k,) on [0, 1] (Blender NURBS, Endpoint off)."""
    return np.linspace(0.0, 1.0, point_count + order)


def blender_knots(point_count: int, order: int, endpoint: bool, bezier: bool,
                  cyclic: bool) -> np.ndarray:
    """The knot vector Blender gives a NURBS spline (its Endpoint, Bezier and Cyclic
    flags), scaled to end at 1: ``K + k`` knots, ``K + 2k - 1`` when cyclic (the spline
    of the points with the first ``k - 1`` repeated after the last).

    Whole numbers before the scaling: the first knot repeated ``k`` times with Endpoint
    (``k - 1`` more after a single first one when cyclic too), interior knots once (with
    Bezier knots ``k - 1`` times, the first twice without Endpoint); the last knots (``k``
    with Endpoint, ``2k - 1`` when cyclic) repeat the spacing of the first ones. The
    distinct knots are consecutive whole numbers, so the spans are uniform in the knot
    parameter, as Blender samples them.
    """
    repeat = order - 1 if bezier else 1
    head = (order - 1 if cyclic else order) if endpoint else (min(2, repeat) if bezier else 1)
    tail = 2 * order - 1 if cyclic else (order if endpoint else 0)
    count = point_count + order + (order - 1 if cyclic else 0)
    knots = np.zeros(count)
    current, remaining = 0.0, head
    first = 1 if endpoint and cyclic else 0
    if first:
        current = 1.0
    for index in range(first, count - tail):
        knots[index] = current
        remaining -= 1
        if remaining == 0:
            current += 1.0
            remaining = repeat
    for index in range(tail):  # in order: the last may repeat knots written just before
        knots[count - tail + index] = current + knots[index] - knots[0]
    return knots / knots[-1]


def knot_domain(knots: np.ndarray, order: int) -> tuple[float, float]:
    """Valid parameter range ``[t[k-1], t[K]]`` of a knot vector."""
    point_count = len(knots) - order
    return float(knots[order - 1]), float(knots[point_count])


def find_spans(knots: np.ndarray, order: int, u: np.ndarray) -> np.ndarray:
    """Index ``i`` with ``t[i] <= u < t[i+1]`` for each ``u``, clamped to the domain."""
    point_count = len(knots) - order
    spans = np.searchsorted(knots, u, side="right") - 1
    return np.clip(spans, order - 1, point_count - 1)


def basis_functions(
    knots: np.ndarray, order: int, u: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Non-zero basis values at ``u``: ``(spans (Q,), values (Q, k))``.

    ``values[q, r]`` multiplies control point ``spans[q] - k + 1 + r``. Cox-de Boor
    recursion (The NURBS Book, A2.2), vectorized over ``u``; loops only over ``k``.
    """
    u = np.asarray(u, dtype=float)
    spans = find_spans(knots, order, u)
    values = np.zeros(u.shape + (order,))
    values[..., 0] = 1.0
    left = np.zeros(u.shape + (order,))
    right = np.zeros(u.shape + (order,))
    for j in range(1, order):
        left[..., j] = u - knots[spans + 1 - j]
        right[..., j] = knots[spans + j] - u
        saved = np.zeros(u.shape)
        for r in range(j):
            denominator = right[..., r + 1] + left[..., j - r]
            safe = np.where(denominator == 0.0, 1.0, denominator)
            temp = np.where(denominator == 0.0, 0.0, values[..., r] / safe)
            values[..., r] = saved + right[..., r + 1] * temp
            saved = left[..., j - r] * temp
        values[..., j] = saved
    return spans, values


def basis_matrix(knots: np.ndarray, order: int, u: np.ndarray) -> np.ndarray:
    """Dense basis matrix (Q, K): ``curve(u) = basis_matrix @ control_points``."""
    point_count = len(knots) - order
    spans, values = basis_functions(knots, order, u)
    matrix = np.zeros((len(u), point_count))
    columns = spans[:, None] - order + 1 + np.arange(order)
    np.put_along_axis(matrix, columns, values, axis=1)
    return matrix


def evaluate(control: np.ndarray, knots: np.ndarray, order: int, u: np.ndarray) -> np.ndarray:
    """Points (Q, D) of the B-spline with control points (K, D) at parameters (Q,)."""
    spans, values = basis_functions(knots, order, u)
    indices = spans[:, None] - order + 1 + np.arange(order)
    return np.einsum("qr,qrd->qd", values, control[indices])


def insert_knot(
    control: np.ndarray, knots: np.ndarray, order: int, value: float
) -> tuple[np.ndarray, np.ndarray]:
    """Boehm knot insertion of ``value`` once: the curve is unchanged."""
    span = int(find_spans(knots, order, np.array([value]))[0])
    degree = order - 1
    new_control = np.empty((len(control) + 1, control.shape[1]))
    new_control[: span - degree + 1] = control[: span - degree + 1]
    new_control[span + 1 :] = control[span:]
    for i in range(span - degree + 1, span + 1):
        denominator = knots[i + degree] - knots[i]
        alpha = 0.0 if denominator == 0.0 else (value - knots[i]) / denominator
        new_control[i] = alpha * control[i] + (1.0 - alpha) * control[i - 1]
    new_knots = np.insert(knots, span + 1, value)
    return new_control, new_knots


def bezier_segments(control: np.ndarray, knots: np.ndarray, order: int) -> np.ndarray:
    """Exact Bezier segments (S, k, D) of a clamped B-spline, by knot insertion."""
    degree = order - 1
    interior = np.unique(knots[order:-order])
    for value in interior:
        multiplicity = int(np.sum(knots == value))
        for _ in range(degree - multiplicity):
            control, knots = insert_knot(control, knots, order, float(value))
    segment_count = (len(control) - 1) // degree
    starts = np.arange(segment_count) * degree
    return control[starts[:, None] + np.arange(order)]
