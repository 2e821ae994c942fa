"""Bind a motion to its path and re-solve it onto an edited path.

Binding, per frame f on the original curve C: progress s_f (arc length), path frame
R_f (rotation, see ``frames``) at u_f = u(s_f), and the residuals

    r_f = R_f^T (p_f - C(u_f))          translation, path frame, scene units
    q_f = quat(R_f)^-1 * root_q_f       orientation

Solve onto an edited curve C': u'_f = u'(s_f) (or the time parameter in TIME mode);
past either end the path continues straight along the end tangent (a closed curve
wraps instead: s_f is taken modulo its length, the motion walks round it); then

    p'_f = C'(u'_f) + R'_f r_f,         root_q'_f = quat(R'_f) * q_f.

PROJECTED progress through a reversal the root turns through (a turnaround on the
spot, ``core.path_window``'s ``turned``) gives the root's rotation its own arc length
h_f (``PathBinding.heading_distance``, ``_turned_heading``): q_f = quat(R(h_f))^-1 *
root_q_f and root_q'_f = quat(R'(h_f)) * q_f, while the position keeps the frame at
s_f (held over the stands: a standing root stays put, its drift the source's).

With the unedited curve this reproduces the input to rounding. No per-frame loops.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .adaptive_knots import frame_parameter
from .arc_length import ArcLengthTable
from .curves import is_closed
from .frames import HEADING, heading_components, heading_halves, path_frames
from .held_pace import paced_through, standing_weights
from .held_reversals import holds_of
from .path_window import WindowedPath
from .progress import (
    PROJECTED,
    SMOOTH_SECONDS,
    TIME,
    check_progress_mode,
    hold_standing,
    progress_distances,
    smoothed,
    standing_runs,
)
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
    heading_window: float = 0.0
    point_window: float | None = None  # the frame origins' window (None: heading_window)
    path: WindowedPath | None = None  # the bound curve's path: edited reversals swing as its
    heading_distance: np.ndarray | None = None  # (N,) arc lengths of the direction the
    # root's rotation rides on (None: ``distance``; PROJECTED's, ``_turned_heading``)


@dataclass(frozen=True)
class SolvedMotion:
    """Root world motion on the edited path: ``positions`` (N, 3), ``rotations`` (N, 4)."""

    positions: np.ndarray
    rotations: np.ndarray
    parameters: np.ndarray
    path_length: float
    frame_rotations: np.ndarray | None = None  # (N, 4) path frames used


def _path_points(curve, table: ArcLengthTable, distance: np.ndarray, window: float,
                 point_window: float | None = None, reference: WindowedPath | None = None,
                 path: WindowedPath | None = None):
    """Frame origins, frame directions and parameters at arc lengths ``distance`` (N,).

    With a ``window`` (scene units of path), the path seen at that scale, its origins at
    the scale ``point_window`` (``core.path_window``): where the path turns sharply or
    doubles back, the frame turns over that length instead of flipping at a point. With
    ``window`` 0, the curve point and its tangent. Past either end the path continues
    straight along the direction at the end; a closed curve wraps (``distance`` modulo
    its length). ``reference``: the bound curve's windowed path, whose reversals the
    path's keep the turning sense of (``core.path_window``); ``path``: this curve's, when
    already made.
    """
    if path is None:
        path = _windowed(curve, table, window, point_window, reference)
    if is_closed(curve):
        distance = np.mod(distance, table.length)
    u = table.u_of_s(distance)
    if path is not None:
        point, direction = path.at(distance)
        return point, direction, u
    point, direction = curve.evaluate(u, derivatives=1)
    if distance.min(initial=0.0) >= 0.0 and distance.max(initial=0.0) <= table.length:
        return point, direction, u  # all on the curve (a NaN distance goes on below)
    return _past_the_ends(point, direction, distance, table.length), direction, u


def _past_the_ends(point: np.ndarray, direction: np.ndarray, distance: np.ndarray,
                   length: float) -> np.ndarray:
    """``point`` (N, 3) carried on along the end tangent ``direction`` by how far each
    distance (N,) lies beyond ``[0, length]``: the curve extended straight past its ends
    (in place; returned)."""
    beyond = distance - np.clip(distance, 0.0, length)
    outside = beyond != 0.0
    if outside.any():
        step = direction[outside]
        norm = np.linalg.norm(step, axis=1, keepdims=True)
        point[outside] += beyond[outside, None] * step / np.where(norm > 0.0, norm, 1.0)
    return point


def _path_directions(curve, table: ArcLengthTable, distance: np.ndarray,
                     path: WindowedPath | None) -> np.ndarray:
    """The frame directions (N, 3) ``_path_points`` gives at arc lengths ``distance``
    (N,), ``path`` the curve's windowed path (None: the tangent)."""
    if is_closed(curve):
        distance = np.mod(distance, table.length)
    if path is not None:
        return path.directions_at(distance)
    return curve.evaluate(table.u_of_s(distance), derivatives=1)[1]


def _windowed(curve, table: ArcLengthTable, window: float, point_window: float | None,
              reference: WindowedPath | None = None, holds=None) -> WindowedPath | None:
    """The curve's ``WindowedPath`` (None with ``window`` 0: the tangent frame); ``holds``
    picks the reversals held on a bound curve (``core.held_reversals.holds_of``)."""
    if window <= 0.0:
        return None
    return WindowedPath.of(curve, table, window, point_window, reference, holds)


def root_height(track: RootTrack, curve) -> float:
    """The root's median height above the path at the same time, scene units (about a
    leg; 0 or less when the path follows the height)."""
    return float(np.median(
        track.positions[:, 2] - curve.evaluate(track.time_parameter, 0)[0][:, 2]))


TURN_SECONDS = 1.0  # the path frame takes at least about this long for a half turn
SPEED_PERCENTILE = 99  # ... at this percentile of the root's speed
OFFSET_WINDOWS = 4.0  # the window is at least this x the root's usual distance from the path
OFFSET_PERCENTILE = 90


def default_point_window(height: float, table: ArcLengthTable, offset: float = 0.0) -> float:
    """The frame origins' window (scene units): half the root's median height above the
    path (``root_height``, about half a leg; a path that follows the height, the root on
    it, falls back to 1% of its length), or ``OFFSET_WINDOWS`` x ``offset``, the root's
    usual distance from the path (``root_offset``), whichever is longer.

    The frame turns at most about half a turn per window (``core.path_window``), so a
    root ``|r|`` from the path swings at most ``pi |r| / w`` times as far as the path
    point moves: a poor fit, the root a leg from its path, would otherwise swing the
    whole body round the path point wherever an edit turns the path under it.
    """
    base = 0.5 * height if height > 0.0 else 0.01 * table.length
    return max(base, OFFSET_WINDOWS * offset)


def default_heading_window(
    height: float, table: ArcLengthTable, speed: float = 0.0, offset: float = 0.0
) -> float:
    """The heading's window (scene units): ``default_point_window``, or the path the
    root covers in ``TURN_SECONDS`` at ``speed`` (scene units per second), whichever is
    longer: an edit that puts a reversal where the root runs turns the body over
    ``TURN_SECONDS`` at least. (The origins keep the shorter window: they cut a turn of
    radius ``R`` by about ``w^2 / (24 R)``.)
    """
    return max(default_point_window(height, table, offset), TURN_SECONDS * speed)


def root_speed(track: RootTrack, fps: float, seconds: float = 0.25) -> float:
    """The root's ``SPEED_PERCENTILE`` horizontal speed, scene units per second: net
    displacement over ``seconds`` (sway and steps average out), over the clip."""
    times = (track.frames - track.frames[0]) / fps
    later = np.searchsorted(times, times + seconds)
    inside = later < len(times)
    if not inside.any():
        return 0.0
    start, stop = np.flatnonzero(inside), later[inside]
    step = track.positions[stop, :2] - track.positions[start, :2]
    speed = np.hypot(step[:, 0], step[:, 1]) / (times[stop] - times[start])
    return float(np.percentile(speed, SPEED_PERCENTILE))


def root_offset(track: RootTrack, curve, table: ArcLengthTable, distance: np.ndarray) -> float:
    """The root's ``OFFSET_PERCENTILE`` horizontal distance from its point on the curve
    at arc lengths ``distance``, scene units."""
    offset = track.positions - curve.evaluate(table.u_of_s(distance), derivatives=0)[0]
    return float(np.percentile(np.hypot(offset[:, 0], offset[:, 1]), OFFSET_PERCENTILE))


@dataclass(frozen=True)
class BindStats:
    """What ``bind`` measures of a track on its curve before it binds the frames: the
    curve's arc-length ``table``, the root's ``height`` above it (``root_height``), its
    usual ``offset`` from it at the progress distances (``root_offset``) and its
    ``speed`` (``root_speed``, 0 without a frame rate). Scene units."""

    table: ArcLengthTable
    height: float
    offset: float
    speed: float

    def stretched(self, factor: float) -> BindStats:
        """The stats of the track and curve stretched by ``factor`` on the ground about
        the same point (``core.retime.scale_travel``, ``core.timing_path.stretched_curve``)
        with the distances times ``factor``: the table's lengths, the offset and the speed
        times ``factor``, the height kept (exact for a curve on the floor)."""
        return BindStats(self.table.stretched(factor), self.height, self.offset * factor,
                         self.speed * factor)


def bind_stats(track: RootTrack, curve, distance: np.ndarray,
               fps: float | None = None) -> BindStats:
    """``BindStats`` of ``track`` on ``curve`` at the progress ``distance`` (N,) (``bind``'s
    before smoothing), its speed at ``fps`` (None: 0)."""
    table = ArcLengthTable.for_curve(curve)
    return BindStats(table, root_height(track, curve),
                     root_offset(track, curve, table, np.asarray(distance, dtype=float)),
                     0.0 if fps is None else root_speed(track, fps))


def bind(
    track: RootTrack,
    curve,
    progress: str = "PROJECTED",
    orientation: str = HEADING,
    backtrack_tolerance: float | None = None,
    heading_window: float | None = None,
    fps: float | None = None,
    distance: np.ndarray | None = None,
    frames: np.ndarray | None = None,
    stats: BindStats | None = None,
    parameter_frames: np.ndarray | None = None,
) -> PathBinding:
    """Store ``track`` relative to ``curve`` (the unedited fitted path).

    ``heading_window`` (scene units): the length of path the frame direction averages
    over (see ``_path_points``); None picks ``default_heading_window``, 0 the tangent.
    The frame origins average over ``default_point_window`` (at most as long).
    ``fps``: the frame rate ``track.frames`` count in; given, PROJECTED progress is
    smoothed over ``progress.SMOOTH_SECONDS``, holds the reversals the root does not
    turn through (as TIME and ARC_LENGTH do, ``core.held_reversals``) with its progress
    blended into ARC_LENGTH's there (``core.held_pace``: the projection stalls at a
    hairpin's apex), holds still over the clip's standing runs
    (``progress.hold_standing``), and the default window grows with the root's
    speed (``default_heading_window``). ``distance``: the progress distances
    (``progress.progress_distances`` of this track, curve, mode and tolerance) when
    already measured (``core.length.projected_distances``): not measured again.
    ``frames``: indices of the frames to bind alone (a drag shows one): the progress and
    windows are the whole track's, the binding holds those frames (as ``solve``'s
    ``frames``: equal to the whole binding there but where the path's tangent vanishes).
    ``stats``: ``bind_stats(track, curve, distance, fps)`` when already known (with
    ``distance``). ``parameter_frames``: an adaptive-knot fit's (``PathFit``,
    ``core.adaptive_knots``): each frame's curve parameter is read from them
    (``frame_parameter``), not its normalized time; TIME and ARC_LENGTH read the path
    there and PROJECTED's descent starts there.
    """
    check_progress_mode(progress)
    table = ArcLengthTable.for_curve(curve) if stats is None else stats.table
    if not table.length > 0.0:
        raise ValueError("the path has zero length: fit with a clip whose root travels")
    u_time = track.time_parameter if parameter_frames is None else \
        frame_parameter(track.frames, parameter_frames)
    if distance is None:
        distance = progress_distances(
            progress, curve, table, track.positions, u_time, backtrack_tolerance
        )
    else:
        distance = np.asarray(distance, dtype=float)
        if distance.shape != (len(track),):
            raise ValueError(f"distance must be ({len(track)},), got {distance.shape}")
    if stats is None:
        height = root_height(track, curve)
        offset = root_offset(track, curve, table, distance)
    else:
        height, offset = stats.height, stats.offset
    if heading_window is None:
        if stats is not None:
            speed = stats.speed
        else:
            speed = 0.0 if fps is None else root_speed(track, fps)
        heading_window = default_heading_window(height, table, speed, offset)
    point_window = min(float(heading_window), default_point_window(height, table, offset))
    holds = None  # the reversals the root does not turn through (core.held_reversals)
    path = None
    heading_distance = None  # the frame directions' arc lengths (None: ``distance``)
    if progress != PROJECTED:
        holds = holds_of(track.rotations, table.s_of_u(u_time) if progress == TIME else distance)
    elif fps is not None:
        # samples a second: a clip keyed every other frame has half the frame rate's
        sample_rate = fps / float(np.median(np.diff(track.frames)))
        distance = smoothed(distance, int(round(SMOOTH_SECONDS * sample_rate / 2)))
        holds = holds_of(track.rotations, distance)
        path = _windowed(curve, table, float(heading_window), point_window, holds=holds)
        runs = standing_runs(track.positions, sample_rate, height)
        regions = np.empty((0, 2)) if path is None else path.held_on(table)
        if len(regions):  # through the held reversals: ARC_LENGTH's progress, but not
            # where the root stands
            distance = paced_through(distance, table.s_of_u(u_time), regions,
                                     0.5 * float(heading_window),
                                     standing_weights(u_time, runs, curve.breakpoints()))
        distance = hold_standing(distance, track.positions, sample_rate, height, runs)
        if path is not None and path.turned is not None and len(path.turned):
            heading_distance = _turned_heading(distance, table.s_of_u(u_time), path.turned,
                                               0.5 * float(heading_window))
    frame_numbers, positions, root_rotations = track.frames, track.positions, track.rotations
    if frames is not None:
        frames = np.asarray(frames, dtype=np.int64).reshape(-1)
        frame_numbers, positions = frame_numbers[frames], positions[frames]
        root_rotations, u_time, distance = root_rotations[frames], u_time[frames], distance[frames]
        if heading_distance is not None:
            heading_distance = heading_distance[frames]
    if path is None:
        path = _windowed(curve, table, float(heading_window), point_window, holds=holds)
    if progress == TIME:
        point, tangent = _time_points(curve, table, u_time, heading_window, point_window,
                                      path=path)
    else:
        point, tangent, _ = _path_points(curve, table, distance, heading_window, point_window,
                                         path=path)
    rotation, frame_rotation = path_frames(tangent, orientation)
    if heading_distance is not None:  # the root's rotation rides on its own frame
        frame_rotation = path_frames(_path_directions(curve, table, heading_distance, path),
                                     orientation)[1]
    residual = np.einsum("nji,nj->ni", rotation, positions - point)
    residual_rotation = quat_multiply(quat_conjugate(frame_rotation), root_rotations)
    return PathBinding(
        frames=frame_numbers,
        progress=progress,
        orientation=orientation,
        u_time=u_time,
        distance=distance,
        residual_translation=residual,
        residual_rotation=residual_rotation,
        original_length=table.length,
        heading_window=float(heading_window),
        point_window=point_window,
        path=path,
        heading_distance=heading_distance,
    )


def _turned_heading(held: np.ndarray, arc: np.ndarray, regions: np.ndarray,
                    margin: float) -> np.ndarray:
    """The arc lengths (N,) the root's rotation takes its frame direction at: PROJECTED's
    ``held`` progress blended into ARC_LENGTH's ``arc`` through the reversals the root
    turns through (``regions`` (J, 2), eased over ``margin`` either side:
    ``core.held_pace.paced_through``), where the projection stalls at the cusp and
    ``hold_standing`` holds it over the stands while the actor turns on the spot: the
    frame's half turn is spread over the turnaround at the clip's pace instead of landing
    on the frames after the stands. Positions keep the held frame (``PathBinding``)."""
    return paced_through(held, arc, regions, margin)


def stretched_binding(binding: PathBinding, factor: float, about: np.ndarray,
                      table: ArcLengthTable) -> PathBinding:
    """``binding`` stretched on the ground by ``factor`` about ``about`` (x, y): the
    binding of its track and its curve both stretched so (``core.retime.scale_travel``,
    ``core.timing_path.stretched_curve``: heights kept), seen through windows ``factor``
    times as long and held over the same standing runs. The distances, the length and
    the windows are ``factor`` times the bound ones, the residuals' ground components
    too (``r = R^T (p - C)``: ``p - C`` stretches, and a frame turning about +Z commutes
    with the stretch), the residual rotations and times and the path frames are kept;
    ``table`` is the stretched curve's. Exact for a curve on the floor (a Length: Curve
    drag stretches the timed root's travel on every step: bound once, stretched after)."""
    if factor == 1.0:
        return binding
    residual = binding.residual_translation.copy()
    residual[:, :2] *= factor
    path = None if binding.path is None else binding.path.stretched(factor, about, table)
    return replace(
        binding,
        distance=binding.distance * factor,
        heading_distance=(None if binding.heading_distance is None
                          else binding.heading_distance * factor),
        residual_translation=residual,
        original_length=binding.original_length * factor,
        heading_window=binding.heading_window * factor,
        point_window=None if binding.point_window is None else binding.point_window * factor,
        path=path,
    )


def _time_points(curve, table: ArcLengthTable, u: np.ndarray, window: float,
                 point_window: float | None = None, reference: WindowedPath | None = None,
                 path: WindowedPath | None = None):
    """Points and frame directions at curve parameters ``u`` (TIME progress)."""
    if window <= 0.0:
        return curve.evaluate(u, derivatives=1)
    point, direction, _ = _path_points(curve, table, table.s_of_u(u), window, point_window,
                                       reference, path)
    return point, direction


def solve(binding: PathBinding, curve, frames: np.ndarray | None = None,
          table: ArcLengthTable | None = None, on_bound: bool = False) -> SolvedMotion:
    """Root motion of ``binding`` re-solved onto ``curve`` (possibly edited).

    ``frames``: indices (not a mask) of the frames to solve (default: all); the arrays
    then hold those frames alone. Each frame is solved on its own, so they equal the
    whole solve's there but for quaternion signs (made continuous over the frames asked
    for) and, with a heading window of 0, frames where the path's tangent vanishes (a
    cusp: they take the heading of the last valid frame before them among those asked
    for, else the first after; "vanishes" is relative to the largest tangent among them).
    ``table``: ``ArcLengthTable.for_curve(curve)`` when already made. ``on_bound``:
    ``curve`` is the one ``binding`` was bound to (and ``table`` the table it was bound
    with): its windowed path is the binding's own (``binding.path``: a path's reversals
    swing as they do on itself), not made again.
    """
    if frames is not None:
        frames = np.asarray(frames)
        if frames.dtype == bool:
            raise TypeError("frames: pass frame indices, not a mask (np.flatnonzero(mask))")
        binding = _restricted(binding, frames.astype(np.int64))
    table = ArcLengthTable.for_curve(curve) if table is None else table
    window = binding.heading_window
    path = binding.path if on_bound and binding.path is not None else None
    if path is None and binding.heading_distance is not None:  # made once for both
        path = _windowed(curve, table, window, binding.point_window, binding.path)
    if binding.progress == TIME:
        u = binding.u_time
        point, tangent = _time_points(curve, table, u, window, binding.point_window,
                                      binding.path, path)
    else:
        point, tangent, u = _path_points(curve, table, binding.distance, window,
                                         binding.point_window, binding.path, path)
    turning = tangent  # the directions the root's rotation rides on
    if binding.heading_distance is not None:
        turning = _path_directions(curve, table, binding.heading_distance, path)
    if binding.orientation == HEADING:
        positions, rotations, frames = _compose_heading(tangent, point, binding, turning)
        return SolvedMotion(positions, rotations, u, table.length, frames)
    rotation, frame_rotation = path_frames(tangent, binding.orientation)
    positions = point + np.einsum("nij,nj->ni", rotation, binding.residual_translation)
    turning_rotation = (frame_rotation if binding.heading_distance is None
                        else path_frames(turning, binding.orientation)[1])
    rotations = quat_multiply(turning_rotation, binding.residual_rotation)
    return SolvedMotion(positions, quat_make_continuous(rotations), u, table.length,
                        frame_rotation)


def _restricted(binding: PathBinding, frames: np.ndarray) -> PathBinding:
    """``binding`` on the frames ``frames`` (indices) only."""
    return replace(
        binding,
        frames=binding.frames[frames],
        u_time=binding.u_time[frames],
        distance=binding.distance[frames],
        heading_distance=(None if binding.heading_distance is None
                          else binding.heading_distance[frames]),
        residual_translation=binding.residual_translation[frames],
        residual_rotation=binding.residual_rotation[frames],
    )


def _compose_heading(tangent, point, binding: PathBinding, turning=None):
    """``p' = C' + Rz r`` and ``q' = qz' * q_res`` written out for rotations about +Z,
    ``Rz`` the heading of ``tangent``, ``qz'`` that of ``turning`` (default ``tangent``:
    ``PathBinding.heading_distance``). Returns positions, rotations and the frames
    ``Rz`` (as quaternions).

    Both factors are continuous in sign, so the product is too.
    """
    cosine, sine = heading_components(tangent)
    residual = binding.residual_translation
    positions = np.empty((len(point), 3))  # the point plus the turned residual, per column
    np.add(point[:, 0], cosine * residual[:, 0] - sine * residual[:, 1], out=positions[:, 0])
    np.add(point[:, 1], sine * residual[:, 0] + cosine * residual[:, 1], out=positions[:, 1])
    np.add(point[:, 2], residual[:, 2], out=positions[:, 2])
    w0, z0 = heading_halves(cosine, sine)
    frames = np.zeros((len(w0), 4))  # (w0, 0, 0, z0), written without stacking
    frames[:, 0], frames[:, 3] = w0, z0
    if turning is not None and turning is not tangent:
        w0, z0 = heading_halves(*heading_components(turning))
    w, x, y, z = binding.residual_rotation.T
    rotations = np.empty((len(w0), 4))  # qz' * q_res column by column: no stacking copy
    np.multiply(w0, w, out=rotations[:, 0])
    rotations[:, 0] -= z0 * z
    np.multiply(w0, x, out=rotations[:, 1])
    rotations[:, 1] -= z0 * y
    np.multiply(w0, y, out=rotations[:, 2])
    rotations[:, 2] += z0 * x
    np.multiply(w0, z, out=rotations[:, 3])
    rotations[:, 3] += z0 * w
    return positions, rotations, frames
