"""core.sample_clip: the procedural walk and its ground-truth foot plants."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from core import bvh
from core.sample_clip import (
    ANKLE_HEIGHT,
    FOOT_JOINTS,
    make_walk,
    make_walk_clip,
    walk_contacts,
)

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def sample():
    return make_walk()


def test_skeleton_and_timing(sample) -> None:
    clip = sample.clip
    skel = clip.skeleton
    assert skel.names[0] == "Hips" and skel.parents[0] == -1
    assert skel.channels[0] == (
        "Xposition",
        "Yposition",
        "Zposition",
        "Zrotation",
        "Xrotation",
        "Yrotation",
    )
    assert all(c == ("Zrotation", "Xrotation", "Yrotation") for c in skel.channels[1:])
    for side in ("Left", "Right"):
        for part in ("UpLeg", "Leg", "Foot", "ToeBase", "Arm", "ForeArm", "Hand"):
            assert f"{side}{part}" in skel.names
        assert skel.index(f"{side}ToeBase") in skel.end_sites
        assert skel.index(f"{side}Hand") in skel.end_sites
    assert {"Spine", "Chest", "Neck", "Head"} <= set(skel.names)
    assert 15 <= skel.num_joints <= 20
    assert clip.fps == pytest.approx(30.0)
    assert clip.frame_time_text == "0.0333333"
    assert 6.0 <= clip.duration <= 8.0
    assert np.all(np.isfinite(clip.motion))
    assert bvh.motion_joint(clip) == 0
    assert bvh.leading_tpose_frames(clip) == 0


def test_deterministic() -> None:
    a, b = make_walk_clip(seed=0), make_walk_clip(seed=0)
    np.testing.assert_array_equal(a.motion, b.motion)
    assert bvh.format_bvh(a) == bvh.format_bvh(b)
    assert not np.array_equal(make_walk_clip(seed=1).motion, a.motion)


def test_contacts_ground_truth(sample) -> None:
    n = sample.clip.num_frames
    contacts = walk_contacts()
    assert contacts == sample.contacts
    assert set(contacts) == set(FOOT_JOINTS)
    for intervals in contacts.values():
        assert intervals == sorted(intervals)
        for a, b in intervals:
            assert 0 <= a <= b <= n - 1
        for (_, b0), (a1, _) in zip(intervals[:-1], intervals[1:]):
            assert a1 > b0 + 1  # a swing of at least one frame between plants
    # steady gait: 1 s cycle, duty factor 0.6
    for a, b in contacts["LeftFoot"][1:2] + contacts["RightFoot"][1:3]:
        assert b - a + 1 == 18
    starts = sorted(a for iv in contacts.values() for a, _ in iv if a > 0)
    feet = [f for a in starts for f in FOOT_JOINTS if any(s == a for s, _ in contacts[f])]
    assert all(x != y for x, y in zip(feet[:-1], feet[1:]))  # feet alternate
    # the standing pause: both feet planted throughout
    p0, p1 = sample.pause
    assert (p1 - p0) / 30.0 == pytest.approx(1.2, abs=0.05)
    for intervals in contacts.values():
        assert any(a <= p0 and p1 <= b for a, b in intervals)


def test_planted_feet_do_not_move(sample) -> None:
    clip = sample.clip
    skel = clip.skeleton
    world = bvh.forward_kinematics(clip)
    pos = world[..., :3, 3]
    for foot, intervals in sample.contacts.items():
        ankle = pos[:, skel.index(foot)]
        toe = pos[:, skel.index(foot.replace("Foot", "ToeBase"))]
        assert len(sample.plants[foot]) == len(intervals)
        for (a, b), plant in zip(intervals, sample.plants[foot]):
            np.testing.assert_allclose(ankle[a : b + 1], np.tile(plant, (b - a + 1, 1)), atol=1e-6)
            assert np.abs(toe[a : b + 1] - toe[a]).max() <= 1e-6
            assert ankle[a, 1] == pytest.approx(ANKLE_HEIGHT, abs=1e-6)
            assert 0.0 <= toe[a, 1] < 3.0
        swing = np.ones(len(ankle), bool)
        for a, b in intervals:
            swing[a : b + 1] = False
        assert ankle[swing, 1].max() > ANKLE_HEIGHT + 5.0  # swings lift the foot
    # nothing goes through the floor
    ends = bvh.end_site_positions(clip, world)
    assert pos[..., 1].min() >= -1e-6
    assert min(e[:, 1].min() for e in ends.values()) >= -1e-6


def test_root_walks_along_z_and_stands_still(sample) -> None:
    root = bvh.joint_positions(sample.clip)[:, 0]
    p0, p1 = sample.pause
    pause = root[p0 : p1 + 1]
    assert np.ptp(pause[:, 2]) < 1e-9  # no forward motion while standing
    assert np.ptp(pause[:, 0]) < 1.5 and np.ptp(pause[:, 1]) < 1.5  # a little sway
    assert np.ptp(pause[:, 0]) > 0.0
    speed = np.diff(root[:, 2]) * 30.0  # cm/s
    assert np.all(speed >= -1e-9)
    assert 90.0 < np.median(speed[: p0 - 20]) < 140.0
    assert 90.0 < np.median(speed[p1 + 20 :]) < 140.0
    assert root[-1, 2] - root[0, 2] > 400.0
    assert np.abs(root[:, 0]).max() < 5.0
    assert 85.0 < root[:, 1].min() and root[:, 1].max() < 105.0


@pytest.mark.parametrize("fps", [24, 60])
def test_other_frame_rates(fps: int) -> None:
    sample = make_walk(seed=2, fps=fps)
    clip = sample.clip
    assert clip.fps == pytest.approx(fps)
    assert 6.0 <= clip.duration <= 8.0
    pos = bvh.joint_positions(clip)
    for foot, intervals in sample.contacts.items():
        j = clip.skeleton.index(foot)
        for (a, b), plant in zip(intervals, sample.plants[foot]):
            assert np.abs(pos[a : b + 1, j] - plant).max() <= 1e-6


def test_write_and_cli(tmp_path: Path, sample) -> None:
    out = tmp_path / "walk.bvh"
    result = subprocess.run(
        [sys.executable, "-m", "core.sample_clip", str(out)],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.bvh"]
    clip = bvh.parse_bvh(out)
    assert clip.num_frames == sample.clip.num_frames
    assert clip.skeleton.names == sample.clip.skeleton.names
    np.testing.assert_allclose(clip.motion, sample.clip.motion, atol=1e-6)
    assert out.read_text() == bvh.format_bvh(sample.clip)
    # after the text round trip the plants still hold to well under a millimetre
    pos = bvh.joint_positions(clip)
    for foot, intervals in sample.contacts.items():
        j = clip.skeleton.index(foot)
        for a, b in intervals:
            assert np.abs(pos[a : b + 1, j] - pos[a, j]).max() < 1e-3
