"""Timing along the path (issue 15): marks met on the shared walks.

Per clip: ``core.motion.Motion`` of the BVH, its fitted curve (``bench.cycle.fit_curve``:
the direct B-spline) as the target, of arc length ``L``; the end frame at 85% of the
clip's frames (``Mark.end``) and a mark at ``L / 2`` on 42% of them (frames counted from
0, the clip's first). ``core.timing.fit_timing`` with the pipeline's distances
(``closest_distances`` of the same fit), Length: Curve (loops traded for a rate) and,
in full mode, Length: Clip; then the core pipeline as the add-on runs it, with Lock Feet
(``bench.cycle.follow``: fit, bind PROJECTED, solve on the curve, ``core.foot_lock``).

Measures (leg: ``Motion.leg_length``, hip to ankle):

* mark error: on the mark's frame, the root's closest point on the curve (a 1 mm
  polyline within 2 legs of the mark) minus the mark's distance, legs (target <= 0.15);
* end frame: the output's last frame (target: the end frame);
* end gap: the root's last ground position to the curve's end, minus the source's own
  end offset from its fitted curve, legs (target <= 0.25);
* speed vs demanded: per segment (start to mark, mark to end), the root's median
  horizontal speed over its moving frames (``bench.metrics``) over the speed the timing
  demands: the source's median moving speed over the frames in which it walks that
  segment's stretch of the curve (its own PROJECTED progress, ``core.solve.bind``),
  times those frames over the segment's frames (as many source frames a frame); the
  worst segment (target within 8%);
* one-frame ratio: over the body's joints, the largest one-frame move of the result
  divided by the playback rate of that frame (source frames per frame: 1 / the warp),
  over that joint's largest in the source; the worst joint (target <= 1.35);
* skating share with Lock Feet, minus the source's (``bench.cycle.skating_share``,
  percentage points, target <= 2); beside it the same unlocked, the source played by a
  uniform warp to the end frame and locked (the speed-up without marks), and the source
  locked with no timing at all.

Before: Length: Clip with no timing (today): the source on its own curve, its mark
error on the mark's frame and its distance from the curve's end on the end frame.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from bench import clips as clip_io
from bench.cycle import PROGRESS, WALKS, fit_curve, follow, load_motion, skating_share
from bench.metrics import horizontal_speed, standing_mask
from bench.report import Section, Table, targets_summary
from core import skeleton
from core.arc_length import ArcLengthTable
from core.foot_lock import with_root_motion
from core.loop import LoopError, loop_candidates
from core.retime import retime, uniform_times
from core.solve import bind
from core.timing import CLIP, CURVE, Mark, TimingError, closest_distances, fit_timing

QUICK_WALKS = ("cmu_02_01_walk_straight.bvh", "cmu_131_02_start_walk_stop.bvh")
END_SHARE = 0.85  # of the clip's frames: the end frame
MARK_SHARE = 0.42  # of the clip's frames: the mark at half the curve
TARGETS = {"mark": 0.15, "end gap": 0.25, "speed": 0.08, "step": 1.35, "skate": 2.0}
SEARCH_LEGS = 2.0  # the closest point is searched within this of the expected distance
SPACING = 0.001  # m: the polyline the closest point is found on


def closest_on_curve(curve, table: ArcLengthTable, point: np.ndarray, near: float,
                     leg: float) -> float:
    """Arc length of the curve's point horizontally closest to ``point``, searched within
    ``SEARCH_LEGS`` legs of ``near`` (a wandering curve may pass close elsewhere)."""
    low = max(near - SEARCH_LEGS * leg, 0.0)
    high = min(near + SEARCH_LEGS * leg, table.length)
    s = np.linspace(low, high, max(2, int(np.ceil((high - low) / SPACING)) + 1))
    points = curve.evaluate(table.u_of_s(s), 0)[0]
    return float(s[np.argmin(np.linalg.norm(points[:, :2] - point[:2], axis=1))])


def median_moving_speed(root: np.ndarray, fps: float, frames: slice) -> float:
    """Median horizontal speed of ``root`` (N, 3) over the moving frames in ``frames``."""
    speed = horizontal_speed(root, fps)[frames]
    moving = ~standing_mask(root, fps)[frames]
    return float(np.median(speed[moving])) if moving.any() else float("nan")


def demanded_speeds(source_root: np.ndarray, progress: np.ndarray, fps: float,
                    distances: list[float], frames: list[int]) -> list[float]:
    """Per segment, the speed the timing demands (module docstring): the source frames
    in which its ``progress`` (N,) walks from one mark's distance to the next, its
    median moving speed there, times those frames over the segment's output frames."""
    running = np.maximum.accumulate(progress)
    last = len(running) - 1
    at = [0.0] + [float(np.interp(d, running, np.arange(len(running)))) if d < running[-1]
                  else float(last) for d in distances[:-1]] + [float(last)]
    starts = [0] + frames[:-1]
    demanded = []
    for k, (begin, end) in enumerate(zip(at[:-1], at[1:])):
        window = slice(int(np.floor(begin)), int(np.ceil(end)) + 1)
        speed = median_moving_speed(source_root, fps, window)
        demanded.append(speed * (end - begin) / (frames[k] - starts[k]))
    return demanded


def rate_ratio(world: np.ndarray, source: np.ndarray, joints: np.ndarray,
               times: np.ndarray) -> float:
    """Worst joint's largest one-frame move over the frame's playback rate, over its
    largest in the source."""
    def moves(w):
        return np.linalg.norm(np.diff(w[:, joints][:, :, :3, 3], axis=0), axis=2)

    rate = np.maximum(np.diff(times), 1e-9)[:, None]
    largest = moves(source).max(axis=0)
    return float(np.max((moves(world) / rate).max(axis=0) / np.maximum(largest, 1e-12)))


def missed(row: dict) -> list[str]:
    """The targets a row misses (``TARGETS``), by name."""
    checks = {
        "mark": abs(row["mark"]) <= TARGETS["mark"],
        "end frame": row["end frame"] == row["wanted end"],
        "end gap": row["end gap"] <= TARGETS["end gap"],
        "speed": row["speed"] <= TARGETS["speed"],
        "1-frame move": row["step"] <= TARGETS["step"],
        "skating": row["skate"] <= TARGETS["skate"],
    }
    return [name for name, met in checks.items() if not met]


def clip_rows(clip: clip_io.Clip, lengths: tuple[str, ...], tables: dict[str, Table],
              misses: list[list[str]]) -> None:
    motion = load_motion(clip)
    leg, fps = motion.leg_length, motion.fps
    track = motion.root_track()
    curve = fit_curve(track, leg, fps)
    table = ArcLengthTable.for_curve(curve)
    length = table.length
    count = len(motion)
    mark_frame, end_frame = round(MARK_SHARE * (count - 1)), round(END_SHARE * (count - 1))
    marks = [Mark(0.5 * length, mark_frame), Mark.end(end_frame)]
    end_point = curve.evaluate(np.ones(1), 0)[0][0]
    source_root = track.positions
    offset = float(np.linalg.norm(source_root[-1, :2] - end_point[:2])) / leg
    progress = bind(track, curve, PROGRESS).distance
    demanded = demanded_speeds(source_root, progress, fps, [0.5 * length, length],
                               [mark_frame, end_frame])
    source_skate = skating_share(motion.world, motion)
    lock_alone = skating_share(follow(motion, curve, leg)[0], motion) - source_skate
    uniform = retime(motion, uniform_times(count, end_frame / (count - 1)))
    uniform_skate = skating_share(follow(uniform, curve, leg)[0], uniform) - source_skate
    before = closest_on_curve(curve, table, source_root[mark_frame], 0.5 * length, leg)
    tables["before"].add(
        clip.short, count, (before - 0.5 * length) / leg,
        float(np.linalg.norm(source_root[end_frame, :2] - end_point[:2])) / leg)
    try:
        candidates = loop_candidates(motion)
    except LoopError:
        candidates = None
    distances = closest_distances(lambda t: fit_curve(t, leg, fps))
    for mode in lengths:
        started = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                timed = fit_timing(motion, length, marks, length=mode, candidates=candidates,
                                   distances=distances)
        except (TimingError, ValueError) as error:
            tables["timing"].add(clip.short, mode.lower(), length, *([None] * 12),
                                 f"refused: {error}")
            misses.append(["refused"])
            continue
        build_ms = 1e3 * (time.perf_counter() - started)
        world, solved, *_ = follow(timed.motion, curve, leg)
        root = world[:, motion.motion_joint, :3, 3]
        unlocked = skeleton.forward_kinematics(timed.motion.skeleton, with_root_motion(
            timed.motion.skeleton, timed.motion.basis, motion.motion_joint, solved.positions,
            solved.rotations, motion.object_matrix), motion.object_matrix)
        reached = closest_on_curve(curve, table, root[mark_frame], 0.5 * length, leg)
        speeds = [median_moving_speed(root, fps, slice(0, mark_frame + 1)),
                  median_moving_speed(root, fps, slice(mark_frame, end_frame + 1))]
        ratios = [got / want for got, want in zip(speeds, demanded)]
        row = {
            "mark": (reached - 0.5 * length) / leg,
            "end frame": timed.end_frame,
            "wanted end": end_frame,
            "end gap": float(np.linalg.norm(root[-1, :2] - end_point[:2])) / leg - offset,
            "speed": max(abs(r - 1.0) for r in ratios),
            "step": rate_ratio(world, motion.world, motion.body_joints, timed.times),
            "skate": skating_share(world, timed.motion) - source_skate,
        }
        misses.append(missed(row))
        plan = ("clip" if timed.loop is None else
                f"{timed.count} × {timed.loop.start}-{timed.loop.stop - 1}")
        tables["timing"].add(
            clip.short, mode.lower(), length, row["mark"], f"{timed.end_frame} / {end_frame}",
            row["end gap"], " / ".join(f"{r:.3f}" for r in ratios), row["step"],
            row["skate"], skating_share(unlocked, timed.motion) - source_skate, uniform_skate,
            lock_alone,
            " / ".join(f"{r:.2f}" for r in timed.levels),
            f"{plan}, stride ×{timed.travel_scale:.3f}", build_ms,
            "met" if not misses[-1] else "missed: " + ", ".join(misses[-1]),
        )


def run(quick: bool) -> Section:
    section = Section("Timing along the path (marks and speed)")
    folder = clip_io.DEFAULT_DIR
    names = QUICK_WALKS if quick else WALKS
    paths = [folder / name for name in names if (folder / name).is_file()]
    clips = [clip_io.load(path) for path in paths] + clip_io.generated_walks(quick)
    lengths = (CURVE,) if quick else (CURVE, CLIP)
    tables = {
        "timing": Table(
            f"A mark at half the fitted curve on {MARK_SHARE:.0%} of the frames, its end on "
            f"{END_SHARE:.0%} ({PROGRESS}, Lock Feet)",
            ["clip", "length", "curve m", "mark error leg (≤ 0.15)", "end frame / wanted",
             "end gap leg (≤ 0.25)", "speed / demanded, per segment (±8%)",
             "worst 1-frame ratio / rate (≤ 1.35)", "skating +points (≤ 2)",
             "unlocked: skating +points", "uniform warp, locked: skating +points",
             "Lock Feet alone: skating +points",
             "playback rate per segment", "plan", "timing ms", "targets"]),
        "before": Table(
            "Before: Length: Clip with no timing (today), the source on its own curve",
            ["clip", "frames", "mark error leg", "off the curve's end on the end frame, leg"]),
    }
    misses: list[list[str]] = []
    for clip in clips:
        clip_rows(clip, lengths, tables, misses)
    section.text = [targets_summary(misses, "clip × length", 15)]
    if not paths:
        section.text.append(f"The shared walks are not in {folder}: the generated ones alone.")
    tables["timing"].notes = [
        "Speed: the root's median moving speed over the speed the timing demands (the "
        "source's over the frames it walks that stretch in, times those frames over the "
        "segment's). The 1-frame ratio divides each move by its frame's playback rate "
        "(1 / the warp). Skating: locked result minus the source; unlocked: the timed "
        "result bent but not locked; uniform warp: the source played uniformly to the end "
        "frame (no mark), locked: what the speed-up alone costs under this metric (its "
        "speed threshold is absolute: swing and lift-off samples that were just under it "
        "in the source pass it when played faster; the timing paces a run played faster, "
        "`core.pacing`, this uniform warp does not); Lock Feet alone: the source locked on "
        "its own curve, no timing (what `core.foot_lock` adds with no edit). Timing: "
        "`core.timing.fit_timing` with the pipeline's distances (loop search cached per "
        "clip). Definitions in `bench/timing.py`."]
    section.tables += [tables["timing"], tables["before"]]
    return section
