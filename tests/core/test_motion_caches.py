"""What a drag computes once per motion (``Motion.basis_quaternions``,
``pacing.planted_share``, ``length.Speeds.of``): made on the first call, the same object
after, and equal to computing it afresh, so a motion retimed, paced or planned again and
again gives what it gave the first time."""

from __future__ import annotations

import numpy as np
import pytest

from core.length import Speeds
from core.motion import Motion
from core.pacing import _planted_share, planted_share
from core.retime import kept_retimed_bases, retimed_bases
from core.rotations import quat_from_matrix
from core.sample_clip import make_walk


@pytest.fixture(scope="module")
def walk() -> Motion:
    return Motion.from_bvh(make_walk(walk_seconds=3.0).clip, 0.01)


def test_basis_quaternions_are_each_basis_converted_alone(walk) -> None:
    """Asked for a few frames (some twice), then for every frame: each row is its bases
    converted alone, whichever call converted it."""
    rows = np.array([5, 0, 5, len(walk) - 1])
    few = walk.basis_quaternions(rows)
    every = walk.basis_quaternions(np.arange(len(walk)))
    assert few.shape == (len(rows), walk.skeleton.joint_count, 4)
    np.testing.assert_array_equal(few, every[rows])
    for frame in (0, 5, len(walk) // 2, len(walk) - 1):
        for joint in (0, walk.skeleton.joint_count - 1):
            alone = quat_from_matrix(walk.basis[frame, joint, :3, :3][None])[0]
            assert np.array_equal(every[frame, joint], alone)


def test_retimed_bases_of_a_few_frames_and_joints_equal_the_whole_play(walk) -> None:
    times = np.linspace(0.0, len(walk) - 1.0, 2 * len(walk))
    whole = retimed_bases(walk, times)
    frames = np.array([3, 50, len(times) - 1])
    joints = [0, 2, walk.skeleton.joint_count - 1]
    assert np.array_equal(retimed_bases(walk, times[frames], joints),
                          whole[frames][:, joints])


def test_planted_share_is_found_once_read_only(walk) -> None:
    share = planted_share(walk)
    assert planted_share(walk) is share
    assert not share.flags.writeable
    assert np.array_equal(share, _planted_share(walk))


def test_speeds_are_found_once(walk) -> None:
    speeds = Speeds.of(walk)
    assert Speeds.of(walk) is speeds
    fresh = Speeds._of(walk)
    assert np.array_equal(speeds.speed, fresh.speed) and speeds.median == fresh.median


def test_kept_retimed_bases_are_the_play_kept_per_times_and_joints(walk) -> None:
    times = np.linspace(0.0, len(walk) - 1.0, 2 * len(walk))[10:60]
    joints = [0, 1, 2]
    kept = kept_retimed_bases(walk, times, joints)
    assert kept_retimed_bases(walk, times.copy(), list(joints)) is kept
    assert not kept.flags.writeable
    assert np.array_equal(kept, retimed_bases(walk, times, joints))
    later = kept_retimed_bases(walk, times + 0.25, joints)  # other times: played again
    assert later is not kept
    assert np.array_equal(later, retimed_bases(walk, times + 0.25, joints))
    other = kept_retimed_bases(walk, times, [0, 1])  # other joints too
    assert np.array_equal(other, retimed_bases(walk, times, [0, 1]))
