"""Fitting a path to the root track.

* Polynomial (Gleicher 2001): least squares of x(t), y(t) (and z(t) with
  ``follow_height``) in the Legendre basis over the clip's normalized time
  ``u = (f - f_0)/(f_N - f_0)``, mapped to [-1, 1] for conditioning. The polynomial
  is then converted to the clamped uniform B-spline the animator drags (exact when
  degree < order).
* Direct B-spline: least squares of the root positions against the B-spline basis
  at ``u_f``, a tighter smooth path for wandering motions.
* Auto (the default): the direct B-spline through the root's first and last positions
  (equality constraints: with clamped knots the end control points *are* the curve's
  ends, so they are fixed and the inner points solved by least squares), with the fewest
  control points ``K`` for which the path hugs the root (``core.fit_quality.BOUNDS``:
  RMS <= 3%, max <= 10% of a leg), ``K`` from the order up to one per leg of travel plus
  6, with uniform knots. Where no uniform count within that cap hugs, the fewest points
  that hug with adaptive knots (``core.adaptive_knots``): Blender's NURBS have uniform
  knots only, so the adaptivity is in the frames' parameter (moved to each frame's
  closest point and smoothed, from the frames' times) and the curve stays a
  plain clamped uniform NURBS; the fit's parameter frames (``PathFit.parameter_frames``)
  go with it to the binding, which reads the path at each frame's parameter
  (``core.solve.bind``). A clip that hugs with uniform knots keeps them.

Without ``follow_height`` the path lies on the ground plane ``z = floor_height`` and
heights stay in the residual. Errors are distances from the root to the path (its
closest point near the frame's time): horizontal on the ground plane, 3D with
``follow_height``.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from . import adaptive_knots, bspline
from .arc_length import ArcLengthTable
from .curves import BezierCurve, NurbsCurve, nurbs_to_bezier
from .fit_quality import BOUNDS, FitQuality, estimated_leg_length, fit_error, measure
from .progress import STANDING_SPEED, STANDING_WINDOW, standing_runs
from .track import RootTrack

MAX_DEGREE = 12
AUTO = "AUTO"
POLYNOMIAL = "POLYNOMIAL"
BSPLINE = "BSPLINE"
METHODS = (AUTO, POLYNOMIAL, BSPLINE)
MAX_CONTROL_POINTS = 64  # the add-on's and the CLI's Control Points limit
AUTO_EXTRA_POINTS = 6  # Auto: at most one control point per leg of travel plus these
AUTO_SEARCH_FRAMES = 8192  # Auto tries counts on at most this many evenly spaced frames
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
    quality: FitQuality | None = None  # errors in % of a leg, gaps at the ends, verdict
    choice: AutoChoice | None = None  # Auto's search (cap, count that hugs), when it ran
    parameter_frames: np.ndarray | None = None  # adaptive knots: the frames at which the
    # curve parameter reaches evenly spaced values (core.adaptive_knots; bind reads the
    # path there); None: uniform knots, the path read at the frames' normalized time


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


@dataclass(frozen=True, eq=False)
class BSplineSystem:
    """The least-squares system of a clamped uniform B-spline fit at parameters ``u``:
    ``B^T B + s D^T D`` (``normal``, K x K) and the k non-zero basis values per sample
    (``columns``, ``values``, (N, k)) that make ``B^T target``. It depends on ``u``, the
    point count, order and smoothing, not on the target: a caller fitting many tracks
    sampled alike (the add-on's timed root on every drag step) builds it once."""

    u: np.ndarray
    control_points: int
    order: int
    smoothing: float
    columns: np.ndarray
    values: np.ndarray
    normal: np.ndarray
    well_conditioned: bool
    span_starts: np.ndarray | None = None  # first sample of each span (u sorted), else None
    span_first_columns: np.ndarray | None = None  # each such span's first control point

    @classmethod
    def of(cls, u: np.ndarray, control_points: int, order: int,
           smoothing: float) -> BSplineSystem:
        """Built from the k non-zero basis values per sample (O(N k^2), no dense N x K
        matrix); ``D`` is the second difference of the control points, ``s = smoothing N
        / K``. With ``u`` sorted (a track's times) the samples of one knot span lie
        together: their k x k products are summed per span (``np.add.reduceat``) and the
        few span blocks added into ``B^T B``."""
        knots = bspline.clamped_uniform_knots(control_points, order)
        spans, values = bspline.basis_functions(knots, order, u)
        columns = spans[:, None] - order + 1 + np.arange(order)
        products = values[:, :, None] * values[:, None, :]
        starts = first = None
        if len(spans) and bool(np.all(spans[1:] >= spans[:-1])):
            starts = np.flatnonzero(np.concatenate(([True], spans[1:] != spans[:-1])))
            first = spans[starts] - order + 1
            blocks = np.add.reduceat(products, starts, axis=0)  # (spans, k, k)
            normal = np.zeros((control_points, control_points))
            for row in range(order):  # each span once: its indices are distinct
                for column in range(order):
                    normal[first + row, first + column] += blocks[:, row, column]
        else:
            pairs = columns[:, :, None] * control_points + columns[:, None, :]
            normal = np.bincount(pairs.ravel(), products.ravel(), control_points**2)
            normal = normal.reshape(control_points, control_points)
        if smoothing > 0.0 and control_points >= 3:
            second_difference = np.diff(np.eye(control_points), n=2, axis=0)
            normal += smoothing * len(u) / control_points * (
                second_difference.T @ second_difference)
        return cls(np.asarray(u, dtype=float), control_points, order, smoothing, columns,
                   values, normal, bool(np.linalg.cond(normal) < 1e10), starts, first)

    def right(self, target: np.ndarray) -> np.ndarray:
        """``B^T target`` (K, D) of ``target`` (N, D) (per span, as ``normal``)."""
        if self.span_starts is not None:
            blocks = np.add.reduceat(self.values[:, :, None] * target[:, None, :],
                                     self.span_starts, axis=0)  # (spans, k, D)
            result = np.zeros((self.control_points, target.shape[1]))
            for row in range(self.order):
                result[self.span_first_columns + row] += blocks[:, row]
            return result
        return np.stack([np.bincount(self.columns.ravel(),
                                     (self.values * target[:, None, axis]).ravel(),
                                     self.control_points) for axis in range(target.shape[1])],
                        axis=1)

    def solve(self, target: np.ndarray) -> np.ndarray:
        """Control points (K, 3) minimizing ``|B P - target|^2 + smoothing |D2 P|^2``
        (``_least_squares_control``)."""
        if self.well_conditioned:
            return np.linalg.solve(self.normal, self.right(target))
        knots = bspline.clamped_uniform_knots(self.control_points, self.order)
        basis = bspline.basis_matrix(knots, self.order, self.u)
        if self.smoothing > 0.0 and self.control_points >= 3:
            second_difference = np.diff(np.eye(self.control_points), n=2, axis=0)
            scale = self.smoothing * len(self.u) / self.control_points
            basis = np.vstack((basis, np.sqrt(scale) * second_difference))
            target = np.vstack((target, np.zeros((self.control_points - 2, 3))))
        control, *_ = np.linalg.lstsq(basis, target, rcond=None)
        return control


def _least_squares_control(
    u: np.ndarray,
    target: np.ndarray,
    control_points: int,
    order: int,
    smoothing: float,
    ends: np.ndarray | None = None,
    stands: Stands | None = None,
) -> np.ndarray:
    """Control points (K, 3) minimizing |B P - target|^2 + smoothing |D2 P|^2
    (+ the standing rows of ``stands``, ``_still_normal``).

    Normal equations ``(B^T B + s D^T D) P = B^T target`` (``BSplineSystem``): K x K,
    well conditioned for a B-spline basis sampled densely (each row is a partition of
    unity over k points); least squares by SVD is the fallback where a span holds no
    sample.

    ``ends`` (2, 3): the first and last control points are fixed there (with clamped knots
    the curve starts and ends on them) and the inner ones solve the system's inner rows
    with the ends' columns moved to the right-hand side.
    """
    system = BSplineSystem.of(u, control_points, order, smoothing)
    held = _still_normal(stands, control_points, order)
    if held is not None:  # as many position rows as the stands' track has (Auto's search)
        held = held * (len(u) / stands.count)
    if ends is None and held is None:
        return system.solve(target)
    normal, right = system.normal, system.right(target)
    if held is not None:
        normal = normal + held
    if ends is None:
        return _solve_normal(normal, right)
    inner = slice(1, control_points - 1)
    right = right[inner] - normal[inner][:, [0, -1]] @ ends
    normal = normal[inner, inner]
    if len(normal):
        right = _solve_normal(normal, right)
    return np.vstack((ends[:1], right, ends[1:]))


def _solve_normal(normal: np.ndarray, right: np.ndarray) -> np.ndarray:
    """``normal X = right``: directly when well conditioned, else least squares."""
    if np.linalg.cond(normal) < 1e10:
        return np.linalg.solve(normal, right)
    return np.linalg.lstsq(normal, right, rcond=None)[0]


STILL_WEIGHT = 100.0  # a standing frame's no-step row against a position row (a frame's)
FOLD_SHARE = 0.02  # heights: a curve doubling back more than this over a stand is held
FOLD_SAMPLES = 64  # samples of the curve over a stand to measure its arc length


@dataclass(frozen=True)
class Stands:
    """Where the root of a fitted track stands: the normalized times ``u`` (S,) of the
    frames in a standing run's core (``standing_frames``), the run each is in (``runs``,
    (S,) ascending ids), the track's frame count (the curve's step a frame is
    ``dC/du / (count - 1)``) and the root's height (scene units) the stands are measured in."""

    u: np.ndarray
    runs: np.ndarray
    count: int
    height: float

    def folding(self, curve: NurbsCurve) -> Stands | None:
        """The runs over which ``curve`` doubles back: its horizontal arc length over the
        run's frames exceeds its chord by more than ``FOLD_SHARE`` heights (a curve
        that overshoots the stop by ``d`` and comes back has ``2 d`` more); None if none."""
        ids, first = np.unique(self.runs, return_index=True)
        last = np.append(first[1:], len(self.u)) - 1
        grid = np.linspace(0.0, 1.0, FOLD_SAMPLES)
        u = self.u[first, None] + grid * (self.u[last] - self.u[first])[:, None]  # (R, Q)
        points = curve.evaluate(u.ravel(), 0)[0][:, :2].reshape(len(ids), FOLD_SAMPLES, 2)
        arc = np.linalg.norm(np.diff(points, axis=1), axis=2).sum(axis=1)
        chord = np.linalg.norm(points[:, -1] - points[:, 0], axis=1)
        folded = ids[arc - chord > FOLD_SHARE * self.height]
        if not len(folded):
            return None
        keep = np.isin(self.runs, folded)
        return Stands(self.u[keep], self.runs[keep], self.count, self.height)


def standing_frames(track: RootTrack, fps: float | None,
                    height: float | None) -> Stands | None:
    """The ``Stands`` of ``track``: frames of a ``core.progress.standing_runs`` run whose
    own centred ``STANDING_WINDOW`` is slow too (net travel under ``STANDING_SPEED``
    heights a second; a run reaches a window into the walk beside it, where the root
    speeds up). ``height``: the root's above the floor (a leg). None without ``fps`` or
    ``height`` or a stand."""
    if fps is None or height is None or not fps > 0.0 or not height > 0.0:
        return None
    runs = standing_runs(track.positions, fps, height)
    if not runs:
        return None
    frames = np.concatenate([np.arange(start, stop) for start, stop in runs])
    ids = np.concatenate([np.full(stop - start, number)
                          for number, (start, stop) in enumerate(runs)])
    half = max(int(round(0.5 * STANDING_WINDOW * fps)), 1)
    ahead = np.minimum(frames + half, len(track) - 1)
    behind = np.maximum(frames - half, 0)
    travel = np.linalg.norm(track.positions[ahead, :2] - track.positions[behind, :2], axis=1)
    slow = travel * fps < STANDING_SPEED * height * np.maximum(ahead - behind, 1)
    if not slow.any():
        return None
    return Stands(track.time_parameter[frames[slow]], ids[slow], len(track), float(height))


def _holding_folds(fit: Callable[[Stands | None], NurbsCurve],
                   stands: Stands | None, plain: NurbsCurve | None = None) -> NurbsCurve:
    """``fit(None)``, or where that curve folds back at a stand (``Stands.folding``), the
    fit held still over those stands (``fit(folding)``, ``_still_normal``): a curve that
    does not fold is left as it is (a coarse one sliding through a stop, say). ``plain``:
    ``fit(None)`` when the caller has made it already."""
    curve = fit(None) if plain is None else plain
    folding = None if stands is None else stands.folding(curve)
    return curve if folding is None else fit(folding)


def _still_normal(stands: Stands | None, control_points: int, order: int) -> np.ndarray | None:
    """``w^2 V^T V`` (K x K): the rows ``w V P = 0`` that ask the curve to stay put on the
    standing frames; ``V`` (S, K) the curve's step a frame ``dC/du / (N - 1)`` at the
    stands' ``u`` (the derivative basis: order ``k - 1`` on the knots without their ends,
    times the scaled first difference ``(k - 1)(P_{i+1} - P_i) / (t_{i+k} - t_{i+1})``),
    ``w = STILL_WEIGHT``. A time-parameterized fit with points to spare overshoots a stop
    and comes back (a fold: arc length accrues while the root stands); these rows hold it
    (the root's sway there stays in the residual). None without stands."""
    if stands is None or order < 2 or stands.count < 2:
        return None
    knots = bspline.clamped_uniform_knots(control_points, order)
    lower = bspline.basis_matrix(knots[1:-1], order - 1, stands.u)  # (S, K - 1)
    gaps = knots[order:order + control_points - 1] - knots[1:control_points]
    scale = np.where(gaps > 0.0, (order - 1) / np.where(gaps > 0.0, gaps, 1.0), 0.0)
    difference = np.diff(np.eye(control_points), axis=0) * scale[:, None]  # (K - 1, K)
    rows = STILL_WEIGHT / (stands.count - 1) * (lower @ difference)
    return rows.T @ rows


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
    system: BSplineSystem | None = None,
    fps: float | None = None,
    leg_length: float | None = None,
) -> NurbsCurve:
    """Direct least-squares B-spline fit of the root positions at normalized time.
    ``system``: its ``BSplineSystem`` when already built (the same time parameters, point
    count, order and smoothing). With ``fps`` and ``leg_length`` the curve is held still
    where the root stands (``_still_normal``): it does not fold back at a stop."""
    bspline.check_order(order, control_points)
    if control_points > len(track):
        raise ValueError(
            f"{control_points} control points for {len(track)} frames: "
            f"use at most {len(track)} control points"
        )
    target = _ground(track.positions, follow_height, floor_height)
    if system is None:
        system = BSplineSystem.of(track.time_parameter, control_points, order, smoothing)
    elif (system.control_points, system.order, system.smoothing) != (
            control_points, order, smoothing) or len(system.u) != len(track):
        raise ValueError("the B-spline system was built for another fit")

    def fit(stands: Stands | None) -> NurbsCurve:
        held = _still_normal(stands, control_points, order)
        if held is None:
            control = system.solve(target)
        else:
            control = _solve_normal(system.normal + held, system.right(target))
        if not follow_height:
            control[:, 2] = floor_height
        return NurbsCurve(control, order=order)

    return _holding_folds(fit, standing_frames(track, fps, leg_length))


def fit_through_ends(
    track: RootTrack,
    control_points: int,
    order: int = 4,
    follow_height: bool = False,
    floor_height: float = 0.0,
    smoothing: float = 1e-6,
    fps: float | None = None,
    leg_length: float | None = None,
) -> NurbsCurve:
    """Direct B-spline fit that starts and ends on the root's first and last positions.

    The first position is that of ``track.motion_start()`` (a leading frame that jumps is
    left out of the fit). Ends on the ground plane without ``follow_height``. With ``fps``
    and ``leg_length`` the curve is held still where the root stands (``_still_normal``).
    """
    moving = track.from_motion_start()
    stands = standing_frames(moving, fps, leg_length)
    return _fit_moving_through_ends(moving, control_points, order, follow_height,
                                    floor_height, smoothing, stands)


def _fit_moving_through_ends(moving: RootTrack, control_points: int, order: int,
                             follow_height: bool, floor_height: float,
                             smoothing: float, stands: Stands | None = None,
                             plain: NurbsCurve | None = None) -> NurbsCurve:
    """``fit_through_ends`` of a track already from its motion start (``moving``);
    ``stands``: where it stands (``standing_frames``), held where the fit folds back;
    ``plain``: this fit without stands, when already made (``_holding_folds``)."""
    bspline.check_order(order, control_points)
    if control_points > len(moving):
        raise ValueError(
            f"{control_points} control points for {len(moving)} frames: "
            f"use at most {len(moving)} control points"
        )
    target = _ground(moving.positions, follow_height, floor_height)

    def fit(held: Stands | None) -> NurbsCurve:
        control = _least_squares_control(moving.time_parameter, target, control_points, order,
                                         smoothing, ends=target[[0, -1]], stands=held)
        if not follow_height:
            control[:, 2] = floor_height
        return NurbsCurve(control, order=order)

    return _holding_folds(fit, stands, plain)


def _through_ends_at(u: np.ndarray, target: np.ndarray, control_points: int, order: int,
                     follow_height: bool, floor_height: float,
                     smoothing: float) -> NurbsCurve:
    """The B-spline fitted to ``target`` (N, 3) at parameters ``u`` (N,, the adaptive fit's:
    non-decreasing, so the system is summed per knot span, ``BSplineSystem``), through its
    first and last rows (``u`` 0 and 1)."""
    control = _least_squares_control(u, target, control_points, order, smoothing,
                                     ends=target[[0, -1]])
    if not follow_height:
        control[:, 2] = floor_height
    return NurbsCurve(control, order=order)


def _adaptive_through_ends(moving: RootTrack, control_points: int, order: int,
                           follow_height: bool, floor_height: float,
                           smoothing: float) -> tuple[NurbsCurve, np.ndarray]:
    """The fit through the ends with adaptive knots (``core.adaptive_knots``) and its
    parameter frames (``adaptive_knots.parameter_frames``): fitted at the frames' times,
    then ``CORRECTIONS`` times the parameter moved to each frame's closest point, smoothed
    (``smoothed_parameter``) and fitted again; the last fit is made at the parameter read
    back from the frames kept (what a binding reads)."""
    u = moving.time_parameter
    spans = adaptive_knots.knot_spans(control_points, order)
    target = _ground(moving.positions, follow_height, floor_height)
    options = (control_points, order, follow_height, floor_height, smoothing)
    v = u
    curve = _through_ends_at(v, target, *options)  # uniform in time: the first to correct
    for _ in range(adaptive_knots.CORRECTIONS):
        v = adaptive_knots.corrected_parameter(curve, moving.positions, v, u, spans)
        v = adaptive_knots.smoothed_parameter(v, spans)
        curve = _through_ends_at(v, target, *options)
    kept = adaptive_knots.parameter_frames(v, u, moving.frames, spans)
    v = adaptive_knots.frame_parameter(moving.frames, kept)
    return _through_ends_at(v, target, *options), kept


def _miss(frames: RootTrack, curve: NurbsCurve, leg: float, follow_height: bool) -> float:
    """How many times the bounds (``BOUNDS``, ``leg`` units) the fit's error is: it hugs
    at 1 or less."""
    rms, worst = fit_error(frames, curve, follow_height)
    return max(rms / (BOUNDS.rms * leg), worst / (BOUNDS.max * leg))


def adaptive_fit(moving: RootTrack, control_points: int, leg: float, order: int = 4,
                 follow_height: bool = False, floor_height: float = 0.0
                 ) -> tuple[NurbsCurve, np.ndarray] | None:
    """The fit through the ends of ``control_points`` points with adaptive knots and its
    parameter frames (``_adaptive_through_ends``) when it hugs ``moving`` (a track from its
    motion start), else None. A track longer than ``AUTO_SEARCH_FRAMES`` is fitted on
    Auto's searched frames (``_search_track``); its parameter frames then give every
    frame's parameter for one fit on all frames, kept when that hugs too. Without stand
    rows: the corrected parameter already gathers a stand's frames at their closest point."""
    searched = _search_track(moving)
    options = (order, follow_height, floor_height, 1e-6)
    curve, kept = _adaptive_through_ends(searched, control_points, *options)
    if _miss(searched, curve, leg, follow_height) > 1.0:
        return None
    if searched is moving:
        return curve, kept
    v = adaptive_knots.frame_parameter(moving.frames, kept)
    target = _ground(moving.positions, follow_height, floor_height)
    curve = _through_ends_at(v, target, control_points, *options)
    return (curve, kept) if _miss(moving, curve, leg, follow_height) <= 1.0 else None


def auto_point_cap(track: RootTrack, leg_length: float, order: int = 4) -> int:
    """The most control points Auto may use: one per leg of travel plus 6 (at most 64,
    at most one per frame, at least the order)."""
    moving = track.from_motion_start()
    legs = int(moving.travel() // leg_length)
    ceiling = min(MAX_CONTROL_POINTS, len(moving))
    return int(max(order, min(legs + AUTO_EXTRA_POINTS, ceiling)))


@dataclass(frozen=True)
class AutoChoice:
    """What Auto picked: the count and its curve, the cap, and the fewest points that hug
    (``control_points`` when it hugs; above the cap when only more would; 0: none up to 64)."""

    control_points: int
    curve: NurbsCurve
    cap: int
    needed: int
    parameter_frames: np.ndarray | None = None  # adaptive knots: the curve's parameter
    # frames (core.adaptive_knots.parameter_frames); None: uniform, read at normalized time

    @property
    def adaptive(self) -> bool:
        """Whether the curve is fitted with adaptive knots (``core.adaptive_knots``)."""
        return self.parameter_frames is not None

    @property
    def hugs(self) -> bool:
        return self.needed == self.control_points


def auto_fit(
    track: RootTrack,
    leg_length: float | None = None,
    order: int = 4,
    follow_height: bool = False,
    floor_height: float = 0.0,
    fps: float | None = None,
) -> AutoChoice:
    """The fewest control points whose fit through the ends hugs the root (``BOUNDS``),
    held still where the root stands when ``fps`` is given (``_still_normal``); at a count
    where that fit misses a bound, the fit without the standing rows (hugging comes
    first: a coarse curve cannot both stop and follow the walk beside the stop).

    A track longer than ``AUTO_SEARCH_FRAMES`` is searched on that many evenly spaced
    frames (``_search_track``); a count found there, and the cap, are fitted again on all
    frames and a found count is kept only when that fit hugs too (else the search goes on),
    so the curve returned is always the fit on all frames.

    Counts are tried from the order up, so every smaller count misses a bound (errors do
    not fall strictly with the count on uniform knots: no bisection). When the cap misses
    too, the fewest points up to the cap that hug with
    adaptive knots (``adaptive_fit``, tried where the uniform fit missed by at most
    ``adaptive_knots.PROMISING`` times the bounds; ``AutoChoice.adaptive``); when none
    does, the count that would hug with uniform knots is looked for up to 64 (for the
    verdict's advice) and the cap's uniform fit is returned. ``leg_length`` None: the
    root's height above the floor.
    """
    leg = estimated_leg_length(track, floor_height) if leg_length is None else leg_length
    if not leg > 0.0:
        raise ValueError(f"the leg length must be positive, got {leg}")
    moving = track.from_motion_start()
    cap = auto_point_cap(track, leg, order)
    limit = max(cap, min(MAX_CONTROL_POINTS, len(moving)))
    searched = _search_track(moving)
    stands = standing_frames(moving, fps, leg)  # the same u on the searched frames

    # a count's fit without stands is made once: the held attempt measures its folds on
    # it, and the attempt without stands after a held miss is that same curve
    plain_fits: dict[tuple[int, int], NurbsCurve] = {}
    verdicts: dict[tuple[int, int], tuple[NurbsCurve, float]] = {}  # the curve kept: its id

    def fitted(frames: RootTrack, count: int, held: Stands | None) -> NurbsCurve:
        key = (id(frames), count)
        if key not in plain_fits:
            plain_fits[key] = _fit_moving_through_ends(frames, count, order, follow_height,
                                                       floor_height, 1e-6)
        if held is None:
            return plain_fits[key]
        return _fit_moving_through_ends(frames, count, order, follow_height, floor_height,
                                        1e-6, held, plain=plain_fits[key])

    def miss(frames: RootTrack, curve: NurbsCurve) -> float:
        """``_miss``, measured once per curve (the adaptive gate reads the plain fits')."""
        key = (id(frames), id(curve))
        if key not in verdicts:
            verdicts[key] = (curve, _miss(frames, curve, leg, follow_height))
        return verdicts[key][1]

    def hugs(frames: RootTrack, curve: NurbsCurve) -> bool:
        return miss(frames, curve) <= 1.0

    def attempt(count: int, held: Stands | None) -> tuple[NurbsCurve, bool]:
        curve = fitted(searched, count, held)
        found = hugs(searched, curve)
        if searched is not moving and (found or count == cap):  # confirmed on all frames
            curve = fitted(moving, count, held)
            found = found and hugs(moving, curve)
        return curve, found

    def fewest_adaptive() -> AutoChoice | None:
        """No uniform count within the cap hugs: the fewest that do with adaptive knots,
        tried where the uniform fit (without stands) missed by at most ``PROMISING``."""
        for count in range(order, cap + 1):
            plain = plain_fits[(id(searched), count)]
            if miss(searched, plain) > adaptive_knots.PROMISING:
                continue
            spread = adaptive_fit(moving, count, leg, order, follow_height, floor_height)
            if spread is not None:
                return AutoChoice(count, spread[0], cap, count, spread[1])
        return None

    capped = None
    for count in range(order, limit + 1):
        curve, found = attempt(count, stands)
        if not found and stands is not None:  # hugging first: too few points to hold still
            curve, found = attempt(count, None)
        if found:
            return AutoChoice(count, curve, cap, count) if count <= cap else \
                AutoChoice(cap, capped, cap, count)
        if count == cap:
            capped = curve
            if (adaptive := fewest_adaptive()) is not None:
                return adaptive
    return AutoChoice(cap, capped, cap, 0)


def _search_track(moving: RootTrack) -> RootTrack:
    """The frames Auto tries counts on: all of them up to ``AUTO_SEARCH_FRAMES``, else that
    many evenly spaced, the first and last kept (the ends the fit passes through, the same
    normalized times ``u``). At 120 fps a 100,000-frame take is sampled every ~0.1 s, in
    which a walking root moves ~0.15 m, far below a bound (3% RMS, 10% max of a leg)."""
    if len(moving) <= AUTO_SEARCH_FRAMES:
        return moving
    keep = np.unique(np.linspace(0, len(moving) - 1, AUTO_SEARCH_FRAMES).round().astype(int))
    return RootTrack(moving.frames[keep], moving.positions[keep], moving.rotations[keep])


BSPLINE_CONTROL_POINTS = 16  # the benchmark's pick for direct fits (bench/RESULTS.md)


def default_control_points(
    track: RootTrack,
    order: int = 4,
    units_per_metre: float = 1.0,
    fps: float = 30.0,
    method: str = AUTO,
    leg_length: float | None = None,
    follow_height: bool = False,
    floor_height: float = 0.0,
) -> int:
    """Control points when the user leaves it to us.

    Auto: the fewest that hug the root (``auto_fit``; the leg from the root's height when
    not given). Polynomial paths: about one per metre of travel or per second, whichever is
    more (the curve is the polynomial whatever the count; this is how many handles the
    animator gets). Direct B-spline fits: 16, the count that kept the fit within 5% of a
    leg on the most real clips in the benchmark, for the fewest points.
    """
    if method == AUTO:
        return auto_fit(track, leg_length, order, follow_height, floor_height).control_points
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
    method: str = AUTO,
    curve_type: str = NURBS,
    follow_height: bool = False,
    floor_height: float = 0.0,
    leg_length: float | None = None,
    fps: float | None = None,
) -> PathFit:
    """Fit the path the animator will drag. ``control_points=None`` picks a default.

    ``leg_length`` (scene units, e.g. ``core.fit_quality.mean_leg_length``) scales Auto's
    bounds and the quality report; None estimates it from the root's height above
    ``floor_height``. ``degree`` is the polynomial's only. ``fps`` (the clip's frame rate):
    the direct B-spline and Auto hold the curve still where the root stands (a stop, an
    opening stand), so it does not overshoot the stop and fold back; None: no such rows.
    """
    if method not in METHODS:
        raise ValueError(f"unknown fit method {method!r}: use AUTO, POLYNOMIAL or BSPLINE")
    if curve_type not in CURVE_TYPES:
        raise ValueError(f"unknown curve type {curve_type!r}: use NURBS or BEZIER")
    if curve_type == BEZIER and order != 4:
        raise ValueError("a Bezier path is cubic: set the order to 4")
    notes: list[str] = []
    conversion_error = 0.0
    choice = None
    parameter_frames = None  # adaptive knots' (Auto)
    stand_leg = _stand_height(track, leg_length, floor_height) if fps is not None else None
    if method == AUTO and control_points is None:
        choice = auto_fit(track, leg_length, order, follow_height, floor_height, fps)
        curve, control_points = choice.curve, choice.control_points
        parameter_frames = choice.parameter_frames
    elif method == AUTO:
        curve, parameter_frames = auto_fit_at(track, control_points, leg_length, order,
                                              follow_height, floor_height, fps)
    elif control_points is None:
        control_points = default_control_points(track, order, method=method)
    if method == POLYNOMIAL:
        polynomial, notes = fit_polynomial(track, degree, follow_height, floor_height)
        curve, conversion_error = polynomial_to_nurbs(polynomial, control_points, order)
        degree = polynomial.degree
        if degree >= order:
            notes.append(
                f"degree {degree} is not below the order {order}: the curve approximates the "
                f"polynomial to {conversion_error:.3g} units"
            )
    elif method == BSPLINE:
        curve = fit_bspline(track, control_points, order, follow_height, floor_height,
                            fps=fps, leg_length=stand_leg)
    path = nurbs_to_bezier(curve) if curve_type == BEZIER else curve
    # A root that only moves up and down fits a floor path whose points coincide: its
    # length is rounding noise, not zero, so measure it against the motion's own size.
    extent = float(np.ptp(track.positions, axis=0).max())
    if not ArcLengthTable.for_curve(path).length > 1e-6 * extent:
        raise ValueError(
            "the root does not travel across the floor: the path would have zero length "
            "(fit with Follow Height, or use a clip that travels)"
        )
    quality, choice = _quality(track, path, method, len(curve.points), leg_length,
                               follow_height, floor_height, order, choice, fps)
    if quality is not None:
        rms, worst = quality.rms, quality.max
    else:
        rms, worst = fit_error(track.from_motion_start(), path, follow_height)
    for note in notes:
        warnings.warn(note, stacklevel=2)
    return PathFit(path, rms, worst, method, degree, conversion_error, tuple(notes),
                   len(curve.points), quality, choice, parameter_frames)


def auto_fit_at(track: RootTrack, control_points: int, leg_length: float | None = None,
                order: int = 4, follow_height: bool = False, floor_height: float = 0.0,
                fps: float | None = None) -> tuple[NurbsCurve, np.ndarray | None]:
    """Auto's curve of ``control_points`` points and its parameter frames (None: uniform
    knots), the ones ``auto_fit`` picks at that count (a path file's recorded count refits
    to them): the fit through the ends held still where the root stands (with ``fps``);
    where that misses a bound, the fit without stand rows; where that misses too by at
    most ``adaptive_knots.PROMISING`` times the bounds (on Auto's searched frames, as
    ``auto_fit`` gates it), the adaptive-knot fit (``adaptive_fit``) when it hugs; else
    the uniform one. ``leg_length`` None: the root's height above the floor (none:
    uniform)."""
    stand_leg = _stand_height(track, leg_length, floor_height)
    curve = fit_through_ends(track, control_points, order, follow_height, floor_height,
                             fps=fps, leg_length=stand_leg if fps is not None else None)
    if stand_leg is None or _hugs(track, curve, stand_leg, follow_height):
        return curve, None
    if fps is not None:
        plain = fit_through_ends(track, control_points, order, follow_height, floor_height)
        if _hugs(track, plain, stand_leg, follow_height):  # hugging first, as auto_fit
            return plain, None
    moving = track.from_motion_start()
    searched = _search_track(moving)  # the gate auto_fit tries adaptive knots behind
    plain = _fit_moving_through_ends(searched, control_points, order, follow_height,
                                     floor_height, 1e-6)
    if _miss(searched, plain, stand_leg, follow_height) > adaptive_knots.PROMISING:
        return curve, None
    spread = adaptive_fit(moving, control_points, stand_leg, order, follow_height,
                          floor_height)
    return (curve, None) if spread is None else spread


def _hugs(track: RootTrack, curve: NurbsCurve, leg: float, follow_height: bool) -> bool:
    """Whether ``curve`` hugs ``track`` from its motion start (``BOUNDS``, ``leg`` units)."""
    rms, worst = fit_error(track.from_motion_start(), curve, follow_height)
    return rms <= BOUNDS.rms * leg and worst <= BOUNDS.max * leg


def _stand_height(track: RootTrack, leg_length: float | None,
                  floor_height: float) -> float | None:
    """The height standing is measured in (``core.progress.standing_runs``): the leg, or the
    root's height above the floor; None when neither is known."""
    if leg_length is not None:
        return leg_length
    try:
        return estimated_leg_length(track, floor_height)
    except ValueError:
        return None


def _quality(track, path, method, count, leg_length, follow_height, floor_height, order,
             choice: AutoChoice | None,
             fps: float | None = None) -> tuple[FitQuality | None, AutoChoice | None]:
    """The fit's quality (None when no leg is given and the root's height gives none) and
    Auto's search when it ran (given, or run for the advice)."""
    if leg_length is None and method != AUTO:
        try:
            leg_length = estimated_leg_length(track, floor_height)
        except ValueError:
            return None, choice
    return _quality_and_choice(track, path, method, count, leg_length, follow_height,
                               floor_height, order, choice, fps)


def path_quality(
    track: RootTrack,
    curve,
    method: str,
    control_points: int,
    leg_length: float | None = None,
    follow_height: bool = False,
    floor_height: float = 0.0,
    order: int = 4,
    choice: AutoChoice | None = None,
    fps: float | None = None,
) -> FitQuality:
    """The quality of ``curve``, fitted to ``track`` by ``method`` (``core.fit_quality``).

    For Auto also its cap, and when a fit at or above the cap misses the bounds, the count
    that would hug (from ``choice`` when at hand, else searched): the verdict's advice.
    ``leg_length`` None: the root's height above ``floor_height``. ``fps``: as ``fit_path``'s.
    """
    return _quality_and_choice(track, curve, method, control_points, leg_length,
                               follow_height, floor_height, order, choice, fps)[0]


def _quality_and_choice(track, curve, method, control_points, leg_length, follow_height,
                        floor_height, order, choice: AutoChoice | None,
                        fps: float | None = None) -> tuple[FitQuality, AutoChoice | None]:
    """``path_quality`` and the Auto search it used (``choice``, or the one it ran)."""
    quality = measure(track, curve, method, control_points, leg_length, follow_height,
                      floor_height)
    if method != AUTO:
        return quality, choice
    cap = choice.cap if choice is not None else auto_point_cap(track, quality.leg_length, order)
    needed = 0
    if not quality.hugs and control_points >= cap:
        if choice is None:
            choice = auto_fit(track, quality.leg_length, order, follow_height, floor_height,
                              fps)
        needed = 0 if choice.hugs else choice.needed
    return replace(quality, point_cap=cap, points_needed=needed), choice
