"""Timing along the path: arrive at marks on given frames, at a speed the animator keys.

A *mark* is a distance along the curve (scene units; ``END``: the curve's end) and a
whole scene frame: on that frame the character's progress along its path (the
pipeline's distance: ``core.solve.bind``'s on the motion's fitted path, which
``core.solve.solve`` puts on the curve, so the root's closest point on the curve) is
the mark's distance.

The motion played: with Length: Curve, lead-in, ``N`` loops and lead-out (every plan of
``core.length.length_plans``: the source once, each count within the stride stretch, a
window dropped), its ground travel stretched by ``w = L / D(N)`` to walk the curve's
length ``L`` (a longer stride taken where no foot touches down or lifts off,
``core.stride``: ``stride_share(w)``, a whole number of ``STRIDE_STEP``, in the strides,
the rest uniform about the first frame); with Length: Clip the clip as it is (its own
distance ``D``). Its distances ``s(t)`` along its path (``distances``: the pipeline's,
``closest_distances``, or by default the smoothed ground path) give each mark's source
time ``T_k``: the earliest that reaches ``d_k`` (in a stop: the time in it
the source's pace comes to; the curve's end: the last frame, so a final stop plays out).

The time warp (``core.warp``) through ``(f_k, T_k)`` plays, on output frame ``i``, at
the rate ``v_i m_i`` (source frames per output frame): ``v`` the speed (the global
factor times the per-frame speed curve, the last sample held), ``m`` the marks'
multiplier, a level per segment between marks eased over ``EASE_SECONDS`` either side
of each mark (no rate step) and ``1 / w`` after the last mark (the source's speed, as
Length: Curve walks). A run played faster than its own rate is then paced
(``core.pacing``: its planted frames slower, its flights faster, every output frame of a
mark on its time, so every segment keeps its mean rate). Poses are resampled by slerp
and contacts carried (``core.retime``). The warped (and paced) motion's distances are
measured again and the marks' aims corrected until every mark is met (``MEET_TOLERANCE``
of the curve's length); a correction that pushes a rate out of the range is halved back
towards the last measured aims (``MEET_BACKTRACKS`` times at most).

The clip plays within ``MIN_RATE``-``MAX_RATE`` of its own rate: every segment's mean
playback rate (speed and level; eased, each level at its segment's mean speed) must lie
in that range; a speed curve shapes the rate within a segment as the animator keyed it.
Of the plans, the one whose levels fit and that costs least: its own cost
(``core.length``: seam error, ``WARP_COST`` per unit ``|log w|`` and the pace's cost,
``core.length.pace_cost``: a loop repeated walks the clip's pace) plus ``RATE_COST``
per unit ``|log m|`` over the marks' frames (a loop fewer and longer strides can save a
faster playback), of the plans whose stretch carries no stop of the clip across a mark
(``carries_a_stand``: the stretch moves a stop along the curve by ``(w - 1)`` times its
distance; past a mark, the mark would be met by walking on where the clip stands and
standing where it walks, not by the clip's pace; all plans when every one's does). When
no plan fits, ``TimingError`` names the mark and the speed it would need, and the frames
where it could be (the eases beside its segment counted: ``_ease_deficits``).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from numbers import Integral, Real

import numpy as np

from .cycle import CycledMotion, build_cycle
from .length import (
    MAX_WARP,
    WARP_COST,
    Distances,
    length_plans,
    pace_cost,
    path_distances,
    plan_length,
    projected_distances,
    source_times,
)
from .loop import MAX_SEAM_ERROR, LoopWindow
from .memo import array_digest, recalled_for, remembered, remembered_for
from .motion import Motion
from .pacing import pace_times
from .progress import standing_runs
from .retime import (
    carried_contacts,
    kept_retimed_bases,
    played_bases,
    played_root,
    retime,
    retimed_bases,
    scale_travel,
)
from .rotations import quat_from_linear
from .skeleton import closure, inverse_similarity, world_transforms
from .solve import BindStats, bind_stats
from .stride import carried_weights, free_frames, stretched_path
from .track import RootTrack
from .warp import Warp, segment_speeds, speed_samples, time_warp

MIN_RATE = 0.75  # the clip plays at least this x its own rate between marks
MAX_RATE = 1.0 / 0.75  # and at most this (1.33x)
EASE_SECONDS = 0.5  # the rate eases from one level to the next over +- this at a mark
RATE_COST = 15.0  # % of a leg of seam error worth a playback rate off the source's by e
MAX_STRETCH = 20.0  # the output is at most this x the motion's frames (a tiny speed)
MEET_ITERATIONS = 5  # measure-and-correct passes that meet the marks
MEET_BACKTRACKS = 4  # halvings of a correction that pushed a rate out of the range
MEET_TOLERANCE = 1e-4  # of the curve's length: a mark met
BUILDS_KEPT = 4  # built motions a BuildCache keeps (a curve's length asks for 1-3 counts)
STRIDE_STEP = 0.01  # the longer strides' share of a stretch is a whole number of these
END = math.inf  # a mark's distance: the curve's end (Length: Clip: the clip's own end)
CURVE, CLIP = "CURVE", "CLIP"  # Length


class TimingError(ValueError):
    """Marks or a speed that cannot be met. ``mark``: the mark at fault (a ``Mark``) or
    None; ``rate``: the playback rate it would need (x the clip's), or None."""

    def __init__(self, message: str, mark: Mark | None = None, rate: float | None = None):
        super().__init__(message)
        self.mark = mark
        self.rate = rate


@dataclass(frozen=True)
class Mark:
    """A distance along the curve (scene units, ``END`` for the curve's end) to be at on
    a whole scene ``frame``."""

    distance: float
    frame: int

    @classmethod
    def end(cls, frame: int) -> Mark:
        """The curve's end on ``frame`` (``--end-frame``)."""
        return cls(END, frame)

    @property
    def is_end(self) -> bool:
        return self.distance == END

    def describe(self) -> str:
        place = "the curve's end" if self.is_end else f"{self.distance:.3g} units"
        return f"the mark at {place} on frame {self.frame}"


@dataclass(frozen=True, eq=False)
class TimedMotion:
    """A motion made to meet marks at a speed.

    ``motion``: the result (bases, contacts carried, world), its frame ``i`` the scene's
    ``first_frame + i``, played from ``built`` (the lead-in, loops and lead-out before the
    warp) when first asked for; ``root`` its motion joint alone and ``basis_at`` its bases
    on some frames, without playing the rest; ``source_frames`` (M,): the source frame each
    output frame plays (fractional; across a seam the nearer); ``times`` (M,): the time of
    the built motion (lead-in, loops, lead-out) it plays; ``rates`` (M,): the playback rate,
    built frames per output frame; ``marks``: the marks met, in frame order, distances
    resolved (the end's is the curve's length, or the clip's with Length: Clip);
    ``mark_times`` (K,) their built times; ``mark_distances`` (K,) the distances the output
    reaches on their frames (the ``distances`` measure); ``levels`` (K,) the marks'
    multiplier per segment; ``demanded`` (K,) the speed each segment asks of the clip, x its
    own (its mean playback rate times the stride stretch); ``loop``, ``count``,
    ``travel_scale``: the built motion (``loop`` None with Length: Clip); ``length``;
    ``reached``: the motion plays to its end (False: the speed stopped it short)."""

    built: Motion
    source_frames: np.ndarray
    times: np.ndarray
    rates: np.ndarray
    marks: tuple[Mark, ...]
    mark_times: np.ndarray
    mark_distances: np.ndarray
    levels: np.ndarray
    demanded: np.ndarray
    first_frame: int
    loop: LoopWindow | None
    count: int
    travel_scale: float
    length: str
    reached: bool
    played: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    track: RootTrack | None = field(default=None, repr=False)  # the root track measured
    track_scale: float = 1.0  # its measures times this are the result's (scale_free)
    stride_scale: float = 1.0  # of travel_scale, the part taken in longer strides
    stride_free: np.ndarray | None = field(default=None, repr=False)  # the build's free frames

    def __len__(self) -> int:
        return len(self.times)

    @property
    def end_frame(self) -> int:
        """The scene frame of the output's last frame."""
        return self.first_frame + len(self) - 1

    @cached_property
    def motion(self) -> Motion:
        """The whole result: ``built`` played at ``times``, its travel stretched."""
        return _play(self.built, self.times, self.travel_scale, self.stride_scale,
                     self.stride_free)

    @cached_property
    def root(self) -> tuple[np.ndarray, np.ndarray]:
        """The result's motion joint: world transforms (M, 4, 4) and parent frames (M, 4,
        4) (``core.retime.played_root``, ``played`` when the timing kept it: the same as
        ``motion``'s, to rounding)."""
        if self.played is not None:
            return self.played
        return _played_root(self.built, self.times, self.travel_scale, self.stride_scale,
                            self.stride_free)

    @cached_property
    def contacts(self) -> tuple[np.ndarray, ...]:
        """``motion.contacts`` (each leg's, carried from the build) without playing it:
        carried once (the lock's plan and window read them several times a step)."""
        return carried_contacts(self.built, self.times)

    def played_joints(self, joints, frames: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
        """``motion.basis`` and ``motion.world`` (M, J, 4, 4) on ``joints``, the motion
        joint and their ancestors alone (the other joints' bases the identity, their
        world transforms zero): what Lock Feet reads of its legs, without playing the
        rest of the skeleton. ``frames`` (K,): those output frames alone (K rows)."""
        built = self.built
        skeleton, joint = built.skeleton, built.motion_joint
        needed = closure(skeleton, [*joints, joint])
        window = frames is not None  # a drag step's window: its play kept (small)
        frames = np.arange(len(self)) if frames is None else np.asarray(frames)
        basis = np.zeros((len(frames), skeleton.joint_count, 4, 4))
        basis[:, :] = np.eye(4)
        play = kept_retimed_bases if window else retimed_bases
        basis[:, needed] = play(built, self.times[frames], needed)
        basis[:, joint] = self.motion_basis(frames, basis[:, joint])
        world = np.zeros_like(basis)
        for index, matrices in world_transforms(skeleton, basis, built.object_matrix,
                                                needed).items():
            world[:, index] = matrices
        return basis, world

    def motion_basis(self, frames: np.ndarray, played: np.ndarray) -> np.ndarray:
        """The motion joint's bases (K, 4, 4) on output ``frames`` (K,), ``played`` its
        bases the build plays there (``retimed_bases``): those, or with the travel
        stretched, the stretched root's in its parent frames (``root``)."""
        if self.travel_scale == 1.0 and self.stride_scale == 1.0:
            return played
        root, parents = self.root
        return inverse_similarity(parents[frames]) @ root[frames]

    def basis_at(self, keys: np.ndarray) -> np.ndarray:
        """The result's bases (K, J, 4, 4) on output frames ``keys``: ``motion.basis[keys]``
        without playing the other frames."""
        if self.stride_scale == 1.0:
            return played_bases(self.built, self.times, self.travel_scale, keys)
        keys = np.asarray(keys, dtype=np.int64).reshape(-1)
        bases = retimed_bases(self.built, self.times[keys])
        root, parents = self.root
        bases[:, self.built.motion_joint] = inverse_similarity(parents[keys]) @ root[keys]
        return bases


@dataclass(frozen=True, eq=False)
class _Build:
    """A motion to warp: ``motion`` (unstretched), its ``source_frames``, ``distances``
    (N,) along its path, the stretch ``scale`` that walks the length, its ``cost``."""

    motion: Motion
    source_frames: np.ndarray
    distances: np.ndarray
    scale: float
    cost: float
    loop: LoopWindow | None
    count: int


@dataclass(frozen=True, eq=False)
class _Choice:
    """A build timed: its warp (None when refused), ``problem`` (a TimingError) and how
    far out of range (``excess``, log units), ``cost``, the ease ``width`` used."""

    build: _Build
    warp: Warp | None
    mark_times: np.ndarray
    averages: np.ndarray
    problem: TimingError | None
    excess: float
    cost: float
    width: float


class BuildCache:
    """What the timing of one motion computes that does not depend on the curve, kept
    across calls (a drag re-times the same motion on every step): the built motions
    (lead-in, ``N`` loops, lead-out: ``core.cycle.build_cycle``) per loop window and
    count, and per root track (memoized by its frames, positions and rotations: the
    source's, each build's, each pass of the warp met again) the distances measured on
    it. ``fit_timing`` gives the same result with it as without; one cache serves one
    motion and one measure: ``fit`` (the pipeline's, ``closest_distances``: the fitted
    path is kept too, ``fitted``) or ``distances``. It keeps the last ``builds`` built
    motions (each every joint on every frame) and the last ``size`` tracks, fits and
    measures.

    ``scale_free``: the measure stretches with the travel (a track whose ground travel is
    stretched by ``f`` about its first frame measures ``f`` times the distances; the
    longer strides, ``stride_share``, are played before and measured, the uniform rest
    multiplies): true of
    ``closest_distances`` with a fit linear in the points that lays the path on the floor
    (``core.timing_path.timing_fit`` without Follow Height: the projection is horizontal)
    and of the smoothed ground path. The warp's passes then measure the motion played but
    not stretched, and multiply: once per playing, whatever the stretch (on a drag the
    curve's length changes the stretch on every step, the frame count only now and
    then)."""

    def __init__(self, motion: Motion, fit: Callable[[RootTrack], object] | None = None,
                 distances: Distances | None = None, size: int = 16,
                 scale_free: bool = False, builds: int = BUILDS_KEPT):
        if (fit is None) == (distances is None):
            raise ValueError("a build cache measures with a fit or with distances")
        self.motion = motion
        self.scale_free = bool(scale_free)
        self._fit = fit
        self._measure = distances
        self._size = size  # root tracks, fits, measures: a few arrays of M frames each
        self._builds = builds  # built motions: every bone on every frame, kept fewer
        self._cycles: OrderedDict[tuple, tuple] = OrderedDict()
        self._fits: OrderedDict[bytes, object] = OrderedDict()
        self._played: OrderedDict[tuple, tuple] = OrderedDict()
        self._free: OrderedDict[int, tuple] = OrderedDict()
        self._stats: OrderedDict[tuple, BindStats] = OrderedDict()
        self._distances: OrderedDict[bytes, np.ndarray] = OrderedDict()
        self._digests: OrderedDict[int, tuple] = OrderedDict()  # played tracks' digests

    def cycle(self, loop: LoopWindow, count: int) -> tuple[CycledMotion, np.ndarray]:
        """``build_cycle(motion, loop, count)`` and its distances (N,), built once."""
        key = (loop.start, loop.stop, loop.transform.tobytes(), int(count))

        def make():
            built = build_cycle(self.motion, loop, count)
            return built, self.distances(built.motion.root_track())

        built, distances = remembered(self._cycles, key, self._builds, make)
        return built, distances.copy()

    def played(self, motion: Motion, times: np.ndarray, stride: float = 1.0,
               free: np.ndarray | None = None):
        """``_played_track(motion, times, stride, stride, free)``: the motion joint of
        ``motion`` (a build) played at ``times``, its strides ``stride`` times as long
        (``free``: its free frames) and not stretched further, and its root track, played
        once per times and stride."""
        key = (id(motion), array_digest(times, dtype=float), float(stride))

        def make():
            played, track = _played_track(motion, times, stride, stride, free)
            remembered_for(self._digests, track, self._size, lambda: _digest(track))
            return motion, (played, track)

        return remembered(self._played, key, self._size, make)[1]

    def digest(self, track: RootTrack) -> bytes:
        """The digest the fits and measures are kept by: hashed once for a track
        ``played`` made (served again as it is on every step of a drag, never written),
        else hashed now."""
        kept = recalled_for(self._digests, track)
        return _digest(track) if kept is None else kept

    def free(self, motion: Motion) -> np.ndarray:
        """``core.stride.free_frames(motion)`` of a build, found once."""
        return remembered(self._free, id(motion), self._builds,
                           lambda: (motion, free_frames(motion)))[1]

    def fitted(self, track: RootTrack):
        """``fit(track)``, fitted once per track."""
        if self._fit is None:
            raise ValueError("this build cache measures without a fit")
        return remembered(self._fits, self.digest(track), self._size,
                          lambda: self._fit(track))

    def bind_stats(self, track: RootTrack, fps: float | None) -> BindStats:
        """``core.solve.bind_stats`` of ``track`` on its fit at its distances (what a
        PROJECTED ``bind`` measures before binding the frames), once per track."""
        return remembered(self._stats, (self.digest(track), fps), self._size,
                           lambda: bind_stats(track, self.fitted(track),
                                              self.distances(track), fps))

    def distances(self, track: RootTrack) -> np.ndarray:
        """The measure's distances (N,) of ``track`` (``closest_distances`` of the fit),
        measured once per track."""
        if self._fit is not None:
            measured = remembered(self._distances, self.digest(track), self._size,
                                   lambda: projected_distances(track, self.fitted(track)))
        else:
            measured = remembered(self._distances, self.digest(track), self._size,
                                   lambda: self._measure(track))
        return measured.copy()


def _digest(track: RootTrack) -> bytes:
    return array_digest(track.frames, track.positions, track.rotations, dtype=float)


def _is_whole(value) -> bool:
    if isinstance(value, bool):
        return False
    if isinstance(value, Integral):
        return True
    return isinstance(value, Real) and math.isfinite(value) and float(value).is_integer()


def check_marks(marks, first_frame: int, curve_length: float) -> tuple[Mark, ...]:
    """``marks`` (``Mark`` or ``(distance, frame)`` pairs, any order) checked and in frame
    order, distances within ``tol`` of the curve's end made ``END``; a mark at distance
    0 on the first frame (where the clip starts) dropped. TimingError for a frame that is
    not whole or before the clip's first, two marks on one frame, a distance below 0 or
    beyond the curve, or a later mark not further along the curve."""
    if not _is_whole(first_frame):
        raise TimingError(f"the clip's first frame must be a whole number, got {first_frame!r}")
    first = int(first_frame)
    tol = _end_tolerance(curve_length)
    checked = []
    for index, given in enumerate(marks, start=1):
        mark = given if isinstance(given, Mark) else Mark(*given)
        if not _is_whole(mark.frame):
            raise TimingError(f"mark {index}: its frame must be a whole number, got "
                              f"{mark.frame!r}")
        distance = mark.distance
        if isinstance(distance, bool) or not isinstance(distance, Real) or math.isnan(distance):
            raise TimingError(f"mark {index}: its distance must be a number, got {distance!r}")
        mark = Mark(float(distance), int(mark.frame))
        if mark.frame < first:
            raise TimingError(f"{mark.describe()} is before the clip's first frame ({first})",
                              mark)
        if mark.distance < 0.0:
            raise TimingError(f"{mark.describe()}: a distance along the curve is 0 or more",
                              mark)
        if not mark.is_end and mark.distance > curve_length + tol:
            raise TimingError(f"{mark.describe()} is beyond the curve's end "
                              f"({curve_length:.3g} units)", mark)
        if not mark.is_end and mark.distance >= curve_length - tol:
            mark = Mark.end(mark.frame)
        if mark.frame == first:
            if mark.distance <= tol:
                continue  # where the clip starts anyway
            raise TimingError(f"{mark.describe()} is on the clip's first frame, where the "
                              "character is at the curve's start", mark)
        checked.append(mark)
    checked.sort(key=lambda m: m.frame)
    for before, after in zip(checked, checked[1:]):
        if before.frame == after.frame:
            raise TimingError(f"two marks on frame {after.frame}", after)
        if after.distance <= before.distance:
            raise TimingError(
                f"{after.describe()} comes after {before.describe()} but is not further "
                "along the curve: later marks lie further on (the character walks on)", after)
    return tuple(checked)


def _end_tolerance(length: float) -> float:
    return 1e-6 * max(float(length), 1e-300)


def check_speed(speed: float, speed_curve=None) -> np.ndarray:
    """The speed per output frame: the global factor ``speed`` (> 0) times the
    per-frame ``speed_curve`` samples (>= 0, not all 0; None: 1), as an array (a
    scalar array without a curve). TimingError otherwise."""
    if isinstance(speed, bool) or not isinstance(speed, Real) or not (
            math.isfinite(speed) and speed > 0.0):
        raise TimingError(f"the speed must be a number above 0, got {speed!r}")
    if speed_curve is None:
        return np.asarray(float(speed))
    curve = np.asarray(speed_curve, dtype=float)
    if curve.ndim != 1 or not len(curve):
        raise TimingError("the speed curve must be one sample per output frame (a list)")
    bad = np.flatnonzero(~np.isfinite(curve) | (curve < 0.0))
    if len(bad):
        raise TimingError(f"the speed curve must be 0 or more: frame {int(bad[0])} (from the "
                          f"first) has {curve[bad[0]]!r}")
    if not np.any(curve > 0.0):
        raise TimingError("the speed curve is 0 everywhere: the clip would never play")
    return float(speed) * curve


def _builds(motion: Motion, target: float, length: str, loop: LoopWindow | None,
            candidates, distances: Distances, max_warp: float,
            max_error: float, cache: BuildCache | None = None) -> list[_Build]:
    """The motions to choose from (module docstring); built once with a ``cache``."""
    if length == CLIP:
        s = distances(motion.root_track())
        return [_Build(motion, np.arange(len(motion), dtype=float), s, 1.0, 0.0, None, 1)]

    def measure(track) -> float:
        return float(distances(track)[-1])

    plans = length_plans(motion, target, loop, candidates, measure, max_warp, max_error)
    if not plans:
        plan_length(motion, target, loop, candidates, measure, max_warp, max_error)  # raises
    builds = []
    for plan in plans:
        if cache is None:
            built = build_cycle(motion, plan.loop, plan.count)
            s = distances(built.motion.root_track())
        else:
            built, s = cache.cycle(plan.loop, plan.count)
        scale = target / s[-1]
        if abs(scale - 1.0) > max_warp:
            continue  # the estimate was off: this count walks beyond the stretch
        seam = 0.0 if plan.count == 1 else plan.loop.error_pct
        cost = seam + WARP_COST * abs(math.log(scale)) + pace_cost(plan.pace)
        builds.append(_Build(built.motion, built.source_frames, s, float(scale), cost,
                             plan.loop, plan.count))
    if not builds:
        raise ValueError(f"no loop count of the plans ({plans[0].loop.describe()}) walks "
                         f"{target:.3g} units within the {100 * max_warp:g}% stride stretch")
    return builds


def mark_times(distances: np.ndarray, aims: np.ndarray, frames: np.ndarray,
               speed: np.ndarray, base: float, ends_on_last: bool) -> np.ndarray:
    """(K,) the source times of the marks: the earliest time the running maximum of
    ``distances`` (N,) reaches each aim (linear between frames); in a stop (the
    distance held), the time the source's pace (``base`` times the speed) comes to from
    the mark before, within the stop; the end mark at the last frame."""
    running = np.maximum.accumulate(np.asarray(distances, dtype=float))
    last = len(running) - 1
    aims = np.asarray(aims, dtype=float)
    after = np.clip(np.searchsorted(running, aims, side="left"), 1, last)
    rise = running[after] - running[after - 1]
    arrive = np.where(rise > 0.0, after - 1 + (aims - running[after - 1])
                      / np.where(rise > 0.0, rise, 1.0), after)
    arrive = np.clip(np.where(aims <= running[0], 0.0, arrive), 0.0, last)
    below = np.clip(np.searchsorted(running, aims, side="right") - 1, 0, last - 1)
    climb = running[below + 1] - running[below]
    leave = np.where(climb > 0.0, below + np.clip((aims - running[below])
                                                  / np.where(climb > 0.0, climb, 1.0), 0, 1),
                     below)
    leave = np.clip(np.maximum(leave, arrive), 0.0, last)
    paced = base * segment_speeds(frames, speed) if len(frames) else np.zeros(0)
    times = np.empty(len(aims))
    previous = 0.0
    for k in range(len(aims)):  # one per mark (a stop's choice depends on the one before)
        previous = times[k] = min(max(previous + paced[k], arrive[k]), leave[k])
    if ends_on_last and len(times):
        times[-1] = float(last)
    return times


def _schedule(build: _Build, marks: tuple[Mark, ...], aims: np.ndarray, first: int,
              speed: np.ndarray, fps: float, rate_range: tuple[float, float],
              ease_seconds: float, scale: float | None = None) -> _Choice:
    """The warp of ``build`` through the marks aimed at ``aims`` (built distances), or
    the problem (module docstring). A segment's rate is its mean playback rate (the
    speed included): the speed curve shapes the rate within it, the marks set its mean."""
    scale = build.scale if scale is None else scale
    frames = np.array([m.frame - first for m in marks], dtype=np.int64)
    ends_on_last = bool(marks) and marks[-1].is_end
    end_time = float(len(build.motion) - 1)
    samples = speed_samples(speed, max(speed.size, int(frames[-1]) + 1 if len(frames) else 1))
    times = mark_times(build.distances * scale, aims, frames, samples, 1.0 / scale,
                       ends_on_last)
    spans = np.diff(np.concatenate(([0.0], frames.astype(float))))
    averages = np.diff(np.concatenate(([0.0], times))) / spans
    low, high = rate_range
    excess = _excess(averages, low, high)
    if np.any(excess > 0.0):
        at = int(np.argmax(excess > 0.0))  # the first mark out of range
        problem = _refusal(marks, at, averages[at], times, frames, first, scale,
                           build.distances * scale, fps, rate_range,
                           _ease_deficits(at, averages, ends_on_last, scale, rate_range,
                                          ease_seconds * fps))
        return _Choice(build, None, times, averages, problem, float(excess.max()), np.inf,
                       0.0)
    width = ease_seconds * fps
    mean_speed = segment_speeds(frames, samples) / spans if len(frames) else np.zeros(0)
    if np.any(mean_speed <= 0.0):
        at = int(np.argmax(mean_speed <= 0.0))
        raise TimingError(f"{marks[at].describe()} cannot be met: the speed is 0 all the way "
                          "to it", marks[at])
    for _ in range(4):  # a narrower ease when the eased rate leaves the range
        warp = time_warp(frames, times, speed, end_time, 1.0 / scale, ends_on_last, width,
                         _max_frames(build, speed))
        rates = warp.levels * mean_speed  # each segment's level at its mean speed
        spill = _excess(rates, low, high)
        if not len(spill) or spill.max() <= 0.0:
            break
        width *= 0.5
    else:
        at = int(np.argmax(spill > 0.0))
        problem = _refusal(marks, at, rates[at], times, frames, first, scale,
                           build.distances * scale, fps, rate_range,
                           _ease_deficits(at, rates, ends_on_last, scale, rate_range,
                                          ease_seconds * fps))
        return _Choice(build, None, times, averages, problem, float(spill.max()), np.inf,
                       width)
    rate_cost = (RATE_COST * float(np.sum(spans * np.abs(np.log(rates))) / spans.sum())
                 if len(frames) else 0.0)
    return _Choice(build, warp, times, averages, None, 0.0, build.cost + rate_cost, width)


def _choose(builds: list[_Build], marks: tuple[Mark, ...], targets: np.ndarray, first: int,
            speed: np.ndarray, fps: float, rate_range: tuple[float, float],
            ease_seconds: float) -> _Choice:
    """Of the builds' warps, the one that fits and costs least (module docstring), or
    the refusal of the one nearest to fitting. Without marks a warp costs its build's
    cost alone: the builds are tried cheapest first and the first that fits is it."""
    def schedule(build: _Build) -> _Choice:
        return _schedule(build, marks, targets, first, speed, fps, rate_range, ease_seconds)

    if not marks:
        for build in sorted(builds, key=lambda b: b.cost):  # stable: min's pick on ties
            choice = schedule(build)
            if choice.problem is None:
                return choice
    choices = [schedule(b) for b in builds]
    fitting = [c for c in choices if c.problem is None]
    if not fitting:
        raise min(choices, key=lambda c: c.excess).problem
    return min(fitting, key=lambda c: c.cost)


def carries_a_stand(build: _Build, stands: list[tuple[int, int]], aims: np.ndarray) -> bool:
    """Whether the build's travel stretch carries a stand of the clip across a mark: a
    run of source frames ``stands`` (start, stop) played by the build whose distances
    along its path, ``[a, b]`` unstretched (the running maximum: a stand's path point may
    creep where the fitted path folds back), all lie before a mark's distance in ``aims``
    and, stretched by ``w``, all after it (``b < d < w a``), or the other way round (``w b
    < d < a``). A stand dropped with its window is not carried."""
    if build.scale == 1.0 or not stands or not len(aims):
        return False
    running = np.maximum.accumulate(np.asarray(build.distances, dtype=float))
    played = np.asarray(build.source_frames)
    for start, stop in stands:  # a few runs per clip
        inside = np.flatnonzero((played >= start) & (played < stop))
        if not len(inside):
            continue
        low, high = running[inside[0]], running[inside[-1]]
        ahead = (aims > high) & (aims < build.scale * low)
        behind = (aims < low) & (aims > build.scale * high)
        if np.any(ahead | behind):
            return True
    return False


def _keeping_stands(builds: list[_Build], motion: Motion, aims: np.ndarray) -> list[_Build]:
    """The builds whose stretch carries no stand of the clip across a mark at ``aims``
    (``carries_a_stand``; the stands: ``core.progress.standing_runs`` of the root, its
    height about a leg), or all of them when every build's does (the curve's length
    leaves no other stretch). Where the clip stops is part of the motion: a stretch that
    moves the stop past a mark meets the mark by walking on where the clip stands (and
    standing where it walks), not by its pace."""
    if not len(aims) or len(builds) < 2:
        return builds
    track = motion.root_track()
    stands = standing_runs(track.positions, motion.fps, motion.leg_length)
    kept = [build for build in builds if not carries_a_stand(build, stands, aims)]
    return kept or builds


def _excess(rates: np.ndarray, low: float, high: float) -> np.ndarray:
    """How far (log units) each rate lies outside ``[low, high]`` (0 inside)."""
    rates = np.asarray(rates, dtype=float)
    with np.errstate(divide="ignore"):
        logs = np.log(np.maximum(rates, 0.0))
    return np.maximum(np.maximum(math.log(low) - logs, logs - math.log(high)), 0.0)


def _max_frames(build: _Build, speed: np.ndarray) -> int:
    return int(MAX_STRETCH * len(build.motion)) + speed.size


EASE_SHARE = 3.0 / 16.0  # of a half-width: the integral of smoothstep over half its ease


def _ease_deficits(index: int, rates: np.ndarray, ends_on_last: bool, scale: float,
                   rate_range: tuple[float, float], width: float) -> tuple[float, float]:
    """The built frames the eases beside segment ``index`` would take from it played at
    the range's top and at its bottom, between its neighbours' ``rates`` (K,) (after the
    last mark the source's ``1 / scale``, unless the last mark is the end), with the
    narrowest ease ``_schedule`` tries (``width / 8``): a rate step ``c' - c`` across a
    mark moves ``EASE_SHARE * half * (c' - c)`` built frames from one side of it to the
    other (``core.warp``'s smoothstep), so a segment at ``c`` between slower ones loses
    ``EASE_SHARE * half * ((c - before) + (c - after))``."""
    half = width / 8.0
    before = rates[index - 1] if index > 0 else None
    after = rates[index + 1] if index + 1 < len(rates) else (None if ends_on_last
                                                              else 1.0 / scale)

    def taken(level: float) -> float:
        sides = [level - rate for rate in (before, after) if rate is not None]
        return EASE_SHARE * half * float(sum(sides))

    low, high = rate_range
    return taken(high), taken(low)


def _refusal(marks: tuple[Mark, ...], index: int, rate: float, times: np.ndarray,
             frames: np.ndarray, first: int, scale: float, distances: np.ndarray, fps: float,
             rate_range: tuple[float, float],
             deficits: tuple[float, float] = (0.0, 0.0)) -> TimingError:
    """The TimingError of mark ``index``, which needs the mean playback ``rate``; its
    segment would lose ``deficits`` built frames to the eases beside it at the range's
    top and bottom (``_ease_deficits``: the frames it suggests count them)."""
    mark = marks[index]
    low, high = rate_range
    start = 0 if index == 0 else int(frames[index - 1])
    before = (f"the start (frame {first})" if index == 0 else marks[index - 1].describe())
    span = times[index] - (0.0 if index == 0 else times[index - 1])
    reached = np.interp([times[index - 1] if index else 0.0, times[index]],
                        np.arange(len(distances)), np.maximum.accumulate(distances))
    walked = float(reached[1] - reached[0])
    seconds = (frames[index] - start) / fps
    soonest = start + first + int(math.ceil((span + deficits[0]) / high))
    latest = start + first + int(math.floor((span + deficits[1]) / low))
    where = (f"; the mark could be on frames {soonest}-{latest}"
             if span > 0.0 and soonest <= latest else "")
    bound = high if rate > high else low
    digits = next((d for d in range(2, 7) if f"{rate:.{d}f}" != f"{bound:.{d}f}"), 6)
    message = (  # the rate with the digits that tell it from the range's edge
        f"{mark.describe()} cannot be met: from {before} it is {walked:.3g} units in "
        f"{seconds:.2f} s ({walked / max(seconds, 1e-300):.3g} units/s): the clip would play "
        f"at {rate:.{digits}f}x its rate ({rate * scale:.{digits}f}x its speed), beyond "
        f"{low:.2f}-{high:.2f}x{where}"
    )
    return TimingError(message, mark, float(rate))


def _resolved(marks: tuple[Mark, ...], end_distance: float) -> np.ndarray:
    """(K,) the marks' distances, the end's ``end_distance``."""
    return np.array([end_distance if m.is_end else m.distance for m in marks], dtype=float)


def fit_timing(motion: Motion, curve_length: float, marks=(), *, first_frame: int = 0,
               speed: float = 1.0, speed_curve=None, length: str = CURVE,
               loop: LoopWindow | None = None, candidates: list[LoopWindow] | None = None,
               distances: Distances | None = None, max_warp: float = MAX_WARP,
               max_error: float = MAX_SEAM_ERROR,
               rate_range: tuple[float, float] = (MIN_RATE, MAX_RATE),
               ease_seconds: float = EASE_SECONDS,
               cache: BuildCache | None = None) -> TimedMotion:
    """``motion`` timed to meet ``marks`` along a curve of arc length ``curve_length``
    (scene units), its first frame the scene's ``first_frame`` (see the module
    docstring). ``speed``: the global factor; ``speed_curve``: samples per output frame
    (a keyed Speed property evaluated from ``first_frame`` on; the last one held);
    ``length``: ``CURVE`` (walk the curve to its end, loops added or dropped) or
    ``CLIP`` (the clip's own distance); ``loop``, ``candidates``: as
    ``core.length.plan_length``; ``distances``: the pipeline's measure
    (``closest_distances``), else the smoothed ground path; ``cache``: a ``BuildCache``
    of ``motion`` (its measure then stands for ``distances``), the same result, the
    parts that do not depend on the curve built once.
    TimingError for bad marks or speeds, and marks the rate range cannot meet;
    ValueError (``core.length``) when the curve cannot be walked at all."""
    if length not in (CURVE, CLIP):
        raise ValueError(f"unknown length {length!r}: use {CURVE} or {CLIP}")
    if isinstance(curve_length, bool) or not isinstance(curve_length, Real) or not (
            math.isfinite(curve_length) and curve_length > 0.0):
        raise ValueError(f"the curve's length must be positive, got {curve_length!r}")
    curve_length = float(curve_length)
    v = check_speed(speed, speed_curve)
    marks = check_marks(marks, first_frame, curve_length)
    first = int(first_frame)
    if cache is not None:
        if cache.motion is not motion:
            raise ValueError("the build cache is another motion's")
        distances = cache.distances
    distances = distances or _ground_distances(motion.fps)
    builds = _builds(motion, curve_length, length, loop, candidates, distances, max_warp,
                     max_error, cache)
    if length == CLIP:
        walked = float(builds[0].distances[-1])
        tol = _end_tolerance(walked)
        for mark in marks:
            if not mark.is_end and mark.distance > walked + tol:
                raise TimingError(
                    f"{mark.describe()} is beyond the {walked:.3g} units the clip walks "
                    "(Length: Clip): use Length: Curve to walk the curve to its end", mark)
        end_distance = walked
    else:
        end_distance = curve_length
    targets = _resolved(marks, end_distance)
    if length == CURVE:
        builds = _keeping_stands(builds, motion, targets[[not m.is_end for m in marks]])
    choice = _choose(builds, marks, targets, first, v, motion.fps, rate_range, ease_seconds)
    return _meet(choice, marks, targets, first, v, distances, curve_length, length,
                 rate_range, motion.fps, cache)


def closest_distances(fit: Callable[[RootTrack], object]) -> Distances:
    """The pipeline's distances to meet marks by: per frame, the arc length of the
    root's closest point on the motion's fitted path (``fit(track)`` returns it;
    ``core.length.fitted_distances`` with PROJECTED progress and no standing hold,
    which holds the path point while the root sways about it). ``core.solve`` puts that
    point on the curve's point at the same arc length, so the root's closest point on
    the curve is there (to the path frame's turn over the root's sideways offset)."""
    return lambda track: projected_distances(track, fit(track))


def _ground_distances(fps: float) -> Distances:
    return lambda track: path_distances(track, fps)


def _meet(choice: _Choice, marks: tuple[Mark, ...], targets: np.ndarray, first: int,
          speed: np.ndarray, distances: Distances, curve_length: float, length: str,
          rate_range: tuple[float, float], fps: float,
          cache: BuildCache | None = None) -> TimedMotion:
    """The chosen warp, measured and corrected until the marks are met (a scale-free
    ``cache``: the measure stretches with the travel)."""
    scale_free = cache is not None and cache.scale_free
    build = choice.build
    frames = np.array([m.frame - first for m in marks], dtype=np.int64)
    aims, scale = targets.copy(), build.scale
    stride, moved = stride_share(build.scale) if length == CURVE else 1.0, False

    def free_of(stride: float) -> np.ndarray | None:
        if stride == 1.0:
            return None
        return cache.free(build.motion) if cache is not None else free_frames(build.motion)

    free = free_of(stride)
    tolerance = MEET_TOLERANCE * curve_length
    ends = np.array([m.is_end for m in marks], dtype=bool)
    best, previous = None, None
    measured = backtracks = 0
    while measured < MEET_ITERATIONS:
        if measured == 0:
            timed = choice  # the first pass: the choice's own warp (its aims, its stretch)
        else:
            timed = _schedule(build, marks, aims, first, speed, fps, rate_range,
                              choice.width / fps, scale)
        if timed.problem is not None:  # a correction pushed a rate out of the range
            if best is None:
                raise timed.problem
            if previous is None or backtracks == MEET_BACKTRACKS:
                break  # the marks are met as closely as the passes within it did
            aims, backtracks = 0.5 * (aims + previous[0]), backtracks + 1  # half the step
            continue
        measured += 1
        paced = pace_times(timed.warp.times, timed.warp.rates, build.motion,
                           np.concatenate(([0], frames, [len(timed.warp.times) - 1])))
        if scale_free:  # measured with the strides alone (the same for every stretch)
            played, track = cache.played(build.motion, paced[0], stride, free)
            got = (scale / stride) * distances(track)
            played = (played, scale / stride)  # stretched once chosen (the best pass)
        else:
            played, track = _played_track(build.motion, paced[0], scale, stride, free)
            got = distances(track)
        errors = np.where(ends, 0.0, targets - got[frames])
        end_error = curve_length - got[-1] if length == CURVE else 0.0
        worst = max(np.abs(errors).max(initial=0.0), abs(end_error))
        if best is None or worst < best[0]:
            best = (worst, timed, paced, got, scale, played, track, stride, free)
        if worst <= tolerance:
            break
        aims, previous = _corrected(aims, errors, got[frames], previous, tolerance), (
            aims, got[frames])
        if length == CURVE:
            scale *= curve_length / got[-1]
            if not moved and stride_share(scale) != stride:  # the stretch left its step:
                stride, moved = stride_share(scale), True  # its share follows, once
                free = free_of(stride)
    _, timed, (played_times, played_rates), got, scale, played, track, stride, free = best
    if scale_free:
        played = _stretched(*played)
    warp, times = timed.warp, timed.mark_times
    spans = np.diff(np.concatenate(([0.0], frames.astype(float))))
    demanded = scale * np.diff(np.concatenate(([0.0], times))) / spans
    return TimedMotion(
        built=build.motion,
        source_frames=source_times(build.source_frames, played_times),
        times=played_times,
        rates=played_rates,
        marks=tuple(Mark(float(d), m.frame) for d, m in zip(targets, marks)),
        mark_times=times,
        mark_distances=got[frames] if len(frames) else np.zeros(0),
        levels=warp.levels,
        demanded=demanded,
        first_frame=first,
        loop=build.loop,
        count=build.count,
        travel_scale=scale,
        length=length,
        reached=warp.reached,
        played=played,
        track=track,
        track_scale=scale / stride if scale_free else 1.0,
        stride_scale=stride,
        stride_free=free,
    )


def _corrected(aims: np.ndarray, errors: np.ndarray, reached: np.ndarray,
               previous: tuple[np.ndarray, np.ndarray] | None, tolerance: float) -> np.ndarray:
    """The marks' next aims: a secant step per mark, ``aim + error / slope``, the slope
    ``d reached / d aim`` from the last two passes (clipped to 1/4-4; 1 on the first
    pass or where the aim did not move). A plain ``aim + error`` overshoots where a
    mark's distance answers its aim by more or less than 1 (a neighbouring mark's rate,
    a stop), and the passes then swing about the mark instead of closing on it."""
    slope = np.ones_like(aims)
    if previous is not None:
        moved = aims - previous[0]
        answered = reached - previous[1]
        known = np.abs(moved) > 0.1 * tolerance
        slope[known] = np.clip(answered[known] / moved[known], 0.25, 4.0)
    return aims + errors / slope


def stride_share(scale: float) -> float:
    """The part ``k`` of a travel stretch ``scale`` taken in longer strides
    (``core.stride``: the extra travel on the steps where no foot touches down or lifts
    off), the rest ``scale / k`` a uniform stretch about the first frame: ``scale``
    rounded to a whole number of ``STRIDE_STEP`` above 1, 1 for ``scale`` below 1 + half
    of it (a shorter stride is uniform). Fixed while the stretch moves within a step (a
    drag; the marks' passes, which move it to the next step once at most), the measure
    of the strides is then stretched by ``scale / k``, a similarity
    (``BuildCache.scale_free``: measured once per playing and share), and the uniform
    rest slides a free foot by at most half a step of the travel."""
    scale = float(scale)
    if not scale > 1.0:
        return 1.0
    return 1.0 + STRIDE_STEP * round((scale - 1.0) / STRIDE_STEP)


def _played_root(motion: Motion, times: np.ndarray, scale: float, stride: float = 1.0,
                 free: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``played_root(motion, times, scale)`` with the strides ``stride`` times as long
    (``core.stride.stretched_path``, the weights of the build's free frames ``free``
    carried to ``times``) and the rest of the stretch, ``scale / stride``, uniform about
    output frame 0."""
    if stride == 1.0 or free is None:
        return played_root(motion, times, scale)
    world, frames = played_root(motion, np.asarray(times, dtype=float), 1.0)
    world[:, :2, 3] = stretched_path(world[:, :2, 3], carried_weights(free, times), stride)
    return _stretched((world, frames), scale / stride)


def _played_track(motion: Motion, times: np.ndarray, scale: float, stride: float = 1.0,
                  free: np.ndarray | None = None):
    """``_played_root`` of ``_play(motion, times, scale, stride, free)`` (its motion joint
    alone played) and its root track."""
    _check_frames(times)
    played = _played_root(motion, times, scale, stride, free)
    world = played[0]
    return played, RootTrack(np.arange(len(times), dtype=float), world[:, :3, 3],
                             quat_from_linear(world[:, :3, :3]))


def _stretched(played: tuple[np.ndarray, np.ndarray],
               scale: float) -> tuple[np.ndarray, np.ndarray]:
    """``played_root``'s arrays with the travel stretched by ``scale`` about frame 0."""
    world, frames = played
    if scale == 1.0:
        return world, frames
    world = world.copy()
    start = world[0, :2, 3].copy()
    world[:, :2, 3] = start + float(scale) * (world[:, :2, 3] - start)
    return world, frames


def _check_frames(times: np.ndarray) -> None:
    if len(times) < 3:
        raise TimingError(f"the timing leaves {len(times)} frame(s): at least 3 are needed "
                          "(a later end frame)")


def _play(motion: Motion, times: np.ndarray, scale: float, stride: float = 1.0,
          free: np.ndarray | None = None) -> Motion:
    """``motion`` played at ``times``, its ground travel stretched by ``scale``, the part
    ``stride`` of it in longer strides (``_played_root``)."""
    _check_frames(times)
    played = retime(motion, times)
    if stride == 1.0 or free is None:
        return played if scale == 1.0 else scale_travel(played, scale)
    world, frames = _played_root(motion, times, scale, stride, free)
    basis = played.basis.copy()
    basis[:, motion.motion_joint] = inverse_similarity(frames) @ world
    return Motion(played.skeleton, basis, played.object_matrix, played.motion_joint,
                  played.fps, played.legs, played.contacts)
