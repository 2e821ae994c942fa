"""core.loop: the loop of a walk spans whole known strides; dances, jumps and stands are
refused with the best window found; the seam distance ignores where the clip stands."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core import bvh
from core.loop import (
    MAX_SEAM_ERROR,
    LoopError,
    evaluate_window,
    find_loop,
    loop_candidates,
    touchdowns,
)
from core.motion import Motion
from core.sample_clip import make_walk

WALKS = (
    "cmu_02_01_walk_straight",
    "bandai2_walk_normal_001_straight",
    "bandai2_walk_turn_left_normal_007",
    "bandai2_run_normal_040",
    "bandai1_walk_back_happy_001",
    "cmu_131_02_start_walk_stop",
)
NOT_LOOPS = (
    "bandai2_wave_both_hands_normal_001_inplace",  # a stand
    "cmu_05_20_modern_dance_mb",  # a dance
    "cmu_94_01_indian_dance_long",  # a dance
    "cmu_01_01_forward_jumps_turnaround",  # jumps
)


def walk_motion(**options) -> tuple[object, Motion]:
    sample = make_walk(**options)
    return sample, Motion.from_bvh(sample.clip, 0.01)


def shared_motion(shared_clip, name: str) -> Motion:
    clip = bvh.parse_bvh(shared_clip(name))
    scale = 0.056444 if name.startswith("cmu") else 0.01
    return Motion.from_bvh(clip, scale)


@pytest.fixture(scope="module")
def walk():
    return walk_motion()


@pytest.mark.parametrize("fps", [30.0, 120.0])
def test_the_loop_of_the_generated_walk_is_one_known_stride(fps) -> None:
    sample, motion = walk_motion(fps=fps)
    loop = find_loop(motion)
    cycle = 2 * max(int(round(0.5 * fps)), 4)  # the generator's gait cycle, frames
    assert loop.cycles == 1
    assert loop.stop - loop.start == cycle
    assert loop.error_pct < 0.5
    pause = sample.pause
    assert loop.stop <= pause[0] or loop.start >= pause[1]  # in the walk, not the stop
    # each leg lands exactly once in it, at the same phase as its landings in the walk
    for landings in touchdowns(motion):
        inside = landings[(landings >= loop.start) & (landings < loop.stop)]
        assert len(inside) == 1
    # the loop's step is one stride forward (BVH +Z is Blender -Y), no turn, no climb
    stride = sample.walk_speed * cycle / fps / 100.0
    step = loop.transform
    assert step[:2, 3] @ np.array([0.0, -1.0]) == pytest.approx(stride, rel=0.02)
    assert abs(loop.turn) < np.radians(0.5)
    assert step[2, 3] == 0.0 and np.allclose(step[:3, 2], [0.0, 0.0, 1.0])


def test_the_step_takes_the_pose_at_the_start_onto_the_pose_at_the_stop(walk) -> None:
    _, motion = walk
    loop = find_loop(motion)
    body = motion.body_positions
    moved = body[loop.start] @ loop.transform[:3, :3].T + loop.transform[:3, 3]
    leg = motion.leg_length
    assert np.abs(moved - body[loop.stop]).max() < 0.01 * leg
    assert np.abs(body[loop.start] - body[loop.stop]).max() > 0.5 * leg  # it did move


def test_a_window_that_is_not_whole_strides_is_refused(walk) -> None:
    _, motion = walk
    loop = find_loop(motion)
    half = evaluate_window(motion, loop.start, loop.start + (loop.stop - loop.start) // 2)
    assert half.cycles == 0
    with pytest.raises(LoopError, match="whole strides") as caught:
        find_loop(motion, window=(half.start, half.stop))
    assert caught.value.best.start == half.start


def test_a_window_out_of_the_clip_says_where_a_loop_may_lie(walk) -> None:
    _, motion = walk
    with pytest.raises(ValueError, match="do not fit in the clip"):
        evaluate_window(motion, 0, 40)
    with pytest.raises(ValueError, match="do not fit in the clip"):
        evaluate_window(motion, 20, len(motion))


def test_a_stand_is_refused_with_the_best_window_found(walk) -> None:
    sample, motion = walk
    first, last = sample.pause
    stand = Motion.from_basis(motion.skeleton, motion.basis[first:last], motion.object_matrix,
                              motion.motion_joint, motion.fps)
    with pytest.raises(LoopError, match="no loop worth the name") as caught:
        find_loop(stand)
    message = str(caught.value)
    assert "best window found" in message and "seam error" in message
    assert caught.value.best is not None and caught.value.best.cycles == 0


@pytest.mark.shared
@pytest.mark.parametrize("name", WALKS)
def test_shared_walks_and_runs_loop(shared_clip, name) -> None:
    motion = shared_motion(shared_clip, name)
    loop = find_loop(motion)
    assert 1 <= loop.cycles <= 2
    assert loop.error_pct <= MAX_SEAM_ERROR
    assert not loop.problem()
    counts = [np.sum((t >= loop.start) & (t < loop.stop)) for t in touchdowns(motion)]
    assert counts == [loop.cycles] * len(counts)


@pytest.mark.shared
@pytest.mark.parametrize("name", NOT_LOOPS)
def test_dances_jumps_and_stands_are_refused(shared_clip, name) -> None:
    motion = shared_motion(shared_clip, name)
    with pytest.raises(LoopError) as caught:
        find_loop(motion)
    message = str(caught.value)
    assert message.startswith("no loop worth the name")
    assert "best window found" in message and "% of a leg" in message
    best = caught.value.best
    assert best is not None and f"frames {best.start}-{best.stop - 1}" in message
    assert best.problem()  # the reason given is a real one


def _moved(motion: Motion, turn: float, shift: tuple[float, float]) -> Motion:
    """``motion`` moved by a ground-plane rigid motion (its object matrix turned about
    +Z and shifted)."""
    cosine, sine = np.cos(turn), np.sin(turn)
    ground = np.eye(4)
    ground[:2, :2] = [[cosine, -sine], [sine, cosine]]
    ground[:2, 3] = shift
    return Motion(motion.skeleton, motion.basis, ground @ motion.object_matrix,
                  motion.motion_joint, motion.fps, motion.legs, motion.contacts)


@settings(max_examples=8, deadline=None)
@given(turn=st.floats(-np.pi, np.pi), x=st.floats(-50.0, 50.0), y=st.floats(-50.0, 50.0))
def test_where_the_clip_stands_does_not_change_its_loop(walk, turn, x, y) -> None:
    """Kovar's distance aligns the clouds: a clip moved on the ground has the same loop,
    seam error and travel, and its step is the same step seen from the new place."""
    _, motion = walk
    moved = _moved(motion, turn, (x, y))
    original, other = find_loop(motion), find_loop(moved)
    assert (other.start, other.stop) == (original.start, original.stop)
    assert other.error == pytest.approx(original.error, rel=1e-6, abs=1e-9)
    assert other.travel == pytest.approx(original.travel, rel=1e-9)
    assert other.turn == pytest.approx(original.turn, abs=1e-9)
    ground = moved.object_matrix @ np.linalg.inv(motion.object_matrix)
    assert np.allclose(other.transform, ground @ original.transform @ np.linalg.inv(ground),
                       atol=1e-9)


def test_candidates_are_ranked_and_span_whole_strides(walk) -> None:
    _, motion = walk
    candidates = loop_candidates(motion)
    assert candidates
    scores = [w.score for w in candidates]
    assert scores == sorted(scores)
    for window in candidates:
        counts = {int(np.sum((t >= window.start) & (t < window.stop)))
                  for t in touchdowns(motion)}
        assert counts == {window.cycles}
        assert window.standing == 0



def test_a_walk_bent_round_a_circle_loops_with_its_turn(walk) -> None:
    """The straight walk (along -y) bent round a circle of radius R: each frame moved back
    by the distance d walked and turned by d / R about the circle's centre. A stride later
    every pose is the same pose turned by stride / R about the centre, so the loop turns by
    that, and its seam stays as good as the straight walk's (a shift alone would not match
    the turned poses)."""
    from core.foot_lock import with_root_motion
    from core.rotations import quat_from_axis_angle, quat_multiply, quat_rotate

    _, motion = walk
    straight = find_loop(motion)
    radius = 6.0  # metres: wider than MIN_TURN_RADIUS legs
    track = motion.root_track()
    walked = track.positions[0, 1] - track.positions[:, 1]
    turn = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), walked / radius)
    centre = track.positions[0] + np.array([radius, 0.0, 0.0])
    back = track.positions + np.stack((0 * walked, walked, 0 * walked), axis=1)
    positions = centre + quat_rotate(turn, back - centre)
    basis = with_root_motion(motion.skeleton, motion.basis, motion.motion_joint, positions,
                             quat_multiply(turn, track.rotations), motion.object_matrix)
    bent = Motion(motion.skeleton, basis, motion.object_matrix, motion.motion_joint,
                  motion.fps, motion.legs, motion.contacts)
    loop = find_loop(bent)
    assert loop.frames == straight.frames and loop.cycles == 1
    assert loop.turn == pytest.approx(straight.travel / radius, rel=0.03)
    assert loop.error_pct < straight.error_pct + 0.1
