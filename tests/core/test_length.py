"""core.length (Length: Curve): loops added or dropped and a uniform warp of at most 10%
put the motion's last frame at the curve's end; stops stay stops."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bench import clips as clip_io
from bench import cycle as bench_cycle
from bench.metrics import horizontal_speed, standing_mask
from core import bvh
from core.arc_length import ArcLengthTable
from core.curves import NurbsCurve
from core.cycle import build_cycle
from core.fit import fit_path
from core.length import (
    MAX_WARP,
    PACE_TOLERANCE,
    Speeds,
    built_pace,
    fit_length,
    fitted_measure,
    path_distances,
    plan_length,
)
from core.loop import find_loop
from core.motion import Motion
from core.retime import retime, uniform_times
from core.sample_clip import make_walk
from core.solve import bind, solve
from core.stride import free_frames


@pytest.fixture(scope="module")
def long_walk():
    sample = make_walk(walk_seconds=6.0)
    return sample, Motion.from_bvh(sample.clip, 0.01)


def distance(motion: Motion) -> float:
    return float(path_distances(motion.root_track(), motion.fps)[-1])


def best_count(motion: Motion, loop, target: float, around: int) -> int:
    """The count whose built motion, measured, needs the least warp (brute force)."""
    counts = [n for n in range(around - 2, around + 3) if n >= 0]
    return min(counts, key=lambda n: abs(np.log(target / distance(build_cycle(motion, loop,
                                                                               n).motion))))


@pytest.mark.parametrize("factor", [0.6, 1.0, 1.7, 5.0])
def test_the_count_and_warp_walk_the_target_to_its_end(long_walk, factor) -> None:
    _, motion = long_walk
    total = distance(motion)
    target = factor * total
    result = fit_length(motion, target)
    assert distance(result.motion) == pytest.approx(target, rel=1e-9)
    assert abs(result.warp - 1.0) <= MAX_WARP
    assert len(result.motion) == round((len(motion.basis) - 1 + (result.count - 1)
                                        * result.loop.frames) * result.warp) + 1
    if factor == 1.0:
        assert result.count == 1 and result.warp == 1.0
        np.testing.assert_allclose(result.motion.basis, motion.basis, atol=1e-12)
    elif factor < 1.0:
        assert result.count == 0 and result.loop.cycles >= 1  # whole strides dropped
        assert len(result.motion) < len(motion)
    else:
        loop = find_loop(motion)  # the clip's loop, repeated
        assert (result.loop.start, result.loop.stop) == (loop.start, loop.stop)
        assert result.count == best_count(motion, result.loop, target, result.count)
        assert result.count > 1


def test_the_pipeline_puts_the_last_frame_at_the_curve_end(long_walk) -> None:
    """With the pipeline's own measure (the fitted path, PROJECTED progress), the built
    motion bent onto a curve 1.7x as long ends on the curve's end."""
    _, motion = long_walk

    def fit(track):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return fit_path(track, control_points=16, method="BSPLINE").curve

    track = motion.root_track()
    own = fit(track)
    start, end = own.evaluate(np.array([0.0, 1.0]), 0)[0]
    target_end = start + 1.7 * (end - start)
    curve = NurbsCurve(np.linspace(start, target_end, 6), order=4)  # a straight line
    length = float(np.linalg.norm(target_end - start))
    result = fit_length(motion, length, measure=fitted_measure(fit, motion.fps))
    built = result.motion.root_track()
    binding = bind(built, fit(built), "PROJECTED", fps=motion.fps)
    assert binding.distance[-1] == pytest.approx(length, rel=1e-6)
    solved = solve(binding, curve)
    leg = motion.leg_length
    offset = np.linalg.norm(track.positions[-1, :2] - end[:2])
    gap = np.linalg.norm(solved.positions[-1, :2] - target_end[:2])
    assert gap <= offset + 0.25 * leg
    clip_length = solve(bind(track, own, "PROJECTED", fps=motion.fps), curve).positions[-1]
    assert np.linalg.norm(clip_length[:2] - target_end[:2]) > 5.0 * leg  # Length: Clip


def _ground_drift(motion: Motion, frames: np.ndarray) -> float:
    root = motion.world[frames, motion.motion_joint, :2, 3]
    return float(np.linalg.norm(root - root[0], axis=1).max())


def test_a_clip_that_ends_standing_ends_standing(long_walk) -> None:
    sample, motion = long_walk
    first, last = sample.pause
    stopping = Motion.from_basis(motion.skeleton, motion.basis[:last], motion.object_matrix,
                                 motion.motion_joint, motion.fps)
    result = fit_length(stopping, 1.7 * distance(stopping))
    assert result.count > 1
    played = result.source_frames
    stop = np.flatnonzero(played >= first)
    assert stop[-1] == len(result.motion) - 1  # the stop is the end, all of it
    assert len(stop) == pytest.approx((last - first) * result.warp, abs=2)
    leg = motion.leg_length
    assert _ground_drift(result.motion, stop) <= (
        _ground_drift(stopping, np.arange(first, last)) + 0.005 * leg)


def test_a_clip_that_starts_standing_starts_standing(long_walk) -> None:
    sample, motion = long_walk
    first, last = sample.pause
    starting = Motion.from_basis(motion.skeleton, motion.basis[first:], motion.object_matrix,
                                 motion.motion_joint, motion.fps)
    result = fit_length(starting, 2.5 * distance(starting))
    stand = np.flatnonzero(result.source_frames < last - first)
    assert stand[0] == 0 and len(stand) == pytest.approx((last - first) * result.warp, abs=2)
    assert _ground_drift(result.motion, stand) <= (
        _ground_drift(starting, np.arange(last - first)) + 0.005 * motion.leg_length)


def test_curves_too_short_or_empty_are_refused(long_walk) -> None:
    _, motion = long_walk
    total = distance(motion)
    with pytest.raises(ValueError, match="too short for this clip"):
        fit_length(motion, 0.005 * total)
    with pytest.raises(ValueError, match="must be positive"):
        fit_length(motion, 0.0)
    loop = find_loop(motion)
    with pytest.raises(ValueError, match="too short for this clip"):
        plan_length(motion, 0.6 * total, loop=loop)  # a given loop: no other window


@settings(max_examples=8, deadline=None)
@given(factor=st.floats(1.15, 4.0))
def test_any_longer_curve_is_walked_to_its_end(long_walk, factor) -> None:
    _, motion = long_walk
    target = factor * distance(motion)
    result = fit_length(motion, target)
    assert distance(result.motion) == pytest.approx(target, rel=1e-9)
    assert abs(result.warp - 1.0) <= MAX_WARP
    assert result.count == best_count(motion, result.loop, target, result.count)


@pytest.mark.shared
@pytest.mark.parametrize("name", ["bandai2_run_normal_040", "cmu_02_01_walk_straight"])
@pytest.mark.parametrize("factor", [0.6, 1.7, 5.0])
def test_shared_walks_reach_any_length(shared_clip, name, factor) -> None:
    clip = bvh.parse_bvh(shared_clip(name))
    motion = Motion.from_bvh(clip, 0.056444 if name.startswith("cmu") else 0.01)
    target = factor * distance(motion)
    result = fit_length(motion, target)
    assert distance(result.motion) == pytest.approx(target, rel=1e-9)
    assert abs(result.warp - 1.0) <= MAX_WARP
    # the built motion's root speed stays the source's (the warp slows the legs by what
    # the travel stretches)
    fps = motion.fps

    def speed(m: Motion) -> float:
        root = m.world[:, m.motion_joint, :2, 3]
        return float(np.median(np.linalg.norm(np.gradient(root, axis=0), axis=1))) * fps

    assert speed(result.motion) == pytest.approx(speed(motion), rel=0.12)


def test_a_loop_beats_stretching_every_stride(long_walk) -> None:
    """8% longer: playing the clip once would stretch every stride by 8%; one more loop
    (a seam of 0.1% of a leg) needs a far smaller warp, and costs less."""
    _, motion = long_walk
    total = distance(motion)
    plan = plan_length(motion, 1.08 * total)
    assert plan.count == 2 and abs(plan.warp - 1.0) < 0.02
    same = plan_length(motion, 1.02 * total)  # a 2% stretch is cheaper than any seam
    assert same.count == 1


def test_longer_strides_leave_the_feet_touching_down_as_played(long_walk) -> None:
    """A stretch of the travel (warp > 1) is taken where no foot is free near the ground
    (``core.stride``): on the steps from or to a frame where a foot touches down or lifts
    off, the root (and every foot with it) moves as the warped clip does, unstretched; the
    last frame still measures the target."""
    _, motion = long_walk
    target = 1.04 * distance(motion)
    result = fit_length(motion, target)
    assert result.travel_scale > 1.02
    assert distance(result.motion) == pytest.approx(target, rel=1e-9)
    built = build_cycle(motion, result.loop, result.count).motion
    played = retime(built, uniform_times(len(built), result.warp))
    free = free_frames(played)
    still = free[:-1] | free[1:]
    assert still.sum() > 10
    for joint in [motion.motion_joint] + [leg.ankle for leg in motion.legs]:
        got = np.diff(result.motion.world[:, joint, :2, 3], axis=0)
        want = np.diff(played.world[:, joint, :2, 3], axis=0)
        np.testing.assert_allclose(got[still], want[still], atol=1e-9)
        assert np.abs(got[~still] - want[~still]).max() > 1e-3  # the stretch went there


@pytest.mark.shared
def test_shared_run_on_a_shorter_curve_skates_no_more_than_the_target(shared_clip) -> None:
    """bench/cycle.py's row bandai2_run_normal_040, "fitted 0.6x" (issue 14): 0 loops of a
    window, the travel stretched 9%; a uniform stretch slid the feet touching down and
    lifting off (+2.9 points of skating over the source, target <= 2)."""
    clip = clip_io.load(shared_clip("bandai2_run_normal_040"))
    motion = bench_cycle.load_motion(clip)
    leg = motion.leg_length
    reference = bench_cycle.source_reference(motion)
    curve = bench_cycle._targets(motion, reference["curve"])["fitted 0.6x"]
    measure = fitted_measure(lambda track: bench_cycle.fit_curve(track, leg, motion.fps),
                             motion.fps, bench_cycle.PROGRESS)
    result = fit_length(motion, ArcLengthTable.for_curve(curve).length, measure=measure)
    assert result.count == 0 and result.warp > 1.05
    row = bench_cycle.measure_row(motion, reference, result, curve)
    assert bench_cycle.missed(row) == []
    assert row["skate"] <= bench_cycle.TARGETS["skate"]
def test_the_built_pace_counts_moving_frames_alone(long_walk) -> None:
    """``built_pace``: the source once walks at its own pace, a loop repeated at the
    loop's (its median moving speed over the clip's), and dropping a stop does not
    speed the walk up (standing frames count in neither)."""
    sample, motion = long_walk
    speeds = Speeds.of(motion)
    loop = find_loop(motion)
    assert built_pace(speeds, loop.start, loop.stop, 1) == 1.0
    own = speeds.speed[loop.start:loop.stop][speeds.moving[loop.start:loop.stop]]
    assert built_pace(speeds, loop.start, loop.stop, 10 ** 6) == pytest.approx(
        np.median(own) / speeds.median, rel=0.02)
    first, last = sample.pause
    inner = first + 5, last - 5  # inside the pause: standing frames only
    assert not speeds.moving[inner[0]:inner[1]].any()
    assert built_pace(speeds, *inner, 0) == 1.0


def _two_paced_walk(fast: float) -> Motion:
    """The generated walk (8 s around a 1.5 s stop) whose first walk plays ``fast``
    times as fast: a clip with two paces, the second's the more frames."""
    sample = make_walk(seed=0, walk_seconds=8.0, pause_seconds=1.5)
    motion = Motion.from_bvh(sample.clip, 0.01)
    rate = np.where(np.arange(len(motion)) < sample.pause[0], fast, 1.0)
    times = np.concatenate(([0.0], np.cumsum(rate)))
    return retime(motion, times[times <= len(motion) - 1])


def test_a_window_dropped_keeps_the_walk_at_its_pace() -> None:
    """A clip that walks fast (1.3x) then, after a stop, at its usual pace (the median):
    0.6x its length drops a window whose rest walks at the clip's median pace. Ranked
    by the mean moving speed alone (between the two paces), the window kept the fast
    walk: 1.3x the clip's median speed."""
    motion = _two_paced_walk(1.3)
    result = fit_length(motion, 0.6 * distance(motion))
    assert result.count == 0
    assert _moving_speed(result.motion) == pytest.approx(_moving_speed(motion), rel=0.08)


def _moving_speed(motion: Motion) -> float:
    """The bench's speed: median horizontal root speed over moving frames."""
    positions = motion.root_track().positions
    moving = ~standing_mask(positions, motion.fps)
    return float(np.median(horizontal_speed(positions, motion.fps)[moving]))


@pytest.fixture
def start_walk_stop(shared_clip):
    clip = bvh.parse_bvh(shared_clip("cmu_131_02_start_walk_stop"))
    return Motion.from_bvh(clip, 0.056444)


@pytest.mark.shared
@pytest.mark.parametrize("factor", [0.6, 5.0])
def test_a_start_walk_stop_keeps_its_pace(start_walk_stop, factor) -> None:
    """cmu_131_02: the clip's easiest seam (530-638) is in its fastest strides (8% over
    its mean moving speed, 13% over its median): 28 of them walked 5x the clip 13% too
    fast; and 0.6x dropped the fast middle (567-816), the slow start and end left walked
    18% too slow. The plans cost the built walk's pace: 5x repeats a loop at the clip's
    pace, 0.6x drops a window whose rest walks at it."""
    motion = start_walk_stop
    target = factor * distance(motion)
    plan = plan_length(motion, target)
    assert abs(np.log(plan.pace)) <= np.log1p(PACE_TOLERANCE)
    result = fit_length(motion, target)
    assert distance(result.motion) == pytest.approx(target, rel=1e-9)
    assert _moving_speed(result.motion) == pytest.approx(_moving_speed(motion), rel=0.08)
    # it starts standing and ends standing, all of each stop played
    assert result.source_frames[0] == 0.0
    assert result.source_frames[-1] == pytest.approx(len(motion) - 1)
