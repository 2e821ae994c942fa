"""Progress: where along the path each frame sits.

* ``TIME``: the path parameter is normalized time (Gleicher 2001, section 3); the
  speed changes when the path length changes.
* ``ARC_LENGTH``: the arc length of the fitted path at the frame's time (section 4):
  the speed along the path is kept.
* ``PROJECTED``: the arc length of the root's closest point on the path, found by
  descent from the frame's time (local, never jumping across a wandering path), kept
  monotone within a tolerance and never faster than 1.5x the root's own speed: a
  standing actor stays put instead of sliding. Given the clip's fps, ``smoothed``
  averages it over ``SMOOTH_SECONDS`` (where the closest point hops across a turn of a
  wandering path, the path point ramps instead of gliding at the speed limit for a few
  frames: on an edited path, that glide turned the frame fast enough to jerk the body)
  and ``hold_standing`` then holds it still over each standing run (one path point per
  run).
"""

from __future__ import annotations

import numpy as np

from .arc_length import ArcLengthTable
from .contacts import intervals_of
from .curves import evaluate_ground
from .easing import smoothstep

TIME = "TIME"
ARC_LENGTH = "ARC_LENGTH"
PROJECTED = "PROJECTED"
PROGRESS_MODES = (TIME, ARC_LENGTH, PROJECTED)
# Each mode's label and tooltip, in the order the panel and the CLI list them (the
# recommended one first): the one spelling the add-on and the batch both read.
PROGRESS_CHOICES: dict[str, tuple[str, str]] = {
    PROJECTED: ("Projected", "Distance of the root's closest point on the path, kept "
                "monotone: a standing actor stays put (recommended)"),
    ARC_LENGTH: ("Arc Length", "Arc length of the fitted path at the frame's time (Gleicher "
                 "2001): keeps the speed, but pauses can slide"),
    TIME: ("Time", "The path parameter is time: speed changes with the path's length"),
}
SPEED_LIMIT = 1.5  # progress along the path at most this times the root's own speed


def cli_progress_name(mode: str) -> str:
    """A mode as the batch CLI spells it: lower case, no underscore (``arclength``)."""
    return mode.lower().replace("_", "")


def check_progress_mode(mode: str) -> None:
    if mode not in PROGRESS_MODES:
        raise ValueError(f"unknown progress mode {mode!r}: use {', '.join(PROGRESS_CHOICES)}")


def project_onto_curve(
    curve,
    positions: np.ndarray,
    u_guess: np.ndarray,
    window: float,
    iterations: int = 10,
) -> np.ndarray:
    """Parameters (N,) of the locally closest curve points (horizontal), from ``u_guess``.

    Descent from the frame's own time parameter: Newton steps on
    ``g(u) = (C(u) - p) . C'(u)`` (xy only) inside a trust region that starts at a
    quarter of ``window``, doubles after a step that brings the point closer and shrinks
    after one that does not, never leaving ``u_guess +- window``. Following the branch of
    the curve the frame's time points at (instead of the closest point anywhere in the
    window) keeps the projection continuous where the path turns tighter than the
    root's offset from it, and where a low-degree path doubles back.

    A frame whose step is refused and would be refused again at every later iteration
    (``_stuck``) leaves the iteration: its ``u`` is final, and the stop test (every
    candidate within 1e-12 of its ``u``) keeps its constant gap. The result is the same,
    bit for bit, as iterating every frame all the way.
    """
    positions = np.asarray(positions, dtype=float)
    low = np.clip(u_guess - window, 0.0, 1.0)
    high = np.clip(u_guess + window, 0.0, 1.0)
    result = np.clip(np.asarray(u_guess, dtype=float), 0.0, 1.0)
    x, y = positions[:, 0], positions[:, 1]  # per coordinate: sums of two columns
    point = evaluate_ground(curve, result, derivatives=0)[0].T
    best_distance = (point[0] - x) ** 2 + (point[1] - y) ** 2
    trust = np.full(len(result), 0.25 * window)
    active = np.arange(len(result))  # the frames still iterating
    u = result
    stuck_gap = 0.0  # the largest |candidate - u| of the frames that left (constant)
    for iteration in range(iterations):
        point, first, second = (value.T for value in evaluate_ground(curve, u, derivatives=2))
        offset_x, offset_y = point[0] - x, point[1] - y
        gradient = offset_x * first[0] + offset_y * first[1]
        speed_squared = first[0] ** 2 + first[1] ** 2
        hessian = speed_squared + (offset_x * second[0] + offset_y * second[1])
        hessian = np.maximum(hessian, 0.1 * speed_squared)
        step = np.where(hessian > 0.0, gradient / np.where(hessian > 0.0, hessian, 1.0), 0.0)
        candidate = np.clip(u - np.clip(step, -trust, trust), low, high)
        gap = np.abs(candidate - u)
        if gap.max(initial=stuck_gap) < 1e-12:
            break  # converged everywhere
        moved = evaluate_ground(curve, candidate, derivatives=0)[0].T
        candidate_distance = (moved[0] - x) ** 2 + (moved[1] - y) ** 2
        better = candidate_distance < best_distance
        stuck = _stuck(better, candidate, u, step, trust, iterations - 1 - iteration)
        u = np.where(better, candidate, u)
        best_distance = np.where(better, candidate_distance, best_distance)
        trust = np.where(better, np.minimum(2.0 * trust, window), 0.25 * trust)
        if stuck.any():
            result[active] = u
            stuck_gap = float(gap[stuck].max(initial=stuck_gap))
            keep = ~stuck
            active, u, trust = active[keep], u[keep], trust[keep]
            best_distance, low, high, x, y = (values[keep] for values in (best_distance, low,
                                                                          high, x, y))
    result[active] = u
    return result


def _stuck(better: np.ndarray, candidate: np.ndarray, u: np.ndarray, step: np.ndarray,
           trust: np.ndarray, remaining: int) -> np.ndarray:
    """The frames of ``project_onto_curve`` whose candidate is refused now and at each of
    the ``remaining`` iterations left: refused, ``u`` stays, so the next step is the same;
    the trust region only shrinks (x 1/4 a refusal), so the candidate stays the same while
    the step fits inside it (``|step| <= trust / 4^remaining``), or when it is ``u``
    itself (a smaller step from ``u`` towards a clamp stays at ``u``). The same candidate
    is refused again: its distance is the one refused."""
    fits = np.abs(step) <= trust * 0.25**remaining
    return ~better & ((candidate == u) | fits)


def speed_limited(distance: np.ndarray, allowed_steps: np.ndarray) -> np.ndarray:
    """Distances that never advance more than ``allowed_steps`` (N - 1,) in one frame.

    ``s'_f = min(s_f, s'_{f-1} + m_f)``, solved without a loop: with ``c = cumsum(m)``,
    ``s'_f - c_f = min over k <= f of (s_k - c_k)``, a running minimum. A projection that
    jumps across a tight turn becomes a glide at the allowed speed instead of a teleport.
    """
    budget = np.concatenate(([0.0], np.cumsum(allowed_steps)))
    return np.minimum.accumulate(distance - budget) + budget


def monotone_within(distance: np.ndarray, tolerance: float) -> np.ndarray:
    """Distances never more than ``tolerance`` behind their running maximum."""
    return np.maximum(distance, np.maximum.accumulate(distance) - tolerance)


def progress_distances(
    mode: str,
    curve,
    table: ArcLengthTable,
    positions: np.ndarray,
    u_time: np.ndarray,
    backtrack_tolerance: float | None = None,
    window: float | None = None,
) -> np.ndarray:
    """Arc length s_f (N,) along ``curve`` for each frame, scene units.

    For ``TIME`` this is the arc length at the time parameter (reported only; TIME
    solves by parameter). ``window`` (in u) defaults to two knot spans or segments.
    """
    check_progress_mode(mode)
    if mode != PROJECTED:
        return table.s_of_u(u_time)
    if window is None:
        window = 2.0 / max(len(curve.breakpoints()) - 1, 1)
    u = project_onto_curve(curve, positions, u_time, window)
    if backtrack_tolerance is None:
        backtrack_tolerance = 0.01 * table.length
    distance = monotone_within(table.s_of_u(u), backtrack_tolerance)
    steps = np.linalg.norm(np.diff(np.asarray(positions)[:, :2], axis=0), axis=1)
    slack = 0.1 * float(np.median(steps)) if len(steps) else 0.0
    return speed_limited(distance, SPEED_LIMIT * steps + slack)


SMOOTH_SECONDS = 0.25  # s: PROJECTED progress is averaged over about this long


def smoothed(distance: np.ndarray, width: int) -> np.ndarray:
    """``distance`` (N,) averaged twice over ``width`` samples (a triangle twice as wide),
    the ends held: a hop of the projection becomes a ramp over that long, and the
    progress stays monotone where it was."""
    distance = np.asarray(distance, dtype=float)
    if width < 2 or len(distance) < 2:
        return distance
    for _ in range(2):
        before, after = (width - 1) // 2, width // 2
        padded = np.concatenate((np.full(before, distance[0]), distance,
                                 np.full(after, distance[-1])))
        total = np.concatenate(([0.0], np.cumsum(padded)))
        distance = (total[width:] - total[:-width]) / width
    return distance


STANDING_WINDOW = 0.25  # s: a window this long whose net travel is slow is standing
STANDING_SPEED = 0.1  # root heights per second of net travel (about 0.1 m/s for an adult)
HOLD_BLEND = 0.2  # s: the hold eases in and out over at least this long beside a run
HOLD_RATE = 0.5  # the eased path point gains at most this x the root's median step a frame


def standing_runs(positions: np.ndarray, fps: float, height: float) -> list[tuple[int, int]]:
    """(start, stop) frame index ranges where the root stands.

    A frame stands when a ``STANDING_WINDOW`` window covering it has a net horizontal
    displacement below ``STANDING_SPEED * height`` per second: sway and shuffles stay
    inside, a slow walk does not. ``height`` is the root's height above the ground
    (scene units), so the rule is the same in metres, centimetres or inches.
    """
    positions = np.asarray(positions, dtype=float)
    count = len(positions)
    width = max(int(round(STANDING_WINDOW * fps)), 1)
    limit = STANDING_SPEED * height * width / fps
    if count <= width or limit <= 0.0:
        return []
    starts = np.arange(count - width)
    step = positions[starts + width, :2] - positions[starts, :2]
    still = starts[np.einsum("ni,ni->n", step, step) < limit * limit]
    covered = np.zeros(count + 1)
    np.add.at(covered, still, 1.0)
    np.add.at(covered, still + width + 1, -1.0)
    runs = intervals_of(np.cumsum(covered)[:count] > 0.5)
    return [(int(first), int(last) + 1) for first, last in runs]


PACE_PERCENTILE = 99.0  # of the window speeds: a track's walking pace


def walking_pace(positions: np.ndarray, fps: float) -> float:
    """The track's walking pace, scene units a second: the ``PACE_PERCENTILE`` percentile
    of its ``STANDING_WINDOW`` windows' net horizontal speed (0.0 for a track shorter
    than a window). Scale-free: a track whose ground travel is stretched by ``k`` about
    any point has ``k`` times the pace (``timing_path.timing_fit`` measures its stands
    in it)."""
    positions = np.asarray(positions, dtype=float)
    width = max(int(round(STANDING_WINDOW * fps)), 1)
    if len(positions) <= width:
        return 0.0
    step = np.linalg.norm(positions[width:, :2] - positions[:-width, :2], axis=1)
    return float(np.percentile(step, PACE_PERCENTILE)) * fps / width


def hold_standing(
    distance: np.ndarray, positions: np.ndarray, fps: float, height: float,
    runs: list[tuple[int, int]] | None = None,
) -> np.ndarray:
    """Distances held still over each standing run, eased in and out beside it.

    Inside a run every frame takes the distance of the run's middle frame, so the
    path point and path frame are one for the whole run and the re-solved root there is
    the source's, moved rigidly: a standing actor drifts exactly as much as in the
    capture, on any edited path. Beside a run the correction ``held - distance`` eases
    (smoothstep) back to zero, within the run's share of the gap to the next run (half
    of it) and over ``HOLD_BLEND`` seconds or longer, so that the path point never gains
    more than ``HOLD_RATE`` x the root's median moving step a frame on the root (faster, the
    edited path would drag the root sideways). Where the gap is too short for that, the
    run is held only partly (its correction scaled down). One pass per run. ``runs``:
    ``standing_runs(positions, fps, height)`` when already found.
    """
    distance = np.asarray(distance, dtype=float)
    count = len(distance)
    if runs is None:
        runs = standing_runs(positions, fps, height)
    if not runs:
        return distance
    steps = np.linalg.norm(np.diff(positions[:, :2], axis=0), axis=1)
    moving = np.ones(len(steps), dtype=bool)
    for start, stop in runs:
        moving[start:stop - 1] = False
    rate = max(HOLD_RATE * float(np.median(steps[moving] if moving.any() else steps)), 1e-12)
    blend = max(int(round(HOLD_BLEND * fps)), 1)
    # each run's neighbours (far sentinels past the clip's ends)
    starts = [start for start, _ in runs] + [3 * count]
    stops = [-2 * count] + [stop for _, stop in runs]
    correction = np.zeros(count)
    for number, (start, stop) in enumerate(runs):
        held = distance[(start + stop - 1) // 2]
        room = (  # frames this run may ease over on each side
            min((start - stops[number]) // 2, start),
            min((starts[number + 1] - stop) // 2, count - stop),
        )
        edge = (held - distance[start], held - distance[stop - 1])
        scale = min([1.0] + [side_room * rate / (1.5 * abs(change))
                             for side_room, change, beyond in zip(room, edge, (start, count - stop),
                                                                  strict=True)
                             if abs(change) > 0.0 and beyond > 0])  # frames to ease into
        correction[start:stop] = scale * (held - distance[start:stop])
        for side, (side_room, change) in enumerate(zip(room, edge, strict=True)):
            frames = min(side_room, max(blend, int(np.ceil(1.5 * abs(scale * change) / rate))))
            if frames <= 0:
                continue
            ease = 1.0 - smoothstep(np.arange(1, frames + 1) / (frames + 1.0))
            if side == 0:
                correction[start - frames:start] = scale * change * ease[::-1]
            else:
                correction[stop:stop + frames] = scale * change * ease
    return distance + correction
