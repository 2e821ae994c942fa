"""core.contacts: contact detection (sample walk ground truth, real clips) and foot slide."""

from __future__ import annotations

import numpy as np
import pytest

from core import bvh
from core.bvh import bvh_object_matrix, from_bvh
from core.contacts import (
    REFERENCE_LEG_LENGTH,
    SKATE_DISTANCE,
    SKATE_FPS,
    ContactOptions,
    clean_intervals,
    detect_contacts,
    foot_slide,
    hysteresis,
    intervals_of,
    mask_of,
)
from core.foot_lock import detect_leg_contacts
from core.sample_clip import make_walk
from core.skeleton import find_feet, forward_kinematics, rest_pose


def test_hysteresis_matches_a_loop():
    rng = np.random.default_rng(4)
    enter = rng.random(500) < 0.1
    exit_ = (rng.random(500) < 0.1) & ~enter
    state, expected = False, []
    for on, off in zip(enter, exit_):
        state = True if on else (False if off else state)
        expected.append(state)
    np.testing.assert_array_equal(hysteresis(enter, exit_), expected)


def test_intervals_round_trip_and_cleaning():
    mask = np.zeros(40, dtype=bool)
    mask[[0, 1, 2, 5, 6, 7, 8, 20, 30, 31, 32, 33, 39]] = True
    runs = intervals_of(mask)
    assert runs.tolist() == [[0, 2], [5, 8], [20, 20], [30, 33], [39, 39]]
    np.testing.assert_array_equal(mask_of(runs, 40), mask)
    assert clean_intervals(runs, 2, 3).tolist() == [[0, 8], [30, 33]]
    assert clean_intervals(runs, 0, 1).tolist() == runs.tolist()
    assert len(intervals_of(np.zeros(5, dtype=bool))) == 0


def sample_feet(fps=30.0, scale=0.01, seed=0):
    sample = make_walk(seed=seed, fps=fps)
    skeleton, basis = from_bvh(sample.clip)
    top = bvh_object_matrix(scale)
    legs = find_feet(skeleton, 0, rest_pose(skeleton, top))
    world = forward_kinematics(skeleton, basis, top)
    return sample, skeleton, legs, world


@pytest.mark.parametrize("fps", [30.0, 120.0])
def test_sample_walk_contacts_match_the_ground_truth(fps):
    sample, skeleton, legs, world = sample_feet(fps)
    results = detect_leg_contacts(legs, world, fps)
    for leg, result in zip(legs, results):
        truth = [run for run in sample.contacts[skeleton.names[leg.ankle]] if run[1] > run[0]]
        truth_mask = mask_of(truth, len(world))
        union = (truth_mask | result.mask).sum()
        assert (truth_mask & result.mask).sum() / union > 0.93
        # every real plant found once, boundaries within 0.05 s
        assert len(result.intervals) == len(truth)
        for (start, end), (true_start, true_end) in zip(result.intervals, truth):
            assert abs(start - true_start) <= 0.05 * fps + 1
            assert abs(end - true_end) <= 0.05 * fps + 1
        assert 0.6 <= result.duty_factor <= 0.75  # the generator's gait: 0.6 plus the pause


def test_thresholds_scale_with_leg_length_and_time():
    """cm or m, 30 or 120 fps: the same contacts (in seconds)."""
    _, _, legs_cm, world_cm = sample_feet(30.0, scale=1.0)
    _, _, legs_m, world_m = sample_feet(30.0, scale=0.01)
    _, _, legs_fast, world_fast = sample_feet(120.0, scale=1 / 2.54)  # inches
    cm = detect_leg_contacts(legs_cm, world_cm, 30.0)
    m = detect_leg_contacts(legs_m, world_m, 30.0)
    fast = detect_leg_contacts(legs_fast, world_fast, 120.0)
    for a, b, c in zip(cm, m, fast):
        np.testing.assert_array_equal(a.mask, b.mask)
        seconds_a = np.array(a.intervals) / 30.0
        seconds_c = np.array(c.intervals) / 120.0
        assert seconds_a.shape == seconds_c.shape
        assert np.abs(seconds_a - seconds_c).max() <= 2.5 / 30.0  # two and a half frames at 30 fps


def test_a_foot_that_never_lands_has_no_contacts():
    count = 200
    t = np.arange(count) / 30.0
    foot = np.stack((np.sin(t), np.zeros(count), 0.3 + 0.1 * np.sin(3 * t)), 1)
    result = detect_contacts(foot, None, 0.9, 30.0, floor=0.0)
    assert result.intervals == [] and not result.mask.any()


def test_toe_contact_counts_while_the_heel_rolls():
    """Ankle rises and moves (heel off) while the toe stays: still in contact."""
    count = 60
    leg = 0.9
    toe = np.tile([0.0, 0.15, 0.02], (count, 1))
    angle = np.clip((np.arange(count) - 20) / 20.0, 0.0, 1.0) * 0.6  # heel lift
    ankle = toe + np.stack((np.zeros(count), -0.15 * np.cos(angle), 0.06 + 0.15 * np.sin(angle)), 1)
    options = ContactOptions()
    with_toe = detect_contacts(ankle, toe, leg, 30.0, options)
    ankle_only = detect_contacts(ankle, None, leg, 30.0, options, floor=0.06)
    assert with_toe.mask.all()
    assert ankle_only.mask.sum() < count


def test_foot_slide_measures():
    fps, leg = 30.0, 0.85
    count = 31
    speed = 0.3  # m/s, planted foot sliding
    x = speed * np.arange(count) / fps
    foot = np.stack((x, np.zeros(count), np.zeros(count)), 1)
    mask = np.ones(count, dtype=bool)
    mask[15] = False
    slide = foot_slide(foot, mask, leg, fps)
    assert slide["steps"] == count - 1 - 2
    assert slide["mean"] == pytest.approx(speed / fps)
    assert slide["max_pct"] == pytest.approx(100 * speed / fps / leg)
    assert slide["max_drift"] == pytest.approx(14 * speed / fps)
    assert slide["skating_ratio"] == 0.0  # 0.3 m/s < 2.5 cm per 1/20 s
    fast = foot_slide(foot * 2, mask, leg, fps)  # 0.6 m/s
    assert fast["skating_ratio"] == 1.0
    assert fast["skate_threshold"] == pytest.approx(SKATE_DISTANCE * leg / REFERENCE_LEG_LENGTH)
    # scaled leg: the same motion in centimetres gives the same percentages and ratio
    scaled = foot_slide(foot * 200, mask, leg * 100, fps)
    assert scaled["skating_ratio"] == 1.0
    assert scaled["mean_pct"] == pytest.approx(fast["mean_pct"])
    # the threshold is 2.5 cm per 1/20 s for the reference leg
    assert SKATE_DISTANCE * SKATE_FPS == pytest.approx(0.5)
    # a foot rolling over its planted toe does not slide
    toe = np.zeros((count, 3))
    assert foot_slide(foot, mask, leg, fps, toe_positions=toe)["max"] == 0.0


# Real clips: (file, kind). Walks alternate feet with a walking duty factor.
REAL = {
    "bandai2_walk_normal_001_straight.bvh": "walk",
    "bandai2_walk_turn_left_normal_007.bvh": "walk",
    "bandai1_walk_back_happy_001.bvh": "walk",
    "cmu_02_01_walk_straight.bvh": "walk",
    "cmu_131_02_start_walk_stop.bvh": "slow",
    "bandai2_run_normal_040.bvh": "run",
    "bandai2_wave_both_hands_normal_001_inplace.bvh": "stand",
}


def real_contacts(path):
    clip = bvh.parse_bvh(path)
    skeleton, basis = from_bvh(clip)
    basis = basis[bvh.leading_tpose_frames(clip) :]
    top = bvh_object_matrix(1.0)
    legs = find_feet(skeleton, bvh.motion_joint(clip), rest_pose(skeleton, top))
    world = forward_kinematics(skeleton, basis, top)
    return clip, legs, world, detect_leg_contacts(legs, world, clip.fps)


@pytest.mark.parametrize("name", sorted(REAL))
def test_real_clip_contacts_are_plausible(shared_clip, name):
    clip, legs, world, results = real_contacts(shared_clip(name))
    kind = REAL[name]
    duty = [r.duty_factor for r in results]
    if kind == "stand":
        assert min(duty) > 0.95
        return
    low, high = {"walk": (0.35, 0.8), "slow": (0.45, 0.9), "run": (0.1, 0.45)}[kind]
    assert all(low <= d <= high for d in duty), duty
    if kind == "run":
        # Alternating feet: the landings go left, right, left, ...
        landings = sorted(
            [(start, side) for side, r in enumerate(results) for start, _ in r.intervals]
        )
        sides = [side for _, side in landings]
        assert all(a != b for a, b in zip(sides[:-1], sides[1:])), landings
    else:
        # Alternating feet: while one foot swings (a gap of 0.2 s or more between its
        # contacts) the other one stands (mostly: the stylised slow walk slides).
        support = 0.7 if kind == "walk" else 0.5
        for own, other in ((results[0], results[1]), (results[1], results[0])):
            for (_, end), (start, _) in zip(own.intervals[:-1], own.intervals[1:]):
                if start - end - 1 >= 0.2 * clip.fps:
                    assert other.mask[end + 1 : start].mean() >= support, (end, start)
    # Walks are never airborne for long; runs are, a lot.
    airborne = ~results[0].mask & ~results[1].mask
    if kind == "run":
        assert airborne.mean() > 0.3
    else:
        assert airborne.mean() < 0.3
    # Source slide on its own contacts is small (planted point, % leg length per frame).
    for leg, result in zip(legs, results):
        toe = world[:, leg.toe, :3, 3] if leg.toe is not None else None
        slide = foot_slide(world[:, leg.ankle, :3, 3], result.mask, leg.leg_length, clip.fps, toe)
        assert slide["mean_pct"] < 0.5
        assert slide["skating_ratio"] < 0.05


def test_a_foot_held_up_all_clip_has_no_contacts():
    """Its own floor would be its lowest raised height: the other foot's floor is used."""
    _, _, legs, world = sample_feet()
    world = world.copy()
    raised = legs[0]
    for joint in (raised.ankle, raised.toe):
        world[:, joint, 2, 3] += 0.3 * raised.leg_length
    results = detect_leg_contacts(legs, world, 30.0)
    assert results[0].intervals == []
    assert len(results[1].intervals) >= 5
