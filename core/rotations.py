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
    norm = np.sqrt(np.einsum("...i,...i->...", q, q))[..., None]
    if norm.size and norm.min() > 1e-300:
        return q / norm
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


def column_normalized(matrices: np.ndarray) -> np.ndarray:
    """Matrices (..., 3, 3) with unit columns: a scaled rotation's scale divided out."""
    matrices = np.asarray(matrices, dtype=float)
    norms = np.sqrt(np.einsum("...ij,...ij->...j", matrices, matrices))
    return matrices / np.where(norms > 0.0, norms, 1.0)[..., None, :]  # zero columns stay


def quat_from_linear(linear: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) of the rotation in linear maps (..., 3, 3) that may carry
    a scale (divided out first)."""
    return quat_from_matrix(column_normalized(linear))


def quat_from_matrix(m: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) of rotation matrices (..., 3, 3), w >= 0 where possible.

    Shepperd's method: the largest of the four squared components picks the formula,
    so the result stays accurate near 180 degree rotations. The w formula (rotations
    under 120 degrees or so, most of a motion) is computed for all, the others only
    where they are picked.
    """
    m = np.asarray(m, dtype=float)
    flat = m.reshape(-1, 3, 3)
    m00, m11, m22 = flat[:, 0, 0], flat[:, 1, 1], flat[:, 2, 2]
    trace = m00 + m11 + m22
    q = np.empty((len(flat), 4))
    q[:, 0] = 1.0 + trace
    q[:, 1] = flat[:, 2, 1] - flat[:, 1, 2]
    q[:, 2] = flat[:, 0, 2] - flat[:, 2, 0]
    q[:, 3] = flat[:, 1, 0] - flat[:, 0, 1]
    others = np.flatnonzero(trace < np.maximum(np.maximum(m00, m11), m22))
    if len(others):
        q[others] = _quat_off_trace(flat[others])
    q = quat_normalize(q)  # degenerate (e.g. zero-scale) input: the identity
    q *= np.where(q[:, :1] < 0.0, -1.0, 1.0)
    return q.reshape(m.shape[:-2] + (4,))


def _quat_off_trace(m: np.ndarray) -> np.ndarray:
    """Unnormalized quaternions (M, 4) of matrices (M, 3, 3) whose largest diagonal
    element exceeds the trace: the formula of the x, y or z component, whichever is
    largest, each computed on its own rows only."""
    diagonal = np.stack((m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]), axis=1)
    pick = np.argmax(diagonal, axis=1)
    q = np.empty((len(m), 4))
    for axis in range(3):
        rows = np.flatnonzero(pick == axis)
        if not len(rows):
            continue
        r = m[rows]
        j, k = (axis + 1) % 3, (axis + 2) % 3  # cyclic: (x, y, z), (y, z, x), (z, x, y)
        q[rows, 0] = r[:, k, j] - r[:, j, k]
        q[rows, 1 + axis] = 1.0 + r[:, axis, axis] - r[:, j, j] - r[:, k, k]
        q[rows, 1 + j] = r[:, axis, j] + r[:, j, axis]
        q[rows, 1 + k] = r[:, axis, k] + r[:, k, axis]
    return q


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


_CYCLIC_PAIRS = ((0, 1), (1, 2), (2, 0))


def _quat_entries(q: np.ndarray):
    """``entry(r, c)``: element (r, c) of the rotation matrices of quaternions (..., 4),
    computed on demand (an Euler split needs five to seven of the nine)."""
    w, x, y, z = np.moveaxis(quat_normalize(q), -1, 0)
    components = (x, y, z)

    def entry(row: int, column: int) -> np.ndarray:
        if row == column:
            others = [components[axis] for axis in range(3) if axis != row]
            return 1.0 - 2.0 * (others[0] * others[0] + others[1] * others[1])
        third = 3 - row - column
        sign = -1.0 if (row, column) in _CYCLIC_PAIRS else 1.0  # (0, 1): 2 (xy - wz)
        return 2.0 * (components[row] * components[column] + sign * w * components[third])

    return entry


def _first_euler_solution(entry, order: str) -> np.ndarray:
    """The Euler solution (..., 3) with the middle angle in [-pi/2, pi/2].

    With ``M = R_k(c) R_j(b) R_i(a)`` and parity ``s`` (+1 for cyclic axis orders):
    ``b = asin(-s M[k,i])``, ``a = atan2(s M[k,j], M[k,k])``, ``c = atan2(s M[j,i], M[i,i])``.
    ``entry(r, c)`` gives the matrix elements (..., ).
    """
    i, j, k = _order_axes(order)
    parity = 1.0 if (j - i) % 3 == 1 else -1.0
    m_ii, m_ji = entry(i, i), entry(j, i)
    cos_b = np.hypot(m_ii, m_ji)
    singular = cos_b < 2e-6  # like Blender (16 FLT_EPSILON): float32 input is noisy
    first = np.empty(cos_b.shape + (3,))
    first[..., j] = np.arctan2(-parity * entry(k, i), cos_b)
    first[..., i] = np.arctan2(parity * entry(k, j), entry(k, k))
    first[..., k] = np.arctan2(parity * m_ji, m_ii)
    if np.any(singular):
        first[..., i] = np.where(singular, 0.0, first[..., i])
        first[..., k] = np.where(
            singular, np.arctan2(-parity * entry(i, j), entry(j, j)), first[..., k])
    return first


def _second_euler_solution(first: np.ndarray, order: str) -> np.ndarray:
    """The other solution of the same rotations: ``(a + pi, pi - b, c + pi)``, wrapped."""
    i, j, k = _order_axes(order)
    second = np.empty_like(first)
    second[..., i] = _wrap(first[..., i] + np.pi)
    second[..., j] = _wrap(np.pi - first[..., j])
    second[..., k] = _wrap(first[..., k] + np.pi)
    return second


def _angular_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(np.abs(_wrap(a - b)), axis=-1)


def _unwrap(angles: np.ndarray, steps: np.ndarray | None = None,
            offset: np.ndarray | None = None) -> np.ndarray:
    """Angles (N, 3) with whole turns removed from each frame-to-frame step (``np.unwrap``
    without its general-period bookkeeping), plus ``offset`` (3,) whole turns.

    ``steps``: ``np.diff(angles, axis=0)`` when the caller has it. Only steps over half a
    turn can hold whole turns: the correction is summed from those alone.
    """
    turn = 2.0 * np.pi
    if steps is None:
        steps = np.diff(angles, axis=0)
    unwrapped = angles + (0.0 if offset is None else offset)
    rows, axes = np.nonzero(np.abs(steps) > 0.5 * turn)
    if len(rows):
        turns = np.zeros_like(steps)
        turns[rows, axes] = np.round(steps[rows, axes] / turn)
        unwrapped[1:] -= turn * np.cumsum(turns, axis=0)
    return unwrapped


def _continuous_euler(first: np.ndarray, order: str, reference: np.ndarray | None):
    """Of each frame's two solutions the one nearer the previous frame, unwrapped."""
    if first.ndim == 1 or len(first) == 0:
        return first
    ref = None if reference is None else np.asarray(reference, dtype=float)
    start_second = ref is not None and _angular_distance(
        _second_euler_solution(first[0], order), ref) < _angular_distance(first[0], ref)
    # A frame's two solutions lie at least 2 pi apart (L1, wrapped), so switching can
    # only bring a frame nearer its predecessor on a step where the first solution
    # itself jumps by more than pi: only those steps are tested.
    # (a wrapped distance never exceeds the plain one: only steps whose plain L1 step is
    # over pi need the wrapped test)
    first_steps = np.diff(first, axis=0)
    plain = np.abs(first_steps).sum(axis=1)
    candidates = np.flatnonzero(plain > np.pi)
    steps = candidates[_angular_distance(first[candidates + 1], first[candidates]) > np.pi]
    switch = np.zeros(len(first), dtype=np.int64)
    switch[0] = int(start_second)
    if len(steps):
        after, before = first[steps + 1], first[steps]
        switch[steps + 1] = _angular_distance(_second_euler_solution(after, order), before) \
            < _angular_distance(after, before)
    on_second = np.flatnonzero(switch.cumsum() % 2)
    chosen, chosen_steps = first, first_steps
    if len(on_second):
        chosen = first.copy()
        chosen[on_second] = _second_euler_solution(first[on_second], order)
        chosen_steps = None
    offset = None  # whole turns bringing the first frame nearest the reference
    if ref is not None:
        offset = 2.0 * np.pi * np.round((ref - chosen[0]) / (2.0 * np.pi))
    return _unwrap(chosen, chosen_steps, offset)


def matrix_to_euler(
    matrices: np.ndarray, order: str = "XYZ", reference: np.ndarray | None = None
) -> np.ndarray:
    """Continuous Euler angles (N, 3) of rotation matrices (N, 3, 3), radians.

    Like ``mathutils``' ``to_euler(order, compat)`` applied frame after frame: of the
    two solutions each frame takes the one nearer the previous frame, angles are
    unwrapped (no +-180 degree jumps), and the first frame is brought nearest to
    ``reference`` (3,) by whole turns. Vectorized: branch switches are a cumulative
    parity, unwrapping a cumulative sum of whole turns.
    """
    matrices = np.asarray(matrices, dtype=float)
    first = _first_euler_solution(lambda row, column: matrices[..., row, column], order)
    return _continuous_euler(first, order, reference)


def quat_to_euler(
    q: np.ndarray, order: str = "XYZ", reference: np.ndarray | None = None
) -> np.ndarray:
    """Continuous Euler angles (N, 3) of quaternions (N, 4); see ``matrix_to_euler``.

    Only the matrix elements the split reads are formed from the quaternions.
    """
    return _continuous_euler(_first_euler_solution(_quat_entries(q), order), order, reference)


def yaw_quat(heading: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) of rotations by ``heading`` radians about +Z."""
    half = 0.5 * np.asarray(heading, dtype=float)
    zero = np.zeros_like(half)
    return np.stack((np.cos(half), zero, zero, np.sin(half)), axis=-1)


def quat_to_euler_near(q: np.ndarray, order: str, references: np.ndarray) -> np.ndarray:
    """Euler angles (N, 3) of quaternions (N, 4), each frame nearest its own reference.

    Of the two solutions, each shifted by whole turns toward ``references`` (N, 3), the
    nearer one: unchanged rotations give back their reference values (to rounding).
    """
    return _euler_near(_first_euler_solution(_quat_entries(q), order), order, references)


def _euler_near(first: np.ndarray, order: str, references: np.ndarray) -> np.ndarray:
    references = np.asarray(references, dtype=float)
    turn = 2.0 * np.pi
    candidates = [c + turn * np.round((references - c) / turn)
                  for c in (first, _second_euler_solution(first, order))]
    distances = [np.abs(c - references).sum(axis=-1) for c in candidates]
    return np.where((distances[1] < distances[0])[..., None], candidates[1], candidates[0])
