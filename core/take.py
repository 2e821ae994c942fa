"""A BVH take as Blender's importer and Fit Path see it, without Blender.

Blender's world: Z up, metres (``core.bvh.bvh_object_matrix(scale)``: Blender (x, y, z) =
BVH (x, -z, y) times the scale), the clip keyed on frames 1..N at the scene's frame rate
(``core.units``), joints named as the importer names its bones. The motion joint and a
leading T-pose are found by the rules ``blender.io`` applies to the imported F-curves,
here on the file's own channels (exact, where Blender's keys are float32).

Transforms follow ``core.skeleton``: ``rest_local = T(offset)`` in file units and
``basis = T(position channels - offset) R(rotation channels)``, world = ``object_matrix @``
the chain's ``rest_local @ basis``. Only the joints asked for (and their ancestors) are
evaluated, on the frames asked for: a 100,000-frame take never holds every joint's
matrices at once.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import bvh
from .curves import BezierCurve, NurbsCurve, PolyCurve
from .rotations import quat_multiply, quat_to_matrix
from .skeleton import Skeleton, closure
from .units import guess_scale, scene_fps

MOTION_THRESHOLD = 1e-4  # of the skeleton's size: a motion joint moves more than this
MAX_NAME_BYTES = 63  # Blender cuts longer bone names


def blender_name(name: str) -> str:
    """The name Blender's importer gives a joint: its words joined by ``_``, cut at 63
    bytes of UTF-8 (never inside a character)."""
    joined = "_".join(name.split())
    return joined.encode("utf-8")[:MAX_NAME_BYTES].decode("utf-8", errors="ignore")


def stored_parameter_frames(parameter_frames):
    """An adaptive fit's parameter frames (``core.adaptive_knots``) as the binding's
    settings hold them: float32 (None stays None: uniform knots)."""
    if parameter_frames is None:
        return None
    return np.asarray(parameter_frames, dtype=np.float32).astype(float)


def stored_curve(curve):
    """``curve`` as a Blender curve holds it: coordinates and weights in float32 (Fit
    Path binds the stored curve, and a path file's curve is read into one). Any curve
    type (NURBS, Bezier, Poly), its flags (cyclic, endpoint, Bezier knots) kept."""
    def single(values):
        return np.asarray(values, dtype=np.float32).astype(float)

    if isinstance(curve, BezierCurve):
        return BezierCurve(single(curve.co), single(curve.left), single(curve.right),
                           cyclic=curve.cyclic)
    if isinstance(curve, PolyCurve):
        return PolyCurve(single(curve.points), cyclic=curve.cyclic)
    return NurbsCurve(single(curve.points), order=curve.order, weights=single(curve.weights),
                      endpoint=curve.endpoint, cyclic=curve.cyclic, bezier=curve.bezier)


@dataclass(frozen=True)
class Take:
    """One BVH clip in Blender's world. ``names`` are Blender's bone names (joint j is
    bone j); ``skeleton`` the whole rig under them; ``frames`` (N,) the key frames 1..N;
    ``fps`` the scene's frame rate; ``scale`` metres per file unit."""

    clip: bvh.BvhClip
    scale: float
    names: tuple[str, ...]
    skeleton: Skeleton
    object_matrix: np.ndarray
    fps: float
    frames: np.ndarray
    _rotations: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def of(cls, clip: bvh.BvhClip, scale: float = 0.0) -> Take:
        """``clip`` at ``scale`` metres per unit (0: guessed, as the importer's caller
        does). Raises ValueError when Blender's names of two joints would be one."""
        if scale <= 0.0:
            scale, _unit = guess_scale(clip.skeleton)
        names = tuple(blender_name(name) for name in clip.skeleton.names)
        if len(set(names)) != len(names):
            raise ValueError("two joints have one name in Blender (spaces become _, names "
                             "are cut at 63 bytes)")
        offsets = clip.skeleton.offsets
        rest = np.broadcast_to(np.eye(4), (len(offsets), 4, 4)).copy()
        rest[:, :3, 3] = offsets
        skeleton = Skeleton(names, clip.skeleton.parents, rest)
        frames = np.arange(1, clip.num_frames + 1, dtype=float)
        return cls(clip, float(scale), names, skeleton, bvh.bvh_object_matrix(scale),
                   scene_fps(clip.frame_time), frames)

    @property
    def frame_count(self) -> int:
        return self.clip.num_frames

    def index(self, name: str) -> int:
        """Joint index of a Blender bone name (KeyError if there is none)."""
        return self.skeleton.index(name)

    def rotations(self, joint: int, rows=slice(None)) -> np.ndarray:
        """Local rotations (M, 3, 3) of ``joint`` on frames ``rows``: the product of its
        rotation channels in listed order (kept per joint when asked for most frames)."""
        if joint not in self._rotations:
            motion = self.clip.motion[rows]
            if 2 * len(motion) < self.frame_count:  # a few frames: those alone
                return self._channel_rotations(joint, motion)
            self._rotations[joint] = self._channel_rotations(joint, self.clip.motion)
        return self._rotations[joint][rows]

    def _channel_rotations(self, joint: int, motion: np.ndarray) -> np.ndarray:
        """The product of the channels' half-angle quaternions, then one matrix a frame
        (elementwise: cheaper than chained batched 3x3 products)."""
        turn = np.zeros((len(motion), 4))
        turn[:, 0] = 1.0
        for axis, column in self.clip.skeleton.rotation_columns(joint):
            half = np.radians(motion[:, column]) * 0.5
            factor = np.zeros((len(motion), 4))
            factor[:, 0] = np.cos(half)
            factor[:, 1 + axis] = np.sin(half)
            turn = quat_multiply(turn, factor)
        return quat_to_matrix(turn)

    def basis(self, joint: int, rows=slice(None)) -> np.ndarray:
        """Bases (M, 4, 4) of ``joint`` on frames ``rows``: ``T(position channels -
        offset) R``."""
        motion = self.clip.motion[rows]
        result = np.zeros((len(motion), 4, 4))
        result[:, :3, :3] = self.rotations(joint, rows)
        result[:, 3, 3] = 1.0
        offset = self.clip.skeleton.offsets[joint]
        for axis, column in self.clip.skeleton.position_columns(joint):
            result[:, axis, 3] = motion[:, column] - offset[axis]
        return result

    def world(self, joints, rows=slice(None)) -> dict[int, np.ndarray]:
        """World transforms ``{joint: (M, 4, 4)}`` of ``joints`` and their ancestors on
        frames ``rows`` (they carry the object's scale)."""
        world: dict[int, np.ndarray] = {}
        for joint in closure(self.skeleton, joints):
            parent = int(self.skeleton.parents[joint])
            frame = self.object_matrix if parent < 0 else world[parent]
            world[joint] = frame @ (self.skeleton.rest_local[joint] @ self.basis(joint, rows))
        return world

    def size(self) -> float:
        """Largest extent of the rest pose, joints and End Sites, metres (the armature's
        dimensions, which scale the motion joint's threshold)."""
        rest = self.clip.skeleton.rest_positions()
        ends = [rest[j] + offset for j, offset in self.clip.skeleton.end_sites.items()]
        points = np.vstack([rest] + [np.asarray(ends).reshape(-1, 3)])
        return float(np.ptp(points, axis=0).max()) * self.scale

    def motion_joint(self) -> int | None:
        """The topmost joint (breadth first) whose position channels move by more than
        ``MOTION_THRESHOLD`` of the skeleton's size, or None (``io.find_motion_bone``).

        Blender measures the spread per bone-space location channel against the
        armature's dimensions; here it is per file axis against the rest pose's extent,
        so the two can differ only for a joint that moves less than a millimetre or so.
        """
        skeleton = self.clip.skeleton
        threshold = MOTION_THRESHOLD * (self.size() or 1.0)
        if self.frame_count < 2:
            return None
        for joint in sorted(range(skeleton.num_joints), key=lambda j: (skeleton.depths[j], j)):
            columns = [column for _axis, column in skeleton.position_columns(joint)]
            if columns and np.ptp(self.clip.motion[:, columns], axis=0).max() * self.scale \
                    > threshold:
                return joint
        return None

    def leading_rest_frames(self, joint: int) -> int:
        """1 when the first frame is a T-pose, else 0 (``io.leading_rest_frames``): the
        motion joint unrotated there, and its rotation jumping to frame 2 far more than it
        ever changes between later frames."""
        if self.frame_count < 4:
            return 0
        rotation = self.rotations(joint)
        if not np.allclose(rotation[0], np.eye(3), atol=1e-5):
            return 0
        cosine = (np.einsum("nij,nij->n", rotation[1:], rotation[:-1]) - 1) / 2
        change = np.arccos(np.clip(cosine, -1.0, 1.0))
        typical = np.percentile(change[1:], 95)
        return int(change[0] > max(5.0 * typical, np.radians(2.0)))

    def part(self, joints) -> tuple[Skeleton, list[int]]:
        """The skeleton of ``joints`` and their ancestors alone, and its joints' indices
        in the take (for the foot lock, which needs the legs' chains only)."""
        kept = closure(self.skeleton, joints)
        index = {joint: k for k, joint in enumerate(kept)}
        parents = [index.get(int(self.skeleton.parents[j]), -1) for j in kept]
        return Skeleton(tuple(self.names[j] for j in kept), np.array(parents),
                        self.skeleton.rest_local[kept]), kept
