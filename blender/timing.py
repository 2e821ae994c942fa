"""Length: Curve, Speed and Marks on a binding: the Blender side of ``core.timing``.

A binding is *timed* when its Length is Curve, it has marks, or its Speed is not 1 or
keyed. Its output is then not the source with the motion bone bent: the source's fitted
frames become a ``core.motion.Motion`` (every bone's bases, at the fit-time object
matrix; cached with the binding, it does not change during a drag), ``fit_timing``
plays it to the curve's length, the marks and the speed (loops added or dropped, a time
warp), the result's root is bound to its own fitted path (``core.timing_path``) and
solved onto the curve, and every bone's keys are written on the scene frames
``first, first + 1, ...`` (the output's frame range grows and shrinks with the curve).

Marks are stored in scene units on the curve as it was last solved (``marks_length``):
a drag stretches them with the curve (the same share of it, on the same frame). A
keyed Speed is read from its F-curve on the armature's action (the output), one sample
a frame from the first frame to its last key (then held).

A failure (a clip with nothing to loop, a mark the rate range cannot meet) raises before
any key is written: the output keeps its last good solve and the binding is Broken with
the message.
"""

from __future__ import annotations

import hashlib
import math
from collections import OrderedDict
from dataclasses import dataclass, field
from functools import cached_property

import bpy
import numpy as np

from ..core import foot_lock, rotations, timed_lock
from ..core.arc_length import ArcLengthTable
from ..core.fit_quality import mean_leg_length
from ..core.loop import LoopError, loop_candidates
from ..core.memo import remembered_for
from ..core.motion import Motion
from ..core.progress import PROJECTED, walking_pace
from ..core.skeleton import (
    ancestors,
    find_feet,
    forward_kinematics,
    local_transforms,
    rest_pose,
)
from ..core.solve import bind, solve, stretched_binding
from ..core.timing import CLIP, CURVE, BuildCache, Mark, fit_timing
from ..core.timing_path import (
    closed_walk,
    stretched_distances,
    timed_root_arrays,
    timing_fit,
)
from ..core.track import RootTrack
from . import binding, io
from . import feet as feet_io

SPEED_PATH = "mocap_path.speed"
MARKER_PREFIX = "mocap_path: "
LENGTH_ITEMS = (
    (CLIP, "Clip", "The clip walks its own distance along the curve, as captured"),
    (CURVE, "Curve", "Loops are added or dropped (and the strides stretched up to 10%) so "
     "the character walks the curve to its end"),
)


@dataclass
class BoneChannels:
    """Which of a bone's channels the source keys: those are the ones written."""

    location: bool
    scale: bool
    euler_reference: np.ndarray | None


@dataclass
class TimingSource:
    """What a timed solve needs from the source (it does not change during a drag)."""

    motion: Motion
    first_frame: int
    candidates: list | None
    loop_error: LoopError | None
    fit: object  # core.timing_path.timing_fit closure
    names: tuple[str, ...]
    channels: dict[str, BoneChannels]
    scales: dict[str, np.ndarray]  # bone -> (N, 3) source scale keys on the fitted frames
    source_slide: list[dict]  # per leg, the source's foot slide in its contacts (the panel)
    cache: BuildCache | None = None  # the builds per loop count and their distances
    root_tracks: OrderedDict = field(default_factory=OrderedDict)  # timed_root_track's
    bound_roots: OrderedDict = field(default_factory=OrderedDict)  # bound_root's


@dataclass(eq=False)
class BoundRoot:
    """The timed root as measured, its travel not stretched (``TimedMotion.track``'s
    positions on the output's frames), bound to its fitted path: ``binding``
    (``core.solve.bind``), the fit ``curve`` and its arc-length ``table``, ``about`` the
    point a stretch of the travel is about (its first position). Bound once per
    measured track and mode: a drag's steps stretch it (``core.solve.stretched_binding``)."""

    binding: object  # core.solve.PathBinding
    curve: object
    table: ArcLengthTable
    about: np.ndarray

    @cached_property
    def path_frames(self) -> np.ndarray:
        """Its path frames (M, 4) on its fitted path: a stretched binding's too."""
        return solve(self.binding, self.curve, table=self.table, on_bound=True).frame_rotations


@dataclass
class TimedEntry:
    """One timed solve: ``key`` what it was built from, ``timed`` (``TimedMotion``),
    ``cached`` the timed root as a ``solver.CachedBinding`` (its frames the output's),
    ``track`` the timed root's track, ``root`` its ``BoundRoot`` and ``factor`` the
    stretch of its travel (``TimedMotion.track_scale``)."""

    key: str
    timed: object
    cached: object
    marks: np.ndarray  # (K,) the marks' distances on the curve as solved
    feet: object = None  # feet.FeetCache of the whole timed motion, once a whole lock made it
    curve_length: float = 0.0  # the curve's arc length, scene units
    track: RootTrack | None = None
    root: BoundRoot | None = None
    factor: float = 1.0
    whole: object = None  # the timed root's PathBinding (stretched), once asked for
    curve_table: tuple = (None, None)  # the curve last asked for and its ArcLengthTable
    walk_end: int | None = None  # a closed curve walked round: the scene end frame solved for
    lock: bool = False  # Lock Feet is on

    def binding(self):
        """The timed root bound to its fitted path: its ``BoundRoot``'s binding stretched
        by ``factor`` (``core.solve.stretched_binding``)."""
        if self.whole is None:
            root = self.root
            self.whole = stretched_binding(root.binding, self.factor, root.about,
                                           root.table.stretched(self.factor))
        return self.whole

    def path_frames(self, keys: np.ndarray | None = None) -> np.ndarray:
        """The timed root's path frames (K, 4) on its own fitted path, on output keys
        ``keys`` (every frame by default): the ``BoundRoot``'s (a stretch keeps them)."""
        frames = self.root.path_frames
        return frames if keys is None else frames[keys]

    def solved(self, curve, keys: np.ndarray | None = None):
        """``solve`` of the timed root on ``curve`` (on output keys ``keys`` alone, when
        given)."""
        table = self.curve_table[1] if self.curve_table[0] is curve else None
        return solve(self.binding(), curve, keys, table=table)


def speed_fcurve(ob):
    """The F-curve keying the binding's Speed (on the armature's action), or None."""
    data = ob.animation_data
    if data is None or data.action is None:
        return None
    bag = io.channelbag(data.action, data.action_slot)
    return bag.fcurves.find(SPEED_PATH) if bag is not None else None


def active(ob) -> bool:
    """Whether the binding is timed (module docstring)."""
    settings = ob.mocap_path
    return (settings.length == CURVE or len(settings.marks) > 0 or settings.speed != 1.0
            or speed_fcurve(ob) is not None)


def speed_of(ob, first_frame: int) -> tuple[float, np.ndarray | None]:
    """``(speed, speed_curve)`` for ``fit_timing``: the Speed's value and no curve, or
    when keyed 1 and its samples on the frames ``first_frame`` to its last key."""
    fcurve = speed_fcurve(ob)
    if fcurve is None or not len(fcurve.keyframe_points):
        return float(ob.mocap_path.speed), None
    last = max(int(math.ceil(io.read_keys(fcurve)[0].max())), first_frame)
    return 1.0, np.array([fcurve.evaluate(frame) for frame in range(first_frame, last + 1)])


def build_source(ob, entry) -> TimingSource:
    """The source's fitted frames as a Motion, its loop candidates and the timing fit."""
    settings = ob.mocap_path
    _action, _slot, bag = binding.source(ob)
    frames = entry.frames[entry.fitted]
    steps = np.diff(frames)
    if not np.allclose(steps, 1.0, atol=1e-4):
        raise io.MotionError(
            f"Length: Curve, marks and Speed need the clip keyed on every frame; "
            f"{settings.fitted_bone!r} is keyed {float(np.median(steps)):g} frames apart "
            "(set Length to Clip, remove the marks and set Speed to 1)")
    skeleton = io.armature_skeleton(ob)
    basis = io.read_all_basis(ob, bag, frames)
    top = np.array(settings.fit_matrix).reshape(4, 4)
    fps = binding.binding_fps(settings)
    bone = settings.fitted_bone
    world = forward_kinematics(skeleton, basis, top)
    legs = _source_legs(ob, skeleton, bone, world)
    motion = Motion(skeleton, basis, top, skeleton.index(bone), fps, legs,
                    _source_contacts(settings, skeleton, legs, frames, world, fps), world)
    try:
        candidates, loop_error = loop_candidates(motion), None
    except LoopError as error:
        candidates, loop_error = None, error
    except ValueError as error:  # no legs
        candidates, loop_error = None, LoopError(f"the clip has nothing to loop: {error}")
    try:
        leg = mean_leg_length(skeleton, bone, rest_pose(skeleton, top))
    except ValueError:  # no legs: the root's height above the floor stands in
        leg = max(float(np.median(motion.world[:, motion.motion_joint, 2, 3]) - top[2, 3]),
                  1e-3)
    channels, scales = {}, {}
    for name in skeleton.names:
        keyed = {fcurve.data_path.rsplit(".", 1)[-1] for fcurve in bag.fcurves
                 if fcurve.data_path.startswith(io.bone_path(name, ""))}
        if not keyed:
            continue
        channels[name] = BoneChannels("location" in keyed, "scale" in keyed,
                                      io.first_euler(bag, name))
        if "scale" in keyed:
            scales[name] = io.scale_values(ob, bag, name, frames)
    source_slide = [feet_io.slide(world, leg_, contact, fps)
                    for leg_, contact in zip(motion.legs, motion.contacts, strict=True)]
    fit = timing_fit(leg, fps, float(top[2, 3]), settings.follow_height,
                     walking_pace(motion.root_track().positions, fps))
    return TimingSource(motion, int(round(frames[0])), candidates, loop_error, fit,
                        skeleton.names, channels, scales, source_slide,
                        BuildCache(motion, fit=fit, scale_free=not settings.follow_height))


def _source_legs(ob, skeleton, bone: str, world: np.ndarray) -> tuple:
    """The legs below the motion bone, as Lock Feet finds them (the Foot Bones setting
    included); none when there are none (nothing will loop). A Foot Bones name not in the
    armature is an error with Lock Feet on, else the legs are found without it."""
    settings = ob.mocap_path
    try:
        return tuple(feet_io.find_legs(ob, skeleton, bone, world, settings))
    except io.MotionError:
        if settings.lock_feet:
            raise
    except ValueError:
        return ()
    top = np.array(settings.fit_matrix).reshape(4, 4)
    try:
        return tuple(find_feet(skeleton, bone, rest_pose(skeleton, top),
                               poses=world[:: max(1, len(world) // 16)]))
    except ValueError:
        return ()


def _source_contacts(settings, skeleton, legs, frames: np.ndarray, world: np.ndarray,
                     fps: float) -> tuple[np.ndarray, ...]:
    """Per leg the (K, 2) contacts on the fitted frames (indices from 0): the binding's
    rows (detected at Fit Path, edited in the Feet panel), or detected when it has
    none."""
    if not legs:
        return ()
    if not len(settings.contacts):
        return tuple(c.intervals for c in foot_lock.detect_leg_contacts(legs, world, fps))
    contacts = []
    for leg in legs:
        ankle = skeleton.names[leg.ankle]
        rows = [(int(np.searchsorted(frames, row.frame_start - 1e-4)),
                 int(np.searchsorted(frames, row.frame_end + 1e-4, side="right")) - 1)
                for row in settings.contacts if row.foot == ankle]
        contacts.append(np.array(sorted(r for r in rows if r[1] >= r[0]),
                                 dtype=np.int64).reshape(-1, 2))
    return tuple(contacts)


def timed_feet(source: TimingSource, timed, path: np.ndarray) -> feet_io.FeetCache:
    """What Lock Feet needs to lock the timed motion (``timed.contacts``: carried through
    the loops and the warp), as ``feet.build`` for the source: the plan of
    ``core.timed_lock`` on the timed motion unbent (its legs and motion bone played alone:
    ``TimedMotion.played_joints``), ``path`` (M, 4) its path frames on its own fitted
    path (``TimedEntry.path_frames``)."""
    built = timed.built
    legs = _timed_legs(timed)
    skeleton, joint = built.skeleton, built.motion_joint
    basis, world = timed.played_joints(timed_lock.leg_joints(legs))
    feet_io.check_leg_scale(skeleton, legs, world)
    contacts = timed.contacts
    plan = timed_lock.timed_plan(timed, world, path)
    leg_names = {j: skeleton.names[j] for leg in legs for j in (leg.hip, leg.knee, leg.ankle)}
    joint_major = np.ascontiguousarray(basis.transpose(1, 0, 2, 3)).transpose(1, 0, 2, 3)
    below = [j for j in plan.joints if j != joint and joint in ancestors(skeleton, j)]
    rows = [[tuple(int(f) for f in row) for row in c] for c in contacts]
    return feet_io.FeetCache(skeleton, list(legs), joint, joint_major, leg_names, {}, plan,
                             rows, built.fps, source.source_slide,
                             local_transforms(skeleton, joint_major, below))


def _timed_legs(timed) -> list:
    legs = list(timed.built.legs)
    if not legs:
        raise io.MotionError("Lock Feet found no legs below the motion bone")
    return legs


def marks_now(settings, curve_length: float) -> np.ndarray:
    """(K, 2) the marks' distances on the curve ``curve_length`` long (stretched from the
    length they were set on) and frames."""
    distances = np.array([mark.distance for mark in settings.marks], dtype=float)
    frames = np.array([mark.frame for mark in settings.marks], dtype=float)
    return np.stack((stretched_distances(distances, settings.marks_length, curve_length),
                     frames), axis=1).reshape(-1, 2)


def walks_to_another_end(ob) -> bool:
    """Whether ``ob`` walks round a closed curve to a scene end frame other than the
    scene's now (the end frame was changed since the solve: re-solve)."""
    from . import solver  # solver imports this module

    entry = solver._cache.get(ob.session_uid)
    timed = getattr(entry, "timed", None)
    return (timed is not None and timed.walk_end is not None
            and timed.walk_end != bpy.context.scene.frame_end)


def _timing_key(ob, curve_length: float, marks: np.ndarray, speed, samples,
                walk_end: int | None = None) -> str:
    settings = ob.mocap_path
    shares = marks[:, 0] / curve_length if curve_length > 0 else marks[:, 0]
    parts = (round(curve_length, 9), np.round(shares, 9).tobytes(), marks[:, 1].tobytes(),
             speed, None if samples is None else np.asarray(samples).tobytes(),
             settings.length, settings.set_scene_end, walk_end)
    return hashlib.sha1(repr(parts).encode()).hexdigest()


def timed_entry(ob, entry, curve) -> TimedEntry:
    """The timed solve for ``curve`` (the cached one while nothing it depends on changed).
    Raises ``TimingError`` / ``ValueError`` (nothing written)."""
    from . import solver  # solver imports this module

    settings = ob.mocap_path
    if entry.timing is None:
        entry.timing = build_source(ob, entry)
    source = entry.timing
    table = ArcLengthTable.for_curve(curve)
    length = table.length
    marks = marks_now(settings, length)
    speed, samples = speed_of(ob, source.first_frame)
    timing_marks = [Mark(float(d), int(f)) for d, f in marks]
    laps = closed_walk(source.motion, curve, settings.length, timing_marks,
                       source.first_frame, bpy.context.scene.frame_end)
    # walked round to the scene's end frame (no end mark): a new end frame re-solves
    walk_end = (laps[2] if laps is not None and not any(m.is_end for m in timing_marks)
                else None)
    key = _timing_key(ob, length, marks, speed, samples, walk_end)
    if entry.timed is not None and entry.timed.key == key:
        entry.timed.curve_table = (curve, table)
        return entry.timed
    if settings.length == CURVE and source.loop_error is not None:
        raise source.loop_error
    if laps is not None:
        timing_marks = laps[1]
    timed = fit_timing(
        source.motion, length if laps is None else laps[0], timing_marks,
        first_frame=source.first_frame, speed=speed, speed_curve=samples,
        length=settings.length, candidates=source.candidates, cache=source.cache)
    world, from_object = timed_root_arrays(timed)
    count = len(timed)
    # the fit and distances the marks were met on: of the root as measured, stretched
    measured = timed.track or RootTrack(np.arange(count, dtype=float), world[:, :3, 3],
                                        rotations.quat_from_linear(world[:, :3, :3]))
    frames = source.first_frame + np.arange(count, dtype=float)
    track = timed_root_track(source, measured, world)
    root = bound_root(source, measured, track, settings.progress, settings.orientation)
    bone = settings.fitted_bone
    cached = solver.CachedBinding(  # its path_binding: TimedEntry.binding (bound lazily)
        key, bone, frames, slice(0, len(frames)), world, from_object,
        source.channels[bone].euler_reference if bone in source.channels else None, None,
        keep_linear=True)
    te = TimedEntry(key, timed, cached, marks[:, 0].copy(), None, length, track, root,
                    timed.track_scale, curve_table=(curve, table), walk_end=walk_end)
    if settings.lock_feet:
        _timed_legs(timed)  # a clip without legs is refused before anything is written
        te.lock = True
    entry.timed = te
    return te


ROOT_TRACKS_KEPT = 4


def timed_root_track(source: TimingSource, measured: RootTrack,
                     world: np.ndarray) -> RootTrack:
    """The timed root's track (M frames from the source's first, ``world``'s positions,
    ``measured``'s rotations): the first made for a ``measured`` track (by identity: a
    scale-free timing serves the same one, never written, on every step of a drag) has
    its rotations normalized and made continuous; the next ones take those and the new
    (stretched) positions (``RootTrack.with_positions``: equal to a new track's)."""
    frames = source.first_frame + np.arange(len(world), dtype=float)
    first = remembered_for(source.root_tracks, measured, ROOT_TRACKS_KEPT,
                           lambda: RootTrack(frames, world[:, :3, 3], measured.rotations))
    if first.frames[0] != frames[0] or len(first.frames) != len(frames):
        return RootTrack(frames, world[:, :3, 3], measured.rotations)
    return first.with_positions(world[:, :3, 3])


def bound_root(source: TimingSource, measured: RootTrack, track: RootTrack,
               progress: str, orientation: str) -> BoundRoot:
    """The ``BoundRoot`` of the timed root ``track`` whose travel is ``measured``'s
    stretched (``TimedMotion.track_scale``; ``measured`` is the root as the timing
    measured it, served again as it is while the times stay): ``measured``'s positions on
    ``track``'s frames bound to their fit with PROJECTED's distances and stats the
    timing measured, once per measured track (by identity) and mode."""

    def make() -> BoundRoot:
        cache, fps = source.cache, source.motion.fps
        fitted = cache.fitted(measured)
        distance = stats = None
        if progress == PROJECTED:
            distance = cache.distances(measured)
            if cache.scale_free:
                stats = cache.bind_stats(measured, fps)
        table = stats.table if stats is not None else ArcLengthTable.for_curve(fitted)
        binding = bind(track.with_positions(measured.positions), fitted, progress=progress,
                       orientation=orientation, fps=fps, distance=distance, stats=stats)
        return BoundRoot(binding, fitted, table, measured.positions[0].copy())

    kept = remembered_for(source.bound_roots, measured, ROOT_TRACKS_KEPT, dict)
    key = (progress, orientation)
    if key not in kept:
        kept[key] = make()
    return kept[key]


def _bases(ob, te: TimedEntry, curve, keys: np.ndarray | None = None):
    """Every bone's bases (K, J, 4, 4) on the output keys ``keys`` (all by default), the
    motion bone's solved on ``curve``, and the ``SolvedMotion`` of those keys."""
    from . import solver

    cached = te.cached
    solved = te.solved(curve, keys)
    keys = np.arange(len(cached.frames)) if keys is None else keys
    world = solver._world_of(cached, solved.rotations, solved.positions, keys)
    basis = te.timed.basis_at(keys)
    basis[:, te.timed.built.motion_joint] = cached.basis_from_armature[keys] @ (
        np.array(ob.matrix_world.inverted()) @ world)
    return basis, solved


def _lock_whole(ob, te: TimedEntry, source: TimingSource, basis: np.ndarray,
                solved) -> list[dict]:
    """Lock Feet on every frame of the timed solve ``basis`` (M, J, 4, 4), in place (the
    legs' hip, knee and ankle, the motion bone where the lock moves it); the locked
    foot slide per leg (``feet.slide``'s figures)."""
    feet = _whole_feet(te, source)
    object_matrix = np.array(ob.matrix_world)
    locked = feet.fitted_basis  # the timed motion's, but for the motion bone's column
    locked[:, feet.motion] = basis[:, feet.motion]
    changes, _report = foot_lock.lock_feet_changes(feet.plan, locked, solved.frame_rotations,
                                                   object_matrix, leg_local=feet.leg_local)
    for joint, (frames, values) in changes.items():
        basis[frames, joint] = values
    return feet_io.locked_slide(feet, locked, changes, object_matrix)


def _whole_feet(te: TimedEntry, source: TimingSource) -> feet_io.FeetCache:
    """The lock's arrays for every frame of the timed motion (made once per timing)."""
    if te.feet is None:
        te.feet = timed_feet(source, te.timed, te.path_frames())
    return te.feet


def _locked_at(ob, te: TimedEntry, curve, key: int) -> np.ndarray:
    """Every bone's bases (J, 4, 4) on output key ``key`` with the feet locked, planned
    and solved on the lock window's span of keys alone (``core.timed_lock``: equal to
    the whole lock on that key, without playing or planning the other frames). What the
    window reads of the timed motion but its stretch (the legs' played bases, their
    contacts, held frames, frames and weights) is kept across a drag's steps
    (``timed_lock.key_window``)."""
    from . import solver

    timed = te.timed
    motion = timed.built.motion_joint
    _timed_legs(timed)
    window = timed_lock.key_window(timed, key, key)
    start = window.start
    span = np.arange(start, window.stop + 1)
    lock = timed_lock.key_window_lock(timed, window, te.path_frames(span))
    solved = te.solved(curve, span)
    motion_world = solver._world_of(te.cached, solved.rotations, solved.positions, span)
    basis = window.basis  # the kept played bases; the motion bone's column set here
    basis[:, motion] = te.cached.basis_from_armature[span] @ (
        np.array(ob.matrix_world.inverted()) @ motion_world)
    changes = foot_lock.lock_window_changes(lock, basis, solved.frame_rotations,
                                            np.array(ob.matrix_world), window.local)
    shown = timed.basis_at(np.array([key]))[0]  # every bone, the lock's and motion's below
    shown[motion] = basis[key - start, motion]
    for joint, (frames, values) in changes.items():
        at = np.flatnonzero(frames == key - start)
        if len(at):
            shown[joint] = values[at[0]]
    return shown


def write_whole(ob, entry, te: TimedEntry, output_bag, curve) -> None:
    """Every bone's keys of the timed solve, on the output's frames (with Lock Feet on,
    the feet locked on every frame, and the panel's slide figures measured)."""
    from . import solver

    source = entry.timing
    basis, solved = _bases(ob, te, curve)
    settings = ob.mocap_path
    if te.lock:
        slide = _lock_whole(ob, te, source, basis, solved)
        solver._store_slide(settings, source.source_slide, slide)
    frames = te.cached.frames
    played = te.timed.source_frames
    writer = entry.writer
    for index, name in enumerate(source.names):
        channels = source.channels.get(name)
        if channels is None:
            continue
        locations, quaternions = io.pose_of_basis(basis[:, index])
        io.write_bone_motion(ob, output_bag, name, frames, locations, quaternions,
                             channels.euler_reference, write_location=channels.location,
                             writer=writer)
        if channels.scale:
            scale = source.scales[name]
            at = np.arange(len(scale))
            for axis in range(3):
                writer.write(output_bag, io.bone_path(name, "scale"), axis, name, frames,
                             np.interp(played, at, scale[:, axis]))
    if not settings.timed_keys:
        settings.timed_keys = True
    if settings.set_scene_end:
        scene = bpy.context.scene
        if scene.frame_end != int(frames[-1]):
            scene.frame_end = int(frames[-1])


def show_live(ob, entry, te: TimedEntry, curve) -> bool:
    """A drag step: the frame on screen of the timed solve put on the pose bones (with
    Lock Feet on, locked), no key written. False (nothing shown) on a subframe or a
    frame outside the output."""
    frame = bpy.context.scene.frame_current_final
    frames = te.cached.frames
    key = frame - frames[0]
    if abs(key - round(key)) > 1e-4 or not 0 <= round(key) < len(frames):
        return False
    key = int(round(key))
    if not te.lock:
        basis = _bases(ob, te, curve, np.array([key]))[0][0]
    else:
        basis = _locked_at(ob, te, curve, key)
    _pose_bones(ob, entry.timing, basis, te.timed.source_frames[key])
    return True


def _pose_bones(ob, source: TimingSource, basis: np.ndarray, played: float) -> None:
    """Every keyed bone's pose channels from its basis (J, 4, 4), scale keys at source
    frame ``played``: one quaternion and one Euler conversion for all bones (per
    rotation mode)."""
    keyed = [(index, name) for index, name in enumerate(source.names)
             if name in source.channels]
    pose = ob.pose.bones
    locations, quaternions = io.pose_of_basis(basis[[index for index, _ in keyed]])
    by_mode: dict[str, list[int]] = {}
    for row, (_index, name) in enumerate(keyed):
        by_mode.setdefault(pose[name].rotation_mode, []).append(row)
    for mode, rows in by_mode.items():
        names = [keyed[row][1] for row in rows]
        if mode == "QUATERNION":
            current = np.array([tuple(pose[name].rotation_quaternion) for name in names])
            q = quaternions[rows]
            values = np.where(np.einsum("ij,ij->i", q, current)[:, None] >= 0.0, q, -q)
            for name, value in zip(names, values, strict=True):
                pose[name].rotation_quaternion = value
            continue
        references = np.array([tuple(pose[name].rotation_euler) for name in names])
        values = rotations.quat_to_euler_near(quaternions[rows], mode, references)
        for name, value in zip(names, values, strict=True):
            pose[name].rotation_euler = value
    for row, (_index, name) in enumerate(keyed):
        channels = source.channels[name]
        pose_bone = pose[name]
        if channels.location:
            pose_bone.location = locations[row]
        if channels.scale:
            scale = source.scales[name]
            pose_bone.scale = [float(np.interp(played, np.arange(len(scale)), scale[:, axis]))
                               for axis in range(3)]


def store_marks(ob, te: TimedEntry, curve_length: float) -> None:
    """The marks' distances as solved (stretched with the curve), for the panel; item
    assignment: no update callback (no re-solve)."""
    settings = ob.mocap_path
    for mark, distance in zip(settings.marks, te.marks.tolist(), strict=True):
        if abs(mark.distance - distance) > 1e-7 * max(1.0, distance):
            mark["distance"] = distance
    if len(settings.marks) and abs(settings.marks_length - curve_length) > 1e-9:
        settings["marks_length"] = curve_length


def resolve(ob, entry, curve, fingerprint: str, drag: bool, live: bool,
            output_bag) -> tuple[str, float, bool] | None:
    """The timed re-solve (``solver.resolve``'s share): ``(fingerprint, path length,
    shown)``, ``shown`` when a drag step put the frame on screen on the pose bones only;
    None on a drag step that changed nothing. Raises before writing anything."""
    te = timed_entry(ob, entry, curve)
    fingerprint = hashlib.sha1((fingerprint + te.key).encode()).hexdigest()
    if drag and fingerprint == entry.last_solved:
        return None
    path_length = te.curve_length
    shown = live and show_live(ob, entry, te, curve)
    if not shown:
        write_whole(ob, entry, te, output_bag, curve)
    store_marks(ob, te, path_length)
    return fingerprint, path_length, shown


def restore_source(ob, output_bag, writer) -> None:
    """The output's bone channels back to the source's keys (the binding is no longer
    timed): the bones' F-curves the source lacks are removed, the others copied."""
    settings = ob.mocap_path
    source = settings.source_action
    source_bag = io.channelbag(source, source.slots.get(settings.source_slot))
    for fcurve in list(output_bag.fcurves):
        if (fcurve.data_path.startswith("pose.bones[")
                and source_bag.fcurves.find(fcurve.data_path, index=fcurve.array_index) is None):
            output_bag.fcurves.remove(fcurve)
    for bone in ob.data.bones:
        io.copy_bone_keys(source_bag, output_bag, bone.name)
    writer.forget()
    settings.timed_keys = False


# --- marks ----------------------------------------------------------------------------


def distance_now(ob) -> float:
    """The character's distance along the curve on the scene's current frame (scene units):
    the arc length of its path point (the solve's parameter), the nearest key's."""
    from . import solver

    solver.resolve(ob)
    entry = solver.cached_binding(ob)
    if active(ob) and entry.timed is not None:
        path_binding, frames = entry.timed.binding(), entry.timed.cached.frames
    else:
        path_binding, frames = entry.path_binding, entry.frames[entry.fitted]
    frame = bpy.context.scene.frame_current
    key = int(np.clip(np.searchsorted(frames, frame - 0.5), 0, len(frames) - 1))
    curve = io.read_curve(ob.mocap_path.curve)
    solved = solve(path_binding, curve, np.array([key]))
    table = ArcLengthTable.for_curve(curve)
    return float(np.clip(table.s_of_u(solved.parameters)[0], 0.0, table.length))


def add_mark(ob) -> None:
    """A mark on the current frame at the character's current distance; re-solved."""
    from . import solver

    settings = ob.mocap_path
    distance = distance_now(ob)
    length = settings.edited_length
    if len(settings.marks) and settings.marks_length > 0.0:
        distance = float(stretched_distances([distance], length, settings.marks_length)[0])
    else:
        settings["marks_length"] = length
    mark = settings.marks.add()
    mark["distance"], mark["frame"] = distance, bpy.context.scene.frame_current
    settings.mark_index = len(settings.marks) - 1
    sync_markers(ob)
    solver.resolve(ob)


def remove_mark(ob, index: int) -> None:
    from . import solver

    settings = ob.mocap_path
    settings.marks.remove(index)
    settings.mark_index = min(settings.mark_index, len(settings.marks) - 1)
    sync_markers(ob)
    solver.resolve(ob)


def _marker_prefix(ob) -> str:
    return f"{MARKER_PREFIX}{ob.name} #"


def sync_markers(ob, scene=None) -> None:
    """The scene's timeline markers of the binding's marks (``mocap_path: ARMATURE #N``),
    one per mark on its frame; others of this armature removed, and those of armatures
    renamed since or without marks. (A marker moved by hand goes back to its mark.)"""
    scene = scene or bpy.context.scene
    prefix = _marker_prefix(ob)
    wanted = {f"{prefix}{number}": mark.frame
              for number, mark in enumerate(ob.mocap_path.marks, start=1)}
    markers = scene.timeline_markers
    for marker in [m for m in markers if m.name.startswith(MARKER_PREFIX)]:
        if marker.name.startswith(prefix):
            stale = marker.name not in wanted
        else:  # another armature's: stale when it was renamed, or its binding went
            owner = bpy.data.objects.get(marker.name[len(MARKER_PREFIX):].rsplit(" #", 1)[0])
            stale = owner is None or owner.type != "ARMATURE" or not len(owner.mocap_path.marks)
        if stale:
            markers.remove(marker)
    have = {m.name: m for m in markers if m.name.startswith(prefix)}
    for name, frame in wanted.items():
        marker = have.get(name)
        if marker is None:
            markers.new(name, frame=frame)
        elif marker.frame != frame:
            marker.frame = frame


def remove_markers(ob) -> None:
    """Every timeline marker of the binding's marks, in every scene."""
    prefix = _marker_prefix(ob)
    for scene in bpy.data.scenes:
        for marker in [m for m in scene.timeline_markers if m.name.startswith(prefix)]:
            scene.timeline_markers.remove(marker)

