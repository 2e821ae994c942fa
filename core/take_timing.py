"""Length: Curve, marks and Speed on a take without Blender: ``blender.timing`` on the core.

A *timing request* (``TimingRequest``: the batch's ``--length``, ``--cycle``, ``--mark``,
``--end-frame``, ``--speed`` and the path file's ``timing`` list) turns the bent clip into
a timed one, as a timed binding does in the add-on: the take's fitted frames become a
``core.motion.Motion`` (every joint's bases at the take's object matrix),
``core.timing.fit_timing`` plays it to the curve's length, the marks and the speed (its
distances the pipeline's: ``closest_distances`` of ``core.timing_path.timing_fit``), the
timed root is bound to its own fitted path and solved onto the curve, and Lock Feet locks
the timed motion's carried contacts (``core.foot_lock``, as ``bench.cycle.follow``).

The output BVH keeps the input's layout (joints, channels, frame time) with a new frame
count: scene frames ``1 .. end_frame``; the timed frames start on the first fitted frame
(``first``), the frames before it (a leading T-pose) hold the first timed pose, as
Blender holds an action's first key. Each row starts from the source row it plays (the
nearest), so every rotation is the Euler triple nearest the file's own there.

Scene numbers a Blender binding stores in float32 (the speed, the marks' distances) are
rounded so here too: both routes time the same request.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from . import bvh
from .arc_length import ArcLengthTable
from .contacts import foot_slide, mask_of
from .foot_lock import lock_feet, path_rotations, with_root_motion
from .length import length_plans, plan_length
from .loop import LoopError, find_loop, loop_candidates
from .motion import Motion
from .progress import walking_pace
from .rotations import quat_from_linear
from .solve import bind, solve, stretched_binding
from .take import Take, stored_curve
from .timed_lock import timed_plan
from .timing import CLIP, CURVE, END, Mark, TimedMotion, closest_distances, fit_timing
from .timing_path import closed_walk, motion_joint_arrays, stretched_curve, timing_fit
from .track import RootTrack


@dataclass(frozen=True)
class TimingRequest:
    """What to time: ``length`` (``CLIP`` or ``CURVE``), the global ``speed`` (> 0),
    ``marks`` ((distance, frame) pairs: scene units along the curve or ``END``, whole
    scene frames) and ``cycle`` (the loop's first and last scene frames, None: found)."""

    length: str = CLIP
    speed: float = 1.0
    marks: tuple[tuple[float, int], ...] = ()
    cycle: tuple[int, int] | None = None

    @property
    def active(self) -> bool:
        """Whether anything is timed (otherwise the clip is bent as it is)."""
        return (self.length == CURVE or bool(self.marks) or self.speed != 1.0
                or self.cycle is not None)

    def stored(self) -> TimingRequest:
        """The speed and the marks' distances as a Blender binding stores them (float32)."""
        marks = tuple((d if d == END else float(np.float32(d)), int(f)) for d, f in self.marks)
        return replace(self, speed=float(np.float32(self.speed)), marks=marks)

    def timing_marks(self) -> list[Mark]:
        return [Mark(float(d), int(f)) for d, f in self.marks]


def cycle_window(motion: Motion, cycle: tuple[int, int], first: int) -> object:
    """The loop ``cycle`` (first and last scene frames, both in the loop) of ``motion``
    whose index 0 is scene frame ``first``, checked (``core.loop.find_loop``'s window):
    ValueError when it lies outside the fitted frames, runs backwards or is no loop."""
    a, b = cycle
    last = first + len(motion) - 1
    if b <= a:
        raise ValueError(f"--cycle {a}:{b}: the loop's last frame must come after its first")
    if a < first or b > last:
        raise ValueError(f"--cycle {a}:{b} lies outside the clip's fitted frames "
                         f"{first}:{last}")
    try:
        return find_loop(motion, window=(a - first, b - first + 1))
    except LoopError as error:
        raise ValueError(f"--cycle {a}:{b}: {error}") from error


def check_cycle(motion: Motion, curve_length: float, loop, fit) -> None:
    """ValueError (``core.length.plan_length``'s message) when no count of the given
    ``loop`` walks ``curve_length`` within the stride stretch: a curve shorter than the
    lead-in and lead-out, say. ``fit``: the timing's path fit (``timing_fit``)."""
    distances = closest_distances(fit)

    def measure(track) -> float:
        return float(distances(track)[-1])

    if not length_plans(motion, curve_length, loop, measure=measure):
        plan_length(motion, curve_length, loop, measure=measure)  # raises, saying why


@dataclass(frozen=True, eq=False)
class TimingSource:
    """The take's fitted frames as a ``Motion`` (index 0 is scene frame ``first``), the
    leg the timing's fit is judged by, and that fit (``timing_fit``)."""

    motion: Motion
    first: int
    fit: object


def timing_source(take: Take, fit, follow_height: bool) -> TimingSource:
    """``blender.timing.build_source`` on a take: every joint's bases on the fitted
    frames, legs and contacts found (none without legs), the skeleton's leg."""
    from .take_fit import leg_length

    rows = fit.fitted
    joints = range(take.skeleton.joint_count)
    basis = np.stack([take.basis(j, rows) for j in joints], axis=1)
    top = take.object_matrix
    try:
        motion = Motion.from_basis(take.skeleton, basis, top, fit.joint, take.fps)
    except ValueError:  # no legs: no contacts (a loop will be refused)
        motion = Motion.from_basis(take.skeleton, basis, top, fit.joint, take.fps, legs=(),
                                   contacts=())
    leg = leg_length(take, fit.joint)
    if leg is None:  # no legs: the root's height above the floor stands in
        leg = max(float(np.median(motion.world[:, motion.motion_joint, 2, 3]) - top[2, 3]),
                  1e-3)
    return TimingSource(motion, fit.first_frame,
                        timing_fit(leg, take.fps, float(top[2, 3]), follow_height,
                                   walking_pace(motion.root_track().positions, take.fps)))


def loop_choice(source: TimingSource, request: TimingRequest, curve_length: float):
    """``(loop, candidates)`` for ``fit_timing``: the ``--cycle`` window checked against the
    curve (``check_cycle``) as the only candidate, else the clip's own candidates; the
    loop search's LoopError when Length: Curve has nothing to loop."""
    motion = source.motion
    if request.cycle is not None:
        loop = cycle_window(motion, request.cycle, source.first)
        check_cycle(motion, curve_length, loop, source.fit)
        return loop, [loop]
    if request.length != CURVE:
        return None, None
    try:
        return None, loop_candidates(motion)
    except ValueError as error:  # LoopError, or no legs
        if isinstance(error, LoopError):
            raise
        raise LoopError(f"the clip has nothing to loop: {error}") from error


@dataclass(frozen=True, eq=False)
class TimedTake:
    """A timed take: ``timed`` (``TimedMotion``), its root's ``binding`` to its own fitted
    path and ``path`` (that curve), the ``solved`` motion on the curve, the bases
    (M, J, 4, 4) ``unlocked`` and ``basis`` (locked with Lock Feet), the motion joint's
    ``world`` (M, 4, 4), the scene frame of row 0 ``first`` and the ``clip`` (BVH)."""

    timed: TimedMotion
    binding: object
    path: object
    solved: object
    unlocked: np.ndarray
    basis: np.ndarray
    world: np.ndarray
    first: int
    clip: bvh.BvhClip

    @property
    def end_frame(self) -> int:
        return self.timed.end_frame


def time_take(take: Take, fit, curve, request: TimingRequest, progress: str,
              orientation: str, lock: bool, follow_height: bool,
              timings: dict[str, float] | None = None) -> TimedTake:
    """``take`` (fitted: ``fit``, a ``TakeFit``) timed by ``request`` and bent onto
    ``curve`` (module docstring). TimingError / LoopError / ValueError with the reason."""
    timings = {} if timings is None else timings
    mark = time.perf_counter()
    request = request.stored()
    source = timing_source(take, fit, follow_height)
    stored = stored_curve(curve)
    length = ArcLengthTable.for_curve(stored).length
    loop, candidates = loop_choice(source, request, length)
    del loop  # the window is the only candidate: fit_timing plans with it as Blender's
    marks = request.timing_marks()
    laps = closed_walk(source.motion, stored, request.length, marks, source.first,
                       int(take.frames[fit.fitted.stop - 1]))  # the fitted range's end
    if laps is not None:  # a closed curve: walked round to the end frame
        length, marks, _ = laps
    timed = fit_timing(source.motion, length, marks,
                       first_frame=source.first, speed=request.speed, length=request.length,
                       candidates=candidates, distances=closest_distances(source.fit))
    motion = timed.motion
    world, _ = motion_joint_arrays(motion)
    frames = source.first + np.arange(len(motion), dtype=float)
    track = RootTrack(frames, world[:, :3, 3], quat_from_linear(world[:, :3, :3]))
    factor = 1.0 if follow_height else timed.travel_scale / timed.stride_scale
    binding, path = timed_root_binding(track, source.fit, factor, progress, orientation,
                                       take.fps)
    solved = solve(binding, stored)
    top = motion.object_matrix
    unlocked = with_root_motion(motion.skeleton, motion.basis, motion.motion_joint,
                                solved.positions, solved.rotations, top)
    timings["solve"] = timings.get("solve", 0.0) + time.perf_counter() - mark
    basis = unlocked
    if lock:
        mark = time.perf_counter()
        if not any(len(c) for c in motion.contacts):
            raise ValueError("no foot contacts found: --feet lock needs planted feet (try "
                             "--foot-bones)")
        plan = timed_plan(timed, motion.world, path_rotations(binding, path))
        basis, _ = lock_feet(plan, unlocked, solved.frame_rotations, top)
        timings["feet"] = time.perf_counter() - mark
    root = _motion_world(motion, basis)
    clip = timed_clip(take.clip, fit.fitted.start, timed.source_frames, basis)
    return TimedTake(timed, binding, path, solved, unlocked, basis, root, source.first, clip)


def timed_root_binding(track: RootTrack, fit, factor: float, progress: str,
                       orientation: str, fps: float) -> tuple[object, object]:
    """The timed root ``track`` bound to its fitted path as a Blender binding binds it
    (``blender.timing.bound_root``): its travel without the uniform stretch ``factor``
    (``TimedMotion.travel_scale / stride_scale``; 1 with Follow Height) bound to its
    fit, then stretched (``core.solve.stretched_binding``: the windows stretch with the
    travel). ``(binding, the stretched fit)``."""
    about = track.positions[0]
    positions = track.positions.copy()
    positions[:, :2] = about[:2] + (positions[:, :2] - about[:2]) / factor
    measured = track.with_positions(positions)
    fitted = fit(measured)
    base = bind(measured, fitted, progress, orientation, fps=fps)
    table = ArcLengthTable.for_curve(fitted).stretched(factor)
    return (stretched_binding(base, factor, about, table),
            stretched_curve(fitted, about, factor))


def _motion_world(motion: Motion, basis: np.ndarray) -> np.ndarray:
    """The motion joint's world (M, 4, 4) of ``basis`` (its parents are the timed
    motion's)."""
    return motion.parent_frames() @ basis[:, motion.motion_joint]


def layout_rows(lead: int, source_frames: np.ndarray, source_count: int) -> np.ndarray:
    """The source row each output row starts from: ``lead`` leading rows the first timed
    row's, then the source frame each timed frame plays (nearest; ``source_frames``
    indices of the fitted frames, which begin at row ``lead``)."""
    played = np.clip(np.rint(source_frames).astype(np.int64) + lead, 0, source_count - 1)
    return np.concatenate((np.full(lead, played[0], dtype=np.int64), played))


def timed_layout(clip: bvh.BvhClip, lead: int, source_frames: np.ndarray) -> bvh.BvhClip:
    """``clip`` with ``lead + len(source_frames)`` rows, each the source row it plays
    (``layout_rows``): the input's layout, the timed frame count."""
    rows = layout_rows(lead, source_frames, clip.num_frames)
    return replace(clip, motion=clip.motion[rows].copy())


def timed_clip(clip: bvh.BvhClip, lead: int, source_frames: np.ndarray,
               basis: np.ndarray) -> bvh.BvhClip:
    """The timed BVH: ``timed_layout`` with every joint's channels set from ``basis``
    (M, J, 4, 4; the take's ``T(position - offset) R``), the lead rows holding row 0."""
    out = timed_layout(clip, lead, source_frames)
    basis = np.concatenate((np.repeat(basis[:1], lead, axis=0), basis), axis=0)
    skeleton = clip.skeleton
    every = np.arange(out.num_frames)
    motion = out.motion.copy()
    for joint in range(skeleton.num_joints):
        if skeleton.rotation_columns(joint):
            rotation = basis[:, joint, :3, :3]
            rotation = rotation / np.linalg.norm(rotation, axis=1, keepdims=True)
            columns, values = bvh.rotation_channel_values(out, joint, rotation, True, every)
            motion[:, columns] = values
        offset = skeleton.offsets[joint]
        for axis, column in skeleton.position_columns(joint):
            motion[:, column] = basis[:, joint, axis, 3] + offset[axis]
    return replace(out, motion=motion)


def timed_slides(world: np.ndarray, legs, contacts, names, fps: float) -> dict:
    """Per foot (ankle ``names[leg.ankle]``): ``core.contacts.foot_slide`` of the world
    (M, J, 4, 4) during the timed motion's carried ``contacts`` (one (K, 2) per leg)."""
    result = {}
    for leg, intervals in zip(legs, contacts, strict=True):
        toe = None if leg.toe is None else world[:, leg.toe, :3, 3]
        mask = mask_of(np.asarray(intervals, dtype=np.int64).reshape(-1, 2), len(world))
        result[names[leg.ankle]] = foot_slide(world[:, leg.ankle, :3, 3], mask,
                                              leg.leg_length, fps, toe_positions=toe)
    return result
