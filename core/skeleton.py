"""Skeletons: joint hierarchy, forward kinematics and finding the legs.

Conventions (shared by Blender pose bones and BVH):

* ``rest_local`` (J, 4, 4): the rest transform of each joint relative to its parent
  joint's frame (a root's is relative to the object). Blender:
  ``rest_local = parent_bone.matrix_local^-1 @ bone.matrix_local``; BVH: ``T(offset)``.
* ``basis`` (N, J, 4, 4): the animated local transform of each joint per frame.
  Blender: ``T(location) R(rotation)`` (the pose bone's ``matrix_basis``); BVH:
  ``T(position channels - offset)`` (zero without position channels) ``R(rotation)``.
* Pose: ``world_j = world_parent @ rest_local_j @ basis_j``, a root's parent being the
  object matrix. Matrices act on column vectors; world up is +Z.

Joints are ordered so that parents come before their children (``parents[j] < j``).

Legs are found from the geometry, not from names: the two chains below the motion joint
whose ends lie lowest, with the thigh and shin the longest pair of consecutive bones of
the chain (hip -> knee -> ankle, plus the toe when the chain goes on). Joints that sit on
their parent (zero-length bones such as CMU's ``LHipJoint``) are skipped. Names are used
only to break a left/right tie, or when the caller names the feet.
"""

from __future__ import annotations

import re
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from .memo import remembered_for

_ZERO_BONE = 1e-6  # a bone shorter than this fraction of the chain's longest is a point
_SIDE_TIE = 0.05  # lateral offsets closer than this fraction of the leg length are a tie


@dataclass(frozen=True)
class Skeleton:
    """Joint hierarchy: ``names`` (J,), ``parents`` (J,) int (-1 for roots, parents first),
    ``rest_local`` (J, 4, 4) rest transform of each joint in its parent's frame."""

    names: tuple[str, ...]
    parents: np.ndarray
    rest_local: np.ndarray

    def __post_init__(self) -> None:
        names = tuple(str(name) for name in self.names)
        parents = np.asarray(self.parents, dtype=np.intp).reshape(-1)
        rest = np.asarray(self.rest_local, dtype=float)
        count = len(names)
        if parents.shape != (count,):
            raise ValueError(f"parents must have one entry per joint ({count}), got {len(parents)}")
        if rest.shape != (count, 4, 4):
            raise ValueError(f"rest_local must be ({count}, 4, 4), got {rest.shape}")
        for joint, parent in enumerate(parents):
            if not -1 <= parent < joint:
                raise ValueError(
                    f"joint {joint} ({names[joint]!r}) has parent {parent}: parents must come "
                    "before their children (-1 for a root)"
                )
        if len(set(names)) != count:
            raise ValueError("joint names must be unique")
        parents.setflags(write=False)
        rest = rest.copy()
        rest.setflags(write=False)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "rest_local", rest)

    @property
    def joint_count(self) -> int:
        return len(self.names)

    def index(self, joint: int | str) -> int:
        """Joint index from an index or a name."""
        return joint_index(self.names, joint)


def joint_index(names, joint: int | str) -> int:
    """Index of ``joint`` (an index or a name) among ``names``; KeyError / IndexError."""
    if isinstance(joint, str):
        try:
            return list(names).index(joint)
        except ValueError:
            raise KeyError(f"no joint named {joint!r}") from None
    index = int(joint)
    if not 0 <= index < len(names):
        raise IndexError(f"joint index {index} is out of range 0..{len(names) - 1}")
    return index


def children(skeleton: Skeleton, joint: int | str) -> list[int]:
    """Direct children of ``joint``, in index order."""
    return [int(c) for c in np.flatnonzero(skeleton.parents == skeleton.index(joint))]


def ancestors(skeleton: Skeleton, joint: int | str) -> list[int]:
    """Joints from the root down to ``joint`` (inclusive)."""
    index = skeleton.index(joint)
    path = []
    while index >= 0:
        path.append(index)
        index = int(skeleton.parents[index])
    return path[::-1]


def chain(skeleton: Skeleton, start: int | str, end: int | str) -> list[int]:
    """Joints from ``start`` down to ``end`` (both inclusive); ``start`` must be above ``end``."""
    first, last = skeleton.index(start), skeleton.index(end)
    path = ancestors(skeleton, last)
    if first not in path:
        raise ValueError(
            f"{skeleton.names[first]!r} is not an ancestor of {skeleton.names[last]!r}"
        )
    return path[path.index(first) :]


def descendants(skeleton: Skeleton, joint: int | str) -> list[int]:
    """All joints below ``joint`` (not including it), in index order."""
    index = skeleton.index(joint)
    inside = np.zeros(skeleton.joint_count, dtype=bool)
    inside[index] = True
    for j in range(index + 1, skeleton.joint_count):
        parent = skeleton.parents[j]
        inside[j] = parent >= 0 and inside[parent]
    inside[index] = False
    return [int(j) for j in np.flatnonzero(inside)]


def _object_matrix(object_matrix: np.ndarray | None) -> np.ndarray:
    if object_matrix is None:
        return np.eye(4)
    matrix = np.asarray(object_matrix, dtype=float)
    if matrix.shape != (4, 4):
        raise ValueError(f"object_matrix must be (4, 4), got {matrix.shape}")
    return matrix


def closure(skeleton: Skeleton, joints) -> list[int]:
    """``joints`` and all their ancestors, sorted (the joints FK must visit)."""
    needed = set()
    for joint in joints:
        needed.update(ancestors(skeleton, joint))
    return sorted(needed)


def local_transforms(skeleton: Skeleton, basis: np.ndarray, joints) -> dict[int, np.ndarray]:
    """``rest_local[j] @ basis[:, j]`` (N, 4, 4) of ``joints``: a joint's transform in its
    parent's frame, for ``world_transforms`` to reuse while those bases stay fixed."""
    return {int(j): skeleton.rest_local[j] @ basis[:, j] for j in joints}


_CLOSURES: OrderedDict = OrderedDict()  # id(skeleton) -> (skeleton, {joints: closure})
CLOSURES_KEPT = 8


def _closure_of(skeleton: Skeleton, joints) -> list[int]:
    """``closure`` of ``joints`` (indices or names), kept per skeleton (by identity: a
    skeleton is never changed once made) and joints asked for."""
    known = remembered_for(_CLOSURES, skeleton, CLOSURES_KEPT, dict)
    key = tuple(joints)
    if key not in known:
        known[key] = closure(skeleton, [skeleton.index(j) for j in joints])
    return known[key]


def world_transforms(
    skeleton: Skeleton,
    basis: np.ndarray,
    object_matrix: np.ndarray | None = None,
    joints=None,
    local: dict[int, np.ndarray] | None = None,
) -> dict[int, np.ndarray]:
    """World transforms ``{joint: (N, 4, 4)}`` of ``joints`` and their ancestors.

    The FK loop of ``forward_kinematics`` without stacking the result; each joint
    costs one batched 4x4 product (the constant rest transform goes through one
    matrix-matrix product of all frames at once). ``local``: precomputed
    ``local_transforms`` of joints whose basis is the same as when they were made (one
    product a joint instead of two).
    """
    top = _object_matrix(object_matrix)
    order = list(range(skeleton.joint_count)) if joints is None else _closure_of(skeleton, joints)
    count = len(basis)
    world: dict[int, np.ndarray] = {}
    known = local or {}
    for joint in order:
        parent = int(skeleton.parents[joint])
        if joint in known:
            world[joint] = np.matmul(top if parent < 0 else world[parent], known[joint])
            continue
        joint_basis = np.ascontiguousarray(basis[:, joint])
        if parent < 0:
            frame = top @ skeleton.rest_local[joint]
        else:
            frame = (world[parent].reshape(-1, 4) @ skeleton.rest_local[joint]).reshape(count, 4, 4)
        world[joint] = np.matmul(frame, joint_basis)
    return world


def forward_kinematics(
    skeleton: Skeleton,
    basis: np.ndarray,
    object_matrix: np.ndarray | None = None,
    joints=None,
) -> np.ndarray:
    """World transforms ``(N, J, 4, 4)`` of ``basis`` (N, J, 4, 4); vectorized over frames.

    With ``joints`` (indices or names) only those joints and their ancestors are
    evaluated, and the result is ``(N, len(joints), 4, 4)`` in the order given.
    A single pose ``basis`` (J, 4, 4) gives (J, 4, 4) (or (len(joints), 4, 4)).
    """
    basis = np.asarray(basis, dtype=float)
    single = basis.ndim == 3
    if single:
        basis = basis[None]
    if basis.ndim != 4 or basis.shape[1:] != (skeleton.joint_count, 4, 4):
        raise ValueError(f"basis must be (N, {skeleton.joint_count}, 4, 4), got {basis.shape}")
    world = world_transforms(skeleton, basis, object_matrix, joints)
    wanted = range(skeleton.joint_count) if joints is None else [skeleton.index(j) for j in joints]
    result = np.stack([world[j] for j in wanted], axis=1)
    return result[0] if single else result


def rest_pose(skeleton: Skeleton, object_matrix: np.ndarray | None = None) -> np.ndarray:
    """World transforms (J, 4, 4) of the rest pose (every basis the identity)."""
    identity = np.broadcast_to(np.eye(4), (1, skeleton.joint_count, 4, 4))
    return forward_kinematics(skeleton, identity, object_matrix)[0]


def affine_inverse(matrices: np.ndarray) -> np.ndarray:
    """Inverses of (..., 4, 4) affine transforms (last row 0, 0, 0, 1), any linear part:
    ``inv([A, t]) = [A^-1, -A^-1 t]``, ``A^-1 = adj(A) / det(A)`` in closed form (no
    LAPACK call: for a few matrices its thread start-up costs more than the sum)."""
    matrices = np.asarray(matrices, dtype=float)
    a = matrices[..., :3, :3]
    adjugate = np.empty(a.shape)
    for i in range(3):
        for j in range(3):
            rows = [r for r in range(3) if r != j]
            cols = [c for c in range(3) if c != i]
            minor = (a[..., rows[0], cols[0]] * a[..., rows[1], cols[1]]
                     - a[..., rows[0], cols[1]] * a[..., rows[1], cols[0]])
            adjugate[..., i, j] = minor if (i + j) % 2 == 0 else -minor
    determinant = np.einsum("...i,...i->...", a[..., 0, :], adjugate[..., :, 0])
    inverse_linear = adjugate / determinant[..., None, None]
    result = np.zeros(matrices.shape)
    result[..., :3, :3] = inverse_linear
    result[..., :3, 3] = -(inverse_linear @ matrices[..., :3, 3:4])[..., 0]
    result[..., 3, 3] = 1.0
    return result


def inverse_similarity(matrices: np.ndarray) -> np.ndarray:
    """Inverses of (..., 4, 4) rigid transforms with uniform scale (rotation x scale).

    ``inv([sR, t]) = [R^T / s, -R^T t / s]``: exact for the transforms of rigs with
    uniform object or bone scale, and much cheaper than a general inverse.
    """
    matrices = np.asarray(matrices, dtype=float)
    linear = matrices[..., :3, :3]
    scale_squared = np.sum(linear[..., :, 0] ** 2, axis=-1)[..., None, None]
    inverse_linear = np.swapaxes(linear, -1, -2) / scale_squared
    result = np.zeros(matrices.shape)
    result[..., :3, :3] = inverse_linear
    result[..., :3, 3] = -(inverse_linear @ matrices[..., :3, 3:4])[..., 0]
    result[..., 3, 3] = 1.0
    return result


def local_basis_from_world(
    skeleton: Skeleton,
    world: np.ndarray,
    joints,
    object_matrix: np.ndarray | None = None,
) -> np.ndarray:
    """Bases ``(N, len(joints), 4, 4)`` that put ``joints`` at their ``world`` transforms.

    ``world`` (N, J, 4, 4) must hold the world transforms of the joints and of their
    parents: ``basis_j = (world_parent @ rest_local_j)^-1 @ world_j``. Transforms are
    taken to be rotations with uniform scale (see ``inverse_similarity``).
    """
    world = np.asarray(world, dtype=float)
    top = _object_matrix(object_matrix)
    result = []
    for joint in joints:
        index = skeleton.index(joint)
        parent = int(skeleton.parents[index])
        parent_world = top if parent < 0 else world[:, parent]
        frame = parent_world @ skeleton.rest_local[index]
        result.append(inverse_similarity(frame) @ world[:, index])
    return np.stack(result, axis=1)


# --------------------------------------------------------------------------------------
# Legs
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Leg:
    """One leg: joint indices (``toe`` None when the chain ends at the ankle), ``side``
    'L' or 'R', rest bone lengths (scene units) and ``leg_length = thigh + shin``."""

    hip: int
    knee: int
    ankle: int
    toe: int | None
    side: str
    thigh_length: float
    shin_length: float

    @property
    def leg_length(self) -> float:
        return self.thigh_length + self.shin_length

    @property
    def joints(self) -> tuple[int, ...]:
        """(hip, knee, ankle) plus the toe when there is one."""
        base = (self.hip, self.knee, self.ankle)
        return base if self.toe is None else base + (self.toe,)


_TOKENS = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|[0-9]+")


def _name_side(names: list[str]) -> int:
    """+1 if the names read left, -1 right, 0 unknown (for tie-breaks only).

    Names are split into words at separators and case changes: ``LeftUpLeg``,
    ``LHipJoint``, ``UpperLeg_L``, ``thigh.L`` all read left.
    """
    score = 0
    for name in names:
        words = {word.lower() for word in _TOKENS.findall(name)}
        score += int(bool(words & {"left", "l"})) - int(bool(words & {"right", "r"}))
    return int(np.sign(score))


def _as_poses(rest_world: np.ndarray) -> np.ndarray:
    poses = np.asarray(rest_world, dtype=float)
    if poses.ndim == 3:
        poses = poses[None]
    if poses.ndim != 4 or poses.shape[2:] != (4, 4):
        raise ValueError(f"rest_world must be (J, 4, 4) or (F, J, 4, 4), got {poses.shape}")
    return poses


def _leg_from_ankle(skeleton: Skeleton, ankle: int, positions: np.ndarray, stop: int):
    """(hip, knee, ankle, toe, thigh, shin) walking up from the ankle, or None.

    The knee is the nearest ancestor not sitting on the ankle, the hip the nearest
    ancestor of the knee not sitting on it; neither may pass above ``stop``.
    """
    scale = float(np.ptp(positions, axis=0).max()) or 1.0

    def distinct_parent(joint: int) -> int | None:
        parent = int(skeleton.parents[joint])
        while parent >= 0:
            if np.linalg.norm(positions[parent] - positions[joint]) > _ZERO_BONE * scale:
                return parent
            if parent == stop:
                return None
            parent = int(skeleton.parents[parent])
        return None

    knee = distinct_parent(ankle)
    if knee is None or knee == stop:
        return None
    hip = distinct_parent(knee)
    if hip is None or hip == stop:
        return None
    above = ancestors(skeleton, hip)
    if stop not in above:
        return None
    thigh = float(np.linalg.norm(positions[knee] - positions[hip]))
    shin = float(np.linalg.norm(positions[ankle] - positions[knee]))
    # Toe: follow the ankle's coincident joints, then take the lowest distinct child.
    foot = ankle
    toe = None
    frontier = [ankle]
    while frontier:
        joint = frontier.pop()
        for child in children(skeleton, joint):
            if np.linalg.norm(positions[child] - positions[foot]) <= _ZERO_BONE * scale:
                frontier.append(child)
            elif toe is None or positions[child, 2] < positions[toe, 2]:
                toe = child
    return hip, knee, ankle, toe, thigh, shin


def _auto_ankle(skeleton: Skeleton, leaf: int, motion: int, positions: np.ndarray):
    """Ankle of the chain motion..leaf: end of the longest consecutive thigh + shin pair."""
    path = chain(skeleton, motion, leaf)
    points = positions[path]
    lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
    if len(lengths) == 0:
        return None
    real = np.flatnonzero(lengths > _ZERO_BONE * max(float(lengths.max()), 1e-300))
    if len(real) < 2:
        return None
    pair = lengths[real[:-1]] + lengths[real[1:]]
    best = int(np.argmax(pair))
    shin_segment = int(real[best + 1])
    ankle_position = shin_segment + 1
    # The ankle is the last joint of the chain sitting on the shin's end.
    while ankle_position + 1 < len(path) and lengths[ankle_position] <= _ZERO_BONE * float(
        lengths.max()
    ):
        ankle_position += 1
    return path[ankle_position]


def _candidate_legs(skeleton: Skeleton, motion: int, positions: np.ndarray) -> dict:
    """Leaf -> leg tuple for every chain below ``motion`` that has a thigh and a shin."""
    below = descendants(skeleton, motion)
    candidates = {}
    for leaf in (j for j in below if not children(skeleton, j)):
        ankle = _auto_ankle(skeleton, leaf, motion, positions)
        if ankle is None:
            continue
        leg = _leg_from_ankle(skeleton, ankle, positions, motion)
        if leg is not None:
            candidates[leaf] = leg
    return candidates


def _pick(skeleton: Skeleton, ranked, count: int) -> list:
    """The first ``count`` legs of ``ranked`` (leaf, leg) on separate branches."""
    found: list = []
    for _leaf, leg in ranked:
        if len(found) == count:
            break
        hip = leg[0]
        if any(leg[2] == other[2] for other in found):
            continue
        if any(
            hip in ancestors(skeleton, other[0]) or other[0] in ancestors(skeleton, hip)
            for other in found
        ):
            continue
        found.append(leg)
    return found


def find_feet(
    skeleton: Skeleton,
    motion_joint: int | str,
    rest_world: np.ndarray | None = None,
    foot_names=None,
    poses: np.ndarray | None = None,
    count: int = 2,
) -> list[Leg]:
    """The legs below ``motion_joint``, left first.

    ``rest_world`` (J, 4, 4): world transforms of the rest pose (default ``rest_pose``
    with an identity object matrix; pass the Z-up one). ``poses`` (F, J, 4, 4),
    optional: world transforms of a few frames of the motion, whose median heights
    then rank the chains (better when the rest pose is not a standing pose).

    The legs are the ``count`` chains, on separate branches, whose lowest ends are
    lowest. When they do not end at least half a leg below the motion joint (a rest
    pose with the legs spread sideways, as in the Bandai files) the chains with the
    longest thigh + shin are taken instead. ``foot_names`` (ankle joints, names or
    indices) overrides the search.

    ``side``: the knee and ankle positions along the motion joint's local X axis in the
    rest pose (left is +X in BVH and Blender rigs); on a tie, along the left of the
    toes' facing (up x forward); on a tie again, the names.
    """
    motion = skeleton.index(motion_joint)
    rest = _as_poses(rest_pose(skeleton) if rest_world is None else rest_world)
    frames = rest if poses is None else _as_poses(poses)
    for name, array in (("rest_world", rest), ("poses", frames)):
        if array.shape[1] != skeleton.joint_count:
            raise ValueError(
                f"{name} has {array.shape[1]} joints, the skeleton {skeleton.joint_count}"
            )
    positions = rest[0, :, :3, 3]
    below = set(descendants(skeleton, motion))
    if foot_names is not None:
        found = []
        for name in foot_names:
            ankle = skeleton.index(name)
            if ankle not in below:
                raise ValueError(f"{skeleton.names[ankle]!r} is not below the motion joint")
            leg = _leg_from_ankle(skeleton, ankle, positions, motion)
            if leg is None:
                raise ValueError(
                    f"{skeleton.names[ankle]!r} has no hip and knee above it below the motion "
                    "joint: name the ankle (foot) joints"
                )
            found.append(leg)
        return _label_sides(skeleton, motion, rest[0], frames, found)
    candidates = _candidate_legs(skeleton, motion, positions)
    height = np.median(frames[:, :, 2, 3] - frames[:, motion : motion + 1, 2, 3], axis=0)
    lowest = _pick(
        skeleton, sorted(candidates.items(), key=lambda item: (height[item[0]], item[0])), count
    )
    hanging = all(
        height[leaf] < -0.5 * (leg[4] + leg[5])
        for leaf, leg in candidates.items()
        if any(leg is chosen for chosen in lowest)
    )
    found = lowest
    if not lowest or not hanging:
        found = _pick(
            skeleton,
            sorted(candidates.items(), key=lambda item: (-(item[1][4] + item[1][5]), item[0])),
            count,
        )
    if not found:
        raise ValueError(
            "no legs found below the motion joint (no chain with a thigh and a shin): "
            "name the ankle joints"
        )
    return _label_sides(skeleton, motion, rest[0], frames, found)


def _lateral_offsets(found, poses: np.ndarray, origin: np.ndarray, lateral: np.ndarray):
    """Median offset of each leg's knee-ankle midpoint along ``lateral`` (F, 3)."""
    norm = np.linalg.norm(lateral, axis=1, keepdims=True)
    valid = norm[:, 0] > 1e-9
    if not valid.any():
        return None
    lateral = lateral[valid] / norm[valid]
    offsets = []
    for leg in found:
        middle = 0.5 * (poses[valid, leg[1], :3, 3] + poses[valid, leg[2], :3, 3])
        offsets.append(float(np.median(np.sum((middle - origin[valid]) * lateral, axis=1))))
    return np.array(offsets)


def _facing_left(found, poses: np.ndarray) -> np.ndarray:
    """Per pose, the horizontal left of the feet's facing (up x mean ankle->toe)."""
    forward = np.zeros((len(poses), 3))
    for leg in found:
        if leg[3] is not None:
            step = poses[:, leg[3], :3, 3] - poses[:, leg[2], :3, 3]
            step[:, 2] = 0.0
            length = np.linalg.norm(step, axis=1, keepdims=True)
            forward += step / np.maximum(length, 1e-300)
    return np.stack((-forward[:, 1], forward[:, 0], np.zeros(len(poses))), axis=1)


def _label_sides(
    skeleton: Skeleton, motion: int, rest: np.ndarray, poses: np.ndarray, found
) -> list[Leg]:
    sides: list[int] = [0] * len(found)
    lengths = [leg[4] + leg[5] for leg in found]
    tie = _SIDE_TIE * float(np.mean(lengths))
    attempts = (
        (rest[None], rest[None, motion, :3, 3], rest[None, motion, :3, 0]),
        (poses, poses[:, motion, :3, 3], _facing_left(found, poses)),
    )
    for frames, origin, lateral in attempts:
        offsets = _lateral_offsets(found, frames, origin, lateral)
        if offsets is None:
            continue
        if len(found) == 1:
            if abs(offsets[0]) > tie:
                sides = [int(np.sign(offsets[0]))]
                break
            continue
        centre = float(np.median(offsets))
        spread = offsets - centre
        if np.all(np.abs(spread) > tie / 2) or (
            len(found) == 2 and abs(offsets[0] - offsets[1]) > tie
        ):
            sides = [int(np.sign(value)) for value in spread]
            break
    if not all(sides):
        named = [_name_side([skeleton.names[j] for j in leg[:3]]) for leg in found]
        if len(found) != 2 or named[0] * named[1] < 0 or len(found) == 1:
            sides = [
                side or name or (1 if index == 0 else -1)
                for index, (side, name) in enumerate(zip(sides, named))
            ]
        else:
            sides = [1, -1]
    legs = [
        Leg(hip, knee, ankle, toe, "L" if side > 0 else "R", thigh, shin)
        for (hip, knee, ankle, toe, thigh, shin), side in zip(found, sides)
    ]
    return sorted(legs, key=lambda leg: (leg.side != "L", leg.ankle))
