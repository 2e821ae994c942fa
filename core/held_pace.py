"""PROJECTED progress through the reversals a motion holds: the fitted path's pace.

The root's closest point on the path stalls at a hairpin's apex: a root that side-steps
round it (beside the apex, not on it) keeps about the same closest point for a stretch
of frames while it still moves (the long dance: the distance 0.8 cm a frame, the root
1.6 cm). There the frame origin (the path's mean over a window, ``core.path_window``)
slows too, and the residual carries the root's motion. Once such a reversal is held
(``core.held_reversals``: the frame does not swing with the path), an edit that moves
the hairpin to another arc length puts those frames on a straight stretch, where the
origin moves at the projection's pace: that adds straight onto the residual's motion
(2.1 against the source's 1.6 cm a frame; held so without this, 46 cells of issue 12's
grid went over 1.3, all at frame 2134 of the long dance).

So through each held reversal, and over ``margin`` of arc length either side, the
progress blends into ``ARC_LENGTH``'s, the fitted curve's arc length at the frame's
time (it advances as the root travels along the fitted path, without the stall):

    s'_f = s_f + w_f (a_f - s_f),    w_f = 1 - prod_k (1 - e((s_f - lo_k) / m + 1)
                                                       e((hi_k - s_f) / m + 1))

with ``[lo_k, hi_k]`` the held regions' arc lengths (the chords either side of each
reversal), ``a_f`` the arc-length progress, ``e`` the smoothstep: 1 inside each region,
0 beyond ``m`` from it, continuous; where two regions' eases overlap their weights
combine as one minus the product of what each leaves (the larger of the two dips
between close hairpins). Scene units; a clip without held reversals
keeps its distances bit for bit, the bound curve's distances keep them exact on any
rigid move, and a stretch of track and curve by ``k`` stretches them by ``k`` (with the
margin).

Except where the root stands. ``a_f`` is the curve's arc length at the frame's time
parameter, smooth in time within each of the curve's knot spans: it does not stop
for a stand shorter than a span but runs on through it, and ahead of or behind the
root on either side (the long dance's Auto curve, 27 spans of 133 frames: 20.7 cm over
the 51 frames of its stand at frames 3046-3097, which lies in a held hairpin; the
projection 2.3 cm). ``core.progress.hold_standing``, which holds a run at its middle
frame's distance, then eased that advance into the approach: the progress ran at 1.4
cm a frame where the root moves 0.7, and an edit that moved those frames to where the
path runs the other way under the held heading (the curve scaled 0.6x: past its end,
on the straight continuation) stepped the root 2.1 cm a frame (1.32x its largest
source step). So over each standing run, and eased over one knot span of the time
parameter either side of it, the blend gives way to the projection, which stands with
the root (``standing_weights``): ``s'_f = s_f + (1 - h_f) w_f (a_f - s_f)``, ``h_f``
1 over the run, ``e(1 - |u_f - u_edge| / span)`` beside it, the largest over the runs.
The time parameters and the knots are kept by a rigid move and a stretch of the ground.
A hairpin within a span of a stand loses the blend with it, and the projection's stall
there is back: a side-stepper standing 0.6 s 0.3 m past the apex of its hairpin, its
path's start moved 0.5 m on, 1.61x -> 1.83x (standing 0.6 m before the apex, its
path scaled 0.4x, 2.46x -> 1.77x; ``tests/core/test_held_reversals.py``).
"""

from __future__ import annotations

import numpy as np

from .easing import smoothstep


def paced_through(distance: np.ndarray, arc: np.ndarray, regions: np.ndarray,
                  margin: float, standing: np.ndarray | None = None) -> np.ndarray:
    """Progress distances ``distance`` (N,) blended into the arc-length progress ``arc``
    (N,) through the arc-length ``regions`` (K, 2), eased over ``margin`` either side,
    and not where ``standing`` (N,) is 1 (``standing_weights``; None: nowhere) (the
    module's formulas). One pass per region."""
    distance = np.asarray(distance, dtype=float)
    regions = np.asarray(regions, dtype=float).reshape(-1, 2)
    if not len(regions) or not margin > 0.0:
        return distance
    apart = np.ones(len(distance))  # 1 - w: the product over the regions of 1 - w_k
    for start, stop in regions:
        apart *= 1.0 - (smoothstep((distance - start) / margin + 1.0)
                        * smoothstep((stop - distance) / margin + 1.0))
    weight = 1.0 - apart
    if standing is not None:
        weight *= 1.0 - np.asarray(standing, dtype=float)
    return distance + weight * (np.asarray(arc, dtype=float) - distance)


def standing_weights(u: np.ndarray, runs: list[tuple[int, int]],
                     breakpoints: np.ndarray) -> np.ndarray:
    """``h`` (N,) of the module's formula at the frames' time parameters ``u`` (N,,
    ascending) for the standing ``runs`` ((start, stop) frame ranges,
    ``core.progress.standing_runs``) on a curve whose knot spans end at ``breakpoints``
    (ascending, 0 .. 1): 1 over each run, eased (smoothstep) to 0 over the knot span
    holding the run's edge, the largest over the runs. One pass per run, over the frames
    within a span of it."""
    u = np.asarray(u, dtype=float)
    breakpoints = np.asarray(breakpoints, dtype=float)
    weights = np.zeros(len(u))
    last = len(breakpoints) - 2

    def span(at: float) -> float:
        index = min(max(int(np.searchsorted(breakpoints, at, side="right")) - 1, 0), last)
        return float(breakpoints[index + 1] - breakpoints[index])

    for start, stop in runs:
        first, final = u[start], u[stop - 1]
        before, after = span(first), span(final)
        lo = int(np.searchsorted(u, first - before, side="right"))
        hi = int(np.searchsorted(u, final + after, side="left"))
        near = u[lo:hi]
        eased = np.where(near < first, smoothstep(1.0 - (first - near) / before),
                         np.where(near > final, smoothstep(1.0 - (near - final) / after), 1.0))
        np.maximum(weights[lo:hi], eased, out=weights[lo:hi])
    return weights
