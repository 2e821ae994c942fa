"""Path frames: the moving coordinate frame the motion is stored relative to.

``HEADING``: rotation about +Z only, from the horizontal tangent (a path going uphill
does not pitch the character). ``TANGENT``: x along the full 3D tangent, z as close to
world up as possible (the original method). Where the tangent vanishes (a standing
actor, a degenerate curve) the last valid frame is kept: never NaN, never a flip.
"""

from __future__ import annotations

import numpy as np

from .rotations import quat_from_matrix

HEADING = "HEADING"
TANGENT = "TANGENT"
ORIENTATIONS = (HEADING, TANGENT)

_RELATIVE_ZERO = 1e-9


def _fill_invalid(values: np.ndarray, valid: np.ndarray, default: np.ndarray) -> np.ndarray:
    """Replace rows where ``valid`` is False by the last valid row (first valid before)."""
    if valid.all():
        return values
    if not valid.any():
        return np.broadcast_to(default, values.shape).copy()
    index = np.where(valid, np.arange(len(valid)), -1)
    index = np.maximum.accumulate(index)
    index[index < 0] = int(np.argmax(valid))
    return values[index]


def path_frames(tangents: np.ndarray, orientation: str = HEADING) -> tuple[np.ndarray, np.ndarray]:
    """Path frames as matrices (N, 3, 3) and quaternions (N, 4).

    Matrix columns are the path's forward, left and up axes; ``tangents`` (N, 3) are
    curve derivatives of any length.
    """
    if orientation not in ORIENTATIONS:
        raise ValueError(f"unknown orientation {orientation!r}: use HEADING or TANGENT")
    tangents = np.asarray(tangents, dtype=float)
    if orientation == HEADING:
        return _heading_frames(tangents)
    else:
        horizontal = tangents
        norm = np.linalg.norm(tangents, axis=1)
    scale = max(float(norm.max(initial=0.0)), 1e-300)
    forward = horizontal / np.where(norm > 0, norm, 1.0)[:, None]
    up = np.array([0.0, 0.0, 1.0])
    side = np.cross(up, forward)
    side_norm = np.linalg.norm(side, axis=1)
    valid = (norm > _RELATIVE_ZERO * scale) & (side_norm > 1e-9)
    left = side / np.where(side_norm > 0, side_norm, 1.0)[:, None]
    above = np.cross(forward, left)
    matrices = _fill_invalid(np.stack((forward, left, above), axis=2), valid, np.eye(3))
    return matrices, quat_from_matrix(matrices)


def _heading_frames(tangents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotations about +Z that turn +X onto the horizontal tangent."""
    cosine, sine = heading_components(tangents)
    matrices = np.zeros((len(tangents), 3, 3))
    matrices[:, 0, 0] = cosine
    matrices[:, 1, 0] = sine
    matrices[:, 0, 1] = -sine
    matrices[:, 1, 1] = cosine
    matrices[:, 2, 2] = 1.0
    return matrices, heading_quaternions(cosine, sine)


def heading_components(tangents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cosine and sine (N,) of the heading of tangents (N, 3); last valid where zero."""
    norm = np.hypot(tangents[:, 0], tangents[:, 1])
    valid = norm > _RELATIVE_ZERO * max(float(norm.max(initial=0.0)), 1e-300)
    if valid.all():  # the usual path: no frame to fill (the same quotients)
        return tangents[:, 0] / norm, tangents[:, 1] / norm
    safe = np.where(valid, norm, 1.0)
    cosine = np.where(valid, tangents[:, 0] / safe, 1.0)
    sine = np.where(valid, tangents[:, 1] / safe, 0.0)
    if not valid.all():
        cosine = _fill_invalid(cosine, valid, np.array(1.0))
        sine = _fill_invalid(sine, valid, np.array(0.0))
    return cosine, sine


def heading_halves(cosine: np.ndarray, sine: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``w`` and ``z`` (N,) of the quaternions of rotations about +Z, continuous in sign.

    ``q`` is proportional to ``(1 + cos, 0, 0, sin)`` (``(0, 0, 0, 1)`` at 180 degrees);
    the sign flips where it would jump hemispheres from one frame to the next.
    """
    w = 1.0 + cosine
    norm = np.sqrt(w * w + sine * sine)
    half_turn = norm < 1e-12
    if half_turn.any():
        safe = np.where(half_turn, 1.0, norm)
        w = np.where(half_turn, 0.0, w / safe)
        z = np.where(half_turn, 1.0, sine / safe)
    else:  # the same quotients, no turn to fill
        w, z = w / norm, sine / norm
    if len(w) > 1:
        jumps = w[1:] * w[:-1] + z[1:] * z[:-1] < 0
        if jumps.any():  # else every sign is +1
            flips = np.concatenate(([0], np.cumsum(jumps)))
            sign = 1.0 - 2.0 * (flips % 2)
            w, z = w * sign, z * sign
    return w, z


def heading_quaternions(cosine: np.ndarray, sine: np.ndarray) -> np.ndarray:
    """Quaternions (N, 4) of rotations about +Z, continuous in sign."""
    w, z = heading_halves(cosine, sine)
    zero = np.zeros_like(w)
    return np.stack((w, zero, zero, z), axis=1)
