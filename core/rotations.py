"""Vectorized rotations: quaternions (w, x, y, z), 3x3 matrices, Euler angles.

Conventions follow Blender's ``mathutils``:

* quaternions are ``(..., 4)`` arrays ``(w, x, y, z)``;
* matrices act on column vectors (``v' = M @ v``);
* Euler angles are ``(..., 3)`` arrays of the x, y and z angles in radians, whatever
  the order, and order ``'XYZ'`` means X is applied first: ``M = Rz @ Ry @ Rx``.
"""

from __future__ import annotations

import numpy as np

EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
_AXIS_INDEX = {"X": 0, "Y": 1, "Z": 2}


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``); shapes broadcast."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=-1,
    )


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate ``(w, -x, -y, -z)``: the inverse of a unit quaternion."""
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_inverse(q: np.ndarray) -> np.ndarray:
    """Inverse ``conj(q) / |q|^2`` for any non-zero quaternion."""
    q = np.asarray(q, dtype=float)
    return quat_conjugate(q) / np.sum(q * q, axis=-1, keepdims=True)


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions; a zero quaternion becomes the identity (never NaN)."""
    q = np.asarray(q, dtype=float)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    identity = np.broadcast_to(np.array([1.0, 0.0, 0.0, 0.0]), q.shape)
    safe = np.where(norm > 1e-300, norm, 1.0)
    return np.where(norm > 1e-300, q / safe, identity)


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4)."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    w = q[..., :1]
    xyz = q[..., 1:]
    t = 2.0 * np.cross(xyz, v)
    return v + w * t + np.cross(xyz, t)


def quat_from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Quaternion rotating by ``angle`` radians about the unit ``axis`` (..., 3)."""
    axis = np.asarray(axis, dtype=float)
    half = 0.5 * np.asarray(angle, dtype=float)[..., None]
    return np.concatenate((np.cos(half), np.sin(half) * axis), axis=-1)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (normalized first)."""
    w, x, y, z = np.moveaxis(quat_normalize(q), -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    matrices = np.empty(w.shape + (3, 3))
    matrices[..., 0, 0] = 1 - 2 * (yy + zz)
    matrices[..., 0, 1] = 2 * (xy - wz)
    matrices[..., 0, 2] = 2 * (xz + wy)
    matrices[..., 1, 0] = 2 * (xy + wz)
    matrices[..., 1, 1] = 1 - 2 * (xx + zz)
    matrices[..., 1, 2] = 2 * (yz - wx)
    matrices[..., 2, 0] = 2 * (xz - wy)
    matrices[..., 2, 1] = 2 * (yz + wx)
    matrices[..., 2, 2] = 1 - 2 * (xx + yy)
    return matrices


def quat_from_matrix(m: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) of rotation matrices (..., 3, 3), w >= 0 where possible.

    Shepperd's method: the largest of the four squared components picks the formula,
    so the result stays accurate near 180 degree rotations.
    """
    m = np.asarray(m, dtype=float)
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    trace = m00 + m11 + m22
    candidates = np.stack(
        (
            np.stack((1 + trace, m21 - m12, m02 - m20, m10 - m01), axis=-1),
            np.stack((m21 - m12, 1 + m00 - m11 - m22, m01 + m10, m02 + m20), axis=-1),
            np.stack((m02 - m20, m01 + m10, 1 - m00 + m11 - m22, m12 + m21), axis=-1),
            np.stack((m10 - m01, m02 + m20, m12 + m21, 1 - m00 - m11 + m22), axis=-1),
        ),
        axis=-2,
    )
    pick = np.argmax(np.stack((trace, m00, m11, m22), axis=-1), axis=-1)
    q = np.take_along_axis(candidates, pick[..., None, None], axis=-2)[..., 0, :]
    q = quat_normalize(q)
    return np.where(q[..., :1] < 0, -q, q)


def quat_make_continuous(q: np.ndarray) -> np.ndarray:
    """Flip signs along axis 0 so consecutive quaternions lie in the same hemisphere."""
    q = np.asarray(q, dtype=float)
    if len(q) < 2:
        return q.copy()
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.concatenate(([0], np.cumsum(dots < 0)))
    sign = np.where(flips % 2 == 1, -1.0, 1.0)
    return q * sign[:, None]


def _axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    """Elementary rotation matrices (..., 3, 3) about axis 0, 1 or 2."""
    c = np.cos(angle)
    s = np.sin(angle)
    one = np.ones_like(angle)
    zero = np.zeros_like(angle)
    if axis == 0:
        rows = ((one, zero, zero), (zero, c, -s), (zero, s, c))
    elif axis == 1:
        rows = ((c, zero, s), (zero, one, zero), (-s, zero, c))
    else:
        rows = ((c, -s, zero), (s, c, zero), (zero, zero, one))
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def _order_axes(order: str) -> tuple[int, int, int]:
    if order not in EULER_ORDERS:
        raise ValueError(f"unknown Euler order {order!r}: use one of {', '.join(EULER_ORDERS)}")
    return tuple(_AXIS_INDEX[letter] for letter in order)  # type: ignore[return-value]


def euler_to_matrix(angles: np.ndarray, order: str = "XYZ") -> np.ndarray:
    """Matrices (..., 3, 3) of Euler angles (..., 3) in radians, Blender semantics."""
    first, second, third = _order_axes(order)
    angles = np.asarray(angles, dtype=float)
    return (
        _axis_rotation(third, angles[..., third])
        @ _axis_rotation(second, angles[..., second])
        @ _axis_rotation(first, angles[..., first])
    )


def euler_to_quat(angles: np.ndarray, order: str = "XYZ") -> np.ndarray:
    """Quaternions of Euler angles (radians, Blender semantics)."""
    return quat_from_matrix(euler_to_matrix(angles, order))


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def _matrix_to_euler_pair(m: np.ndarray, order: str) -> tuple[np.ndarray, np.ndarray]:
    """Both Euler solutions (..., 3) of rotation matrices for ``order``.

    With ``M = R_k(c) R_j(b) R_i(a)`` and parity ``s`` (+1 for cyclic axis orders):
    ``b = asin(-s M[k,i])``, ``a = atan2(s M[k,j], M[k,k])``, ``c = atan2(s M[j,i], M[i,i])``.
    The second solution is ``(a + pi, pi - b, c + pi)``.
    """
    i, j, k = _order_axes(order)
    parity = 1.0 if (j - i) % 3 == 1 else -1.0
    m = np.asarray(m, dtype=float)
    cos_b = np.hypot(m[..., i, i], m[..., j, i])
    singular = cos_b < 2e-6  # like Blender (16 FLT_EPSILON): float32 input is noisy
    a = np.where(singular, 0.0, np.arctan2(parity * m[..., k, j], m[..., k, k]))
    b = np.arctan2(-parity * m[..., k, i], cos_b)
    c = np.where(
        singular,
        np.arctan2(-parity * m[..., i, j], m[..., j, j]),
        np.arctan2(parity * m[..., j, i], m[..., i, i]),
    )
    first = np.empty(m.shape[:-2] + (3,))
    first[..., i], first[..., j], first[..., k] = a, b, c
    second = np.empty_like(first)
    second[..., i] = _wrap(a + np.pi)
    second[..., j] = _wrap(np.pi - b)
    second[..., k] = _wrap(c + np.pi)
    return first, second


_FAR_FROM_GIMBAL_LOCK = 1.3  # radians of the middle angle (74 degrees; lock is at 90)


def _angular_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(np.abs(_wrap(a - b)), axis=-1)


def matrix_to_euler(
    matrices: np.ndarray, order: str = "XYZ", reference: np.ndarray | None = None
) -> np.ndarray:
    """Continuous Euler angles (N, 3) of rotation matrices (N, 3, 3), radians.

    Like ``mathutils``' ``to_euler(order, compat)`` applied frame after frame: of the
    two solutions each frame takes the one nearer the previous frame, angles are
    unwrapped (no +-180 degree jumps), and the first frame is brought nearest to
    ``reference`` (3,) by whole turns. Vectorized: branch switches are a cumulative
    parity, unwrapping is ``np.unwrap``.
    """
    first, second = _matrix_to_euler_pair(matrices, order)
    if first.ndim == 1:
        return first
    count = len(first)
    if count == 0:
        return first
    ref = None if reference is None else np.asarray(reference, dtype=float)
    start_second = ref is not None and _angular_distance(second[0], ref) < _angular_distance(
        first[0], ref
    )
    middle = _order_axes(order)[1]
    if np.abs(first[:, middle]).max() < _FAR_FROM_GIMBAL_LOCK:
        # away from gimbal lock the first solution is continuous: no branch switches
        chosen = second if start_second else first
    else:
        switch = _angular_distance(second[1:], first[:-1]) < _angular_distance(
            first[1:], first[:-1]
        )
        branch = (np.concatenate(([int(start_second)], switch.astype(int))).cumsum()) % 2
        chosen = np.where(branch[:, None] == 1, second, first)
    chosen = np.unwrap(chosen, axis=0)
    if ref is not None:
        turns = np.round((ref - chosen[0]) / (2.0 * np.pi))
        chosen = chosen + 2.0 * np.pi * turns
    return chosen


def quat_to_euler(
    q: np.ndarray, order: str = "XYZ", reference: np.ndarray | None = None
) -> np.ndarray:
    """Continuous Euler angles (N, 3) of quaternions (N, 4); see ``matrix_to_euler``."""
    return matrix_to_euler(quat_to_matrix(q), order, reference)


def yaw_quat(heading: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) of rotations by ``heading`` radians about +Z."""
    half = 0.5 * np.asarray(heading, dtype=float)
    zero = np.zeros_like(half)
    return np.stack((np.cos(half), zero, zero, np.sin(half)), axis=-1)


def matrix_to_euler_near(matrices: np.ndarray, order: str, references: np.ndarray) -> np.ndarray:
    """Euler angles (N, 3) of matrices (N, 3, 3), each frame nearest its own reference.

    Of the two solutions, each shifted by whole turns toward ``references`` (N, 3), the
    nearer one: unchanged rotations give back their reference values exactly.
    """
    references = np.asarray(references, dtype=float)
    first, second = _matrix_to_euler_pair(matrices, order)
    turn = 2.0 * np.pi
    candidates = [c + turn * np.round((references - c) / turn) for c in (first, second)]
    distances = [np.abs(c - references).sum(axis=-1) for c in candidates]
    return np.where((distances[1] < distances[0])[..., None], candidates[1], candidates[0])
