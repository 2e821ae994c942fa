"""core.retime: a uniform time warp resamples poses by slerp and carries contacts; the
ground travel stretches about the start."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.motion import Motion
from core.retime import quat_slerp, retime, scale_travel, uniform_times
from core.rotations import quat_conjugate, quat_multiply, quat_normalize
from core.sample_clip import make_walk


@pytest.fixture(scope="module")
def walk() -> Motion:
    return Motion.from_bvh(make_walk().clip, 0.01)


def angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    relative = quat_multiply(quat_conjugate(a), b)
    return 2.0 * np.arctan2(np.linalg.norm(relative[..., 1:], axis=-1), np.abs(relative[..., 0]))


def test_no_warp_is_the_clip(walk) -> None:
    same = retime(walk, uniform_times(len(walk), 1.0))
    np.testing.assert_allclose(same.basis, walk.basis, atol=1e-12)
    for mine, theirs in zip(same.contacts, walk.contacts):
        np.testing.assert_array_equal(mine, theirs)


def test_half_frames_lie_halfway_in_rotation_and_position(walk) -> None:
    times = np.arange(len(walk) - 1) + 0.5
    half = retime(walk, times)
    from core.rotations import quat_from_matrix

    rotation = quat_from_matrix(walk.basis[..., :3, :3])
    middle = quat_from_matrix(half.basis[..., :3, :3])
    np.testing.assert_allclose(angle(rotation[:-1], middle), angle(middle, rotation[1:]),
                               atol=1e-9)
    translation = walk.basis[..., :3, 3]
    np.testing.assert_allclose(half.basis[..., :3, 3], 0.5 * (translation[:-1] + translation[1:]),
                               atol=1e-12)


@pytest.mark.parametrize("warp", [0.9, 1.1])
def test_a_uniform_warp_stretches_time_and_carries_contacts(walk, warp) -> None:
    times = uniform_times(len(walk), warp)
    assert len(times) == round((len(walk) - 1) * warp) + 1
    assert times[0] == 0.0 and times[-1] == len(walk) - 1
    slow = retime(walk, times)
    rate = (len(times) - 1) / (len(walk) - 1)
    for mine, theirs in zip(slow.contacts, walk.contacts):
        assert len(mine) == len(theirs)
        # each contact's frames scale with the warp (to the nearer frame)
        assert np.abs(mine - theirs * rate).max() <= 1.0
    # the root walks the same ground, in more (or fewer) frames
    root = slow.world[:, slow.motion_joint, :3, 3]
    source = walk.world[:, walk.motion_joint, :3, 3]
    np.testing.assert_allclose(root[[0, -1]], source[[0, -1]], atol=1e-12)


def test_warp_times_are_checked(walk) -> None:
    with pytest.raises(ValueError, match="within the clip"):
        retime(walk, np.array([0.0, 1.0, len(walk)]))
    with pytest.raises(ValueError, match="must not decrease"):
        retime(walk, np.array([0.0, 2.0, 1.0]))
    with pytest.raises(ValueError, match="positive"):
        uniform_times(10, 0.0)


def test_scale_travel_stretches_the_ground_path_about_its_start(walk) -> None:
    longer = scale_travel(walk, 1.08)
    root = longer.world[:, walk.motion_joint, :3, 3]
    source = walk.world[:, walk.motion_joint, :3, 3]
    np.testing.assert_allclose(root[0], source[0], atol=1e-12)
    np.testing.assert_allclose(root[:, 2], source[:, 2], atol=1e-12)
    np.testing.assert_allclose(root[:, :2] - root[0, :2], 1.08 * (source[:, :2] - source[0, :2]),
                               atol=1e-12)
    # the body comes along rigidly: its pose about the root is the source's
    body = longer.body_positions - root[:, None]
    np.testing.assert_allclose(body, walk.body_positions - source[:, None], atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(a=st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
           lambda v: np.linalg.norm(v) > 0.1),
       b=st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
           lambda v: np.linalg.norm(v) > 0.1),
       t=st.floats(0.0, 1.0))
def test_slerp_moves_at_a_constant_rate_along_the_shorter_arc(a, b, t) -> None:
    a, b = quat_normalize(np.array(a)), quat_normalize(np.array(b))
    q = quat_slerp(a, b, np.array(t))
    total = angle(a, b)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    assert angle(a, q) == pytest.approx(t * total, abs=1e-7)
    assert angle(q, b) == pytest.approx((1.0 - t) * total, abs=1e-7)
