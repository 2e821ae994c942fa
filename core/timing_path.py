"""The add-on's Length and Timing in numbers: the fit a timed motion is measured and bound
by, its motion joint's arrays, and marks that follow the curve's stretch.

A timed motion (``core.timing.fit_timing``) walks its own path: lead-in, loops, lead-out,
its ground travel stretched to the curve's length. The add-on fits that path with a
direct B-spline (``timing_fit``, as the bench does: one least-squares solve, the
timing measures with it on every pass), measures the marks on it
(``core.timing.closest_distances``) and binds the timed root to it
(``core.solve.bind``); ``core.solve.solve`` then puts it on the edited curve.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable

import numpy as np

from . import bspline
from .fit import BSplineSystem, fit_bspline
from .length import path_distances
from .memo import array_digest, remembered
from .motion import Motion
from .progress import walking_pace
from .skeleton import affine_inverse
from .track import RootTrack

POINTS_PER_LEG = 1.0 / 1.2  # control points per leg of the timed root's travel
POINTS_PER_SECOND = 1.5  # or per second of it, whichever is more
MIN_POINTS = 16
ORDER = 4  # the fit's B-spline order (cubic)
SMOOTHING = 1e-6  # core.fit.fit_bspline's default
SYSTEMS_KEPT = 8


def timing_points(track: RootTrack, leg_length: float, fps: float) -> int:
    """Control points of a timed root's fit: ``max(16, travel / (1.2 legs), 1.5 s^-1)``,
    at most one per frame (the bench's rule, ``bench.cycle.fit_curve``: a timed motion
    forty metres long whose loops turn a little each needs points along all of it)."""
    seconds = (track.frames[-1] - track.frames[0]) / fps
    points = max(MIN_POINTS, round(track.travel() / leg_length * POINTS_PER_LEG),
                 round(seconds * POINTS_PER_SECOND))
    return int(min(len(track), points))


def timing_fit(leg_length: float, fps: float, floor_height: float = 0.0,
               follow_height: bool = False, pace: float | None = None
               ) -> Callable[[RootTrack], object]:
    """``fit(track) -> curve``: the path of a (timed) root track, a direct least-squares
    B-spline (order 4, ``core.fit.fit_bspline``: the curve ``fit_path`` makes with
    B-Spline, without its quality report) with ``timing_points`` control points: one
    solve, as the timing measures distances with it on every pass. ``leg_length``
    scene units, ``fps`` the frames' rate. The least-squares system of each sampling and
    point count is kept (``core.fit.BSplineSystem``, the last ``SYSTEMS_KEPT``): a drag
    fits tracks of the same frames over and over.

    ``pace``: the source root's walking pace (``core.progress.walking_pace``, units a
    second). With it the curve is held still where the root stands (``fit_bspline``'s
    standing rows: it does not fold back at a stop), the stands found and the fold judged
    in the track's own unit ``leg_length * walking_pace(track) / pace`` instead of the
    leg: the source's own stands are Fit Path's, and a track whose travel is stretched by
    ``k`` has the same stands and ``k`` times the fold, so its fit is the stretched fit
    (the rows are linear in the points, ``BuildCache(scale_free=True)``). Without it, no
    standing rows."""

    systems: OrderedDict[tuple, BSplineSystem] = OrderedDict()

    def fit(track: RootTrack):
        points = timing_points(track, leg_length, fps)
        u = track.time_parameter

        def system_of() -> BSplineSystem | None:  # None: fit_bspline then says why
            bspline.check_order(ORDER, points)
            return BSplineSystem.of(u, points, ORDER, SMOOTHING) if points <= len(track) \
                else None

        system = remembered(systems, (points, array_digest(u)), SYSTEMS_KEPT, system_of)
        unit = None
        if pace is not None and pace > 0.0:
            unit = leg_length * walking_pace(track.positions, fps) / pace
        return fit_bspline(track, points, ORDER, follow_height, floor_height, SMOOTHING,
                           system, fps=None if unit is None else fps, leg_length=unit)

    return fit


def motion_joint_arrays(motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """The motion joint's world matrices (N, 4, 4) and the inverse of its parent frame in
    object space (N, 4, 4): ``basis = from_object @ inv(object) @ world``, with
    ``world = object @ pose_parent @ rest_local @ basis`` (``Motion.parent_frames``)."""
    world = motion.world[:, motion.motion_joint]
    in_object = np.linalg.inv(motion.object_matrix) @ motion.parent_frames()
    return world, np.linalg.inv(in_object)


def timed_root_arrays(timed) -> tuple[np.ndarray, np.ndarray]:
    """``motion_joint_arrays`` of a ``core.timing.TimedMotion``'s result from its motion
    joint alone (``TimedMotion.root``: the rest of the skeleton not played)."""
    world, frames = timed.root
    top = affine_inverse(timed.built.object_matrix)
    if frames.strides[0] == 0:  # a static parent: one frame for all
        return world, np.broadcast_to(affine_inverse(top @ frames[0]), frames.shape)
    return world, affine_inverse(top @ frames)


def stretched_curve(curve, start: np.ndarray, factor: float):
    """``curve`` (a ``core.curves.NurbsCurve``) with its control points' ground position
    stretched by ``factor`` about ``start`` (x, y), heights kept: the fit of a track whose
    travel ``core.retime.scale_travel`` stretched about ``start``, when the fit is linear
    in the points and lays the path on the floor (``timing_fit`` without Follow Height)."""
    if factor == 1.0:
        return curve
    points = np.array(curve.points, dtype=float)
    start = np.asarray(start, dtype=float)[:2]
    points[:, :2] = start + float(factor) * (points[:, :2] - start)
    return type(curve)(points, order=curve.order, weights=curve.weights,
                       endpoint=curve.endpoint)


def stretched_distances(distances: np.ndarray, from_length: float,
                        to_length: float) -> np.ndarray:
    """Mark distances (K,) set on a curve ``from_length`` long, on the same curve stretched
    to ``to_length``: ``d * to / from`` (the same share of the curve). A ``from_length``
    of 0 (never measured) keeps them."""
    distances = np.asarray(distances, dtype=float)
    if not from_length > 0.0:
        return distances.copy()
    return distances * (float(to_length) / float(from_length))



def lap_distance(motion: Motion, frames: float) -> float:
    """How far ``motion`` walks at its own pace in ``frames`` output frames (scene units):
    its smoothed ground path's length (``core.length.path_distances``) per frame of the
    clip, times ``frames``. A closed curve has no end to walk to: with Length: Curve the
    character walks this far round it, through the scene's frame range."""
    walked = float(path_distances(motion.root_track(), motion.fps)[-1])
    return walked * float(frames) / max(len(motion) - 1, 1)


def closed_walk(motion: Motion, curve, length: str, marks, first_frame: int,
                last_frame: int) -> tuple[float, list, int] | None:
    """Length: Curve on a closed (cyclic) curve, which has no end to walk to: ``(distance,
    marks, end frame)`` to time ``motion`` by — the distance walked round the curve at the
    clip's own pace (``lap_distance``) from ``first_frame`` to the end mark's frame, or
    to ``last_frame`` (the scene's end) with an end mark added there. None for an open
    curve or Length: Clip (the curve's own length is walked then)."""
    from .timing import CURVE, Mark  # core.timing reaches this module through length

    if length != CURVE or not getattr(curve, "cyclic", False):
        return None
    marks = list(marks)
    ends = [mark.frame for mark in marks if mark.is_end]
    last = int(ends[0]) if ends else int(last_frame)
    if last < first_frame + 2:
        raise ValueError(f"a closed curve is walked round through the scene's frame range: "
                         f"its end frame ({last}) must come after the clip's first frame "
                         f"({first_frame}) by at least 2")
    if not ends:
        marks.append(Mark.end(last))
    return lap_distance(motion, last - first_frame), marks, last
