"""Length: Curve in the timing (``core.timing.fit_timing``, the add-on's and the batch's
route) takes a longer stride where no foot touches down or lifts off (``core.stride``),
as ``core.length.fit_length`` does: the part ``stride_share`` of the stretch, a whole
number of ``STRIDE_STEP``, in the strides, the rest uniform, so the measure of the strides
stretched is a similarity of the result's and the drag's caches stay exact."""

from __future__ import annotations

import numpy as np
import pytest

from core.arc_length import ArcLengthTable
from core.loop import loop_candidates
from core.motion import Motion
from core.retime import played_root
from core.sample_clip import make_walk_clip
from core.stride import carried_weights, free_frames
from core.timing import (
    CURVE,
    MEET_TOLERANCE,
    STRIDE_STEP,
    BuildCache,
    Mark,
    closest_distances,
    fit_timing,
    stride_share,
)
from core.timing_path import timing_fit

LONGER = 3.0  # x the fitted path: 10 loops of the generated walk, strides ~1.6% longer


@pytest.fixture(scope="module")
def walk():
    motion = Motion.from_bvh(make_walk_clip(), 0.01)
    fit = timing_fit(motion.leg_length, motion.fps)
    length = ArcLengthTable.for_curve(fit(motion.root_track())).length
    return motion, loop_candidates(motion), fit, length


def step_ratios(timed) -> tuple[np.ndarray, np.ndarray]:
    """Each output step's ground length over the same step played unstretched, and the
    steps' weights (0: from or to a free frame)."""
    root = timed.root[0][:, :2, 3]
    plain = played_root(timed.built, timed.times, 1.0)[0][:, :2, 3]
    ratios = (np.linalg.norm(np.diff(root, axis=0), axis=1)
              / np.linalg.norm(np.diff(plain, axis=0), axis=1))
    return ratios, carried_weights(free_frames(timed.built), timed.times)


def test_the_stride_share_is_whole_steps_above_one():
    assert stride_share(0.93) == 1.0 and stride_share(1.0) == 1.0
    assert stride_share(1.0 + 0.4 * STRIDE_STEP) == 1.0
    assert stride_share(1.0 + 1.6 * STRIDE_STEP) == pytest.approx(1.0 + 2 * STRIDE_STEP)
    assert stride_share(1.0843) == pytest.approx(1.08)


@pytest.mark.parametrize("scale_free", [False, True])
def test_longer_strides_are_taken_off_the_feet_touching_down(walk, scale_free):
    """Stretched longer, a step from or to a frame where a foot touches down or lifts off
    keeps its length to the uniform rest of the stretch (within half a ``STRIDE_STEP``);
    the others take the extra travel; the curve is walked to its end."""
    motion, candidates, fit, length = walk
    kwargs = ({"cache": BuildCache(motion, fit=fit, scale_free=True)} if scale_free
              else {"distances": closest_distances(fit)})
    timed = fit_timing(motion, LONGER * length, length=CURVE, candidates=candidates,
                       **kwargs)
    assert timed.travel_scale > 1.0 + STRIDE_STEP
    assert timed.stride_scale == pytest.approx(stride_share(timed.travel_scale))
    rest = timed.travel_scale / timed.stride_scale
    assert abs(rest - 1.0) <= 0.5 * STRIDE_STEP + 1e-12
    ratios, weights = step_ratios(timed)
    moving = np.isfinite(ratios)
    assert np.any(weights == 0.0) and np.any(weights == 1.0)
    np.testing.assert_allclose(ratios[moving & (weights == 0.0)], rest, rtol=1e-6)
    assert np.all(ratios[moving & (weights == 1.0)] > timed.travel_scale)
    walked = closest_distances(fit)(timed.motion.root_track())[-1]
    assert walked == pytest.approx(LONGER * length, rel=2 * MEET_TOLERANCE)


def test_marks_are_met_on_the_longer_strides_with_or_without_a_cache(walk):
    """A mark on a timing stretched longer is met to ``MEET_TOLERANCE`` as measured on the
    result itself; the build cache (scale-free or not) gives the timing without it."""
    motion, candidates, fit, length = walk
    target = LONGER * length
    marks = [Mark(0.4 * target, 150)]
    plain = fit_timing(motion, target, marks, length=CURVE, candidates=candidates,
                       distances=closest_distances(fit))
    assert plain.stride_scale > 1.0
    for cache, exact in ((BuildCache(motion, fit=fit), True),
                         (BuildCache(motion, fit=fit, scale_free=True), False)):
        for _ in range(2):  # built, then reused
            timed = fit_timing(motion, target, marks, length=CURVE, candidates=candidates,
                               cache=cache)
            compare = np.testing.assert_array_equal if exact else (
                lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-7, atol=1e-9))
            compare(timed.times, plain.times)
            compare(timed.root[0], plain.root[0])
            compare(timed.motion.basis, plain.motion.basis)
            assert timed.stride_scale == plain.stride_scale
            measured = closest_distances(fit)(timed.motion.root_track())
            assert abs(measured[150 - timed.first_frame] - marks[0].distance) <= (
                MEET_TOLERANCE * target * 1.01)
            assert measured[-1] == pytest.approx(target, rel=2 * MEET_TOLERANCE)


def test_the_stride_share_follows_the_stretch_the_marks_passes_settle_on(walk):
    """A mark moves the stretch the passes settle on (1.0256 here) a step above the
    build's own (1.0241): the strides' share follows it (1.03, not 1.02), the mark and
    the end still met."""
    motion, candidates, fit, length = walk
    target = 3.023 * length
    marks = [Mark(0.4 * target, 150)]
    timed = fit_timing(motion, target, marks, length=CURVE, candidates=candidates,
                       cache=BuildCache(motion, fit=fit, scale_free=True))
    assert timed.stride_scale == pytest.approx(1.03)
    assert timed.stride_scale == stride_share(timed.travel_scale)
    measured = closest_distances(fit)(timed.motion.root_track())
    assert abs(measured[150] - marks[0].distance) <= 1.01 * MEET_TOLERANCE * target
    assert measured[-1] == pytest.approx(target, rel=2 * MEET_TOLERANCE)


def test_a_scale_free_cache_fits_nothing_new_within_a_stride_step(walk):
    """Two curve lengths whose timings play the same frames and the same stride share: the
    second fits nothing new; its track measures times ``track_scale`` are the result's."""
    motion, candidates, fit, length = walk
    fits = []

    def counted(track):
        fits.append(len(track))
        return fit(track)

    cache = BuildCache(motion, fit=counted, scale_free=True)
    first = fit_timing(motion, LONGER * length, length=CURVE, candidates=candidates,
                       cache=cache)
    made = len(fits)
    second = fit_timing(motion, LONGER * length * (1.0 + 1e-5), length=CURVE,
                        candidates=candidates, cache=cache)
    assert len(second) == len(first) and second.stride_scale == first.stride_scale > 1.0
    assert second.travel_scale != first.travel_scale
    assert len(fits) == made  # nothing fitted again
    assert second.track_scale * second.stride_scale == pytest.approx(second.travel_scale,
                                                                     rel=1e-12)
    result = closest_distances(fit)(second.motion.root_track())
    np.testing.assert_allclose(second.track_scale * closest_distances(fit)(second.track),
                               result, rtol=1e-7, atol=1e-7)


def test_what_the_lock_and_the_keys_read_are_the_whole_result(walk):
    """The legs played alone (``played_joints``), a few keys (``basis_at``) and the root
    (``root``) of a timing with longer strides equal the whole result's."""
    motion, candidates, fit, length = walk
    timed = fit_timing(motion, LONGER * length, length=CURVE, candidates=candidates,
                       cache=BuildCache(motion, fit=fit, scale_free=True))
    assert timed.stride_scale > 1.0
    whole = timed.motion
    joint = motion.motion_joint
    np.testing.assert_allclose(timed.root[0], whole.world[:, joint], atol=1e-9)
    legs = [j for leg in motion.legs for j in (leg.hip, leg.knee, leg.ankle, leg.toe)
            if j is not None]
    basis, world = timed.played_joints(legs)
    needed = sorted({joint, *legs})
    np.testing.assert_allclose(basis[:, needed], whole.basis[:, needed], atol=1e-9)
    np.testing.assert_allclose(world[:, needed], whole.world[:, needed], atol=1e-9)
    keys = np.array([0, 57, len(timed) - 1])
    np.testing.assert_allclose(timed.basis_at(keys), whole.basis[keys], atol=1e-9)


@pytest.mark.shared
def test_shared_run_on_a_shorter_curve_through_the_timing_skates_within_target(
        shared_clip) -> None:
    """bench/cycle.py's row bandai2_run_normal_040, "fitted 0.6x" (issue 14) through the
    add-on's route (``fit_timing``, Length: Curve, no marks, the add-on's scale-free build
    cache): 0 loops of a window, the travel stretched about 9%; the uniform stretch slid
    the feet touching down and lifting off (+2.95 points of skating over the source,
    target <= 2)."""
    from bench import clips as clip_io
    from bench import cycle as bench_cycle

    clip = clip_io.load(shared_clip("bandai2_run_normal_040"))
    motion = bench_cycle.load_motion(clip)
    reference = bench_cycle.source_reference(motion)
    curve = bench_cycle._targets(motion, reference["curve"])["fitted 0.6x"]
    cache = BuildCache(motion, fit=timing_fit(motion.leg_length, motion.fps),
                       scale_free=True)
    timed = fit_timing(motion, ArcLengthTable.for_curve(curve).length, length=CURVE,
                       candidates=loop_candidates(motion), cache=cache)
    assert timed.count == 0 and timed.travel_scale > 1.05 and timed.stride_scale > 1.05
    row = bench_cycle.measure_row(motion, reference, timed, curve)
    assert bench_cycle.missed(row) == []
    assert row["skate"] <= bench_cycle.TARGETS["skate"]
