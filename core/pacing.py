"""Contact pacing: a run played faster takes the speed-up in its flight, not on its feet.

A time warp that plays a clip ``r`` times faster (``r > 1`` built frames per output frame)
moves every foot ``r`` times faster: a foot touching down or lifting off, near the ground
and slowing to its plant or leaving it, then passes the skate threshold (an absolute
speed) where the source's did not, and the lock's contacts, carried from the source's
frames, end where the source's did. A run has flights, frames on which no foot is
planted; there a faster body slides no foot. ``pace_times`` re-times a warp so the planted
frames play slower and the flights faster, the output frames at ``fixed`` times (the
marks, the ends) playing the same times, so every segment keeps its mean rate and the
marks are met as before.

Per built frame ``T``: ``p(T)`` is 1 where some foot is planted (``Motion.contacts``) or
the feet are off the ground for less than ``FLIGHT_SECONDS`` (a walk's gaps between
contacts), 0 in a flight, averaged over ``RAMP_SECONDS`` (the rate eases, no step at a
plant); the density ``h = 1 + a p``, ``a = PACE (r(T) - 1)`` with ``r`` the warp's own rate
there (0 where it plays at the source's rate or slower), divided by its mean over
``WINDOW_SECONDS`` about ``T`` (so a stretch of the clip with no flight, a walk, keeps its
rate). The clock ``C(T)`` integrates ``h``; output frame ``i``, playing ``T_i`` between the
fixed times ``T_a <= T_i <= T_b``, plays ``C^-1(C(T_a) + (T_i - T_a) (C(T_b) - C(T_a)) /
(T_b - T_a))``: its rate is the warp's times ``mean(h) / h``, slower on the feet.
``PACE = 2`` plays the planted frames of a run about 40% on its feet at about the source's
own rate when the warp plays it 1.26x, its flights at 1.5x.
"""

from __future__ import annotations

import weakref

import numpy as np

from .contacts import intervals_of, mask_of
from .motion import Motion

PACE = 2.0  # density slope per unit of speed-up (r - 1) on the planted frames
FLIGHT_SECONDS = 0.15  # feet off the ground at least this long: a flight
RAMP_SECONDS = 0.1  # the planted share is averaged over this
WINDOW_SECONDS = 1.0  # the density is divided by its mean over this


def _moving_mean(values: np.ndarray, half: int) -> np.ndarray:
    """Centred mean of ``values`` (N,) over ``2 half + 1`` samples (shrinking at the
    ends)."""
    if half <= 0 or len(values) == 0:
        return values.astype(float)
    count = len(values)
    index = np.arange(count)
    low, high = np.maximum(index - half, 0), np.minimum(index + half, count - 1)
    summed = np.concatenate(([0.0], np.cumsum(values, dtype=float)))
    return (summed[high + 1] - summed[low]) / (high - low + 1)


_SHARES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def planted_share(motion: Motion) -> np.ndarray:
    """(N,) ``p``: 1 where some foot is planted or the feet are off the ground for less
    than ``FLIGHT_SECONDS``, 0 in a flight, averaged over ``RAMP_SECONDS``. Found once per
    motion (a drag paces one build again and again): read-only."""
    share = _SHARES.get(motion)
    if share is None:
        share = _SHARES[motion] = _planted_share(motion)
        share.flags.writeable = False
    return share


def _planted_share(motion: Motion) -> np.ndarray:
    count = len(motion)
    if not len(motion.legs):
        return np.ones(count)
    off = ~motion.contact_masks().any(axis=0)
    flights = intervals_of(off)
    shortest = FLIGHT_SECONDS * motion.fps
    flights = flights[flights[:, 1] - flights[:, 0] + 1 >= shortest]
    planted = (~mask_of(flights, count)).astype(float)
    return _moving_mean(planted, int(round(0.5 * RAMP_SECONDS * motion.fps)))


def pace_times(times: np.ndarray, rates: np.ndarray, motion: Motion,
               fixed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(times (M,), rates (M,)) of the warp ``times`` (built frames of ``motion`` per
    output frame; ``rates`` its playback rates) paced (module docstring); the output frames
    ``fixed`` (whole; the first and the last always) keep their times.
    The same arrays when no frame plays faster than the source or the clip has no
    flight."""
    times = np.asarray(times, dtype=float)
    rates = np.asarray(rates, dtype=float)
    count = len(motion)
    if count < 2 or len(times) < 2:
        return times, rates
    frames = np.arange(count, dtype=float)
    order = np.argsort(times, kind="stable")
    local = np.interp(frames, times[order], rates[order])  # the warp's rate at each T
    slope = PACE * np.maximum(local - 1.0, 0.0)
    share = planted_share(motion)
    if not np.any(slope * share > 0.0) or np.all(share >= 1.0):
        return times, rates
    density = 1.0 + slope * share
    density /= _moving_mean(density, int(round(0.5 * WINDOW_SECONDS * motion.fps)))
    clock = np.concatenate(([0.0], np.cumsum(0.5 * (density[1:] + density[:-1]))))
    fixed = np.unique(np.clip(np.concatenate(([0], np.asarray(fixed, dtype=np.int64).ravel(),
                                              [len(times) - 1])), 0, len(times) - 1))
    edges = times[fixed]
    segment = np.clip(np.searchsorted(edges, times, side="right") - 1, 0, len(edges) - 2)
    start, stop = edges[segment], edges[segment + 1]
    c_start, c_stop = np.interp(start, frames, clock), np.interp(stop, frames, clock)
    span = np.where(stop > start, stop - start, 1.0)
    wanted = c_start + (times - start) / span * (c_stop - c_start)
    paced = np.interp(wanted, clock, frames)
    paced = np.where(stop > start, paced, times)
    paced[fixed] = edges
    factor = np.where(stop > start, (c_stop - c_start) / span, 1.0) / np.interp(
        paced, frames, density)
    return paced, rates * factor
