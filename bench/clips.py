"""The shared real clips as root tracks in Blender's frame: Z-up, metres.

* Read with ``core.bvh``; the motion joint is found from the data (``motion_joint``:
  ``Hips`` in every file, under the static ``joint_Root`` in the Bandai ones); leading
  T-pose frames (``leading_tpose_frames``) are dropped.
* Axes: BVH is +Y up, so a BVH point (x, y, z) becomes (x, -z, y) and a rotation R
  becomes C R C^T with C that axis map.
* Units: CMU files (``cmu_*``) are 0.056444 m per unit and Bandai files (``bandai*``)
  centimetres, as the clips' README says. Any other file is scaled so that its rest-pose
  hip height is 0.93 m (the value of both families here).
* Leg length: the rest pose's height of the motion joint above its lowest joint or End
  Site (the hip height), in metres; every threshold that is a length is a fraction of it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core import bvh
from core.rotations import quat_from_matrix
from core.track import RootTrack

REPO = Path(__file__).resolve().parent.parent
DEFAULT_DIR = Path(os.environ.get("MOCAP_PATH_SHARED_MOCAP", REPO.parent / "shared" / "mocap"))
CMU_METRES_PER_UNIT = 0.056444
BANDAI_METRES_PER_UNIT = 0.01
FALLBACK_HIP_HEIGHT_M = 0.93
# BVH (+Y up) to Blender (+Z up): (x, y, z) -> (x, -z, y).
TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

QUICK_CLIPS = (
    "cmu_02_01_walk_straight.bvh",
    "bandai2_walk_turn_left_normal_007.bvh",
    "cmu_131_02_start_walk_stop.bvh",
)


@dataclass
class Clip:
    """One clip's motion-joint track and what the metrics need to know about it."""

    name: str
    track: RootTrack
    fps: float
    leg_length: float
    metres_per_unit: float
    scale_source: str
    dropped_tpose: int
    joint: str
    bvh_clip: bvh.BvhClip
    world: np.ndarray  # (N, J, 4, 4) BVH-space world transforms, T-pose frames dropped

    @property
    def short(self) -> str:
        return self.name.removesuffix(".bvh")

    def joint_positions_m(self) -> np.ndarray:
        """(N, J, 3) world joint positions, Z-up metres (T-pose frames dropped)."""
        return (self.world[..., :3, 3] @ TO_Z_UP.T) * self.metres_per_unit


def _hip_height(skeleton: bvh.BvhSkeleton, joint: int) -> float:
    rest = skeleton.rest_positions()
    heights = [rest[:, 1]] + [
        np.array([rest[j, 1] + off[1]]) for j, off in skeleton.end_sites.items()
    ]
    return float(rest[joint, 1] - np.concatenate(heights).min())


def metres_per_unit(name: str, skeleton: bvh.BvhSkeleton, joint: int) -> tuple[float, str]:
    lower = name.lower()
    if lower.startswith("cmu"):
        return CMU_METRES_PER_UNIT, "CMU 0.056444 m/unit"
    if lower.startswith("bandai"):
        return BANDAI_METRES_PER_UNIT, "Bandai cm"
    height = _hip_height(skeleton, joint)
    return FALLBACK_HIP_HEIGHT_M / height, f"hip height = {FALLBACK_HIP_HEIGHT_M} m"


def load(path: Path) -> Clip:
    return from_bvh(path.name, bvh.parse_bvh(path))


def from_bvh(name: str, clip: bvh.BvhClip, scale: float | None = None) -> Clip:
    """A parsed clip named ``name``; ``scale`` (metres per unit) or the rule by name."""
    joint = bvh.motion_joint(clip)
    drop = bvh.leading_tpose_frames(clip)
    world = bvh.forward_kinematics(clip)[drop:]
    if scale is None:
        scale, source = metres_per_unit(name, clip.skeleton, joint)
    else:
        source = f"{scale:g} m/unit"
    positions = (world[:, joint, :3, 3] @ TO_Z_UP.T) * scale
    rotations = TO_Z_UP @ world[:, joint, :3, :3] @ TO_Z_UP.T
    count = len(positions)
    track = RootTrack(np.arange(count, dtype=float), positions, quat_from_matrix(rotations))
    return Clip(
        name=name,
        track=track,
        fps=clip.fps,
        leg_length=_hip_height(clip.skeleton, joint) * scale,
        metres_per_unit=scale,
        scale_source=source,
        dropped_tpose=drop,
        joint=clip.skeleton.names[joint],
        bvh_clip=clip,
        world=world,
    )


def generated_walks(quick: bool = False) -> list[Clip]:
    """Walks not in ``../shared``, made by ``core.sample_clip`` (seed 0, 30 fps): the
    sample walk (2.5 s of walking each side of a 1.2 s stop) and, unless ``quick``, a 6 s
    one (6 s each side): the issues' targets are measured on clips outside the shared
    set too."""
    from core.sample_clip import make_walk_clip

    walks = [from_bvh("generated walk (2.5 s, stop, 2.5 s)", make_walk_clip(), scale=0.01)]
    if not quick:
        walks.append(from_bvh("generated walk (6 s, stop, 6 s)",
                              make_walk_clip(walk_seconds=6.0), scale=0.01))
    return walks


def available(quick: bool, folder: Path = DEFAULT_DIR) -> tuple[list[Path], str | None]:
    """Clip files to use, and a note when some or all are missing."""
    if not folder.is_dir():
        return [], f"shared clips not found at {folder}: quality section skipped"
    paths = sorted(folder.glob("*.bvh"))
    if quick:
        wanted = [folder / name for name in QUICK_CLIPS]
        missing = [p.name for p in wanted if not p.is_file()]
        paths = [p for p in wanted if p.is_file()]
        if missing:
            return paths, f"missing quick clips: {', '.join(missing)}"
    if not paths:
        return [], f"no .bvh files in {folder}: quality section skipped"
    return paths, None
