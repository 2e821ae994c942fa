"""Apply a path to a take without Blender: ``blender.solver`` and ``blender.bvh_export`` on
the core alone.

The fitted path of the take is refitted with the path file's settings and the motion
joint bound to it; the edited curve re-solves the fitted frames (``core.solve``), and the
frames outside the fitted range (a leading T-pose) follow the nearest end rigidly:
``W'_f = W'_end W_end^-1 W_f``. Lock Feet then moves the legs (and the motion joint a
little) on the fitted frames. The result is the input clip with only the changed joints'
channels rewritten: the motion joint on every frame, a leg joint on the frames the lock
changed (each rotation the Euler triple nearest the file's own).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from . import bvh, take_feet, take_root
from .foot_lock import path_rotations
from .frames import HEADING
from .progress import PROJECTED
from .rotations import quat_to_matrix
from .skeleton import inverse_similarity
from .solve import PathBinding, SolvedMotion, bind, solve
from .take import Take, stored_curve
from .take_fit import FitSettings, TakeFit, fit_take

ROOT_MOTION, IN_PLACE = "ROOT_MOTION", "IN_PLACE"


@dataclass(frozen=True)
class ApplySettings:
    """How to apply: progress and orientation modes, Lock Feet and its ankle bones, and
    ``root``: "" (the clip as bent), ``ROOT_MOTION`` or ``IN_PLACE`` (``core.take_root``)."""

    progress: str = PROJECTED
    orientation: str = HEADING
    lock_feet: bool = False
    foot_bones: tuple[str, ...] = ()
    root: str = ""


@dataclass
class TakeResult:
    """An applied take: the bent ``clip`` (the input's layout), the ``fit``, ``binding``
    and ``solved`` motion, the motion joint's ``world`` (N, 4, 4) after the re-solve and
    the lock, and, when the feet were asked for, the ``legs``, their ``contacts`` (per
    leg, fitted frame indices), the re-solved (``unlocked``) bases of the legs' part and
    the lock's ``changes`` ``{take joint: (frames, bases)}``."""

    clip: bvh.BvhClip
    fit: TakeFit
    binding: PathBinding
    solved: SolvedMotion
    world: np.ndarray
    legs: take_feet.TakeLegs | None = None
    contacts: list | None = None
    unlocked: np.ndarray | None = None
    changes: dict = field(default_factory=dict)


def solved_world(fit: TakeFit, solved: SolvedMotion) -> np.ndarray:
    """World transforms (N, 4, 4) of the motion joint: the solve on the fitted frames
    (each turned as a whole from its bound rotation, so the object's scale stays), the
    nearest end carried rigidly outside them."""
    source = fit.world
    fitted = fit.fitted
    bound = quat_to_matrix(fit.track.rotations)
    world = source.copy()
    world[fitted, :3, :3] = quat_to_matrix(solved.rotations) @ (
        np.swapaxes(bound, 1, 2) @ source[fitted, :3, :3])
    world[fitted, :3, 3] = solved.positions
    for end, outside in ((fitted.start, slice(0, fitted.start)),
                         (fitted.stop - 1, slice(fitted.stop, len(source)))):
        if outside.stop > outside.start:
            carry = world[end] @ np.linalg.inv(source[end])
            world[outside] = carry @ source[outside]
    return world


def apply_take(take: Take, fit_settings: FitSettings, curve,
               settings: ApplySettings = ApplySettings(), feet: bool = False,
               timings: dict[str, float] | None = None) -> TakeResult:
    """``take`` bent onto ``curve`` (world metres; bound and solved as Blender stores
    curves, ``stored_curve``). ``feet``: find the legs and their contacts even without
    the lock (a report measures them). ``timings`` gets the seconds of the ``fit`` (with
    finding the contacts, as Fit Path does), the ``solve`` and, with Lock Feet, the
    ``feet`` (the lock). ValueError with the reason when the take cannot be
    fitted, solved or locked."""
    timings = {} if timings is None else timings
    mark = time.perf_counter()
    fit = fit_take(take, fit_settings)
    timings["fit"] = time.perf_counter() - mark
    mark = time.perf_counter()
    binding = bind(fit.track, fit.curve, settings.progress, settings.orientation,
                   fps=take.fps, parameter_frames=fit.parameter_frames)
    solved = solve(binding, stored_curve(curve))
    world = solved_world(fit, solved)
    result = TakeResult(take.clip, fit, binding, solved, world)
    timings["solve"] = time.perf_counter() - mark
    mark = time.perf_counter()
    if settings.lock_feet or feet:
        names = list(settings.foot_bones) or None
        try:
            legs = take_feet.find_legs(take, fit.joint, fit.fitted, names)
        except ValueError:
            legs = None  # Lock Feet is unavailable (as Fit Path notes it)
        if legs is not None:
            result.legs = legs
            result.contacts = take_feet.detect(legs, take.fps)
            # the source's bases, the motion joint's re-solved in place (a long take's
            # largest array: no copy)
            result.unlocked = legs.basis
            result.unlocked[:, legs.motion] = take_feet.motion_basis(
                legs, world[fit.fitted], take.object_matrix)
        # Fit Path finds the contacts: counted in the fit, as the Blender route counts them
        timings["fit"] += time.perf_counter() - mark
        mark = time.perf_counter()
    if settings.lock_feet:
        if not any(len(intervals) for intervals in result.contacts or []):
            raise ValueError("no foot contacts found: --feet lock needs planted feet (try "
                             "--foot-bones)")
        result.changes = take_feet.lock(
            result.legs, result.contacts, result.unlocked,
            path_rotations(binding, fit.curve), solved.frame_rotations, take.fps,
            take.object_matrix)
        _move_motion_joint(take, result)
        timings["feet"] = time.perf_counter() - mark
    result.clip = bent_clip(take, result)
    if settings.root == ROOT_MOTION:
        result.clip = take_root.with_root_joint(take, result)
    elif settings.root == IN_PLACE:
        result.clip = take_root.in_place(take, result)
    return result


def _move_motion_joint(take: Take, result: TakeResult) -> None:
    """The motion joint's world where the lock moved it."""
    if result.fit.joint not in result.changes:
        return
    frames, bases = result.changes[result.fit.joint]
    legs = result.legs
    parent = int(legs.skeleton.parents[legs.motion])
    rest = legs.skeleton.rest_local[legs.motion]
    rows = frames - (legs.rows.start or 0)
    top = take.object_matrix if parent < 0 else legs.world[rows, parent]
    result.world[frames] = top @ rest @ bases


def bent_clip(take: Take, result: TakeResult) -> bvh.BvhClip:
    """The input clip with the motion joint's channels on every frame, and the locked
    legs' rotations on the frames the lock changed, rewritten (each rotation the Euler
    triple nearest the file's own)."""
    clip = take.clip
    joint = result.fit.joint
    parent = int(take.skeleton.parents[joint])
    top = take.object_matrix if parent < 0 else take.world([parent])[parent]
    local = inverse_similarity(top @ take.skeleton.rest_local[joint]) @ result.world
    rotation = local[:, :3, :3] / np.linalg.norm(local[:, :3, :3], axis=1, keepdims=True)
    motion = clip.motion.copy()
    every = np.arange(clip.num_frames)
    columns, values = bvh.rotation_channel_values(clip, joint, rotation, True, every)
    motion[:, columns] = values
    offset = clip.skeleton.offsets[joint]
    for axis, column in clip.skeleton.position_columns(joint):
        motion[:, column] = local[:, axis, 3] + offset[axis]
    for other, (frames, bases) in result.changes.items():
        if other != joint:
            columns, values = bvh.rotation_channel_values(clip, other, bases[:, :3, :3], True,
                                                          frames)
            motion[np.ix_(frames, columns)] = values
    return replace(clip, motion=motion)
