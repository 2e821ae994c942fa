"""Adaptive knots that Blender can hold: the frames' curve parameter spread by the path.

Blender's NURBS have uniform knots only (Endpoint: clamped uniform), so a fit cannot put
more knots where the path turns. Instead the fit puts more *frames' parameter* there: each
frame gets a parameter ``v_f`` (the ``u`` it is fitted at) that runs faster than its
normalized time ``t_f`` where the root's ground track is complex and slower where it is
plain. A B-spline with uniform knots in ``v`` is, as a function of time, one with its
knots at ``t = v^-1(i / S)``: dense where the path turns, and the curve is an ordinary
clamped uniform NURBS.

1. ``complexity_parameter``: ``v`` is the cumulative share of time (``BLEND``) and of the
   root's complexity: horizontal travel in legs plus ``TURN_WEIGHT`` legs per radian of
   heading change of the ground track (box-averaged over ``SMOOTH_SPANS`` of a span, so a
   step's sway is not a turn; where the root stands its sway's heading wanders, so the
   parameter spreads there too: knots where the path stops).
2. ``corrected_parameter`` (parameter correction, Hoschek 1988): each frame's ``v`` moves
   to its closest point on the fitted curve (the local descent of PROJECTED progress),
   and the curve is fitted again: the least squares then measures what the hug measure
   does, the distance to the path, not to where the frame's time sits on it.

Every ``v`` stays within ``SHIFT`` knot spans of ``t_f`` (``bounded``): the binding finds
a frame's path point by descent from its normalized time (``core.progress``, window of
two spans), and so does the hug measure (``core.fit_quality.fit_error``), so a fit whose
parameters strayed further would be judged, and bound, on another branch of the path.
TIME and ARC_LENGTH progress read the path at the frame's time: on such a fit the frame's
path point then leads or lags its fitted point by at most ``SHIFT`` of a span.
"""

from __future__ import annotations

import numpy as np

from .progress import project_onto_curve

BLEND = 0.5  # share of the parameter spread by time (the rest by the path's complexity)
TURN_WEIGHT = 1.0  # legs of travel one radian of turning counts as
SMOOTH_SPANS = 0.25  # the ground track is box-averaged over this share of a knot span
SHIFT = 0.5  # knot spans: the most a frame's parameter moves from its normalized time
CORRECTIONS = 3  # parameter corrections after the first adaptive fit
PROJECTION_STEPS = 4  # descent steps of each correction (it starts at the last closest point)
PROMISING = 3.0  # tried at a count whose uniform fit misses the bounds by at most this
# factor (on the benchmark's clips adaptive knots came at most about 3x closer)


def knot_spans(control_points: int, order: int) -> int:
    """Knot spans ``S = K - k + 1`` of a clamped uniform B-spline."""
    return control_points - order + 1


def bounded(v: np.ndarray, u: np.ndarray, spans: int) -> np.ndarray:
    """``v`` clipped to ``u +- SHIFT / spans``, the ends at 0 and 1 (the fit's ends)."""
    reach = SHIFT / spans
    v = np.clip(v, u - reach, u + reach)
    v = np.clip(v, 0.0, 1.0)
    v[0], v[-1] = 0.0, 1.0
    return v


def _box(points: np.ndarray, width: int) -> np.ndarray:
    """``points`` (N, D) averaged over ``width`` samples (ends held), by cumulative sums."""
    if width < 2:
        return points
    before, after = (width - 1) // 2, width // 2
    padded = np.concatenate((np.repeat(points[:1], before, axis=0), points,
                             np.repeat(points[-1:], after, axis=0)))
    total = np.concatenate((np.zeros((1, points.shape[1])), np.cumsum(padded, axis=0)))
    return (total[width:] - total[:-width]) / width


def complexity_parameter(u: np.ndarray, positions: np.ndarray, leg_length: float,
                         spans: int) -> np.ndarray:
    """Each frame's parameter (N,) spread by the ground track's travel and turning.

    With ``g`` the box-averaged ground track, per step ``c_f = |g_{f+1} - g_f| / leg +
    TURN_WEIGHT |angle(g_f - g_{f-1}, g_{f+1} - g_f)|`` and the step's share
    ``d_f = BLEND dt_f + (1 - BLEND) c_f / sum(c)``; ``v`` is the normalized cumulative
    sum of ``d``, ``bounded`` about ``u``. ``u``: normalized times (N,), sorted.
    """
    u = np.asarray(u, dtype=float)
    width = max(1, int(round(SMOOTH_SPANS * len(u) / spans)))
    ground = _box(np.asarray(positions, dtype=float)[:, :2], width)
    step = np.diff(ground, axis=0)
    travel = np.linalg.norm(step, axis=1)
    cross = step[:-1, 0] * step[1:, 1] - step[:-1, 1] * step[1:, 0]
    dot = np.einsum("ij,ij->i", step[:-1], step[1:])
    turn = np.concatenate(([0.0], np.abs(np.arctan2(cross, dot))))
    complexity = travel / leg_length + TURN_WEIGHT * turn
    share = np.diff(u)
    if complexity.sum() > 0.0:
        share = BLEND * share + (1.0 - BLEND) * complexity / complexity.sum()
    v = np.concatenate(([0.0], np.cumsum(share)))
    return bounded(v / v[-1], u, spans)


def corrected_parameter(curve, positions: np.ndarray, v: np.ndarray, u: np.ndarray,
                        spans: int) -> np.ndarray:
    """Each frame's parameter moved to its closest point on ``curve`` (horizontal local
    descent from ``v`` within two spans, ``core.progress.project_onto_curve``),
    ``bounded`` about its normalized time ``u``."""
    projected = project_onto_curve(curve, positions, v, 2.0 / spans, PROJECTION_STEPS)
    return bounded(projected, u, spans)
