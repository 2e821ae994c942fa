"""Fitting a path to the root track.

* Polynomial (Gleicher 2001): least squares of x(t), y(t) (and z(t) with
  ``follow_height``) in the Legendre basis over the clip's normalized time
  ``u = (f - f_0)/(f_N - f_0)``, mapped to [-1, 1] for conditioning. The polynomial
  is then converted to the clamped uniform B-spline the animator drags (exact when
  degree < order).
* Direct B-spline: least squares of the root positions against the B-spline basis
  at ``u_f``, a tighter smooth path for wandering motions.

Without ``follow_height`` the path lies on the ground plane ``z = floor_height`` and
heights stay in the residual. Errors are distances from the root to the path (its
closest point near the frame's time): horizontal on the ground plane, 3D with
``follow_height``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from . import bspline
from .arc_length import ArcLengthTable
from .curves import BezierCurve, NurbsCurve, nurbs_to_bezier
from .progress import project_onto_curve
from .track import RootTrack

MAX_DEGREE = 12
POLYNOMIAL = "POLYNOMIAL"
BSPLINE = "BSPLINE"
METHODS = (POLYNOMIAL, BSPLINE)
NURBS = "NURBS"
BEZIER = "BEZIER"
CURVE_TYPES = (NURBS, BEZIER)


@dataclass(frozen=True)
class PolynomialPath:
    """x, y, z as Legendre series in ``2u - 1``: ``coefficients`` (degree + 1, 3)."""

    coefficients: np.ndarray
    follow_height: bool
    floor_height: float

    @property
    def degree(self) -> int:
        return len(self.coefficients) - 1

    def evaluate(self, u: np.ndarray) -> np.ndarray:
        """Points (Q, 3) at normalized times ``u`` (Q,)."""
        x = 2.0 * np.asarray(u, dtype=float) - 1.0
        return np.polynomial.legendre.legvander(x, self.degree) @ self.coefficients


@dataclass(frozen=True)
class PathFit:
    """A fitted path: the curve to drag and how well it follows the root."""

    curve: NurbsCurve | BezierCurve
    rms: float
    max: float
    method: str
    degree: int
    conversion_error: float = 0.0
    warnings: tuple[str, ...] = field(default=())
    control_points: int = 0  # of the B-spline fitted (a Bezier path shows fewer points)


def _check_degree(degree: int, frame_count: int) -> tuple[int, list[str]]:
    notes: list[str] = []
    if not 1 <= degree <= MAX_DEGREE:
        raise ValueError(f"polynomial degree {degree} is out of range: use 1 to {MAX_DEGREE}")
    if degree >= frame_count:
        notes.append(
            f"degree {degree} needs more than {frame_count} frames: clamped to {frame_count - 1}"
        )
        degree = frame_count - 1
    return degree, notes


def _ground(positions: np.ndarray, follow_height: bool, floor_height: float) -> np.ndarray:
    if follow_height:
        return positions
    grounded = positions.copy()
    grounded[:, 2] = floor_height
    return grounded


def fit_polynomial(
    track: RootTrack, degree: int, follow_height: bool = False, floor_height: float = 0.0
) -> tuple[PolynomialPath, list[str]]:
    """Least-squares Legendre polynomial path of ``degree`` (clamped below frame count)."""
    degree, notes = _check_degree(int(degree), len(track))
    x = 2.0 * track.time_parameter - 1.0
    vander = np.polynomial.legendre.legvander(x, degree)
    target = _ground(track.positions, follow_height, floor_height)
    coefficients, *_ = np.linalg.lstsq(vander, target, rcond=None)
    if not follow_height:
        coefficients[:, 2] = 0.0
        coefficients[0, 2] = floor_height
    return PolynomialPath(coefficients, follow_height, floor_height), notes


def _least_squares_control(
    u: np.ndarray, target: np.ndarray, control_points: int, order: int, smoothing: float
) -> np.ndarray:
    """Control points (K, 3) minimizing |B P - target|^2 + smoothing |D2 P|^2.

    Normal equations ``(B^T B + s D^T D) P = B^T target``: K x K, well conditioned for a
    B-spline basis sampled densely (each row is a partition of unity over k points);
    least squares by SVD is the fallback where a span holds no sample.
    """
    knots = bspline.clamped_uniform_knots(control_points, order)
    basis = bspline.basis_matrix(knots, order, u)
    if smoothing > 0.0 and control_points >= 3:
        second_difference = np.diff(np.eye(control_points), n=2, axis=0)
        scale = smoothing * len(u) / control_points
        basis = np.vstack((basis, np.sqrt(scale) * second_difference))
        target = np.vstack((target, np.zeros((control_points - 2, 3))))
    normal = basis.T @ basis
    if np.linalg.cond(normal) < 1e10:
        return np.linalg.solve(normal, basis.T @ target)
    control, *_ = np.linalg.lstsq(basis, target, rcond=None)
    return control


def polynomial_to_nurbs(
    path: PolynomialPath, control_points: int, order: int = 4
) -> tuple[NurbsCurve, float]:
    """Clamped uniform B-spline of the polynomial and its max deviation (scene units).

    Exact (to rounding) when ``degree < order``; otherwise least squares on dense samples.
    """
    bspline.check_order(order, control_points)
    u = np.linspace(0.0, 1.0, max(512, 16 * control_points))
    target = path.evaluate(u)
    control = _least_squares_control(u, target, control_points, order, smoothing=0.0)
    curve = NurbsCurve(control, order=order)
    error = float(np.linalg.norm(curve.evaluate(u, 0)[0] - target, axis=1).max())
    return curve, error


def fit_bspline(
    track: RootTrack,
    control_points: int,
    order: int = 4,
    follow_height: bool = False,
    floor_height: float = 0.0,
    smoothing: float = 1e-6,
) -> NurbsCurve:
    """Direct least-squares B-spline fit of the root positions at normalized time."""
    bspline.check_order(order, control_points)
    if control_points > len(track):
        raise ValueError(
            f"{control_points} control points for {len(track)} frames: "
            f"use at most {len(track)} control points"
        )
    target = _ground(track.positions, follow_height, floor_height)
    control = _least_squares_control(track.time_parameter, target, control_points, order, smoothing)
    if not follow_height:
        control[:, 2] = floor_height
    return NurbsCurve(control, order=order)


def fit_error(
    track: RootTrack, curve, follow_height: bool = False, sample_limit: int = 4096
) -> tuple[float, float]:
    """RMS and max distance from the root to the path, scene units.

    The distance is to the closest point of the path near the frame's time (the same
    local projection as ``PROJECTED`` progress), so a path that is geometrically right
    but lags in time through a pause is not counted as wrong. Clips longer than
    ``sample_limit`` frames are measured on that many evenly spaced frames (at 120 fps
    and walking speed, neighbouring frames lie millimetres apart).
    """
    step = max(1, -(-len(track) // sample_limit))
    u_time = track.time_parameter[::step]
    positions = track.positions[::step]
    window = 2.0 / max(len(curve.breakpoints()) - 1, 1)
    u = project_onto_curve(curve, positions, u_time, window)
    points = curve.evaluate(u, derivatives=0)[0]
    offset = positions - points
    if not follow_height:
        offset = offset[:, :2]
    distance = np.linalg.norm(offset, axis=1)
    return float(np.sqrt(np.mean(distance**2))), float(distance.max())


BSPLINE_CONTROL_POINTS = 16  # the benchmark's pick for direct fits (bench/RESULTS.md)


def default_control_points(
    track: RootTrack,
    order: int = 4,
    units_per_metre: float = 1.0,
    fps: float = 30.0,
    method: str = POLYNOMIAL,
) -> int:
    """Control points when the user leaves it to us.

    Polynomial paths: about one per metre of travel or per second, whichever is more (the
    curve is the polynomial whatever the count; this is how many handles the animator
    gets). Direct B-spline fits: 16, the count that kept the fit within 5% of a leg on
    the most real clips in the benchmark, for the fewest points.
    """
    ceiling = max(order, min(48, len(track)))
    if method == BSPLINE:
        return int(np.clip(BSPLINE_CONTROL_POINTS, order, ceiling))
    metres = track.travel() / units_per_metre
    seconds = (track.frames[-1] - track.frames[0]) / fps
    return int(np.clip(round(max(metres, seconds)), order, ceiling))


def fit_path(
    track: RootTrack,
    degree: int = 3,
    control_points: int | None = None,
    order: int = 4,
    method: str = POLYNOMIAL,
    curve_type: str = NURBS,
    follow_height: bool = False,
    floor_height: float = 0.0,
) -> PathFit:
    """Fit the path the animator will drag. ``control_points=None`` picks a default."""
    if method not in METHODS:
        raise ValueError(f"unknown fit method {method!r}: use POLYNOMIAL or BSPLINE")
    if curve_type not in CURVE_TYPES:
        raise ValueError(f"unknown curve type {curve_type!r}: use NURBS or BEZIER")
    if curve_type == BEZIER and order != 4:
        raise ValueError("a Bezier path is cubic: set the order to 4")
    if control_points is None:
        control_points = default_control_points(track, order, method=method)
    notes: list[str] = []
    conversion_error = 0.0
    if method == POLYNOMIAL:
        polynomial, notes = fit_polynomial(track, degree, follow_height, floor_height)
        curve, conversion_error = polynomial_to_nurbs(polynomial, control_points, order)
        degree = polynomial.degree
        if degree >= order:
            notes.append(
                f"degree {degree} is not below the order {order}: the curve approximates the "
                f"polynomial to {conversion_error:.3g} units"
            )
    else:
        curve = fit_bspline(track, control_points, order, follow_height, floor_height)
    path = nurbs_to_bezier(curve) if curve_type == BEZIER else curve
    # A root that only moves up and down fits a floor path whose points coincide: its
    # length is rounding noise, not zero, so measure it against the motion's own size.
    extent = float(np.ptp(track.positions, axis=0).max())
    if not ArcLengthTable.for_curve(path).length > 1e-6 * extent:
        raise ValueError(
            "the root does not travel across the floor: the path would have zero length "
            "(fit with Follow Height, or use a clip that travels)"
        )
    rms, worst = fit_error(track, path, follow_height)
    for note in notes:
        warnings.warn(note, stacklevel=2)
    return PathFit(path, rms, worst, method, degree, conversion_error, tuple(notes),
                   len(curve.points))
