"""What a Length: Curve drag reuses from step to step (issue 14, the drag cost): the built
motions and their distances (``core.timing.BuildCache``), the motion joint or a few
frames played alone (``core.retime.played_root``, ``played_bases``), the timing fit's
least-squares system (``core.fit.BSplineSystem``), the projection measured once
(``core.length.projected_distances``, ``core.solve.bind(distance=)``) and a measure that
stretches with the travel (``scale_free``). Each must give what the whole computation
gives."""

from __future__ import annotations

import numpy as np
import pytest

from core.arc_length import ArcLengthTable
from core.fit import BSplineSystem, fit_bspline
from core.length import projected_distances
from core.loop import loop_candidates
from core.motion import Motion
from core.progress import walking_pace
from core.retime import played_bases, played_root, retime, retimed_bases, scale_travel
from core.sample_clip import make_walk_clip
from core.solve import bind, bind_stats
from core.timing import CURVE, BuildCache, Mark, closest_distances, fit_timing
from core.timing_path import stretched_curve, timing_fit
from core.track import RootTrack


@pytest.fixture(scope="module")
def walk():
    """The generated walk, moved off the origin (the object matrix), its candidates, its
    timing fit and the length of the fitted path."""
    plain = Motion.from_bvh(make_walk_clip(), 0.01)
    top = plain.object_matrix.copy()
    top[:3, 3] = (0.7, -1.3, 0.0)
    motion = Motion.from_basis(plain.skeleton, plain.basis, top, plain.motion_joint,
                               plain.fps, plain.legs, plain.contacts)
    fit = timing_fit(motion.leg_length, motion.fps)
    length = ArcLengthTable.for_curve(fit(motion.root_track())).length
    return motion, loop_candidates(motion), fit, length


def warp_times(motion: Motion) -> np.ndarray:
    return np.linspace(0.0, len(motion) - 1.0, int(1.37 * len(motion)))


def test_retimed_bases_of_some_joints_are_the_whole_retimes(walk):
    motion = walk[0]
    times = warp_times(motion)
    whole = retime(motion, times).basis
    joints = [motion.motion_joint, 3, 7]
    np.testing.assert_array_equal(retimed_bases(motion, times, joints), whole[:, joints])
    np.testing.assert_array_equal(retimed_bases(motion, times[[5, 40]]), whole[[5, 40]])


@pytest.mark.parametrize("factor", [1.0, 1.08])
def test_the_root_or_a_few_frames_played_alone_are_the_whole_plays(walk, factor):
    motion = walk[0]
    times = warp_times(motion)
    played = retime(motion, times)
    whole = played if factor == 1.0 else scale_travel(played, factor)
    world, frames = played_root(motion, times, factor)
    np.testing.assert_allclose(world, whole.world[:, motion.motion_joint], atol=1e-12)
    np.testing.assert_allclose(frames, whole.parent_frames(), atol=1e-12)
    keys = np.array([0, 17, len(times) - 1])
    np.testing.assert_allclose(played_bases(motion, times, factor, keys), whole.basis[keys],
                               atol=1e-12)


def test_a_bspline_system_fits_as_fit_bspline(walk):
    motion = walk[0]
    track = motion.root_track()
    system = BSplineSystem.of(track.time_parameter, 20, 4, 1e-6)
    np.testing.assert_array_equal(fit_bspline(track, 20, system=system).points,
                                  fit_bspline(track, 20).points)
    with pytest.raises(ValueError, match="another fit"):
        fit_bspline(track, 21, system=system)


def test_projected_distances_are_the_binds_and_bind_takes_them(walk):
    motion, _, fit, _ = walk
    track = motion.root_track()
    curve = fit(track)
    measured = projected_distances(track, curve)
    np.testing.assert_array_equal(measured, bind(track, curve, "PROJECTED").distance)
    np.testing.assert_array_equal(closest_distances(fit)(track), measured)
    given = bind(track, curve, "PROJECTED", fps=motion.fps, distance=measured)
    own = bind(track, curve, "PROJECTED", fps=motion.fps)
    np.testing.assert_array_equal(given.distance, own.distance)
    np.testing.assert_array_equal(given.residual_translation, own.residual_translation)
    with pytest.raises(ValueError, match="distance must be"):
        bind(track, curve, "PROJECTED", distance=measured[:-1])


def test_the_timing_fit_and_its_distances_stretch_with_the_travel(walk):
    """What ``scale_free`` stands on: a track stretched about its first frame fits the
    stretched curve and measures the stretched distances (to rounding)."""
    motion, _, fit, _ = walk
    track = motion.root_track()
    factor = 1.07
    start = track.positions[0, :2]
    positions = track.positions.copy()
    positions[:, :2] = start + factor * (positions[:, :2] - start)
    stretched = RootTrack(track.frames, positions, track.rotations)
    curve = fit(track)
    own = fit(stretched)
    assert len(own.points) == len(curve.points)  # the same point count at this stretch
    np.testing.assert_allclose(stretched_curve(curve, start, factor).points, own.points,
                               atol=1e-9)
    np.testing.assert_allclose(projected_distances(stretched, own),
                               factor * projected_distances(track, curve), rtol=1e-9,
                               atol=1e-9)


def assert_same_timing(got, expected, exact: bool = True):
    compare = np.testing.assert_array_equal if exact else (
        lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-7, atol=1e-9))
    assert (got.count, got.loop) == (expected.count, expected.loop)
    compare(got.times, expected.times)
    compare(np.array([got.travel_scale]), np.array([expected.travel_scale]))
    compare(got.root[0], expected.root[0])
    compare(got.motion.basis, expected.motion.basis)


def test_a_build_cache_gives_the_timing_without_it(walk):
    motion, candidates, fit, length = walk
    marks = [Mark(0.6 * 2.2 * length, 150)]
    plain = fit_timing(motion, 2.2 * length, marks, length=CURVE, candidates=candidates,
                       distances=closest_distances(fit))
    cache = BuildCache(motion, fit=fit)
    for _ in range(2):  # built, then reused
        assert_same_timing(fit_timing(motion, 2.2 * length, marks, length=CURVE,
                                      candidates=candidates, cache=cache), plain)
    with pytest.raises(ValueError, match="another motion"):
        fit_timing(Motion.from_bvh(make_walk_clip(), 0.01), length, cache=cache)


def test_a_scale_free_cache_measures_each_frame_count_once(walk):
    """Two curve lengths whose timings play the same frames (the stretch alone differs):
    the second fits and measures nothing new, and both are the timing without a cache
    (to rounding)."""
    motion, candidates, fit, length = walk
    fits = []

    def counted(track):
        fits.append(len(track))
        return fit(track)

    cache = BuildCache(motion, fit=counted, scale_free=True)
    first = fit_timing(motion, 2.5 * length, length=CURVE, candidates=candidates,
                       cache=cache)
    made = len(fits)
    second = fit_timing(motion, 2.5 * length * (1.0 + 1e-5), length=CURVE,
                        candidates=candidates, cache=cache)
    assert len(second) == len(first) and second.travel_scale != first.travel_scale
    assert len(fits) == made  # nothing fitted again
    assert second.track_scale == second.travel_scale
    for timed, target in ((first, 2.5 * length), (second, 2.5 * length * (1.0 + 1e-5))):
        plain = fit_timing(motion, target, length=CURVE, candidates=candidates,
                           distances=closest_distances(fit))
        assert_same_timing(timed, plain, exact=False)


@pytest.mark.parametrize("stretch", [0.6, 2.5])
def test_a_scale_free_cache_of_the_held_fit_gives_the_timing_without_it(walk, stretch):
    """The add-on's timing fit holds the curve still at the walk's stop (given the
    clip's walking pace); its stands are found in the track's own pace, so the cache's
    measure of the unstretched play, multiplied, is the stretched play's own."""
    motion, candidates, plain_fit, length = walk
    fit = timing_fit(motion.leg_length, motion.fps,
                     pace=walking_pace(motion.root_track().positions, motion.fps))
    track = motion.root_track()
    assert not np.allclose(fit(track).points, plain_fit(track).points)  # held at the stop
    target = stretch * length
    cached = fit_timing(motion, target, length=CURVE, candidates=candidates,
                        cache=BuildCache(motion, fit=fit, scale_free=True))
    assert cached.travel_scale != 1.0
    plain = fit_timing(motion, target, length=CURVE, candidates=candidates,
                       distances=closest_distances(fit))
    assert (cached.count, cached.loop.start, cached.loop.stop) == (
        plain.count, plain.loop.start, plain.loop.stop)  # a dropped window is made anew
    for got, expected in ((cached.times, plain.times), (cached.root[0], plain.root[0]),
                          (cached.motion.basis, plain.motion.basis)):
        np.testing.assert_allclose(got, expected, rtol=1e-7, atol=1e-9)


def test_the_legs_played_alone_are_the_whole_results(walk):
    """What Lock Feet reads of a timed motion (its legs, the motion joint), played without
    the rest of the skeleton, and its contacts, equal the whole result's."""
    motion, candidates, fit, length = walk
    timed = fit_timing(motion, 2.2 * length, length=CURVE, candidates=candidates,
                       cache=BuildCache(motion, fit=fit, scale_free=True))
    assert timed.travel_scale != 1.0
    legs = [j for leg in motion.legs for j in (leg.hip, leg.knee, leg.ankle, leg.toe)
            if j is not None]
    basis, world = timed.played_joints(legs)
    whole = timed.motion
    needed = sorted({motion.motion_joint, *legs})
    np.testing.assert_allclose(basis[:, needed], whole.basis[:, needed], atol=1e-12)
    np.testing.assert_allclose(world[:, needed], whole.world[:, needed], atol=1e-12)
    assert len(timed.contacts) == len(whole.contacts)
    for got, expected in zip(timed.contacts, whole.contacts, strict=True):
        np.testing.assert_array_equal(got, expected)


def test_bind_stats_stretch_with_the_track_and_bind_takes_them(walk):
    """What a PROJECTED bind measures before binding the frames (the curve's table, the
    root's height, offset and speed), of a track and its fit stretched on the ground:
    the unstretched stats stretched; the binding made with them is the binding."""
    motion, _, fit, _ = walk
    track = motion.root_track()
    factor = 1.07
    start = track.positions[0, :2]
    positions = track.positions.copy()
    positions[:, :2] = start + factor * (positions[:, :2] - start)
    stretched = RootTrack(track.frames, positions, track.rotations)
    curve = fit(track)
    own_curve = stretched_curve(curve, start, factor)
    measured = projected_distances(track, curve)
    stats = bind_stats(track, curve, measured, motion.fps).stretched(factor)
    direct = bind_stats(stretched, own_curve, factor * measured, motion.fps)
    np.testing.assert_allclose(stats.table.s, direct.table.s, rtol=1e-9)
    for name in ("height", "offset", "speed"):
        assert getattr(stats, name) == pytest.approx(getattr(direct, name), rel=1e-9), name
    given = bind(stretched, own_curve, "PROJECTED", fps=motion.fps,
                 distance=factor * measured, stats=stats)
    own = bind(stretched, own_curve, "PROJECTED", fps=motion.fps)
    np.testing.assert_allclose(given.distance, own.distance, atol=1e-9)
    np.testing.assert_allclose(given.residual_translation, own.residual_translation,
                               atol=1e-9)
    assert given.heading_window == pytest.approx(own.heading_window, rel=1e-9)


def test_a_drags_timed_root_keeps_its_track_digest_and_rotations_exactly(walk):
    """Two curve lengths whose timings play the same frames (a drag step): the played
    track is the cache's same object, its digest hashed once (equal to hashing it; a
    track the cache did not play hashed anew), and a root track made from the first
    step's with the stretched positions equal to a new one."""
    from core import timing as timing_module

    motion, candidates, fit, length = walk
    cache = BuildCache(motion, fit=fit, scale_free=True)
    first = fit_timing(motion, 2.5 * length, length=CURVE, candidates=candidates,
                       cache=cache)
    second = fit_timing(motion, 2.5 * length * (1.0 + 1e-5), length=CURVE,
                        candidates=candidates, cache=cache)
    assert second.track is first.track and second.travel_scale != first.travel_scale
    assert id(first.track) in cache._digests  # hashed when played
    assert cache.digest(second.track) == timing_module._digest(second.track)
    foreign = RootTrack(first.track.frames, first.track.positions + 1.0,
                        first.track.rotations)
    assert cache.digest(foreign) == timing_module._digest(foreign)  # not the kept one
    world, world2 = first.root[0], second.root[0]
    assert not np.array_equal(world2, world)  # the stretch moved the root
    # the root track of the second step, from the first's with the positions alone
    frames = 10.0 + np.arange(len(second), dtype=float)
    made = RootTrack(frames, world[:, :3, 3], first.track.rotations)
    stretched = made.with_positions(world2[:, :3, 3])
    fresh = RootTrack(frames, world2[:, :3, 3], second.track.rotations)
    for name in ("frames", "positions", "rotations"):
        np.testing.assert_array_equal(getattr(stretched, name), getattr(fresh, name))


def test_a_root_track_with_new_positions_checks_them_as_a_new_one():
    frames = np.arange(5, dtype=float)
    positions = np.stack((frames, np.zeros(5), np.ones(5)), axis=1)
    track = RootTrack(frames, positions, np.tile([2.0, 0.0, 0.0, 0.0], (5, 1)))
    np.testing.assert_array_equal(track.rotations[:, 0], 1.0)  # normalized when made
    moved = track.with_positions(2.0 * positions)
    np.testing.assert_array_equal(moved.positions, 2.0 * positions)
    assert moved.rotations is track.rotations and moved.frames is track.frames
    with pytest.raises(ValueError, match="positions must be"):
        track.with_positions(positions[:4])
    bad = positions.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="NaN or infinite"):
        track.with_positions(bad)
    with pytest.raises(ValueError, match="never moves"):
        track.with_positions(np.ones((5, 3)))
