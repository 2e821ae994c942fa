"""Follow a drawn curve: the clip starts at the curve's start, facing along it.

The motion is bound to its fitted path ``C`` (``core.solve.bind``) and solved onto the
drawn curve ``D`` as onto an edited ``C``: ``p'_f = D(u'(s_f)) + R'_f r_f``. At the
start that is the rigid ground transform ``T`` (``follow_transform``: a turn by
``theta`` about the up axis and a translation) which takes the fitted path's start
point and start heading (as the solve's frames see them) onto the drawn curve's:

    T(x) = Rz(theta) (x - C(0)) + D(0),   theta = heading_D(0) - heading_C(0)

exactly on the first frame where its arc length ``s_0`` is 0 (Arc Length progress;
Projected's smoothing starts a few cm in, where T holds while both curves run straight
from their starts), so the character starts on the curve's start facing along it;
later frames follow the curve by arc length. A closed (cyclic) drawn curve wraps: the
character walks round it for as long as the clip goes (``core.solve``). Units: scene
units, radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .arc_length import ArcLengthTable
from .frames import heading_components
from .rotations import quat_multiply
from .solve import PathBinding, SolvedMotion, _path_points, solve


def check_drawn(curve) -> ArcLengthTable:
    """The arc-length table of a curve to follow; ``ValueError`` when it has no length."""
    table = ArcLengthTable.for_curve(curve)
    if not table.length > 0.0:
        raise ValueError("the curve to follow has no length: give it two points apart")
    return table


@dataclass(frozen=True)
class GroundTransform:
    """``x -> Rz(angle) (x - origin) + target``: a turn about +Z and a ground move."""

    origin: np.ndarray  # (3,)
    target: np.ndarray  # (3,)
    angle: float  # radians, counter-clockwise seen from above

    def points(self, points: np.ndarray) -> np.ndarray:
        """Points (N, 3) moved."""
        cosine, sine = np.cos(self.angle), np.sin(self.angle)
        offset = np.asarray(points, dtype=float) - self.origin
        moved = offset.copy()
        moved[:, 0] = cosine * offset[:, 0] - sine * offset[:, 1]
        moved[:, 1] = sine * offset[:, 0] + cosine * offset[:, 1]
        return moved + self.target

    def rotations(self, rotations: np.ndarray) -> np.ndarray:
        """Unit quaternions (N, 4) (w, x, y, z) turned by ``angle`` about +Z."""
        half = 0.5 * self.angle
        turn = np.array([np.cos(half), 0.0, 0.0, np.sin(half)])
        return quat_multiply(np.broadcast_to(turn, np.shape(rotations)), rotations)


def _frame_at(binding: PathBinding, curve, table: ArcLengthTable, distance: float):
    """The solve's path frame on ``curve`` at arc length ``distance``: point (3,), heading."""
    point, tangent, _ = _path_points(curve, table, np.array([distance]),
                                     binding.heading_window, binding.point_window)
    cosine, sine = heading_components(tangent)
    return point[0], float(np.arctan2(sine[0], cosine[0]))


def follow_transform(binding: PathBinding, fitted, drawn) -> GroundTransform:
    """The rigid ground transform that takes the fitted path's start frame (point and
    heading, with the binding's windows) onto the drawn curve's start frame."""
    origin, heading = _frame_at(binding, fitted, ArcLengthTable.for_curve(fitted), 0.0)
    target, drawn_heading = _frame_at(binding, drawn, check_drawn(drawn), 0.0)
    angle = float(np.angle(np.exp(1j * (drawn_heading - heading))))
    return GroundTransform(origin, target, angle)


def follow(binding: PathBinding, drawn, frames: np.ndarray | None = None) -> SolvedMotion:
    """The root motion of ``binding`` (bound to its fitted path) on the drawn curve:
    ``core.solve.solve`` onto it, after ``check_drawn``."""
    check_drawn(drawn)
    return solve(binding, drawn, frames)
