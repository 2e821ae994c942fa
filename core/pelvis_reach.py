"""Pelvis offset: the hips move toward a planted foot that the leg cannot reach.

``core.foot_lock`` moves the motion joint (the root) toward lock targets beyond a leg's
reach, capped at ``max_root_offset`` legs (``_root_offsets``, Kovar et al. 2002). Where
that is not enough (Time progress on a longer path: the body runs past a planted foot
faster than the legs step) the foot would fall short of its anchor and slide. Here, on
top of that capped offset ``s``, an extra offset ``p`` (N, 3) brings each target within
reach, as production foot-lock rigs do with a pelvis offset (the hips lowered and
shifted toward the planted foot):

* need: on the frames where a target ``o`` (target minus the unlocked hip, per leg)
  still lies beyond the leg's reach ``r`` (``|o - w s| > r``, ``w`` the lock
  weight), alternating projections onto each leg's reach ball give the least move
  ``e`` of the root that reaches (the shortest way toward the target: mostly
  horizontal, some down);
* ease: per axis, the positive and negative parts of ``e`` each dilated by a smooth
  bump ``k(d) = smoothstep(1 - |d| / (R + 1))`` over ``R = radius`` frames each side
  (``ease``: ``max_d e(t + d) k(d)``). The result equals ``e`` at its peaks, is at
  least ``e`` wherever ``e`` is needed on one side only, is zero further than ``R``
  frames from any need, and changes at most ``1.5 max |e| / (R + 1)`` a frame (no
  joint jumps);
* the whole offset ``s + p`` is capped at ``cap``; what is left (where the eases of
  two needs overlap, or beyond the cap) is absorbed by the IK's soft reach limit
  (``max_miss``).

Zero where every target is reachable with ``s`` alone: the lock is then unchanged.
Pure numpy, vectorized over frames (loops over legs and axes only).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .easing import smoothstep

PROJECTIONS = 4  # alternating projections over the legs
EASE_BLENDS = 2  # the ease radius, in the lock's blend lengths
MAX_PELVIS_OFFSET = 0.5  # leg lengths: the whole root offset never exceeds this


def ease_radius(blend_frames: int) -> int:
    """Frames the pelvis offset eases in and out over (each side of a need); also how
    far a need moves the offset (``core.foot_lock.lock_window`` spans it)."""
    return EASE_BLENDS * max(int(blend_frames), 1)


def ease(extra: np.ndarray, radius: int) -> np.ndarray:
    """``extra`` (N, 3) eased in and out: per axis and sign, the largest of the
    neighbours within ``radius`` frames times ``smoothstep(1 - |d| / (radius + 1))``."""
    if radius <= 0:
        return extra
    bump = smoothstep(1.0 - np.abs(np.arange(-radius, radius + 1)) / (radius + 1.0))
    eased = np.zeros_like(extra)
    for axis in range(extra.shape[1]):
        for sign in (1.0, -1.0):
            part = np.maximum(sign * extra[:, axis], 0.0)
            if not np.any(part > 0.0):
                continue
            windows = np.lib.stride_tricks.sliding_window_view(np.pad(part, radius), len(bump))
            eased[:, axis] += sign * (windows * bump).max(axis=1)
    return eased


@dataclass(frozen=True)
class TargetRows:
    """Every leg's lock targets on every frame (L, N, ...) of a lock, zero offset and
    weight and infinite reach where a leg has no target (``target_rows``): ``offset``
    (L, N, 3) target minus the unlocked hip, ``weight`` (L, N) the lock weight, ``reach``
    (L, N) how far the leg reaches; ``active`` (L, N) where the weight counts (``w >
    1e-3``) and ``limit`` (L, N) the squared reach a target may lie within, ``(r (1 +
    1e-9))^2``."""

    offset: np.ndarray
    weight: np.ndarray
    reach: np.ndarray
    active: np.ndarray
    limit: np.ndarray


def target_rows(legs: np.ndarray, frames: np.ndarray, offset: np.ndarray, weight: np.ndarray,
                reach: np.ndarray, leg_count: int, count: int, low: int = 0,
                high: int | None = None) -> TargetRows:
    """The ``TargetRows`` of ``leg_count`` legs' targets on ``count`` frames from rows
    (M,) of a leg ``legs`` on a frame ``frames``, ``offset`` (M, 3), ``weight`` (M,) and
    ``reach`` (M,) (``foot_lock._LegsState``'s); the rows on frames ``low..high`` alone
    (every frame by default): no target elsewhere."""
    high = count - 1 if high is None else high
    if len(frames) and (frames.min() < low or frames.max() > high):
        keep = np.flatnonzero((frames >= low) & (frames <= high))
        legs, frames = legs[keep], frames[keep]
        offset, weight, reach = offset[keep], weight[keep], reach[keep]
    dense_offset = np.zeros((leg_count, count, 3))
    dense_weight = np.zeros((leg_count, count))
    dense_reach = np.full((leg_count, count), np.inf)
    dense_offset[legs, frames] = offset
    dense_weight[legs, frames] = weight
    dense_reach[legs, frames] = reach
    return TargetRows(dense_offset, dense_weight, dense_reach, dense_weight > 1e-3,
                      (dense_reach * (1.0 + 1e-9)) ** 2)


def needing(rows: TargetRows, shift: np.ndarray | None) -> np.ndarray:
    """Frames (sorted) where some weighted target lies beyond its leg's reach with the
    root moved by ``shift`` (N, 3) (None: not moved): ``|o - w s|^2 > limit`` where the
    weight counts."""
    error = rows.offset if shift is None else rows.offset - rows.weight[..., None] * shift
    over = (np.einsum("lni,lni->ln", error, error) > rows.limit) & rows.active
    return np.flatnonzero(np.any(over, axis=0))


def _leg_errors(rows: TargetRows, frames: np.ndarray, shift: np.ndarray):
    """Per leg, on ``frames``: offsets minus the weighted shift (F, 3), weights (F,)
    and reaches (F,) (zero weight where it does not count, infinite reach where the
    leg has no target)."""
    weight = np.where(rows.active[:, frames], rows.weight[:, frames], 0.0)
    error = rows.offset[:, frames] - weight[..., None] * shift[frames]
    return list(zip(error, weight, rows.reach[:, frames]))


def _least_move(rows) -> np.ndarray:
    """Root moves (F, 3) that bring every leg's error ``o - w m`` within its reach:
    alternating projections onto the legs' reach balls."""
    move = np.zeros((len(rows[0][0]), 3))
    for _ in range(PROJECTIONS if len(rows) > 1 else 1):
        for error, weight, reach in rows:
            left = error - weight[:, None] * move
            length = np.sqrt(np.einsum("ni,ni->n", left, left))
            over = (length > reach) & (weight > 0.0)
            step = np.where(
                over, (length - reach) / np.maximum(weight * length, 1e-300), 0.0
            )
            move += step[:, None] * left
    return move


def pelvis_offsets(
    rows: TargetRows, shift: np.ndarray | None, radius: int, cap: float
) -> np.ndarray | None:
    """Extra root offsets (N, 3) on top of ``shift`` (N, 3) (or None: zero) that bring
    every lock target within its leg's reach, eased over ``radius`` frames; the whole
    offset ``shift + extra`` capped at ``cap`` (scene units). None where nothing is
    out of reach.

    ``rows``: every leg's targets on the N frames (``target_rows``).
    """
    count = rows.weight.shape[1]
    need = needing(rows, shift)
    if len(need) == 0:
        return None
    base = np.zeros((count, 3)) if shift is None else np.asarray(shift, dtype=float)
    move = np.zeros((count, 3))
    move[need] = _least_move(_leg_errors(rows, need, base))
    total = base + ease(move, radius)
    length = np.sqrt(np.einsum("ni,ni->n", total, total))
    total *= np.minimum(1.0, cap / np.maximum(length, 1e-300))[:, None]
    return total - base
