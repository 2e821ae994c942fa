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

import numpy as np

from .contacts import intervals_of
from .motion import Motion
from .rotations import quat_from_matrix, quat_to_matrix
from .skeleton import inverse_similarity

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
    times = np.asarray(times, dtype=float).reshape(-1)
    last = len(motion) - 1
    if len(times) < 3:
        raise ValueError(f"a time warp needs at least 3 output frames, got {len(times)}")
    if not np.all(np.isfinite(times)) or times.min() < 0.0 or times.max() > last:
        raise ValueError(f"warp times must lie within the clip's frames 0-{last}")
    if np.any(np.diff(times) < 0.0):
        raise ValueError("warp times must not decrease")
    low = np.minimum(np.floor(times).astype(np.int64), last - 1)
    t = times - low
    basis = motion.basis
    rotation = quat_from_matrix(basis[..., :3, :3])
    blended = quat_slerp(rotation[low], rotation[low + 1], t[:, None])
    translation = basis[..., :3, 3]
    moved = translation[low] + t[:, None, None] * (translation[low + 1] - translation[low])
    result = np.zeros((len(times),) + basis.shape[1:])
    result[..., :3, :3] = quat_to_matrix(blended)
    result[..., :3, 3] = moved
    result[..., 3, 3] = 1.0
    return Motion(motion.skeleton, result, motion.object_matrix, motion.motion_joint,
                  motion.fps, motion.legs, carried_contacts(motion, times))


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
