"""core.leg_ik: exact analytic two-bone IK, soft reach, no NaN, knee in its plane."""

from __future__ import annotations

import numpy as np
import pytest

from core.leg_ik import (
    MAX_EXTENSION,
    SOFT_FROM,
    apply_solution,
    bend_normals,
    foot_orientation,
    hinge_axis,
    knee_angle,
    rotation_between,
    soft_reach,
    two_bone_ik,
)
from core.rotations import quat_normalize, quat_to_matrix, yaw_quat

THIGH, SHIN = 0.45, 0.42
LEG = THIGH + SHIN


def random_legs(rng, count, bend=(0.05, 1.5)):
    """Random hip-knee-ankle chains with knees bent by ``bend`` radians (range)."""
    hip = rng.normal(size=(count, 3))
    rotation = quat_to_matrix(quat_normalize(rng.normal(size=(count, 4))))
    angle = rng.uniform(*bend, size=count)
    thigh = np.einsum("nij,j->ni", rotation, [0.0, 0.0, -THIGH])
    local_shin = np.stack((np.zeros(count), SHIN * np.sin(angle), -SHIN * np.cos(angle)), axis=1)
    shin = np.einsum("nij,nj->ni", rotation, local_shin)
    knee = hip + thigh
    return hip, knee, knee + shin, rotation


def random_targets(rng, hip, low, high):
    direction = rng.normal(size=hip.shape)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return hip + direction * rng.uniform(low, high, size=(len(hip), 1)) * LEG


def lengths(hip, knee, ankle):
    return np.linalg.norm(knee - hip, axis=1), np.linalg.norm(ankle - knee, axis=1)


def test_reachable_targets_are_met_exactly():
    rng = np.random.default_rng(10)
    hip, knee, ankle, _ = random_legs(rng, 5000)
    target = random_targets(rng, hip, 0.1, SOFT_FROM * 0.999)
    solution = two_bone_ik(hip, knee, ankle, target)
    assert not solution.clamped.any()
    assert np.abs(solution.ankle - target).max() < 1e-6 * LEG
    assert np.abs(solution.ankle - target).max() < 1e-12
    thigh, shin = lengths(hip, solution.knee, solution.ankle)
    assert np.abs(thigh - THIGH).max() < 1e-12 and np.abs(shin - SHIN).max() < 1e-12


def test_matrices_move_the_bones_onto_the_solution():
    rng = np.random.default_rng(11)
    hip, knee, ankle, rotation = random_legs(rng, 300)
    target = random_targets(rng, hip, 0.3, 0.95)
    solution = two_bone_ik(hip, knee, ankle, target)
    new_knee = hip + np.einsum("nij,nj->ni", solution.thigh_delta, knee - hip)
    new_ankle = new_knee + np.einsum("nij,nj->ni", solution.shin_delta, ankle - knee)
    np.testing.assert_allclose(new_knee, solution.knee, atol=1e-12)
    np.testing.assert_allclose(new_ankle, solution.ankle, atol=1e-12)
    thigh_new, shin_new = apply_solution(solution, rotation, rotation)
    identity = np.broadcast_to(np.eye(3), thigh_new.shape)
    np.testing.assert_allclose(thigh_new @ np.swapaxes(thigh_new, 1, 2), identity, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(shin_new), 1.0, atol=1e-12)


def test_the_knee_stays_in_its_bend_plane():
    """The plane (hip, knee, ankle) only swings rigidly: the knee turns about its own
    bend normal, which the swing then carries along."""
    rng = np.random.default_rng(12)
    hip, knee, ankle, _ = random_legs(rng, 1000)
    target = random_targets(rng, hip, 0.3, 0.95)
    solution = two_bone_ik(hip, knee, ankle, target)
    normal = np.cross(knee - hip, ankle - knee)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    np.testing.assert_allclose(solution.knee_axis, normal, atol=1e-12)
    carried = np.einsum("nij,nj->ni", solution.thigh_delta, normal)
    new_normal = np.cross(solution.knee - hip, solution.ankle - solution.knee)
    new_normal /= np.linalg.norm(new_normal, axis=1, keepdims=True)
    np.testing.assert_allclose(new_normal, carried, atol=1e-9)
    # The knee keeps bending the same way (no flip through straight).
    assert np.all(np.sum(new_normal * carried, axis=1) > 0)


def test_unreachable_targets_soft_clamp_without_nan_or_stretch():
    rng = np.random.default_rng(13)
    hip, knee, ankle, _ = random_legs(rng, 2000)
    far = random_targets(rng, hip, 1.0, 3.0)
    near = hip + 1e-9 * rng.normal(size=hip.shape)  # at the hip
    opposite = hip - 2.0 * (ankle - hip)  # straight behind
    for target in (far, near, opposite):
        solution = two_bone_ik(hip, knee, ankle, target)
        for array in (solution.knee, solution.ankle, solution.thigh_delta, solution.shin_delta):
            assert np.all(np.isfinite(array))
        thigh, shin = lengths(hip, solution.knee, solution.ankle)
        assert np.abs(thigh - THIGH).max() < 1e-9 and np.abs(shin - SHIN).max() < 1e-9
        reach = np.linalg.norm(solution.ankle - hip, axis=1)
        assert reach.max() <= MAX_EXTENSION * LEG * (1 + 1e-12)
    solution = two_bone_ik(hip, knee, ankle, far)
    assert solution.clamped.all()
    # Pointing at the target even when short of it.
    toward = (far - hip) / np.linalg.norm(far - hip, axis=1, keepdims=True)
    got = (solution.ankle - hip) / np.linalg.norm(solution.ankle - hip, axis=1, keepdims=True)
    np.testing.assert_allclose(got, toward, atol=1e-9)


def test_straight_leg_without_a_normal_uses_the_hinge_or_any_perpendicular():
    count = 50
    hip = np.zeros((count, 3))
    knee = np.tile([0.0, 0.0, -THIGH], (count, 1))
    ankle = np.tile([0.0, 0.0, -LEG], (count, 1))
    target = np.tile([0.0, 0.2, -0.7], (count, 1))
    for hinge in (None, np.tile([1.0, 0.0, 0.0], (count, 1))):
        solution = two_bone_ik(hip, knee, ankle, target, hinge=hinge)
        np.testing.assert_allclose(solution.ankle, target, atol=1e-12)
        if hinge is not None:
            np.testing.assert_allclose(solution.knee_axis, hinge, atol=1e-12)


def test_soft_reach_is_continuous_monotone_and_bounded():
    distance = np.linspace(0.0, 3.0, 30001)
    reach = soft_reach(distance, 0.9, 1.0)
    assert np.all(np.diff(reach) >= 0)
    assert reach.max() < 1.0
    np.testing.assert_array_equal(reach[distance <= 0.9], distance[distance <= 0.9])
    step = np.diff(reach) / np.diff(distance)
    assert step.max() <= 1.0 + 1e-9  # no jump, slope 1 at the soft limit
    hard = soft_reach(distance, 2.0, 1.0)  # soft limit past full: a hard clamp
    assert hard.max() <= 1.0


def test_knee_angle_and_hinge_axis():
    rng = np.random.default_rng(14)
    hip, knee, ankle, rotation = random_legs(rng, 400, bend=(0.2, 1.2))
    angle = knee_angle(hip, knee, ankle)
    assert angle.min() >= 0.2 - 1e-12 and angle.max() <= 1.2 + 1e-12
    # The legs bend about local +x (see random_legs); the hinge is found in the thigh frame.
    axis = hinge_axis(rotation, hip, knee, ankle)
    np.testing.assert_allclose(np.abs(axis), [1.0, 0.0, 0.0], atol=1e-9)
    normals = bend_normals(hip, knee, ankle, np.einsum("nij,j->ni", rotation, axis))
    actual = np.cross(knee - hip, ankle - knee)
    actual /= np.linalg.norm(actual, axis=1, keepdims=True)
    np.testing.assert_allclose(normals, actual, atol=1e-9)


def test_rotation_between_and_foot_orientation():
    rng = np.random.default_rng(15)
    a = rng.normal(size=(100, 3))
    b = rng.normal(size=(100, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    b[0] = -a[0]  # opposite
    b[1] = a[1]  # equal
    matrix = rotation_between(a, b, np.cross(a, [0.0, 0.0, 1.0]) + [1e-3, 0, 0])
    np.testing.assert_allclose(np.einsum("nij,nj->ni", matrix, a), b, atol=1e-9)
    source = quat_to_matrix(quat_normalize(rng.normal(size=(10, 4))))
    same = foot_orientation(source, yaw_quat(np.full(10, 0.3)), yaw_quat(np.full(10, 0.3)))
    np.testing.assert_allclose(same, source, atol=1e-12)
    turned = foot_orientation(source, yaw_quat(np.zeros(10)), yaw_quat(np.full(10, np.pi / 2)))
    np.testing.assert_allclose(turned[:, 2], source[:, 2], atol=1e-12)  # heights kept
    np.testing.assert_allclose(turned[:, 0], -source[:, 1], atol=1e-12)


@pytest.mark.parametrize("count", [1, 7])
def test_small_batches(count):
    rng = np.random.default_rng(16)
    hip, knee, ankle, _ = random_legs(rng, count)
    target = random_targets(rng, hip, 0.3, 0.9)
    solution = two_bone_ik(hip, knee, ankle, target)
    assert np.abs(solution.ankle - target).max() < 1e-12


def test_bend_normals_are_continuous_through_a_hyperextended_knee():
    """Sweeping the knee from 10 degrees backward to 30 forward: the normal never
    degenerates or flips, and is the actual plane's once clearly bent forward."""
    angles = np.radians(np.linspace(-10.0, 30.0, 801))
    count = len(angles)
    hip = np.zeros((count, 3))
    knee = np.tile([0.0, 0.0, -THIGH], (count, 1))
    shin = np.stack((np.zeros(count), SHIN * np.sin(angles), -SHIN * np.cos(angles)), 1)
    ankle = knee + shin
    hinge = np.tile([1.0, 0.0, 0.0], (count, 1))  # forward bends turn about +x
    normals = bend_normals(hip, knee, ankle, hinge)
    assert np.all(np.isfinite(normals))
    assert np.all(normals @ [1.0, 0.0, 0.0] > 0.99)
    assert np.abs(np.diff(normals, axis=0)).max() < 1e-3
    target = ankle + [0.0, 0.05, 0.1]
    with_hinge = two_bone_ik(hip, knee, ankle, target, hinge=hinge)
    explicit = two_bone_ik(hip, knee, ankle, target, bend_normal=normals)
    np.testing.assert_allclose(with_hinge.ankle, explicit.ankle, atol=1e-12)
    np.testing.assert_allclose(with_hinge.ankle, target, atol=1e-12)
    bend = knee_angle(hip, with_hinge.knee, with_hinge.ankle)
    assert np.abs(np.diff(bend)).max() < np.radians(1.0)
