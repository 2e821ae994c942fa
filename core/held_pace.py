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
"""

from __future__ import annotations

import numpy as np

from .easing import smoothstep


def paced_through(distance: np.ndarray, arc: np.ndarray, regions: np.ndarray,
                  margin: float) -> np.ndarray:
    """Progress distances ``distance`` (N,) blended into the arc-length progress ``arc``
    (N,) through the arc-length ``regions`` (K, 2), eased over ``margin`` either side
    (the module's formula). One pass per region."""
    distance = np.asarray(distance, dtype=float)
    regions = np.asarray(regions, dtype=float).reshape(-1, 2)
    if not len(regions) or not margin > 0.0:
        return distance
    apart = np.ones(len(distance))  # 1 - w: the product over the regions of 1 - w_k
    for start, stop in regions:
        apart *= 1.0 - (smoothstep((distance - start) / margin + 1.0)
                        * smoothstep((stop - distance) / margin + 1.0))
    return distance + (1.0 - apart) * (np.asarray(arc, dtype=float) - distance)
