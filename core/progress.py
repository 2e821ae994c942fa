"""Progress: where along the path each frame sits.

* ``TIME``: the path parameter is normalized time (Gleicher 2001, section 3); the
  speed changes when the path length changes.
* ``ARC_LENGTH``: the arc length of the fitted path at the frame's time (section 4):
  the speed along the path is kept.
* ``PROJECTED``: the arc length of the root's closest point on the path, searched
  near the frame's time (local, never jumping across a wandering path) and kept
  monotone within a tolerance: a standing actor stays put instead of sliding.
"""

from __future__ import annotations

import numpy as np

from .arc_length import ArcLengthTable

TIME = "TIME"
ARC_LENGTH = "ARC_LENGTH"
PROJECTED = "PROJECTED"
PROGRESS_MODES = (TIME, ARC_LENGTH, PROJECTED)


def check_progress_mode(mode: str) -> None:
    if mode not in PROGRESS_MODES:
        raise ValueError(f"unknown progress mode {mode!r}: use TIME, ARC_LENGTH or PROJECTED")


def project_onto_curve(
    curve,
    positions: np.ndarray,
    u_guess: np.ndarray,
    window: float,
    candidates: int | None = None,
    iterations: int = 6,
) -> np.ndarray:
    """Parameters (N,) of the horizontally closest curve points within ``window`` of ``u_guess``.

    A coarse search over ``candidates`` parameters in the window picks the start, then
    Newton steps on ``g(u) = (C(u) - p) . C'(u)`` (xy only) refine it inside a trust
    region (the grid spacing, shrunk whenever a step does not bring the point closer), so
    a cusp or a path doubling back cannot throw the projection across the window.
    """
    positions = np.asarray(positions, dtype=float)
    if candidates is None:  # four per knot span (or Bezier segment) in the window
        spans = max(len(curve.breakpoints()) - 1, 1)
        candidates = int(np.ceil(8 * window * spans)) + 1
    low = np.clip(u_guess - window, 0.0, 1.0)
    high = np.clip(u_guess + window, 0.0, 1.0)
    grid = low[:, None] + (high - low)[:, None] * np.linspace(0.0, 1.0, candidates)
    points = curve.evaluate(grid.ravel(), derivatives=0)[0].reshape(grid.shape + (3,))
    distance = np.sum((points[..., :2] - positions[:, None, :2]) ** 2, axis=2)
    best = np.argmin(distance, axis=1)
    u = grid[np.arange(len(grid)), best]
    best_distance = distance[np.arange(len(grid)), best]
    trust = (high - low) / (candidates - 1)
    for _ in range(iterations):
        point, first, second = curve.evaluate(u, derivatives=2)
        offset = (point - positions)[:, :2]
        gradient = np.sum(offset * first[:, :2], axis=1)
        speed_squared = np.sum(first[:, :2] ** 2, axis=1)
        hessian = speed_squared + np.sum(offset * second[:, :2], axis=1)
        hessian = np.maximum(hessian, 0.1 * speed_squared)
        step = np.where(hessian > 0.0, gradient / np.where(hessian > 0.0, hessian, 1.0), 0.0)
        candidate = np.clip(u - np.clip(step, -trust, trust), low, high)
        moved = curve.evaluate(candidate, derivatives=0)[0]
        candidate_distance = np.sum((moved[:, :2] - positions[:, :2]) ** 2, axis=1)
        better = candidate_distance < best_distance
        u = np.where(better, candidate, u)
        best_distance = np.where(better, candidate_distance, best_distance)
        trust = np.where(better, trust, 0.25 * trust)
    return u


def monotone_within(distance: np.ndarray, tolerance: float) -> np.ndarray:
    """Distances never more than ``tolerance`` behind their running maximum."""
    return np.maximum(distance, np.maximum.accumulate(distance) - tolerance)


def progress_distances(
    mode: str,
    curve,
    table: ArcLengthTable,
    positions: np.ndarray,
    u_time: np.ndarray,
    backtrack_tolerance: float | None = None,
    window: float | None = None,
) -> np.ndarray:
    """Arc length s_f (N,) along ``curve`` for each frame, scene units.

    For ``TIME`` this is the arc length at the time parameter (reported only; TIME
    solves by parameter). ``window`` (in u) defaults to two knot spans or segments.
    """
    check_progress_mode(mode)
    if mode != PROJECTED:
        return table.s_of_u(u_time)
    if window is None:
        window = 2.0 / max(len(curve.breakpoints()) - 1, 1)
    u = project_onto_curve(curve, positions, u_time, window)
    if backtrack_tolerance is None:
        backtrack_tolerance = 0.01 * table.length
    return monotone_within(table.s_of_u(u), backtrack_tolerance)
