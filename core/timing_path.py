"""The add-on's Length and Timing in numbers: the fit a timed motion is measured and bound
by, its motion joint's arrays, and marks that follow the curve's stretch.

A timed motion (``core.timing.fit_timing``) walks its own path: lead-in, loops, lead-out,
its ground travel stretched to the curve's length. The add-on fits that path the way
Fit Path fits a source (``core.fit`` Auto: the fewest B-spline control points that
follow the root), measures the marks on it (``core.timing.closest_distances``) and binds
the timed root to it (``core.solve.bind``); ``core.solve.solve`` then puts it on the
edited curve.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np

from .fit import AUTO, fit_path
from .motion import Motion
from .track import RootTrack


def timing_fit(leg_length: float | None, floor_height: float = 0.0,
               follow_height: bool = False) -> Callable[[RootTrack], object]:
    """``fit(track) -> curve``: the path of a (timed) root track, Auto B-spline fit at
    ``leg_length`` (scene units; None: estimated from the root's height above
    ``floor_height``). Its notes (warnings) are dropped: the timed motion's fit is the
    add-on's, not the animator's."""

    def fit(track: RootTrack):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return fit_path(track, 3, None, 4, method=AUTO, follow_height=follow_height,
                            floor_height=floor_height, leg_length=leg_length).curve

    return fit


def motion_joint_arrays(motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """The motion joint's world matrices (N, 4, 4) and the inverse of its parent frame in
    object space (N, 4, 4): ``basis = from_object @ inv(object) @ world``, with
    ``world = object @ pose_parent @ rest_local @ basis`` (``Motion.parent_frames``)."""
    world = motion.world[:, motion.motion_joint]
    in_object = np.linalg.inv(motion.object_matrix) @ motion.parent_frames()
    return world, np.linalg.inv(in_object)


def stretched_distances(distances: np.ndarray, from_length: float,
                        to_length: float) -> np.ndarray:
    """Mark distances (K,) set on a curve ``from_length`` long, on the same curve stretched
    to ``to_length``: ``d * to / from`` (the same share of the curve). A ``from_length``
    of 0 (never measured) keeps them."""
    distances = np.asarray(distances, dtype=float)
    if not from_length > 0.0:
        return distances.copy()
    return distances * (float(to_length) / float(from_length))

