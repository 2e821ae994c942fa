"""Build a longer or shorter motion from a loop: lead-in, N loops, lead-out.

For a loop ``[a, b)`` (``core.loop.LoopWindow``) and a count ``N >= 0`` the output plays
source frames ``0..a-1`` (the lead-in), then ``N`` copies of ``a..b-1``, then
``b..end`` (the lead-out, such as a final stop). Copy ``k`` is moved by ``T^k``, ``T``
the loop's ground-plane step (``LoopWindow.transform``: a turn about +Z and a
horizontal shift, so ground translation and heading carry over from one loop's end to
the next loop's start and heights are kept); the lead-out follows the last copy
(``T^(N-1)``). ``N = 1`` is the source itself; ``N = 0`` drops the loop's frames.

Seams: where copy ``k + 1`` starts, the output jumps from what would have come next
(source frame ``b`` moved by ``T^k``) to source ``a`` moved by ``T^(k+1)``. That
displacement ``d`` of every joint (its local rotation as a quaternion, its local
translation; the motion joint's is the world one seen from its static parent) is
spread over ``blend`` frames either side: a frame at ``x`` frames from the seam (``x =
i - s + 1/2``) gets ``w(x) d`` before the seam and ``(w(x) - 1) d`` after it, with
``w = smoothstep((x / blend + 1) / 2)``, rotations as powers of the displacement
quaternion ``d^w``. So the output has no pop: the seam's jump becomes at most ``1.5 |d| /
(2 blend)`` extra a frame.

The blend's half-width grows with the seam's mismatch: ``BLEND_SECONDS`` at least, and
wide enough that no body joint's extra move a frame, ``1.5 D_j / (2 blend)`` (``D_j``
its world displacement at the seam), exceeds ``SEAM_STEP_SHARE`` of that joint's own
largest one-frame move in the source ``S_j``: ``blend >= 0.75 max_j(D_j / S_j) /
SEAM_STEP_SHARE``, up to ``MAX_BLEND_SECONDS`` (and half the loop when seams follow one
another). A seam whose arm is a swing away from where it would have been is spread over
longer than one whose feet alone differ, wherever the source moves its fastest.

Contacts are carried from the source frames and merged across seams: a foot planted on
both sides of a seam is one contact (one plant for Lock Feet), and contact fragments
that a seam cuts off (shorter than ``ContactOptions.min_duration``) join the contact
beside them when the gap is short, or go.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .contacts import ContactOptions, intervals_of
from .loop import LoopWindow
from .motion import Motion
from .rotations import quat_conjugate, quat_from_matrix, quat_multiply, quat_to_matrix
from .skeleton import forward_kinematics, inverse_similarity

BLEND_SECONDS = 0.15  # half-width of a seam's blend, at least
MAX_BLEND_SECONDS = 0.6  # and at most
SEAM_STEP_SHARE = 0.15  # of a joint's largest source move: the most a blend adds a frame


@dataclass(frozen=True, eq=False)
class CycledMotion:
    """A built motion. ``motion``: the clip (bases, contacts merged, world);
    ``source_frames`` (M,) float: the source frame each output frame plays; ``steps``
    (M,) int: the power of the loop's step ``T`` that moves it; ``seams`` (S,) int:
    the output frames that start a copy after a seam; ``loop``, ``count``: the loop
    and how many times it plays."""

    motion: Motion
    source_frames: np.ndarray
    steps: np.ndarray
    seams: np.ndarray
    loop: LoopWindow
    count: int


def step_powers(transform: np.ndarray, powers: np.ndarray) -> np.ndarray:
    """``transform^p`` (P, 4, 4) of a rigid ``transform`` for integer ``powers`` (P,),
    negative ones included: one product per power from the lowest to the highest asked
    for (one per loop, not per frame)."""
    transform = np.asarray(transform, dtype=float)
    powers = np.asarray(powers, dtype=np.int64).reshape(-1)
    if not len(powers):
        return np.zeros((0, 4, 4))
    low, high = min(int(powers.min()), 0), max(int(powers.max()), 0)
    table = np.empty((high - low + 1, 4, 4))
    table[-low] = np.eye(4)
    inverse = inverse_similarity(transform)
    for power in range(1, high + 1):
        table[power - low] = transform @ table[power - 1 - low]
    for power in range(-1, low - 1, -1):
        table[power - low] = inverse @ table[power + 1 - low]
    return table[powers - low]


def frame_plan(count_frames: int, loop: LoopWindow, count: int) -> tuple[np.ndarray, np.ndarray]:
    """(source frame (M,), step power (M,)) of the output: lead-in, ``count`` copies,
    lead-out."""
    a, b = loop.start, loop.stop
    period = b - a
    copies = np.arange(count * period)
    source = np.concatenate((np.arange(a), a + copies % period, np.arange(b, count_frames)))
    steps = np.concatenate((
        np.zeros(a, dtype=np.int64),
        copies // period,
        np.full(count_frames - b, count - 1, dtype=np.int64),
    ))
    return source, steps


def _decompose(basis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Local translations (..., 3) and rotation quaternions (..., 4) of bases."""
    return basis[..., :3, 3].copy(), quat_from_matrix(basis[..., :3, :3])


def _compose(translation: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    basis = np.zeros(translation.shape[:-1] + (4, 4))
    basis[..., :3, :3] = quat_to_matrix(rotation)
    basis[..., :3, 3] = translation
    basis[..., 3, 3] = 1.0
    return basis


def quat_power(q: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """``q^w`` of unit quaternions (..., 4) (the shortest arc) and weights (...): the
    rotation about the same axis by ``w`` times the angle."""
    q = np.where(q[..., :1] < 0.0, -q, q)
    vector = q[..., 1:]
    sine = np.linalg.norm(vector, axis=-1)
    angle = 2.0 * np.arctan2(sine, q[..., 0])
    axis = vector / np.where(sine > 1e-300, sine, 1.0)[..., None]
    half = 0.5 * np.asarray(weight, dtype=float) * angle
    return np.concatenate((np.cos(half)[..., None], np.sin(half)[..., None] * axis), axis=-1)


def chained_bases(motion: Motion, source: np.ndarray, steps: np.ndarray,
                  transform: np.ndarray) -> np.ndarray:
    """Bases (M, J, 4, 4) of source frames ``source`` with the motion joint's world moved
    by ``transform^steps``: ``basis_m = F^-1 T^k F basis_m`` (``F`` the motion joint's
    parent frame, ``Motion.parent_frames``)."""
    bases = motion.basis[source]
    frames = motion.parent_frames()[source]
    joint = motion.motion_joint
    moved = step_powers(transform, steps)
    bases[:, joint] = inverse_similarity(frames) @ (moved @ frames @ bases[:, joint])
    return bases


def _seam_weights(blend: int) -> np.ndarray:
    """w(x) (2 blend,) on the frames ``s - blend .. s + blend - 1`` around a seam at s."""
    x = np.arange(-blend, blend) + 0.5
    t = np.clip((x / blend + 1.0) / 2.0, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _blend_seams(translation, rotation, ideal_translation, ideal_rotation, seams, blend):
    """Spread each seam's displacement (see the module docstring), in place."""
    weights = _seam_weights(blend)
    for seam, (ideal_t, ideal_q) in zip(seams, zip(ideal_translation, ideal_rotation)):
        frames = np.arange(seam - blend, seam + blend)
        keep = (frames >= 0) & (frames < len(translation))
        frames, weight = frames[keep], weights[keep]
        weight = np.where(frames < seam, weight, weight - 1.0)
        shift = translation[seam] - ideal_t  # (J, 3)
        turn = quat_multiply(rotation[seam], quat_conjugate(ideal_q))  # (J, 4)
        translation[frames] += weight[:, None, None] * shift
        spread = quat_power(np.broadcast_to(turn, (len(frames),) + turn.shape),
                            np.broadcast_to(weight[:, None], (len(frames), turn.shape[0])))
        rotation[frames] = quat_multiply(spread, rotation[frames])


def seam_blend_frames(motion: Motion, actual: np.ndarray, ideal: np.ndarray, least: int,
                      most: int) -> int:
    """The blend half-width (frames) for seams whose output bases ``actual`` (S, J, 4, 4)
    jump from ``ideal`` (what would have come next): ``least`` at least, ``most`` at
    most, else ``ceil(0.75 max_j(D_j / S_j) / SEAM_STEP_SHARE)`` (module docstring; ``D_j``
    the body joint's world displacement over the seams, ``S_j`` its largest one-frame move
    in the source)."""
    joints = motion.body_joints
    top = motion.object_matrix
    jump = (forward_kinematics(motion.skeleton, actual, top)[:, joints][..., :3, 3]
            - forward_kinematics(motion.skeleton, ideal, top)[:, joints][..., :3, 3])
    displacement = np.linalg.norm(jump, axis=-1).max(axis=0)  # (B,) world units
    moves = np.linalg.norm(np.diff(motion.body_positions, axis=0), axis=-1).max(axis=0)
    moving = moves > 1e-9 * max(float(moves.max(initial=0.0)), 1e-300)
    if not np.any(moving):
        return least
    ratio = float(np.max(displacement[moving] / moves[moving]))
    wanted = int(np.ceil(0.75 * ratio / SEAM_STEP_SHARE))
    return max(least, min(wanted, most))


def merge_contacts(masks: np.ndarray, seams: np.ndarray, blend: int, fps: float,
                   options: ContactOptions | None = None) -> list[np.ndarray]:
    """Per leg (K, 2) inclusive contacts of per-frame ``masks`` (L, M) carried across
    ``seams``: runs that meet at a seam are one already; near a seam (within ``blend``
    frames), gaps up to ``merge_gap`` close and runs shorter than ``min_duration`` go."""
    options = options or ContactOptions()
    gap = max(1, int(round(options.merge_gap * fps)))
    shortest = max(1, int(round(options.min_duration * fps)))
    seams = np.asarray(seams, dtype=np.int64)

    def near(first: np.ndarray, last: np.ndarray) -> np.ndarray:
        """Runs or gaps from ``first`` to ``last`` that reach within ``blend`` of a seam."""
        return np.any((seams[None, :] >= first[:, None] - blend)
                      & (seams[None, :] <= last[:, None] + blend + 1), axis=1)

    result = []
    for mask in masks:
        runs = intervals_of(mask)
        if len(runs) and len(seams):
            if len(runs) > 1:
                gaps = runs[1:, 0] - runs[:-1, 1] - 1
                join = (gaps <= gap) & near(runs[:-1, 1], runs[1:, 0])
                start = np.concatenate(([True], ~join))
                group = np.cumsum(start) - 1
                ends = np.zeros(int(group[-1]) + 1, dtype=np.int64)
                np.maximum.at(ends, group, runs[:, 1])
                runs = np.stack((runs[start, 0], ends), axis=1)
            short = (runs[:, 1] - runs[:, 0] + 1 < shortest) & near(runs[:, 0], runs[:, 1])
            runs = runs[~short]
        result.append(runs.reshape(-1, 2))
    return result


def build_cycle(motion: Motion, loop: LoopWindow, count: int,
                blend_seconds: float = BLEND_SECONDS) -> CycledMotion:
    """Lead-in, ``count`` loops chained by the loop's step, lead-out, seams blended and
    contacts merged (see the module docstring). ``count >= 0``."""
    count = int(count)
    if count < 0:
        raise ValueError(f"the loop count must be 0 or more, got {count}")
    frames = len(motion)
    if not 0 < loop.start < loop.stop < frames:
        raise ValueError(
            f"the loop frames {loop.start}-{loop.stop - 1} must lie inside the clip's "
            f"frames 1-{frames - 2} (a lead-in frame before it, the frame after it)"
        )
    source, steps = frame_plan(frames, loop, count)
    bases = chained_bases(motion, source, steps, loop.transform)
    period = loop.stop - loop.start
    starts = loop.start + period * np.arange(1, count)
    seams = starts if count > 0 else np.array([loop.start])
    seams = seams[(seams > 0) & (seams < len(source))]
    translation, rotation = _decompose(bases)
    if len(seams):
        # what would have come next at each seam: the frame after the one before it
        ideal = chained_bases(motion, source[seams - 1] + 1, steps[seams - 1], loop.transform)
        ideal_translation, ideal_rotation = _decompose(ideal)
        apart = period // 2 if len(seams) > 1 else len(source)  # blends must not overlap
        blend = max(1, min(int(round(blend_seconds * motion.fps)), period // 2))
        widest = max(blend, min(int(round(MAX_BLEND_SECONDS * motion.fps)), apart))
        spread = seam_blend_frames(motion, bases[seams], ideal, blend, widest)
        _blend_seams(translation, rotation, ideal_translation, ideal_rotation, seams, spread)
    else:
        blend = 0
    masks = motion.contact_masks()[:, source]
    contacts = merge_contacts(masks, seams, blend, motion.fps)  # the seam's own frames
    built = Motion(motion.skeleton, _compose(translation, rotation), motion.object_matrix,
                   motion.motion_joint, motion.fps, motion.legs, tuple(contacts))
    return CycledMotion(built, source.astype(float), steps, seams, loop, count)
