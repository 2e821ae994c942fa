"""Length: Curve. A clip made to walk a given arc length, to the curve's end.

The motion's *distance along its path* (``measure``) must match the target arc length
``L``. The clip is rebuilt as lead-in, ``N`` loops, lead-out (``core.cycle``), with
``N`` chosen from the distances of those parts along the source's path:
``D(N) = D_in + N D_loop + D_out``. What whole loops cannot match is absorbed by a
uniform time warp ``w = L / D(N)`` within ``1 +- max_warp``: the motion is resampled to
``w`` times as many frames (``core.retime``; played faster, a run takes the speed-up in
its flights, ``core.pacing``) and its ground travel stretched by about the
same factor, so it walks as fast as the source, in ``w`` times longer strides, and on
the last frame it is at distance ``L``: the path point at the curve's end. Longer
strides are taken where no foot touches down or lifts off (``core.stride``: a uniform
stretch slides those feet, which Lock Feet does not pin); shorter ones uniformly, about
the start. A clip that starts or ends standing still does so (the stop is resampled,
not moved across the ground).

Choosing the loop and ``N``: of ``N = 1`` (the source, warped) and the clip's loop
(``core.loop.find_loop``) with the ``N`` that needs the least warp, the one within the
warp that costs least: its seam error (none for ``N = 1``) plus ``WARP_COST |log w|``
(the warp stretches every stride) plus ``SPEED_COST |log p|``, ``p`` the built walk's
pace (``built_pace``: its median moving speed, each source frame counted as often as it
plays, over the source's; the warp keeps it, so the loops and strides played set it).
When the cheapest walks more than ``PACE_TOLERANCE`` off the clip's pace (a
start-walk-stop whose easiest seam is in its fastest strides: repeated many times, the
loop's pace is the walk's), the loops of any number of gait cycles that walk the target
at the clip's pace are searched (``core.loop.best_windows``) and planned too. Else, to
drop more than one loop can, a longer window of whole strides played no times (``N =
0``: one seam): the least seam error (% of a leg) plus ``WARP_COST |log w|`` and
``SPEED_COST |log p|`` (the strides kept should walk at the clip's pace; a stop kept
does not slow it), the error at most ``MAX_DROP_ERROR``. The searches rank every window
by the mean moving speed (``mean_pace``), their best of each stride count then by the
median.

``measure(track) -> float``: the last frame's distance along the motion's own path,
scene units. The default is the length of the root's ground path smoothed over one
second (``path_distances``). Pass the pipeline's own measure (``fitted_measure``: the
fitted curve and ``core.solve.bind``'s progress on it) and the last frame lands on
the curve's end: a fit is linear in the points, so stretching the travel uniformly by
``s`` stretches the fitted path and the distances by ``s``; the stride stretch, not
uniform, is measured again and its factor corrected (secant steps, ``STRETCH_PASSES``)
until it measures ``L`` to ``STRETCH_TOLERANCE``.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from .arc_length import ArcLengthTable
from .cycle import build_cycle
from .loop import (
    LOOPS,
    MAX_DROP_ERROR,
    MAX_SEAM_ERROR,
    LoopWindow,
    best_windows,
    find_loop,
    moving_speeds,
)
from .motion import Motion
from .pacing import pace_times
from .progress import PROJECTED, progress_distances
from .retime import retime, uniform_times
from .solve import bind
from .stride import stretch_strides
from .track import RootTrack

MAX_WARP = 0.10  # the uniform time warp stays within 1 +- this
SMOOTH_SECONDS = 1.0  # the default measure smooths the root's ground path over this long
WARP_COST = 30.0  # % of a leg of seam error a window to drop may cost per unit |log warp|
STRETCH_TOLERANCE = 1e-12  # of the target: the stretched motion measures it
STRETCH_PASSES = 6  # secant steps on the stretch at most
SPEED_COST = WARP_COST  # % of a leg per unit |log pace|: a walk sped up reads as strides stretched
PACE_TOLERANCE = 0.05  # the clip's loop repeated may walk this far off the clip's pace

Measure = Callable[[RootTrack], float]
Distances = Callable[[RootTrack], np.ndarray]  # (N,) each frame's distance along the path


@dataclass(frozen=True)
class LengthPlan:
    """The loop, its count and the warp expected (``warp = target / estimate``);
    ``estimate``: the distance ``D(count)`` along the path before the warp (scene
    units); ``target``: the arc length asked for; ``pace``: the built walk's median
    moving speed over the clip's (``built_pace``; the warp keeps it)."""

    loop: LoopWindow
    count: int
    warp: float
    estimate: float
    target: float
    pace: float = 1.0


@dataclass(frozen=True, eq=False)
class CurveLength:
    """A motion made to walk ``target`` along its path.

    ``motion``: the result (bases, contacts, world); ``source_frames`` (M,) float: the
    source frame each output frame plays (fractional: the warp); ``seams`` (S,) the
    output frames that start a loop after a seam; ``loop``, ``count``; ``warp``: output
    duration over the built motion's (> 1: slower, more frames); ``travel_scale``: the
    ground travel's stretch; ``distance``: the built motion's distance along its path
    before the warp and ``target`` (scene units)."""

    motion: Motion
    source_frames: np.ndarray
    seams: np.ndarray
    loop: LoopWindow
    count: int
    warp: float
    travel_scale: float
    distance: float
    target: float


def path_distances(track: RootTrack, fps: float, seconds: float = SMOOTH_SECONDS) -> np.ndarray:
    """(N,) cumulative length of the root's ground path (x, y) smoothed by a centred
    moving average over ``seconds`` (shrinking at the ends), scene units."""
    ground = track.positions[:, :2]
    count = len(ground)
    half = max(1, int(round(0.5 * seconds * fps)))
    index = np.arange(count)
    low, high = np.maximum(index - half, 0), np.minimum(index + half, count - 1)
    width = np.minimum(index - low, high - index)  # symmetric: no lag at the ends
    summed = np.concatenate((np.zeros((1, 2)), np.cumsum(ground, axis=0)))
    smooth = (summed[index + width + 1] - summed[index - width]) / (2 * width + 1)[:, None]
    steps = np.linalg.norm(np.diff(smooth, axis=0), axis=1)
    return np.concatenate(([0.0], np.cumsum(steps)))


def projected_distances(track: RootTrack, curve) -> np.ndarray:
    """(N,) each frame's PROJECTED progress on ``curve`` without the standing hold:
    ``bind(track, curve, PROJECTED).distance`` (``core.progress.progress_distances``)
    without the rest of the binding, scene units. ValueError for a path of zero length."""
    table = ArcLengthTable.for_curve(curve)
    if not table.length > 0.0:
        raise ValueError("the path has zero length: fit with a clip whose root travels")
    return progress_distances(PROJECTED, curve, table, track.positions, track.time_parameter)


def fitted_distances(fit: Callable[[RootTrack], object], fps: float | None,
                     progress: str = "PROJECTED") -> Distances:
    """The pipeline's distances: ``bind(track, fit(track), progress, fps=fps).distance``
    (N,), every frame's progress along the motion's fitted path, scene units (``fit``
    returns the curve; ``fps`` None: PROJECTED without the standing hold, the root's
    own closest point)."""

    def distances(track: RootTrack) -> np.ndarray:
        if fps is None and progress == PROJECTED:
            return projected_distances(track, fit(track))  # the same, unbound
        return bind(track, fit(track), progress, fps=fps).distance

    return distances


def fitted_measure(fit: Callable[[RootTrack], object], fps: float,
                   progress: str = "PROJECTED") -> Measure:
    """The pipeline's measure: ``bind(track, fit(track), progress).distance[-1]``, the
    last frame's progress along the motion's fitted path (``fit`` returns the curve)."""
    distances = fitted_distances(fit, fps, progress)

    def measure(track: RootTrack) -> float:
        return float(distances(track)[-1])

    return measure


_GROUND_PATHS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _ground_path(motion: Motion) -> np.ndarray:
    """``path_distances`` of the motion's root track, found once per motion (a drag plans
    one clip again and again; the array is not written)."""
    distances = _GROUND_PATHS.get(motion)
    if distances is None:
        distances = _GROUND_PATHS[motion] = path_distances(motion.root_track(), motion.fps)
        distances.flags.writeable = False
    return distances


def _parts(motion: Motion, loop: LoopWindow, total: float) -> tuple[float, float, float]:
    """Distances (lead-in, one loop, lead-out) along the source's path, scaled to sum
    to ``total``."""
    s = _ground_path(motion)
    scale = total / s[-1] if s[-1] > 0.0 else 0.0
    return (scale * s[loop.start], scale * (s[loop.stop] - s[loop.start]),
            scale * (s[-1] - s[loop.stop]))


def _best_count(parts: tuple[float, float, float], target: float) -> tuple[int, float]:
    """The count ``N >= 0`` whose ``D(N)`` needs the least warp, and ``D(N)``."""
    lead_in, loop, lead_out = parts
    if loop <= 0.0:
        return 1, lead_in + lead_out
    exact = (target - lead_in - lead_out) / loop
    options = {max(0, int(np.floor(exact))), max(0, int(np.ceil(exact)))}
    count = min(options, key=lambda n: abs(np.log(target / (lead_in + n * loop + lead_out))))
    return count, lead_in + count * loop + lead_out


def plan_length(motion: Motion, target: float, loop: LoopWindow | None = None,
                candidates: list[LoopWindow] | None = None, measure: Measure | None = None,
                max_warp: float = MAX_WARP, max_error: float = MAX_SEAM_ERROR) -> LengthPlan:
    """The loop and count for ``target`` (see the module docstring). ``loop``: the one
    to use (``--cycle A:B``; no other window is tried), else the clip's own
    (``LoopError`` when it has none); ``candidates``: ``loop_candidates(motion)`` when
    already found. ValueError when nothing fits within the warp."""
    plans, loop, total = _plans(motion, target, loop, candidates, measure, max_warp, max_error)
    if plans:
        return plans[0]
    lead_in, _, lead_out = _parts(motion, loop, total)
    if target < lead_in + lead_out:
        raise ValueError(
            f"the curve ({target:.3g} units) is too short for this clip: without its loop "
            f"({loop.describe()}) the clip still walks {lead_in + lead_out:.3g} units, and no "
            f"longer window of whole strides can be dropped within the {100 * max_warp:g}% "
            "time warp: draw a longer curve, or use Length: Clip"
        )
    raise ValueError(
        f"no number of loops ({loop.describe()}) walks {target:.3g} units within the "
        f"{100 * max_warp:g}% time warp"
    )


def length_plans(motion: Motion, target: float, loop: LoopWindow | None = None,
                 candidates: list[LoopWindow] | None = None, measure: Measure | None = None,
                 max_warp: float = MAX_WARP,
                 max_error: float = MAX_SEAM_ERROR) -> list[LengthPlan]:
    """Every plan for ``target`` within the warp, cheapest first (``plan_length``'s is the
    first): the source once (``N = 1``), each count ``N >= 0`` of the loop whose
    estimate ``D(N)`` is within the warp, else (none is, the loop not given and the
    curve shorter than the clip) the window to drop. Empty when nothing fits
    (``plan_length`` says why). For Timing, which may trade a loop for a playback rate."""
    return _plans(motion, target, loop, candidates, measure, max_warp, max_error)[0]


_SPEEDS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


@dataclass(frozen=True, eq=False)
class Speeds:
    """The clip's root speeds for pacing plans: ``speed`` (N,) horizontal, scene units a
    second, and ``moving`` (N,) bool (``core.loop.moving_speeds``); ``sums``, ``counts``
    (N + 1,) their cumulative sums over the moving frames (a standing frame adds 0);
    ``mean`` the clip's mean moving speed, ``median`` its median (its pace)."""

    speed: np.ndarray
    moving: np.ndarray
    sums: np.ndarray
    counts: np.ndarray
    order: np.ndarray  # the moving frames, slowest first
    mean: float
    median: float

    @classmethod
    def of(cls, motion: Motion) -> Speeds:
        """The speeds of ``motion``, found once per motion (a drag plans one clip again
        and again)."""
        table = _SPEEDS.get(motion)
        if table is None:
            table = _SPEEDS[motion] = cls._of(motion)
        return table

    @classmethod
    def _of(cls, motion: Motion) -> Speeds:
        speed, moving = moving_speeds(motion)
        if not moving.any():  # no stride: every frame counts
            moving = np.ones_like(moving)
        frames = np.flatnonzero(moving)
        order = frames[np.argsort(speed[frames], kind="stable")]
        sums = np.concatenate(([0.0], np.cumsum(np.where(moving, speed, 0.0))))
        counts = np.concatenate(([0], np.cumsum(moving)))
        table = cls(speed, moving, sums, counts, order, max(float(sums[-1] / counts[-1]),
                                                            1e-300), 1.0)
        return replace(table, median=max(table.weighted_median(0, 0, 1), 1e-300))

    def weighted_median(self, start: int, stop: int, count: float) -> float:
        """The median moving speed of lead-in ``[0, start)``, ``count`` copies of
        ``[start, stop)`` and the lead-out: each moving frame weighted by how often it
        plays (the lower median)."""
        frames = self.order
        weights = np.where((frames >= start) & (frames < stop), float(count), 1.0)
        total = np.cumsum(weights)
        if not total[-1] > 0.0:
            return float(self.speed[frames[len(frames) // 2]])
        return float(self.speed[frames[np.searchsorted(total, 0.5 * total[-1])]])


def built_pace(speeds: Speeds, start: int, stop: int, count: int) -> float:
    """The built walk's pace: its median moving speed (lead-in ``[0, start)``, ``count``
    loops ``[start, stop)``, lead-out) over the clip's median moving speed (the speed
    issue 14 keeps: the warp stretches time and travel alike and keeps it). 1 for the
    source once (``count = 1``); standing frames count in neither, so a stop kept or
    dropped does not change it."""
    return speeds.weighted_median(start, stop, count) / speeds.median


def mean_pace(speeds: Speeds, start, stop, count) -> np.ndarray:
    """``built_pace`` by the mean moving speed instead of the median, for every window at
    once (arrays broadcast): what the window searches rank by (a median per pair of
    frames would be a sort each)."""
    start, stop, count = np.asarray(start), np.asarray(stop), np.asarray(count)
    sums, counts = speeds.sums, speeds.counts
    travelled = sums[start] + count * (sums[stop] - sums[start]) + sums[-1] - sums[stop]
    frames = counts[start] + count * (counts[stop] - counts[start]) + counts[-1] - counts[stop]
    return travelled / np.maximum(frames, 1) / speeds.mean


def _plans(motion: Motion, target: float, loop: LoopWindow | None,
           candidates: list[LoopWindow] | None, measure: Measure | None, max_warp: float,
           max_error: float) -> tuple[list[LengthPlan], LoopWindow, float]:
    """(``length_plans``, the loop, the source's distance ``measure(source)``)."""
    target = float(target)
    if not (np.isfinite(target) and target > 0.0):
        raise ValueError(f"the curve's length must be positive, got {target}")
    measure = measure or _default_measure(motion.fps)
    total = measure(motion.root_track())
    given = loop is not None
    if loop is None:
        loop = find_loop(motion, max_error, candidates=candidates)
    speeds = Speeds.of(motion)
    plans = [LengthPlan(loop, 1, target / total, total, target)]
    plans += _loop_plans(motion, loop, target, total, max_warp, speeds, exclude=(1,))
    plans = sorted((plan for plan in plans if abs(plan.warp - 1.0) <= max_warp), key=_cost)
    if (not given and plans and plans[0].count > 1
            and abs(np.log(plans[0].pace)) > np.log1p(PACE_TOLERANCE)):
        for paced in _paced_loop(motion, target, total, max_warp, max_error, speeds):
            if (paced.start, paced.stop) != (loop.start, loop.stop):
                plans += [plan for plan in _loop_plans(motion, paced, target, total, max_warp,
                                                       speeds, exclude=(0, 1))
                          if abs(plan.warp - 1.0) <= max_warp]
        plans.sort(key=_cost)
    if not plans and not given and target < total:
        drop = _drop(motion, target, total, max_warp, speeds)
        if drop is not None:
            plans = [drop]
    return plans, loop, total


def _loop_plans(motion: Motion, loop: LoopWindow, target: float, total: float,
                max_warp: float, speeds: Speeds, exclude=()) -> list[LengthPlan]:
    """The plans of ``loop``: the count needing the least warp and every count within
    the warp (not those in ``exclude``), each with its ``built_pace``."""
    parts = _parts(motion, loop, total)
    counts = [_best_count(parts, target)] + _counts_within(parts, target, max_warp)
    plans, seen = [], set(exclude)
    for count, estimate in counts:
        if count in seen:
            continue
        seen.add(count)
        pace = built_pace(speeds, loop.start, loop.stop, count)
        plans.append(LengthPlan(loop, count, target / estimate, estimate, target, pace))
    return plans


def _counts_within(parts: tuple[float, float, float], target: float,
                   max_warp: float) -> list[tuple[int, float]]:
    """Every count ``N >= 0`` whose ``D(N)`` is within the warp of ``target``, with
    ``D(N)``."""
    lead_in, loop, lead_out = parts
    if loop <= 0.0:
        return []
    low = (target / (1.0 + max_warp) - lead_in - lead_out) / loop
    high = (target / (1.0 - max_warp) - lead_in - lead_out) / loop
    counts = range(max(0, int(np.ceil(low))), max(0, int(np.floor(high))) + 1)
    return [(n, lead_in + n * loop + lead_out) for n in counts]


def pace_cost(pace: float) -> float:
    """``SPEED_COST`` per unit ``|log pace|``, % of a leg."""
    return SPEED_COST * abs(float(np.log(max(pace, 1e-300))))


def _cost(plan: LengthPlan) -> float:
    """What a plan costs, in % of a leg: its loop's seam error (none when the clip plays
    once, as it is) plus ``WARP_COST`` per unit ``|log warp|`` (the warp stretches every
    stride) plus ``pace_cost`` of its built pace (repeated or dropped strides walk
    faster or slower than the clip)."""
    seam = 0.0 if plan.count == 1 else plan.loop.error_pct
    return seam + WARP_COST * abs(float(np.log(plan.warp))) + pace_cost(plan.pace)


def _scaled_distances(motion: Motion, total: float) -> np.ndarray:
    """``path_distances`` of the source scaled to end at ``total``."""
    s = path_distances(motion.root_track(), motion.fps)
    return s * (total / s[-1]) if s[-1] > 0.0 else s


def _paced_loop(motion: Motion, target: float, total: float, max_warp: float,
                max_error: float, speeds: Speeds) -> list[LoopWindow]:
    """The loop (any number of gait cycles, ``core.loop.LOOPS``) that repeated to
    ``target`` costs least: its seam error plus ``WARP_COST`` per unit ``|log warp|``
    and ``pace_cost`` of the built walk, with the count (2 or more) that needs the least
    warp, per stride count (``core.loop.best_windows``; the search ranks by the mean
    moving speed, the plans then by the median), those within ``max_error``. For a
    clip whose best
    loop walks off the clip's pace (a start-walk-stop whose easiest seam is in its
    fastest strides): repeated many times, the loop's pace is the walk's."""
    s = _scaled_distances(motion, total)

    def penalty(starts: np.ndarray, stops: np.ndarray) -> np.ndarray:
        lead_in = s[starts][:, None]
        lead_out = s[-1] - s[stops][None, :]
        one = s[stops][None, :] - lead_in
        safe = np.where(one > 0.0, one, 1.0)
        low = np.maximum(np.floor((target - lead_in - lead_out) / safe), 0.0)
        warps = [np.abs(np.log(target / np.maximum(lead_in + n * one + lead_out, 1e-300)))
                 for n in (low, low + 1.0)]
        count = np.where(warps[0] <= warps[1], low, low + 1.0)
        warp = np.minimum(*warps)
        pace = mean_pace(speeds, starts[:, None], stops[None, :], count)
        cost = WARP_COST * warp + SPEED_COST * np.abs(np.log(np.maximum(pace, 1e-300)))
        allowed = (one > 0.0) & (count >= 2) & (warp <= np.log1p(max_warp))
        return np.where(allowed, cost, np.inf)

    return [window for window in best_windows(motion, penalty, kind=LOOPS)
            if not window.problem(max_error)]


def _drop(motion: Motion, target: float, total: float, max_warp: float,
          speeds: Speeds) -> LengthPlan | None:
    """The window of whole strides to drop (``N = 0``) for ``target``: the least seam
    error plus ``WARP_COST`` per unit of ``|log warp|`` and ``pace_cost`` of the rest's
    pace (dropping the fast strides of a clip would slow it down; a stop kept does not),
    its error at most ``MAX_DROP_ERROR``. The search ranks by ``mean_pace``, its best
    window of each stride count then by the plan's cost (``built_pace``, the median)."""
    s = _scaled_distances(motion, total)

    def penalty(starts: np.ndarray, stops: np.ndarray) -> np.ndarray:
        kept = s[starts][:, None] + (s[-1] - s[stops])[None, :]
        pace = mean_pace(speeds, starts[:, None], stops[None, :], 0)
        warp = np.abs(np.log(target / np.maximum(kept, 1e-300)))
        cost = WARP_COST * warp + SPEED_COST * np.abs(np.log(np.maximum(pace, 1e-300)))
        return np.where(warp <= np.log1p(max_warp), cost, np.inf)

    plans = []
    for window in best_windows(motion, penalty):  # one per stride count
        kept = s[window.start] + s[-1] - s[window.stop]
        warp = target / kept
        if window.error_pct > MAX_DROP_ERROR or abs(warp - 1.0) > max_warp:
            continue  # (the refinement can move the warp out: rare, one frame)
        plans.append(LengthPlan(window, 0, warp, kept, target,
                                built_pace(speeds, window.start, window.stop, 0)))
    return min(plans, key=_cost, default=None)


def _default_measure(fps: float) -> Measure:
    """The length of the root's smoothed ground path (``path_distances``)."""
    return lambda track: float(path_distances(track, fps)[-1])


def source_times(source: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Source frames played at built-motion ``times``: interpolated between consecutive
    source frames, the nearer one across a seam."""
    low = np.minimum(np.floor(times).astype(np.int64), len(source) - 2)
    t = times - low
    step = source[low + 1] - source[low]
    return np.where(step == 1.0, source[low] + t, np.where(t < 0.5, source[low], source[low + 1]))


def _whole_frames(frames: int, warp: float, max_warp: float) -> float:
    """``warp`` rounded to a whole number of output frames, the rounding kept within
    ``1 +- max_warp``."""
    span = frames - 1
    count = round(span * warp)
    low, high = int(np.ceil(span * (1.0 - max_warp))), int(np.floor(span * (1.0 + max_warp)))
    return min(max(count, low), high) / span if span > 0 else 1.0


def _stretched_to(motion: Motion, target: float, measure: Measure) -> tuple[float, Motion]:
    """(``s``, ``core.stride.stretch_strides(motion, s)``) that measures ``target``: ``s =
    target / measure(motion)`` (exact for the uniform stretch, a measure linear in the
    travel), then secant steps on ``s`` while the stride stretch, which is not uniform,
    measures off by more than ``STRETCH_TOLERANCE`` of the target."""
    unstretched = measure(motion.root_track())
    scale = target / unstretched
    result = stretch_strides(motion, scale)
    got = measure(result.root_track())
    previous = (1.0, unstretched)
    for _ in range(STRETCH_PASSES):
        if abs(got - target) <= STRETCH_TOLERANCE * target:
            break
        slope = (got - previous[1]) / (scale - previous[0]) if scale != previous[0] else 0.0
        previous = (scale, got)
        scale = scale * target / got if not slope > 0.0 else scale + (target - got) / slope
        result = stretch_strides(motion, scale)
        got = measure(result.root_track())
    return scale, result


def fit_length(motion: Motion, target: float, loop: LoopWindow | None = None,
               candidates: list[LoopWindow] | None = None, measure: Measure | None = None,
               max_warp: float = MAX_WARP, max_error: float = MAX_SEAM_ERROR) -> CurveLength:
    """``motion`` rebuilt to walk ``target`` (scene units) along its path, ending there
    on its last frame (see the module docstring and ``plan_length``)."""
    measure = measure or _default_measure(motion.fps)
    plan = plan_length(motion, target, loop, candidates, measure, max_warp, max_error)
    count = plan.count
    tried: dict[int, tuple] = {}
    for _ in range(3):  # the estimate is close; a neighbouring count when it was not
        built = build_cycle(motion, plan.loop, count)
        distance = measure(built.motion.root_track())
        tried[count] = (built, distance)
        warp = target / distance
        if abs(warp - 1.0) <= max_warp:
            break
        count = count + 1 if warp > 1.0 else count - 1
        if count < 0 or count in tried:
            break
    count, (built, distance) = min(tried.items(),
                                   key=lambda item: abs(np.log(target / item[1][1])))
    warp = target / distance
    if abs(warp - 1.0) > max_warp:
        raise ValueError(
            f"the loop ({plan.loop.describe()}) walks {distance:.3g} units in {count} loop(s), "
            f"a time warp of {warp:.3f} for {target:.3g} units: beyond 1 +- {max_warp:g}"
        )
    times = uniform_times(len(built.motion), _whole_frames(len(built.motion), warp, max_warp))
    rates = np.full(len(times), (len(built.motion) - 1) / (len(times) - 1))
    times, _ = pace_times(times, rates, built.motion, np.array([0, len(times) - 1]))
    warped = retime(built.motion, times)
    scale, result = _stretched_to(warped, target, measure)
    return CurveLength(
        motion=result,
        source_frames=source_times(built.source_frames, times),
        seams=np.searchsorted(times, built.seams),
        loop=plan.loop,
        count=count,
        warp=(len(times) - 1) / (len(built.motion) - 1),
        travel_scale=scale,
        distance=distance,
        target=float(target),
    )
