"""The path seen at the scale of a window: the frame a motion rides on along it.

A frame bound at arc length ``s`` rides on the path frame ``(P(s), heading(s))``. Taken
at a point (``P = C(s)``, the heading the tangent's) the frame turns as fast as the
curve does: at a cusp (a polynomial that doubles back) it flips half a turn in one
step, and through a turn tighter than the root's offset from the path it spins. On
the fitted curve the residuals undo all of that; on an edited curve that moves such
a place to other frames (a scale shifts every feature along the arc length) they do
not, and the whole body jumps. So the frame is the path at the scale of a window:

* heading: the angle of the chord ``C(s + w/2) - C(s - w/2)`` (the path's direction
  of travel at the scale ``w``; wiggles and loops smaller than the window cancel in
  it), unwrapped along the path and averaged over ``s +- w/2``. Where the chord is
  long this is its direction; where it shrinks through a reversal (its angle swings
  half a turn in a short stretch, or flips at an exact cusp) the mean spreads the
  swing over the window: the frame turns at most ``swing / w`` radians per unit of arc
  length;
* origin: the path's mean point over ``s +- p/2`` for a shorter ``p`` (``p <= w``):
  where the curve doubles back it slows to a halt instead of reversing in a step while
  the heading turns; elsewhere it stays within ``p^2 / (24 R)`` of the curve (a turn of
  radius ``R``), so the root follows the drawn path and keeps its speed round corners.
  Where that shorter mean runs back against the heading (a to-and-fro shorter than the
  heading's window, which the heading does not turn through) the origin blends into
  the mean over the heading's window, which moves along the heading's own chord: the
  frame slows through the to-and-fro instead of sliding back under a body that faces
  forward (``_origins``).

The curve is continued straight past both ends along its chords over the first and
the last window (where frames whose arc length is beyond the curve go), so windows
never shorten at the ends, and a frame a window or more past an end runs exactly
along that line. A closed (cyclic) curve is not continued but wraps: its samples past
either end are the curve's own points round the loop, and arc lengths are taken modulo
its length (``core.curves.is_closed``).

Where the path doubles back within the window (the chord shorter than
``REVERSAL_CHORD`` of the arc it spans), the sense its heading swings through the
reversal (half a turn left or right) rests on a sideways offset far smaller than the
window, and an edit can flip it: the frame would then turn a whole turn relative to the
bound one, and the body with it. Given the bound curve's path as a ``reference``, each
such reversal swings the way the bound curve's swings at the same curve parameter (by
the nearest whole turn; the angles through the reversal are then spread evenly between
its two ends, the chord being too short to say more; the whole turns are counted on
the swing between the chords half a window either side of the reversal, which do not
span it): continuous along the path, the same directions at either end, unchanged where
the senses agree.

Sampled once per curve, every ``1 / SAMPLES_PER_WINDOW`` of the shorter window from
the start (an edit near the end leaves the samples before it bit for bit unchanged),
and interpolated linearly per frame. Units: scene units; radians.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .arc_length import ArcLengthTable
from .contacts import intervals_of
from .curves import is_closed

SAMPLES_PER_WINDOW = 8
REVERSAL_CHORD = 0.3  # a chord shorter than this x the arc it spans: the path doubles back
_MAX_SAMPLES = 65536


def _end_reaches(table: ArcLengthTable, window: float) -> np.ndarray:
    """The arc lengths (4,) of the end chords' ends: 0, ``r``, ``L - r``, ``L`` for the
    reach ``r`` (the window, at most the length ``L``)."""
    length = table.length
    reach = min(window, length)
    return np.array([0.0, reach, length - reach, length])


def _end_directions(curve, table: ArcLengthTable, window: float,
                    near: np.ndarray | None = None) -> np.ndarray:
    """Unit directions (2, 3) of the curve's straight continuations before its start and
    past its end: its chords over the first and the last window of arc length (the
    direction of travel there at the window's scale; a hook at an end, smaller than
    the window, does not turn them), the end tangent where a chord vanishes. ``near``
    (4, 3): the curve's points at ``_end_reaches``, when already evaluated."""
    reaches = _end_reaches(table, window)
    if near is None:
        near = curve.evaluate(table.u_of_s(reaches), 0)[0]
    ends = np.empty((2, 3))
    tangents = None
    for end, chord in ((0, near[1] - near[0]), (1, near[3] - near[2])):
        norm = float(np.linalg.norm(chord))
        if norm > 1e-9 * reaches[1]:
            ends[end] = chord / norm
            continue
        if tangents is None:  # a vanished chord: the end tangents, evaluated then
            tangents = curve.evaluate(np.array([0.0, 1.0]), derivatives=1)[1]
        norm = float(np.linalg.norm(tangents[end]))
        ends[end] = tangents[end] / norm if norm > 1e-9 * reaches[1] else (1.0, 0.0, 0.0)
    return ends


def _means(values: np.ndarray, half: int) -> np.ndarray:
    """Trapezoid means of samples ``values`` (M, ...) over ``2 half`` cells centred on
    each of the samples ``half .. M - 1 - half``."""
    cells = 0.5 * (values[1:] + values[:-1])
    total = np.concatenate((np.zeros((1,) + values.shape[1:]), np.cumsum(cells, axis=0)))
    return (total[2 * half:] - total[: len(total) - 2 * half]) / (2 * half)


def _reversal_runs(flat: np.ndarray, span: float) -> np.ndarray:
    """The reversals (K, 2) of chord lengths ``flat`` (M,): the chords either side of
    each run of chords shorter than ``REVERSAL_CHORD`` x ``span`` (sample indices), runs
    touching either end of the samples left out."""
    runs = intervals_of(flat < REVERSAL_CHORD * span)
    runs = runs[(runs[:, 0] > 0) & (runs[:, 1] < len(flat) - 1)]
    return np.stack((runs[:, 0] - 1, runs[:, 1] + 1), axis=1)


def _widened(ends: np.ndarray, regions: np.ndarray, origin: float,
             spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """The reversals ``ends`` (K, 2, sample indices of chords centred every ``spacing``
    from ``origin``) that overlap none of the held ``regions`` (H, 2, arc lengths), and
    the regions widened over those that overlap them."""
    if not len(regions) or not len(ends):
        return ends, regions
    spans = origin + spacing * ends
    overlap = ((spans[:, None, 0] <= regions[None, :, 1])
               & (spans[:, None, 1] >= regions[None, :, 0]))
    regions = regions.copy()
    for run, region in zip(*np.nonzero(overlap), strict=True):
        regions[region, 0] = min(regions[region, 0], spans[run, 0])
        regions[region, 1] = max(regions[region, 1], spans[run, 1])
    return ends[~overlap.any(axis=1)], regions


def _reversals_as(reference: WindowedPath, angle: np.ndarray, ends: np.ndarray, span: float,
                  origin: float, spacing: float, table: ArcLengthTable) -> np.ndarray:
    """Unwrapped chord angles ``angle`` (M,) whose reversals ``ends`` (the chords either
    side of runs shorter than ``REVERSAL_CHORD`` x ``span``, ``_reversal_runs``) swing
    as ``reference``'s do at the same curve parameter: where the whole swing through a
    run differs from the reference's by about a whole turn ``2 pi k``, the angles after
    the run gain ``2 pi k`` and those inside are spread evenly from the run's start to
    its (moved) end. One pass per reversal.

    The whole swing is measured between the chords half a ``span`` before the run and
    half a ``span`` after it (held at the ends of the samples): a chord centred farther
    than that from the run does not span it, so the heading has not begun (or has done)
    its swing there. Across the run alone a wide hairpin's swing is mostly missing (its
    chords dip under the threshold only near the apex), and the rest of the half turn,
    taken as the edit's own change, can hide a flipped sense (a drag of the modern
    dance's point 4 two legs along: PROJECTED 1.47, the frame a whole turn off)."""
    angle = np.array(angle, dtype=float)
    if not len(ends):
        return angle
    settled = _flanks(ends, span, spacing, len(angle))[:, [0, 3]]  # the outer flanks
    centre = origin + spacing * settled.ravel()
    inside = np.clip(centre, 0.0, table.length)
    bound = reference.chord_angle_at(table.u_of_s(inside), centre - inside).reshape(-1, 2)
    turns = np.round(((bound[:, 1] - bound[:, 0])
                      - (angle[settled[:, 1]] - angle[settled[:, 0]])) / (2.0 * np.pi))
    for (before, after), k in zip(ends, turns, strict=True):
        if k == 0.0:
            continue
        swing = angle[after] + 2.0 * np.pi * k - angle[before]
        angle[after:] += 2.0 * np.pi * k
        angle[before + 1:after] = angle[before] + swing * (
            np.arange(1, after - before) / (after - before))
    return angle


def _flanks(ends: np.ndarray, span: float, spacing: float, count: int) -> np.ndarray:
    """Sample indices (K, 4) about reversals ``ends`` (K, 2): the chord half a ``span``
    before, the chords either side, the chord half a ``span`` after (held at the ends of
    the ``count`` samples)."""
    reach = int(round(0.5 * span / spacing))
    return np.clip(np.stack((ends[:, 0] - reach, ends[:, 0], ends[:, 1],
                             ends[:, 1] + reach), axis=1), 0, count - 1)


def _hold_reversals(angle: np.ndarray, grid: np.ndarray, regions: np.ndarray,
                    turns: np.ndarray, span: float) -> np.ndarray:
    """Unwrapped chord angles ``angle`` (M,) at arc lengths ``grid`` with the reversals
    ``regions`` (K, 2: the arc lengths of the chords either side) held: past a region
    the angles lose the half turns ``m pi`` its swing makes, inside it they run linearly
    between its held ends (the chord too short to say more).

    ``m`` is the number of half turns nearest the swing between the chords half a
    ``span`` either side of the region that has the parity of the bound ``turns`` (odd:
    a reversal): a swing of +179 degrees and one of -181 degrees both leave -1 degree,
    so a held frame is continuous through an edit that flips the reversal's sense, and
    follows an edit that turns the path past it by a few degrees."""
    angle = np.array(angle, dtype=float)
    for (before, after), bound in zip(regions, turns, strict=True):
        swing = (np.interp(after + 0.5 * span, grid, angle)
                 - np.interp(before - 0.5 * span, grid, angle))
        half_turns = bound + 2.0 * np.round(0.5 * (swing / np.pi - bound))
        start = np.interp(before, grid, angle)
        stop = np.interp(after, grid, angle) - half_turns * np.pi
        angle[grid > after] -= half_turns * np.pi
        inside = (grid > before) & (grid <= after)
        angle[inside] = start + (stop - start) * (grid[inside] - before) / (after - before)
    return angle


BACKWARD_FULL = 0.3  # the short mean running back at this x the progress speed along the
# heading (or faster): the origin is the heading window's mean there
BACKWARD_REACH = 1.0  # point windows: the blend's weight is held at its largest over this
BACKWARD_SPREAD = 2.0  # point windows: ... and then averaged over this (both centred)


def _held(values: np.ndarray, reach: int) -> np.ndarray:
    """The largest of ``values`` (M,) within ``reach`` samples either side (the ends
    held): a running maximum, continuous in ``values``."""
    if reach <= 0:
        return values
    padded = np.concatenate((np.full(reach, values[0]), values, np.full(reach, values[-1])))
    held = padded[: len(values)].copy()
    for shift in range(1, 2 * reach + 1):  # one pass per sample of the reach, not per frame
        np.maximum(held, padded[shift:shift + len(values)], out=held)
    return held


def _origins(grid: np.ndarray, angle: np.ndarray, half: int, point_half: int,
             spacing: float, count: int) -> np.ndarray:
    """Frame origins (count, 3) at the samples ``2 half ..`` of ``grid`` (every
    ``spacing``): the mean point over the point window (``2 point_half`` cells), blended
    towards the mean over the heading's window (``2 half`` cells) where the short mean
    runs back against the chord direction ``angle`` (at the samples ``half ..``).

    The short mean moves ``(C(s + p/2) - C(s - p/2)) / p`` per unit of arc length. Where
    the path doubles back within the heading's window without the heading swinging (a
    to-and-fro shorter than the window: the actor stepped back without turning) that
    runs back at up to the progress speed while the heading holds. On the bound curve the
    residuals undo it; an edit that moves the stretch to the arc lengths of other frames
    (ARC_LENGTH or PROJECTED progress once the curve's start grows) moves the root back
    against the body's own walk there, twice the progress speed relative to the bound
    frame (the modern dance's first point dragged two legs back: ARC_LENGTH 1.47). The
    long mean moves ``(C(s + w/2) - C(s - w/2)) / w``, along the chord whose angle the
    heading averages: not back against it, and slowly where the path doubles back.

    Blend weight: the short mean's backward speed along the chord over ``BACKWARD_FULL``
    (clipped to [0, 1]: 0 wherever it moves forward, so a path that never runs back
    keeps the short mean exactly), held at its largest over ``BACKWARD_REACH`` point
    windows (the whole to-and-fro blends fully, not only its fastest part) and averaged
    over ``BACKWARD_SPREAD`` point windows (both centred): the origin changes
    continuously with the curve, the weight by at most ``1 / BACKWARD_SPREAD`` per point
    window of arc length."""
    centre = np.arange(half, len(grid) - half)  # the samples the chords are centred on
    short = (grid[centre + point_half] - grid[centre - point_half]) / (2 * point_half * spacing)
    backward = -(short[:, 0] * np.cos(angle) + short[:, 1] * np.sin(angle))
    first = 2 * half - point_half  # the short means start at sample point_half
    near = _means(grid, point_half)[first:first + count]
    raw = np.clip(backward / BACKWARD_FULL, 0.0, 1.0)
    if not raw.any():
        return near
    spread = max(1, min(half, int(round(BACKWARD_SPREAD * point_half))))
    weight = _means(_held(raw, int(round(BACKWARD_REACH * point_half))), spread)
    weight = weight[half - spread:half - spread + count]  # at the samples 2 half ..
    far = _means(grid, half)[half:half + count]
    return near + weight[:, None] * (far - near)


@dataclass(frozen=True)
class WindowedPath:
    """Frames every ``spacing`` of arc length from ``origin``: ``samples`` (M, 6) hold
    the frame origin (x, y, z) and the unit direction (the mean heading horizontally,
    scaled by the cosine of the mean slope, which is z), ``steps`` (M - 1, 6) their
    differences; past the samples the frame runs straight along ``ends`` (2, 3); on a
    closed curve (``period`` > 0) arc lengths are first taken modulo ``period``."""

    origin: float
    spacing: float
    samples: np.ndarray
    steps: np.ndarray
    ends: np.ndarray
    period: float = 0.0  # a closed curve's length: arc lengths wrap modulo it (0: open)
    chord_angles: np.ndarray | None = None  # unwrapped chord angles every spacing, radians
    chord_origin: float = 0.0  # the arc length of the first chord's centre
    table: ArcLengthTable | None = None  # the curve's, to find its parameter's arc length
    held: np.ndarray | None = None  # (K, 4) held reversals: u and arc length beyond an end
    # of the chords either side (before, after), curve parameters of the bound curve
    held_turns: np.ndarray | None = None  # (K,) their half turns on the bound curve (odd)
    turned: np.ndarray | None = None  # (J, 2) arc lengths of the chords either side of the
    # reversals the bound motion turns through (those ``holds`` did not pick)

    def held_on(self, table: ArcLengthTable) -> np.ndarray:
        """The arc lengths (K, 2) on a curve with arc-length ``table`` (the bound or an
        edited one) of the chords either side of the held reversals."""
        if self.held is None or not len(self.held):
            return np.empty((0, 2))
        u, beyond = self.held[:, 0::2], self.held[:, 1::2]
        return table.s_of_u(u.ravel()).reshape(u.shape) + beyond

    def chord_angle_at(self, u: np.ndarray, beyond: np.ndarray) -> np.ndarray:
        """Unwrapped chord angles (radians) at curve parameters ``u`` plus ``beyond`` arc
        length past an end (held at the first and last sample)."""
        s = self.table.s_of_u(u) + beyond
        grid = self.chord_origin + self.spacing * np.arange(len(self.chord_angles))
        return np.interp(s, grid, self.chord_angles)

    @classmethod
    def of(cls, curve, table: ArcLengthTable, window: float,
           point_window: float | None = None,
           reference: WindowedPath | None = None,
           holds: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
           ) -> WindowedPath:
        """The frames of ``curve`` (with its arc-length ``table``): headings over
        ``window``, origins over ``point_window`` (default and at most ``window``); its
        reversals swing the way ``reference``'s (the bound curve's path) do, and those
        the reference holds are held (``_hold_reversals``) where the reference's were
        (at the same curve parameters; widened over any reversal of this curve that
        overlaps one). Without a reference, ``holds`` picks the reversals to hold: given
        the arc lengths (K, 4) of their ``_flanks`` and their swings (K,) (radians,
        between the outer flanks), True for a reversal the motion does not turn
        through; only a swing nearest an odd number of half turns is held."""
        length = table.length
        point_window = window if point_window is None else min(point_window, window)
        spacing = max(point_window / SAMPLES_PER_WINDOW, length / _MAX_SAMPLES)
        half = max(1, int(round(0.5 * window / spacing)))
        point_half = max(1, int(round(0.5 * point_window / spacing)))
        before = 4 * half + 1  # samples past each end: the outer frames lie on the lines
        count = int(np.ceil(length / spacing)) + 2 * before
        s = (np.arange(count + 1) - before) * spacing
        # the samples' points and the end chords' in one evaluation
        wrapped = np.mod(s, length) if is_closed(curve) else np.clip(s, 0.0, length)
        points = curve.evaluate(table.u_of_s(np.concatenate((
            wrapped, _end_reaches(table, window)))), derivatives=0)[0]
        grid, near = points[:len(s)], points[len(s):]
        ends = _end_directions(curve, table, window, near)
        if not is_closed(curve):  # round a closed loop: no straight continuation
            grid += (np.minimum(s, 0.0)[:, None] * ends[0]
                     + np.maximum(s - length, 0.0)[:, None] * ends[1])
        chord = grid[2 * half:] - grid[: len(grid) - 2 * half]  # at samples half..
        angle = np.arctan2(chord[:, 1], chord[:, 0])
        flat = np.hypot(chord[:, 0], chord[:, 1])
        valid = flat > 1e-9 * window
        if not valid.any():
            angle = np.zeros(len(chord))
        elif not valid.all():  # no horizontal travel: keep the heading before
            index = np.maximum.accumulate(np.where(valid, np.arange(len(chord)), -1))
            angle = angle[np.where(index < 0, int(np.argmax(valid)), index)]
        angle = np.unwrap(angle)
        chord_origin = float(s[half])
        span = 2 * half * spacing
        travel = angle  # the chord angles the origins test against (not held)
        held, held_turns, turned = None, None, None
        if not is_closed(curve) and (reference is not None or holds is not None):
            reversals = _reversal_runs(flat, span)
            centres = chord_origin + spacing * np.arange(len(angle))
            if reference is not None:
                regions = reference.held_on(table)
                held, held_turns = reference.held, reference.held_turns
                reversals, regions = _widened(reversals, regions, chord_origin, spacing)
                angle = _reversals_as(reference, angle, reversals, span, chord_origin, spacing,
                                      table)
                travel = angle
            else:
                flanks = _flanks(reversals, span, spacing, len(angle))
                swing = angle[flanks[:, 3]] - angle[flanks[:, 0]]
                half_turns = np.round(swing / np.pi)
                chosen = ((np.mod(half_turns, 2.0) == 1.0)
                          & np.asarray(holds(centres[flanks], swing), dtype=bool))
                regions = centres[reversals[chosen]]
                turned = centres[reversals[~chosen & (np.mod(half_turns, 2.0) == 1.0)]]
                held_turns = half_turns[chosen]
                inside = np.clip(regions, 0.0, length)
                held = np.stack((table.u_of_s(inside[:, 0]), regions[:, 0] - inside[:, 0],
                                 table.u_of_s(inside[:, 1]), regions[:, 1] - inside[:, 1]),
                                axis=1)
            if len(regions):
                angle = _hold_reversals(angle, centres, regions, held_turns, span)
        heading = _means(angle, half)  # at samples 2 half ..
        slope = np.clip(_means(chord[:, 2] / (2 * half * spacing), half), -1.0, 1.0)
        level = np.sqrt(1.0 - slope * slope)
        samples = np.empty((len(heading), 6))
        samples[:, :3] = _origins(grid, travel, half, point_half, spacing, len(heading))
        samples[:, 3] = level * np.cos(heading)
        samples[:, 4] = level * np.sin(heading)
        samples[:, 5] = slope
        return cls(float(s[2 * half]), spacing, samples, np.diff(samples, axis=0), ends,
                   length if is_closed(curve) else 0.0, travel, chord_origin, table,
                   held, held_turns, turned)

    def stretched(self, factor: float, about: np.ndarray,
                  table: ArcLengthTable) -> WindowedPath:
        """The path of this curve stretched on the ground by ``factor`` about ``about``
        (x, y) (``core.timing_path.stretched_curve``, heights kept) seen through windows
        ``factor`` times as long, ``table`` the stretched curve's: each sample's origin
        stretched, its arc length times ``factor``, its direction and chord angle kept.
        Exact for a curve on the floor (a stretch of the ground plane is a similarity of
        it: chords keep their angles, means are linear); an open curve."""
        if self.period > 0.0:
            raise ValueError("a closed curve's path is not stretched")
        factor = float(factor)
        centre = np.asarray(about, dtype=float)[:2]
        samples = self.samples.copy()
        samples[:, :2] = centre + factor * (samples[:, :2] - centre)
        steps = self.steps.copy()
        steps[:, :2] *= factor
        held = None
        if self.held is not None:
            held = self.held.copy()
            held[:, 1::2] *= factor
        return WindowedPath(self.origin * factor, self.spacing * factor, samples, steps,
                            self.ends, 0.0, self.chord_angles, self.chord_origin * factor,
                            table, held, self.held_turns,
                            None if self.turned is None else self.turned * factor)

    def at(self, distance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Frame origins (N, 3) and directions (N, 3) at arc lengths ``distance``:
        interpolated linearly between the samples (the directions so nearly unit: a
        sample's heading differs from the next by at most a turn over 8 samples)."""
        position = self._position(distance)
        values = self._interpolated(position, slice(None))
        return self._continued(values[:, :3], position), values[:, 3:]

    def directions_at(self, distance: np.ndarray) -> np.ndarray:
        """Frame directions (N, 3) at arc lengths ``distance`` (``at``'s directions)."""
        return self._interpolated(self._position(distance), slice(3, 6))

    def _position(self, distance: np.ndarray) -> np.ndarray:
        """Arc lengths ``distance`` (N,) in sample steps from the first sample (wrapped
        round a closed path)."""
        distance = np.asarray(distance, dtype=float)
        if self.period > 0.0:
            distance = np.mod(distance, self.period)
        return (distance - self.origin) / self.spacing

    def _interpolated(self, position: np.ndarray, columns: slice) -> np.ndarray:
        """The samples' ``columns`` at sample positions ``position`` (N,, ``_position``),
        linear between samples, held at the first and the last."""
        last = len(self.samples) - 1
        clipped = np.clip(position, 0.0, last)
        cell = np.minimum(clipped.astype(np.intp), last - 1)
        return (self.samples[cell, columns]
                + (clipped - cell)[:, None] * self.steps[cell, columns])

    def _continued(self, points: np.ndarray, position: np.ndarray) -> np.ndarray:
        """Origins ``points`` (N, 3) at sample positions ``position`` moved on straight
        along ``ends`` by the arc length past the samples."""
        last = len(self.samples) - 1
        beyond = (position - np.clip(position, 0.0, last)) * self.spacing
        outside = beyond != 0.0
        if outside.any():
            ahead = beyond[outside, None]
            points[outside] += ahead * np.where(ahead > 0.0, self.ends[1], self.ends[0])
        return points
