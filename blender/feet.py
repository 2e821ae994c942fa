"""Foot locking for a bound armature: the Blender side of ``core.foot_lock``.

At bind time the armature becomes a ``core.skeleton.Skeleton``, the legs are found from
it (or from the user's foot bones), and the contact intervals stored in the binding
(detected at Fit Path, editable in the panel) make a ``FootLockPlan``. Each re-solve
then locks the feet on the re-solved motion and returns the leg bones' new bases.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core import contacts as core_contacts
from ..core import foot_lock
from ..core.skeleton import (
    Leg,
    ancestors,
    find_feet,
    forward_kinematics,
    local_transforms,
    rest_pose,
    world_transforms,
)
from . import io


@dataclass
class FeetCache:
    """Arrays for locking one binding's feet; rebuilt with the binding cache."""

    skeleton: object
    legs: list[Leg]
    motion: int  # the motion bone's joint index
    fitted_basis: np.ndarray  # (M, J, 4, 4) source basis, fitted frames; lock() rewrites
    #                           the motion bone's column in place on every call
    leg_names: dict[int, str]  # leg joint index -> bone name
    leg_keys: dict[str, list[np.ndarray]]  # leg bone -> source rotation keys (float32 co)
    plan: object
    contacts: list[list[tuple[int, int]]]  # per leg, fitted frame indices
    fps: float
    source_slide: list[dict]
    leg_local: dict[int, np.ndarray] | None = None  # local_transforms below the motion bone
    window: object = None  # the last core.foot_lock.LockWindow (a drag keeps its frame)


def _foot_names(settings) -> list[str] | None:
    names = [name.strip() for name in settings.foot_bones.split(",") if name.strip()]
    return names or None


def find_legs(ob, skeleton, bone: str, source_world: np.ndarray, settings) -> list[Leg]:
    """The legs below the motion bone (or ending at the user's foot bones)."""
    object_matrix = np.array(settings.fit_matrix).reshape(4, 4)
    names = _foot_names(settings)
    if names:
        missing = [name for name in names if name not in skeleton.names]
        if missing:
            raise io.MotionError(f"foot bone(s) {', '.join(missing)} not in {ob.name!r}")
    sample = source_world[:: max(1, len(source_world) // 16)]
    return find_feet(skeleton, bone, rest_pose(skeleton, object_matrix), foot_names=names,
                     poses=sample)


def source_world_of(ob, bag, frames: np.ndarray, settings):
    skeleton = io.armature_skeleton(ob)
    basis = io.read_all_basis(ob, bag, frames)
    object_matrix = np.array(settings.fit_matrix).reshape(4, 4)
    return skeleton, basis, forward_kinematics(skeleton, basis, object_matrix)


def detect(ob, bag, frames: np.ndarray, settings, fps: float) -> list[tuple[str, int, int]]:
    """Contact intervals ``(ankle bone, first frame, last frame)`` of the source motion."""
    skeleton, _basis, world = source_world_of(ob, bag, frames, settings)
    legs = find_legs(ob, skeleton, settings.fitted_bone, world, settings)
    results = foot_lock.detect_leg_contacts(legs, world, fps)
    rows = []
    for leg, result in zip(legs, results, strict=True):
        name = skeleton.names[leg.ankle]
        rows += [(name, int(frames[a]), int(frames[b])) for a, b in result.intervals]
    return rows


def check_scale(ob) -> None:
    """Lock Feet's IK needs the armature object scaled alike on every axis."""
    scale = np.array(ob.matrix_world.to_scale())
    if np.ptp(scale) > 1e-6 * np.abs(scale).max():
        raise io.MotionError(
            f"Lock Feet needs {ob.name!r} scaled alike on every axis (it is "
            f"{scale[0]:.3g}, {scale[1]:.3g}, {scale[2]:.3g}): apply or even out the scale")


def check_leg_scale(skeleton, legs, world: np.ndarray) -> None:
    """The lock takes the legs' scale as one for the clip: no scale keyed above them."""
    for leg in legs:
        scale = np.linalg.norm(world[:, leg.hip, :3, 0], axis=1)
        if np.ptp(scale) > 1e-6 * scale.max():
            raise io.MotionError(
                f"Lock Feet needs the bones above {skeleton.names[leg.hip]!r} unscaled over "
                f"the clip (their scale keys change it {np.ptp(scale) / scale.max():.1%}): "
                "remove the scale keys")


def build(ob, bag, entry, settings, original_curve, fps: float) -> FeetCache:
    """Everything the lock needs that depends only on the source and the contacts."""
    check_scale(ob)
    frames = entry.frames
    fitted_frames = frames[entry.fitted]
    skeleton, basis, world = source_world_of(ob, bag, fitted_frames, settings)
    legs = find_legs(ob, skeleton, settings.fitted_bone, world, settings)
    check_leg_scale(skeleton, legs, world)
    contacts = []
    for leg in legs:
        ankle = skeleton.names[leg.ankle]
        intervals = []
        for row in settings.contacts:
            if row.foot != ankle:
                continue
            first = int(np.searchsorted(fitted_frames, row.frame_start - 1e-4))
            last = int(np.searchsorted(fitted_frames, row.frame_end + 1e-4, side="right")) - 1
            if last >= first:
                intervals.append((first, last))
        contacts.append(sorted(intervals))
    source_path = foot_lock.path_rotations(entry.path_binding, original_curve)
    plan = foot_lock.plan_foot_lock(skeleton, legs, world, source_path, contacts, fps=fps,
                                    motion_joint=settings.fitted_bone)
    leg_names = {j: skeleton.names[j] for leg in legs for j in (leg.hip, leg.knee, leg.ankle)}
    leg_keys = {name: io.rotation_keys(ob, bag, name) for name in leg_names.values()}
    for name, channel_keys in leg_keys.items():
        if any(len(co) != 2 * len(frames) or not np.allclose(co[0::2], frames, atol=1e-3)
               for co in channel_keys):
            raise io.MotionError(
                f"Lock Feet needs {name!r} keyed on the same frames as the motion bone "
                f"{settings.fitted_bone!r} (bake the action to every frame first)"
            )
    source_slide = [slide(world, leg, contact, fps) for leg, contact in
                    zip(legs, contacts, strict=True)]
    # joint-major storage: each joint's (M, 4, 4) column is one contiguous block, so the
    # FK of every drag reads it without a copy
    joint_major = np.ascontiguousarray(basis.transpose(1, 0, 2, 3)).transpose(1, 0, 2, 3)
    motion = skeleton.index(settings.fitted_bone)
    below = [j for j in plan.joints if j != motion and motion in ancestors(skeleton, j)]
    return FeetCache(skeleton, legs, motion, joint_major, leg_names, leg_keys, plan, contacts,
                     fps, source_slide, local_transforms(skeleton, joint_major, below))


def slide(world: np.ndarray, leg: Leg, intervals, fps: float) -> dict:
    """Foot slide during contacts (``core.contacts.foot_slide``) of one leg."""
    toe = None if leg.toe is None else world[:, leg.toe, :3, 3]
    return _slide(world[:, leg.ankle, :3, 3], toe, leg, intervals, fps)


def _slide(ankle: np.ndarray, toe: np.ndarray | None, leg: Leg, intervals, fps: float) -> dict:
    mask = core_contacts.mask_of(intervals, len(ankle))
    return core_contacts.foot_slide(ankle, mask, leg.leg_length, fps, toe_positions=toe)


def lock(feet: FeetCache, entry, motion_basis: np.ndarray, solved, curve,
         object_matrix: np.ndarray, measure: bool = True):
    """Lock the feet on the re-solved motion.

    ``motion_basis`` (N, 4, 4): the motion bone's new basis on every key frame (changed
    in place where the lock moves the root). Returns ``{leg bone: (key frame indices,
    (M, 4, 4) bases)}`` for every leg bone (indices empty where nothing changed), and the
    per-leg foot slide after locking (None unless ``measure``).
    """
    fitted = entry.fitted
    basis = feet.fitted_basis  # the source's, but for the motion column set here each time
    basis[:, feet.motion] = motion_basis[fitted]
    changes, _report = foot_lock.lock_feet_changes(feet.plan, basis, solved.frame_rotations,
                                                   object_matrix, leg_local=feet.leg_local)
    bases, moved = _by_bone(feet, entry, changes)
    if moved is not None:
        motion_basis[moved[0]] = moved[1]
    if not measure:
        return bases, None
    return bases, locked_slide(feet, basis, changes, object_matrix)


def window(feet: FeetCache, first: int, last: int):
    """The ``core.foot_lock.LockWindow`` of fitted frames ``first..last`` (cached: a
    drag re-locks the same frames on every step)."""
    cached = feet.window
    if cached is None or (cached.first, cached.last) != (first, last):
        cached = feet.window = foot_lock.lock_window(feet.plan, first, last)
    return cached


def lock_live(feet: FeetCache, entry, lock_window, motion_span: np.ndarray,
              path_span: np.ndarray, object_matrix: np.ndarray):
    """Lock the feet on the window's frames only (a drag in the viewport shows one).

    ``motion_span`` (S, 4, 4) and ``path_span`` (S, 4): the motion bone's new basis and
    the edited path frames on the window's span of fitted frames. Returns ``{leg bone:
    (key frame indices, (M, 4, 4) bases)}`` and the motion bone's ``(key frame indices,
    bases)`` where the lock moves it (or None): equal to ``lock``'s on those frames, at
    the cost of the span instead of the clip.
    """
    start = lock_window.start
    basis = feet.fitted_basis
    basis[start:start + len(motion_span), feet.motion] = motion_span
    changes = foot_lock.lock_window_changes(lock_window, basis, path_span, object_matrix,
                                            feet.leg_local)
    return _by_bone(feet, entry, changes)


def _by_bone(feet: FeetCache, entry, changes: dict):
    """Core's ``{joint: (fitted frame indices, bases)}`` as ``{leg bone: (key frame
    indices, bases)}`` for every leg bone (empty where nothing changed) and the motion
    bone's ``(key frame indices, bases)`` (None where the lock did not move it)."""
    offset = entry.fitted.start
    bases = {name: (np.zeros(0, dtype=int), np.zeros((0, 4, 4)))
             for name in feet.leg_names.values()}
    motion = None
    for joint, (indices, new) in changes.items():
        if joint == feet.motion:
            motion = (offset + indices, new)
        elif joint in feet.leg_names:
            bases[feet.leg_names[joint]] = (offset + indices, new)
    return bases, motion


def locked_slide(feet: FeetCache, basis: np.ndarray, changes: dict,
                  object_matrix: np.ndarray) -> list[dict]:
    """Per-leg foot slide of the locked motion: FK of the feet only, through the
    unchanged joints' cached local transforms and the locked joints' patched ones (no
    copy of the whole skeleton's basis)."""
    skeleton = feet.skeleton
    local = dict(feet.leg_local or {})
    for joint, (indices, new) in changes.items():
        column = basis[:, joint].copy()
        column[indices] = new
        local[joint] = skeleton.rest_local[joint] @ column
    ankles = [leg.ankle for leg in feet.legs] + [leg.toe for leg in feet.legs if leg.toe]
    world = world_transforms(skeleton, basis, object_matrix, ankles, local=local)
    return [_slide(world[leg.ankle][:, :3, 3],
                   None if leg.toe is None else world[leg.toe][:, :3, 3], leg, intervals,
                   feet.fps)
            for leg, intervals in zip(feet.legs, feet.contacts, strict=True)]
