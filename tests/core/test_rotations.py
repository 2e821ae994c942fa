"""Quaternions, matrices and Euler angles in Blender's conventions."""

import numpy as np
import pytest

from core import rotations as rot

RNG = np.random.default_rng(11)


def random_quats(count):
    return rot.quat_normalize(RNG.normal(size=(count, 4)))


def test_quaternion_algebra():
    a, b = random_quats(50), random_quats(50)
    matrix_product = rot.quat_to_matrix(a) @ rot.quat_to_matrix(b)
    assert np.allclose(rot.quat_to_matrix(rot.quat_multiply(a, b)), matrix_product)
    identity = rot.quat_multiply(a, rot.quat_inverse(a))
    assert np.allclose(identity, [1, 0, 0, 0])
    v = RNG.normal(size=(50, 3))
    assert np.allclose(rot.quat_rotate(a, v), np.einsum("nij,nj->ni", rot.quat_to_matrix(a), v))


def test_matrix_quaternion_round_trip_including_half_turns():
    q = np.vstack((random_quats(200), [[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]))
    back = rot.quat_from_matrix(rot.quat_to_matrix(q))
    assert np.allclose(np.abs(np.sum(back * q, axis=1)), 1.0)


@pytest.mark.parametrize("order", rot.EULER_ORDERS)
def test_euler_semantics_and_round_trip(order):
    angles = RNG.uniform(-np.pi, np.pi, size=(300, 3))
    angles[:, "XYZ".index(order[1])] *= 0.45  # stay away from gimbal lock
    matrices = rot.euler_to_matrix(angles, order)
    # Blender: the first letter is applied first (M = R_last @ R_mid @ R_first)
    single = [rot.euler_to_matrix(np.eye(3)[i] * angles[:, [i]], order) for i in range(3)]
    first, second, third = ("XYZ".index(letter) for letter in order)
    assert np.allclose(matrices, single[third] @ single[second] @ single[first])
    back = rot.matrix_to_euler(matrices, order)
    assert np.allclose(rot.euler_to_matrix(back, order), matrices, atol=1e-12)


@pytest.mark.parametrize("order", rot.EULER_ORDERS)
def test_euler_continuity_over_many_turns(order):
    t = np.linspace(0, 1, 2000)
    angles = np.stack((0.3 * np.sin(9 * t), 0.2 * np.cos(7 * t), 8 * np.pi * t), axis=1)
    angles = angles[:, ["XYZ".index(c) for c in "XYZ"]]
    matrices = rot.euler_to_matrix(angles, order)
    result = rot.matrix_to_euler(matrices, order, reference=angles[0])
    assert np.abs(np.diff(result, axis=0)).max() < 0.1  # no +-180 degree jumps
    assert np.allclose(rot.euler_to_matrix(result, order), matrices, atol=1e-12)


def test_euler_reference_picks_the_nearest_whole_turn():
    angles = np.array([[0.1, 0.2, 4 * np.pi + 0.3]])
    result = rot.matrix_to_euler(rot.euler_to_matrix(angles, "XYZ"), "XYZ", reference=angles[0])
    assert np.allclose(result, angles)


def test_quaternion_hemisphere_continuity():
    q = random_quats(100)
    flipped = q * np.where(RNG.random(100) < 0.5, -1, 1)[:, None]
    smooth = rot.quat_make_continuous(flipped)
    assert np.all(np.sum(smooth[1:] * smooth[:-1], axis=1) >= 0)


def test_unknown_order():
    with pytest.raises(ValueError, match="unknown Euler order"):
        rot.euler_to_matrix(np.zeros(3), "XXY")


@pytest.mark.parametrize("order", rot.EULER_ORDERS)
def test_quaternion_euler_split_through_gimbal_lock(order):
    """Straight from quaternions (only the matrix elements the split reads) equals the
    matrix route, and stays continuous while the middle angle sweeps through +-90."""
    t = np.linspace(0.0, 1.0, 3000)
    middle = "XYZ".index(order[1])
    angles = np.stack((0.4 * np.sin(5 * t), 0.3 * np.cos(3 * t), 6 * np.pi * t), axis=1)
    angles[:, middle] = 1.8 * np.sin(4 * np.pi * t)  # past the lock at pi/2 and back
    quats = rot.quat_make_continuous(rot.euler_to_quat(angles, order))
    quats *= RNG.uniform(0.5, 2.0, size=(len(quats), 1))  # any length: normalized first
    reference = angles[0] + 0.01
    direct = rot.quat_to_euler(quats, order, reference)
    through_matrices = rot.matrix_to_euler(rot.quat_to_matrix(quats), order, reference)
    assert np.allclose(direct, through_matrices, atol=1e-12)
    assert np.allclose(rot.euler_to_matrix(direct, order), rot.quat_to_matrix(quats),
                       atol=1e-12)
    assert np.abs(np.diff(direct, axis=0)).max() < 0.2  # no branch or turn jumps


@pytest.mark.parametrize("order", rot.EULER_ORDERS)
def test_euler_near_references_keeps_each_frames_turns_and_branch(order):
    """Replacing keys inside a curve: each new triple is the one nearest the key it
    replaces, whole turns and the second solution included."""
    angles = RNG.uniform(-np.pi, np.pi, size=(400, 3))
    angles[:, "XYZ".index(order[1])] *= 0.9
    second = angles.copy()  # the other triple of the same rotations
    i, j, k = ("XYZ".index(letter) for letter in order)
    second[:, i] += np.pi
    second[:, j] = np.pi - second[:, j]
    second[:, k] += np.pi
    references = np.where((np.arange(400) % 2 == 0)[:, None], angles, second)
    references += 2 * np.pi * RNG.integers(-2, 3, size=(400, 3))
    quats = rot.euler_to_quat(angles, order)
    near = rot.quat_to_euler_near(quats, order, references + 1e-3)
    assert np.allclose(near, references, atol=1e-9)


@pytest.mark.parametrize("order", rot.EULER_ORDERS)
def test_fast_crossing_of_gimbal_lock_stays_continuous(order):
    """A middle angle sweeping through 90 degrees at 34 degrees a frame (a flip at
    24-30 fps): the Euler keys stay continuous (no 2 pi spin between two keys), with
    or without frames lingering near the lock elsewhere in the clip."""
    middle = "XYZ".index(order[1])
    for sweep in ([0.0, 0.6, 1.25, 1.9, 2.5], [0.0, 0.6, 1.25, 1.9, 2.5, 2.0, 1.6, 1.45, 1.5]):
        angles = np.zeros((len(sweep), 3))
        angles[:, middle] = sweep
        angles[:, "XYZ".index(order[0])] = 0.3
        angles[:, "XYZ".index(order[2])] = -0.2
        quats = rot.quat_make_continuous(rot.euler_to_quat(angles, order))
        result = rot.quat_to_euler(quats, order, angles[0])
        assert np.allclose(rot.euler_to_matrix(result, order), rot.quat_to_matrix(quats),
                           atol=1e-12)
        assert np.abs(np.diff(result, axis=0)).sum(axis=1).max() < 1.5, result


def test_degenerate_matrices_give_the_identity_not_nan():
    """A bone keyed to zero scale: its rotation is undefined, never NaN."""
    zero_scale = rot.column_normalized(np.diag([0.0, 1.0, 1.0]))
    assert np.all(np.isfinite(zero_scale))
    assert np.all(np.isfinite(rot.quat_from_matrix(zero_scale)))
    assert np.allclose(rot.quat_from_matrix(np.zeros((2, 3, 3))), [1.0, 0.0, 0.0, 0.0])
