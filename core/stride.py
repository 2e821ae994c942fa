"""Longer strides: a motion's ground travel stretched where no foot is free near the ground.

Length: Curve stretches the motion joint's ground travel by a factor ``s`` so the clip
walks a given length (``core.length``). A uniform stretch about the first frame
(``core.retime.scale_travel``) adds ``(s - 1) v`` to the root's ground velocity ``v`` on
every frame, and every foot moves with the root: Lock Feet pins a foot inside its
contacts, but a foot near the ground outside them and slower than the body (touching
down, lifting off: ``free_frames``) slides forward by that much, a skate the stretch
made (a run at 3.4 legs a second stretched 9% slides it 0.3 leg/s).

``stretch_strides(motion, s)`` takes a longer stride where the feet are planted or in the
air instead: the root's ground step ``d_i`` from frame ``i`` to ``i + 1`` becomes ``(1 +
e w_i) d_i``, ``w_i = 0`` on a step from or to a free frame and 1 elsewhere, ``e = (s - 1)
sum |d| / sum w |d|``: the ground path (the sum of the steps' lengths) is ``s`` times as
long, the root's track keeps its shape step by step. Where the free steps carry more than
``1 - 1 / MAX_CONCENTRATION`` of the travel, they take a share too (``w`` between 0 and 1,
the same on each), so no step takes more than ``MAX_CONCENTRATION (s - 1)``: the root
does not lurch on the few steps left. A shorter stride (``s < 1``), or one with no step
to take it (every step free, or the root still), is the uniform stretch:
the travel taken off a free foot's frames slows that foot (it moves forward with the
travel near the ground), it skates less. With no free frame both are the uniform stretch.
"""

from __future__ import annotations

import numpy as np

from .contacts import mask_of, speeds
from .foot_lock import near_ground
from .motion import Motion
from .retime import scale_travel
from .skeleton import inverse_similarity

MAX_CONCENTRATION = 3.0  # a step takes at most this x the uniform stretch's extra travel


def free_frames(motion: Motion) -> np.ndarray:
    """(N,) bool: frames on which some foot is touching down or lifting off: near the
    ground (``foot_lock.near_ground``: its ankle or toe within ``HOLD_HEIGHT`` legs of the
    point's floor), outside its contacts (``Motion.contacts``) and slower over the ground
    than the root (the slower of its points, ``contacts.speeds``: a foot swinging through
    moves ahead of the body, about twice as fast; one being planted or lifted, slower)."""
    world = motion.world
    count = len(motion)
    fps = motion.fps

    def ground_speed(joint: int) -> np.ndarray:
        flat = world[:, joint, :3, 3] * (1.0, 1.0, 0.0)
        return speeds(flat, fps)

    root = ground_speed(motion.motion_joint)
    free = np.zeros(count, dtype=bool)
    for leg, contacts in zip(motion.legs, motion.contacts):
        toe = None if leg.toe is None else world[:, leg.toe, :3, 3]
        low = near_ground(world[:, leg.ankle, :3, 3], toe, leg.leg_length)
        foot = ground_speed(leg.ankle)
        if leg.toe is not None:
            foot = np.minimum(foot, ground_speed(leg.toe))
        free |= low & ~mask_of(contacts, count) & (foot < root)
    return free


def stride_weights(motion: Motion) -> np.ndarray:
    """(N - 1,) the share ``w_i`` of the extra travel each ground step takes (module
    docstring): 0 on a step from or to a free frame, 1 elsewhere."""
    free = free_frames(motion)
    return (~(free[:-1] | free[1:])).astype(float)


def carried_weights(free: np.ndarray, times: np.ndarray) -> np.ndarray:
    """(M - 1,) ``stride_weights`` of a motion played at ``times`` (its frames per output
    frame), from its own ``free_frames`` (N,) carried to the output by nearest frame (a
    foot slower than the root stays so at any playback rate)."""
    free = np.asarray(free, dtype=bool)
    index = np.clip(np.rint(np.asarray(times, dtype=float)).astype(np.int64), 0,
                    len(free) - 1)
    played = free[index]
    return (~(played[:-1] | played[1:])).astype(float)


def stretched_path(ground: np.ndarray, weights: np.ndarray, factor: float) -> np.ndarray:
    """(N, 2) the ground positions ``ground`` (N, 2) with the path ``factor`` (> 1) times
    as long, step ``i`` taking the share ``weights[i]`` (N - 1,) of the extra travel
    (module docstring: ``(1 + e w_i) d_i``, the shares evened out up to
    ``MAX_CONCENTRATION``), about the first position; the uniform stretch when no step
    can take it."""
    factor = float(factor)
    ground = np.asarray(ground, dtype=float)
    start = ground[0]
    if len(ground) < 2:
        return ground.copy()
    steps = np.diff(ground, axis=0)
    lengths = np.sqrt(np.einsum("ni,ni->n", steps, steps))
    weights = np.asarray(weights, dtype=float)
    total = float(lengths.sum())
    taken = float(np.sum(weights * lengths))
    if factor <= 1.0 or not taken > 1e-12 * max(total, 1e-300):
        return start + factor * (ground - start)
    if total > MAX_CONCENTRATION * taken:  # few steps to take it: the rest take a share
        weights = weights + (total / MAX_CONCENTRATION - taken) / (total - taken) * (
            1.0 - weights)
        taken = total / MAX_CONCENTRATION
    extra = (factor - 1.0) * total / taken
    result = np.empty_like(ground)
    result[0] = start
    result[1:] = start + np.cumsum(steps * (1.0 + extra * weights)[:, None], axis=0)
    return result


def stretch_strides(motion: Motion, factor: float) -> Motion:
    """``motion`` with its motion joint's ground path ``factor`` times as long, the extra
    travel taken on the steps where no foot is free near the ground (module docstring);
    heights, rotations and contacts kept."""
    factor = float(factor)
    if factor <= 1.0 or len(motion) < 2:
        return scale_travel(motion, factor)
    joint = motion.motion_joint
    world = motion.world[:, joint].copy()
    world[:, :2, 3] = stretched_path(world[:, :2, 3], stride_weights(motion), factor)
    basis = motion.basis.copy()
    basis[:, joint] = inverse_similarity(motion.parent_frames()) @ world
    return Motion(motion.skeleton, basis, motion.object_matrix, joint, motion.fps,
                  motion.legs, motion.contacts)
