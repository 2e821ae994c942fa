"""Lock Feet on a timed motion (``core.timing.TimedMotion``): its plan, whole or in a
window of frames.

A timed motion plays its build (the lead-in, loops and lead-out, ``TimedMotion.built``)
at warped times. What the lock's plan takes from the whole motion rather than from a
frame, the frames where a foot is near the ground (``foot_lock.near_ground``: against
the foot's own floor, a percentile over the clip) and each knee's hinge
(``foot_lock.leg_hinge``), are the build's, carried to the output frames by the time
each plays, as its contacts are (``core.retime.carried_contacts``). The warp does not
change them, so a window of the output (what a drag step shows) is planned on its own
frames exactly as the whole output is on those frames.

A Length: Curve drag re-times the motion at every step, yet its steps play the same
build at the same times until the frame count changes: only the travel's stretch (the
motion joint's ground travel) moves. What the window reads but that stretch is kept per
build and times (``key_window``); a step puts the legs on the stretched root and
re-plans their poses on the frames and weights kept (``key_window_lock``).
"""

from __future__ import annotations

import weakref
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from .foot_lock import (
    FootLockPlan,
    LockWindow,
    contact_holds,
    default_blend_frames,
    hold_mask,
    leg_hinge,
    near_ground,
    plan_foot_lock,
    replanned,
    window_span,
)
from .memo import array_digest, remembered
from .motion import Motion
from .retime import retimed_bases
from .skeleton import ancestors, closure, local_transforms

_BUILD_GROUND: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_HELD: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # build -> {times: held}
HELD_KEPT = 4
_KEY_WINDOWS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # build -> windows
KEY_WINDOWS_KEPT = 4


def build_ground(built: Motion) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    """Per leg, the build's near-ground frames (N,) bool and the knee's hinge (3,)
    (cached with the build: the loops of one count are built once)."""
    cached = _BUILD_GROUND.get(built)
    if cached is None:
        world = built.world
        lows = tuple(near_ground(world[:, leg.ankle, :3, 3],
                                 None if leg.toe is None else world[:, leg.toe, :3, 3],
                                 leg.leg_length)
                     for leg in built.legs)
        hinges = tuple(leg_hinge(world, leg) for leg in built.legs)
        cached = _BUILD_GROUND[built] = (lows, hinges)
    return cached


def held_frames(timed) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    """Per leg, the output frames (M,) bool a contact's boundary correction holds over
    (``foot_lock.hold_mask`` of the carried contacts and near-ground frames), and the
    knee hinges: ``plan_foot_lock``'s ``held`` and ``hinges`` for ``timed``. They depend
    on its build and the times it plays alone (not on its travel's stretch): kept per
    build for the last ``HELD_KEPT`` times (a drag's steps play the same times until the
    frame count changes)."""
    built = timed.built
    kept = _HELD.setdefault(built, OrderedDict())
    times = np.ascontiguousarray(timed.times, dtype=float)

    def hold() -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
        lows, hinges = build_ground(built)
        nearest = np.clip(np.rint(times).astype(np.int64), 0, len(built) - 1)
        blend = default_blend_frames(built.fps)
        held = tuple(hold_mask(intervals, low[nearest], blend)
                     for intervals, low in zip(timed.contacts, lows, strict=True))
        return held, hinges

    return remembered(kept, array_digest(times), HELD_KEPT, hold)


def timed_plan(timed, world: np.ndarray, path: np.ndarray) -> FootLockPlan:
    """The lock's plan on every output frame: ``world`` (M, J, 4, 4) the output's world
    transforms (at least its legs' and motion joint's), ``path`` (M, 4) its path frames
    on its own fitted path."""
    built = timed.built
    held, hinges = held_frames(timed)
    return plan_foot_lock(built.skeleton, built.legs, world, path, timed.contacts,
                          fps=built.fps, motion_joint=built.motion_joint, held=held,
                          hinges=hinges)


def window_frames(timed, first: int, last: int) -> tuple[list[np.ndarray], int, int]:
    """The contacts that decide the lock on output frames ``first..last`` and the span of
    frames they need (``foot_lock.window_span``, with the held frames each contact's
    corrections hold over: ``held_frames``)."""
    blend = default_blend_frames(timed.built.fps)
    held, _hinges = held_frames(timed)
    holds = [contact_holds(intervals, mask)
             for intervals, mask in zip(timed.contacts, held, strict=True)]
    return window_span(timed.contacts, len(timed), blend, first, last, holds)


def timed_window(timed, first: int, last: int, world: np.ndarray,
                 path: np.ndarray) -> LockWindow:
    """The lock on output frames ``first..last`` planned on the span of
    ``window_frames`` alone: ``world`` (S, J, 4, 4) and ``path`` (S, 4) on that span.
    Its lock equals ``timed_plan``'s there (``foot_lock.lock_window`` of it)."""
    built = timed.built
    kept, start, stop = window_frames(timed, first, last)
    if len(world) != stop - start + 1 or len(path) != len(world):
        raise ValueError(f"the window spans frames {start}..{stop}: got {len(world)} "
                         f"transforms and {len(path)} path frames")
    held, hinges = held_frames(timed)
    plan = plan_foot_lock(built.skeleton, built.legs, world, path,
                          [intervals - start for intervals in kept], fps=built.fps,
                          motion_joint=built.motion_joint,
                          held=[mask[start:stop + 1] for mask in held], hinges=hinges)
    return LockWindow(plan, start, max(first, start), min(last, stop))


@dataclass(eq=False)
class KeyWindow:
    """What the lock on output frames ``first..last`` of a timed motion reads that does
    not depend on its travel's stretch (a Length: Curve drag's steps play the same build
    at the same times; only the stretch, the motion joint's travel, moves): the span
    ``start..stop`` (``window_frames``) and on it, per leg, the ``contacts`` (K, 2) and
    ``held`` frames (S,) (renumbered from ``start``); ``basis`` (S, J, 4, 4) the played
    bases of the legs' joints and their ancestors (the identity elsewhere; the motion
    joint's column is the caller's to overwrite on every step); ``local`` the local
    transforms (S, 4, 4) of those below the motion joint (``skeleton.local_transforms``);
    ``relative`` every leg's ankle and toe (S, 4, 4) in the motion joint's frame (its
    world transform is the motion joint's times this); ``plan`` the window's plan once
    made (its frames and weights kept: ``foot_lock.replanned``)."""

    start: int
    stop: int
    first: int
    last: int
    contacts: list[np.ndarray]
    held: list[np.ndarray]
    basis: np.ndarray
    local: dict[int, np.ndarray]
    relative: dict[int, np.ndarray]
    plan: FootLockPlan | None = None


def leg_joints(legs) -> list[int]:
    """Every leg's hip, knee, ankle and toe (what Lock Feet plays of a timed motion)."""
    return [j for leg in legs for j in (leg.hip, leg.knee, leg.ankle, leg.toe)
            if j is not None]


def _leg_points(built: Motion) -> list[int]:
    """Every leg's ankle and toe (what a plan reads of the poses)."""
    return [j for leg in built.legs for j in (leg.ankle, leg.toe) if j is not None]


def key_window(timed, first: int, last: int) -> KeyWindow:
    """The ``KeyWindow`` of output frames ``first..last`` of ``timed``: kept per build for
    the last ``KEY_WINDOWS_KEPT`` times and frames asked for (by the times' bytes: what
    it holds depends on the build and the times alone)."""
    built = timed.built
    kept = _KEY_WINDOWS.setdefault(built, OrderedDict())
    times = np.ascontiguousarray(timed.times, dtype=float)

    def make() -> KeyWindow:
        contacts, start, stop = window_frames(timed, first, last)
        skeleton, motion = built.skeleton, built.motion_joint
        needed = closure(skeleton, [*leg_joints(built.legs), motion])
        basis = np.zeros((stop - start + 1, skeleton.joint_count, 4, 4))
        basis[:, :] = np.eye(4)
        basis[:, needed] = retimed_bases(built, times[start:stop + 1], needed)
        below = [j for j in needed if j != motion and motion in ancestors(skeleton, j)]
        local = local_transforms(skeleton, basis, below)
        relative: dict[int, np.ndarray] = {}
        for joint in below:  # parents first (``closure`` sorts, parents come first)
            parent = int(skeleton.parents[joint])
            relative[joint] = local[joint] if parent == motion else relative[parent] @ local[joint]
        points = set(_leg_points(built))
        held = [mask[start:stop + 1] for mask in held_frames(timed)[0]]
        return KeyWindow(start, stop, max(first, start), min(last, stop),
                         [intervals - start for intervals in contacts], held, basis, local,
                         {j: m for j, m in relative.items() if j in points})

    return remembered(kept, (array_digest(times), int(first), int(last)), KEY_WINDOWS_KEPT,
                      make)


def key_window_lock(timed, window: KeyWindow, path: np.ndarray) -> LockWindow:
    """The lock on the window's frames of ``timed`` (``timed_window``'s, renumbered from
    the span's start: ``LockWindow(plan, 0, first - start, last - start)``): its legs'
    poses the motion joint's played world transforms (``TimedMotion.root``, the travel
    stretched) times ``window.relative``, ``path`` (S, 4) its path frames on its own
    fitted path on the span. The frames and weights of the first plan are kept."""
    built = timed.built
    start, stop = window.start, window.stop
    root = timed.root[0][start:stop + 1]
    world = {joint: root @ relative for joint, relative in window.relative.items()}
    if window.plan is None:
        poses = np.zeros((len(root), built.skeleton.joint_count, 4, 4))
        for joint, matrices in world.items():
            poses[:, joint] = matrices
        _held, hinges = held_frames(timed)
        window.plan = plan_foot_lock(built.skeleton, built.legs, poses, path,
                                     window.contacts, fps=built.fps,
                                     motion_joint=built.motion_joint, held=window.held,
                                     hinges=hinges)
        plan = window.plan
    else:
        plan = replanned(window.plan, world, path)
    return LockWindow(plan, 0, window.first - start, window.last - start)
