"""The motion bone's world track: the input every fit and solve starts from."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .rotations import quat_make_continuous, quat_normalize

UP = np.array([0.0, 0.0, 1.0])
JUMP_RATIO = 4.0  # a first step this many times the largest later one is not motion


_STILL = ("the motion bone never moves (all positions are equal): pick the bone that "
          "carries the root translation, or a clip that travels")


def _check_finite(name: str, array: np.ndarray, count: int) -> None:
    """A ValueError naming ``array``'s frames (of ``count``) with NaN or infinite values."""
    bad = ~np.all(np.isfinite(array.reshape(count, -1)), axis=1)
    if bad.any():
        raise ValueError(
            f"{name} contain NaN or infinite values at {int(bad.sum())} frame(s), "
            f"first at index {int(np.argmax(bad))}: fix or trim those frames"
        )


def _check_positions(positions: np.ndarray, count: int) -> None:
    """``RootTrack``'s checks of new positions (N, 3) for ``with_positions``: shape,
    finite, not all equal (the same messages)."""
    if positions.shape != (count, 3):
        raise ValueError(f"positions must be ({count}, 3), got {positions.shape}")
    _check_finite("positions", positions, count)
    if np.ptp(positions, axis=0).max() == 0.0:
        raise ValueError(_STILL)


@dataclass(frozen=True)
class RootTrack:
    """Per-frame world motion of the motion bone. World up is +Z (Blender).

    ``frames`` (N,) frame numbers (may be fractional), strictly increasing;
    ``positions`` (N, 3) scene units; ``rotations`` (N, 4) unit quaternions (w, x, y, z).
    """

    frames: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray

    def __post_init__(self) -> None:
        frames = np.asarray(self.frames, dtype=float).reshape(-1)
        positions = np.asarray(self.positions, dtype=float)
        rotations = np.asarray(self.rotations, dtype=float)
        count = len(frames)
        if count < 3:
            raise ValueError(
                f"the motion has {count} frame(s): a path needs at least 3 frames of motion"
            )
        if positions.shape != (count, 3):
            raise ValueError(f"positions must be ({count}, 3), got {positions.shape}")
        if rotations.shape != (count, 4):
            raise ValueError(f"rotations must be ({count}, 4) quaternions, got {rotations.shape}")
        for name, array in (("frames", frames), ("positions", positions), ("rotations", rotations)):
            _check_finite(name, array, count)
        if np.any(np.diff(frames) <= 0):
            raise ValueError("frame numbers must be strictly increasing")
        if np.ptp(positions, axis=0).max() == 0.0:
            raise ValueError(_STILL)
        object.__setattr__(self, "frames", frames)
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "rotations", quat_make_continuous(quat_normalize(rotations)))

    def __len__(self) -> int:
        return len(self.frames)

    def with_positions(self, positions: np.ndarray) -> RootTrack:
        """This track with ``positions`` (N, 3) in place of its own, checked as a new
        track's; its frames and rotations (checked, normalized and made continuous when it
        was made) kept: equal to ``RootTrack(frames, positions, rotations)`` of the arrays
        this track was made from, without normalizing them again (a Length: Curve drag
        stretches the travel of the same rotations on every step)."""
        positions = np.asarray(positions, dtype=float)
        _check_positions(positions, len(self.frames))
        track = object.__new__(RootTrack)
        object.__setattr__(track, "frames", self.frames)
        object.__setattr__(track, "positions", positions)
        object.__setattr__(track, "rotations", self.rotations)
        return track

    @property
    def time_parameter(self) -> np.ndarray:
        """Normalized time u_f = (f - f_0) / (f_last - f_0) in [0, 1], (N,)."""
        return (self.frames - self.frames[0]) / (self.frames[-1] - self.frames[0])

    def travel(self) -> float:
        """Summed frame-to-frame horizontal distance, scene units."""
        steps = np.diff(self.positions[:, :2], axis=0)
        return float(np.sqrt(np.einsum("ij,ij->i", steps, steps)).sum())

    def motion_start(self) -> int:
        """Index of the first frame of motion: 1 when frame 0 jumps, else 0.

        Some conversions put a T-pose frame first, at a root position of its own: it
        jumps when its step to frame 1 is more than ``JUMP_RATIO`` times the largest
        later step (a standing start, whose later steps are all zero, jumps with any move).
        """
        steps = np.diff(self.positions, axis=0)
        squared = np.einsum("ij,ij->i", steps, steps)
        return int(squared[0] > JUMP_RATIO**2 * squared[1:].max())

    def from_motion_start(self) -> RootTrack:
        """The track without a leading frame that jumps (itself when there is none)."""
        start = self.motion_start()
        return self.slice(start, len(self)) if start else self

    def slice(self, start: int, stop: int) -> RootTrack:
        """Frames with indices start..stop-1."""
        return RootTrack(
            self.frames[start:stop], self.positions[start:stop], self.rotations[start:stop]
        )
