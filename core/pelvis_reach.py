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


def state_rows(state, count: int, frames: np.ndarray):
    """One leg's lock state (``foot_lock``'s, rows on ``state.frames`` of ``count``) on
    ``frames``: offsets (F, 3), weights (F,) and reaches (F,), zero offset and weight
    and infinite reach where the leg has no target."""
    if len(state.frames) == 0:  # no target on any frame (a window's leg out of reach)
        return np.zeros((len(frames), 3)), np.zeros(len(frames)), np.full(len(frames), np.inf)
    lookup = np.full(count, -1)
    lookup[state.frames] = np.arange(len(state.frames))
    index = lookup[frames]
    present = index >= 0
    safe = np.maximum(index, 0)
    return (np.where(present[:, None], state.offset[safe], 0.0),
            np.where(present, state.weight[safe], 0.0),
            np.where(present, state.reach[safe], np.inf))


def _leg_rows(states, count: int, frames: np.ndarray, shift: np.ndarray):
    """Per leg, on ``frames``: offsets minus the weighted shift (F, 3), weights (F,)
    and reaches (F,) (zero weight and infinite reach where the leg has no target)."""
    rows = []
    for state in states:
        offset, weight, reach = state_rows(state, count, frames)
        weight = np.where(weight > 1e-3, weight, 0.0)
        rows.append((offset - weight[:, None] * shift[frames], weight, reach))
    return rows


def _needing(states, count: int, shift: np.ndarray) -> np.ndarray:
    """Frames where some weighted target lies beyond its leg's reach with ``shift``."""
    found = []
    for state in states:
        error = state.offset - state.weight[:, None] * shift[state.frames]
        length = np.einsum("ni,ni->n", error, error)
        over = (length > (state.reach * (1.0 + 1e-9)) ** 2) & (state.weight > 1e-3)
        found.append(state.frames[over])
    return np.unique(np.concatenate(found)) if found else np.zeros(0, dtype=np.int64)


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
    states, count: int, shift: np.ndarray | None, radius: int, cap: float
) -> np.ndarray | None:
    """Extra root offsets (N, 3) on top of ``shift`` (N, 3) (or None: zero) that bring
    every lock target within its leg's reach, eased over ``radius`` frames; the whole
    offset ``shift + extra`` capped at ``cap`` (scene units). None where nothing is
    out of reach.

    ``states``: per leg, objects with ``frames`` (M,), ``offset`` (M, 3) (target minus
    the unlocked hip), ``weight`` (M,) and ``reach`` (M,) (``foot_lock._LegState``).
    """
    base = np.zeros((count, 3)) if shift is None else np.asarray(shift, dtype=float)
    need = _needing(states, count, base)
    if len(need) == 0:
        return None
    move = np.zeros((count, 3))
    move[need] = _least_move(_leg_rows(states, count, need, base))
    total = base + ease(move, radius)
    length = np.sqrt(np.einsum("ni,ni->n", total, total))
    total *= np.minimum(1.0, cap / np.maximum(length, 1e-300))[:, None]
    return total - base
