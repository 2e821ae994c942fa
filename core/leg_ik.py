"""Analytic two-bone leg IK, vectorized over frames.

Given world hip, knee and ankle positions (N, 3) and a world ankle target (N, 3):

1. the knee turns about the bend-plane normal ``n`` until the hip-ankle distance is
   the target distance (law of cosines), so the knee stays in its bend plane;
2. the whole leg swings about the hip by the smallest rotation that takes the ankle
   direction onto the target direction.

The results are world rotations: ``thigh_delta`` applied about the hip to the thigh
(and everything below it), ``knee_delta`` applied about the knee to the shin before
the swing, ``shin_delta = thigh_delta @ knee_delta``. New world rotations are
``thigh_delta @ R_thigh`` and ``shin_delta @ R_shin``.

A straight leg has no bend plane of its own: ``hinge`` (the knee's axis, e.g. learnt
from the source with ``hinge_axis``) supplies it, see ``bend_normals``.

Reach: distances up to ``soft_from`` (default 98% of full extension) are met exactly;
beyond it the reach approaches ``max_extension`` (1 - 1e-4 of full extension)
exponentially and never exceeds it, so the knee neither locks straight nor pops.
Targets nearer than the leg can fold give a folded leg. Never NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .rotations import quat_conjugate, quat_multiply, quat_to_matrix

SOFT_FROM = 0.98
MAX_EXTENSION = 1.0 - 1e-4


@dataclass(frozen=True)
class TwoBoneSolution:
    """Per frame (N, ...): the two rotations as axis (3), cosine and sine, new knee and
    ankle positions (3), ``reach`` the target distance over full extension, ``clamped``
    where the target was beyond ``soft_from`` (the ankle then falls short of it).

    ``thigh_delta``, ``knee_delta`` and ``shin_delta`` give the (N, 3, 3) matrices.
    """

    thigh_axis: np.ndarray
    thigh_cos: np.ndarray
    thigh_sin: np.ndarray
    knee_axis: np.ndarray
    knee_cos: np.ndarray
    knee_sin: np.ndarray
    knee: np.ndarray
    ankle: np.ndarray
    reach: np.ndarray
    clamped: np.ndarray

    @property
    def thigh_delta(self) -> np.ndarray:
        """World rotation (N, 3, 3) of the thigh about the hip (the swing)."""
        return axis_angle_matrix(self.thigh_axis, self.thigh_cos, self.thigh_sin)

    @property
    def knee_delta(self) -> np.ndarray:
        """World rotation (N, 3, 3) of the shin about the knee, before the swing."""
        return axis_angle_matrix(self.knee_axis, self.knee_cos, self.knee_sin)

    @property
    def shin_delta(self) -> np.ndarray:
        """World rotation (N, 3, 3) of the shin: ``thigh_delta @ knee_delta``."""
        return self.thigh_delta @ self.knee_delta


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


def _normalize(v: np.ndarray, fallback: np.ndarray | None = None) -> np.ndarray:
    norm = np.sqrt(_dot(v, v))[..., None]
    good = norm > 1e-300
    unit = v / np.where(good, norm, 1.0)
    if fallback is None:
        return unit
    return np.where(good, unit, fallback)


def axis_angle_matrix(axis: np.ndarray, cosine: np.ndarray, sine: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) about unit ``axis`` (N, 3) by the angle of cosine/sine."""
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    c, s = cosine, sine
    t = 1.0 - c
    tx, ty, tz = t * x, t * y, t * z  # each product made once: (t x) y is t x y
    txy, txz, tyz = tx * y, tx * z, ty * z
    sx, sy, sz = s * x, s * y, s * z
    matrix = np.empty(axis.shape[:-1] + (3, 3))
    matrix[..., 0, 0] = c + tx * x
    matrix[..., 0, 1] = txy - sz
    matrix[..., 0, 2] = txz + sy
    matrix[..., 1, 0] = txy + sz
    matrix[..., 1, 1] = c + ty * y
    matrix[..., 1, 2] = tyz - sx
    matrix[..., 2, 0] = txz - sy
    matrix[..., 2, 1] = tyz + sx
    matrix[..., 2, 2] = c + tz * z
    return matrix


def rotate(axis: np.ndarray, cosine, sine, vectors: np.ndarray) -> np.ndarray:
    """Rodrigues: ``vectors`` (N, 3) turned about unit ``axis`` (N, 3) by cosine/sine."""
    cosine = np.asarray(cosine)[..., None]
    sine = np.asarray(sine)[..., None]
    along = _dot(axis, vectors)[..., None] * axis
    return cosine * vectors + sine * _cross(axis, vectors) + (1.0 - cosine) * along


def swing(a: np.ndarray, b: np.ndarray, fallback_axis: np.ndarray):
    """Smallest rotations taking unit vectors ``a`` onto unit vectors ``b`` (N, 3), as
    (axis, cosine, sine). Opposite vectors turn half a turn about ``fallback_axis``
    (made perpendicular to ``a``)."""
    cross = _cross(a, b)
    cosine = np.clip(_dot(a, b), -1.0, 1.0)
    sine = np.sqrt(_dot(cross, cross))
    axis = cross / np.maximum(sine, 1e-300)[..., None]
    degenerate = sine <= 1e-12
    if np.any(degenerate):
        # Near-parallel vectors (cosine ~ 1) give the identity whatever the axis.
        perpendicular = fallback_axis - _dot(fallback_axis, a)[..., None] * a
        perpendicular = _normalize(perpendicular, np.broadcast_to([1.0, 0.0, 0.0], a.shape))
        axis = np.where(degenerate[..., None], perpendicular, axis)
    return axis, cosine, sine


def rotation_between(a: np.ndarray, b: np.ndarray, fallback_axis: np.ndarray) -> np.ndarray:
    """Matrices (N, 3, 3) of ``swing(a, b, fallback_axis)``."""
    return axis_angle_matrix(*swing(a, b, fallback_axis))


def soft_reach(distance: np.ndarray, soft_from: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """``distance`` below ``soft_from``; above it an exponential approach to ``limit``.

    ``d' = s + (L - s)(1 - exp(-(d - s)/(L - s)))``: continuous with slope 1 at ``s``.
    """
    distance = np.asarray(distance, dtype=float)
    soft_from = np.minimum(soft_from, limit)
    span = np.maximum(limit - soft_from, 1e-300)
    excess = np.maximum(distance - soft_from, 0.0)
    softened = soft_from + span * -np.expm1(-excess / span)
    return np.where(distance > soft_from, np.minimum(softened, limit), distance)


def knee_angle(hip: np.ndarray, knee: np.ndarray, ankle: np.ndarray) -> np.ndarray:
    """Knee bend (N,) in radians: 0 for a straight leg, the angle between thigh and shin."""
    thigh = knee - hip
    shin = ankle - knee
    return np.arctan2(np.linalg.norm(np.cross(thigh, shin), axis=-1), _dot(thigh, shin))


def hinge_axis(thigh_rotation: np.ndarray, hip, knee, ankle, fallback=None) -> np.ndarray:
    """The knee's bend axis (3,) in the thigh's frame, from a motion (N frames).

    The bend normals ``(knee - hip) x (ankle - knee)`` in the thigh frame, summed (so
    bent frames count most) and normalized. ``fallback`` (3,) when the leg never bends.
    """
    rotation = np.asarray(thigh_rotation, dtype=float)
    rotation = rotation / np.linalg.norm(rotation[..., :, 0], axis=-1)[..., None, None]
    normal = np.cross(np.asarray(knee) - hip, np.asarray(ankle) - knee)
    local = np.einsum("nji,nj->i", rotation, normal)
    norm = np.linalg.norm(local)
    scale = np.linalg.norm(np.asarray(knee) - hip, axis=-1) * np.linalg.norm(
        np.asarray(ankle) - knee, axis=-1
    )
    if norm > 1e-3 * float(np.sum(scale)):
        return local / norm
    return np.array([1.0, 0.0, 0.0]) if fallback is None else _normalize(np.asarray(fallback))


def bend_normals(hip, knee, ankle, hinge: np.ndarray, weight: float = 0.1) -> np.ndarray:
    """Bend-plane normals (N, 3): the actual plane's where the knee is bent forward, the
    ``hinge`` direction (N, 3, world, unit) where it is straight or bent backward.

    With ``c = u x v / (|u||v|)`` (length: the sine of the bend) and ``f = c . hinge``:
    ``n = normalize(c - min(f, 0) hinge + weight * hinge)``. Bent forward more than a
    few degrees the actual plane wins, so the IK keeps the knee in it; a straight or
    slightly hyperextended knee falls back on the hinge; never degenerate (its hinge
    part is at least ``weight``) and continuous in the pose.
    """
    thigh = np.asarray(knee, dtype=float) - hip
    shin = np.asarray(ankle, dtype=float) - knee
    size = np.linalg.norm(thigh, axis=-1) * np.linalg.norm(shin, axis=-1)
    normal = np.cross(thigh, shin) / np.maximum(size, 1e-300)[..., None]
    forward = _dot(normal, hinge)
    normal = normal + (weight - np.minimum(forward, 0.0))[..., None] * hinge
    return _normalize(normal, hinge)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products of (N, 3) arrays (cheaper than ``np.cross`` for small vectors)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


# Component-major ("structure of arrays") helpers: vectors are (3, N), so every
# operation runs over N contiguous numbers instead of N rows of 3.


def _soa(v: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(v, dtype=float).reshape(-1, 3).T)


def _dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(a.shape)
    np.multiply(a[1], b[2], out=out[0])
    out[0] -= a[2] * b[1]
    np.multiply(a[2], b[0], out=out[1])
    out[1] -= a[0] * b[2]
    np.multiply(a[0], b[1], out=out[2])
    out[2] -= a[1] * b[0]
    return out


def _unit_clip(values: np.ndarray) -> np.ndarray:
    """``values`` clipped to -1..1 (``np.clip``'s values, without its dispatch)."""
    return np.minimum(np.maximum(values, -1.0), 1.0)


def _rotate3(axis, cosine, sine, vectors) -> np.ndarray:
    along = _dot3(axis, vectors) * (1.0 - cosine)
    return cosine * vectors + sine * _cross3(axis, vectors) + along * axis


def _perpendicular3(u: np.ndarray) -> np.ndarray:
    """Unit vectors (3, N) perpendicular to unit vectors ``u`` (3, N)."""
    side = np.stack((-u[1], u[0], np.zeros_like(u[0])))  # u x z
    other = np.stack((np.zeros_like(u[0]), u[2], -u[1]))  # u x x
    side = np.where(_dot3(side, side) > 1e-6, side, other)
    return side / np.sqrt(_dot3(side, side))


def two_bone_ik(
    hip: np.ndarray,
    knee: np.ndarray,
    ankle: np.ndarray,
    target: np.ndarray,
    bend_normal: np.ndarray | None = None,
    soft_from: np.ndarray | float | None = None,
    max_extension: float = MAX_EXTENSION,
    hinge: np.ndarray | None = None,
    hinge_weight: float = 0.1,
) -> TwoBoneSolution:
    """Two-bone IK for hip-knee-ankle chains (N, 3 each, world) toward ``target`` (N, 3).

    ``bend_normal`` (N, 3): the knee's bend-plane normal; default: the pose's own
    ``(knee - hip) x (ankle - knee)``, leaning on the unit ``hinge`` (N, 3) when given
    exactly as ``bend_normals`` does, or any perpendicular for a straight leg. The
    shin turns from the thigh's direction about ``+n``. ``soft_from``: distance (N,) or
    scalar up to which the target is met exactly (default ``SOFT_FROM`` of full
    extension; ``foot_lock`` passes at least the pose's own hip-ankle distance, so a
    pose already that straight is kept).

    No trigonometry: in the bend plane the shin is ``b_p (cos phi u + sin phi w)`` with
    ``w = n x u``, and the knee's turn follows from the old and new (cos, sin) pairs.
    """
    hip3, knee3, ankle3, target3 = (_soa(x) for x in (hip, knee, ankle, target))
    thigh = knee3 - hip3
    shin = ankle3 - knee3
    a = np.sqrt(_dot3(thigh, thigh))
    b = np.sqrt(_dot3(shin, shin))
    u = thigh / np.maximum(a, 1e-300)
    if bend_normal is None:
        n = _cross3(thigh, shin)
        if hinge is not None:
            # See ``bend_normals``: the hinge where the knee is straight or bent backward.
            n = n / np.maximum(a * b, 1e-300)
            axis = _soa(hinge)
            n = n + (hinge_weight - np.minimum(_dot3(n, axis), 0.0)) * axis
    else:
        n = _soa(bend_normal)
    n = n - _dot3(n, u) * u
    size = _dot3(n, n)
    if (size <= 1e-24).any():
        n = np.where(size > 1e-24, n, _perpendicular3(u))
        size = _dot3(n, n)
    n = n / np.sqrt(size)
    w = _cross3(n, u)
    # The shin: along n (kept) plus its part in the bend plane at angle phi0 from u.
    along = _dot3(shin, n)
    x0 = _dot3(shin, u)
    y0 = _dot3(shin, w)
    b_p = np.sqrt(x0 * x0 + y0 * y0)
    safe_bp = np.maximum(b_p, 1e-300)
    cos0, sin0 = x0 / safe_bp, y0 / safe_bp
    base = a * a + b * b
    full = np.sqrt(base + 2.0 * a * b_p)
    folded = np.sqrt(np.maximum(base - 2.0 * a * b_p, 0.0))
    offset = target3 - hip3
    distance = np.sqrt(_dot3(offset, offset))
    limit = max_extension * full
    soft = SOFT_FROM * full if soft_from is None else np.maximum(soft_from, 0.0)
    reach = soft_reach(distance, soft, limit)
    clamped = distance > np.minimum(soft, limit)
    reach = np.maximum(reach, folded * (1.0 + 1e-9) + 1e-12 * full)
    cos1 = _unit_clip((reach * reach - base) / np.maximum(2.0 * a * b_p, 1e-300))
    sin1 = np.sqrt(1.0 - cos1 * cos1)
    knee_cos = cos1 * cos0 + sin1 * sin0
    knee_sin = sin1 * cos0 - cos1 * sin0
    bent_leg = thigh + along * n + (b_p * cos1) * u + (b_p * sin1) * w
    length = np.sqrt(_dot3(bent_leg, bent_leg))
    current = bent_leg / np.maximum(length, 1e-300)
    wanted = offset / np.maximum(distance, 1e-300)
    if (distance <= 1e-300).any():
        wanted = np.where(distance > 1e-300, wanted, current)
    # The swing: the smallest rotation taking ``current`` onto ``wanted``.
    cross = _cross3(current, wanted)
    thigh_cos = _unit_clip(_dot3(current, wanted))
    thigh_sin = np.sqrt(_dot3(cross, cross))
    thigh_axis = cross / np.maximum(thigh_sin, 1e-300)
    degenerate = thigh_sin <= 1e-12
    if degenerate.any():
        # Parallel: any axis (the identity); opposite: half a turn about n.
        thigh_axis = np.where(degenerate, n, thigh_axis)
    return TwoBoneSolution(
        thigh_axis=thigh_axis.T,
        thigh_cos=thigh_cos,
        thigh_sin=thigh_sin,
        knee_axis=n.T,
        knee_cos=knee_cos,
        knee_sin=knee_sin,
        knee=(hip3 + _rotate3(thigh_axis, thigh_cos, thigh_sin, thigh)).T,
        ankle=(hip3 + length * wanted).T,
        reach=distance / np.maximum(full, 1e-300),
        clamped=clamped,
    )


def foot_orientation(
    source_rotation: np.ndarray, source_path: np.ndarray, edited_path: np.ndarray
) -> np.ndarray:
    """World foot rotations (N, 3, 3) that keep the source foot's orientation relative
    to the path: ``R(q'_path) R(q_path)^T R_source`` with path frames as quaternions
    (N, 4) (or one (4,) each, for a contact anchored at one frame)."""
    change = quat_to_matrix(quat_multiply(edited_path, quat_conjugate(source_path)))
    return change @ np.asarray(source_rotation, dtype=float)


def apply_solution(
    solution: TwoBoneSolution, thigh_rotation: np.ndarray, shin_rotation: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """New world rotations (N, 3, 3) of the thigh and the shin from their current ones."""
    return solution.thigh_delta @ thigh_rotation, solution.shin_delta @ shin_rotation
