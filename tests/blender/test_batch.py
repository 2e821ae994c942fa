"""The headless batch CLI, ``batch.py fit | apply``, run as a user runs it: in subprocesses.

Every call is ``[sys.executable, batch.py, ...]`` (the venv's Python with the bpy module)
with a temporary folder as working directory, so the add-on is loaded the way the CLI
loads it (``batch.load_addon``), not as the extension the other Blender tests enable.

Clips: the generated walk (``core.sample_clip``, written once per module) and two short
shared clips, ``cmu_02_01_walk_straight`` (CMU units, ``Frame Time: .0083333``, leading
T-pose) and ``bandai2_walk_turn_left_normal_007`` (cm, static ``joint_Root`` above the
moving ``Hips``, tab after ``Frames:``); those tests skip without ../shared/mocap.

Leg length, the scale of the identity tolerance, is measured on the rest skeleton: the
hip->knee plus knee->ankle OFFSETs above the first joint named like a foot (LeftFoot,
Foot_L).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
import tomllib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import bpy
import numpy as np
import pytest

from core import bvh, path_json
from core.sample_clip import make_walk_clip

REPO_ROOT = Path(__file__).resolve().parents[2]
BATCH = REPO_ROOT / "batch.py"
PYTHON = sys.executable
REAL_CLIPS = ("cmu_02_01_walk_straight.bvh", "bandai2_walk_turn_left_normal_007.bvh")
# batch.py has no size option: the requested size is preview.render_preview's default
PREVIEW_SIZE = (1280, 800)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
PROGRESS_LINE = re.compile(r"^(ok   (?P<ok>\S+) -> \S+|FAIL (?P<fail>\S+)) \(\d+\.\d+ s\)")

_MIN_VERSION = tomllib.loads((REPO_ROOT / "blender_manifest.toml").read_text())[
    "blender_version_min"]
pytestmark = pytest.mark.skipif(
    tuple(bpy.app.version) < tuple(int(part) for part in _MIN_VERSION.split(".")),
    reason=f"Blender {bpy.app.version_string} < blender_version_min {_MIN_VERSION}",
)


def run_cli(cwd: Path, *args, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([PYTHON, str(BATCH), *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout)


def check_ok(result: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    assert result.returncode == 0, f"exit {result.returncode}\n{result.stdout}\n{result.stderr}"
    return result


def progress_lines(stdout: str) -> list[str]:
    return [line for line in stdout.splitlines() if line.startswith(("ok ", "FAIL"))]


# --- clips and their geometry ---------------------------------------------------------------


def leg_length(skeleton: bvh.BvhSkeleton) -> float:
    foot = next(j for j, name in enumerate(skeleton.names) if "foot" in name.lower())
    knee = int(skeleton.parents[foot])
    return float(np.linalg.norm(skeleton.offsets[foot]) + np.linalg.norm(skeleton.offsets[knee]))


def world_points(clip: bvh.BvhClip) -> np.ndarray:
    """(N, joints + End Sites, 3) world positions by core.bvh forward kinematics."""
    world = bvh.forward_kinematics(clip)
    ends = bvh.end_site_positions(clip, world)
    return np.concatenate([world[:, :, :3, 3]] + [p[:, None] for p in ends.values()], axis=1)


def to_blender(points: np.ndarray, scale: float) -> np.ndarray:
    """BVH (x, y, z) -> Blender world (x, -z, y) * scale, as the importer maps it."""
    return np.stack([points[..., 0], -points[..., 2], points[..., 1]], axis=-1) * scale


def curve_position(curve: dict, point: np.ndarray) -> tuple[float, float, float]:
    """Floor distance of ``point`` from a path-JSON curve, the arc length from the curve's
    start to the nearest point, and the curve's length (dense sampling)."""
    samples = path_json.curve_from_dict(curve).evaluate(np.linspace(0.0, 1.0, 4001), 0)[0]
    floor = samples[:, :2]
    distance = np.linalg.norm(floor - point[:2], axis=1)
    nearest = int(np.argmin(distance))
    steps = np.linalg.norm(np.diff(floor, axis=0), axis=1)
    return float(distance[nearest]), float(steps[:nearest].sum()), float(steps.sum())


def bvh_parts(path: Path) -> tuple[list[str], list[str]]:
    """(hierarchy + MOTION + Frames + Frame Time lines, motion lines), line ends kept."""
    lines = path.read_bytes().decode("latin-1").splitlines(keepends=True)
    motion = next(i for i, line in enumerate(lines) if line.strip() == "MOTION")
    return lines[: motion + 3], lines[motion + 3 :]


def assert_only_motion_differs(source: Path, output: Path, moved_joint: str) -> int:
    """The output's text equals the input's but for the moved joint's motion values.

    The other joints' values are the same numbers, and the same text except on a leading
    T-pose line (CMU writes it in whole degrees, "0"; core.bvh writes it in the clip's
    number style, "0.0000"). Returns how many motion lines differ.
    """
    head_in, motion_in = bvh_parts(source)
    head_out, motion_out = bvh_parts(output)
    assert head_out == head_in  # hierarchy, frame count and frame time text, byte for byte
    assert head_in[-1].split(":", 1)[0].strip().lower() == "frame time"
    assert len(motion_out) == len(motion_in)
    clip = bvh.parse_bvh(source)
    skeleton = clip.skeleton
    tpose = bvh.leading_tpose_frames(clip)
    moved = set(skeleton.channel_columns(moved_joint).values())
    changed = 0
    for frame, (line_in, line_out) in enumerate(zip(motion_in, motion_out, strict=True)):
        values_in, values_out = line_in.split(), line_out.split()
        assert len(values_out) == len(values_in) == skeleton.num_channels
        kept_in = [v for k, v in enumerate(values_in) if k not in moved]
        kept_out = [v for k, v in enumerate(values_out) if k not in moved]
        where = f"frame {frame}: a joint other than {moved_joint} was rewritten"
        assert [float(v) for v in kept_out] == [float(v) for v in kept_in], where
        assert frame < tpose or kept_out == kept_in, where
        changed += line_out != line_in
    return changed


def bend_nurbs(document: dict, degrees: float = 90.0) -> dict:
    """The path document with the control points after the middle one turned left about it
    (what ``batch.bend_curve`` does to a NURBS path)."""
    curve = document["curve"]
    assert curve["type"] == "NURBS"
    points = np.array(curve["points"])
    middle = len(points) // 2
    angle = np.radians(degrees)
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0.0],
                         [np.sin(angle), np.cos(angle), 0.0], [0.0, 0.0, 1.0]])
    points[middle + 1:] = (points[middle + 1:] - points[middle]) @ rotation.T + points[middle]
    bent = json.loads(json.dumps(document))
    bent["curve"]["points"] = points.tolist()
    return bent


# --- module fixtures --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    """Working directory holding the generated walk, ``walk.bvh``."""
    folder = tmp_path_factory.mktemp("batch")
    bvh.write_bvh(folder / "walk.bvh", make_walk_clip())
    return folder


@pytest.fixture(scope="module")
def walk_fit(work) -> Path:
    """``fit walk.bvh``: the walk's own path JSON (the cubic polynomial, the default the
    bent-path tests below were written for: their bend turns the points after the middle)."""
    result = check_ok(run_cli(work, "fit", "walk.bvh", "--out", "walk_path.json",
                              "--method", "polynomial"))
    assert re.search(r"fit RMS \d+\.\d+ m, max \d+\.\d+ m", result.stdout)
    return work / "walk_path.json"


@pytest.fixture(scope="module")
def bent(work, walk_fit) -> dict:
    """``apply`` of the walk onto its path bent 90 degrees left, with report and preview."""
    document = json.loads(walk_fit.read_text())
    (work / "bent_path.json").write_text(json.dumps(bend_nurbs(document)))
    (work / "bent").mkdir()
    # bare file names, relative to the working folder (Blender's render save needs a
    # folder part: the CLI must supply it)
    check_ok(run_cli(work / "bent", "apply", "../walk.bvh", "--path", "../bent_path.json",
                     "--out", "walk_bent.bvh", "--report", "report.json",
                     "--preview", "preview.png"))
    return {"document": document, "bent": bend_nurbs(document),
            "bvh": work / "bent" / "walk_bent.bvh", "report": work / "bent" / "report.json",
            "preview": work / "bent" / "preview.png"}


# --- fit -> apply reproduces the input ----------------------------------------------------------


@pytest.mark.parametrize("clip_name", ["generated", *REAL_CLIPS])
def test_identity_fit_then_apply_reproduces_the_clip(clip_name, work, tmp_path, request):
    if clip_name == "generated":
        source = work / "walk.bvh"
    else:
        source = request.getfixturevalue("shared_clip")(clip_name)
    check_ok(run_cli(tmp_path, "fit", source, "--out", "path.json"))
    fit = json.loads((tmp_path / "path.json").read_text())["fit"]
    check_ok(run_cli(tmp_path, "apply", source, "--path", "path.json", "--out", "same.bvh"))
    original, output = bvh.parse_bvh(source), bvh.parse_bvh(tmp_path / "same.bvh")
    assert output.num_frames == original.num_frames
    assert output.frame_time_text == original.frame_time_text
    tolerance = 1e-4 * leg_length(original.skeleton)
    error = np.linalg.norm(world_points(output) - world_points(original), axis=-1)
    frame, joint = np.unravel_index(np.argmax(error), error.shape)
    assert error.max() <= tolerance, (
        f"point {joint} is {error.max():.3g} off on frame {frame} (tolerance {tolerance:.3g})")
    assert_only_motion_differs(source, tmp_path / "same.bvh", fit["bone"])


def test_fit_settings_out_of_range_are_refused_not_clamped(work, tmp_path):
    result = run_cli(tmp_path, "fit", work / "walk.bvh", "--out", "path.json", "--degree", 40)
    assert result.returncode == 2, result.stderr
    assert "degree 40 is out of range" in result.stderr and "1 to 12" in result.stderr
    assert list(tmp_path.iterdir()) == []


def test_bezier_fit_records_the_fitted_control_points(work, tmp_path):
    """The path JSON of a Bezier fit names the B-spline's count (the Bezier shows fewer
    points): the unedited file applies back to the clip."""
    check_ok(run_cli(tmp_path, "fit", work / "walk.bvh", "--out", "nurbs.json",
                     "--method", "bspline", "--control-points", "9"))
    check_ok(run_cli(tmp_path, "fit", work / "walk.bvh", "--out", "bezier.json",
                     "--method", "bspline", "--control-points", "9", "--curve", "bezier"))
    bezier = json.loads((tmp_path / "bezier.json").read_text())
    assert bezier["fit"]["control_points"] == 9
    assert len(bezier["curve"]["points"]) < 9  # Bezier segments of the same curve
    check_ok(run_cli(tmp_path, "apply", work / "walk.bvh", "--path", "bezier.json",
                     "--out", "same.bvh"))
    original, output = bvh.parse_bvh(work / "walk.bvh"), bvh.parse_bvh(tmp_path / "same.bvh")
    error = np.linalg.norm(world_points(output) - world_points(original), axis=-1)
    assert error.max() <= 1e-4 * leg_length(original.skeleton)


# --- a bent path --------------------------------------------------------------------------------


def test_bent_path_moves_the_root_onto_the_bent_curve(work, bent):
    fit = bent["document"]["fit"]
    original, output = bvh.parse_bvh(work / "walk.bvh"), bvh.parse_bvh(bent["bvh"])
    root = original.skeleton.index(fit["bone"])
    before = to_blender(bvh.joint_positions(original)[:, root], fit["scale"])
    after = to_blender(bvh.joint_positions(output)[:, root], fit["scale"])
    # the first half of the walk stays, the end moves by metres
    assert np.linalg.norm(after[0] - before[0]) < 0.05
    assert np.linalg.norm(after[-1] - before[-1]) > 1.0
    # the last root lies on the bent curve as it lay on the original one, at the same
    # distance along it (progress is distance along the path): near the bent curve's end
    lateral, along, length = curve_position(bent["document"]["curve"], before[-1])
    lateral_bent, along_bent, length_bent = curve_position(bent["bent"]["curve"], after[-1])
    print(f"last root: {lateral:.3f} m off the path, {length - along:.3f} m before its end; "
          f"bent: {lateral_bent:.3f} m off, {length_bent - along_bent:.3f} m before the end")
    assert lateral_bent < lateral + 0.01
    assert along_bent == pytest.approx(along, abs=0.02)
    assert length_bent - along_bent < 0.3
    # and walks off 90 degrees to the left of where it went
    heading_before = before[-1, :2] - before[-16, :2]
    heading_after = after[-1, :2] - after[-16, :2]
    cross = heading_before[0] * heading_after[1] - heading_before[1] * heading_after[0]
    turn = np.degrees(np.arctan2(cross, np.dot(heading_before, heading_after)))
    print(f"turned {turn:.1f} degrees")
    assert abs(turn - 90.0) < 15.0, turn


def test_bent_bvh_changes_only_the_motion_lines(work, bent):
    changed = assert_only_motion_differs(work / "walk.bvh", bent["bvh"],
                                         bent["document"]["fit"]["bone"])
    assert changed > bvh.parse_bvh(work / "walk.bvh").num_frames // 3


def test_report_json(work, bent):
    report = json.loads(bent["report"].read_text())
    clip = bvh.parse_bvh(work / "walk.bvh")
    fit = bent["document"]["fit"]
    assert report["frames"] == clip.num_frames
    assert report["fps"] == pytest.approx(clip.fps, rel=1e-5)
    assert report["format"] == "mocap-path-report/1"
    assert report["motion_bone"] == fit["bone"]
    assert report["fit"]["rms"] == pytest.approx(fit["rms"], abs=1e-4)
    assert report["fit"]["max"] == pytest.approx(fit["max"], abs=1e-4)
    assert 0.0 <= report["fit"]["rms"] <= report["fit"]["max"]
    lengths = report["path_length"]
    assert lengths["original"] > 1.0 and lengths["new"] > 1.0
    timings = report["timings_s"]
    assert {"import", "fit", "solve", "write", "preview", "total"} <= set(timings)
    assert all(value >= 0.0 for value in timings.values())
    assert timings["total"] >= max(value for name, value in timings.items() if name != "total")


def test_report_json_states_its_frame_rate_and_units(work, bent):
    """The frame rate as people name it (30, not 30.00003) beside the exact one; the units
    of the lengths, times and slides written in the document."""
    report = json.loads(bent["report"].read_text())
    clip = bvh.parse_bvh(work / "walk.bvh")
    assert report["fps"] == 30 and isinstance(report["fps"], int)
    assert report["frame_time_s"] == pytest.approx(clip.frame_time, rel=1e-12)
    assert report["fps_exact"] == pytest.approx(1.0 / clip.frame_time, rel=1e-12)
    units = report["units"]
    assert units["length"] == "m" and units["time"] == "s"
    assert any("per second" in text for text in units.values())


def test_report_json_lists_contacts_once_and_slides_per_second(work, tmp_path, walk_fit):
    """With --feet lock: the contact intervals once per foot (not in each of source,
    unlocked and locked), and every slide per frame and per second, with its max drift."""
    (tmp_path / "bent.json").write_text(json.dumps(bend_nurbs(json.loads(walk_fit.read_text()))))
    check_ok(run_cli(tmp_path, "apply", work / "walk.bvh", "--path", "bent.json", "--out",
                     "o.bvh", "--feet", "lock", "--report", "r.json"))
    report = json.loads((tmp_path / "r.json").read_text())
    contacts, feet = report["contacts"], report["feet"]
    assert set(feet) == {"source", "unlocked", "locked"}
    assert len(contacts) == 2 and all(set(feet[kind]) == set(contacts) for kind in feet)
    text = json.dumps(report)
    for foot, listed in contacts.items():
        assert listed["frame_count"] == sum(b - a + 1 for a, b in listed["intervals"]) > 0
        assert text.count(json.dumps(listed["intervals"])) == 1  # the list appears once
        assert listed["leg_length"] > 0.0
        for kind in feet:
            slide = feet[kind][foot]["slide"]
            assert set(feet[kind][foot]) == {"slide"}
            assert slide["mean_per_s"] == pytest.approx(slide["mean"] * report["fps"], rel=1e-4)
            assert slide["max_per_s"] == pytest.approx(slide["max"] * report["fps"], rel=1e-4)
            assert slide["max_drift"] >= 0.0
            assert slide["max_drift_pct"] == pytest.approx(
                100 * slide["max_drift"] / listed["leg_length"], rel=1e-9)
        assert feet["locked"][foot]["slide"]["mean"] <= feet["unlocked"][foot]["slide"]["mean"]


LEG_TERMS = re.compile(r"ends (?P<start>\d+\.\d+) / (?P<end>\d+\.\d+) m \(RMS (?P<rms>\d+\.\d)%, "
                       r"max (?P<max>\d+\.\d)%, ends \d+\.\d% / \d+\.\d% of a leg\), "
                       r"(?P<points>\d+) control points \((?P<method>\w+)\)")


def test_fit_prints_and_records_its_error_in_leg_terms(work, tmp_path):
    """The default fit: RMS, max and end gaps in metres and % of a leg on the clip's line
    and in the path file, the leg being the skeleton's thigh + shin."""
    result = check_ok(run_cli(tmp_path, "fit", work / "walk.bvh", "--out", "path.json"))
    line = LEG_TERMS.search(result.stdout)
    assert line, result.stdout
    fit = json.loads((tmp_path / "path.json").read_text())["fit"]
    quality = fit["quality"]
    clip = bvh.parse_bvh(work / "walk.bvh")
    assert quality["leg_length"] == pytest.approx(leg_length(clip.skeleton) * fit["scale"],
                                                  rel=1e-5)
    assert not quality["leg_estimated"]
    for name in ("rms", "max", "start_gap", "end_gap"):
        assert quality[f"{name}_pct_leg"] == pytest.approx(
            100 * quality[name] / quality["leg_length"], abs=1e-3)
    assert quality["rms"] == pytest.approx(fit["rms"], abs=1e-6)
    assert float(line["rms"]) == pytest.approx(quality["rms_pct_leg"], abs=0.051)
    assert int(line["points"]) == fit["control_points"] == quality["control_points"]
    assert quality["hugs"] and quality["good"] and quality["verdict"].startswith("Good fit")
    # Auto: through the actor's start and end, with few points
    assert fit["method"] == "AUTO" and line["method"] == "auto"
    assert max(quality["start_gap"], quality["end_gap"]) < 1e-4 * quality["leg_length"]
    assert fit["control_points"] <= quality["point_cap"]


def test_a_poor_fit_says_so_and_what_to_try(work, tmp_path):
    """The cubic polynomial of the walk with a pause ends far from the actor: the line and
    the path file say it is a poor abstraction and what to try."""
    result = check_ok(run_cli(tmp_path, "fit", work / "walk.bvh", "--out", "path.json",
                              "--method", "polynomial"))
    quality = json.loads((tmp_path / "path.json").read_text())["fit"]["quality"]
    assert not quality["good"] and quality["start_gap_pct_leg"] > 5.0
    assert quality["verdict"].startswith("Poor abstraction of the motion")
    assert quality["verdict"] in result.stdout and "Try the Auto fit" in result.stdout


def test_report_json_carries_the_fit_quality(bent):
    report = json.loads(bent["report"].read_text())
    recorded = bent["document"]["fit"]["quality"]
    measured = report["fit"]["quality"]
    for name in ("rms", "max", "start_gap", "end_gap", "leg_length"):
        assert measured[name] == pytest.approx(recorded[name], abs=1e-5), name
    assert measured["verdict"] == recorded["verdict"]


def test_preview_png(bent):
    data = bent["preview"].read_bytes()
    assert data[:8] == PNG_MAGIC and data[12:16] == b"IHDR"
    size = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert size == PREVIEW_SIZE
    assert not [p.name for p in bent["preview"].parent.iterdir() if p.name.startswith(".")]


# --- other output formats -------------------------------------------------------------------

CHECK_BLEND = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, sys.argv[1])
    import batch
    import bpy
    batch.load_addon()  # registers Object.mocap_path, as the CLI does
    bpy.ops.wm.open_mainfile(filepath=sys.argv[2])
    from mocap_path.blender import solver
    from mocap_path.blender.io import read_curve
    ob = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    s = ob.mocap_path
    action = ob.animation_data.action if ob.animation_data else None
    print("RESULT " + json.dumps({
        "bound": s.is_bound, "bone": s.bone, "status": s.status,
        "curve": s.curve.name if s.curve else None,
        "ghost": s.ghost.name if s.ghost else None,
        "output_is_active": action is not None and action == s.output_action,
        "source_kept": s.source_action is not None and s.source_action != s.output_action,
        "original_points": len(s.original_points),
        "curve_points": read_curve(s.curve).points.tolist(),
        "resolves": solver.resolve(ob),
    }), flush=True)
    batch._exit(0)  # the bpy 4.5 module can hang in interpreter teardown
""")


def test_blend_output_keeps_the_binding(work, bent, tmp_path):
    (tmp_path / "bent_path.json").write_text(json.dumps(bent["bent"]))
    check_ok(run_cli(tmp_path, "apply", work / "walk.bvh", "--path", "bent_path.json",
                     "--out", "walk.blend"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bent_path.json", "walk.blend"]
    blend = str(tmp_path / "walk.blend")  # absolute: bpy 4.5 resolves relative paths elsewhere
    result = subprocess.run([PYTHON, "-c", CHECK_BLEND, str(REPO_ROOT), blend],
                            cwd=tmp_path, capture_output=True, text=True, timeout=120)
    lines = [line for line in result.stdout.splitlines() if line.startswith("RESULT ")]
    assert result.returncode == 0 and lines, f"{result.stdout}\n{result.stderr}"
    data = json.loads(lines[-1][len("RESULT "):])
    assert data["bound"] and data["curve"] and data["ghost"]
    assert data["bone"] == bent["document"]["fit"]["bone"]
    assert data["output_is_active"] and data["source_kept"]
    assert data["original_points"] == len(bent["document"]["curve"]["points"])
    np.testing.assert_allclose(data["curve_points"], bent["bent"]["curve"]["points"], atol=1e-5)
    assert data["resolves"] and data["status"] == "LIVE"


@pytest.mark.parametrize("suffix", [".fbx", ".glb"])
def test_baked_exports_are_written(suffix, work, walk_fit, tmp_path):
    check_ok(run_cli(tmp_path, "apply", work / "walk.bvh", "--path", walk_fit,
                     "--out", f"walk{suffix}"))
    assert [p.name for p in tmp_path.iterdir()] == [f"walk{suffix}"]
    data = (tmp_path / f"walk{suffix}").read_bytes()
    assert len(data) > 1000
    assert data.startswith(b"Kaydara FBX Binary" if suffix == ".fbx" else b"glTF")


def _turn_degrees(positions: np.ndarray) -> float:
    """Heading change (degrees) between the root's travel over 10-40% and 70-100% of a clip."""
    count = len(positions)
    early = positions[int(0.4 * count), :2] - positions[int(0.1 * count), :2]
    late = positions[-1, :2] - positions[int(0.7 * count), :2]
    cross = early[0] * late[1] - early[1] * late[0]
    return float(np.degrees(np.arctan2(cross, early @ late)))


def imported_armature(path: Path):
    """The armature of an exported ``.fbx`` or ``.glb``, imported by Blender's importer
    (at the scene's frame rate)."""
    if path.suffix == ".fbx":
        bpy.ops.import_scene.fbx(filepath=str(path))
    else:
        bpy.ops.import_scene.gltf(filepath=str(path))
    return next(o for o in bpy.data.objects if o.type == "ARMATURE")


@pytest.mark.parametrize("suffix", [".fbx", ".glb"])
def test_baked_exports_carry_the_bent_motion(suffix, work, bent, tmp_path, clean_scene):
    """Read back, the FBX / GLB plays the bent walk (its root turns 90° left), not the
    source and not a still pose."""
    (tmp_path / "bent_path.json").write_text(json.dumps(bent["bent"]))
    check_ok(run_cli(tmp_path, "apply", work / "walk.bvh", "--path", "bent_path.json",
                     "--out", f"walk{suffix}"))
    source = bvh.parse_bvh(work / "walk.bvh")
    bone = bent["document"]["fit"]["bone"]
    root = bvh.joint_positions(source)[:, source.skeleton.index(bone)]
    straight = _turn_degrees(to_blender(root, bent["document"]["fit"]["scale"]))
    assert abs(straight) < 20.0  # the source walks straight on
    ob = imported_armature(tmp_path / f"walk{suffix}")
    assert ob.animation_data is not None and ob.animation_data.action is not None
    if suffix == ".glb":
        assert len(bpy.data.actions) == 1, [a.name for a in bpy.data.actions]
    first, last = (int(round(f)) for f in ob.animation_data.action.frame_range)
    scene = bpy.context.scene
    positions = []
    for frame in range(first, last + 1):
        scene.frame_set(frame)
        positions.append(np.array((ob.matrix_world @ ob.pose.bones[bone].matrix).translation))
    assert _turn_degrees(np.array(positions)) == pytest.approx(90.0, abs=25.0)


# --- bad input --------------------------------------------------------------------------------
# Each case runs in its own folder holding walk.bvh, walk_path.json and an empty ``out``
# folder; all are run at once by one module fixture (each costs a Python + bpy start).


def _motion_line(text: str) -> int:
    """0-based index of the MOTION line."""
    return text.split("\n").index("MOTION")


def _edit_frame(text: str, frame: int, edit) -> tuple[str, int]:
    """Text with frame line ``frame`` (0-based) replaced by edit(values); its 1-based line."""
    lines = text.split("\n")
    index = _motion_line(text) + 3 + frame
    lines[index] = " ".join(edit(lines[index].split()))
    return "\n".join(lines), index + 1


def _bad_bvh(kind: str, walk: str) -> tuple[str, int | None, str]:
    """(file text, line the error must name or None, text the message must contain)."""
    motion = _motion_line(walk)
    if kind == "truncated":
        lines = walk.split("\n")[: motion + 3 + 50]
        return "\n".join(lines) + "\n", motion + 3 + 50 + 1, "truncated"
    if kind == "value_count":
        text, line = _edit_frame(walk, 10, lambda values: values[:-1])
        return text, line, "values"
    if kind == "not_a_number":
        text, line = _edit_frame(walk, 20, lambda values: [*values[:5], "abc", *values[6:]])
        return text, line, "abc"
    if kind == "empty":
        return "", 1, "empty"
    if kind == "no_motion":
        return "\n".join(walk.split("\n")[:motion]) + "\n", None, "MOTION"
    lines = walk.split("\n")
    if kind == "zero_frames":  # Blender's importer raised IndexError
        return "\n".join([*lines[:motion + 1], "Frames: 0", lines[motion + 2], ""]), \
            motion + 2, "at least one frame"
    if kind == "frame_time_tiny":  # Blender refused the scene's frame rate
        lines[motion + 2] = "Frame Time: 1e-300"
        return "\n".join(lines), motion + 3, "out of range"
    if kind == "offset_huge":  # Blender's importer failed to invert a matrix
        index = next(i for i, line in enumerate(lines) if "OFFSET" in line and i > 3)
        lines[index] = "OFFSET 1e200 0 0"
        return "\n".join(lines), index + 1, "OFFSET"
    if kind == "duplicate_names":  # the right thigh got the left thigh's rotations
        text = walk.replace("JOINT RightUpLeg", "JOINT LeftUpLeg")
        text = text.replace("JOINT RightLeg", "JOINT LeftLeg")
        index = [i for i, line in enumerate(text.split("\n"))
                 if line.strip() == "JOINT LeftUpLeg"][1]
        return text, index + 1, "used twice"
    raise ValueError(kind)


def _bad_path_json(kind: str, walk_path: dict) -> tuple[bytes, str, int | None]:
    """(file bytes, text the message must contain, line it must name or None)."""
    document = json.loads(json.dumps(walk_path))
    if kind == "not_json":
        return b'{\n  "format": "mocap-path/1",\n  "curve": [1, 2,,\n}\n', "JSON", 3
    if kind == "not_text":
        return b"\xff\xfe garbage", "UTF-8", None
    if kind == "other_format":
        document["format"] = "geojson"
        return json.dumps(document).encode(), "geojson", None
    if kind == "not_an_object":
        return b"[1, 2, 3]", "mocap-path/1", None
    if kind == "too_few_points":
        document["curve"]["points"] = document["curve"]["points"][:2]
        document["curve"]["weights"] = document["curve"]["weights"][:2]
        return json.dumps(document).encode(), "too few", None
    if kind == "bezier_one_point":
        document["curve"] = {"type": "BEZIER", "points": [
            {"co": [0, 0, 0], "left": [-1, 0, 0], "right": [1, 0, 0]}]}
        return json.dumps(document).encode(), "at least 2", None
    if kind == "unknown_bone":
        document["fit"]["bone"] = "NoSuchBone"
        return json.dumps(document).encode(), "NoSuchBone", None
    if kind == "nested_deep":
        return b"[" * 100_000 + b"]" * 100_000, "nested", None
    if kind == "points_huge":  # ran with the root collapsed to a point
        document["curve"]["points"] = [[c * 1e10 for c in p] for p in document["curve"]["points"]]
        return json.dumps(document).encode(), "point", None
    edits = {"frames_one": ("frames", [1]), "frames_fraction": ("frames", [1.5, 100]),
             "scale_nan": ("scale", float("nan")), "scale_infinite": ("scale", float("inf")),
             "scale_huge": ("scale", 1e300), "follow_height_text": ("follow_height", "no"),
             "degree_true": ("degree", True), "degree_fraction": ("degree", 3.7)}
    key, value = edits[kind]
    document["fit"][key] = value
    return json.dumps(document).encode(), key, None


BAD_BVH = ("missing", "truncated", "value_count", "not_a_number", "empty", "no_motion",
           "zero_frames", "frame_time_tiny", "offset_huge", "duplicate_names")
BAD_PATH_JSON = ("missing", "not_json", "not_text", "other_format", "not_an_object",
                 "too_few_points", "bezier_one_point", "unknown_bone", "nested_deep",
                 "points_huge", "frames_one", "frames_fraction", "scale_nan",
                 "scale_infinite", "scale_huge", "follow_height_text", "degree_true",
                 "degree_fraction")
BAD_OUTPUT = ("fit_out", "apply_out", "report", "preview", "output_format", "fit_bone",
              "report_folder")
BAD_CASES = ([f"bvh-{kind}-{command}" for kind in BAD_BVH for command in ("fit", "apply")]
             + [f"json-{kind}" for kind in BAD_PATH_JSON] + [f"out-{kind}" for kind in BAD_OUTPUT])


def _prepare_bad_case(case: str, folder: Path) -> dict:
    """Write the case's files into ``folder``; what to run and what the error must say."""
    group, kind = case.split("-")[:2]
    out = folder / "out"
    spec = {"target": out / "walk.bvh", "line": None, "regex": None}
    walk_args = ["apply", "walk.bvh", "--path", "walk_path.json", "--out", "out/walk.bvh"]
    if group == "bvh":
        name, mention = f"{kind}.bvh", "no such"
        if kind != "missing":
            text, spec["line"], mention = _bad_bvh(kind, (folder / "walk.bvh").read_text())
            (folder / name).write_text(text)
        if kind == "no_motion":
            spec["regex"] = rf"{re.escape(name)}:\d+: "
        if case.endswith("-fit"):
            spec["target"] = out / "path.json"
            spec["args"] = ["fit", name, "--out", "out/path.json"]
        else:
            spec["args"] = ["apply", name, *walk_args[2:]]
        spec["mentions"] = [name, mention]
    elif group == "json":
        name, mention = f"{kind}.json", "cannot read"
        if kind != "missing":
            data, mention, spec["line"] = _bad_path_json(
                kind, json.loads((folder / "walk_path.json").read_text()))
            (folder / name).write_bytes(data)
        spec["args"] = ["apply", "walk.bvh", "--path", name, "--out", "out/walk.bvh"]
        spec["mentions"] = [name, mention]
    elif kind == "fit_out":
        spec["target"] = folder / "missing" / "path.json"
        spec["args"], spec["mentions"] = ["fit", "walk.bvh", "--out", "missing/path.json"], [
            "missing", "folder"]
    elif kind == "fit_bone":
        spec["target"] = out / "path.json"
        spec["args"] = ["fit", "walk.bvh", "--bone", "NoSuchBone", "--out", "out/path.json"]
        spec["mentions"] = ["walk.bvh", "NoSuchBone"]
    elif kind == "apply_out":
        spec["target"] = folder / "missing" / "walk.bvh"
        spec["args"], spec["mentions"] = [*walk_args[:-1], "missing/walk.bvh"], ["missing"]
    elif kind == "output_format":
        spec["target"] = out / "walk.txt"
        spec["args"], spec["mentions"] = [*walk_args[:-1], "out/walk.txt"], ["walk.txt", "format"]
    elif kind == "report_folder":  # one clip, --report naming an existing folder
        spec["args"] = [*walk_args, "--report", "out"]
        spec["mentions"] = ["--report", "folder"]
    else:  # --report / --preview into a missing folder: nothing may be written at all
        option = {"report": "--report", "preview": "--preview"}[kind]
        spec["args"] = [*walk_args, option, f"missing/{kind}.file"]
        spec["mentions"] = ["missing", option]
    return spec


@pytest.fixture(scope="module")
def bad_runs(work, walk_fit, tmp_path_factory) -> dict:
    """case -> (CompletedProcess, case folder, spec), all cases run concurrently."""
    specs = {}
    for case in BAD_CASES:
        folder = tmp_path_factory.mktemp(case)
        shutil.copy(work / "walk.bvh", folder / "walk.bvh")
        shutil.copy(walk_fit, folder / "walk_path.json")
        (folder / "out").mkdir()
        specs[case] = folder, _prepare_bad_case(case, folder)
    with ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 1)) as pool:
        futures = {case: pool.submit(run_cli, folder, *spec["args"])
                   for case, (folder, spec) in specs.items()}
        return {case: (futures[case].result(), *specs[case]) for case in BAD_CASES}


@pytest.mark.parametrize("case", BAD_CASES)
def test_bad_input(case, bad_runs):
    """Exit code 2, one ``error:`` line saying what and where, no output, no stray files."""
    result, folder, spec = bad_runs[case]
    errors = result.stderr.strip().splitlines()
    assert result.returncode == 2, f"exit {result.returncode}\n{result.stdout}\n{result.stderr}"
    assert len(errors) == 1 and errors[0].startswith("error: "), result.stderr
    for mention in spec["mentions"]:
        assert mention in errors[0], (mention, errors[0])
    if spec["line"] is not None:
        assert f":{spec['line']}:" in errors[0], (spec["line"], errors[0])
    if spec["regex"]:
        assert re.search(spec["regex"], errors[0]), errors[0]
    assert not spec["target"].exists()
    assert list((folder / "out").iterdir()) == [], "stray files in the output folder"
    assert not (folder / "missing").exists()


# --- many clips ---------------------------------------------------------------------------------


@pytest.mark.parametrize("jobs", [1, 2])
def test_folder_batch_with_one_broken_clip(jobs, work, tmp_path):
    clips, fits, outs = (tmp_path / name for name in ("clips", "fits", "outs"))
    for folder in (clips, fits, outs):
        folder.mkdir()
    walk = (work / "walk.bvh").read_text()
    (clips / "walk_a.bvh").write_text(walk)
    (clips / "walk_b.bvh").write_text(walk)
    broken, broken_line, _ = _bad_bvh("value_count", walk)
    (clips / "broken.bvh").write_text(broken)
    good = {"walk_a.bvh", "walk_b.bvh"}

    def check(result, produced: Path, suffix: str) -> None:
        assert result.returncode == 1, f"{result.stdout}\n{result.stderr}"
        assert "1 of 3 clips failed" in result.stderr, result.stderr
        lines = progress_lines(result.stdout)
        matches = [PROGRESS_LINE.match(line) for line in lines]
        assert all(matches) and len(lines) == 3, lines
        assert {m["ok"] for m in matches if m["ok"]} == good
        failed = [text for text, m in zip(lines, matches, strict=True) if m["fail"]]
        assert len(failed) == 1, failed
        assert "broken.bvh" in failed[0] and f":{broken_line}:" in failed[0], failed
        assert sorted(p.name for p in produced.iterdir()) == sorted(
            name.replace(".bvh", suffix) for name in good)

    # a folder in, a folder out
    result = run_cli(tmp_path, "fit", "clips", "--out", "fits", "--jobs", jobs)
    check(result, fits, ".json")
    shutil.copy(fits / "walk_a.json", fits / "broken.json")  # the clip, not its path, is bad
    # a glob in (options first), a path JSON per clip from a folder, a report per clip
    # (and a preview each with parallel workers) into folders
    reports, previews = tmp_path / "reports", tmp_path / "previews"
    reports.mkdir()
    previews.mkdir()
    extra = ["--preview", "previews"] if jobs > 1 else []
    result = run_cli(tmp_path, "apply", "--jobs", jobs, "--path", "fits", "--out", "outs",
                     "--report", "reports", *extra, "clips/*.bvh")
    check(result, outs, ".bvh")
    assert sorted(p.name for p in reports.iterdir()) == ["walk_a.report.json",
                                                          "walk_b.report.json"]
    for report_file in reports.iterdir():
        document = json.loads(report_file.read_text())
        assert document["frames"] > 0 and "feet" in document, sorted(document)
    assert sorted(p.name for p in previews.iterdir()) == (
        ["walk_a.png", "walk_b.png"] if jobs > 1 else [])
    # a report folder that does not exist: refused before any clip runs
    refused = run_cli(tmp_path, "apply", "clips", "--path", "fits", "--out", "outs",
                      "--report", "nowhere")
    assert refused.returncode == 2 and "nowhere" in refused.stderr, refused.stderr
    same = bvh.parse_bvh(outs / "walk_b.bvh")
    np.testing.assert_allclose(same.motion, bvh.parse_bvh(clips / "walk_b.bvh").motion,
                               atol=1e-2)
