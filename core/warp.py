"""A time warp through marks: output frames to source times, the rate eased at each mark.

Output frame ``i`` (0, 1, ..., counted from the clip's first frame) plays source time
``tau(i)`` (fractional source frames). Its playback rate (source frames per output
frame) is ``r(x) = v(x) m(x)``: ``v`` the speed asked for (samples per output frame,
linear between them, the last one held) and ``m`` the marks' multiplier, level ``c_k``
on segment ``k`` (frames ``f_{k-1}..f_k``, ``f_0 = 0``) and ``c_{K+1} = base`` after
the last mark, eased from one level to the next across each mark over ``+-h_k`` frames:

    m(x) = c_1 + sum_k (c_{k+1} - c_k) S((x - f_k) / h_k),   S(y) = smoothstep((y + 1) / 2)

so the rate is continuous with a continuous slope (no step at a mark), and always
between the levels either side. The source time is the trapezoid integral of the rate
over frames, ``tau(i) = sum_{j<i} (r_j + r_{j+1}) / 2``: linear in the levels, so the
levels that put ``tau(f_k) = T_k`` on every mark are one linear solve (``K`` unknowns).

The warp ends on the last mark's frame when it is the clip's end (``tau = T_K``), else
once ``tau`` reaches ``end_time`` at the base level: the frame count rounded, and the
level after the last mark (``tau`` is affine in it) the one that lands on ``end_time``
on that frame. When the speed ends at 0 before that, the warp ends with its last sample
(the motion stops short and holds: a stop).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .easing import smoothstep


@dataclass(frozen=True)
class Warp:
    """``times`` (M,) source time per output frame; ``rates`` (M,) playback rate per
    output frame (source frames per output frame, ``v m``); ``levels`` (K,) the marks'
    multiplier on each segment; ``widths`` (K,) each mark's ease half-width (frames);
    ``tail_level``: the multiplier after the last mark (the base, adjusted by at most
    half a frame over the tail to land on the end); ``reached``: the warp ends at
    ``end_time`` (False: the speed stopped it short)."""

    times: np.ndarray
    rates: np.ndarray
    levels: np.ndarray
    widths: np.ndarray
    tail_level: float
    reached: bool


def speed_samples(speed: float | np.ndarray, count: int) -> np.ndarray:
    """(count,) speed per output frame: a scalar everywhere, samples with the last held
    beyond them (as an F-curve extrapolates a key)."""
    values = np.atleast_1d(np.asarray(speed, dtype=float))
    if len(values) >= count:
        return values[:count].copy()
    return np.concatenate((values, np.full(count - len(values), values[-1])))


def cumulative(rates: np.ndarray) -> np.ndarray:
    """(M,) trapezoid integral of per-frame ``rates`` (M,) from frame 0: ``tau(i)``."""
    return np.concatenate(([0.0], np.cumsum(0.5 * (rates[:-1] + rates[1:]))))


def ease_widths(frames: np.ndarray, width: float, tail: bool) -> np.ndarray:
    """(K,) half-widths of the eases at mark ``frames`` (K,): ``width``, at most half of
    either segment beside the mark (the last mark eases only with a tail after it)."""
    frames = np.asarray(frames, dtype=float)
    lengths = np.diff(np.concatenate(([0.0], frames)))
    after = np.concatenate((lengths[1:], [np.inf if tail else 0.0]))
    return np.minimum(width, 0.5 * np.minimum(lengths, after))


def level_basis(frames: np.ndarray, widths: np.ndarray, count: int) -> np.ndarray:
    """(K + 1, count) weights ``phi_j(x)`` of each level at output frames ``0..count-1``:
    ``m(x) = sum_j c_j phi_j(x)`` (nonnegative, summing to 1)."""
    x = np.arange(count, dtype=float)
    steps = np.empty((len(frames), count))
    for k, (frame, half) in enumerate(zip(frames, widths)):
        if half > 1e-6:  # frames; narrower is a step
            steps[k] = smoothstep(((x - frame) / half + 1.0) / 2.0)
        else:
            steps[k] = (x > frame).astype(float)
    ones, zeros = np.ones((1, count)), np.zeros((1, count))
    return np.concatenate((ones, steps)) - np.concatenate((steps, zeros))


def solve_levels(frames: np.ndarray, times: np.ndarray, speed: np.ndarray,
                 widths: np.ndarray, base: float, tail: bool) -> np.ndarray:
    """Levels ``c`` (K,) that put ``tau(f_k) = T_k`` (``times``) on every mark frame, the
    level after the last mark ``base`` when there is a ``tail``; ``speed`` holds ``v`` on
    frames ``0..f_K`` at least. ValueError when a segment's speed is 0."""
    frames = np.asarray(frames, dtype=np.int64)
    count = int(frames[-1]) + 1
    basis = level_basis(frames, widths, count)
    integrals = np.array([cumulative(speed[:count] * phi) for phi in basis])[:, frames]
    matrix = integrals[:-1].T  # (K marks, K levels)
    right = np.asarray(times, dtype=float) - (base * integrals[-1] if tail else 0.0)
    return np.linalg.solve(matrix, right)


def segment_speeds(frames: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """(K,) ``integral of v`` over each segment ``f_{k-1}..f_k`` (frames)."""
    total = cumulative(speed[: int(frames[-1]) + 1])
    return np.diff(np.concatenate(([0.0], total[np.asarray(frames, dtype=np.int64)])))


def _played(frames: np.ndarray, times: np.ndarray, v: np.ndarray, widths: np.ndarray,
            base: float, tail: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(tau, rates, levels) on the frames ``v`` covers, the levels solved for the marks
    with the level ``base`` after the last (``tail``)."""
    count = len(v)
    if len(frames):
        levels = solve_levels(frames, times, v, widths, base, tail)
    else:
        levels = np.zeros(0)
    weights = np.concatenate((levels, [base if tail else 0.0]))
    if len(frames):
        rates = v * (level_basis(frames, widths, count).T @ weights)
    else:  # one level everywhere (its basis is 1 on every frame: the same product)
        rates = v * weights[0]
    return cumulative(rates), rates, levels


def time_warp(frames: np.ndarray, times: np.ndarray, speed: float | np.ndarray,
              end_time: float, base: float = 1.0, ends_on_last: bool = False,
              width: float = 0.0, max_frames: int = 10**6) -> Warp:
    """The warp through marks on output ``frames`` (K,) (whole, increasing, > 0) at
    source ``times`` (K,), to ``end_time`` (see the module docstring). ``ends_on_last``:
    the last mark is the end (its time ``end_time``); ``base``: the level after the last
    mark (and everywhere without marks); ``width``: the eases' half-width (frames).
    ValueError when a segment's speed is 0 or the warp would pass ``max_frames``."""
    frames = np.asarray(frames, dtype=np.int64).reshape(-1)
    times = np.asarray(times, dtype=float).reshape(-1)
    if ends_on_last and not len(frames):
        raise ValueError("a warp that ends on its last mark needs a mark")
    tail = not ends_on_last
    last = int(frames[-1]) if len(frames) else 0
    speed = np.asarray(speed, dtype=float)
    samples = max(speed.size, last + 1)
    if len(frames) and np.any(segment_speeds(frames, speed_samples(speed, samples)) <= 0.0):
        raise ValueError("the speed is 0 over a whole segment between marks")
    widths = ease_widths(frames, width, tail)
    if not tail:
        tau, rates, levels = _played(frames, times, speed_samples(speed, last + 1), widths,
                                     base, tail)
        tau[-1] = end_time  # the solve put it there, to rounding
        return Warp(np.minimum(tau, end_time), rates, levels, widths, base, True)
    held = float(speed_samples(speed, samples)[-1])
    horizon = samples + (int(np.ceil(widths[-1])) + 2 if len(frames) else 1)
    while True:  # long enough to reach the end, or to find the speed stops short of it
        v = speed_samples(speed, horizon)
        tau, rates, levels = _played(frames, times, v, widths, base, tail)
        if tau[-1] >= end_time or held <= 0.0:
            break
        if horizon >= max_frames:
            raise ValueError(f"the speed would play the clip over more than {max_frames} "
                             "frames")
        missing = (end_time - tau[-1]) / (held * base)
        horizon = min(max_frames, horizon + max(int(np.ceil(1.5 * missing)), horizon // 2))
    reach = np.flatnonzero(tau >= end_time)
    if not len(reach):  # the speed stopped it: the output ends with the samples
        count = samples
        return Warp(tau[:count], rates[:count], levels, widths, base, False)
    first = int(reach[0])
    crossing = first - 1 + (end_time - tau[first - 1]) / (tau[first] - tau[first - 1])
    count = max(int(round(crossing)), last + 1) + 1
    v = v[:count]
    # tau(count - 1) is affine in the tail's level: the one that lands on end_time
    low = _played(frames, times, v, widths, 0.0, tail)[0][-1]
    high = _played(frames, times, v, widths, 1.0, tail)[0][-1]
    level = (end_time - low) / (high - low) if high > low else base
    tau, rates, levels = _played(frames, times, v, widths, level, tail)
    tau[-1] = end_time
    return Warp(np.minimum(tau, end_time), rates, levels, widths, level, True)
