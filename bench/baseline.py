"""A plain implementation of the original method (Gleicher, "Motion Path Editing", 2001).

This is the fair baseline the core engine is compared with. It follows the paper the
way a straightforward implementation would:

* the same path: the caller passes the same fitted curve (``core.fit.fit_path`` with the
  polynomial method), so both sides bend the motion onto identical control points;
* arc length by Euler steps: ``steps`` fixed steps in u (default du = 1e-3), summing the
  chords ``|C(u + du) - C(u)|`` into a table ``s_i``;
* per frame, the parameter at a given arc length by a **linear scan** of that table from
  its start, then linear interpolation inside the step (``search="bisect"`` swaps the
  scan for ``bisect.bisect_right``, to show how much of the gap is the scan);
* path frame: a rotation about +Z from the horizontal tangent (the core's ``HEADING``);
* residuals ``r_f = R_f^T (p_f - C(u_f))``, ``q_f = quat(R_f)^-1 root_q_f``, and the
  recomposition ``p'_f = C'(u'_f) + R'_f r_f``, ``q'_f = quat(R'_f) q_f``;
* past the end of a shorter edited path the motion goes on straight along the end tangent,
  as the core does, so both produce the same motion;
* the curve is evaluated point by point with de Boor's algorithm, in Python floats.

Per-frame work is in Python loops over floats (no numpy in the loops), which is the
fastest plain-Python form: the baseline is not handicapped by tiny numpy calls.
Only ``TIME`` and ``ARC_LENGTH`` progress exist here; closest-point (``PROJECTED``)
progress is the core's addition and has no counterpart in the paper.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

Vec = tuple[float, float, float]

TIME = "TIME"
ARC_LENGTH = "ARC_LENGTH"
DEFAULT_STEPS = 1000


class PlainBSpline:
    """Clamped uniform, non-rational B-spline (Blender NURBS with Endpoint), de Boor in floats."""

    def __init__(self, points: np.ndarray, order: int) -> None:
        control = [tuple(float(c) for c in p) for p in np.asarray(points, dtype=float)]
        count = len(control)
        spans = count - order + 1
        knots = [0.0] * order + [i / spans for i in range(1, spans)] + [1.0] * order
        self.order = order
        self.spans = spans
        self.control = control
        self.knots = knots
        # Derivative curve: order - 1 on the inner knots.
        derivative = []
        for i in range(count - 1):
            spacing = knots[i + order] - knots[i + 1]
            scale = (order - 1) / spacing if spacing > 0.0 else 0.0
            a, b = control[i], control[i + 1]
            derivative.append(((b[0] - a[0]) * scale, (b[1] - a[1]) * scale, (b[2] - a[2]) * scale))
        self.derivative = derivative
        self.derivative_knots = knots[1:-1]

    def _span(self, u: float) -> int:
        # Uniform interior knots: the span index follows from u directly.
        return self.order - 1 + min(max(int(u * self.spans), 0), self.spans - 1)

    @staticmethod
    def _de_boor(control: list[Vec], knots: list[float], order: int, span: int, u: float) -> Vec:
        base = span - order + 1
        d = [list(control[base + j]) for j in range(order)]
        for r in range(1, order):
            for j in range(order - 1, r - 1, -1):
                left = knots[base + j]
                right = knots[base + j + order - r]
                width = right - left
                alpha = (u - left) / width if width > 0.0 else 0.0
                a, b = d[j - 1], d[j]
                b[0] = (1.0 - alpha) * a[0] + alpha * b[0]
                b[1] = (1.0 - alpha) * a[1] + alpha * b[1]
                b[2] = (1.0 - alpha) * a[2] + alpha * b[2]
        x, y, z = d[order - 1]
        return x, y, z

    def point(self, u: float) -> Vec:
        return self._de_boor(self.control, self.knots, self.order, self._span(u), u)

    def tangent(self, u: float) -> Vec:
        # The derivative curve's spans are the same intervals, shifted by one knot.
        span = self._span(u) - 1
        return self._de_boor(self.derivative, self.derivative_knots, self.order - 1, span, u)


@dataclass
class EulerTable:
    """Arc length s_i at u_i = i / steps, by summing chords (Euler steps)."""

    u: list[float]
    s: list[float]

    @classmethod
    def build(cls, curve: PlainBSpline, steps: int = DEFAULT_STEPS) -> EulerTable:
        u = [i / steps for i in range(steps + 1)]
        s = [0.0]
        previous = curve.point(0.0)
        for value in u[1:]:
            current = curve.point(value)
            s.append(
                s[-1]
                + math.sqrt(
                    (current[0] - previous[0]) ** 2
                    + (current[1] - previous[1]) ** 2
                    + (current[2] - previous[2]) ** 2
                )
            )
            previous = current
        return cls(u, s)

    @property
    def length(self) -> float:
        return self.s[-1]

    def s_of_u(self, u: float) -> float:
        steps = len(self.u) - 1
        i = min(max(int(u * steps), 0), steps - 1)
        t = (u - self.u[i]) * steps
        return self.s[i] + t * (self.s[i + 1] - self.s[i])

    def u_of_s_linear(self, s: float) -> float:
        """Linear scan from the start of the table (s clamped to [0, length])."""
        table = self.s
        last = len(table) - 2
        i = 0
        while i < last and table[i + 1] < s:
            i += 1
        return self._interpolate(i, s)

    def u_of_s_bisect(self, s: float) -> float:
        i = min(max(bisect.bisect_right(self.s, s) - 1, 0), len(self.s) - 2)
        return self._interpolate(i, s)

    def _interpolate(self, i: int, s: float) -> float:
        s0, s1 = self.s[i], self.s[i + 1]
        t = (s - s0) / (s1 - s0) if s1 > s0 else 0.0
        t = min(max(t, 0.0), 1.0)
        return self.u[i] + t * (self.u[i + 1] - self.u[i])


def _heading(tx: float, ty: float, last: tuple[float, float]) -> tuple[float, float]:
    norm = math.hypot(tx, ty)
    if norm <= 1e-12:
        return last
    return tx / norm, ty / norm


def _heading_quat(c: float, s: float) -> tuple[float, float, float, float]:
    angle = math.atan2(s, c)
    return math.cos(0.5 * angle), 0.0, 0.0, math.sin(0.5 * angle)


def _qmul(a, b) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@dataclass
class BaselineBinding:
    """Per-frame lists: time parameter, arc length, residual translation and rotation."""

    progress: str
    u_time: list[float]
    distance: list[float]
    residual_translation: list[Vec]
    residual_rotation: list[tuple[float, float, float, float]]


def bind(
    positions: np.ndarray,
    rotations: np.ndarray,
    u_time: np.ndarray,
    curve_points: np.ndarray,
    order: int,
    progress: str = ARC_LENGTH,
    steps: int = DEFAULT_STEPS,
) -> BaselineBinding:
    """Store the motion relative to the (unedited) curve, frame by frame."""
    if progress not in (TIME, ARC_LENGTH):
        raise ValueError(f"the baseline has no {progress!r} progress")
    curve = PlainBSpline(curve_points, order)
    table = EulerTable.build(curve, steps)
    us = [float(u) for u in u_time]
    distance: list[float] = []
    residual_translation: list[Vec] = []
    residual_rotation: list[tuple[float, float, float, float]] = []
    heading = (1.0, 0.0)
    for (px, py, pz), q, u in zip(positions.tolist(), rotations.tolist(), us):
        distance.append(table.s_of_u(u))
        cx, cy, cz = curve.point(u)
        tx, ty, _ = curve.tangent(u)
        heading = _heading(tx, ty, heading)
        c, s = heading
        dx, dy, dz = px - cx, py - cy, pz - cz
        residual_translation.append((c * dx + s * dy, -s * dx + c * dy, dz))
        hw, hx, hy, hz = _heading_quat(c, s)
        residual_rotation.append(_qmul((hw, -hx, -hy, -hz), q))
    return BaselineBinding(progress, us, distance, residual_translation, residual_rotation)


def solve(
    binding: BaselineBinding,
    curve_points: np.ndarray,
    order: int,
    steps: int = DEFAULT_STEPS,
    search: str = "linear",
) -> tuple[np.ndarray, np.ndarray]:
    """Root positions (N, 3) and rotations (N, 4) on the edited curve."""
    curve = PlainBSpline(curve_points, order)
    table = EulerTable.build(curve, steps)
    length = table.length
    u_of_s = table.u_of_s_linear if search == "linear" else table.u_of_s_bisect
    end_point = curve.point(1.0)
    end_tangent = curve.tangent(1.0)
    end_norm = math.sqrt(sum(c * c for c in end_tangent)) or 1.0
    end_direction = tuple(c / end_norm for c in end_tangent)
    positions: list[Vec] = []
    rotations: list[tuple[float, float, float, float]] = []
    heading = (1.0, 0.0)
    previous = (1.0, 0.0, 0.0, 0.0)
    by_time = binding.progress == TIME
    for u_time, s, (rx, ry, rz), q in zip(
        binding.u_time,
        binding.distance,
        binding.residual_translation,
        binding.residual_rotation,
    ):
        if by_time:
            u = u_time
            cx, cy, cz = curve.point(u)
            tx, ty, tz = curve.tangent(u)
        elif s > length:
            beyond = s - length
            cx = end_point[0] + beyond * end_direction[0]
            cy = end_point[1] + beyond * end_direction[1]
            cz = end_point[2] + beyond * end_direction[2]
            tx, ty, tz = end_tangent
        else:
            u = u_of_s(max(s, 0.0))
            cx, cy, cz = curve.point(u)
            tx, ty, tz = curve.tangent(u)
        heading = _heading(tx, ty, heading)
        c, sn = heading
        positions.append((cx + c * rx - sn * ry, cy + sn * rx + c * ry, cz + rz))
        rotation = _qmul(_heading_quat(c, sn), q)
        if sum(a * b for a, b in zip(rotation, previous)) < 0.0:
            rotation = (-rotation[0], -rotation[1], -rotation[2], -rotation[3])
        rotations.append(rotation)
        previous = rotation
    return np.asarray(positions), np.asarray(rotations)
