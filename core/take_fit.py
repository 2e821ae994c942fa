"""Fit Path on a ``core.take.Take``: the motion joint's track over the fitted frames, the
fitted path, and the path file's ``fit`` section, as ``blender.bind.fit`` makes them.

The fitted range is every key frame but a leading T-pose, or the frames asked for; the
track is the motion joint's world position (metres) and rotation there; the path lies on
the floor ``z = 0`` unless it follows the height.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from . import fit_section as section
from .fit import (
    AUTO,
    BEZIER,
    NURBS,
    POLYNOMIAL,
    PathFit,
    default_control_points,
    fit_path,
    path_quality,
)
from .fit_quality import FitQuality, mean_leg_length
from .progress import PROJECTED
from .rotations import quat_from_linear
from .skeleton import rest_pose
from .take import Take, stored_curve, stored_parameter_frames
from .track import RootTrack


@dataclass(frozen=True)
class FitSettings:
    """What a fit asks for (the panel's settings; 0 control points: the default, Auto's
    the fewest that hug the root)."""

    degree: int = 3
    control_points: int = 0
    order: int = 4
    method: str = AUTO
    curve: str = NURBS
    follow_height: bool = False
    bone: str | None = None
    frames: tuple[int, int] | None = None

    @classmethod
    def of_section(cls, fit: dict) -> FitSettings:
        """The settings of a path file's ``fit`` section (checked by ``core.path_json``; a
        file without a method was fitted by the polynomial, the default before Auto)."""
        frames = fit.get("frames")
        return cls(int(fit.get("degree", 3)), int(fit.get("control_points", 0)),
                   int(fit.get("order", 4)), str(fit.get("method", POLYNOMIAL)).upper(),
                   str(fit.get("curve", NURBS)).upper(), bool(fit.get("follow_height", False)),
                   fit.get("bone") or None,
                   (int(frames[0]), int(frames[1])) if frames else None)


@dataclass(frozen=True)
class TakeFit:
    """A fitted take: the motion ``joint``, the ``fitted`` key frame indices, its world
    transforms (N, 4, 4) on every frame, the ``track`` of the fitted frames, the fitted
    ``path`` and its ``curve`` as Blender stores it (float32, ``stored_curve``: the
    curve written and bound), with its ``parameter_frames`` (adaptive knots, float32 as
    stored, ``stored_parameter_frames``; None: uniform); ``quality`` that curve's
    (``core.fit.path_quality``, judged by the skeleton's leg as ``blender.bind`` judges
    it); ``notes`` are the fit's warnings."""

    joint: int
    fitted: slice
    world: np.ndarray
    track: RootTrack
    path: PathFit
    curve: object
    quality: FitQuality
    notes: tuple[str, ...]
    parameter_frames: np.ndarray | None = None

    @property
    def first_frame(self) -> int:
        return self.fitted.start + 1

    @property
    def last_frame(self) -> int:
        return self.fitted.stop


def fit_range(frames: np.ndarray, wanted: tuple[int, int] | None, skip: int) -> slice:
    """Indices of the fitted frames: ``wanted`` (first, last key frames), else all but
    ``skip`` leading ones. ValueError when that holds fewer than 3 frames."""
    first, last = wanted if wanted else (0, 0)
    if first and last and first > last:
        raise ValueError(f"the frame range starts at {first}, after its end {last}: swap them")
    start = int(np.searchsorted(frames, first - 1e-4)) if first else skip
    stop = int(np.searchsorted(frames, last + 1e-4, side="right")) if last else len(frames)
    if stop - start < 3:
        raise ValueError(f"the frame range {first}-{last} holds {stop - start} keyed frame(s): "
                         "widen it to at least 3")
    return slice(start, stop)


def fit_take(take: Take, settings: FitSettings) -> TakeFit:
    """Fit the path of ``take`` (ValueError with the reason when it cannot be fitted)."""
    if settings.bone:
        joint = take.index(settings.bone)
    else:
        joint = take.motion_joint()
        if joint is None:
            raise ValueError("no bone moves in the clip: it has no root translation to fit "
                             "a path to")
    world = take.world([joint])[joint]
    skip = take.leading_rest_frames(joint)
    fitted = fit_range(take.frames, settings.frames, skip)
    track = RootTrack(take.frames[fitted], world[fitted, :3, 3],
                      quat_from_linear(world[fitted, :3, :3]))
    order = 4 if settings.curve == BEZIER else settings.order
    control_points = settings.control_points or (
        None if settings.method == AUTO  # Auto picks the fewest that hug the root
        else default_control_points(track, settings.order, 1.0, take.fps, settings.method))
    leg = leg_length(take, joint)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        path = fit_path(track, degree=settings.degree, control_points=control_points,
                        order=order, method=settings.method, curve_type=settings.curve,
                        follow_height=settings.follow_height, floor_height=0.0,
                        leg_length=leg, fps=take.fps)
    notes = [str(warning.message) for warning in caught]
    if skip and not settings.frames:
        notes.append("the first frame is a T-pose: left out of the fitted range")
    curve = stored_curve(path.curve)
    quality = path_quality(track, curve, settings.method, path.control_points, leg,
                           settings.follow_height, 0.0, order, path.choice)
    return TakeFit(joint, fitted, world, track, path, curve, quality, tuple(notes),
                   stored_parameter_frames(path.parameter_frames))


def leg_length(take: Take, joint: int) -> float | None:
    """Mean thigh + shin (metres) of the legs below ``joint`` in the rest pose, the leg a
    fit is judged by (``blender.bind.leg_length``); None without legs."""
    try:
        return mean_leg_length(take.skeleton, joint, rest_pose(take.skeleton,
                                                               take.object_matrix))
    except ValueError:
        return None


def fit_section(take: Take, fit: TakeFit, settings: FitSettings,
                progress: str = PROJECTED) -> dict:
    """The path file's ``fit`` section of a fitted take (``core.fit_section``: the one
    the Blender route writes)."""
    return section.fit_section(
        degree=settings.degree, control_points=fit.path.control_points,
        order=settings.order, method=settings.method, curve=settings.curve,
        frames=settings.frames or (fit.first_frame, fit.last_frame),
        bone=take.names[fit.joint], follow_height=settings.follow_height, scale=take.scale,
        progress=progress, rms=fit.path.rms, max_error=fit.path.max, quality=fit.quality)
