"""core.timing: marks (distance, frame) met by a time warp within 0.75-1.33x the clip's
rate, the rate easing across marks, loops traded for a rate, refusals that say the
speed needed, and a speed curve that eases the character into a stop."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from bench import clips as clip_io
from bench import cycle as bench_cycle
from bench import timing as bench_timing
from core import bvh
from core.arc_length import ArcLengthTable
from core.contacts import mask_of
from core.curves import NurbsCurve
from core.fit import fit_path
from core.length import path_distances
from core.loop import loop_candidates
from core.motion import Motion
from core.progress import walking_pace
from core.sample_clip import make_walk
from core.solve import bind, solve
from core.timing import (
    CLIP,
    EASE_SECONDS,
    MAX_RATE,
    MEET_TOLERANCE,
    MIN_RATE,
    Mark,
    TimingError,
    _Build,
    carries_a_stand,
    closest_distances,
    fit_timing,
)
from core.timing_path import timing_fit


@pytest.fixture(scope="module")
def walk():
    """The generated walk (6 s of walking around a 1.2 s stop), its loop candidates and
    its length along its (smoothed ground) path."""
    motion = Motion.from_bvh(make_walk(walk_seconds=6.0).clip, 0.01)
    return motion, loop_candidates(motion), ground_length(motion)


def ground_length(motion: Motion) -> np.ndarray:
    return float(path_distances(motion.root_track(), motion.fps)[-1])


def ground(motion: Motion) -> np.ndarray:
    return path_distances(motion.root_track(), motion.fps)


def source_time(motion: Motion, distance: float) -> float:
    """When the source first reaches ``distance`` along its path (frames)."""
    s = np.maximum.accumulate(ground(motion))
    return float(np.interp(distance, s, np.arange(len(s)))) if distance < s[-1] else len(s) - 1


def fit(track):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fit_path(track, control_points=16, method="BSPLINE").curve


def closest_distance(curve, point: np.ndarray, near: float) -> float:
    """Arc length of the curve's point closest (horizontally) to ``point``, searched
    within a metre of ``near``."""
    table = ArcLengthTable.for_curve(curve)
    s = np.linspace(max(near - 1.0, 0.0), min(near + 1.0, table.length), 4001)
    points = curve.evaluate(table.u_of_s(s), 0)[0]
    return float(s[np.argmin(np.linalg.norm(points[:, :2] - point[:2], axis=1))])


@pytest.mark.parametrize("length", ["CURVE", "CLIP"])
def test_marks_are_met_on_their_frames(walk, length) -> None:
    motion, candidates, total = walk
    n = len(motion)
    marks = [Mark(0.3 * total, 80), Mark(0.7 * total, 220), Mark.end(300)]
    timed = fit_timing(motion, total, marks, first_frame=1, length=length,
                       candidates=candidates)
    assert timed.end_frame == 300 and len(timed.motion) == 300  # frames 1..300
    reached = ground(timed.motion)
    for mark, got in zip(timed.marks, reached[[79, 219, 299]]):
        assert got == pytest.approx(mark.distance, abs=2 * MEET_TOLERANCE * total)
    np.testing.assert_allclose(timed.mark_distances, reached[[79, 219, 299]])
    assert timed.marks[-1].distance == pytest.approx(total, rel=1e-3)
    # the whole clip plays: its last frame on the end frame
    assert timed.source_frames[-1] == pytest.approx(n - 1)
    steps = np.diff(timed.times)
    assert steps.min() >= MIN_RATE - 1e-9 and steps.max() <= MAX_RATE + 1e-9
    if length == CLIP:
        assert timed.count == 1 and timed.travel_scale == 1.0 and timed.loop is None


def test_the_rate_eases_across_a_mark(walk) -> None:
    """From 1.25x to 0.85x at a mark: the playback rate changes by at most smoothstep's
    steepest slope over the ease (a step would change it by 0.2 in one frame)."""
    motion, candidates, total = walk
    fps = motion.fps
    at = source_time(motion, 0.4 * total)
    frame = int(round(at / 1.25))
    end = frame + int(round((len(motion) - 1 - at) / 0.85))
    timed = fit_timing(motion, total, [Mark(0.4 * total, frame), Mark.end(end)], length=CLIP)
    low, high = sorted(timed.levels)
    assert high - low > 0.3
    rate = np.diff(timed.times)
    assert np.abs(np.diff(rate)).max() <= 0.75 * (high - low) / (EASE_SECONDS * fps) + 1e-9
    # and the ease is there: half a second before the mark it is still the first level
    before = int(frame - EASE_SECONDS * fps) - 2
    assert rate[before] == pytest.approx(timed.levels[0], abs=1e-9)
    assert rate[frame] == pytest.approx(0.5 * (low + high), abs=0.02)


def test_the_pipeline_puts_the_root_on_the_mark(walk) -> None:
    """Timed with the pipeline's distances (the fitted path, PROJECTED), fitted again,
    bound and solved onto a bent curve: on each mark's frame the root's closest point on
    the curve is at the mark's distance; on the end frame, at the curve's end."""
    motion, candidates, total = walk
    own = fit(motion.root_track())
    length = ArcLengthTable.for_curve(own).length
    start, end = own.evaluate(np.array([0.0, 1.0]), 0)[0]
    chord = end - start
    side = np.array([-chord[1], chord[0], 0.0]) * 0.25
    points = np.array([start, start + 0.33 * chord + side, start + 0.66 * chord - side, end])
    shape = NurbsCurve(points, order=4)
    curve = NurbsCurve(start + (points - start) * length / ArcLengthTable.for_curve(
        shape).length, order=4)  # an S as long as the clip's own path
    target = ArcLengthTable.for_curve(curve).length
    marks = [Mark(0.5 * target, 200), Mark.end(340)]
    timed = fit_timing(motion, target, marks, candidates=candidates,
                       distances=closest_distances(fit))
    track = timed.motion.root_track()
    path = fit(track)
    # on the mark's frame the root's closest point on its own path is at the distance
    closest = bind(track, path, "PROJECTED").distance
    assert closest[200] == pytest.approx(0.5 * target, abs=2 * MEET_TOLERANCE * target)
    solved = solve(bind(track, path, "PROJECTED", fps=motion.fps), curve)
    leg = motion.leg_length
    # and on the curve (off by the path frame's turn over the root's sideways sway)
    on_mark = closest_distance(curve, solved.positions[200], 0.5 * target)
    assert abs(on_mark - 0.5 * target) <= 0.05 * leg
    assert len(timed.motion) == 341
    curve_end = curve.evaluate(np.ones(1), 0)[0][0]
    offset = np.linalg.norm(motion.root_track().positions[-1, :2] - end[:2])
    assert np.linalg.norm(solved.positions[-1, :2] - curve_end[:2]) <= offset + 0.05 * leg


def test_loops_are_traded_for_a_playback_rate_in_range(walk) -> None:
    """80% of the walk in 230 frames: played as it is, the clip would need 1.38x its rate
    (refused with Length: Clip); with Length: Curve a plan of other strides meets it in
    range (its stop, near half the walk, stays before the mark)."""
    motion, candidates, total = walk
    marks = [Mark(0.8 * total, 230)]
    with pytest.raises(TimingError, match=r"1\.3[4-9]x its rate"):
        fit_timing(motion, total, marks, length=CLIP)
    timed = fit_timing(motion, total, marks, candidates=candidates)
    assert timed.count != 1 or timed.travel_scale != pytest.approx(1.0)
    assert MIN_RATE <= timed.levels.min() and timed.levels.max() <= MAX_RATE
    assert ground(timed.motion)[230] == pytest.approx(0.8 * total, abs=2e-4 * total)


def test_a_stretch_does_not_carry_the_stop_across_a_mark(walk) -> None:
    """Half the walk in 5 s, the clip's stop just before half: played as it is, 1.44x its
    rate. Dropping the loop and stretching the strides 10% would meet it in range only by
    carrying the stop past the mark (walking on where the clip stands, standing where it
    walks): Length: Curve refuses it as Length: Clip does, with the frames that work."""
    motion, candidates, total = walk
    marks = [Mark(0.5 * total, 150)]
    with pytest.raises(TimingError, match=r"1\.4\dx its rate") as clip:
        fit_timing(motion, total, marks, length=CLIP)
    with pytest.raises(TimingError, match=r"1\.4\dx its rate") as curve:
        fit_timing(motion, total, marks, candidates=candidates)
    assert frames_suggested(str(curve.value)) == frames_suggested(str(clip.value))
    soonest, _ = frames_suggested(str(curve.value))
    timed = fit_timing(motion, total, [Mark(0.5 * total, soonest)], candidates=candidates)
    assert timed.count == 1 and timed.travel_scale == pytest.approx(1.0, abs=0.01)


def test_a_stand_is_carried_across_a_mark_only_when_the_stretch_moves_it_past() -> None:
    """A walk to 5 m, a stand there (its path point creeping to 5.1 m, a fold of the
    fitted path), a walk to 10 m: stretched 10% the stand is at 5.5-5.61 m, so a mark at
    5.3 m goes from after it to before it; one inside the stand, or beyond either, does
    not; shortened 10%, a mark at 4.8 m goes from before to after; a stand dropped with
    its window is not carried."""
    distances = np.concatenate((np.linspace(0.0, 5.0, 50), np.linspace(5.0, 5.1, 20),
                                np.linspace(5.1, 10.0, 50)))
    frames = np.arange(len(distances), dtype=float)
    stands = [(50, 70)]

    def build(scale: float, played: np.ndarray = frames) -> _Build:
        return _Build(None, played, distances[played.astype(int)], scale, 0.0, None, 1)

    assert carries_a_stand(build(1.1), stands, np.array([5.3]))
    assert not carries_a_stand(build(1.1), stands, np.array([5.05]))
    assert not carries_a_stand(build(1.1), stands, np.array([2.0, 7.0]))
    assert not carries_a_stand(build(1.0), stands, np.array([5.3]))
    assert carries_a_stand(build(0.9), stands, np.array([4.8]))
    assert not carries_a_stand(build(0.9), stands, np.array([4.4]))
    dropped = np.concatenate((frames[:45], frames[75:]))
    assert not carries_a_stand(build(1.1, dropped), stands, np.array([5.3]))


def _timing_on_its_fit(motion, fit):
    """``marks_of(length) -> fit_timing`` of ``motion`` along its own curve ``fit(track)``
    (with that fit's closest-point distances and the clip's loop candidates; warnings
    silenced)."""
    length = ArcLengthTable.for_curve(fit(motion.root_track())).length
    distances = closest_distances(fit)
    candidates = loop_candidates(motion)

    def timed(marks_of):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return fit_timing(motion, length, marks_of(length), candidates=candidates,
                              distances=distances)

    return timed


def test_the_benchmarks_6_s_walk_keeps_its_stop_before_half_the_curve() -> None:
    """The timing benchmark's row (``bench.timing``): the 6 s generated walk on its own
    fitted curve (the pipeline's distances), half the curve on 42% of its frames and the
    end on 85%. The clip reaches half its curve just after its stop, at 1.35x its rate on
    that frame (1.34x before the fit stopped folding back at the stop: its curve is that
    fold's extra path shorter, ``core.fit``'s standing rows): refused (the only plan in
    range drops the loop and stretches the strides 9%, carrying the stop past the mark:
    its segments then walked 0.79x and 1.31x the speed the clip's stop there demands, and
    the timed path's fold at the moved stop jerked a foot 1.44x). Three frames later (the
    first it suggests) the clip itself plays, its stop in place."""
    motion = bench_cycle.load_motion(clip_io.generated_walks()[1])
    leg, fps = motion.leg_length, motion.fps
    count = len(motion)
    mark = round(bench_timing.MARK_SHARE * (count - 1))
    end = round(bench_timing.END_SHARE * (count - 1))
    timing_on = _timing_on_its_fit(motion, lambda track: bench_cycle.fit_curve(track, leg, fps))

    def timed(frame: int):
        return timing_on(lambda length: [Mark(0.5 * length, frame), Mark.end(end)])

    with pytest.raises(TimingError, match=r"1\.35x its rate") as refused:
        timed(mark)
    assert frames_suggested(str(refused.value))[0] == mark + 3
    kept = timed(mark + 3)
    assert kept.count == 1 and kept.travel_scale == pytest.approx(1.0, abs=0.01)


def test_the_add_ons_timing_fit_keeps_the_6_s_walks_stop_in_place() -> None:
    """The add-on's route on the 6 s generated walk (``timing_path.timing_fit`` with the
    clip's walking pace: held still at the stop, no fold), a mark at 0.3 of its curve on
    30% of the frames, the end on 85%. From the mark the clip needs 1.34x its rate to the
    end: refused, with the speed and the frames the end could be on, the first of which
    (the ease included) the clip itself meets. The folded fit met it instead by dropping
    the loop and stretching the strides 9.5%, carrying the stop along the curve (a foot
    then moved 1.39x its largest source move over the rate)."""
    motion = bench_cycle.load_motion(clip_io.generated_walks()[1])
    leg, fps = motion.leg_length, motion.fps
    fit = timing_fit(leg, fps, pace=walking_pace(motion.root_track().positions, fps))
    count = len(motion)
    mark, end = round(0.3 * (count - 1)), round(bench_timing.END_SHARE * (count - 1))
    timing_on = _timing_on_its_fit(motion, fit)

    def timed(end_frame: int):
        return timing_on(lambda length: [Mark(0.3 * length, mark), Mark.end(end_frame)])

    with pytest.raises(TimingError, match=r"1\.35x its rate") as refused:
        timed(end)
    # the first frame it suggests counts what the ease into the end's level takes: the
    # frame before it is refused by a hair, told from the range's edge (1.334x, not 1.33x)
    assert frames_suggested(str(refused.value))[0] == end + 3
    with pytest.raises(TimingError) as edge:
        timed(end + 2)
    assert re.search(r"1\.33\dx its rate", str(edge.value))
    assert frames_suggested(str(edge.value))[0] == end + 3
    kept = timed(end + 3)
    assert kept.count == 1 and kept.travel_scale == pytest.approx(1.0, abs=0.01)


def frames_suggested(message: str) -> tuple[int, int]:
    found = re.search(r"on frames (\d+)-(\d+)", message)
    assert found, message
    return int(found.group(1)), int(found.group(2))


def test_a_mark_out_of_range_is_refused_with_the_speed_it_needs(walk) -> None:
    motion, _, total = walk
    n = len(motion)
    end = (n - 1) // 2  # the whole walk in half its time: 2x
    with pytest.raises(TimingError) as refused:
        fit_timing(motion, total, [Mark.end(end)], length=CLIP)
    error = refused.value
    assert error.mark == Mark.end(end) and error.rate == pytest.approx((n - 1) / end)
    assert "the curve's end on frame" in str(error) and "beyond 0.75-1.33x" in str(error)
    assert f"{(n - 1) / end:.2f}x its rate" in str(error)
    soonest, latest = frames_suggested(str(error))
    assert soonest == int(np.ceil((n - 1) / MAX_RATE))
    for frame in (soonest, latest):  # the frames it suggests are met
        fit_timing(motion, total, [Mark.end(frame)], length=CLIP)
    with pytest.raises(TimingError, match=f"{(n - 1) / 700:.2f}x its rate"):  # too slow
        fit_timing(motion, total, [Mark.end(700)], length=CLIP)


@pytest.mark.parametrize("marks, message", [
    ([Mark(1.0, 100), Mark(0.5, 200)], "not further along the curve"),
    ([Mark(1.0, 100), Mark(2.0, 100)], "two marks on frame 100"),
    ([Mark(99.0, 100)], "beyond the curve's end"),
    ([Mark(-0.5, 100)], "0 or more"),
    ([Mark(1.0, 0)], "before the clip's first frame"),
    ([Mark(1.0, 1)], "on the clip's first frame"),
    ([Mark(1.0, 10.5)], "whole number"),
    ([Mark(float("nan"), 10)], "must be a number"),
    ([(True, 10)], "must be a number"),
])
def test_bad_marks_are_refused(walk, marks, message) -> None:
    motion, candidates, total = walk
    with pytest.raises(TimingError, match=message):
        fit_timing(motion, total, marks, first_frame=1, candidates=candidates)


def test_marks_are_taken_in_frame_order_and_one_at_the_start_is_dropped(walk) -> None:
    motion, candidates, total = walk
    given = [Mark.end(360), (0.0, 1), (0.5 * total, 200)]
    timed = fit_timing(motion, total, given, first_frame=1, length=CLIP)
    assert [m.frame for m in timed.marks] == [200, 360]


def test_a_mark_beyond_the_clips_walk_needs_length_curve(walk) -> None:
    motion, candidates, total = walk
    with pytest.raises(TimingError, match="Length: Curve"):
        fit_timing(motion, 2.0 * total, [Mark(1.5 * total, 300)], length=CLIP)
    longer = fit_timing(motion, 2.0 * total, [Mark(1.5 * total, 560)], candidates=candidates)
    assert longer.count > 1
    assert ground(longer.motion)[560] == pytest.approx(1.5 * total, abs=4e-4 * total)


@pytest.mark.parametrize("speed, curve, message", [
    (0.0, None, "above 0"), (float("inf"), None, "above 0"), (True, None, "above 0"),
    (1.0, [1.0, -0.5], "0 or more"), (1.0, [0.0, 0.0], "0 everywhere"),
    (1.0, [[1.0]], "one sample per output frame"),
])
def test_bad_speeds_are_refused(walk, speed, curve, message) -> None:
    motion, _, total = walk
    with pytest.raises(TimingError, match=message):
        fit_timing(motion, total, speed=speed, speed_curve=curve, length=CLIP)


def test_a_global_speed_plays_the_clip_faster(walk) -> None:
    motion, _, total = walk
    timed = fit_timing(motion, total, speed=1.25, length=CLIP)
    assert len(timed.motion) == round((len(motion) - 1) / 1.25) + 1
    assert timed.source_frames[-1] == len(motion) - 1

    def median_speed(m: Motion) -> float:
        root = m.world[:, m.motion_joint, :2, 3]
        step = np.linalg.norm(np.diff(root, axis=0), axis=1)
        return float(np.median(step[step > 0.2 * step.max()]))

    assert median_speed(timed.motion) == pytest.approx(1.25 * median_speed(motion), rel=0.02)


def test_the_range_holds_for_the_playback_whatever_the_speed(walk) -> None:
    """Marks set each segment's mean playback rate, the speed included: a global speed
    of 1.5 does not make a 1.5x mark acceptable, nor a speed of 2 a 1.1x one refused;
    after the last mark the global speed plays on."""
    motion, _, total = walk
    n = len(motion)
    with pytest.raises(TimingError, match=r"1\.50x its rate"):
        fit_timing(motion, total, [Mark.end(round((n - 1) / 1.5))], speed=1.5, length=CLIP)
    timed = fit_timing(motion, total, [Mark.end(round((n - 1) / 1.1))], speed=2.0,
                       length=CLIP)
    np.testing.assert_allclose(np.diff(timed.times), (n - 1) / round((n - 1) / 1.1))
    frame = round(source_time(motion, 0.3 * total))
    timed = fit_timing(motion, total, [Mark(0.3 * total, frame)], speed=1.2, length=CLIP)
    after = np.diff(timed.times)[frame + int(EASE_SECONDS * motion.fps) + 2:]
    np.testing.assert_allclose(after, 1.2, rtol=0.01)
    assert len(timed.motion) - 1 - frame == pytest.approx((n - 1 - frame) / 1.2, abs=2)


def test_a_speed_curve_eases_the_character_into_a_stop(walk) -> None:
    """A keyed Speed: 1 for 100 frames, eased to 0 over 40, then 0: the root slows down
    without a jolt and stands still on the last frames; the output is the keyed frames."""
    motion, _, total = walk
    x = np.linspace(0.0, 1.0, 41)[1:]
    speed = np.concatenate((np.ones(100), 1.0 - x * x * (3.0 - 2.0 * x), np.zeros(30)))
    timed = fit_timing(motion, total, speed_curve=speed, length=CLIP)
    assert not timed.reached and len(timed.motion) == len(speed)
    body = timed.motion.body_positions
    moves = np.linalg.norm(np.diff(body, axis=0), axis=2).max(axis=1)
    assert np.all(moves[-30:] == 0.0)  # the stop: one pose, held
    root = timed.motion.world[:, motion.motion_joint, :2, 3]
    step = np.linalg.norm(np.diff(root, axis=0), axis=1)
    source = motion.world[:, motion.motion_joint, :2, 3]
    source_step = np.linalg.norm(np.diff(source, axis=0), axis=1)
    # the root's step is the source's times the speed (the easing), to the resampling
    played = np.clip(np.rint(timed.times[:-1]).astype(int), 0, len(source_step) - 1)
    np.testing.assert_allclose(step[:140], (speed[:140] + speed[1:141]) / 2
                               * source_step[played[:140]], atol=0.15 * source_step.max())
    assert np.diff(timed.times)[99:140].max() <= 1.0 and np.all(np.diff(timed.times[99:]) <= 1.0)
    assert np.all(np.diff(np.diff(timed.times)[99:140]) <= 1e-12)  # slowing, never faster


def test_marks_are_met_at_a_keyed_speed(walk) -> None:
    """The speed curve shapes the rate between marks; the marks are still met."""
    motion, _, total = walk
    speed = np.concatenate((np.linspace(0.8, 1.2, 150), np.full(200, 1.2)))
    timed = fit_timing(motion, total, [Mark(0.5 * total, 200), Mark.end(340)], length=CLIP,
                       speed_curve=speed)
    reached = ground(timed.motion)
    assert reached[200] == pytest.approx(0.5 * total, abs=2e-4 * total)
    assert len(timed.motion) == 341
    rate = np.diff(timed.times)
    ratio = rate[:170] / (0.5 * (speed[:170] + speed[1:171]))  # the level, over the speed
    assert ratio.max() - ratio.min() < 1e-9
    assert rate[140] / rate[0] == pytest.approx(speed[140] / speed[0], rel=0.02)


def test_contacts_are_carried_along(walk) -> None:
    motion, _, total = walk
    timed = fit_timing(motion, total, [Mark(0.5 * total, 170), Mark.end(330)], length=CLIP)
    nearest = np.clip(np.rint(timed.source_frames).astype(int), 0, len(motion) - 1)
    for mine, theirs in zip(timed.motion.contacts, motion.contacts):
        np.testing.assert_array_equal(mask_of(mine, len(timed.motion)),
                                      mask_of(theirs, len(motion))[nearest])


@settings(max_examples=12, deadline=None)
@given(fractions=st.lists(st.floats(0.08, 0.92), min_size=1, max_size=3, unique=True),
       rates=st.lists(st.floats(0.85, 1.18), min_size=4, max_size=4), end=st.booleans())
# the passes swung about the second mark (aim + error overshoots): missed by 5.2e-4 of the
# length before the secant correction
@example(fractions=[0.75, 0.48046875], rates=[1.0, 1.15625, 1.0, 1.0], end=False)
@example(fractions=[0.25, 0.375, 0.48002579500684106], rates=[1.0, 1.0, 1.15625, 1.0], end=False)
def test_any_marks_within_the_range_are_met(walk, fractions, rates, end) -> None:
    """Marks placed where the clip arrives at a playback rate in 0.85-1.18x: all met, the
    rate within 0.75-1.33x."""
    motion, _, total = walk
    distances = sorted(fractions)
    times = [source_time(motion, d * total) for d in distances]
    # marks closer than 1 s: a frame's rounding is a rate off the range
    assume(np.all(np.diff(np.concatenate(([0.0], times))) >= 30.0))
    if end:
        distances.append(None)
        times.append(len(motion) - 1.0)
    spans = np.diff(np.concatenate(([0.0], times)))
    frames = np.cumsum(np.round(spans / np.array(rates[:len(spans)])).astype(int))
    marks = [Mark.end(int(f)) if d is None else Mark(d * total, int(f))
             for d, f in zip(distances, frames)]
    timed = fit_timing(motion, total, marks, length=CLIP)
    reached = ground(timed.motion)
    for mark in timed.marks:
        assert reached[mark.frame] == pytest.approx(mark.distance, abs=3e-4 * total)
    steps = np.diff(timed.times)
    assert steps.min() >= MIN_RATE - 1e-9 and steps.max() <= MAX_RATE + 1e-9


SHARED_WALKS = ("cmu_02_01_walk_straight", "bandai2_walk_normal_001_straight",
                "cmu_131_02_start_walk_stop")


@pytest.mark.shared
@pytest.mark.parametrize("name", SHARED_WALKS)
def test_shared_walks_arrive_on_their_marks(shared_clip, name) -> None:
    """Issue 15's set-up: the fitted curve, a mark at half of it at 42% of the frames and
    its end at 85%: the root's closest point on the curve is within 0.15 leg of the mark,
    and the last frame is the end frame, at the curve's end."""
    clip = bvh.parse_bvh(shared_clip(name))
    motion = Motion.from_bvh(clip, 0.056444 if name.startswith("cmu") else 0.01)
    track = motion.root_track()
    curve = fit(track)
    length = ArcLengthTable.for_curve(curve).length
    n = len(motion)
    mark, end = round(0.42 * (n - 1)), round(0.85 * (n - 1))
    timed = fit_timing(motion, length, [Mark(0.5 * length, mark), Mark.end(end)],
                       distances=closest_distances(fit))
    assert timed.end_frame == end
    built = timed.motion.root_track()
    solved = solve(bind(built, fit(built), "PROJECTED", fps=motion.fps), curve)
    leg = motion.leg_length
    assert abs(closest_distance(curve, solved.positions[mark], 0.5 * length)
               - 0.5 * length) <= 0.15 * leg
    curve_end = curve.evaluate(np.ones(1), 0)[0][0]
    offset = np.linalg.norm(track.positions[-1, :2] - curve_end[:2])
    assert np.linalg.norm(solved.positions[-1, :2] - curve_end[:2]) <= offset + 0.25 * leg
    assert MIN_RATE <= timed.levels.min() and timed.levels.max() <= MAX_RATE


@pytest.mark.shared
@pytest.mark.parametrize("length", ["CURVE", "CLIP"])
def test_shared_run_timed_faster_skates_no_more_than_the_target(shared_clip, length) -> None:
    """bench/timing.py's row bandai2_run_normal_040 (issue 15): the run plays 1.26x to
    its mark, 1.1x after; played uniformly faster its feet touching down and lifting off
    skated +2.06 points over the source (target <= 2). Paced (``core.pacing``: the
    speed-up taken in the flights), it meets the target, and the speed each segment
    demands within 8%."""
    clip = clip_io.load(shared_clip("bandai2_run_normal_040"))
    motion = bench_cycle.load_motion(clip)
    leg, fps = motion.leg_length, motion.fps
    track = motion.root_track()
    curve = bench_cycle.fit_curve(track, leg, fps)
    total = ArcLengthTable.for_curve(curve).length
    n = len(motion)
    mark, end = round(0.42 * (n - 1)), round(0.85 * (n - 1))
    timed = fit_timing(motion, total, [Mark(0.5 * total, mark), Mark.end(end)], length=length,
                       candidates=loop_candidates(motion),
                       distances=closest_distances(
                           lambda t: bench_cycle.fit_curve(t, leg, fps)))
    assert timed.levels[0] > 1.2  # played faster
    world = bench_cycle.follow(timed.motion, curve, leg)[0]
    skate = (bench_cycle.skating_share(world, timed.motion)
             - bench_cycle.skating_share(motion.world, motion))
    assert skate <= bench_timing.TARGETS["skate"]
    root = world[:, motion.motion_joint, :3, 3]
    demanded = bench_timing.demanded_speeds(track.positions, bind(track, curve, "PROJECTED")
                                            .distance, fps, [0.5 * total, total], [mark, end])
    speeds = [bench_timing.median_moving_speed(root, fps, slice(0, mark + 1)),
              bench_timing.median_moving_speed(root, fps, slice(mark, end + 1))]
    for got, want in zip(speeds, demanded):
        assert abs(got / want - 1.0) <= bench_timing.TARGETS["speed"]
@pytest.mark.parametrize("factor", [0.6, 5.0])
def test_a_start_walk_stop_timed_to_a_curve_keeps_its_pace(shared_clip, factor) -> None:
    """Length: Curve through Timing (the add-on's route), no marks, on cmu_131_02: the
    builds cost their pace as ``core.length``'s plans do, so 5x repeats a loop at the
    clip's pace, not its fastest strides (1.125x the source's median moving speed
    before), and 0.6x keeps strides at it (0.769x before)."""
    from bench.metrics import horizontal_speed, standing_mask

    def moving_speed(m: Motion) -> float:
        positions = m.root_track().positions
        moving = ~standing_mask(positions, m.fps)
        return float(np.median(horizontal_speed(positions, m.fps)[moving]))

    clip = bvh.parse_bvh(shared_clip("cmu_131_02_start_walk_stop"))
    motion = Motion.from_bvh(clip, 0.056444)
    length = factor * ArcLengthTable.for_curve(fit(motion.root_track())).length
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        timed = fit_timing(motion, length, [], distances=closest_distances(fit))
    assert moving_speed(timed.motion) == pytest.approx(moving_speed(motion), rel=0.08)
