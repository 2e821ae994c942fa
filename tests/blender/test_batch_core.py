"""The BVH-to-BVH route on the core alone (``--via core``, what ``auto`` picks for a .bvh
clip written as .json or .bvh) against Blender's importer and the add-on (``--via
blender``), run as a user runs them: ``batch.py`` in subprocesses.

Tolerances, and why they are not zero: Blender keeps F-curve keys and curve points in
float32 (the core reads the file's numbers exactly), so

* path JSON: control points within 1e-6 m (a float32 step at 10 m: both routes write the
  curve as Blender stores it), the same fit section, fit error within 1e-6 m;
* bent BVH: the same hierarchy and header, the same channels changed (Blender's float32
  keys also move a few others by a float32 step, which the core keeps); every joint's world
  position within 1 mm and world rotation within 0.25 degrees, the motion joint's own
  rotation within 0.01 degrees. On the real clips the routes agree to 0.03 mm and
  0.002 degrees (the 0.002 is Blender's: its float32 Euler keys near gimbal lock, Y at
  89.96 degrees on cmu_02_01 frame 330); the millimetre and the 0.25 degrees are the
  generated walk locked, whose knees are nearly straight at a few frames: there a 1e-7
  change of the input moves the locked knee 0.16 degrees in either route;
* the path file's fit section and the report: the same documents key by key
  (``same_document``: every key at every level, strings, flags and whole numbers equal,
  the verdicts word for word), their real numbers to ``tolerance``: lengths, seconds
  and frames to 1e-6 in the fit section (as the points) and 1e-5 in the report, speeds
  1e-4 m/s, slides and skating ratios 1e-4 % of a leg (a micrometre on a metre-long
  leg), a contact's largest drift 1e-3 % of a leg (10 micrometres), the fit's % of a
  leg 1e-3 (written to 3 decimals: a float32 step may carry it over the rounding); the
  timings' stages the same, not their seconds.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from core import bvh
from tests.blender.test_batch import BATCH, bend_nurbs, check_ok, run_cli

CLIPS = ["generated", "generated u-turn", "cmu_02_01_walk_straight.bvh",
         "bandai2_walk_turn_left_normal_007.bvh"]  # the u-turn: Auto's adaptive knots
POINT_TOLERANCE = 1e-6  # metres
POSITION_TOLERANCE = 1e-3  # metres, any joint
ROTATION_TOLERANCE = 0.25  # degrees, any joint's world rotation
MOTION_ROTATION_TOLERANCE = 0.01  # degrees, the motion joint's local rotation
SLIDE_TOLERANCE = 1e-4  # % of a leg per frame (a micrometre on a metre-long leg)
DRIFT_TOLERANCE = 1e-3  # % of a leg over a contact (10 micrometres on a metre-long leg)


def tolerance(key: str, metres: float) -> float:
    """How far a real number of the fit section or the report may differ, by its key
    (``metres``: for lengths, seconds and frames)."""
    if key.endswith("_pct_leg"):
        return 1e-3 + 1e-9
    if key.endswith("max_drift_pct"):
        # a distance over a whole contact, not a per-frame slide: as close as the two
        # routes' joint positions, which agree to micrometres (a timed clip on bpy 4.5:
        # 1.0e-4 % of a leg apart, from the float32 keys the Blender route reads back)
        return DRIFT_TOLERANCE
    if key.endswith(("_pct", "skating_ratio")):
        return SLIDE_TOLERANCE
    if key.endswith("_per_s"):
        return 1e-4  # m/s
    return metres


def same_document(core, blender, metres: float = 1e-5, where: str = "") -> list[str]:
    """Where the core's document differs from Blender's: a key missing on either side,
    another type (1 is not 1.0), text or whole number, or a real number off by more than
    ``tolerance`` (``timings_s``: the stages alone)."""
    if isinstance(blender, dict):
        if not isinstance(core, dict) or core.keys() != blender.keys():
            return [f"{where}: keys {sorted(core) if isinstance(core, dict) else core} != "
                    f"{sorted(blender)}"]
        if where.endswith("timings_s"):
            return []
        return [gap for key in blender
                for gap in same_document(core[key], blender[key], metres, f"{where}.{key}")]
    if isinstance(blender, list):
        if not isinstance(core, list) or len(core) != len(blender):
            return [f"{where}: {core} != {blender}"]
        return [gap for k, (a, b) in enumerate(zip(core, blender, strict=True))
                for gap in same_document(a, b, metres, f"{where}[{k}]")]
    if type(core) is float and type(blender) is float:
        if abs(core - blender) > tolerance(where.rsplit(".", 1)[-1], metres):
            return [f"{where}: {core!r} != {blender!r}"]
        return []
    if type(core) is not type(blender) or core != blender:
        return [f"{where}: {core!r} != {blender!r}"]
    return []

BLOCK_BPY = textwrap.dedent("""
    import runpy, sys

    class _Refuse:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in {"bpy", "mathutils", "bpy_extras", "bmesh"}:
                raise ImportError(f"{name} may not load on the core route")
            return None

    sys.meta_path.insert(0, _Refuse())
    batch, *arguments = sys.argv[1:]
    sys.argv = [batch, *arguments]
    runpy.run_path(batch, run_name="__main__")
""")


def clip_file(name: str, work: Path, request) -> Path:
    if name == "generated":
        return work / "walk.bvh"
    if name == "generated u-turn":
        return work / "u_turn.bvh"
    return request.getfixturevalue("shared_clip")(name)


def geodesic_degrees(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cosine = (np.einsum("...ij,...ij->...", a, b) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)))


def changed_columns(clip: bvh.BvhClip, source: bvh.BvhClip) -> set[int]:
    return set(np.flatnonzero(np.abs(clip.motion - source.motion).max(axis=0) > 1e-9).tolist())


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    from core.sample_clip import make_u_turn_clip, make_walk_clip

    folder = tmp_path_factory.mktemp("core_route")
    bvh.write_bvh(folder / "walk.bvh", make_walk_clip())
    bvh.write_bvh(folder / "u_turn.bvh", make_u_turn_clip())
    return folder


@pytest.mark.parametrize("name", CLIPS)
def test_core_fit_equals_blender_fit(name, work, tmp_path, request):
    source = clip_file(name, work, request)
    check_ok(run_cli(tmp_path, "fit", source, "--out", "blender.json", "--via", "blender"))
    check_ok(run_cli(tmp_path, "fit", source, "--out", "core.json", "--via", "core"))
    blender, core = (json.loads((tmp_path / f"{via}.json").read_text())
                     for via in ("blender", "core"))
    for key in ("format", "space", "up"):
        assert core[key] == blender[key]
    assert {k: v for k, v in core["curve"].items() if k != "points"} == \
        {k: v for k, v in blender["curve"].items() if k != "points"}
    gap = np.abs(np.array(core["curve"]["points"]) - np.array(blender["curve"]["points"]))
    assert gap.max() <= POINT_TOLERANCE, gap.max()
    assert core["fit"]["method"] == "AUTO"  # the default, on both routes
    assert same_document(core["fit"], blender["fit"], POINT_TOLERANCE) == []


@pytest.mark.parametrize("feet", ["off", "lock"])
@pytest.mark.parametrize("name", CLIPS)
def test_core_apply_equals_blender_apply(name, feet, work, tmp_path, request):
    source = clip_file(name, work, request)
    check_ok(run_cli(tmp_path, "fit", source, "--out", "path.json", "--via", "blender"))
    bent = bend_nurbs(json.loads((tmp_path / "path.json").read_text()))
    (tmp_path / "bent.json").write_text(json.dumps(bent))
    for via in ("blender", "core"):
        check_ok(run_cli(tmp_path, "apply", source, "--path", "bent.json", "--out",
                         f"{via}.bvh", "--report", f"{via}.report.json", "--feet", feet,
                         "--via", via))
    original = bvh.parse_bvh(source)
    blender, core = (bvh.parse_bvh(tmp_path / f"{via}.bvh") for via in ("blender", "core"))
    head = [(tmp_path / f"{via}.bvh").read_text().split("MOTION")[0]
            for via in ("blender", "core")]
    assert head[0] == head[1] == original.hierarchy_text
    assert core.frame_time_text == blender.frame_time_text == original.frame_time_text
    # Blender's float32 keys move channels the solve leaves alone by float32 rounding (the
    # generated walk's height by up to 1.2e-6 m: bone-space keys mix in the root's travel);
    # the core keeps them exactly
    moved, rounded = changed_columns(core, original), changed_columns(blender, original)
    assert moved <= rounded
    kinds = [name for channels in original.skeleton.channels for name in channels]
    scale = json.loads((tmp_path / "path.json").read_text())["fit"]["scale"]
    for column in rounded - moved:
        step = np.abs(blender.motion[:, column] - original.motion[:, column]).max()
        limit = 1e-5 / scale if kinds[column].endswith("position") else 1e-3  # m, degrees
        assert step <= limit, (kinds[column], step)

    world = [bvh.forward_kinematics(clip) for clip in (blender, core)]
    position = np.abs(world[0][..., :3, 3] - world[1][..., :3, 3]).max() * scale
    rotation = geodesic_degrees(world[0][..., :3, :3], world[1][..., :3, :3]).max()
    motion = original.skeleton.index(bent["fit"]["bone"])
    own = geodesic_degrees(bvh.joint_rotation_matrices(blender, motion),
                           bvh.joint_rotation_matrices(core, motion)).max()
    assert position <= POSITION_TOLERANCE, f"{position * 1e3:.3f} mm"
    assert rotation <= ROTATION_TOLERANCE, f"{rotation:.4f} degrees"
    assert own <= MOTION_ROTATION_TOLERANCE, f"{own:.5f} degrees"

    reports = [json.loads((tmp_path / f"{via}.report.json").read_text())
               for via in ("blender", "core")]
    assert reports[0]["format"] == "mocap-path-report/1"
    assert ("locked" in reports[0]["feet"]) == (feet == "lock")
    assert same_document(reports[1], reports[0]) == []


def test_core_route_never_loads_blender(work, tmp_path):
    """fit, and apply with Lock Feet and a report, in a Python where bpy cannot load."""
    def run(*arguments) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-c", BLOCK_BPY, str(BATCH), *map(str, arguments)],
                              cwd=tmp_path, capture_output=True, text=True, timeout=120)

    result = run("fit", work / "walk.bvh", "--out", "path.json")
    assert result.returncode == 0, result.stderr
    bent = bend_nurbs(json.loads((tmp_path / "path.json").read_text()))
    (tmp_path / "bent.json").write_text(json.dumps(bent))
    result = run("apply", work / "walk.bvh", "--path", "bent.json", "--out", "bent.bvh",
                 "--feet", "lock", "--report", "report.json")
    assert result.returncode == 0, result.stderr
    assert bvh.parse_bvh(tmp_path / "bent.bvh").num_frames == bvh.parse_bvh(
        work / "walk.bvh").num_frames
    assert "locked" in json.loads((tmp_path / "report.json").read_text())["feet"]
    result = run("apply", work / "walk.bvh", "--path", "bent.json", "--out", "bent.fbx")
    assert result.returncode != 0 and "may not load on the core route" in result.stderr


def test_via_core_refuses_what_needs_blender(work, tmp_path):
    check_ok(run_cli(tmp_path, "fit", work / "walk.bvh", "--out", "path.json"))
    for output, extra in (("walk.fbx", []), ("walk.blend", []),
                          ("walk.bvh", ["--preview", "walk.png"])):
        result = run_cli(tmp_path, "apply", work / "walk.bvh", "--path", "path.json",
                         "--out", output, "--via", "core", *extra)
        assert result.returncode == 2, result.stderr
        errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
        assert len(errors) == 1 and "--via core" in errors[0] and "needs Blender" in errors[0]
        assert not (tmp_path / output).exists()


def test_same_document_names_every_difference():
    blender = {"fit": {"rms": 0.01, "verdict": "Good fit", "quality": {"rms_pct_leg": 1.25}},
               "timings_s": {"fit": 1.0}, "frames": [1, 2]}
    assert same_document(json.loads(json.dumps(blender)), blender) == []
    changed = {"fit": {"rms": 0.0102, "verdict": "Poor", "quality": {"rms_pct_leg": 1.2505}},
               "timings_s": {"fit": 9.0}, "frames": [1.0, 2]}
    gaps = same_document(changed, blender)
    assert [gap.split(":")[0] for gap in gaps] == [".fit.rms", ".fit.verdict", ".frames[0]"]
    assert same_document({"fit": {}}, {"fit": {"rms": 0.01}}) == [
        ".fit: keys [] != ['rms']"]


def scaled_curve(document: dict, factor: float) -> dict:
    """The path document with its curve scaled ``factor`` on the floor about its start."""
    result = json.loads(json.dumps(document))
    points = np.array(result["curve"]["points"])
    points[:, :2] = points[0, :2] + factor * (points[:, :2] - points[0, :2])
    result["curve"]["points"] = points.tolist()
    return result


def timing_options(kind: str, frames: int, length: float) -> list[str]:
    """The timing of one comparison: Length: Curve (on the curve scaled 1.7x; ``cycle``:
    with a given loop window, see the test), or a mark
    at half the curve on 42% of the frames and the end on 90% (Length: Curve; the
    generated walk's half is where its stop starts: 85% would need 1.46x from the mark),
    or a speed."""
    if kind in ("curve", "cycle"):
        return ["--length", "curve"]
    if kind == "marks":
        return ["--length", "curve", "--mark", f"{0.5 * length}@{round(0.42 * frames)}",
                "--end-frame", str(round(0.9 * frames))]
    return ["--speed", "1.15"]


TIMED_CLIPS = ["generated", "cmu_02_01_walk_straight.bvh"]


@pytest.mark.parametrize("kind", ["curve", "cycle", "marks", "speed"])
@pytest.mark.parametrize("name", TIMED_CLIPS)
def test_core_timed_apply_equals_blender_timed_apply(name, kind, work, tmp_path, request):
    """Length: Curve, marks and a speed: the same frames, poses and report (with its
    ``timing`` section) on both routes."""
    source = clip_file(name, work, request)
    check_ok(run_cli(tmp_path, "fit", source, "--out", "path.json", "--via", "core"))
    document = json.loads((tmp_path / "path.json").read_text())
    target = scaled_curve(document, 1.7 if kind in ("curve", "cycle") else 1.0)
    (tmp_path / "target.json").write_text(json.dumps(target))
    from core import path_json
    from core.arc_length import ArcLengthTable

    length = ArcLengthTable.for_curve(path_json.curve_from_dict(target["curve"])).length
    original = bvh.parse_bvh(source)
    options = timing_options(kind, original.num_frames, length)
    if kind == "cycle":  # the loop found, one frame later: a window given, not searched
        check_ok(run_cli(tmp_path, "apply", source, "--path", "target.json", "--out",
                         "found.bvh", "--report", "found.json", *options))
        first, last = json.loads((tmp_path / "found.json").read_text())["timing"]["loop"][
            "frames"]
        options += ["--cycle", f"{first + 1}:{last + 1}"]
    for via in ("blender", "core"):
        check_ok(run_cli(tmp_path, "apply", source, "--path", "target.json", "--out",
                         f"{via}.bvh", "--report", f"{via}.report.json", "--via", via,
                         *options))
    blender, core = (bvh.parse_bvh(tmp_path / f"{via}.bvh") for via in ("blender", "core"))
    head = [(tmp_path / f"{via}.bvh").read_text().split("MOTION")[0]
            for via in ("blender", "core")]
    assert head[0] == head[1] == original.hierarchy_text
    assert core.frame_time_text == blender.frame_time_text == original.frame_time_text
    assert core.num_frames == blender.num_frames != original.num_frames
    world = [bvh.forward_kinematics(clip) for clip in (blender, core)]
    scale = document["fit"]["scale"]
    position = np.abs(world[0][..., :3, 3] - world[1][..., :3, 3]).max() * scale
    rotation = geodesic_degrees(world[0][..., :3, :3], world[1][..., :3, :3]).max()
    assert position <= POSITION_TOLERANCE, f"{position * 1e3:.3f} mm"
    assert rotation <= ROTATION_TOLERANCE, f"{rotation:.4f} degrees"
    reports = [json.loads((tmp_path / f"{via}.report.json").read_text())
               for via in ("blender", "core")]
    assert reports[0]["timing"]["end_frame"] == core.num_frames
    if kind == "cycle":
        assert reports[0]["timing"]["loop"]["frames"] == [first + 1, last + 1]
    assert same_document(reports[1], reports[0]) == []
