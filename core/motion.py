"""A whole clip as arrays: the input and output of loop finding, cycling and retiming.

``Motion`` holds the skeleton, the local bases of every frame (``core.skeleton``
conventions: ``world_j = world_parent @ rest_local_j @ basis_j``), the object matrix,
the motion joint (the one ``core.solve`` moves), the frame rate, the legs and the foot
contacts of each leg. Bones carry no scale; the object matrix may carry a uniform one.
World up is +Z.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from . import bvh
from . import contacts as contacts_module
from .foot_lock import detect_leg_contacts
from .rotations import quat_from_linear, quat_from_matrix
from .skeleton import Leg, Skeleton, descendants, find_feet, forward_kinematics, rest_pose
from .track import RootTrack


@dataclass(frozen=True, eq=False)
class Motion:
    """A clip. ``basis`` (N, J, 4, 4); ``object_matrix`` (4, 4); ``fps`` frames per
    second; ``legs`` as ``core.skeleton.find_feet`` gives them; ``contacts`` one (K, 2)
    int array of inclusive (start, end) frame intervals per leg; ``world`` (N, J, 4, 4)
    the world transforms (computed when not given)."""

    skeleton: Skeleton
    basis: np.ndarray
    object_matrix: np.ndarray
    motion_joint: int
    fps: float
    legs: tuple[Leg, ...]
    contacts: tuple[np.ndarray, ...]
    world: np.ndarray | None = None

    def __post_init__(self) -> None:
        basis = np.asarray(self.basis, dtype=float)
        count = len(basis)
        if basis.ndim != 4 or basis.shape[1:] != (self.skeleton.joint_count, 4, 4):
            raise ValueError(
                f"basis must be (N, {self.skeleton.joint_count}, 4, 4), got {basis.shape}"
            )
        if count < 3:
            raise ValueError(f"the clip has {count} frame(s): at least 3 are needed")
        if not self.fps > 0.0:
            raise ValueError(f"fps must be positive, got {self.fps}")
        top = np.asarray(self.object_matrix, dtype=float)
        if top.shape != (4, 4):
            raise ValueError(f"object_matrix must be (4, 4), got {top.shape}")
        if len(self.contacts) != len(self.legs):
            raise ValueError(f"{len(self.contacts)} contact lists for {len(self.legs)} legs")
        runs = tuple(
            contacts_module.intervals_of(
                contacts_module.mask_of(np.asarray(c, dtype=np.int64).reshape(-1, 2), count)
            )
            for c in self.contacts
        )
        world = self.world
        if world is None:
            world = forward_kinematics(self.skeleton, basis, top)
        object.__setattr__(self, "basis", basis)
        object.__setattr__(self, "object_matrix", top)
        object.__setattr__(self, "motion_joint", self.skeleton.index(self.motion_joint))
        object.__setattr__(self, "fps", float(self.fps))
        object.__setattr__(self, "legs", tuple(self.legs))
        object.__setattr__(self, "contacts", runs)
        object.__setattr__(self, "world", np.asarray(world, dtype=float))

    @classmethod
    def from_basis(
        cls,
        skeleton: Skeleton,
        basis: np.ndarray,
        object_matrix: np.ndarray | None,
        motion_joint: int | str,
        fps: float,
        legs=None,
        contacts=None,
    ) -> Motion:
        """A ``Motion`` whose legs (``find_feet``) and contacts
        (``foot_lock.detect_leg_contacts``) are found when not given."""

        top = np.eye(4) if object_matrix is None else np.asarray(object_matrix, dtype=float)
        basis = np.asarray(basis, dtype=float)
        world = forward_kinematics(skeleton, basis, top)
        motion = skeleton.index(motion_joint)
        if legs is None:
            sample = world[:: max(1, len(world) // 64)]
            legs = find_feet(skeleton, motion, rest_pose(skeleton, top), poses=sample)
        if contacts is None:
            contacts = [c.intervals for c in detect_leg_contacts(legs, world, fps)]
        return cls(skeleton, basis, top, motion, fps, tuple(legs), tuple(contacts), world)

    @classmethod
    def from_bvh(cls, clip, metres_per_unit: float = 1.0, skip_tpose: bool = True) -> Motion:
        """A ``core.bvh.BvhClip`` in Blender's Z-up world, ``metres_per_unit`` scaled (the
        object matrix ``bvh.bvh_object_matrix``); the motion joint found from the
        data (``bvh.motion_joint``); leading T-pose frames dropped unless ``skip_tpose``
        is False."""
        skeleton, basis = bvh.from_bvh(clip)
        first = bvh.leading_tpose_frames(clip) if skip_tpose else 0
        return cls.from_basis(skeleton, basis[first:], bvh.bvh_object_matrix(metres_per_unit),
                              bvh.motion_joint(clip), clip.fps)

    def __len__(self) -> int:
        return len(self.basis)

    @property
    def leg_length(self) -> float:
        """Mean hip-to-ankle length of the legs, world units (the legs are found on the
        world rest pose, object scale included, as ``core.foot_lock`` expects)."""
        if not self.legs:
            raise ValueError("the clip has no legs: a loop needs foot contacts")
        return float(np.mean([leg.leg_length for leg in self.legs]))

    @property
    def body_joints(self) -> np.ndarray:
        """The motion joint and every joint below it (the moving body), indices."""
        below = descendants(self.skeleton, self.motion_joint)
        return np.array([self.motion_joint, *below], dtype=np.intp)

    @cached_property
    def body_positions(self) -> np.ndarray:
        """(N, B, 3) world positions of ``body_joints``."""
        return self.world[:, self.body_joints][:, :, :3, 3]

    def basis_quaternions(self, rows: np.ndarray) -> np.ndarray:
        """(K, J, 4) the rotations of ``basis[rows]`` (K,) as unit quaternions
        (``quat_from_matrix`` of each matrix on its own), for ``core.retime``'s slerps:
        each frame converted once, when first asked for (a drag plays a window of one
        build again and again; the whole clip converts as it plays)."""
        store = self.__dict__.get("_quaternions")
        if store is None:
            store = (np.empty(self.basis.shape[:2] + (4,)), np.zeros(len(self), dtype=bool))
            self.__dict__["_quaternions"] = store  # frozen: set as cached_property does
        quaternions, known = store
        rows = np.asarray(rows, dtype=np.intp)
        missing = np.unique(rows[~known[rows]])
        if len(missing):
            quaternions[missing] = quat_from_matrix(self.basis[missing, :, :3, :3])
            known[missing] = True
        return quaternions[rows]

    def contact_masks(self) -> np.ndarray:
        """(L, N) bool: each leg's contacts as a per-frame mask."""
        return np.array([contacts_module.mask_of(c, len(self)) for c in self.contacts])

    def root_track(self) -> RootTrack:
        """The motion joint's world track (frames 0..N-1) for ``core.fit`` and ``bind``:
        made once (the motion does not change; do not modify its arrays)."""
        return self._root_track

    @cached_property
    def _root_track(self) -> RootTrack:
        root = self.world[:, self.motion_joint]
        return RootTrack(
            np.arange(len(self), dtype=float), root[:, :3, 3], quat_from_linear(root[:, :3, :3])
        )

    def parent_frames(self) -> np.ndarray:
        """(N, 4, 4) ``world_parent @ rest_local`` of the motion joint: its world is
        ``parent_frames() @ basis[:, motion_joint]``."""
        parent = int(self.skeleton.parents[self.motion_joint])
        rest = self.skeleton.rest_local[self.motion_joint]
        if parent < 0:
            return np.broadcast_to(self.object_matrix @ rest, (len(self), 4, 4))
        return self.world[:, parent] @ rest
