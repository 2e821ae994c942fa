"""Bind a motion to its path and re-solve it onto an edited path.

Binding, per frame f on the original curve C: progress s_f (arc length), path frame
R_f (rotation, see ``frames``) at u_f = u(s_f), and the residuals

    r_f = R_f^T (p_f - C(u_f))          translation, path frame, scene units
    q_f = quat(R_f)^-1 * root_q_f       orientation

Solve onto an edited curve C': u'_f = u'(s_f) (or the time parameter in TIME mode);
past either end the path continues straight along the end tangent; then

    p'_f = C'(u'_f) + R'_f r_f,         root_q'_f = quat(R'_f) * q_f.

With the unedited curve this reproduces the input to rounding. No per-frame loops.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .arc_length import ArcLengthTable
from .frames import HEADING, heading_components, heading_halves, path_frames
from .progress import TIME, check_progress_mode, progress_distances
from .rotations import quat_conjugate, quat_make_continuous, quat_multiply
from .track import RootTrack


@dataclass(frozen=True)
class PathBinding:
    """A motion stored relative to its path. Arrays are per frame (N, ...)."""

    frames: np.ndarray
    progress: str
    orientation: str
    u_time: np.ndarray
    distance: np.ndarray
    residual_translation: np.ndarray
    residual_rotation: np.ndarray
    original_length: float


@dataclass(frozen=True)
class SolvedMotion:
    """Root world motion on the edited path: ``positions`` (N, 3), ``rotations`` (N, 4)."""

    positions: np.ndarray
    rotations: np.ndarray
    parameters: np.ndarray
    path_length: float


def _path_points(curve, table: ArcLengthTable, distance: np.ndarray):
    """Points, tangents and parameters at arc lengths, extended straight past the ends."""
    u = table.u_of_s(distance)
    point, tangent = curve.evaluate(u, derivatives=1)
    beyond = distance - np.clip(distance, 0.0, table.length)
    outside = beyond != 0.0
    if outside.any():
        direction = tangent[outside]
        norm = np.linalg.norm(direction, axis=1, keepdims=True)
        direction = direction / np.where(norm > 0.0, norm, 1.0)
        point[outside] += beyond[outside, None] * direction
    return point, tangent, u


def bind(
    track: RootTrack,
    curve,
    progress: str = "PROJECTED",
    orientation: str = HEADING,
    backtrack_tolerance: float | None = None,
) -> PathBinding:
    """Store ``track`` relative to ``curve`` (the unedited fitted path)."""
    check_progress_mode(progress)
    table = ArcLengthTable.for_curve(curve)
    if not table.length > 0.0:
        raise ValueError("the path has zero length: fit with a clip whose root travels")
    u_time = track.time_parameter
    distance = progress_distances(
        progress, curve, table, track.positions, u_time, backtrack_tolerance
    )
    if progress == TIME:
        point, tangent = curve.evaluate(u_time, derivatives=1)
    else:
        point, tangent, _ = _path_points(curve, table, distance)
    rotation, frame_rotation = path_frames(tangent, orientation)
    residual = np.einsum("nji,nj->ni", rotation, track.positions - point)
    residual_rotation = quat_multiply(quat_conjugate(frame_rotation), track.rotations)
    return PathBinding(
        frames=track.frames,
        progress=progress,
        orientation=orientation,
        u_time=u_time,
        distance=distance,
        residual_translation=residual,
        residual_rotation=residual_rotation,
        original_length=table.length,
    )


def solve(binding: PathBinding, curve) -> SolvedMotion:
    """Root motion of ``binding`` re-solved onto ``curve`` (possibly edited)."""
    table = ArcLengthTable.for_curve(curve)
    if binding.progress == TIME:
        u = binding.u_time
        point, tangent = curve.evaluate(u, derivatives=1)
    else:
        point, tangent, u = _path_points(curve, table, binding.distance)
    if binding.orientation == HEADING:
        positions, rotations = _compose_heading(tangent, point, binding)
        return SolvedMotion(positions, rotations, u, table.length)
    rotation, frame_rotation = path_frames(tangent, binding.orientation)
    positions = point + np.einsum("nij,nj->ni", rotation, binding.residual_translation)
    rotations = quat_multiply(frame_rotation, binding.residual_rotation)
    return SolvedMotion(positions, quat_make_continuous(rotations), u, table.length)


def _compose_heading(tangent, point, binding: PathBinding):
    """``p' = C' + Rz r`` and ``q' = qz * q_res`` written out for rotations about +Z.

    Both factors are continuous in sign, so the product is too.
    """
    cosine, sine = heading_components(tangent)
    residual = binding.residual_translation
    positions = point.copy()
    positions[:, 0] += cosine * residual[:, 0] - sine * residual[:, 1]
    positions[:, 1] += sine * residual[:, 0] + cosine * residual[:, 1]
    positions[:, 2] += residual[:, 2]
    w0, z0 = heading_halves(cosine, sine)
    w, x, y, z = binding.residual_rotation.T
    rotations = np.stack(
        (w0 * w - z0 * z, w0 * x - z0 * y, w0 * y + z0 * x, w0 * z + z0 * w), axis=1
    )
    return positions, rotations
