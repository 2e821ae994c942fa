"""Which of a path's reversals the motion turns through, and which it holds.

Where the path doubles back (``core.path_window``) its chord swings half a turn. A
walker's U-turn turns with it; a dancer who steps back and forth facing one way does
not, and a frame that swings there rests on the reversal's sense (left or right), which
an edit can flip. So the bound clip decides, per reversal: the root's heading (its twist
about +Z, ``2 atan2(q_z, q_w)``) averaged round the circle over the frames on either
flank of the reversal (from the chord half a window before it to the chord before it,
and from the chord after it to the chord half a window after it); where the two
differ by less than ``HOLD_TURN`` the motion does not turn with the path there, and the
reversal is held. Units: radians, scene units of arc length.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

HOLD_TURN = 0.5 * np.pi  # the root turns less than this across a reversal: held


def root_headings(rotations: np.ndarray) -> np.ndarray:
    """The root's heading (N,) in radians: the twist of quaternions ``rotations`` (N, 4,
    w x y z) about +Z."""
    return 2.0 * np.arctan2(rotations[:, 3], rotations[:, 0])


def _mean_heading(headings: np.ndarray, first: int, last: int) -> float:
    """The circular mean (radians) of ``headings`` over the frames ``first .. last``."""
    chosen = headings[first:last + 1]
    return float(np.arctan2(np.sin(chosen).sum(), np.cos(chosen).sum()))


def holds_of(rotations: np.ndarray, arc: np.ndarray) -> Callable[[np.ndarray, np.ndarray],
                                                                     np.ndarray]:
    """The reversals a motion holds (``core.path_window.WindowedPath.of``'s ``holds``):
    of root ``rotations`` (N, 4) at path arc lengths ``arc`` (N,), a function of the
    reversals' flank arc lengths (K, 4) and swings (K,) that is True where the root's
    mean heading after the reversal differs from the one before by less than
    ``HOLD_TURN``. Arc lengths are taken as the frames first reach them (a running
    maximum), a flank with no frame in it takes the frame nearest after it."""
    headings = root_headings(np.asarray(rotations, dtype=float))
    reached = np.maximum.accumulate(np.asarray(arc, dtype=float))
    last = len(reached) - 1

    def holds(flanks: np.ndarray, swing: np.ndarray) -> np.ndarray:
        frames = np.clip(np.searchsorted(reached, flanks), 0, last)
        turn = np.array([_mean_heading(headings, after, end)
                         - _mean_heading(headings, start, before)
                         for start, before, after, end in frames.reshape(-1, 4)])
        turn = np.mod(turn + np.pi, 2.0 * np.pi) - np.pi
        return np.abs(turn) < HOLD_TURN

    return holds
