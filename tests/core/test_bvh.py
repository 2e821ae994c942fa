"""core.bvh: parsing (real and synthetic files), errors, forward kinematics, writing."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from core import bvh
from core.bvh import BvhError
from tests.core.bvh_texts import SMALL, small_lines, with_line

# ------------------------------------------------------------------------------------
# Shared clips
# ------------------------------------------------------------------------------------

_CANDIDATE_DIRS = [
    Path(__file__).resolve().parents[3] / "shared" / "mocap",
    Path(__file__).resolve().parents[2] / "shared" / "mocap",
]
MOCAP_DIR = next((d for d in _CANDIDATE_DIRS if d.is_dir()), None)

# name: (joints, frames, fps, leading T-pose frames)
CLIPS = {
    "bandai1_walk_back_happy_001.bvh": (22, 215, 30, 0),
    "bandai2_run_normal_040.bvh": (22, 114, 30, 0),
    "bandai2_walk_normal_001_straight.bvh": (22, 273, 30, 0),
    "bandai2_walk_turn_left_normal_007.bvh": (22, 215, 30, 0),
    "bandai2_wave_both_hands_normal_001_inplace.bvh": (22, 201, 30, 0),
    "cmu_01_01_forward_jumps_turnaround.bvh": (31, 2752, 120, 1),
    "cmu_02_01_walk_straight.bvh": (31, 344, 120, 1),
    "cmu_05_20_modern_dance_mb.bvh": (31, 1096, 120, 1),
    "cmu_131_02_start_walk_stop.bvh": (31, 1247, 120, 0),
    "cmu_94_01_indian_dance_long.bvh": (31, 3602, 120, 0),
}

_cache: dict[str, bvh.BvhClip] = {}


def clip_path(name: str) -> Path:
    if MOCAP_DIR is None:
        pytest.skip("shared mocap clips not found (../shared/mocap)")
    path = MOCAP_DIR / name
    if not path.is_file():
        pytest.skip(f"shared clip {name} not found")
    return path


def real_clip(name: str) -> bvh.BvhClip:
    if name not in _cache:
        _cache[name] = bvh.parse_bvh(clip_path(name))
    return _cache[name]


clip_names = pytest.mark.parametrize("name", sorted(CLIPS))


@pytest.mark.shared
@clip_names
def test_real_clip_parses(name: str) -> None:
    joints, frames, fps, tpose = CLIPS[name]
    clip = real_clip(name)
    skel = clip.skeleton
    assert skel.num_joints == joints
    assert clip.num_frames == frames
    assert clip.motion.shape == (frames, skel.num_channels)
    assert clip.fps == pytest.approx(fps, rel=1e-4)
    assert np.all(np.isfinite(clip.motion))
    assert skel.names[bvh.motion_joint(clip)] == "Hips"
    assert bvh.leading_tpose_frames(clip) == tpose
    assert clip.hierarchy_text.startswith("HIERARCHY")
    assert "MOTION" not in clip.hierarchy_text
    if name.startswith("bandai"):
        assert skel.num_channels == 132
        assert all(len(c) == 6 for c in skel.channels)
        assert skel.names[0] == "joint_Root" and skel.names[1] == "Hips"
        assert set(skel.rotation_orders) == {"ZXY"}
        assert clip.frame_time_text == "0.0333333"
    else:
        assert skel.num_channels == 96
        assert skel.channels[0][:3] == bvh.POSITION_CHANNELS
        assert clip.frame_time_text == ".0083333"
        orders = set(skel.rotation_orders)
        if name in ("cmu_131_02_start_walk_stop.bvh", "cmu_94_01_indian_dance_long.bvh"):
            assert orders == {"ZXY", "ZYX"}  # 3dsMax-friendly: mixed
        else:
            assert orders == {"ZYX"}


@pytest.mark.shared
def test_real_clip_line_endings() -> None:
    crlf = real_clip("cmu_05_20_modern_dance_mb.bvh")
    assert crlf.newline == "\r\n"
    assert crlf.hierarchy_text.count("\r\n") > 100
    mixed = real_clip("cmu_131_02_start_walk_stop.bvh")
    assert mixed.newline == "\n"
    assert "\r\n" in mixed.hierarchy_text
    assert real_clip("cmu_02_01_walk_straight.bvh").newline == "\n"


@pytest.mark.shared
def test_bandai_static_root_and_position_channels() -> None:
    clip = real_clip("bandai2_walk_normal_001_straight.bvh")
    skel = clip.skeleton
    root_cols = [c for _, c in skel.position_columns(0)]
    assert np.ptp(clip.motion[:, root_cols]) == 0.0
    # non-root position channels equal the offsets: FK bone lengths are the offsets'
    world = bvh.forward_kinematics(clip)
    pos = world[..., :3, 3]
    for j in range(2, skel.num_joints):
        p = skel.parents[j]
        length = np.linalg.norm(pos[:, j] - pos[:, p], axis=1)
        np.testing.assert_allclose(length, np.linalg.norm(skel.offsets[j]), atol=1e-3)


@pytest.mark.shared
def test_parse_long_clip() -> None:
    """The 3,602-frame dance parses whole (its parse time is the benchmark's)."""
    clip = bvh.parse_bvh(clip_path("cmu_94_01_indian_dance_long.bvh"))
    assert clip.num_frames == 3602
    assert clip.motion.shape[0] == 3602 and np.all(np.isfinite(clip.motion))


@pytest.mark.shared
@clip_names
def test_real_clip_feet_near_floor(name: str) -> None:
    clip = real_clip(name)
    world = bvh.forward_kinematics(clip)
    ends = bvh.end_site_positions(clip, world)
    lowest = np.min(np.stack([e[:, 1] for e in ends.values()], axis=1), axis=1)  # (N,)
    height = np.median(world[:, :, 1, 3].max(axis=1))
    assert height > 0
    assert abs(np.median(lowest)) < 0.06 * height
    assert lowest.min() > -0.1 * height


@pytest.mark.shared
@clip_names
def test_write_unmodified_clip_diffs_only_in_number_formatting(name: str, tmp_path: Path) -> None:
    src = clip_path(name)
    clip = real_clip(name)
    out = tmp_path / name
    bvh.write_bvh(out, clip)
    a, b = src.read_bytes(), out.read_bytes()
    hier = clip.hierarchy_text.encode()
    assert b.startswith(hier) and a.startswith(hier)  # hierarchy bytes identical
    a_lines, b_lines = a.split(b"\n"), b.split(b"\n")
    assert len(a_lines) == len(b_lines)
    differing = 0
    for x, y in zip(a_lines, b_lines):
        if x != y:
            differing += 1
            # (the CMU 05_20 T-pose line ends in LF among CRLF lines; we write CRLF)
            np.testing.assert_array_equal(
                np.array(x.split(), dtype=float), np.array(y.split(), dtype=float)
            )
    # at most the whole-degree T-pose line of the CMU MotionBuilder conversions
    assert differing <= 1
    again = bvh.parse_bvh(out)
    np.testing.assert_array_equal(again.motion, clip.motion)
    assert again.hierarchy_text == clip.hierarchy_text
    assert again.frame_time_text == clip.frame_time_text


@pytest.mark.shared
@pytest.mark.parametrize(
    "name", ["cmu_131_02_start_walk_stop.bvh", "bandai1_walk_back_happy_001.bvh"]
)
def test_write_modified_clip_round_trip(name: str, tmp_path: Path) -> None:
    clip = real_clip(name)
    rng = np.random.default_rng(3)
    edited = bvh.with_motion(clip, clip.motion + rng.normal(0, 5.0, clip.motion.shape))
    out = tmp_path / "edited.bvh"
    bvh.write_bvh(out, edited)
    again = bvh.parse_bvh(out)
    np.testing.assert_allclose(again.motion, edited.motion, atol=1e-6, rtol=0)
    assert out.read_bytes().startswith(clip.hierarchy_text.encode())
    assert again.newline == clip.newline
    assert again.num_frames == clip.num_frames


@pytest.mark.shared
@pytest.mark.parametrize(
    "name", ["cmu_94_01_indian_dance_long.bvh", "bandai2_walk_turn_left_normal_007.bvh"]
)
def test_set_joint_rotations_round_trip_on_real_clip(name: str) -> None:
    clip = real_clip(name)
    before = clip.motion.copy()
    for j in range(clip.skeleton.num_joints):
        if len(clip.skeleton.rotation_columns(j)) < 3:
            continue
        m = bvh.joint_rotation_matrices(clip, j)
        cols = [c for _, c in clip.skeleton.rotation_columns(j)]
        cont = bvh.set_joint_rotations(clip, j, m)
        np.testing.assert_allclose(bvh.joint_rotation_matrices(cont, j), m, atol=1e-9)
        assert np.all(np.abs(np.diff(cont.motion[1:, cols], axis=0)) < 180.0)
        same = bvh.set_joint_rotations(clip, j, m, nearest_existing=True)
        np.testing.assert_allclose(same.motion, clip.motion, atol=1e-9)
    np.testing.assert_array_equal(clip.motion, before)  # original untouched


@pytest.mark.shared
def test_motion_joint_threshold_scales_with_skeleton() -> None:
    clip = real_clip("bandai2_wave_both_hands_normal_001_inplace.bvh")  # Hips in ~2 cm box
    skel = clip.skeleton
    assert bvh.motion_joint(clip) == 1
    small = bvh.BvhSkeleton(
        skel.names,
        skel.parents,
        skel.offsets * 0.01,
        skel.channels,
        {k: v * 0.01 for k, v in skel.end_sites.items()},
    )
    motion = clip.motion.copy()
    pos_cols = [c for j in range(skel.num_joints) for _, c in skel.position_columns(j)]
    motion[:, pos_cols] *= 0.01
    scaled = bvh.BvhClip(small, clip.frame_time, clip.frame_time_text, motion, "")
    assert bvh.motion_joint(scaled) == 1


# ------------------------------------------------------------------------------------
# Synthetic files
# ------------------------------------------------------------------------------------



def test_small_clip_parses() -> None:
    clip = bvh.parse_bvh_text(SMALL, "small.bvh")
    skel = clip.skeleton
    assert skel.names == ["Hips", "Leg"]
    assert skel.parents.tolist() == [-1, 0]
    np.testing.assert_array_equal(skel.offsets, [[0, 0, 0], [0, -10, 0]])
    assert skel.channels[1] == ("Zrotation", "Xrotation", "Yrotation")
    np.testing.assert_array_equal(skel.end_sites[1], [0, -10, 0])
    assert clip.frame_time_text == ".0333333"
    assert clip.frame_time == pytest.approx(1 / 30, rel=1e-5)
    assert clip.num_frames == 3
    assert skel.column("Leg", "Xrotation") == 7
    assert skel.column("Leg", "xposition") is None
    assert skel.rotation_order("Leg") == "ZXY"
    assert skel.blender_rotation_order("Leg") == "YXZ"
    assert skel.channel_starts.tolist() == [0, 6]
    np.testing.assert_array_equal(clip.channel_values("Hips", "Xposition"), [0, 1, 2])


def test_crlf_mixed_line_endings_tabs_and_blank_lines() -> None:
    head, motion = SMALL.split("MOTION\n")
    text = head.replace("\n", "\r\n").replace("\t", "  \t") + "MOTION\r\n" + motion
    text = text.replace("Frames: 3", "Frames:\t3") + "\n\n"
    clip = bvh.parse_bvh_text(text, "mixed.bvh")
    assert clip.num_frames == 3
    assert clip.newline == "\n"
    assert clip.hierarchy_text == head.replace("\n", "\r\n").replace("\t", "  \t")
    crlf = bvh.parse_bvh_text(SMALL.replace("\n", "\r\n"), "crlf.bvh")
    assert crlf.newline == "\r\n"
    np.testing.assert_array_equal(crlf.motion, clip.motion)
    assert bvh.format_bvh(crlf) == SMALL.replace("\n", "\r\n")


def test_format_bvh_reproduces_small_file() -> None:
    assert bvh.format_bvh(bvh.parse_bvh_text(SMALL)) == SMALL


ERROR_CASES = {
    # name: (text, line, words in the message)
    "empty": ("", 1, "empty file"),
    "blank": ("  \n\t\n", 1, "empty file"),
    "no hierarchy": (with_line(1, "HIERACHY"), 1, "no HIERARCHY"),
    "no motion": ("\n".join(small_lines()[:15]), 15, "no MOTION"),
    "unclosed brace": (with_line(15, None), 15, "unbalanced braces"),
    "extra brace": (with_line(15, "}\n}"), 16, "unbalanced braces"),
    "bad frames": (with_line(17, "Frames: three"), 17, "bad frame count"),
    "no frames": (with_line(17, "Framez: 3"), 17, "Frames:"),
    "missing frames line": ("\n".join(small_lines()[:16]), 16, "missing 'Frames:'"),
    "bad frame time": (with_line(18, "Frame Time: abc"), 18, "bad Frame Time"),
    "zero frame time": (with_line(18, "Frame Time: 0"), 18, "bad Frame Time"),
    "no frame time": (with_line(18, "Frame Tim: .03"), 18, "Frame Time"),
    "truncated": (with_line(21, ""), 21, "truncated motion"),
    "too few values": (with_line(20, "1 10 0 0 0 0 10 0"), 20, "expected 9 values, got 8"),
    "too many values": (with_line(19, "0 10 0 0 0 0 0 0 0 0"), 19, "expected 9 values, got 10"),
    "not a number": (with_line(21, "2 10 0 0 x 0 20 0 0"), 21, "not a number: 'x'"),
    "nan": (with_line(20, "1 10 0 0 0 0 nan 0 0"), 20, "not a number"),
    "unknown channel": (
        with_line(9, "\t\tCHANNELS 3 Zrotation Xrotation Wrotation"),
        9,
        "unknown channel name 'Wrotation'",
    ),
    "channel count": (
        with_line(9, "\t\tCHANNELS 4 Zrotation Xrotation Yrotation"),
        9,
        "CHANNELS says 4",
    ),
    "bad offset": (with_line(8, "\t\tOFFSET 0 -10"), 8, "OFFSET needs 3 numbers"),
    "extra frame lines": (SMALL + "3 10 0 0 0 0 0 0 0\n", 22, "more frame lines"),
    "junk in hierarchy": (with_line(10, "\t\tEnd Sight"), 10, "End Site"),
}


@pytest.mark.parametrize("case", sorted(ERROR_CASES))
def test_error_messages_name_file_and_line(case: str) -> None:
    text, line, words = ERROR_CASES[case]
    with pytest.raises(BvhError) as info:
        bvh.parse_bvh_text(text, "walk.bvh")
    err = info.value
    assert str(err).startswith(f"walk.bvh:{line}: "), str(err)
    assert words in str(err)
    assert err.line == line and err.source == "walk.bvh"
    assert isinstance(err, ValueError)


def test_error_on_disk_files(tmp_path: Path) -> None:
    missing = tmp_path / "nope.bvh"
    with pytest.raises(BvhError, match="nope.bvh: file not found"):
        bvh.parse_bvh(missing)
    empty = tmp_path / "empty.bvh"
    empty.write_bytes(b"")
    with pytest.raises(BvhError, match=r"empty.bvh:1: empty file"):
        bvh.parse_bvh(empty)
    short = tmp_path / "walk.bvh"
    short.write_text(with_line(20, "1 10 0 0 0 0 10 0"))
    with pytest.raises(BvhError) as info:
        bvh.parse_bvh(short)
    assert str(info.value) == f"{short}:20: expected 9 values, got 8"


def test_bandai_style_position_channels_replace_offset() -> None:
    text = SMALL.replace(
        "CHANNELS 3 Zrotation Xrotation Yrotation",
        "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",
    )
    lines = text.split("\n")
    lines[18:21] = [
        "0 10 0 0 0 0 0 -10 0 0 0 0",
        "0 10 0 0 0 0 5 -10 0 0 0 0",
        "0 10 0 0 0 0 0 -20 0 0 0 0",
    ]
    clip = bvh.parse_bvh_text("\n".join(lines))
    pos = bvh.joint_positions(clip)
    np.testing.assert_allclose(pos[:, 1], [[0, 0, 0], [5, 0, 0], [0, -10, 0]], atol=1e-12)


def test_forward_kinematics_rotation_order() -> None:
    clip = bvh.parse_bvh_text(SMALL)
    motion = clip.motion.copy()
    motion[:, 3:6] = [30.0, 40.0, 50.0]  # Hips Zrotation Xrotation Yrotation
    motion[:, 6:9] = [0.0, 90.0, 0.0]  # Leg Xrotation 90
    clip = bvh.with_motion(clip, motion)
    rz, rx, ry = (
        bvh.axis_rotation_matrices(a, np.radians(v)) for a, v in zip("ZXY", motion[0, 3:6])
    )
    expected_hips = rz @ rx @ ry
    world = bvh.forward_kinematics(clip)
    np.testing.assert_allclose(world[0, 0, :3, :3], expected_hips, atol=1e-12)
    np.testing.assert_allclose(bvh.joint_rotation_matrices(clip, 0)[0], expected_hips, atol=1e-12)
    np.testing.assert_allclose(world[:, 0, :3, 3], motion[:, :3], atol=1e-12)
    leg = world[0, 0, :3, 3] + expected_hips @ np.array([0.0, -10.0, 0.0])
    np.testing.assert_allclose(world[0, 1, :3, 3], leg, atol=1e-12)
    # the end site hangs from the leg, rotated 90 degrees about the leg's X axis
    end = leg + expected_hips @ bvh.axis_rotation_matrices(0, np.pi / 2) @ np.array([0, -10.0, 0])
    np.testing.assert_allclose(bvh.end_site_positions(clip, world)[1][0], end, atol=1e-12)
    local = bvh.joint_local_matrices(clip)
    assert local.shape == (3, 2, 4, 4)
    np.testing.assert_array_equal(local[:, :, 3], np.broadcast_to([0, 0, 0, 1], (3, 2, 4)))
    # same convention as core.rotations: BVH "Z X Y" == Blender order "YXZ"
    rotations = pytest.importorskip("core.rotations")
    m = rotations.euler_to_matrix(np.radians([40.0, 50.0, 30.0]), "YXZ")
    np.testing.assert_allclose(m, expected_hips, atol=1e-12)


def test_set_joint_rotations_continuity_and_copy() -> None:
    pytest.importorskip("core.rotations")
    clip = bvh.parse_bvh_text(SMALL)
    n = 40
    motion = np.zeros((n, 9))
    motion[:, 1] = 10.0
    motion[:, 5] = 170.0  # existing Hips Yrotation near +170
    clip = bvh.with_motion(clip, motion)
    yaw = np.radians(np.linspace(170.0, 250.0, n))  # crosses 180 degrees
    matrices = bvh.axis_rotation_matrices(1, yaw)
    new = bvh.set_joint_rotations(clip, "Hips", matrices)
    np.testing.assert_allclose(new.motion[:, 5], np.degrees(yaw), atol=1e-9)
    np.testing.assert_allclose(new.motion[:, 3:5], 0.0, atol=1e-9)
    np.testing.assert_allclose(bvh.joint_rotation_matrices(new, 0), matrices, atol=1e-12)
    assert np.all(clip.motion[:, 5] == 170.0)  # the original is untouched
    # existing values 360 degrees away: frame 0 follows them
    shifted = bvh.with_motion(clip, motion + np.array([0, 0, 0, 0, 0, 360.0, 0, 0, 0]))
    new2 = bvh.set_joint_rotations(shifted, 0, matrices)
    np.testing.assert_allclose(new2.motion[:, 5], np.degrees(yaw) + 360.0, atol=1e-9)
    with pytest.raises(ValueError):
        bvh.set_joint_rotations(clip, 0, matrices[:-1])


def test_set_joint_positions() -> None:
    clip = bvh.parse_bvh_text(SMALL)
    pos = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]])
    new = bvh.set_joint_positions(clip, "Hips", pos)
    np.testing.assert_array_equal(new.motion[:, :3], pos)
    np.testing.assert_array_equal(bvh.joint_positions(new)[:, 0], pos)
    assert clip.motion[1, 0] == 1.0
    with pytest.raises(ValueError):
        bvh.set_joint_positions(clip, "Leg", pos)


def test_motion_joint_and_tpose_on_synthetic() -> None:
    clip = bvh.parse_bvh_text(SMALL)
    assert bvh.motion_joint(clip) == 0
    assert bvh.leading_tpose_frames(clip) == 1  # frame 0 has all rotations zero
    motion = clip.motion.copy()
    motion[:, 3] = 1.5
    assert bvh.leading_tpose_frames(bvh.with_motion(clip, motion)) == 0
    motion = np.vstack([np.zeros((2, 9)), clip.motion + 0.25])
    motion[:2, 6] = 21.0  # whole-degree leg rotation, as in the CMU T-pose frame
    assert bvh.leading_tpose_frames(bvh.with_motion(clip, motion)) == 2


def test_write_bvh_is_atomic(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    clip = bvh.parse_bvh_text(SMALL, "small.bvh")
    out = tmp_path / "out.bvh"
    bvh.write_bvh(out, clip)
    assert out.read_text() == SMALL
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.bvh"]

    def fail(src: str, dst: str) -> None:
        raise OSError("disk full")

    edited = bvh.with_motion(clip, clip.motion + 1.0)
    monkeypatch.setattr(bvh.os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        bvh.write_bvh(out, edited)
    assert out.read_text() == SMALL  # untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.bvh"]  # no temp file left
    monkeypatch.undo()
    bvh.write_bvh(out, edited)
    np.testing.assert_allclose(bvh.parse_bvh(out).motion, clip.motion + 1.0)
    # a new file gets the usual permissions (not mkstemp's 0600); an old one keeps its own
    umask = os.umask(0)
    os.umask(umask)
    fresh = tmp_path / "fresh.bvh"
    bvh.write_bvh(fresh, clip)
    assert os.stat(fresh).st_mode & 0o777 == 0o666 & ~umask
    os.chmod(out, 0o640)
    bvh.write_bvh(out, clip)
    assert os.stat(out).st_mode & 0o777 == 0o640


def test_make_clip_round_trip(tmp_path: Path) -> None:
    src = bvh.parse_bvh_text(SMALL)
    rng = np.random.default_rng(0)
    motion = rng.normal(0, 30, (5, 9))
    clip = bvh.make_clip(src.skeleton, motion, 1 / 30)
    assert clip.frame_time_text == "0.0333333"
    out = tmp_path / "made.bvh"
    bvh.write_bvh(out, clip)
    again = bvh.parse_bvh(out)
    assert again.skeleton.names == src.skeleton.names
    assert again.skeleton.channels == src.skeleton.channels
    np.testing.assert_array_equal(again.skeleton.offsets, src.skeleton.offsets)
    np.testing.assert_allclose(again.motion, motion, atol=1e-6)
    assert again.hierarchy_text == clip.hierarchy_text
