"""Arc length of a curve, s(u), and its inverse u(s), vectorized.

The table holds the exact arc length (Gauss-Legendre quadrature, ``nodes`` points on
each of ``subdivisions`` pieces of every knot span) at breakpoints ``u_j``, plus the
speed ``|C'(u_j)|``. Between breakpoints ``s(u)`` is the cubic Hermite interpolant of
those values and slopes (error O(h^4)), and ``u(s)`` inverts that cubic by Newton's
method, so ``u(s(u)) = u`` to rounding whatever the curve. Units: ``s`` in scene units.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cache, cached_property, lru_cache

import numpy as np

from . import curves

SpeedFunction = Callable[[np.ndarray], np.ndarray]


def curve_speed(curve) -> SpeedFunction:
    """``|dC/du|`` of a curve from ``core.curves``."""

    def speed(u: np.ndarray) -> np.ndarray:
        return curves.speed(curve, u)

    return speed


@dataclass(frozen=True)
class ArcLengthTable:
    """Breakpoints ``u`` (M,), cumulative arc length ``s`` (M,), speed ``ds/du`` (M,) and
    ``end_speed`` (M-1,): the speed at the end of each interval, from its own side (a
    Bezier's segments each take an equal share of u, so where two segments of unequal
    length meet the speed jumps; None: the same as ``speed[1:]``)."""

    u: np.ndarray
    s: np.ndarray
    speed: np.ndarray
    end_speed: np.ndarray | None = None

    @property
    def length(self) -> float:
        """Total arc length, scene units."""
        return float(self.s[-1])

    @classmethod
    def from_speed(
        cls,
        speed: SpeedFunction,
        breakpoints: np.ndarray,
        subdivisions: int | None = None,
        nodes: int = 6,
    ) -> ArcLengthTable:
        """Integrate ``speed`` between breakpoints, each span cut in ``subdivisions`` pieces.

        By default at least 8 pieces a span and 256 in all (Hermite error ~1e-8 relative).
        """
        spans = np.asarray(breakpoints, dtype=float)
        if subdivisions is None:
            subdivisions = max(8, -(-256 // max(len(spans) - 1, 1)))
        u, widths, queries = _quadrature(spans.tobytes(), int(subdivisions), int(nodes))
        speeds = speed(queries)  # one evaluation
        count = widths.size * nodes
        piece_speed = speeds[:count].reshape(widths.size, nodes)
        start_speed, end_speed = np.split(speeds[count:], 2)
        pieces = piece_speed @ _gauss_legendre(nodes)[1] * widths / 2.0
        s = np.concatenate(([0.0], np.cumsum(pieces)))
        return cls(u=u.copy(), s=s, speed=np.append(start_speed, end_speed[-1]),
                   end_speed=end_speed)

    def stretched(self, factor: float) -> ArcLengthTable:
        """The table of this curve scaled by ``factor`` about any point (its lengths and
        speeds times ``factor``, its breakpoints kept): also of a curve on the floor
        stretched on the ground (``core.timing_path.stretched_curve``)."""
        end_speed = None if self.end_speed is None else self.end_speed * factor
        return ArcLengthTable(self.u, self.s * factor, self.speed * factor, end_speed)

    @property
    def _end_speed(self) -> np.ndarray:
        return self.speed[1:] if self.end_speed is None else self.end_speed

    @classmethod
    def for_curve(cls, curve, subdivisions: int | None = None, nodes: int = 6) -> ArcLengthTable:
        """Table of a curve from ``core.curves`` over its knot spans or segments."""
        return cls.from_speed(curve_speed(curve), curve.breakpoints(), subdivisions, nodes)

    def _pieces(self, index: np.ndarray):
        width = self.u[index + 1] - self.u[index]
        return (
            self.s[index],
            self.s[index + 1],
            self.speed[index] * width,
            self._end_speed[index] * width,
            width,
        )

    def s_of_u(self, u: np.ndarray) -> np.ndarray:
        """Arc length from the start to parameter ``u`` (clamped to [0, 1])."""
        u = np.clip(np.asarray(u, dtype=float), self.u[0], self.u[-1])
        index = np.clip(np.searchsorted(self.u, u, side="right") - 1, 0, len(self.u) - 2)
        s0, s1, m0, m1, width = self._pieces(index)
        t = (u - self.u[index]) / width
        return _hermite(s0, s1, m0, m1, t)

    def u_of_s(self, s: np.ndarray, iterations: int = 2) -> np.ndarray:
        """Parameter at arc length ``s`` (clamped to [0, length]); inverse of ``s_of_u``.

        Per interval, ``s(t) - s_0 = a1 t + a2 t^2 + a3 t^3`` (the Hermite piece) and the
        start ``t(f) = b1 f + b2 f^2 + b3 f^3``, the Hermite interpolant of the inverse
        (end slopes ``chord / speed``, clamped to keep it monotone), already O(h^4);
        Newton steps on the forward cubic then polish to rounding. One gather per query.
        """
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        index = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.s) - 2)
        s0, inverse_chord, a1, a2, a3, b1, b2, b3, u0, width, floor, a2_2, a3_3 = np.take(
            self._inverse_coefficients, index, axis=1
        )
        offset = s - s0
        fraction = offset * inverse_chord
        # in place, in the order written: t = clip(((b3 f + b2) f + b1) f, 0, 1), then
        # t = clip(t - (((a3 t + a2) t + a1) t - offset) / max((3 a3 t + 2 a2) t + a1, floor))
        t = b3 * fraction
        t += b2
        t *= fraction
        t += b1
        t *= fraction
        np.clip(t, 0.0, 1.0, out=t)
        value, slope = np.empty_like(t), np.empty_like(t)
        for _ in range(iterations):
            np.multiply(a3, t, out=value)
            value += a2
            value *= t
            value += a1
            value *= t
            value -= offset
            np.multiply(a3_3, t, out=slope)
            slope += a2_2
            slope *= t
            slope += a1
            np.maximum(slope, floor, out=slope)
            value /= slope
            np.subtract(t, value, out=t)
            np.clip(t, 0.0, 1.0, out=t)
        t *= width
        t += u0
        return t

    @cached_property
    def _inverse_coefficients(self) -> np.ndarray:
        """(13, M-1) rows: s0, 1/chord, a1..a3, b1..b3, u0, width of every interval, and
        for Newton's slope ``(3 a3 t + 2 a2) t + a1`` its floor ``1e-3 chord`` (as
        ``1e-3 / max(1/chord, 1e-300)``), ``2 a2`` and ``3 a3``: per interval, not per
        query."""
        width = np.diff(self.u)
        chord = np.diff(self.s)
        m0 = self.speed[:-1] * width
        m1 = self._end_speed * width
        inverse_chord = _ratio(1.0, chord)
        n0 = np.clip(_ratio(chord, m0), 0.0, 3.0)
        n1 = np.clip(_ratio(chord, m1), 0.0, 3.0)
        a2, a3 = 3.0 * chord - 2.0 * m0 - m1, m0 + m1 - 2.0 * chord
        return np.stack((
            self.s[:-1], inverse_chord,
            m0, a2, a3,
            n0, 3.0 - 2.0 * n0 - n1, n0 + n1 - 2.0,
            self.u[:-1], width,
            1e-3 / np.maximum(inverse_chord, 1e-300), 2.0 * a2, 3.0 * a3,
        ))


@lru_cache(maxsize=64)
def _quadrature(breakpoints: bytes, subdivisions: int,
                nodes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where ``ArcLengthTable.from_speed`` measures the speed, from the breakpoints alone
    (the same for every curve of a point count and order: cached, read-only): the table's
    ``u`` (M,) (``subdivisions`` equal pieces a span), its interval widths (M-1,) and the
    queries: the ``nodes`` Gauss-Legendre nodes of every interval, then each interval's
    start and end a hair (1e-9 of its width) inside it, on its own piece."""
    spans = np.frombuffer(breakpoints, dtype=float)
    fractions = np.linspace(0.0, 1.0, subdivisions + 1)[:-1]
    starts = (spans[:-1, None] + np.diff(spans)[:, None] * fractions).ravel()
    u = np.append(starts, spans[-1])
    widths = np.diff(u)
    gauss_nodes, _ = _gauss_legendre(nodes)
    samples = u[:-1, None] + widths[:, None] * (gauss_nodes + 1.0) / 2.0
    inside = (u[:-1] + 1e-9 * widths, u[1:] - 1e-9 * widths)
    queries = np.concatenate((samples.ravel(), *inside))
    for array in (u, widths, queries):
        array.flags.writeable = False
    return u, widths, queries


@cache
def _gauss_legendre(nodes: int) -> tuple[np.ndarray, np.ndarray]:
    return np.polynomial.legendre.leggauss(nodes)


def _ratio(numerator, denominator: np.ndarray) -> np.ndarray:
    """``numerator / denominator`` where the denominator is positive, else 0 (the quotient
    alone when every one is: the same numbers, no masking)."""
    positive = denominator > 0.0
    if positive.all():
        return numerator / denominator
    return np.where(positive, numerator / np.where(positive, denominator, 1.0), 0.0)


def _hermite(s0, s1, m0, m1, t):
    """Cubic Hermite with end values s0, s1 and end slopes m0, m1 (per unit t)."""
    t2 = t * t
    t3 = t2 * t
    return (
        (2 * t3 - 3 * t2 + 1) * s0
        + (t3 - 2 * t2 + t) * m0
        + (-2 * t3 + 3 * t2) * s1
        + (t3 - t2) * m1
    )
