"""Foot contacts and foot slide, from world positions (Z up), vectorized over frames.

Every threshold is in leg lengths (heights) or leg lengths per second (speeds) and every
duration in seconds, so clips in centimetres, inches or CMU units, at 30 or 120 fps,
behave the same.

A point of the foot (the ankle, or the toe when there is one) is *planted* when it is
near its own floor height (a low percentile of its height over the clip, so a clip need
not stand at z = 0) and slow. Contact starts where a point is planted and lasts until
both points are clearly high or fast (hysteresis: two thresholds each), so a heel
strike, a flat foot and a toe-off (the heel rising while the ball stays) are one
contact. Short gaps are merged (when the foot lands again where it left) and short
contacts dropped. All of it vectorized: the hysteresis forward-fills the last event.

Foot slide is the horizontal distance the foot moves from one contact frame to the
next: the ankle's, or with the toe the smaller of the two (the planted point: a foot
rolling over its heel or ball does not slide). The foot-skating ratio is the share of
those steps in which the foot moves more than 2.5 cm per frame at 20 fps (the frame
rate of the clips this measure is usually quoted on), i.e. faster than 0.5 m/s, with
2.5 cm scaled by the leg length over ``REFERENCE_LEG_LENGTH`` (0.85 m hip to ankle; the
shared clips measure 0.76-0.84 m for CMU and 0.80 m for Bandai): a threshold of 2.94%
of the leg length per 1/20 s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

REFERENCE_LEG_LENGTH = 0.85  # metres, hip to ankle (thigh + shin)
SKATE_DISTANCE = 0.025  # metres per reference frame for a reference leg
SKATE_FPS = 20.0  # frame rate the skating distance refers to


@dataclass(frozen=True)
class ContactOptions:
    """Contact thresholds. Heights in leg lengths above the foot's own floor, speeds in
    leg lengths per second, times in seconds."""

    floor_percentile: float = 5.0
    height_enter: float = 0.05
    height_exit: float = 0.09
    speed_enter: float = 0.30
    speed_exit: float = 0.55
    min_duration: float = 0.08
    merge_gap: float = 0.06
    speed_window: float = 1.0 / 60.0


@dataclass(frozen=True)
class ContactResult:
    """Contacts of one foot.

    ``mask`` (N,) bool; ``intervals`` [(start, end)] inclusive frame indices;
    ``floor`` the ankle's floor height (scene units); ``height`` (N,) the foot's height
    above its floor (the lower of ankle and toe, each above its own floor, scene
    units); ``speed`` (N,) the slower point's speed in leg lengths per second.
    """

    mask: np.ndarray
    intervals: list[tuple[int, int]]
    floor: float
    height: np.ndarray
    speed: np.ndarray

    @property
    def duty_factor(self) -> float:
        """Share of frames in contact."""
        return float(self.mask.mean()) if len(self.mask) else 0.0


def _check_positions(name: str, positions, count: int | None = None) -> np.ndarray:
    array = np.asarray(positions, dtype=float)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{name} must be (N, 3), got {array.shape}")
    if count is not None and len(array) != count:
        raise ValueError(f"{name} has {len(array)} frames, expected {count}")
    return array


def speeds(positions: np.ndarray, fps: float, window: float = 1.0 / 60.0) -> np.ndarray:
    """Speed (N,) in units per second by central differences over about ``window`` s.

    The half-width is ``max(1, round(window * fps))`` frames (1 at 30 fps, 2 at 120
    fps), clamped at the clip ends.
    """
    count = len(positions)
    if count < 2:
        return np.zeros(count)
    half = max(1, int(round(window * fps)))
    index = np.arange(count)
    ahead = np.minimum(index + half, count - 1)
    behind = np.maximum(index - half, 0)
    step = np.linalg.norm(positions[ahead] - positions[behind], axis=1)
    return step * fps / (ahead - behind)


def intervals_of(mask: np.ndarray) -> np.ndarray:
    """Runs of True in ``mask`` as an (K, 2) int array of inclusive (start, end)."""
    mask = np.asarray(mask, dtype=bool)
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1) - 1
    return np.stack((starts, ends), axis=1)


def mask_of(intervals, count: int) -> np.ndarray:
    """Boolean mask (count,) of inclusive (start, end) intervals."""
    delta = np.zeros(count + 1, dtype=np.int64)
    runs = np.asarray(intervals, dtype=np.int64).reshape(-1, 2)
    np.add.at(delta, np.clip(runs[:, 0], 0, count), 1)
    np.add.at(delta, np.clip(runs[:, 1] + 1, 0, count), -1)
    return np.cumsum(delta[:-1]) > 0


def hysteresis(enter: np.ndarray, exit_: np.ndarray, initial: bool = False) -> np.ndarray:
    """State (N,) that turns on where ``enter``, off where ``exit_`` and otherwise holds.

    Vectorized: the last event at or before each frame is forward-filled. A frame that
    is both ``enter`` and ``exit_`` counts as an exit.
    """
    enter = np.asarray(enter, dtype=bool)
    exit_ = np.asarray(exit_, dtype=bool)
    event = enter | exit_
    index = np.where(event, np.arange(len(event)), -1)
    index = np.maximum.accumulate(index) if len(index) else index
    state = np.where(
        index >= 0, enter[np.maximum(index, 0)] & ~exit_[np.maximum(index, 0)], initial
    )
    return state.astype(bool)


def clean_intervals(intervals: np.ndarray, merge_gap_frames: int, min_frames: int) -> np.ndarray:
    """Merge runs separated by at most ``merge_gap_frames`` frames, then drop runs
    shorter than ``min_frames`` frames; (K, 2) inclusive in and out."""
    runs = np.asarray(intervals, dtype=np.int64).reshape(-1, 2)
    if len(runs) == 0:
        return runs
    gaps = runs[1:, 0] - runs[:-1, 1] - 1
    new_run = np.concatenate(([True], gaps > merge_gap_frames))
    group = np.cumsum(new_run) - 1
    starts = runs[new_run, 0]
    ends = np.zeros(len(starts), dtype=np.int64)
    np.maximum.at(ends, group, runs[:, 1])
    keep = ends - starts + 1 >= min_frames
    return np.stack((starts[keep], ends[keep]), axis=1)


def _merge_close(
    runs: np.ndarray, points: list[np.ndarray], gap_frames: int, distance: float
) -> np.ndarray:
    """Merge runs separated by at most ``gap_frames`` frames when the foot lands again
    within ``distance`` of where it left (the nearer of its points)."""
    if len(runs) < 2:
        return runs
    gaps = runs[1:, 0] - runs[:-1, 1] - 1
    moved = np.min(
        [np.linalg.norm(p[runs[1:, 0], :2] - p[runs[:-1, 1], :2], axis=1) for p in points],
        axis=0,
    )
    new_run = np.concatenate(([True], (gaps > gap_frames) | (moved > distance)))
    group = np.cumsum(new_run) - 1
    ends = np.zeros(int(group[-1]) + 1, dtype=np.int64)
    np.maximum.at(ends, group, runs[:, 1])
    return np.stack((runs[new_run, 0], ends), axis=1)


def detect_contacts(
    foot_positions: np.ndarray,
    toe_positions: np.ndarray | None,
    leg_length: float,
    fps: float,
    options: ContactOptions | None = None,
    floor: float | None = None,
    toe_floor: float | None = None,
) -> ContactResult:
    """Contacts of one foot from its ankle (and toe) world positions (N, 3), Z up.

    A point of the foot (ankle or toe) is planted when it is near its floor and slow;
    the foot is in contact from where a point is planted until both points are clearly
    high or fast. ``leg_length`` (hip to ankle, scene units) scales every threshold,
    ``fps`` turns frames into seconds. ``floor`` / ``toe_floor`` override the floor
    heights (default: ``options.floor_percentile`` of the point's own height).
    """
    options = options or ContactOptions()
    ankle = _check_positions("foot_positions", foot_positions)
    count = len(ankle)
    if not leg_length > 0.0:
        raise ValueError(f"leg_length must be positive, got {leg_length}")
    if not fps > 0.0:
        raise ValueError(f"fps must be positive, got {fps}")
    if count == 0:
        empty = np.zeros(0)
        return ContactResult(np.zeros(0, dtype=bool), [], 0.0, empty, empty)
    points = [ankle]
    floors = [floor]
    if toe_positions is not None:
        points.append(_check_positions("toe_positions", toe_positions, count))
        floors.append(toe_floor)
    enter = np.zeros(count, dtype=bool)
    exit_ = np.ones(count, dtype=bool)
    heights = []
    point_speeds = []
    for point, level in zip(points, floors):
        if level is None:
            level = float(np.percentile(point[:, 2], options.floor_percentile))
        height = point[:, 2] - level
        speed = speeds(point, fps, options.speed_window) / leg_length
        relative = height / leg_length
        enter |= (relative < options.height_enter) & (speed < options.speed_enter)
        exit_ &= (relative > options.height_exit) | (speed > options.speed_exit)
        heights.append(height)
        point_speeds.append(speed)
    state = hysteresis(enter, exit_)
    runs = _merge_close(
        intervals_of(state),
        points,
        int(round(options.merge_gap * fps)),
        options.height_exit * leg_length,
    )
    runs = clean_intervals(runs, 0, max(1, int(round(options.min_duration * fps))))
    intervals = [(int(a), int(b)) for a, b in runs]
    used_floor = float(ankle[0, 2] - heights[0][0])
    return ContactResult(
        mask_of(runs, count),
        intervals,
        used_floor,
        np.min(heights, axis=0),
        np.min(point_speeds, axis=0),
    )


def foot_slide(
    positions: np.ndarray,
    mask: np.ndarray,
    leg_length: float,
    fps: float,
    toe_positions: np.ndarray | None = None,
    horizontal: bool = True,
) -> dict:
    """Foot slide during contacts, from ankle (and toe) positions (N, 3).

    Steps are pairs of consecutive frames both in contact; a step's slide is the
    horizontal distance the ankle moves, or with ``toe_positions`` the smaller of the
    ankle's and the toe's (the planted point: a foot rolling over its heel or its ball
    does not slide). Returns ``steps``; ``mean`` and ``max`` slide per frame (scene
    units) and ``mean_pct`` / ``max_pct`` (% of the leg length per frame); ``max_drift``
    / ``max_drift_pct``: the ankle's largest distance from where its contact started;
    ``skating_ratio``: share of steps faster than ``SKATE_DISTANCE`` x leg /
    ``REFERENCE_LEG_LENGTH`` per 1/``SKATE_FPS`` s; ``skate_threshold``: that distance
    in scene units.
    """
    ankle = _check_positions("positions", positions)
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != (len(ankle),):
        raise ValueError(f"mask must be ({len(ankle)},), got {mask.shape}")
    axes = slice(0, 2) if horizontal else slice(0, 3)
    tracks = [ankle[:, axes]]
    if toe_positions is not None:
        tracks.append(_check_positions("toe_positions", toe_positions, len(ankle))[:, axes])
    threshold = SKATE_DISTANCE * leg_length / REFERENCE_LEG_LENGTH
    step_mask = mask[1:] & mask[:-1]
    steps = np.min(
        [np.linalg.norm(np.diff(track, axis=0), axis=1)[step_mask] for track in tracks], axis=0
    )
    runs = intervals_of(mask)
    drift = 0.0
    if len(runs):
        run_index = np.cumsum(np.diff(np.concatenate(([0], mask.astype(np.int8)))) == 1) - 1
        frames = np.flatnonzero(mask)
        offset = np.linalg.norm(tracks[0][frames] - tracks[0][runs[run_index[frames], 0]], axis=1)
        drift = float(offset.max(initial=0.0))
    mean = float(steps.mean()) if len(steps) else 0.0
    largest = float(steps.max()) if len(steps) else 0.0
    skating = float(np.mean(steps * fps / SKATE_FPS > threshold)) if len(steps) else 0.0
    scale = 100.0 / leg_length
    return {
        "steps": int(len(steps)),
        "mean": mean,
        "max": largest,
        "mean_pct": mean * scale,
        "max_pct": largest * scale,
        "max_drift": drift,
        "max_drift_pct": drift * scale,
        "skating_ratio": skating,
        "skate_threshold": threshold,
    }
