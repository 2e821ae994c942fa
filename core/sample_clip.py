"""Procedural biped walk (BVH), generated in code: demo and test data, no outside files.

BVH Y-up, centimetres, +Z forward, the character's left on +X.  The clip walks
forward along +Z for about 2.5 s, slows to a real standing pause of about 1.2 s (both
feet planted, the root still apart from a little sway), then walks again for about
2.5 s.  Legs are solved with analytic two-bone IK so that during every plant the ankle
(LeftFoot / RightFoot) and the toe stay exactly at a fixed world position, with the
foot flat (ankle ``ANKLE_HEIGHT`` above the floor, toes near y = 0).  Gait: 1 s cycle,
duty factor 0.6, alternating feet.  Deterministic for a given seed.

Run ``python -m core.sample_clip OUT.bvh`` from the repository root to write it.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, replace

import numpy as np

from .bvh import (
    BvhClip,
    BvhSkeleton,
    axis_rotation_matrices,
    forward_kinematics,
    joint_rotation_matrices,
    make_clip,
    set_joint_rotations,
    write_bvh,
)
from .easing import smoothstep

__all__ = [
    "ANKLE_HEIGHT",
    "FOOT_JOINTS",
    "WalkSample",
    "walk_skeleton",
    "make_walk",
    "make_walk_clip",
    "make_u_turn_clip",
    "walk_contacts",
    "main",
]

ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
JOINT_CHANNELS = ("Zrotation", "Xrotation", "Yrotation")
FOOT_JOINTS = ("LeftFoot", "RightFoot")
ANKLE_HEIGHT = 8.0  # cm, ankle above the floor while the foot is planted flat

THIGH = 45.0  # cm, hip to knee
SHIN = 44.0  # cm, knee to ankle
HIP_DROP = 5.0  # cm, Hips to hip joint
HIP_HALF_WIDTH = 9.0  # cm
FOOT_HALF_WIDTH = 9.5  # cm, lateral ankle position of the plants
TOE_OFFSET = (0.0, -6.5, 13.0)  # ankle -> toe base, cm: toe base 1.5 cm above the floor
TOE_TIP = (0.0, 0.0, 6.0)
LEG_REACH = 0.993  # hip-to-ankle distance (of THIGH + SHIN) that sets the root height
MAX_REACH = 0.999  # the generator refuses to stretch a leg further

# (name, parent, offset cm, End Site offset or None)
_JOINTS: list[tuple[str, str | None, tuple[float, float, float], tuple | None]] = [
    ("Hips", None, (0.0, 0.0, 0.0), None),
    ("LeftUpLeg", "Hips", (HIP_HALF_WIDTH, -HIP_DROP, 0.0), None),
    ("LeftLeg", "LeftUpLeg", (0.0, -THIGH, 0.0), None),
    ("LeftFoot", "LeftLeg", (0.0, -SHIN, 0.0), None),
    ("LeftToeBase", "LeftFoot", TOE_OFFSET, TOE_TIP),
    ("RightUpLeg", "Hips", (-HIP_HALF_WIDTH, -HIP_DROP, 0.0), None),
    ("RightLeg", "RightUpLeg", (0.0, -THIGH, 0.0), None),
    ("RightFoot", "RightLeg", (0.0, -SHIN, 0.0), None),
    ("RightToeBase", "RightFoot", TOE_OFFSET, TOE_TIP),
    ("Spine", "Hips", (0.0, 10.0, 0.0), None),
    ("Chest", "Spine", (0.0, 15.0, 0.0), None),
    ("Neck", "Chest", (0.0, 22.0, 0.0), None),
    ("Head", "Neck", (0.0, 10.0, 0.0), (0.0, 18.0, 0.0)),
    ("LeftArm", "Chest", (17.0, 18.0, 0.0), None),
    ("LeftForeArm", "LeftArm", (0.0, -28.0, 0.0), None),
    ("LeftHand", "LeftForeArm", (0.0, -26.0, 0.0), (0.0, -18.0, 0.0)),
    ("RightArm", "Chest", (-17.0, 18.0, 0.0), None),
    ("RightForeArm", "RightArm", (0.0, -28.0, 0.0), None),
    ("RightHand", "RightForeArm", (0.0, -26.0, 0.0), (0.0, -18.0, 0.0)),
]


def walk_skeleton() -> BvhSkeleton:
    """The 19-joint biped: Hips ROOT (6 channels), other joints Zrotation Xrotation
    Yrotation; arms hang down in the rest pose.  Offsets in cm."""
    names = [j[0] for j in _JOINTS]
    parents = [names.index(p) if p is not None else -1 for _, p, _, _ in _JOINTS]
    return BvhSkeleton(
        names=names,
        parents=np.array(parents),
        offsets=np.array([j[2] for j in _JOINTS]),
        channels=[ROOT_CHANNELS if p is None else JOINT_CHANNELS for _, p, _, _ in _JOINTS],
        end_sites={i: np.array(j[3]) for i, j in enumerate(_JOINTS) if j[3] is not None},
    )


@dataclass(eq=False)
class WalkSample:
    """A generated walk with its ground truth.

    clip: the BvhClip.  contacts: foot joint name -> inclusive (start, end) frame
    intervals during which that foot (ankle and toe) is planted.  plants: foot name ->
    (K, 3) world ankle position of each contact (cm).  pause: inclusive (start, end)
    frames of the standing pause, both feet planted and the root at rest (sway only).
    walk_speed: cm/s of the steady walk.
    """

    clip: BvhClip
    contacts: dict[str, list[tuple[int, int]]]
    plants: dict[str, np.ndarray]
    pause: tuple[int, int]
    walk_speed: float


@dataclass(eq=False)
class _Plan:
    n_frames: int
    cycle: int
    half: int
    stance: int
    t_n: int  # frame the left foot lands for the last step before the pause
    t_stop: int  # root at rest from here ...
    t_go: int  # ... to here
    step: float  # cm
    speed: float  # cm per frame
    z0: float  # z of the stop position (root rest z)
    # foot name -> list of (first planted frame, last planted frame, ankle xyz)
    plants: dict[str, list[tuple[int, int, np.ndarray]]]


def _plan(seed: int, fps: float, walk_seconds: float, pause_seconds: float) -> _Plan:
    """Footstep timing and plant positions (frames, cm)."""
    rng = np.random.default_rng(seed)
    half = max(int(round(0.5 * fps)), 4)
    cycle = 2 * half
    stance = int(round(0.6 * cycle))
    tau = stance - 1  # root frames of travel during one stance
    t_n = cycle * max(1, int(round((walk_seconds * fps - tau) / cycle)))
    t_stop = t_n + tau
    t_go = t_stop + max(int(round(pause_seconds * fps)), 1)
    n_frames = t_go + int(round(walk_seconds * fps)) + 1
    step = 55.0 * (1.0 + 0.03 * rng.uniform(-1.0, 1.0))
    speed = step / half
    z0 = speed * tau / 2.0 + speed * t_n  # so that the root starts at z = 0

    def ankle(side: float, z: float) -> np.ndarray:
        x = side * FOOT_HALF_WIDTH + rng.uniform(-0.6, 0.6)
        return np.array([x, ANKLE_HEIGHT, z0 + z])

    left: list[tuple[int, int, np.ndarray]] = []
    right: list[tuple[int, int, np.ndarray]] = []
    # walk 1 (landing times counted back from t_n, until well before frame 0)
    k = 1
    while t_n - k * cycle + stance > -cycle:
        a = t_n - k * cycle
        left.append((a, a + stance - 1, ankle(1.0, -2 * k * step)))
        k += 1
    k = 0
    while t_n - half - k * cycle + stance > -cycle:
        a = t_n - half - k * cycle
        right.append((a, a + stance - 1, ankle(-1.0, -(2 * k + 1) * step)))
        k += 1
    # the stop: left lands at t_n, right lands beside it; both stay through the pause
    left.append((t_n, t_go + tau - half, ankle(1.0, 0.0)))
    right.append((t_n + half, t_go + tau, ankle(-1.0, 0.0)))
    # walk 2: left half step first, then regular steps
    k = 0
    while t_go + half + k * cycle < n_frames + cycle:
        a = t_go + half + k * cycle
        left.append((a, a + stance - 1, ankle(1.0, (2 * k + 1) * step)))
        k += 1
    k = 1
    while t_go + k * cycle < n_frames + cycle:
        a = t_go + k * cycle
        right.append((a, a + stance - 1, ankle(-1.0, 2 * k * step)))
        k += 1
    left.sort(key=lambda p: p[0])
    right.sort(key=lambda p: p[0])
    return _Plan(
        n_frames=n_frames,
        cycle=cycle,
        half=half,
        stance=stance,
        t_n=t_n,
        t_stop=t_stop,
        t_go=t_go,
        step=step,
        speed=speed,
        z0=z0,
        plants={"LeftFoot": left, "RightFoot": right},
    )


def _contacts(plan: _Plan) -> dict[str, list[tuple[int, int]]]:
    last = plan.n_frames - 1
    return {
        foot: [(max(a, 0), min(b, last)) for a, b, _ in plants if b >= 0 and a <= last]
        for foot, plants in plan.plants.items()
    }


def _root_z(plan: _Plan, t: np.ndarray) -> np.ndarray:
    """(N,) root z: steady speed, smooth stop over one stance, rest, smooth start."""
    v, tau = plan.speed, plan.stance - 1
    u_stop = np.clip((t - plan.t_n) / tau, 0.0, 1.0)
    u_go = np.clip((t - plan.t_go) / tau, 0.0, 1.0)
    z = np.where(
        t <= plan.t_n,
        -v * tau / 2.0 + v * (t - plan.t_n),
        -v * tau / 2.0 + v * tau * (u_stop - u_stop**3 + u_stop**4 / 2.0),
    )
    z = np.where(t >= plan.t_go, v * tau * (u_go**3 - u_go**4 / 2.0), z)
    z = np.where(t > plan.t_go + tau, v * tau / 2.0 + v * (t - plan.t_go - tau), z)
    return plan.z0 + z


def _feet(plan: _Plan, t: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """foot -> ((N, 3) ankle world position, (N, 3, 3) foot world rotation)."""
    out = {}
    n = len(t)
    for foot, plants in plan.plants.items():
        pos = np.zeros((n, 3))
        pitch = np.zeros(n)
        for a, b, p in plants:
            pos[(t >= a) & (t <= b)] = p
        for (_, b0, p0), (a1, _, p1) in zip(plants[:-1], plants[1:]):
            mask = (t > b0) & (t < a1)
            if not mask.any():
                continue
            s = (t[mask] - b0) / (a1 - b0)
            scale = float(np.clip(np.linalg.norm(p1 - p0) / (2.0 * plan.step), 0.5, 1.0))
            w = smoothstep(s)[:, None]
            pos[mask] = p0 + (p1 - p0) * w
            pos[mask, 1] += 10.0 * scale * np.sin(np.pi * s)
            pitch[mask] = np.radians(20.0) * scale * np.sin(2.0 * np.pi * s)
        out[foot] = (pos, axis_rotation_matrices(0, pitch))
    return out


def _envelopes(plan: _Plan, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(walk 1 weight, walk 2 weight, standing weight), each (N,), summing to 1."""
    tau = plan.stance - 1
    w1 = 1.0 - smoothstep((t - plan.t_n) / tau)
    w2 = smoothstep((t - plan.t_go) / tau)
    return w1, w2, 1.0 - w1 - w2


def _two_bone_ik(
    hip: np.ndarray, target: np.ndarray, forward: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Thigh world rotation (N, 3, 3) and knee angle (N,) radians about local +X so that
    hip + R @ ((0, -THIGH, 0) + Rx(knee) @ (0, -SHIN, 0)) == target, knee toward
    ``forward`` (N, 3).  Rest bones point down -Y."""
    d_vec = target - hip
    d = np.linalg.norm(d_vec, axis=1)
    cos_k = (d**2 - THIGH**2 - SHIN**2) / (2.0 * THIGH * SHIN)
    knee = np.arccos(np.clip(cos_k, -1.0, 1.0))
    # local frame: ankle direction a_l, knee-forward direction f_l (both in the YZ plane)
    v_l = np.stack([np.zeros_like(knee), -THIGH - SHIN * np.cos(knee), -SHIN * np.sin(knee)], 1)
    a_l = v_l / np.linalg.norm(v_l, axis=1, keepdims=True)
    k_l = np.array([0.0, -THIGH, 0.0])
    f_l = k_l - np.sum(k_l * a_l, axis=1, keepdims=True) * a_l
    f_l /= np.linalg.norm(f_l, axis=1, keepdims=True)
    a_w = d_vec / d[:, None]
    f_w = forward - np.sum(forward * a_w, axis=1, keepdims=True) * a_w
    f_w /= np.linalg.norm(f_w, axis=1, keepdims=True)
    basis_l = np.stack([a_l, f_l, np.cross(a_l, f_l)], axis=2)
    basis_w = np.stack([a_w, f_w, np.cross(a_w, f_w)], axis=2)
    return basis_w @ np.swapaxes(basis_l, 1, 2), knee


def make_walk(
    seed: int = 0, fps: float = 30.0, walk_seconds: float = 2.5, pause_seconds: float = 1.2
) -> WalkSample:
    """Generate the walk clip and its ground truth (see the module docstring)."""
    plan = _plan(seed, fps, walk_seconds, pause_seconds)
    rng = np.random.default_rng(seed + 1)
    skel = walk_skeleton()
    n = plan.n_frames
    t = np.arange(n, dtype=np.float64)
    w1, w2, ws = _envelopes(plan, t)
    walk = w1 + w2
    # gait phase (radians, 0 when the left foot lands) of each walking part
    ph1 = 2.0 * np.pi * t / plan.cycle
    ph2 = 2.0 * np.pi * (t - plan.t_go - plan.half) / plan.cycle
    mid = np.pi * (plan.stance - 1) / plan.cycle  # phase of mid-stance

    def gait(f) -> np.ndarray:
        return w1 * f(ph1) + w2 * f(ph2)

    pause_ph = 2.0 * np.pi * (t - plan.t_stop) / max(plan.t_go - plan.t_stop, 1)
    amp = 1.0 + 0.15 * rng.uniform(-1.0, 1.0, size=6)

    motion = np.zeros((n, skel.num_channels))

    def put(joint: str, channel: str, values: np.ndarray) -> None:
        motion[:, skel.column(joint, channel)] = values

    # sway toward the stance foot (the height is solved below, from the legs)
    put(
        "Hips",
        "Xposition",
        2.0 * amp[0] * gait(lambda p: np.cos(p - mid)) + 0.4 * ws * np.sin(pause_ph),
    )
    put("Hips", "Zposition", _root_z(plan, t))
    yaw = -5.0 * amp[2] * gait(np.cos)
    put("Hips", "Yrotation", yaw + 1.0 * ws * np.sin(pause_ph))
    roll = 3.0 * amp[3] * gait(lambda p: np.cos(p - mid))  # swing side drops
    put("Hips", "Zrotation", roll)
    put("Hips", "Xrotation", 3.0 * walk + 1.0 + 0.3 * ws * np.sin(pause_ph))
    put("Spine", "Yrotation", -0.5 * yaw)
    put("Spine", "Xrotation", -1.0 * walk + 0.5 * ws * np.sin(pause_ph + 1.0))
    put("Chest", "Yrotation", -0.7 * yaw)
    put("Chest", "Zrotation", -0.5 * roll)
    put("Neck", "Xrotation", -1.0 * walk)
    put("Head", "Yrotation", 0.2 * yaw + 4.0 * ws * np.sin(pause_ph))
    put("Head", "Xrotation", -2.0 * walk + 1.0)
    arm = 15.0 * amp[4] * gait(np.cos)
    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        put(f"{side}Arm", "Xrotation", sign * arm + 1.5 * ws * np.sin(pause_ph))
        put(f"{side}Arm", "Zrotation", sign * 6.0)
        put(f"{side}ForeArm", "Xrotation", -15.0 - 6.0 * (1.0 - sign * gait(np.cos)) * amp[5])
        put(f"{side}Hand", "Zrotation", -sign * 4.0)

    clip = make_clip(skel, motion, 1.0 / fps)
    hips_rot = joint_rotation_matrices(clip, "Hips")
    feet = _feet(plan, t)
    # Root height: as high as the legs allow with every leg (planted or swinging) at
    # most LEG_REACH of its length -- a compass gait, highest at mid-stance.  A soft
    # minimum over the two legs keeps it smooth and only ever lowers it.
    heights = []
    for side in ("Left", "Right"):
        hip_off = hips_rot @ skel.offsets[skel.index(f"{side}UpLeg")]  # (N, 3)
        ankle = feet[f"{side}Foot"][0]
        dx = motion[:, 0] + hip_off[:, 0] - ankle[:, 0]
        dz = motion[:, 2] + hip_off[:, 2] - ankle[:, 2]
        reach2 = (LEG_REACH * (THIGH + SHIN)) ** 2 - dx**2 - dz**2
        heights.append(ankle[:, 1] + np.sqrt(reach2) - hip_off[:, 1])
    h = np.stack(heights, axis=1)
    soft = 1.0  # cm
    root_y = h.min(axis=1) - soft * np.log(
        np.exp(-(h - h.min(axis=1, keepdims=True)) / soft).sum(1)
    )
    root_y -= 0.15 * amp[1] * ws * (1.0 - np.cos(2.0 * pause_ph))  # breathing, downward only
    clip.motion[:, skel.column("Hips", "Yposition")] = root_y
    world = forward_kinematics(clip)
    forward = hips_rot @ np.array([0.0, 0.0, 1.0])
    forward[:, 1] = 0.0
    forward /= np.linalg.norm(forward, axis=1, keepdims=True)

    for side in ("Left", "Right"):
        up = skel.index(f"{side}UpLeg")
        hip = world[:, 0, :3, :3] @ skel.offsets[up] + world[:, 0, :3, 3]
        target, foot_rot = feet[f"{side}Foot"]
        reach = np.linalg.norm(target - hip, axis=1) / (THIGH + SHIN)
        if reach.max() > MAX_REACH:
            raise RuntimeError(f"walk generator: {side} leg over-stretched ({reach.max():.3f})")
        thigh_w, knee = _two_bone_ik(hip, target, forward)
        clip = set_joint_rotations(clip, up, np.swapaxes(hips_rot, 1, 2) @ thigh_w)
        clip.motion[:, skel.column(f"{side}Leg", "Xrotation")] = np.degrees(knee)
        shin_w = thigh_w @ joint_rotation_matrices(clip, f"{side}Leg")
        clip = set_joint_rotations(clip, f"{side}Foot", np.swapaxes(shin_w, 1, 2) @ foot_rot)

    # numpy's SIMD maths can differ in the last bit with array alignment: round to a
    # 1e-9 grid (degrees, cm) so that a seed always gives the same numbers
    clip.motion = np.round(clip.motion, 9) + 0.0
    world = forward_kinematics(clip)
    for foot, (target, _) in feet.items():
        err = np.abs(world[:, skel.index(foot), :3, 3] - target).max()
        if err > 1e-7:
            raise RuntimeError(f"walk generator: {foot} IK error {err:.2e} cm")

    plants = {
        f: np.array([p for a, b, p in plan.plants[f] if b >= 0 and a <= n - 1]) for f in FOOT_JOINTS
    }
    return WalkSample(
        clip=clip,
        contacts=_contacts(plan),
        plants=plants,
        pause=(plan.t_stop, plan.t_go),
        walk_speed=plan.speed * fps,
    )


def make_walk_clip(
    seed: int = 0, fps: float = 30.0, walk_seconds: float = 2.5, pause_seconds: float = 1.2
) -> BvhClip:
    """The generated walk as a BvhClip (see make_walk for the ground truth)."""
    return make_walk(seed, fps, walk_seconds, pause_seconds).clip


def walk_contacts(
    seed: int = 0, fps: float = 30.0, walk_seconds: float = 2.5, pause_seconds: float = 1.2
) -> dict[str, list[tuple[int, int]]]:
    """Ground-truth plants of make_walk_clip with the same arguments: foot joint name
    ("LeftFoot", "RightFoot") -> inclusive (start_frame, end_frame) intervals."""
    return _contacts(_plan(seed, fps, walk_seconds, pause_seconds))


def make_u_turn_clip(radius: float = 30.0, start: float = 60.0, seed: int = 0,
                     fps: float = 30.0) -> BvhClip:
    """The generated walk side-stepped round a U-turn: its root's ground track (BVH X, Z,
    centimetres) carried ``start`` cm straight along +Z, round a half circle of ``radius``
    cm to +X and back along -Z, facing +Z the whole way (the feet keep the walk's own
    plants: a test clip for the path, not for the feet). Auto cannot hug it with uniform
    knots within its cap: the adaptive-knot test clip (``core.adaptive_knots``)."""
    clip = make_walk_clip(seed, fps)
    motion = clip.motion.copy()
    x_column = clip.skeleton.column("Hips", "Xposition")
    z_column = clip.skeleton.column("Hips", "Zposition")
    side = motion[:, x_column] - motion[0, x_column]
    along = motion[:, z_column] - motion[0, z_column]
    angle = np.clip(along - start, 0.0, radius * np.pi) / radius
    back = np.maximum(along - start - radius * np.pi, 0.0)
    motion[:, z_column] = motion[0, z_column] + np.minimum(along, start) \
        + radius * np.sin(angle) - back
    motion[:, x_column] = motion[0, x_column] + radius * (1.0 - np.cos(angle)) + side
    return replace(clip, motion=motion)


def main(argv: list[str] | None = None) -> int:
    """Command line: ``python -m core.sample_clip OUT.bvh [--seed N] [--fps F]``."""
    parser = argparse.ArgumentParser(prog="python -m core.sample_clip", description=__doc__)
    parser.add_argument("out", help="BVH file to write")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--fps", type=float, default=30.0)
    args = parser.parse_args(argv)
    sample = make_walk(seed=args.seed, fps=args.fps)
    write_bvh(args.out, sample.clip)
    clip = sample.clip
    print(
        f"wrote {args.out}: {clip.num_frames} frames at {clip.fps:g} fps "
        f"({clip.duration:.2f} s), {clip.skeleton.num_joints} joints, "
        f"pause frames {sample.pause[0]}-{sample.pause[1]}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
