"""Time warps: a clip played at other times, its poses resampled, its contacts carried.

``retime(motion, times)`` plays source time ``times[i]`` (fractional frame indices,
non-decreasing, within the clip) on output frame ``i``: every joint's local rotation is
interpolated by quaternion slerp between the two frames around it (nlerp below 1e-6
rad, where the two agree), its local translation linearly, and each foot's contact mask
is carried from the nearer frame. The motion joint's local transform is relative to
its static parent, so its world track is interpolated the same way.

``uniform_times(frames, warp)`` is the uniform warp: ``round((frames - 1) * warp) + 1``
output frames covering the whole clip (``warp`` > 1 plays it slower, in more frames).
``scale_travel`` stretches the motion joint's ground travel about its first frame (the
distance along its path times ``factor``; heights untouched).
"""

from __future__ import annotations

import weakref
from collections import OrderedDict

import numpy as np

from .contacts import intervals_of
from .memo import array_digest, remembered
from .motion import Motion
from .rotations import quat_to_matrix
from .skeleton import ancestors, inverse_similarity

_NLERP_ANGLE = 1e-6  # rad: below this, slerp's sine ratio is replaced by the linear blend


def quat_slerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Slerp of unit quaternions ``a``, ``b`` (..., 4) at ``t`` (broadcast to ``...``),
    along the shorter arc."""
    dot = np.einsum("...i,...i->...", a, b)
    b = np.where(dot[..., None] < 0.0, -b, b)
    dot = np.abs(dot)
    angle = np.arccos(np.clip(dot, -1.0, 1.0))
    t = np.broadcast_to(np.asarray(t, dtype=float), angle.shape)
    sine = np.sin(angle)
    small = angle < _NLERP_ANGLE
    safe = np.where(small, 1.0, sine)
    wa = np.where(small, 1.0 - t, np.sin((1.0 - t) * angle) / safe)
    wb = np.where(small, t, np.sin(t * angle) / safe)
    q = wa[..., None] * a + wb[..., None] * b
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def uniform_times(frames: int, warp: float) -> np.ndarray:
    """Source times (M,) of a uniform warp of a ``frames``-frame clip: ``M = round((frames
    - 1) * warp) + 1`` output frames from the first source frame to the last."""
    if not warp > 0.0:
        raise ValueError(f"the time warp must be positive, got {warp}")
    count = max(2, int(round((frames - 1) * float(warp))) + 1)
    return np.linspace(0.0, frames - 1.0, count)


def carried_contacts(motion: Motion, times: np.ndarray) -> tuple[np.ndarray, ...]:
    """Each leg's (K, 2) contacts at output frames playing source ``times``: the mask of
    the nearer source frame."""
    nearest = np.clip(np.rint(times).astype(np.int64), 0, len(motion) - 1)
    return tuple(intervals_of(mask[nearest]) for mask in motion.contact_masks())


def retime(motion: Motion, times: np.ndarray) -> Motion:
    """``motion`` played at source ``times`` (M,) (see the module docstring)."""
    times = checked_times(motion, times)
    return Motion(motion.skeleton, retimed_bases(motion, times), motion.object_matrix,
                  motion.motion_joint, motion.fps, motion.legs, carried_contacts(motion, times))


def checked_times(motion: Motion, times: np.ndarray) -> np.ndarray:
    """``times`` (M,) as floats; ValueError unless there are 3 or more, within the clip's
    frames and not decreasing."""
    times = np.asarray(times, dtype=float).reshape(-1)
    last = len(motion) - 1
    if len(times) < 3:
        raise ValueError(f"a time warp needs at least 3 output frames, got {len(times)}")
    if not np.all(np.isfinite(times)) or times.min() < 0.0 or times.max() > last:
        raise ValueError(f"warp times must lie within the clip's frames 0-{last}")
    if np.any(np.diff(times) < 0.0):
        raise ValueError("warp times must not decrease")
    return times


def retimed_bases(motion: Motion, times: np.ndarray, joints=None) -> np.ndarray:
    """Local bases (M, J', 4, 4) of ``joints`` (indices; all by default) played at source
    ``times`` (M,) (checked by the caller): rotations slerped, translations linear between
    the two frames around each time. Each output frame and joint is computed on its own:
    a subset of frames or joints equals the whole play there."""
    times = np.asarray(times, dtype=float).reshape(-1)
    last = len(motion) - 1
    low = np.minimum(np.floor(times).astype(np.int64), last - 1)
    t = times - low
    if joints is None:
        rows, columns = low, slice(None)
    else:  # the frames and joints picked at once: no copy of the other frames
        rows, columns = low[:, None], np.asarray(joints, dtype=np.intp).reshape(-1)
    basis = motion.basis
    before, after = basis[rows, columns], basis[rows + 1, columns]
    blended = quat_slerp(motion.basis_quaternions(low)[:, columns],
                         motion.basis_quaternions(low + 1)[:, columns], t[:, None])
    translation = before[..., :3, 3]
    moved = translation + t[:, None, None] * (after[..., :3, 3] - translation)
    result = np.zeros(before.shape)
    result[..., :3, :3] = quat_to_matrix(blended)
    result[..., :3, 3] = moved
    result[..., 3, 3] = 1.0
    return result


_KEPT: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # motion -> {key: bases}
KEPT_PLAYS = 4


def kept_retimed_bases(motion: Motion, times: np.ndarray, joints) -> np.ndarray:
    """``retimed_bases(motion, times, joints)``, read-only, kept per motion for the last
    ``KEPT_PLAYS`` times and joints asked for (by their bytes): a drag's steps play one
    build at the same times, only its travel stretched, until the frame count changes."""
    times = np.ascontiguousarray(times, dtype=float).reshape(-1)
    joints = np.asarray(joints, dtype=np.intp).reshape(-1)
    kept = _KEPT.setdefault(motion, OrderedDict())

    def play() -> np.ndarray:
        bases = retimed_bases(motion, times, joints)
        bases.flags.writeable = False
        return bases

    return remembered(kept, array_digest(times, joints), KEPT_PLAYS, play)


def _chain_world(motion: Motion, times: np.ndarray) -> dict[int, np.ndarray]:
    """World transforms ``{joint: (M, 4, 4)}`` of the motion joint and its ancestors,
    ``motion`` played at ``times``: FK on that chain alone, its products in
    ``core.skeleton.world_transforms``'s order."""
    skeleton = motion.skeleton
    chain = ancestors(skeleton, motion.motion_joint)
    bases = retimed_bases(motion, times, chain)
    top = motion.object_matrix
    count = len(bases)
    world: dict[int, np.ndarray] = {}
    for column, joint in enumerate(chain):
        parent = int(skeleton.parents[joint])
        basis = np.ascontiguousarray(bases[:, column])
        if parent < 0:
            frame = top @ skeleton.rest_local[joint]
        else:
            frame = (world[parent].reshape(-1, 4) @ skeleton.rest_local[joint]).reshape(
                count, 4, 4)
        world[joint] = np.matmul(frame, basis)
    return world


def played_root(motion: Motion, times: np.ndarray, factor: float = 1.0,
                keys: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The motion joint of ``scale_travel(retime(motion, times), factor)`` without the
    rest of the skeleton: its world transforms (K, 4, 4) and its parent frames (K, 4, 4)
    (``Motion.parent_frames``) on the output frames ``keys`` (all by default). The
    travel is stretched about output frame 0, which is played for it."""
    times = np.asarray(times, dtype=float).reshape(-1)
    keys = np.arange(len(times)) if keys is None else np.asarray(keys, dtype=np.int64)
    sample = np.concatenate((times[:1], times[keys]))
    world = _chain_world(motion, sample)
    joint = motion.motion_joint
    parent = int(motion.skeleton.parents[joint])
    rest = motion.skeleton.rest_local[joint]
    if parent < 0:
        frames = np.broadcast_to(motion.object_matrix @ rest, (len(keys), 4, 4))
    else:
        frames = world[parent][1:] @ rest
    root = world[joint][1:].copy()
    if factor != 1.0:
        start = world[joint][0, :2, 3].copy()
        root[:, :2, 3] = start + float(factor) * (root[:, :2, 3] - start)
    return root, frames


def played_bases(motion: Motion, times: np.ndarray, factor: float,
                 keys: np.ndarray) -> np.ndarray:
    """Every joint's bases (K, J, 4, 4) of ``scale_travel(retime(motion, times), factor)``
    on the output frames ``keys`` alone (no other frame played but the first)."""
    times = np.asarray(times, dtype=float).reshape(-1)
    keys = np.asarray(keys, dtype=np.int64).reshape(-1)
    bases = retimed_bases(motion, times[keys])
    if factor != 1.0:
        root, frames = played_root(motion, times, factor, keys)
        bases[:, motion.motion_joint] = inverse_similarity(frames) @ root
    return bases


def scale_travel(motion: Motion, factor: float) -> Motion:
    """``motion`` with its motion joint's horizontal world position ``p`` moved to
    ``p_0 + factor (p - p_0)`` (``p_0`` at the first frame): the ground path scaled about
    its start, its length times ``factor``; heights and rotations kept."""
    frames = motion.parent_frames()
    joint = motion.motion_joint
    world = motion.world[:, joint].copy()
    start = world[0, :2, 3].copy()
    world[:, :2, 3] = start + float(factor) * (world[:, :2, 3] - start)
    basis = motion.basis.copy()
    basis[:, joint] = inverse_similarity(frames) @ world
    return Motion(motion.skeleton, basis, motion.object_matrix, joint, motion.fps,
                  motion.legs, motion.contacts)
