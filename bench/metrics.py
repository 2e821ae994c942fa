"""Measurements on root tracks: speed, standing runs, drift, distance to a path, angles."""

from __future__ import annotations

import numpy as np

from core.rotations import quat_conjugate, quat_multiply

STANDING_SPEED = 0.1  # m/s
STANDING_WINDOW = 0.25  # s


def rotation_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (N,) of the rotation between unit quaternions, accurate near zero (atan2)."""
    relative = quat_multiply(quat_conjugate(a), b)
    return 2.0 * np.arctan2(np.linalg.norm(relative[:, 1:], axis=1), np.abs(relative[:, 0]))


def horizontal_speed(positions: np.ndarray, fps: float) -> np.ndarray:
    """Horizontal speed (N,) per frame by central differences (one-sided at the ends)."""
    return np.linalg.norm(np.gradient(positions[:, :2], axis=0), axis=1) * fps


def standing_mask(positions: np.ndarray, fps: float) -> np.ndarray:
    """Frames covered by a 0.25 s window whose net horizontal speed is below 0.1 m/s."""
    count = len(positions)
    width = max(int(round(STANDING_WINDOW * fps)), 1)
    if count <= width:
        net = np.linalg.norm(positions[-1, :2] - positions[0, :2])
        return np.full(count, bool(net < STANDING_SPEED * (count - 1) / fps))
    starts = np.arange(count - width)
    net = np.linalg.norm(positions[starts + width, :2] - positions[starts, :2], axis=1)
    still = net < STANDING_SPEED * width / fps
    covered = np.zeros(count + 1)
    np.add.at(covered, starts[still], 1.0)
    np.add.at(covered, starts[still] + width + 1, -1.0)
    return np.cumsum(covered)[:count] > 0.5


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index ranges of the True runs of a boolean mask."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], mask.astype(np.int8), [0]))))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def run_drift(positions: np.ndarray, start: int, stop: int) -> float:
    """Max horizontal distance from the run's first position, over the run."""
    segment = positions[start:stop, :2]
    return float(np.linalg.norm(segment - segment[0], axis=1).max())


def _ray_distance(points: np.ndarray, origin: np.ndarray, direction: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(direction)
    if norm == 0.0:
        return np.linalg.norm(points - origin, axis=1)
    direction = direction / norm
    t = np.maximum((points - origin) @ direction, 0.0)
    return np.linalg.norm(origin + t[:, None] * direction - points, axis=1)


def distance_to_path(points: np.ndarray, curve, samples: int = 4000) -> np.ndarray:
    """Horizontal distance (N,) of points to the curve extended straight past both ends.

    The curve is a dense polyline; the extensions are the rays along the end tangents,
    which is where ``core.solve`` puts frames whose arc length is beyond the curve.
    """
    u = np.linspace(0.0, 1.0, samples)
    poly, tangent = curve.evaluate(u, derivatives=1)
    poly, tangent = poly[:, :2], tangent[:, :2]
    points = np.asarray(points, dtype=float)[:, :2]
    a, b = poly[:-1], poly[1:]
    ab = b - a
    length2 = np.maximum(np.sum(ab * ab, axis=1), 1e-300)
    out = np.empty(len(points))
    chunk = max(1, 2_000_000 // len(a))
    for lo in range(0, len(points), chunk):
        p = points[lo : lo + chunk, None, :]
        t = np.clip(np.sum((p - a) * ab, axis=2) / length2, 0.0, 1.0)
        d = np.linalg.norm(a + t[..., None] * ab - p, axis=2)
        out[lo : lo + chunk] = d.min(axis=1)
    out = np.minimum(out, _ray_distance(points, poly[-1], tangent[-1]))
    return np.minimum(out, _ray_distance(points, poly[0], -tangent[0]))
