"""Lock Feet on a ``core.take.Take``: the legs, their contacts on the source and the lock
of a re-solved motion, as ``blender.feet`` and ``blender.bind`` do on an armature.

The legs are found on the whole rig (``core.skeleton.find_feet``, with 16 poses of the
frames searched), then everything runs on the part of the rig the lock reads: the motion
joint's ancestors and the legs' chains (the hips, knees, ankles and toes), so a long take
holds (frames, that part's joints, 4, 4) arrays, not the whole skeleton's.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import contacts as core_contacts
from . import foot_lock
from .skeleton import (
    Leg,
    Skeleton,
    find_feet,
    inverse_similarity,
    rest_pose,
)
from .take import Take


@dataclass(frozen=True)
class TakeLegs:
    """The legs of a take on frames ``rows``: ``skeleton`` the part of the rig the lock
    reads, ``joints`` each of its joints' index in the take, ``motion`` the motion joint
    and ``legs`` in that part's indices; ``basis`` and ``world`` (M, J', 4, 4) the
    source there, stored joint-major (``core.take_apply`` re-solves the motion joint's
    column of ``basis`` in place)."""

    skeleton: Skeleton
    joints: list[int]
    motion: int
    legs: list[Leg]
    rows: slice
    basis: np.ndarray
    world: np.ndarray

    def ankle_name(self, leg: Leg) -> str:
        return self.skeleton.names[leg.ankle]

    def take_joint(self, joint: int) -> int:
        return self.joints[joint]


def find_legs(take: Take, motion: int, rows: slice, foot_names=None) -> TakeLegs:
    """The legs below ``motion`` (or ending at the ankle bones ``foot_names``) and the
    source on frames ``rows``. ValueError when there are none."""
    count = len(take.frames[rows])
    sample = (rows.start or 0) + np.arange(count)[:: max(1, count // 16)]
    every = range(take.skeleton.joint_count)
    world = take.world(every, sample)
    poses = np.stack([world[j] for j in every], axis=1)
    legs = find_feet(take.skeleton, motion, rest_pose(take.skeleton, take.object_matrix),
                     foot_names=foot_names, poses=poses)
    wanted = [motion] + [joint for leg in legs for joint in leg.joints]
    skeleton, joints = take.part(wanted)
    index = {joint: k for k, joint in enumerate(joints)}
    part_legs = [replace(leg, hip=index[leg.hip], knee=index[leg.knee], ankle=index[leg.ankle],
                         toe=None if leg.toe is None else index[leg.toe]) for leg in legs]
    # joint-major storage: each joint's (M, 4, 4) block is contiguous, so FK reads it as is
    count = len(take.frames[rows])
    basis = np.empty((len(joints), count, 4, 4))
    for k, joint in enumerate(joints):
        basis[k] = take.basis(joint, rows)
    basis = basis.transpose(1, 0, 2, 3)
    source = joint_major_fk(skeleton, basis, take.object_matrix)
    return TakeLegs(skeleton, joints, index[motion], part_legs, rows, basis, source)


def joint_major_fk(skeleton: Skeleton, basis: np.ndarray, object_matrix) -> np.ndarray:
    """``forward_kinematics`` (M, J, 4, 4) of ``basis`` (M, J, 4, 4), stored joint-major
    (each joint's (M, 4, 4) block contiguous) and written in place, joint by joint."""
    count = len(basis)
    world = np.empty((skeleton.joint_count, count, 4, 4))
    for joint in range(skeleton.joint_count):
        parent = int(skeleton.parents[joint])
        if parent < 0:
            frame = np.asarray(object_matrix) @ skeleton.rest_local[joint]
        else:
            frame = (world[parent].reshape(-1, 4) @ skeleton.rest_local[joint]).reshape(
                count, 4, 4)
        np.matmul(frame, basis[:, joint], out=world[joint])
    return world.transpose(1, 0, 2, 3)


def detect(legs: TakeLegs, fps: float) -> list[np.ndarray]:
    """Contact intervals (K, 2) per leg, inclusive indices into ``legs.rows``."""
    return [result.intervals for result in
            foot_lock.detect_leg_contacts(legs.legs, legs.world, fps)]


def motion_basis(legs: TakeLegs, world: np.ndarray, object_matrix: np.ndarray) -> np.ndarray:
    """Bases (M, 4, 4) that put the motion joint at ``world`` (M, 4, 4) on ``legs.rows``,
    its parent keeping the source's pose."""
    parent = int(legs.skeleton.parents[legs.motion])
    top = object_matrix if parent < 0 else legs.world[:, parent]
    return inverse_similarity(top @ legs.skeleton.rest_local[legs.motion]) @ world


def lock(legs: TakeLegs, contacts, basis: np.ndarray, source_path: np.ndarray,
         edited_path: np.ndarray, fps: float, object_matrix: np.ndarray) -> dict:
    """``core.foot_lock`` on the re-solved ``basis`` (M, J', 4, 4): ``{take joint: (frame
    indices of the take, bases (K, 4, 4))}`` of every joint it changed."""
    plan = foot_lock.plan_foot_lock(legs.skeleton, legs.legs, legs.world, source_path,
                                    contacts, fps=fps, motion_joint=legs.motion)
    changes, _report = foot_lock.lock_feet_changes(plan, basis, edited_path, object_matrix)
    start = legs.rows.start or 0
    return {legs.joints[joint]: (start + frames, values)
            for joint, (frames, values) in changes.items() if len(frames)}


def slide(world: np.ndarray, leg: Leg, intervals, fps: float) -> dict:
    """Foot slide during ``intervals`` of one leg in ``world`` (M, J', 4, 4):
    ``core.contacts.foot_slide`` of its ankle and toe."""
    toe = None if leg.toe is None else world[:, leg.toe, :3, 3]
    mask = core_contacts.mask_of(intervals, len(world))
    return core_contacts.foot_slide(world[:, leg.ankle, :3, 3], mask, leg.leg_length, fps,
                                    toe_positions=toe)
