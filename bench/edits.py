"""Everyday edits of a fitted path and the one-frame jump they cause.

* **Edits** (``EDITS``): functions of the control points (K, 3) and the leg length
  returning edited points: scale the path about its first point, bend it 90°, drag one
  control point or the end point sideways, turn or move the whole path (rigid).
* **One-frame ratio** (``one_frame_ratio``): for every joint at or below the motion
  joint, its largest world move between two frames on the re-solved motion over its
  largest move in the source; the worst joint counts. A joint that barely moves in the
  source (a planted foot, a clip that stands) is measured against a floor of
  ``STILL_SPEED`` leg lengths a second instead of its own near-zero move. The bones
  below the motion joint keep their source poses: the re-solved root carries them.
  TIME progress changes the speed with the path's own stretch by definition, so its
  steps are also taken over that speed-up (``stretch``, frame by frame).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from bench import clips as clip_io
from core.bvh import BvhSkeleton
from core.rotations import quat_to_matrix

STILL_SPEED = 0.1  # leg lengths per second: the least "largest move" a joint is measured by
DRAG = 2.0  # leg lengths a dragged point moves


def _rotate(points: np.ndarray, pivot: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return (points - pivot) @ rotation.T + pivot


def _sideways(points: np.ndarray) -> np.ndarray:
    """Unit horizontal vector (3,) left of the chord from the first to the last point."""
    chord = points[-1] - points[0]
    norm = float(np.hypot(chord[0], chord[1]))
    if norm == 0.0:
        return np.array([0.0, 1.0, 0.0])
    return np.array([-chord[1], chord[0], 0.0]) / norm


def scale_about_first(factor: float) -> Callable[[np.ndarray, float], np.ndarray]:
    def edit(points: np.ndarray, leg: float) -> np.ndarray:
        scaled = points[0] + factor * (points - points[0])
        scaled[:, 2] = points[:, 2]
        return scaled

    return edit


def bend(points: np.ndarray, leg: float, angle: float = np.pi / 2) -> np.ndarray:
    """The control points after the middle one rotated by ``angle`` (left) about it."""
    points = np.array(points, dtype=float)
    pivot = (len(points) - 1) // 2
    points[pivot + 1:] = _rotate(points[pivot + 1:], points[pivot], angle)
    return points


def drag(index: int, leg_lengths: float = DRAG) -> Callable[[np.ndarray, float], np.ndarray]:
    """Control point ``index`` (negative from the end) moved sideways by leg lengths."""

    def edit(points: np.ndarray, leg: float) -> np.ndarray:
        moved = np.array(points, dtype=float)
        moved[index] += leg_lengths * leg * _sideways(points)
        return moved

    return edit


def turn_whole(points: np.ndarray, leg: float) -> np.ndarray:
    return _rotate(np.array(points, dtype=float), points[0], np.radians(30.0))


def move_whole(points: np.ndarray, leg: float) -> np.ndarray:
    return np.array(points, dtype=float) + np.array([2.0 * leg, -1.0 * leg, 0.0])


def _drag_middle(points: np.ndarray, leg: float) -> np.ndarray:
    return drag(len(points) // 2)(points, leg)


EDITS: dict[str, Callable[[np.ndarray, float], np.ndarray]] = {
    "scale 0.6": scale_about_first(0.6),
    "scale 1.7": scale_about_first(1.7),
    "bend 90°": bend,
    "drag middle point": _drag_middle,
    "drag end point": drag(-1),
    "turn whole": turn_whole,
    "move whole": move_whole,
}
RIGID_EDITS = ("turn whole", "move whole")


def below(skeleton: BvhSkeleton, joint: int) -> np.ndarray:
    """Indices of ``joint`` and every joint under it."""
    inside = np.zeros(len(skeleton.parents), dtype=bool)
    inside[joint] = True
    for index in range(joint + 1, len(inside)):
        parent = skeleton.parents[index]
        inside[index] = parent >= 0 and inside[parent]
    return np.flatnonzero(inside)


@dataclass
class Body:
    """A clip's joints below its motion joint, Z-up metres, and what the ratio needs."""

    track: object  # core.track.RootTrack of the motion joint
    fps: float
    leg_length: float
    joints: np.ndarray  # (N, B, 3) source world positions
    offsets: np.ndarray  # (N, B, 3) the same, minus the motion joint, in its frame
    source_step: np.ndarray  # (B,) largest source move a frame, floored

    @classmethod
    def of(cls, clip: clip_io.Clip) -> Body:
        skeleton = clip.bvh_clip.skeleton
        motion = skeleton.names.index(clip.joint)
        joints = clip.joint_positions_m()[:, below(skeleton, motion)]
        root = clip.track.positions
        rotation = quat_to_matrix(clip.track.rotations)
        offsets = np.einsum("nji,nbj->nbi", rotation, joints - root[:, None])
        floor = STILL_SPEED * clip.leg_length / clip.fps
        return cls(clip.track, clip.fps, clip.leg_length, joints, offsets,
                   np.maximum(largest_steps(joints), floor))

    def moved(self, positions: np.ndarray, rotations: np.ndarray) -> np.ndarray:
        """(N, B, 3) joint positions with the motion joint at ``positions`` (N, 3),
        ``rotations`` (N, 4): the bones below carried rigidly."""
        rotation = quat_to_matrix(rotations)
        return positions[:, None] + np.einsum("nij,nbj->nbi", rotation, self.offsets)


def largest_steps(joints: np.ndarray) -> np.ndarray:
    """Largest move between two frames of each joint (B,), from (N, B, 3)."""
    step = np.diff(joints, axis=0)
    return np.sqrt(np.einsum("nbi,nbi->nb", step, step)).max(axis=0, initial=0.0)


@dataclass(frozen=True)
class Jump:
    """The worst one-frame ratio of a re-solve: ``ratio``, at ``joint`` (index among the
    body's joints) between frames ``frame`` and ``frame + 1``."""

    ratio: float
    joint: int
    frame: int


def one_frame_ratio(
    body: Body, positions: np.ndarray, rotations: np.ndarray,
    allowance: np.ndarray | None = None,
) -> Jump:
    """Largest one-frame move of each joint over the source's (floored); the worst.

    ``allowance`` (N - 1,), at least 1: how much faster each step may be by definition
    (TIME's ``stretch``); the steps are divided by it first."""
    joints = body.moved(positions, rotations)
    step = np.diff(joints, axis=0)
    step = np.sqrt(np.einsum("nbi,nbi->nb", step, step))
    if allowance is not None:
        step = step / allowance[:, None]
    ratio = step.max(axis=0) / body.source_step
    joint = int(np.argmax(ratio))
    return Jump(float(ratio[joint]), joint, int(np.argmax(step[:, joint])))


def stretch(original, edited, u: np.ndarray) -> np.ndarray:
    """How much faster TIME progress runs on ``edited`` at each step (N - 1,): the
    larger, over the step's two frames, of the horizontal path speed ``|dC'/du|`` over
    the original's (floored at a tenth of its median, where the path all but stops),
    at least 1."""
    before = np.linalg.norm(original.evaluate(u, derivatives=1)[1][:, :2], axis=1)
    after = np.linalg.norm(edited.evaluate(u, derivatives=1)[1][:, :2], axis=1)
    floor = 0.1 * float(np.median(before))
    ratio = after / np.maximum(before, floor) if floor > 0.0 else np.ones(len(u))
    return np.maximum(1.0, np.maximum(ratio[1:], ratio[:-1]))
