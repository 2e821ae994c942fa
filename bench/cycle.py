"""Walk any curve to its end (issue 14): Length: Curve on the shared walks and runs.

Per clip: ``core.motion.Motion`` of the BVH (legs, contacts), its loop
(``core.loop.find_loop``) and per target curve of arc length ``L`` the route the add-on
and the batch run: ``core.timing.fit_timing(motion, L, length=CURVE)`` with no marks
(loops, a time warp, the strides stretched off the feet touching down,
``core.stride``), its distances the pipeline's as ``blender/timing.py`` passes them (a
``BuildCache`` of ``closest_distances`` on ``core.timing_path.timing_fit``, scale-free,
one per clip as the add-on keeps one per source); beside it
``core.length.fit_length(motion, L, measure=...)`` (the measure the fitted path and
PROJECTED progress). Each then goes through the core pipeline as the add-on runs it:
``fit_path`` on the built motion, ``bind`` (PROJECTED),
``solve`` on the target, ``foot_lock.with_root_motion`` and ``lock_feet``.

Fit: direct B-spline (``BSPLINE``), one control point per 1.2 legs of travel or 1.5 a
second, whichever is more, at least 16, for the source and for the built motion alike
(a cubic polynomial cannot follow a built motion forty metres long whose loops turn a
little each; a count per second keeps the built motion's lead-in fitted as the source's).

Targets: (a) an S-curve five times the fitted path's length, drawn as a Bezier from the
fitted path's start along its start tangent (straight, a left arc and a right arc of
radius 4 m, straight; no fit section); (b) the fitted path scaled 0.6x and 1.7x about
its start.

Measures (leg: ``Motion.leg_length``, hip to ankle; the source's numbers from the source
on its own fitted path):

* end gap: the root's last ground position to the curve's end, minus the source's own
  end offset from its fitted path (target <= 0.25 leg);
* speed ratio: median horizontal root speed over moving frames (``bench.metrics``),
  result over source (target within 12%);
* lateral p95: the root's distance to its curve (``distance_to_path``), 95th
  percentile (on at most 1000 evenly spaced frames), result minus source (target <= 5%
  of a leg);
* one-frame ratio: over the body's joints, the largest one-frame move of the result over
  that joint's largest in the source; the worst joint (target <= 1.35);
* skating share: the share of samples in which a foot point (ankle, toe) within 6% of a
  leg of its lowest height moves faster than 0.55 leg/s over 0.05 s (the 20 fps skate
  metric, from every frame), over all foot points, locked result minus source
  (percentage points, target <= 2);
* facing error: per frame, the body's facing (the hips' line turned a quarter) relative
  to the path frame at the root's progress, against the source frame it plays; the
  median absolute difference (target <= 10 deg);
* final-stop drift: clips whose source ends standing (``bench.metrics.standing_mask``):
  the largest drift of the root over that last standing run, result minus source
  (target <= 1% of a leg).

Before: ``Length: Clip`` (today), the source bound to its fitted path and solved on the
target, unlocked: its end gap.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from bench import clips as clip_io
from bench.metrics import distance_to_path, horizontal_speed, run_drift, runs, standing_mask
from bench.report import Section, Table, targets_summary
from core import skeleton
from core.arc_length import ArcLengthTable
from core.curves import BezierCurve, NurbsCurve
from core.fit import fit_path
from core.foot_lock import lock_feet, path_rotations, plan_foot_lock, with_root_motion
from core.length import fit_length, fitted_measure
from core.loop import LoopError, find_loop, loop_candidates
from core.motion import Motion
from core.progress import walking_pace
from core.solve import bind, solve
from core.timing import CURVE, BuildCache, fit_timing
from core.timing_path import timing_fit

WALKS = (
    "cmu_02_01_walk_straight.bvh",
    "bandai2_walk_normal_001_straight.bvh",
    "bandai2_walk_turn_left_normal_007.bvh",
    "bandai2_run_normal_040.bvh",
    "bandai1_walk_back_happy_001.bvh",
    "cmu_131_02_start_walk_stop.bvh",
)
QUICK_WALKS = ("cmu_02_01_walk_straight.bvh", "cmu_131_02_start_walk_stop.bvh")
PROGRESS = "PROJECTED"
POINTS_PER_LEG = 1.0 / 1.2  # fit control points per leg of travel
MIN_POINTS = 16
POINTS_PER_SECOND = 1.5
S_RADIUS = 4.0  # metres
S_TURN = np.pi / 2  # each arc of the S, at most
SKATE_FPS = 20.0
SKATE_HEIGHT = 0.06  # legs above the point's lowest
SKATE_SPEED = 0.55  # legs per second
TARGETS = {"end gap": 0.25, "speed": 0.12, "lateral": 0.05, "step": 1.35, "skate": 2.0,
           "facing": 10.0, "stop drift": 0.01}


def load_motion(clip: clip_io.Clip) -> Motion:
    """The clip as a ``Motion`` in Blender's Z-up metres (T-pose frames dropped)."""
    return Motion.from_bvh(clip.bvh_clip, clip.metres_per_unit)


def fit_curve(track, leg: float, fps: float):
    """The bench's fit (module docstring)."""
    seconds = (track.frames[-1] - track.frames[0]) / fps
    points = max(MIN_POINTS, round(track.travel() / leg * POINTS_PER_LEG),
                 round(seconds * POINTS_PER_SECOND))
    points = int(min(len(track), points))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fit_path(track, 3, points, 4, method="BSPLINE", leg_length=leg, fps=fps).curve


def scaled_curve(curve: NurbsCurve, factor: float) -> NurbsCurve:
    """``curve`` scaled horizontally by ``factor`` about its start."""
    start = curve.evaluate(np.zeros(1), 0)[0][0]
    points = curve.points.copy()
    points[:, :2] = start[:2] + factor * (points[:, :2] - start[:2])
    return NurbsCurve(points, order=curve.order, weights=curve.weights, endpoint=curve.endpoint)


def s_curve(start: np.ndarray, heading: float, length: float, radius: float = S_RADIUS,
            turn: float = S_TURN) -> BezierCurve:
    """A drawn S of arc length ``length``: straight, left arc, right arc, straight (arcs
    of ``radius``, each turning ``min(turn, 0.3 length / radius)``), as a Bezier whose
    arcs are split into pieces of at most 45 deg (handles ``4/3 tan(a/4) r``)."""
    turn = min(turn, 0.3 * length / radius)
    straight = 0.5 * (length - 2.0 * radius * turn)
    pieces = max(1, int(np.ceil(turn / (np.pi / 4))))
    co = [np.array([start[0], start[1]])]
    direction = heading
    handles = []  # (out handle length, in handle length) per segment
    point = co[0]
    segments = [("line", straight)] + [("arc", +turn / pieces)] * pieces
    segments += [("arc", -turn / pieces)] * pieces + [("line", straight)]
    for kind, amount in segments:
        if kind == "line":
            end = point + amount * np.array([np.cos(direction), np.sin(direction)])
            out_handle = point + (end - point) / 3.0
            in_handle = end - (end - point) / 3.0
        else:
            side = np.sign(amount)
            centre = point + radius * np.array([-np.sin(direction), np.cos(direction)]) * side
            end_direction = direction + amount
            end = centre - radius * np.array([-np.sin(end_direction), np.cos(end_direction)]) * side
            k = 4.0 / 3.0 * np.tan(abs(amount) / 4.0) * radius
            out_handle = point + k * np.array([np.cos(direction), np.sin(direction)])
            in_handle = end - k * np.array([np.cos(end_direction), np.sin(end_direction)])
            direction = end_direction
        handles.append((out_handle, in_handle))
        co.append(end)
        point = end
    right = [h[0] for h in handles] + [2 * co[-1] - handles[-1][1]]
    left = [2 * co[0] - handles[0][0]] + [h[1] for h in handles]
    z = np.full((len(co), 1), float(start[2]))
    co, left, right = (np.hstack((np.array(xy), z)) for xy in (co, left, right))
    return BezierCurve(co=co, left=left, right=right)


def follow(motion: Motion, curve, leg: float):
    """The core pipeline on ``motion`` along ``curve``: (locked world (N, J, 4, 4), the
    solved motion, the binding, the motion's fitted curve)."""
    track = motion.root_track()
    fitted = fit_curve(track, leg, motion.fps)
    binding = bind(track, fitted, PROGRESS, fps=motion.fps)
    solved = solve(binding, curve)
    top = motion.object_matrix
    bent = with_root_motion(motion.skeleton, motion.basis, motion.motion_joint,
                            solved.positions, solved.rotations, top)
    plan = plan_foot_lock(motion.skeleton, motion.legs, motion.world,
                          path_rotations(binding, fitted), motion.contacts, fps=motion.fps,
                          motion_joint=motion.motion_joint)
    locked, _ = lock_feet(plan, bent, solved.frame_rotations, top)
    return skeleton.forward_kinematics(motion.skeleton, locked, top), solved, binding, fitted


def skating_share(world: np.ndarray, motion: Motion) -> float:
    """% of foot-point samples (ankle, toe) that skate: within ``SKATE_HEIGHT`` legs of the
    point's lowest height and faster than ``SKATE_SPEED`` legs/s over 1/``SKATE_FPS`` s.

    The 20 fps metric, taken from every frame (the position 0.05 s later interpolated)
    instead of every third or sixth frame alone: the same measure, without the aliasing
    that makes a 20 fps sampling of a clip and of its time-warped copy disagree."""
    leg = motion.leg_length
    lag = motion.fps / SKATE_FPS  # frames, fractional at 30 fps
    frames = np.arange(int(np.floor(len(world) - 1 - lag)) + 1)
    later = frames + lag
    low_index = np.minimum(np.floor(later).astype(np.int64), len(world) - 2)
    fraction = (later - low_index)[:, None]
    skating, total = 0, 0
    for limb in motion.legs:
        for joint in (limb.ankle, limb.toe):
            if joint is None:
                continue
            point = world[:, joint, :3, 3]
            ahead = point[low_index] * (1.0 - fraction) + point[low_index + 1] * fraction
            low = point[frames, 2] - point[:, 2].min() < SKATE_HEIGHT * leg
            speed = np.linalg.norm(ahead[:, :2] - point[frames, :2], axis=1) * SKATE_FPS
            skating += int(np.sum(low & (speed > SKATE_SPEED * leg)))
            total += len(frames)
    return 100.0 * skating / max(total, 1)


def facing(world: np.ndarray, motion: Motion, frame_rotations: np.ndarray) -> np.ndarray:
    """(N,) the body's facing relative to the path frame, radians (module docstring)."""
    left, right = motion.legs[0].hip, motion.legs[1].hip
    lateral = world[:, left, :2, 3] - world[:, right, :2, 3]
    body = np.arctan2(lateral[:, 0], -lateral[:, 1])  # the hips' line turned a quarter
    w, z = frame_rotations[:, 0], frame_rotations[:, 3]
    path = 2.0 * np.arctan2(z, w)
    return np.angle(np.exp(1j * (body - path)))


def one_frame_ratio(world: np.ndarray, source: np.ndarray, joints: np.ndarray) -> float:
    """Worst joint's largest one-frame move, result over the source's."""
    def largest(w):
        return np.linalg.norm(np.diff(w[:, joints][:, :, :3, 3], axis=0), axis=2).max(axis=0)
    return float(np.max(largest(world) / np.maximum(largest(source), 1e-12)))


def final_stop(positions: np.ndarray, fps: float) -> tuple[int, int] | None:
    """The standing run that ends the clip, or None."""
    standing = runs(standing_mask(positions, fps))
    if standing and standing[-1][1] == len(positions):
        return standing[-1]
    return None


def stop_drift(root: np.ndarray, played: np.ndarray, stop: tuple[int, int] | None,
               leg: float) -> float | None:
    """Drift (legs) of ``root`` over the frames that play the source frames ``stop``."""
    if stop is None:
        return None
    frames = np.flatnonzero((played >= stop[0]) & (played < stop[1]))
    return run_drift(root, frames[0], frames[-1] + 1) / leg if len(frames) > 1 else None


def lateral_p95(positions: np.ndarray, curve) -> float:
    """95th percentile of the distance to ``curve`` (``distance_to_path``), on at most
    1000 evenly spaced frames (its cost is frames x curve samples)."""
    step = max(1, len(positions) // 1000)
    return float(np.percentile(distance_to_path(positions[::step], curve), 95))


def source_reference(motion: Motion) -> dict:
    """The source on its own fitted path: what each measure compares against."""
    leg = motion.leg_length
    track = motion.root_track()
    curve = fit_curve(track, leg, motion.fps)
    binding = bind(track, curve, PROGRESS, fps=motion.fps)
    frames = solve(binding, curve).frame_rotations
    positions = track.positions
    moving = ~standing_mask(positions, motion.fps)
    end = curve.evaluate(np.ones(1), 0)[0][0]
    stop = final_stop(positions, motion.fps)
    locked, *_ = follow(motion, curve, leg)
    return {
        "curve": curve,
        "binding": binding,
        "end offset": float(np.linalg.norm(positions[-1, :2] - end[:2])) / leg,
        "speed": float(np.median(horizontal_speed(positions, motion.fps)[moving])),
        "lateral": lateral_p95(positions, curve) / leg,
        "skate": skating_share(motion.world, motion),
        "lock skate": skating_share(locked, motion),
        "facing": facing(motion.world, motion, frames),
        "stop": stop,
        "stop drift": stop_drift(positions, np.arange(len(positions)), stop, leg),
    }


def measure_row(motion: Motion, reference: dict, result, curve) -> dict:
    """Every measure of one built and bent result."""
    leg = motion.leg_length
    built = result.motion
    world, solved, _, _ = follow(built, curve, leg)
    root = world[:, motion.motion_joint, :3, 3]
    end = curve.evaluate(np.ones(1), 0)[0][0]
    moving = ~standing_mask(root, motion.fps)
    speed = float(np.median(horizontal_speed(root, motion.fps)[moving]))
    played = np.clip(np.rint(result.source_frames).astype(np.int64), 0, len(motion) - 1)
    turn = facing(world, built, solved.frame_rotations) - reference["facing"][played]
    drift = stop_drift(root, played, reference["stop"], leg)
    return {
        "end gap": float(np.linalg.norm(root[-1, :2] - end[:2])) / leg - reference["end offset"],
        "speed": speed / reference["speed"],
        "lateral": lateral_p95(root, curve) / leg - reference["lateral"],
        "step": one_frame_ratio(world, motion.world, motion.body_joints),
        "skate": skating_share(world, built) - reference["skate"],
        "facing": float(np.degrees(np.median(np.abs(np.angle(np.exp(1j * turn)))))),
        "stop drift": None if drift is None else drift - reference["stop drift"],
    }


def clip_length_row(motion: Motion, reference: dict, curve) -> list:
    """Length: Clip (today): the source bent onto ``curve``, unlocked: end gap, worst
    one-frame ratio, final-stop drift."""
    leg = motion.leg_length
    solved = solve(reference["binding"], curve)
    basis = with_root_motion(motion.skeleton, motion.basis, motion.motion_joint,
                             solved.positions, solved.rotations, motion.object_matrix)
    world = skeleton.forward_kinematics(motion.skeleton, basis, motion.object_matrix)
    end = curve.evaluate(np.ones(1), 0)[0][0]
    gap = float(np.linalg.norm(solved.positions[-1, :2] - end[:2])) / leg
    drift = stop_drift(solved.positions, np.arange(len(motion)), reference["stop"], leg)
    return [gap - reference["end offset"],
            one_frame_ratio(world, motion.world, motion.body_joints),
            None if drift is None else 100 * (drift - reference["stop drift"])]


def missed(row: dict) -> list[str]:
    """The targets a row misses (``TARGETS``), by name."""
    checks = {
        "end gap": row["end gap"] <= TARGETS["end gap"],
        "speed": abs(row["speed"] - 1.0) <= TARGETS["speed"],
        "lateral": row["lateral"] <= TARGETS["lateral"],
        "1-frame move": row["step"] <= TARGETS["step"],
        "skating": row["skate"] <= TARGETS["skate"],
        "facing": row["facing"] <= TARGETS["facing"],
        "final-stop drift": row["stop drift"] is None
        or row["stop drift"] <= TARGETS["stop drift"],
    }
    return [name for name, met in checks.items() if not met]


def _targets(motion: Motion, fitted) -> dict:
    """The three target curves of a clip (module docstring)."""
    length = ArcLengthTable.for_curve(fitted).length
    start, tangent = (v[0] for v in fitted.evaluate(np.zeros(1), 1))
    heading = float(np.arctan2(tangent[1], tangent[0]))
    return {
        "S-curve 5x": s_curve(start, heading, 5.0 * length),
        "fitted 0.6x": scaled_curve(fitted, 0.6),
        "fitted 1.7x": scaled_curve(fitted, 1.7),
    }


def clip_rows(clip: clip_io.Clip, tables: dict[str, Table], misses: list[list[str]]) -> None:
    motion = load_motion(clip)
    leg = motion.leg_length
    started = time.perf_counter()
    candidates = loop_candidates(motion)
    try:
        loop = find_loop(motion, candidates=candidates)
    except LoopError as error:
        tables["loops"].add(clip.short, "refused", None, None, None, None, None, str(error))
        return
    search_ms = 1e3 * (time.perf_counter() - started)
    reference = source_reference(motion)
    tables["loops"].add(clip.short, f"{loop.start}-{loop.stop - 1}", loop.cycles,
                        loop.error_pct, loop.pose_error_pct, search_ms,
                        reference["lock skate"] - reference["skate"], "")
    measure = fitted_measure(lambda track: fit_curve(track, leg, motion.fps), motion.fps,
                             PROGRESS)
    pace = walking_pace(motion.root_track().positions, motion.fps)
    cache = BuildCache(motion, fit=timing_fit(leg, motion.fps, pace=pace), scale_free=True)
    for name, curve in _targets(motion, reference["curve"]).items():
        target = ArcLengthTable.for_curve(curve).length
        tables["before"].add(clip.short, name, *clip_length_row(motion, reference, curve))
        routes = {"curve": lambda target=target: fit_timing(
            motion, target, length=CURVE, candidates=candidates, cache=cache)}
        if "length" in tables:
            routes["length"] = lambda target=target: fit_length(
                motion, target, candidates=candidates, measure=measure)
        for table, build in routes.items():
            _route_row(tables[table], clip.short, name, target, build, motion, reference,
                       curve, misses if table == "curve" else [])


def _route_row(table: Table, clip: str, name: str, target: float, build, motion: Motion,
               reference: dict, curve, misses: list[list[str]]) -> None:
    """One row of ``table``: ``build()`` (a ``fit_timing`` or ``fit_length`` result) bent
    onto ``curve`` and measured; its misses appended to ``misses``."""
    started = time.perf_counter()
    try:
        result = build()
    except ValueError as error:
        table.add(clip, name, target, *([None] * 10), f"refused: {error}")
        misses.append(["refused"])
        return
    build_ms = 1e3 * (time.perf_counter() - started)
    row = measure_row(motion, reference, result, curve)
    missing = missed(row)
    misses.append(missing)
    warp = getattr(result, "warp", None)
    if warp is None:  # a timing: output frames per built frame
        warp = (len(result) - 1) / max(len(result.built) - 1, 1)
    table.add(
        clip, name, target, row["end gap"], row["speed"], 100 * row["lateral"],
        row["step"], row["skate"], row["facing"],
        None if row["stop drift"] is None else 100 * row["stop drift"],
        f"{result.count} × {result.loop.start}-{result.loop.stop - 1}", warp,
        build_ms, "met" if not missing else "missed: " + ", ".join(missing),
    )


def run(quick: bool) -> Section:
    section = Section("Walk any curve to its end (Length: Curve)")
    folder = clip_io.DEFAULT_DIR
    names = QUICK_WALKS if quick else WALKS
    paths = [folder / name for name in names if (folder / name).is_file()]
    clips = [clip_io.load(path) for path in paths] + clip_io.generated_walks(quick)
    columns = ["clip", "curve", "length m", "end gap leg (≤ 0.25)", "speed ratio (±12%)",
               "lateral p95 +% leg (≤ 5)", "worst 1-frame ratio (≤ 1.35)",
               "skating +points (≤ 2)", "facing err ° (≤ 10)",
               "final-stop drift +% leg (≤ 1)", "loops", "time warp", "build ms", "targets"]
    tables = {
        "loops": Table(
            "The loop of each walk and run (`core.loop.find_loop`)",
            ["clip", "loop frames", "gait cycles", "seam error % leg", "seam pose error % leg",
             "search ms", "Lock Feet alone: skating +points", "refused"]),
        "curve": Table(
            "Length: Curve along an S-curve (5x) and the fitted path scaled 0.6x / 1.7x "
            f"({PROGRESS}, Lock Feet): `core.timing.fit_timing`, the add-on's and the "
            "batch's route", columns),
        "length": Table(
            "The same with `core.length.fit_length` (the core's Length alone)", columns),
        "before": Table(
            "Before: Length: Clip (today) on the same curves, unlocked",
            ["clip", "curve", "end gap leg", "worst 1-frame ratio",
             "final-stop drift +% leg"]),
    }
    misses: list[list[str]] = []
    for clip in clips:
        clip_rows(clip, tables, misses)
    section.text = [targets_summary(misses, "clip × curve", 14)] if misses else []
    if not paths:
        section.text.append(f"The shared walks are not in {folder}: the generated ones alone.")
    tables["loops"].notes = [
        "Lock Feet alone: the skating share of the source locked on its own fitted path "
        "minus the source's (what `core.foot_lock` adds with no edit at all)."]
    tables["curve"].notes = [
        "End gap, lateral, skating and final-stop drift are the result minus the source on "
        "its own fitted path (the final stop over the frames that play the source's); "
        "definitions in `bench/cycle.py`. Build: `core.timing.fit_timing` (Length: "
        "Curve, no marks) with the add-on's distances and build cache (one per clip: "
        "the first curve builds, the others reuse its builds; loop search cached per "
        "clip); time warp: output frames per built frame."]
    tables["length"].notes = [
        "Build: `core.length.fit_length` with the pipeline's measure; the targets "
        "summary counts the table above (the route users get)."]
    section.tables += [tables["loops"], tables["curve"], tables["length"], tables["before"]]
    return section
