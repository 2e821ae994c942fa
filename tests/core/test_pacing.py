"""core.pacing: a run played faster takes the speed-up in its flights (no foot planted),
its planted frames closer to its own rate; a walk, or a run played at its own rate or
slower, is not paced; the fixed frames (the marks, the ends) keep their times."""

from __future__ import annotations

import numpy as np
import pytest

from core.motion import Motion
from core.pacing import FLIGHT_SECONDS, pace_times, planted_share
from core.sample_clip import make_walk
from core.timing import CLIP, Mark, fit_timing
from core.track import RootTrack


@pytest.fixture(scope="module")
def walk() -> Motion:
    return Motion.from_bvh(make_walk(walk_seconds=6.0).clip, 0.01)


def with_contacts(motion: Motion, contacts) -> Motion:
    return Motion(motion.skeleton, motion.basis, motion.object_matrix, motion.motion_joint,
                  motion.fps, motion.legs, tuple(np.asarray(c) for c in contacts))


def run_contacts(count: int, period: int = 20, stance: int = 5) -> list[np.ndarray]:
    """A run's plants: each foot ``stance`` frames every ``period``, the feet half a
    period apart, a flight of ``period / 2 - stance`` frames between."""
    starts = np.arange(0, count - stance, period)
    left = np.stack((starts, starts + stance - 1), axis=1)
    right = left + period // 2
    return [left, right[right[:, 1] < count]]


@pytest.fixture(scope="module")
def run(walk) -> Motion:
    """The walk's poses with a run's contacts (pacing reads the contacts alone)."""
    return with_contacts(walk, run_contacts(len(walk)))


def planted_output(motion: Motion, times: np.ndarray) -> np.ndarray:
    nearest = np.rint(times).astype(np.int64)
    return motion.contact_masks().any(axis=0)[nearest]


def test_a_run_has_flights_and_a_walk_none(walk, run) -> None:
    assert np.all(planted_share(walk) == 1.0)  # a foot always down (the gaps are short)
    share = planted_share(run)
    assert share.min() == 0.0 and share.max() == 1.0
    assert 20 // 2 - 5 >= FLIGHT_SECONDS * run.fps  # the flights count as flights


@pytest.mark.parametrize("rate", [1.15, 1.3])
def test_a_run_played_faster_plays_its_feet_slower_and_its_flights_faster(run, rate) -> None:
    times = np.arange(0.0, len(run) - 1.0, rate)
    rates = np.full(len(times), rate)
    fixed = np.array([0, len(times) // 3, len(times) - 1])
    paced, paced_rates = pace_times(times, rates, run, fixed)
    np.testing.assert_array_equal(paced[fixed], times[fixed])  # the marks keep their times
    steps = np.diff(paced)
    assert steps.min() > 0.0
    planted = planted_output(run, paced[:-1])
    on_feet, in_flight = steps[planted].mean(), steps[~planted].mean()
    assert on_feet < rate - 0.1 * (rate - 1.0) < rate < in_flight
    assert on_feet < 1.0 + 0.7 * (rate - 1.0)  # most of the speed-up off the planted feet
    # each segment between fixed frames keeps its mean rate
    for a, b in zip(fixed[:-1], fixed[1:]):
        assert (paced[b] - paced[a]) / (b - a) == pytest.approx(rate, rel=1e-12)
    # the rates returned are the paced warp's (to the frame's curvature)
    np.testing.assert_allclose(0.5 * (paced_rates[1:] + paced_rates[:-1])[2:-2],
                               steps[2:-2], rtol=0.06)


@pytest.mark.parametrize("rate", [0.8, 1.0])
def test_a_run_at_its_own_rate_or_slower_is_not_paced(run, rate) -> None:
    times = np.arange(0.0, len(run) - 1.0, rate)
    rates = np.full(len(times), rate)
    paced, paced_rates = pace_times(times, rates, run, np.array([0, len(times) - 1]))
    np.testing.assert_array_equal(paced, times)
    np.testing.assert_array_equal(paced_rates, rates)


def test_a_walk_played_faster_is_not_paced(walk) -> None:
    times = np.arange(0.0, len(walk) - 1.0, 1.3)
    rates = np.full(len(times), 1.3)
    paced, _ = pace_times(times, rates, walk, np.array([0, len(times) - 1]))
    np.testing.assert_array_equal(paced, times)


def ground_distances(track: RootTrack) -> np.ndarray:
    steps = np.linalg.norm(np.diff(track.positions[:, :2], axis=0), axis=1)
    return np.concatenate(([0.0], np.cumsum(steps)))


def test_timing_a_run_faster_meets_its_marks_with_its_feet_slower(run) -> None:
    """``fit_timing`` paces its warp: the marks are met on their frames and the run's
    planted frames play slower than its flights."""
    walked = ground_distances(run.root_track())
    total = float(walked[-1])
    half = float(np.interp(0.5 * total, walked, np.arange(len(run))))  # the source's frame
    marks = [Mark(0.5 * total, round(half / 1.2)), Mark.end(round((len(run) - 1) / 1.2))]
    timed = fit_timing(run, total, marks, length=CLIP, distances=ground_distances)
    reached = ground_distances(timed.motion.root_track())
    for mark in timed.marks:
        assert reached[mark.frame] == pytest.approx(mark.distance, abs=1e-3 * total)
    steps = np.diff(timed.times)
    planted = planted_output(run, timed.times[:-1])
    assert steps[planted].mean() < steps.mean() < steps[~planted].mean()
    assert steps[planted].mean() < 0.95 * steps[~planted].mean()
