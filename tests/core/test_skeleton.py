"""core.skeleton: hierarchy, forward kinematics and its inverse, finding the legs."""

from __future__ import annotations

import numpy as np
import pytest

from core import bvh
from core.bvh import bvh_object_matrix, from_bvh
from core.rotations import quat_normalize, quat_to_matrix
from core.sample_clip import make_walk_clip
from core.skeleton import (
    Skeleton,
    ancestors,
    chain,
    children,
    descendants,
    find_feet,
    forward_kinematics,
    inverse_similarity,
    local_basis_from_world,
    local_transforms,
    rest_pose,
    world_transforms,
)

# file: (motion joint, left leg names, right leg names) -- names only to check results
REAL_CLIPS = {
    "cmu_02_01_walk_straight.bvh": (
        "Hips",
        ("LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase"),
        ("RightUpLeg", "RightLeg", "RightFoot", "RightToeBase"),
    ),
    "cmu_131_02_start_walk_stop.bvh": (
        "Hips",
        ("LeftHip", "LeftKnee", "LeftAnkle", "LeftToe"),
        ("RightHip", "RightKnee", "RightAnkle", "RightToe"),
    ),
    "bandai2_walk_normal_001_straight.bvh": (
        "Hips",
        ("UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L"),
        ("UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R"),
    ),
}


def random_rotations(rng, count):
    return quat_to_matrix(quat_normalize(rng.normal(size=(count, 4))))


def random_skeleton(rng, joints=7):
    parents = np.array([-1] + [int(rng.integers(0, j)) for j in range(1, joints)])
    rest = np.broadcast_to(np.eye(4), (joints, 4, 4)).copy()
    rest[:, :3, :3] = random_rotations(rng, joints)
    rest[:, :3, 3] = rng.normal(size=(joints, 3))
    return Skeleton(tuple(f"j{j}" for j in range(joints)), parents, rest)


def random_basis(rng, frames, joints):
    basis = np.broadcast_to(np.eye(4), (frames, joints, 4, 4)).copy()
    basis[..., :3, :3] = random_rotations(rng, frames * joints).reshape(frames, joints, 3, 3)
    basis[..., :3, 3] = rng.normal(scale=0.3, size=(frames, joints, 3))
    return basis


def object_matrix(rng, scale):
    matrix = np.eye(4)
    matrix[:3, :3] = scale * random_rotations(rng, 1)[0]
    matrix[:3, 3] = rng.normal(size=3)
    return matrix


def test_hierarchy_helpers():
    rng = np.random.default_rng(1)
    skeleton = random_skeleton(rng, 9)
    for joint in range(9):
        path = ancestors(skeleton, joint)
        assert path[-1] == joint and skeleton.parents[path[0]] == -1
        for child in children(skeleton, joint):
            assert skeleton.parents[child] == joint
            assert child in descendants(skeleton, joint)
        assert chain(skeleton, path[0], joint) == path
    leaf = 8
    with pytest.raises(ValueError, match="not an ancestor"):
        chain(skeleton, leaf, 0)


def test_parents_must_come_first():
    with pytest.raises(ValueError, match="parents must come"):
        Skeleton(("a", "b"), np.array([1, -1]), np.broadcast_to(np.eye(4), (2, 4, 4)))


def test_forward_kinematics_matches_a_per_joint_loop():
    rng = np.random.default_rng(2)
    skeleton = random_skeleton(rng)
    basis = random_basis(rng, 5, skeleton.joint_count)
    top = object_matrix(rng, 2.5)
    world = forward_kinematics(skeleton, basis, top)
    for f in range(5):
        for j in range(skeleton.joint_count):
            parent = skeleton.parents[j]
            above = top if parent < 0 else world[f, parent]
            expected = above @ skeleton.rest_local[j] @ basis[f, j]
            np.testing.assert_allclose(world[f, j], expected, atol=1e-12)
    subset = forward_kinematics(skeleton, basis, top, joints=[6, 2])
    np.testing.assert_allclose(subset, world[:, [6, 2]], atol=1e-13)
    single = forward_kinematics(skeleton, basis[3], top)
    np.testing.assert_allclose(single, world[3], atol=1e-13)


def test_world_transforms_reuse_precomputed_local_transforms():
    """Only the root's basis changes between calls: the others' local products, made
    once, give the same world transforms."""
    rng = np.random.default_rng(4)
    skeleton = random_skeleton(rng)
    basis = random_basis(rng, 6, skeleton.joint_count)
    top = object_matrix(rng, 1.5)
    fixed = [j for j in range(skeleton.joint_count) if skeleton.parents[j] >= 0]
    local = local_transforms(skeleton, basis, fixed)
    basis[:, 0] = random_basis(rng, 6, skeleton.joint_count)[:, 0]  # a new root motion
    plain = world_transforms(skeleton, basis, top)
    reused = world_transforms(skeleton, basis, top, local=local)
    for joint in range(skeleton.joint_count):
        np.testing.assert_allclose(reused[joint], plain[joint], atol=1e-12)


def test_local_basis_from_world_inverts_fk_with_object_scale():
    rng = np.random.default_rng(3)
    skeleton = random_skeleton(rng)
    basis = random_basis(rng, 20, skeleton.joint_count)
    top = object_matrix(rng, 0.056444)
    world = forward_kinematics(skeleton, basis, top)
    joints = list(range(skeleton.joint_count))
    back = local_basis_from_world(skeleton, world, joints, top)
    np.testing.assert_allclose(back, basis, atol=1e-9)
    similarity = world[:, 3]
    np.testing.assert_allclose(
        inverse_similarity(similarity) @ similarity, np.eye(4)[None].repeat(20, 0), atol=1e-9
    )


def test_bvh_skeleton_fk_equals_core_bvh_in_z_up():
    clip = make_walk_clip()
    skeleton, basis = from_bvh(clip)
    top = bvh_object_matrix(0.01)
    world = forward_kinematics(skeleton, basis, top)
    reference = bvh.forward_kinematics(clip)
    np.testing.assert_allclose(world, top @ reference, atol=1e-12)
    # Z up: the feet are below the hips.
    assert np.all(world[:, skeleton.index("LeftFoot"), 2, 3] < world[:, 0, 2, 3])


def test_sample_walk_legs():
    clip = make_walk_clip()
    skeleton, _ = from_bvh(clip)
    legs = find_feet(skeleton, 0, rest_pose(skeleton, bvh_object_matrix()))
    names = [[skeleton.names[j] for j in leg.joints] for leg in legs]
    assert names == [
        ["LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase"],
        ["RightUpLeg", "RightLeg", "RightFoot", "RightToeBase"],
    ]
    assert [leg.side for leg in legs] == ["L", "R"]
    assert legs[0].leg_length == pytest.approx(45.0 + 44.0)


def scrambled(skeleton: Skeleton, swap: dict[str, str] | None = None) -> Skeleton:
    """The same skeleton with meaningless names, or with names swapped (lying names)."""
    if swap is None:
        names = tuple(f"bone{j:02d}" for j in range(skeleton.joint_count))
    else:
        names = tuple(swap.get(name, name) for name in skeleton.names)
    return Skeleton(names, skeleton.parents, skeleton.rest_local)


def lying_names(names):
    """Left and right swapped in every name."""
    swap = {}
    for name in names:
        lied = (
            name.replace("Left", "@")
            .replace("Right", "Left")
            .replace("@", "Right")
            .replace("_L", "_#")
            .replace("_R", "_L")
            .replace("_#", "_R")
        )
        swap[name] = lied
    return swap


def check_legs(skeleton, legs, expected_left, expected_right, original):
    by_side = {leg.side: leg for leg in legs}
    assert set(by_side) == {"L", "R"}
    for side, expected in (("L", expected_left), ("R", expected_right)):
        got = [original.names[j] for j in by_side[side].joints]
        assert got == list(expected), (side, got)
        leg = by_side[side]
        rest = rest_pose(skeleton)
        thigh = np.linalg.norm(rest[leg.knee, :3, 3] - rest[leg.hip, :3, 3])
        shin = np.linalg.norm(rest[leg.ankle, :3, 3] - rest[leg.knee, :3, 3])
        assert leg.leg_length == pytest.approx(thigh + shin)


@pytest.mark.parametrize("name", sorted(REAL_CLIPS))
def test_real_clip_legs_from_geometry_not_names(shared_clip, name):
    clip = bvh.parse_bvh(shared_clip(name))
    skeleton, basis = from_bvh(clip)
    motion_name, left, right = REAL_CLIPS[name]
    motion = skeleton.index(motion_name)
    assert motion == bvh.motion_joint(clip)
    top = bvh_object_matrix(1.0)
    rest = rest_pose(skeleton, top)
    poses = forward_kinematics(skeleton, basis[-10:], top)
    for variant in (
        skeleton,
        scrambled(skeleton),
        scrambled(skeleton, lying_names(skeleton.names)),
    ):
        check_legs(variant, find_feet(variant, motion, rest), left, right, skeleton)
        check_legs(variant, find_feet(variant, motion, rest, poses=poses), left, right, skeleton)
    ankles = (skeleton.index(left[2]), skeleton.index(right[2]))
    named = find_feet(scrambled(skeleton), motion, rest, foot_names=ankles)
    check_legs(skeleton, named, left, right, skeleton)


def test_bandai_rest_pose_spreads_the_legs_sideways(shared_clip):
    """The Bandai rest pose has the legs horizontal: the longest limbs are taken."""
    clip = bvh.parse_bvh(shared_clip("bandai2_walk_normal_001_straight.bvh"))
    skeleton, _ = from_bvh(clip)
    rest = rest_pose(skeleton, bvh_object_matrix())
    right_ankle = skeleton.index("Foot_R")
    assert rest[right_ankle, 2, 3] > rest[skeleton.index("Hips"), 2, 3]
    legs = find_feet(skeleton, "Hips", rest)
    assert {skeleton.names[leg.ankle] for leg in legs} == {"Foot_L", "Foot_R"}


def two_leg_skeleton(left_x: float, right_x: float, names) -> Skeleton:
    """Pelvis, a zero-length hip joint, then hip-knee-(twin knee)-ankle-toe per leg."""
    entries = [("pelvis", -1, (0, 0, 1.0))]
    for side, x in (("a", left_x), ("b", right_x)):
        base = len(entries)
        entries += [
            (f"{side}_socket", 0, (0, 0, 0)),  # sits on the pelvis
            (f"{side}_hip", base, (x, 0, -0.1)),
            (f"{side}_knee", base + 1, (0, 0, -0.45)),
            (f"{side}_knee_twin", base + 2, (0, 0, 0)),  # sits on the knee
            (f"{side}_ankle", base + 3, (0, 0, -0.44)),
            (f"{side}_toe", base + 4, (0, -0.12, -0.06)),
        ]
    entries += [("spine", 0, (0, 0, 0.3)), ("arm", 13, (0.2, 0, 0.0)), ("hand", 14, (0.5, 0, 0))]
    rest = np.broadcast_to(np.eye(4), (len(entries), 4, 4)).copy()
    rest[:, :3, 3] = [e[2] for e in entries]
    labels = tuple(names.get(e[0], e[0]) for e in entries)
    return Skeleton(labels, np.array([e[1] for e in entries]), rest)


def test_zero_length_joints_are_skipped_and_the_last_coincident_joint_drives():
    skeleton = two_leg_skeleton(0.1, -0.1, {})
    legs = find_feet(skeleton, 0)
    left = next(leg for leg in legs if leg.side == "L")
    assert [skeleton.names[j] for j in left.joints] == ["a_hip", "a_knee_twin", "a_ankle", "a_toe"]
    assert left.leg_length == pytest.approx(0.89)


def test_names_only_break_a_tie():
    # Both legs at x = 0 (overlapping): geometry cannot tell, the names do.
    names = {"b_hip": "RightThigh", "a_hip": "LeftThigh"}
    skeleton = two_leg_skeleton(0.0, 0.0, names)
    legs = find_feet(skeleton, 0)
    assert {skeleton.names[leg.hip]: leg.side for leg in legs} == {
        "LeftThigh": "L",
        "RightThigh": "R",
    }
    # With a clear geometric answer the (lying) names are ignored.
    skeleton = two_leg_skeleton(-0.1, 0.1, names)
    legs = find_feet(skeleton, 0)
    assert {skeleton.names[leg.hip]: leg.side for leg in legs} == {
        "LeftThigh": "R",
        "RightThigh": "L",
    }


def test_no_legs_is_an_error():
    rest = np.broadcast_to(np.eye(4), (2, 4, 4)).copy()
    rest[1, :3, 3] = (0, 0, -1)
    skeleton = Skeleton(("root", "tail"), np.array([-1, 0]), rest)
    with pytest.raises(ValueError, match="no legs"):
        find_feet(skeleton, 0)
