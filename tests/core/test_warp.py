"""core.warp: the time warp through marks lands on every mark, eases its rate across
them (no step), integrates the speed, and ends on the last mark or at the clip's end."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.retime import uniform_times
from core.warp import time_warp


def second_differences(times: np.ndarray) -> np.ndarray:
    """The one-frame change of the played rate (source frames per output frame)."""
    return np.abs(np.diff(times, n=2))


@pytest.mark.parametrize("speed", [0.8, 1.0, 1.25])
def test_a_constant_speed_is_the_uniform_warp(speed) -> None:
    warp = time_warp([], [], speed, 99.0)
    np.testing.assert_allclose(warp.times, uniform_times(100, 1.0 / speed), atol=1e-9)
    assert warp.reached and warp.tail_level == pytest.approx(1.0, abs=0.5 / len(warp.times))


def test_marks_are_met_and_the_rate_eases_across_them() -> None:
    frames, times = np.array([40, 90]), np.array([50.0, 100.0])  # rates 1.25, then 1.0
    warp = time_warp(frames, times, 1.0, 100.0, ends_on_last=True, width=15.0)
    assert len(warp.times) == 91
    np.testing.assert_allclose(warp.times[frames], times, atol=1e-9)
    # the eases borrow area across the mark: the levels make up for it
    assert warp.levels[0] > 1.25 and warp.levels[1] < 1.0
    steps = np.diff(warp.times)
    assert steps.min() >= warp.levels.min() - 1e-9 and steps.max() <= warp.levels.max() + 1e-9
    # smoothstep's steepest slope over a half-width h: 0.75 / h of the levels' difference
    jump = abs(warp.levels[1] - warp.levels[0])
    assert second_differences(warp.times).max() <= 0.75 * jump / 15.0 + 1e-9
    hard = time_warp(frames, times, 1.0, 100.0, ends_on_last=True, width=0.0)
    assert second_differences(hard.times).max() > 0.1  # a step (over the one trapezoid)


def test_after_the_last_mark_the_base_level_plays_to_the_end() -> None:
    warp = time_warp([40], [50.0], 1.0, 150.0, base=0.95, width=15.0)
    assert warp.times[40] == pytest.approx(50.0, abs=1e-9)
    assert warp.times[-1] == 150.0 and warp.reached
    tail = len(warp.times) - 1 - 40
    assert tail == pytest.approx(100.0 / 0.95, abs=2.0)
    assert warp.tail_level == pytest.approx(0.95, rel=1.0 / tail)
    assert second_differences(warp.times).max() <= 0.75 * abs(warp.levels[0] - 0.95) / 15 + 1e-3


def test_the_speed_is_integrated_and_a_stop_ends_short() -> None:
    ease = np.linspace(1.0, 0.0, 31)
    speed = np.concatenate((np.ones(50), ease, np.zeros(20)))
    warp = time_warp([], [], speed, 500.0)
    assert not warp.reached and len(warp.times) == len(speed)
    # the area under the speed, linear between samples: frame i plays trapz(v[:i + 1])
    areas = [np.trapz(speed[: i + 1]) for i in range(len(speed))]
    np.testing.assert_allclose(warp.times, areas, atol=1e-12)
    assert np.all(np.diff(warp.times)[-20:] == 0.0)  # the stop holds
    # the same speed on a short clip: it ends when the clip does
    short = time_warp([], [], speed, 30.0)
    assert short.reached and short.times[-1] == 30.0 and len(short.times) == 31


def test_a_speed_of_zero_between_marks_is_refused() -> None:
    speed = np.concatenate((np.ones(20), np.zeros(40)))
    with pytest.raises(ValueError, match="speed is 0"):
        time_warp([20, 50], [20.0, 40.0], speed, 100.0)


@settings(max_examples=40, deadline=None)
@given(lengths=st.lists(st.integers(12, 120), min_size=1, max_size=4),
       rates=st.lists(st.floats(0.8, 1.25), min_size=4, max_size=4),
       ends=st.booleans(), width=st.floats(0.0, 20.0))
def test_any_marks_are_met_with_the_rate_between_the_levels(lengths, rates, ends, width) -> None:
    frames = np.cumsum(lengths)
    times = np.cumsum(np.array(lengths) * np.array(rates[:len(lengths)]))
    end = float(times[-1]) if ends else float(times[-1]) + 30.0
    warp = time_warp(frames, times, 1.0, end, ends_on_last=ends, width=width)
    np.testing.assert_allclose(warp.times[frames], times, atol=1e-7)
    assert warp.times[-1] == pytest.approx(end)
    assert np.all(np.diff(warp.times) >= 0.0)
    levels = np.concatenate((warp.levels, [] if ends else [warp.tail_level]))
    steps = np.diff(warp.times)
    assert steps.min() >= levels.min() - 1e-9 and steps.max() <= levels.max() + 1e-9
