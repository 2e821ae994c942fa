"""Adaptive knots that Blender can hold: the frames' curve parameter, corrected.

Blender's NURBS have uniform knots only (Endpoint: clamped uniform), so a fit cannot put
more knots where the path turns. Instead the fit moves the *frames' parameter*: each frame
gets a parameter ``v_f`` (the ``u`` it is fitted at) in place of its normalized time
``t_f``. A B-spline with uniform knots in ``v`` is, as a function of time, one with its
knots at ``t = v^-1(i / S)``: where the frames' parameter runs fast, knots are dense in
time, and the curve is an ordinary clamped uniform NURBS.

1. Parameter correction (Hoschek 1988, ``corrected_parameter``): the fit at the frames'
   times; then each frame's ``v`` moves to its closest point on that curve (the local
   descent of PROJECTED progress) and the curve is fitted again, ``CORRECTIONS`` times.
   The least squares then measures what the hug measure does, the distance to the path,
   not to where the frame's time sits on it: the parameter runs fast where the root
   sweeps round a hairpin in a few frames and slow where it lingers.
   Every ``v`` stays within ``SHIFT`` knot spans of ``t_f`` (``bounded``): the hug
   measure (``core.fit_quality.fit_error``) finds a frame's closest point by descent from
   its normalized time (window of two spans), so a fit whose parameters strayed further
   would be judged on another branch of the path.
2. ``smoothed_parameter``: after each correction the parameter is box-averaged over
   ``CORRECTED_SPANS`` of a span and made non-decreasing: a closest point jumps from one
   side of a sharp turn to the other, and a parameter that jumps carries the jump into
   the frame's path point on any edit of the curve.
3. ``parameter_frames``: the parameter is kept as the frames (``SAMPLES_PER_SPAN`` a knot
   span) at which it reaches evenly spaced values, and read back at any frame by linear
   interpolation (``frame_parameter``): the last fit is made at that parameter, and the
   binding reads the path at it (``core.solve.bind``: TIME, ARC_LENGTH and the
   projection's start read the frame's own point of the fit, not its normalized time).
   A few dozen numbers a binding can store, the same for any subset of the frames.
"""

from __future__ import annotations

import numpy as np

from .progress import project_onto_curve

SHIFT = 0.5  # knot spans: the most a frame's parameter moves from its normalized time
CORRECTIONS = 5  # parameter corrections after the fit at the frames' times
PROJECTION_STEPS = 4  # descent steps of each correction (it starts at the last closest point)
CORRECTED_SPANS = 0.25  # knot spans: the box a corrected parameter is averaged over
SAMPLES_PER_SPAN = 4  # the parameter's frames kept per knot span (``parameter_frames``)
TIME_SHARE = 0.02  # of the kept parameter that is the frame's time: it rises strictly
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


def corrected_parameter(curve, positions: np.ndarray, v: np.ndarray, u: np.ndarray,
                        spans: int) -> np.ndarray:
    """Each frame's parameter moved to its closest point on ``curve`` (horizontal local
    descent from ``v`` within two spans, ``core.progress.project_onto_curve``),
    ``bounded`` about its normalized time ``u``."""
    projected = project_onto_curve(curve, positions, v, 2.0 / spans, PROJECTION_STEPS)
    return bounded(projected, u, spans)


def smoothed_parameter(v: np.ndarray, spans: int) -> np.ndarray:
    """``v`` (N,) box-averaged over ``CORRECTED_SPANS`` of a knot span, made
    non-decreasing (running maximum) and rescaled to run from 0 to 1."""
    width = max(1, int(round(CORRECTED_SPANS * len(v) / spans)))
    averaged = np.maximum.accumulate(_box(np.asarray(v, dtype=float)[:, None], width)[:, 0])
    extent = averaged[-1] - averaged[0]
    return (averaged - averaged[0]) / extent if extent > 0.0 else np.linspace(0.0, 1.0, len(v))


def parameter_frames(v: np.ndarray, u: np.ndarray, frames: np.ndarray, spans: int) -> np.ndarray:
    """The frames (M,) at which the parameter ``v`` (N,, non-decreasing from 0 to 1) of
    the frames ``frames`` (N,, normalized times ``u``) reaches ``j / (M - 1)``,
    ``M = SAMPLES_PER_SPAN spans + 1``: ``v`` blended with ``TIME_SHARE`` of ``u`` so that
    it rises strictly, then inverted by linear interpolation. ``frame_parameter`` reads it
    back."""
    rising = ((1.0 - TIME_SHARE) * np.asarray(v, dtype=float)
              + TIME_SHARE * np.asarray(u, dtype=float))
    levels = np.linspace(0.0, 1.0, SAMPLES_PER_SPAN * spans + 1)
    return np.interp(levels, rising, np.asarray(frames, dtype=float))


def frame_parameter(frames: np.ndarray, kept: np.ndarray) -> np.ndarray:
    """The curve parameter (N,) of ``frames`` under the parameter frames ``kept`` (M,,
    ``parameter_frames``): ``j / (M - 1)`` at ``kept[j]``, linear between, 0 before the
    first and 1 after the last."""
    kept = np.asarray(kept, dtype=float)
    return np.interp(np.asarray(frames, dtype=float), kept, np.linspace(0.0, 1.0, len(kept)))
