"""core.stride: Length: Curve's longer strides are taken where no foot is free near the
ground (planted feet are pinned by Lock Feet; a foot touching down or lifting off is
not, and a uniform stretch slides it forward: a skate)."""

from __future__ import annotations

import numpy as np
import pytest

from core.motion import Motion
from core.retime import scale_travel
from core.sample_clip import make_walk
from core.stride import MAX_CONCENTRATION, free_frames, stretch_strides, stride_weights


@pytest.fixture(scope="module")
def walk() -> Motion:
    return Motion.from_bvh(make_walk(walk_seconds=4.0).clip, 0.01)


def ground(motion: Motion, joint: int) -> np.ndarray:
    return motion.world[:, joint, :2, 3]


def path_length(motion: Motion) -> float:
    steps = np.diff(ground(motion, motion.motion_joint), axis=0)
    return float(np.linalg.norm(steps, axis=1).sum())


def test_the_walk_has_free_frames_and_planted_ones(walk) -> None:
    free = free_frames(walk)
    assert 0 < free.sum() < 0.5 * len(walk)
    assert not np.any(free & walk.contact_masks().all(axis=0))  # a foot outside its contact
    weights = stride_weights(walk)
    np.testing.assert_array_equal(weights == 0.0, free[:-1] | free[1:])


def test_a_longer_stride_leaves_the_free_feet_moving_as_in_the_source(walk) -> None:
    factor = 1.09
    stretched = stretch_strides(walk, factor)
    assert path_length(stretched) == pytest.approx(factor * path_length(walk), rel=1e-9)
    free = free_frames(walk)
    steps = ~(free[:-1] | free[1:])
    still = ~steps  # steps from or to a free frame
    root = walk.motion_joint
    np.testing.assert_allclose(np.diff(ground(stretched, root), axis=0)[still],
                               np.diff(ground(walk, root), axis=0)[still], atol=1e-9)
    uniform = scale_travel(walk, factor)
    for leg in walk.legs:
        source = np.diff(ground(walk, leg.ankle), axis=0)[still]
        # the stride stretch: a free foot's ground step is the source's
        np.testing.assert_allclose(np.diff(ground(stretched, leg.ankle), axis=0)[still],
                                   source, atol=1e-9)
        # the uniform stretch slides it by (factor - 1) times the root's step there
        slid = np.diff(ground(uniform, leg.ankle), axis=0)[still] - source
        assert np.abs(slid).max() > 1e-3
    # heights, rotations and every joint below the root are untouched
    np.testing.assert_allclose(stretched.world[:, root, 2, 3], walk.world[:, root, 2, 3])
    np.testing.assert_allclose(stretched.world[:, root, :3, :3], walk.world[:, root, :3, :3])
    below = [j for j in range(walk.skeleton.joint_count) if j != root]
    np.testing.assert_allclose(stretched.basis[:, below], walk.basis[:, below])
    assert all(np.array_equal(a, b) for a, b in zip(stretched.contacts, walk.contacts))


@pytest.mark.parametrize("factor", [0.9, 1.0])
def test_a_shorter_stride_is_the_uniform_stretch(walk, factor) -> None:
    np.testing.assert_allclose(stretch_strides(walk, factor).basis,
                               scale_travel(walk, factor).basis, atol=1e-12)


def test_few_steps_left_to_take_the_stretch_take_at_most_their_share(walk) -> None:
    """Contacts cut to their middle frames leave most steps free: the extra travel on a
    step is capped at ``MAX_CONCENTRATION`` times the uniform stretch's, the free steps
    take the rest alike, and the path is still ``factor`` times as long."""
    short = []
    for runs in walk.contacts:
        middle = (runs[:, 0] + runs[:, 1]) // 2
        short.append(np.stack((middle - 1, middle + 1), axis=1).clip(0, len(walk) - 1))
    cut = Motion(walk.skeleton, walk.basis, walk.object_matrix, walk.motion_joint, walk.fps,
                 walk.legs, tuple(short))
    steps = np.diff(ground(cut, cut.motion_joint), axis=0)
    lengths = np.linalg.norm(steps, axis=1)
    weights = stride_weights(cut)
    assert lengths.sum() > MAX_CONCENTRATION * np.sum(weights * lengths)  # the cap applies
    factor = 1.1
    stretched = stretch_strides(cut, factor)
    assert path_length(stretched) == pytest.approx(factor * path_length(cut), rel=1e-9)
    new = np.linalg.norm(np.diff(ground(stretched, cut.motion_joint), axis=0), axis=1)
    moving = lengths > 1e-9
    gain = new[moving] / lengths[moving] - 1.0
    assert gain.max() <= MAX_CONCENTRATION * (factor - 1.0) + 1e-9
    free_gain = gain[(weights == 0.0)[moving]]
    assert free_gain.min() > 0.0 and np.ptp(free_gain) < 1e-9  # a share, the same on each
