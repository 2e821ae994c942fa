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
(the warp stretches every stride). Else, to drop more than one loop can, a longer
window of whole strides played no times (``N = 0``: one seam, ``core.loop.best_window``):
the least seam error (% of a leg) plus ``WARP_COST |log w|`` and the pace's cost (the
strides kept should walk at the clip's pace), the error at most ``MAX_DROP_ERROR``.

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

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .arc_length import ArcLengthTable
from .cycle import build_cycle
from .loop import (
    MAX_DROP_ERROR,
    MAX_SEAM_ERROR,
    PACE_COST,
    LoopWindow,
    best_window,
    find_loop,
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

Measure = Callable[[RootTrack], float]
Distances = Callable[[RootTrack], np.ndarray]  # (N,) each frame's distance along the path


@dataclass(frozen=True)
class LengthPlan:
    """The loop, its count and the warp expected (``warp = target / estimate``);
    ``estimate``: the distance ``D(count)`` along the path before the warp (scene
    units); ``target``: the arc length asked for."""

    loop: LoopWindow
    count: int
    warp: float
    estimate: float
    target: float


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


def _parts(motion: Motion, loop: LoopWindow, total: float) -> tuple[float, float, float]:
    """Distances (lead-in, one loop, lead-out) along the source's path, scaled to sum
    to ``total``."""
    s = path_distances(motion.root_track(), motion.fps)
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
    parts = _parts(motion, loop, total)
    plans = [LengthPlan(loop, 1, target / total, total, target)]
    count, estimate = _best_count(parts, target)
    plans.append(LengthPlan(loop, count, target / estimate, estimate, target))
    plans += [LengthPlan(loop, n, target / d, d, target) for n, d in _counts_within(
        parts, target, max_warp) if n not in (1, count)]
    plans = sorted((plan for plan in plans if abs(plan.warp - 1.0) <= max_warp), key=_cost)
    if not plans and not given and target < total:
        drop = _drop(motion, target, total, max_warp)
        if drop is not None:
            plans = [drop]
    return plans, loop, total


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


def _cost(plan: LengthPlan) -> float:
    """What a plan costs, in % of a leg: its loop's seam error (none when the clip plays
    once, as it is) plus ``WARP_COST`` per unit ``|log warp|`` (the warp stretches every
    stride)."""
    seam = 0.0 if plan.count == 1 else plan.loop.error_pct
    return seam + WARP_COST * abs(float(np.log(plan.warp)))


def _drop(motion: Motion, target: float, total: float, max_warp: float) -> LengthPlan | None:
    """The window of whole strides to drop (``N = 0``) for ``target``: the least seam
    error plus ``WARP_COST`` per unit of ``|log warp|`` and ``PACE_COST`` per unit of
    ``|log pace|`` (the rest's mean speed over the clip's: dropping the fast strides of
    a clip would slow it down), its error at most ``MAX_DROP_ERROR``."""
    s = path_distances(motion.root_track(), motion.fps)
    s = s * (total / s[-1]) if s[-1] > 0.0 else s
    last = len(s) - 1

    def penalty(starts: np.ndarray, stops: np.ndarray) -> np.ndarray:
        kept = s[starts][:, None] + (s[-1] - s[stops])[None, :]
        frames = starts[:, None] + (last - stops)[None, :]
        pace = kept * last / np.maximum(frames, 1) / max(s[-1], 1e-300)
        warp = np.abs(np.log(target / np.maximum(kept, 1e-300)))
        cost = WARP_COST * warp + PACE_COST * np.abs(np.log(np.maximum(pace, 1e-300)))
        return np.where(warp <= np.log1p(max_warp), cost, np.inf)

    window = best_window(motion, penalty)
    if window is None or window.error_pct > MAX_DROP_ERROR:
        return None
    kept = s[window.start] + s[-1] - s[window.stop]
    warp = target / kept
    if abs(warp - 1.0) > max_warp:  # the refinement moved it out: rare, one frame
        return None
    return LengthPlan(window, 0, warp, kept, target)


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
