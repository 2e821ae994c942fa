"""Find the loop: the window ``[start, stop)`` of a clip's locomotion that repeats best.

A window *spans whole strides* when every leg lands (a contact starts) the same number
``k >= 1`` of times in it: ``k`` gait cycles. Its *seam* is the jump from frame
``stop - 1`` back to frame ``start``; the seam error is Kovar et al.'s point-cloud
distance (Motion Graphs, 2002) between the poses around ``start`` and around ``stop``:
the world positions of the body's joints (the motion joint and all below it) on the
frames ``f + o`` (``o`` within +-``SEAM_WINDOW`` s), the cloud at ``start`` moved by
the ground-plane rigid motion (a turn about +Z and a horizontal shift) that fits it
best to the cloud at ``stop``. Comparing windows of frames compares velocities as well
as poses; the best fit is the pose in the root's heading frame. The error is the RMS
distance over the cloud's points, reported in % of a leg (hip to ankle).

That best fit ``T`` (``LoopWindow.transform``, world (4, 4)) is the loop's step: the
next loop is the window moved by ``T`` (its ground translation and heading carried
over, its height kept).

All pairs of frames are scored at once (at most ``SEARCH_RATE`` frames a second) from
a few matrix products: for centred clouds ``A``, ``B`` (horizontal coordinates ``x``,
``y``) the fitted turn is ``atan2(S, C)`` with ``C = sum(a_x b_x + a_y b_y)`` and
``S = sum(a_x b_y - a_y b_x)``, and the residual is ``|A|^2 + |B|^2 - 2 sqrt(C^2 + S^2)``
plus the heights' ``|A_z - B_z|^2``. The best pair of each stride count is then refined
at the clip's full frame rate.

A loop must also repeat as locomotion: the legs land in turn (not together, as in a hop
or a jump), the root never stands in it, travels ``MIN_SPEED`` legs a second or more and,
repeated, walks no circle tighter than ``MIN_TURN_RADIUS`` legs. Loops rank by the seam
error plus the cost of walking off the clip's pace (``LoopWindow.score``); the loop is the
best of one or two gait cycles with a seam error up to ``MAX_SEAM_ERROR``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .motion import Motion
from .progress import standing_runs

SEAM_WINDOW = 0.1  # s: half-width of the frames whose poses the seam compares
SEARCH_RATE = 30.0  # frames a second scored in the all-pairs search
MAX_SEAM_ERROR = 5.0  # % of a leg: a loop with a worse seam is no loop
MAX_DROP_ERROR = 8.0  # % of a leg: the one seam left where strides are dropped
MIN_SPEED = 0.15  # legs a second: a loop that travels slower covers no curve
MIN_TURN_RADIUS = 4.0  # legs: repeated, a loop walks a circle at least this wide (radius)
HOP_PHASE = 0.15  # share of a cycle: landings of two legs closer than this are together
LOOP_CYCLES = 2  # the loop spans one gait cycle or two; longer windows drop more
PACE_COST = 10.0  # % of a leg of seam error worth a loop's pace off the clip's by e (x2.7)
_BLOCK = 1024  # rows of the pair matrices computed at once


class LoopError(ValueError):
    """The clip has no loop worth the name. ``best``: the best window found (a
    ``LoopWindow``, whatever its faults) or None when no window fits in the clip."""

    def __init__(self, message: str, best: LoopWindow | None = None):
        super().__init__(message)
        self.best = best


@dataclass(frozen=True, eq=False)
class LoopWindow:
    """A loop ``[start, stop)`` (frame indices) and its seam.

    ``cycles`` gait cycles (landings of each leg, 0 when the legs land unequally);
    ``together``: share of the first leg's landings that come with another leg's (1 for
    hops); ``standing``: frames in it where the root stands; ``pace``: the root's mean
    speed in it over its mean over the clip's moving frames; ``error`` the seam's RMS
    point-cloud distance (scene units) and ``error_pct`` in % of a leg;
    ``pose_error_pct``: the same on the seam frame alone; ``velocity_error_pct``: RMS
    joint velocity mismatch at the seam, % of a leg per second; ``transform`` (4, 4)
    world ground-plane motion taking the pose at ``start`` onto the pose at ``stop``;
    ``travel``: the root's horizontal displacement over the window (scene units);
    ``turn``: the heading change over the window (radians, + to the left);
    ``leg_length`` (scene units); ``fps``.
    """

    start: int
    stop: int
    cycles: int
    together: float
    standing: int
    pace: float
    error: float
    error_pct: float
    pose_error_pct: float
    velocity_error_pct: float
    transform: np.ndarray
    travel: float
    turn: float
    leg_length: float
    fps: float

    @property
    def frames(self) -> int:
        return self.stop - self.start

    @property
    def score(self) -> float:
        """The seam error (% of a leg) plus what its pace costs (``PACE_COST``): how
        loops rank."""
        return self.error_pct + float(_pace_cost(np.array(self.pace)))

    @property
    def speed(self) -> float:
        """Legs travelled a second over the window."""
        return self.travel / self.leg_length * self.fps / self.frames

    def describe(self) -> str:
        """One line: the frames, cycles, seam error and travel."""
        span = (f"frames {self.start}-{self.stop - 1} ({self.start / self.fps:.2f}-"
                f"{(self.stop - 1) / self.fps:.2f} s)")
        strides = f"{self.cycles} gait cycle(s)" if self.cycles else "not whole strides"
        return (
            f"{span}, {strides}, seam error {self.error_pct:.1f}% of a leg, travel "
            f"{self.travel / self.leg_length:.2f} legs ({self.speed:.2f} legs/s), turn "
            f"{np.degrees(self.turn):+.0f} deg"
        )

    def problem(self, max_error: float | None = None) -> str:
        """Why this window is no loop, or ''."""
        max_error = MAX_SEAM_ERROR if max_error is None else max_error
        if self.cycles < 1:
            return "it does not span whole strides (each leg must land as often in it)"
        if self.together >= 0.5:
            return "the legs land together in it (a hop or a jump, not a stride)"
        if self.standing:
            return f"the root stands still in it ({self.standing} frames): a loop walks on"
        if self.speed < MIN_SPEED:
            return f"it travels slower than {MIN_SPEED:g} legs a second"
        if self.travel < MIN_TURN_RADIUS * self.leg_length * abs(self.turn):
            radius = self.travel / self.leg_length / max(abs(self.turn), 1e-12)
            return (f"it turns on the spot (repeated, it walks a circle of radius "
                    f"{radius:.1f} legs, under {MIN_TURN_RADIUS:g})")
        if self.error_pct > max_error:
            return f"its seam error is above {max_error:g}% of a leg"
        return ""


def touchdowns(motion: Motion) -> list[np.ndarray]:
    """Per leg, the frames where a contact starts (a contact already on at frame 0 is no
    landing)."""
    return [c[c[:, 0] > 0, 0] for c in motion.contacts]


def _offsets(fps: float) -> tuple[np.ndarray, int]:
    """Frame offsets of a seam's cloud and the search step (frames)."""
    step = max(1, int(round(fps / SEARCH_RATE)))
    half = max(step, int(round(SEAM_WINDOW * fps)))
    half -= half % step
    return np.arange(-half, half + 1, step), step


def _clouds(motion: Motion, frames: np.ndarray, offsets: np.ndarray):
    """Body joint clouds of ``frames``: centred x, y (F, P), heights z (F, P), centroids
    (F, 2)."""
    cloud = motion.body_positions[frames[:, None] + offsets[None, :]].reshape(len(frames), -1, 3)
    centre = cloud[:, :, :2].mean(axis=1)
    return (cloud[:, :, 0] - centre[:, :1], cloud[:, :, 1] - centre[:, 1:2], cloud[:, :, 2],
            centre)


def _pair_scores(first, second):
    """Squared residual sums (A, B) and fitted turns (A, B) taking clouds ``first`` onto
    clouds ``second``."""
    xa, ya, za, _ = first
    xb, yb, zb, _ = second
    cosine = xa @ xb.T + ya @ yb.T
    sine = xa @ yb.T - ya @ xb.T
    spread_a = np.einsum("ij,ij->i", xa, xa) + np.einsum("ij,ij->i", ya, ya)
    spread_b = np.einsum("ij,ij->i", xb, xb) + np.einsum("ij,ij->i", yb, yb)
    heights = (np.einsum("ij,ij->i", za, za)[:, None] + np.einsum("ij,ij->i", zb, zb)[None, :]
               - 2.0 * za @ zb.T)
    residual = spread_a[:, None] + spread_b[None, :] - 2.0 * np.hypot(cosine, sine) + heights
    return np.maximum(residual, 0.0), np.arctan2(sine, cosine)


def _landing_counts(motion: Motion, frames: np.ndarray) -> np.ndarray:
    """(L, F) landings of each leg before each of ``frames``."""
    return np.array([np.searchsorted(t, frames, side="left") for t in touchdowns(motion)])


def _together_counts(motion: Motion, frames: np.ndarray) -> np.ndarray:
    """(F,) landings of the first leg before each of ``frames`` that come together with
    another leg's: within ``HOP_PHASE`` of the first leg's cycle there (a hop)."""
    landings = touchdowns(motion)
    first = landings[0] if landings else np.zeros(0, dtype=np.int64)
    others = np.sort(np.concatenate(landings[1:])) if len(landings) > 1 else np.zeros(0)
    if len(first) < 2 or not len(others):
        return np.zeros(len(frames), dtype=np.int64)
    cycle = np.diff(first)
    cycle = np.concatenate((cycle, cycle[-1:]))
    after = np.minimum(np.searchsorted(others, first), len(others) - 1)
    before = np.maximum(after - 1, 0)
    nearest = np.minimum(np.abs(others[after] - first), np.abs(others[before] - first))
    together = np.concatenate(([0], np.cumsum(nearest < HOP_PHASE * cycle)))
    return together[np.searchsorted(first, frames, side="left")]


def _standing_counts(motion: Motion, frames: np.ndarray) -> np.ndarray:
    """(F,) standing frames (``core.progress.standing_runs`` of the root, its height a
    leg) before each of ``frames``: a loop lies in the locomotion, between stops."""
    root = motion.world[:, motion.motion_joint, :3, 3]
    standing = np.zeros(len(motion) + 1, dtype=np.int64)
    for start, stop in standing_runs(root, motion.fps, motion.leg_length):
        standing[start + 1:stop + 1] = 1
    return np.cumsum(standing)[np.minimum(frames, len(motion))]


def _speed_sums(motion: Motion) -> tuple[np.ndarray, float]:
    """Cumulative sums (N + 1,) of the root's horizontal speed per frame (central
    differences, scene units a second) and its mean over the moving frames (the
    clip's pace)."""
    root = motion.world[:, motion.motion_joint, :2, 3]
    speed = np.linalg.norm(np.gradient(root, axis=0), axis=1) * motion.fps
    moving = np.diff(_standing_counts(motion, np.arange(len(motion) + 1))) == 0
    pace = float(np.mean(speed[moving])) if moving.any() else float(np.mean(speed))
    return np.concatenate(([0.0], np.cumsum(speed))), max(pace, 1e-300)


def moving_speeds(motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """The root's horizontal speed per frame (N,) (central differences, scene units a
    second, as ``_speed_sums``) and which frames move (N,) bool: not in a stand
    (``_standing_counts``)."""
    root = motion.world[:, motion.motion_joint, :2, 3]
    speed = np.linalg.norm(np.gradient(root, axis=0), axis=1) * motion.fps
    return speed, np.diff(_standing_counts(motion, np.arange(len(motion) + 1))) == 0


def _pace_cost(pace: np.ndarray) -> np.ndarray:
    """The seam-error worth (% of a leg) of a loop whose mean speed is ``pace`` times the
    clip's."""
    return PACE_COST * np.abs(np.log(np.maximum(pace, 1e-300)))


def ground_transform(turn: float, source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """World (4, 4): turn ``turn`` rad about +Z, then the horizontal shift that takes the
    centroid ``source`` (2,) onto ``target`` (2,)."""
    cosine, sine = np.cos(turn), np.sin(turn)
    matrix = np.eye(4)
    matrix[:2, :2] = [[cosine, -sine], [sine, cosine]]
    matrix[:2, 3] = np.asarray(target) - matrix[:2, :2] @ np.asarray(source)
    return matrix


def evaluate_window(motion: Motion, start: int, stop: int) -> LoopWindow:
    """The seam of ``[start, stop)`` measured (any window whose clouds fit in the clip)."""
    count = len(motion)
    offsets, _ = _offsets(motion.fps)
    start, stop = int(start), int(stop)
    if not (-offsets[0] <= start < stop <= count - 1 - offsets[-1]):
        raise ValueError(
            f"loop frames {start}-{stop - 1} do not fit in the clip: the loop must lie in "
            f"frames {-offsets[0]}-{count - 2 - offsets[-1]} (the seam compares "
            f"{SEAM_WINDOW:g} s either side, and the frame after the loop)"
        )
    first = _clouds(motion, np.array([start]), offsets)
    second = _clouds(motion, np.array([stop]), offsets)
    residual, turn = _pair_scores(first, second)
    transform = ground_transform(float(turn[0, 0]), first[3][0], second[3][0])
    leg = motion.leg_length
    near = np.array([start - 1, start, start + 1, stop - 1, stop, stop + 1])
    points = motion.body_positions[near]
    rotation = transform[:3, :3]
    moved = points[:3] @ rotation.T + transform[:3, 3]
    pose = np.linalg.norm(moved[1] - points[4], axis=1)
    velocity_a = moved[2] - moved[0]
    velocity_b = points[5] - points[3]
    velocity = np.linalg.norm(velocity_a - velocity_b, axis=1) * motion.fps / 2.0
    ends = np.array([start, stop])
    counts = _landing_counts(motion, ends)
    cycles = counts[:, 1] - counts[:, 0]
    whole = int(cycles[0]) if len(cycles) and np.all(cycles == cycles[0]) else 0
    together = np.diff(_together_counts(motion, ends))[0] / max(int(cycles[0]), 1)
    standing = int(np.diff(_standing_counts(motion, ends))[0])
    sums, pace = _speed_sums(motion)
    root = motion.world[:, motion.motion_joint, :2, 3]
    error = float(np.sqrt(residual[0, 0] / first[0].shape[1]))
    return LoopWindow(
        start=start,
        stop=stop,
        cycles=whole,
        together=float(together),
        standing=standing,
        pace=float((sums[stop] - sums[start]) / (stop - start) / pace),
        error=error,
        error_pct=100.0 * error / leg,
        pose_error_pct=100.0 * float(np.sqrt(np.mean(pose**2))) / leg,
        velocity_error_pct=100.0 * float(np.sqrt(np.mean(velocity**2))) / leg,
        transform=transform,
        travel=float(np.linalg.norm(root[stop] - root[start])),
        turn=float(turn[0, 0]),
        leg_length=leg,
        fps=motion.fps,
    )


LOOPS = "LOOPS"  # windows that pass every test but the seam error's
STRIDES = "STRIDES"  # windows of whole strides
ANY = "ANY"  # any window


Penalty = Callable[[np.ndarray, np.ndarray], np.ndarray]


def _best_pairs(motion: Motion, kind: str = LOOPS,
                penalty: Penalty | None = None) -> dict[int, tuple[int, int, float]]:
    """Best (start, stop, score) on the search grid of windows of ``kind``, per stride
    count (key 0 for ``ANY``). The score is the seam error in % of a leg plus
    ``penalty(starts (R,), stops (F,)) -> (R, F)`` (inf: not allowed)."""
    count = len(motion)
    offsets, step = _offsets(motion.fps)
    frames = np.arange(-offsets[0], count - 1 - offsets[-1], step)
    if len(frames) < 2:
        return {}
    clouds = _clouds(motion, frames, offsets)
    landings = _landing_counts(motion, frames)
    together = _together_counts(motion, frames)
    standing = _standing_counts(motion, frames)
    sums, pace = _speed_sums(motion)
    sums = sums[frames]
    root = motion.world[frames, motion.motion_joint, :2, 3]
    min_speed = MIN_SPEED * motion.leg_length / motion.fps  # per frame
    min_frames = max(2, int(round(0.25 * motion.fps)))
    points = clouds[0].shape[1]
    best: dict[int, tuple[int, int, float]] = {}
    for low in range(0, len(frames), _BLOCK):
        rows = slice(low, min(low + _BLOCK, len(frames)))
        part = tuple(c[rows] for c in clouds)
        residual, turn = _pair_scores(part, clouds)
        residual = 100.0 * np.sqrt(residual / points) / motion.leg_length
        if penalty is not None:
            residual = residual + penalty(frames[rows], frames)
        later = frames[None, :] - frames[rows, None] >= min_frames
        cycles = landings[:, None, :] - landings[:, rows, None]  # (L, rows, F)
        if kind != ANY:
            same = np.all(cycles == cycles[:1], axis=0) & (cycles[0] >= 1)
            hops = 2 * (together[None, :] - together[rows, None]) >= cycles[0]
            travel = np.linalg.norm(root[None, :] - root[rows, None], axis=2)
            span = frames[None, :] - frames[rows, None]
            radius = MIN_TURN_RADIUS * motion.leg_length * np.abs(turn)
            valid = later & same
            if kind == LOOPS:
                stops = standing[None, :] > standing[rows, None]
                valid &= ~hops & ~stops & (travel >= min_speed * span) & (travel >= radius)
                mean = (sums[None, :] - sums[rows, None]) / np.maximum(span, 1) / pace
                residual = residual + _pace_cost(mean)
            keys = np.where(valid, cycles[0], -1)
        else:
            keys = np.where(later, 0, -1)
        for key in np.unique(keys[keys >= 0]):
            scores = np.where(keys == key, residual, np.inf)
            flat = int(np.argmin(scores))
            value = float(scores.flat[flat])
            row, column = divmod(flat, scores.shape[1])
            if not np.isfinite(value):
                continue  # every window of this count is ruled out (an infinite penalty)
            if key not in best or value < best[key][2]:
                best[int(key)] = (int(frames[low + row]), int(frames[column]), value)
    return best


def _refined(motion: Motion, start: int, stop: int, strides: bool) -> LoopWindow:
    """The best window within one search step of ``(start, stop)``, at the full rate,
    keeping the stride count."""
    _, step = _offsets(motion.fps)
    base = evaluate_window(motion, start, stop)
    if step == 1:
        return base
    offsets, _ = _offsets(motion.fps)
    count = len(motion)
    low, high = -offsets[0], count - 2 - offsets[-1]
    starts = np.clip(np.arange(start - step + 1, start + step), low, high)
    stops = np.clip(np.arange(stop - step + 1, stop + step), low + 1, high + 1)
    residual, _ = _pair_scores(_clouds(motion, np.unique(starts), offsets),
                               _clouds(motion, np.unique(stops), offsets))
    starts, stops = np.unique(starts), np.unique(stops)
    wanted = _landing_counts(motion, np.array([start, stop]))
    wanted = wanted[:, 1] - wanted[:, 0]
    found = _landing_counts(motion, starts)[:, :, None], _landing_counts(motion, stops)[:, None, :]
    keep = np.all(found[1] - found[0] == wanted[:, None, None], axis=0) if strides else True
    residual = np.where(keep & (stops[None, :] > starts[:, None]), residual, np.inf)
    row, column = np.unravel_index(int(np.argmin(residual)), residual.shape)
    window = evaluate_window(motion, int(starts[row]), int(stops[column]))
    return window if window.error <= base.error else base


def loop_candidates(motion: Motion, kind: str = LOOPS) -> list[LoopWindow]:
    """The best window of each stride count. ``LOOPS``: windows that repeat (whole strides
    of legs that do not land together, no standing, travelling at least ``MIN_SPEED``
    legs a second, turning no tighter than ``MIN_TURN_RADIUS``), ranked by
    ``LoopWindow.score`` (the seam error and the pace's cost: a loop walks at the clip's
    pace);
    ``STRIDES``: any window of whole strides (to drop: played no times, it may hold a
    turn or a stop), lowest seam error first."""
    if kind not in (LOOPS, STRIDES):
        raise ValueError(f"unknown window kind {kind!r}: use LOOPS or STRIDES")
    found = [_refined(motion, a, b, True) for a, b, _ in _best_pairs(motion, kind).values()]
    if kind == LOOPS:
        return sorted(found, key=lambda w: (w.score, w.cycles))
    return sorted(found, key=lambda w: (w.error, w.cycles))


def best_window(motion: Motion, penalty: Penalty, kind: str = STRIDES) -> LoopWindow | None:
    """The window of ``kind`` (default: whole strides) with the least seam error (% of a
    leg) plus ``penalty(starts (R,), stops (F,)) -> (R, F)`` (inf where not allowed), or
    None. For windows to drop: the penalty says how well the rest fits."""
    pairs = _best_pairs(motion, kind, penalty)
    if not pairs:
        return None
    a, b, _ = min(pairs.values(), key=lambda pair: pair[2])
    return _refined(motion, a, b, kind != ANY)


def best_windows(motion: Motion, penalty: Penalty, kind: str = STRIDES) -> list[LoopWindow]:
    """``best_window`` per stride count: each count's window of least seam error plus
    ``penalty``, refined, least first (none for counts the penalty rules out). For a
    caller that ranks them by more than the penalty can hold."""
    pairs = sorted(_best_pairs(motion, kind, penalty).values(), key=lambda pair: pair[2])
    return [_refined(motion, a, b, kind != ANY) for a, b, _ in pairs]


def find_loop(motion: Motion, max_error: float = MAX_SEAM_ERROR,
              window: tuple[int, int] | None = None,
              candidates: list[LoopWindow] | None = None) -> LoopWindow:
    """The loop of ``motion``: its best window of one or two gait cycles (see the module
    docstring), or ``LoopError``.

    ``window``: a given ``(start, stop)`` to measure and check instead of searching.
    ``max_error``: % of a leg. Refused: a clip whose legs never land twice, a window that
    does not span whole strides, whose legs land together (hops) or that does not travel,
    and a seam error above ``max_error``; the message says the best window found and its
    error. ``candidates``: ``loop_candidates(motion)`` when already found.
    """
    if window is not None:
        loop = evaluate_window(motion, *window)
        problem = loop.problem(max_error)
        if problem:
            raise LoopError(f"the loop {loop.describe()}: {problem}", loop)
        return loop
    if candidates is None:
        candidates = loop_candidates(motion)
    short = [w for w in candidates if w.cycles <= LOOP_CYCLES]
    good = [w for w in short if not w.problem(max_error)]
    if good:
        return good[0]
    short.sort(key=lambda w: w.error)
    refusal = ("no loop worth the name in this clip (a dance, a jump or a stand does not "
               "loop; a walk or a run does)")
    if short:
        raise LoopError(
            f"{refusal}: the best window found, {short[0].describe()}: "
            f"{short[0].problem(max_error)}",
            short[0],
        )
    strides = _best_pairs(motion, STRIDES)
    anywhere = strides or _best_pairs(motion, ANY)
    if not anywhere:
        raise LoopError(f"the clip is too short to loop ({len(motion)} frames)")
    a, b, _ = min(anywhere.values(), key=lambda pair: pair[2])
    best = _refined(motion, a, b, bool(strides))
    landings = ", ".join(f"{leg.side} {len(t)}" for leg, t in zip(motion.legs, touchdowns(motion)))
    raise LoopError(
        f"{refusal}: no window spans whole strides with the legs landing in turn, travelling "
        f"{MIN_SPEED:g} legs a second or more and turning no tighter than a radius of "
        f"{MIN_TURN_RADIUS:g} legs (landings per leg: {landings}); the best window found is "
        f"{best.describe()}: {best.problem(max_error) or 'it would loop'}",
        best,
    )
