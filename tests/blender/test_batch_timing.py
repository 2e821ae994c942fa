"""``batch.py apply`` with timing (issues 14 and 15): ``--length``, ``--cycle``,
``--end-frame``, ``--mark``, ``--speed`` and the path file's ``timing`` list, run as a
user runs them (subprocesses), on the generated walk (and a shared clip that skips
cleanly). Both routes giving the same result is ``test_batch_core.py``'s."""

from __future__ import annotations

import json
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pytest

from core import bvh, path_json
from tests.blender.test_batch import (
    PYTHON,
    REPO_ROOT,
    check_ok,
    curve_position,
    imported_armature,
    run_cli,
)

END_TOLERANCE = 0.25  # legs: the root's last ground position off the curve's end
MARK_TOLERANCE = 0.15  # legs: the root's closest point on the curve off the mark


def scaled(document: dict, factor: float) -> dict:
    """The path document with its curve scaled ``factor`` on the floor about its start."""
    result = json.loads(json.dumps(document))
    points = np.array(result["curve"]["points"])
    points[:, :2] = points[0, :2] + factor * (points[:, :2] - points[0, :2])
    result["curve"]["points"] = points.tolist()
    return result


def root_positions(path: Path, scale: float) -> np.ndarray:
    """(N, 3) the ROOT joint's world positions in Blender's world (x, -z, y) * scale."""
    world = bvh.forward_kinematics(bvh.parse_bvh(path))[:, 0, :3, 3]
    return np.stack([world[:, 0], -world[:, 2], world[:, 1]], axis=1) * scale


def errors_of(result: subprocess.CompletedProcess) -> list[str]:
    return [line for line in result.stderr.splitlines() if line.startswith("error:")]


@pytest.fixture(scope="module")
def walk(tmp_path_factory) -> dict:
    """The generated walk, its path file, the curve scaled 2x, and the leg and scale."""
    from core.sample_clip import make_walk_clip

    folder = tmp_path_factory.mktemp("timing")
    bvh.write_bvh(folder / "walk.bvh", make_walk_clip())
    check_ok(run_cli(folder, "fit", "walk.bvh", "--out", "path.json"))
    document = json.loads((folder / "path.json").read_text())
    (folder / "long.json").write_text(json.dumps(scaled(document, 2.0)))
    (folder / "short.json").write_text(json.dumps(scaled(document, 0.3)))
    check_ok(run_cli(folder, "apply", "walk.bvh", "--path", "path.json", "--out", "plain.bvh",
                     "--report", "plain.report.json"))
    plain = json.loads((folder / "plain.report.json").read_text())
    leg = next(iter(plain["contacts"].values()))["leg_length"]
    return {"folder": folder, "clip": folder / "walk.bvh", "document": document,
            "frames": bvh.parse_bvh(folder / "walk.bvh").num_frames, "leg": leg,
            "scale": document["fit"]["scale"],
            "length": curve_position(document["curve"], np.zeros(3))[2]}


def half_mark(walk) -> tuple[float, int, int]:
    """Half the curve on 42% of the frames and the end on 90%: the fitted curve holds
    still at the walk's stop, whose start is its half (the end on 85% would need 1.44x the
    clip's rate from the mark: refused, the end suggested on 168-236 of its 189 frames)."""
    frames = walk["frames"]
    return 0.5 * walk["length"], round(0.42 * frames), round(0.9 * frames)


def apply(walk, tmp_path, *options, path="path.json", out="out.bvh"):
    return run_cli(tmp_path, "apply", walk["clip"], "--path", walk["folder"] / path, "--out",
                   out, "--report", "report.json", *options)


def test_length_curve_walks_a_curve_twice_as_long_to_its_end(walk, tmp_path):
    check_ok(apply(walk, tmp_path, "--length", "curve", path="long.json"))
    clip = bvh.parse_bvh(tmp_path / "out.bvh")
    source = bvh.parse_bvh(walk["clip"])
    assert clip.hierarchy_text == source.hierarchy_text
    assert clip.frame_time_text == source.frame_time_text
    assert clip.num_frames > 1.6 * source.num_frames  # loops added
    long = json.loads((walk["folder"] / "long.json").read_text())["curve"]
    root = root_positions(tmp_path / "out.bvh", walk["scale"])
    end = path_json.curve_from_dict(long).evaluate(np.ones(1), 0)[0][0]
    gap = np.linalg.norm(root[-1, :2] - end[:2]) / walk["leg"]
    assert gap <= END_TOLERANCE, gap
    report = json.loads((tmp_path / "report.json").read_text())["timing"]
    assert report["length"] == "CURVE" and report["loop_count"] >= 2
    assert report["end_frame"] == clip.num_frames


def test_length_clip_is_the_default_and_untimed(walk, tmp_path):
    check_ok(apply(walk, tmp_path, path="long.json"))
    assert bvh.parse_bvh(tmp_path / "out.bvh").num_frames == walk["frames"]
    assert "timing" not in json.loads((tmp_path / "report.json").read_text())


def test_end_frame_is_the_last_frame(walk, tmp_path):
    end = round(0.85 * walk["frames"])
    check_ok(apply(walk, tmp_path, "--end-frame", end))
    clip = bvh.parse_bvh(tmp_path / "out.bvh")
    assert clip.num_frames == end  # scene frames 1..end
    report = json.loads((tmp_path / "report.json").read_text())["timing"]
    assert report["end_frame"] == end and report["marks"][-1]["frame"] == end


def test_mark_is_met_and_reported(walk, tmp_path):
    half, at, end = half_mark(walk)
    check_ok(apply(walk, tmp_path, "--length", "curve", "--mark", f"{half}@{at}", "--end-frame",
                   end))
    root = root_positions(tmp_path / "out.bvh", walk["scale"])
    _off, along, _length = curve_position(walk["document"]["curve"], root[at - 1])
    assert abs(along - half) / walk["leg"] <= MARK_TOLERANCE, (along, half)
    timing = json.loads((tmp_path / "report.json").read_text())["timing"]
    mark = timing["marks"][0]
    assert mark["frame"] == at and mark["distance"] == pytest.approx(half, abs=1e-6)
    assert abs(mark["reached"] - half) / walk["leg"] <= MARK_TOLERANCE
    assert len(timing["demanded_speed"]) == 2
    assert all(0.7 < speed < 1.4 for speed in timing["demanded_speed"])


def test_report_records_the_loop_warp_and_contacts(walk, tmp_path):
    check_ok(apply(walk, tmp_path, "--length", "curve", "--speed", "1.1", path="long.json"))
    report = json.loads((tmp_path / "report.json").read_text())
    timing = report["timing"]
    first, last = timing["loop"]["frames"]
    assert 1 <= first < last <= walk["frames"]
    assert 0.0 <= timing["loop"]["seam_error_pct_leg"] < 10.0
    assert timing["loop_count"] >= 2 and abs(timing["travel_scale"] - 1.0) <= 0.1
    assert timing["speed"] == pytest.approx(1.1, rel=1e-6)
    assert timing["playback_rate"]["mean"] == pytest.approx(1.0 / timing["time_warp"])
    assert 0.75 <= timing["playback_rate"]["min"] <= timing["playback_rate"]["max"] <= 1.34
    assert timing["frames"] == timing["end_frame"] - timing["first_frame"] + 1
    assert set(timing["contacts"]) == set(report["contacts"])
    for foot in timing["contacts"].values():
        assert all(1 <= a <= b <= timing["end_frame"] for a, b in foot["intervals"])
    assert set(report["feet"]) == {"source", "unlocked"}
    assert "timing.marks" in report["units"]


def test_cycle_window_is_the_loop_played(walk, tmp_path):
    check_ok(apply(walk, tmp_path, "--length", "curve", path="long.json"))
    found = json.loads((tmp_path / "report.json").read_text())["timing"]["loop"]["frames"]
    first, last = found[0] + 1, found[1] + 1  # a window one frame later, still whole strides
    check_ok(apply(walk, tmp_path, "--length", "curve", "--cycle", f"{first}:{last}",
                   path="long.json"))
    timing = json.loads((tmp_path / "report.json").read_text())["timing"]
    assert timing["loop"]["frames"] == [first, last]


def test_path_file_timing_list_and_the_flags_over_it(walk, tmp_path):
    half, at, end = half_mark(walk)
    document = dict(walk["document"], length="curve",
                    timing=[{"distance": half, "frame": at}, {"distance": "end", "frame": end}])
    (tmp_path / "timed.json").write_text(json.dumps(document))
    check_ok(run_cli(tmp_path, "apply", walk["clip"], "--path", "timed.json", "--out",
                     "file.bvh", "--report", "file.json"))
    check_ok(run_cli(tmp_path, "apply", walk["clip"], "--path", walk["folder"] / "path.json",
                     "--out", "flags.bvh", "--length", "curve", "--mark", f"{half}@{at}",
                     "--end-frame", end))
    assert (tmp_path / "file.bvh").read_text() == (tmp_path / "flags.bvh").read_text()
    assert json.loads((tmp_path / "file.json").read_text())["timing"]["end_frame"] == end
    check_ok(run_cli(tmp_path, "apply", walk["clip"], "--path", "timed.json", "--out",
                     "over.bvh", "--end-frame", walk["frames"], "--length", "clip"))
    assert bvh.parse_bvh(tmp_path / "over.bvh").num_frames == walk["frames"]  # the file's
    # marks replaced, its length overridden
    speeded = dict(walk["document"], speed=1.25, length="clip")
    (tmp_path / "speed.json").write_text(json.dumps(speeded))
    check_ok(run_cli(tmp_path, "apply", walk["clip"], "--path", "speed.json", "--out",
                     "speed.bvh"))
    faster = bvh.parse_bvh(tmp_path / "speed.bvh").num_frames
    assert faster == pytest.approx(walk["frames"] / 1.25, abs=3)
    check_ok(run_cli(tmp_path, "apply", walk["clip"], "--path", "speed.json", "--out",
                     "one.bvh", "--speed", "1"))
    assert bvh.parse_bvh(tmp_path / "one.bvh").num_frames == walk["frames"]


@pytest.mark.parametrize("timing, message", [
    ([{"distance": -1, "frame": 50}], "distance: expected metres along the curve"),
    ([{"distance": 1.0, "frame": 50.5}], "frame: expected a whole scene frame"),
    ([{"frame": 50}], 'expected {"distance": D, "frame": F}'),
    ({"distance": 1.0}, "timing: expected a list"),
])
def test_bad_timing_in_the_path_file(walk, tmp_path, timing, message):
    (tmp_path / "bad.json").write_text(json.dumps(dict(walk["document"], timing=timing)))
    result = run_cli(tmp_path, "apply", walk["clip"], "--path", "bad.json", "--out", "out.bvh")
    assert result.returncode == 2
    errors = errors_of(result)
    assert len(errors) == 1 and message in errors[0] and "bad.json" in errors[0], errors
    assert not (tmp_path / "out.bvh").exists()


BAD_INPUTS = [
    (["--length", "curve", "--cycle", "60:20"], "long.json", "must come after its first"),
    (["--length", "curve", "--cycle", "5:900"], "long.json", "lies outside the clip"),
    (["--length", "curve", "--cycle", "17:46"], "short.json", "too short for this clip"),
    (["--cycle", "17:46"], "long.json", "with --length curve"),
    (["--cycle", "abc"], "long.json", "use auto or FIRST:LAST"),
    (["--mark", "3@120", "--mark", "2@150"], "path.json", "not further along the curve"),
    (["--mark", "99@100"], "path.json", "beyond the curve's end"),
    (["--mark", "1@0"], "path.json", "before the clip's first frame"),
    (["--mark", "3@20"], "path.json", "cannot be met"),
    (["--end-frame", "30"], "path.json", "x its rate"),
    (["--mark", "2m@100"], "path.json", "use DIST@FRAME"),
    (["--speed", "0"], "path.json", "--speed 0: use a number above 0"),
    (["--speed", "-2"], "path.json", "--speed -2: use a number above 0"),
]


@pytest.mark.parametrize("options, path, message", BAD_INPUTS,
                         ids=[" ".join(o) + f" {p}" for o, p, _ in BAD_INPUTS])
def test_bad_timing_input_is_refused(walk, tmp_path, options, path, message):
    check_refused(apply(walk, tmp_path, *options, path=path), message, tmp_path)


BLENDER_BAD = [BAD_INPUTS[k] for k in (0, 2, 5, 8, 11)]  # each kind once: the same checks


@pytest.mark.parametrize("options, path, message", BLENDER_BAD,
                         ids=[" ".join(o) + f" {p}" for o, p, _ in BLENDER_BAD])
def test_bad_timing_input_is_refused_on_the_blender_route(walk, tmp_path, options, path,
                                                          message):
    check_refused(apply(walk, tmp_path, *options, path=path, out="out.blend"), message,
                  tmp_path)


def check_refused(result: subprocess.CompletedProcess, message: str, folder: Path) -> None:
    """Exit 2, one ``error:`` line saying ``message``, nothing written."""
    assert result.returncode == 2, result.stderr
    errors = errors_of(result)
    assert len(errors) == 1 and message in errors[0], errors
    assert sorted(p.name for p in folder.iterdir()) == []


def test_bad_timing_flags_are_refused_before_a_folder_run(walk, tmp_path):
    clips = tmp_path / "clips"
    clips.mkdir()
    (clips / "a.bvh").write_bytes(walk["clip"].read_bytes())
    (tmp_path / "out").mkdir()
    for options, message in ((["--speed", "0"], "--speed 0"), (["--mark", "x"], "--mark 'x'"),
                             (["--cycle", "1-2"], "--cycle '1-2'")):
        result = run_cli(tmp_path, "apply", clips, "--path", walk["folder"] / "path.json",
                         "--out", "out", *options)
        assert result.returncode == 2 and message in errors_of(result)[0], result.stderr
        assert list((tmp_path / "out").iterdir()) == []


def test_cannot_meet_names_the_speed_it_needs(walk, tmp_path):
    result = apply(walk, tmp_path, "--mark", "3@20")
    error = errors_of(result)[0]
    assert "the clip would play at" in error and "beyond 0.75-1.33x" in error


def test_a_clip_with_nothing_to_loop_is_refused(shared_clip, tmp_path):
    dance = shared_clip("cmu_05_20_modern_dance_mb.bvh")
    check_ok(run_cli(tmp_path, "fit", dance, "--out", "path.json"))
    result = run_cli(tmp_path, "apply", dance, "--path", "path.json", "--out", "out.bvh",
                     "--length", "curve")
    assert result.returncode == 2
    errors = errors_of(result)
    assert len(errors) == 1 and "no loop worth the name" in errors[0], errors
    assert not (tmp_path / "out.bvh").exists()


def test_lock_feet_locks_the_timed_contacts(walk, tmp_path):
    check_ok(apply(walk, tmp_path, "--length", "curve", "--feet", "lock", path="long.json"))
    report = json.loads((tmp_path / "report.json").read_text())
    for foot, locked in report["feet"]["locked"].items():
        unlocked = report["feet"]["unlocked"][foot]["slide"]
        assert locked["slide"]["mean"] < 0.5 * unlocked["mean"], foot
    assert bvh.parse_bvh(tmp_path / "out.bvh").num_frames == report["timing"]["end_frame"]


def test_lock_feet_locks_the_timed_contacts_on_the_blender_route(walk, tmp_path):
    """The add-on's timed Lock Feet: the same measure as the core route's (its report),
    the locked slide under half the unlocked one, the timed frames written."""
    check_ok(apply(walk, tmp_path, "--length", "curve", "--feet", "lock", "--via", "blender",
                   path="long.json"))
    report = json.loads((tmp_path / "report.json").read_text())
    for foot, locked in report["feet"]["locked"].items():
        unlocked = report["feet"]["unlocked"][foot]["slide"]
        assert locked["slide"]["mean"] < 0.5 * unlocked["mean"], foot
    assert bvh.parse_bvh(tmp_path / "out.bvh").num_frames == report["timing"]["end_frame"]


@pytest.mark.parametrize("option", ["--root-motion", "--in-place"])
def test_root_options_with_timing(walk, tmp_path, option):
    check_ok(apply(walk, tmp_path, "--length", "curve", option, path="long.json"))
    clip = bvh.parse_bvh(tmp_path / "out.bvh")
    end = json.loads((tmp_path / "report.json").read_text())["timing"]["end_frame"]
    assert clip.num_frames == end > walk["frames"]
    travel = np.linalg.norm(np.diff(root_positions(tmp_path / "out.bvh", walk["scale"])[:, :2],
                                    axis=0), axis=1).sum()
    if option == "--in-place":  # the path's travel taken out of the ROOT
        assert travel < 0.1 * 2 * walk["length"]
    else:  # the new ROOT carries the travel: every joint's world as without the option
        check_ok(apply(walk, tmp_path, "--length", "curve", path="long.json", out="plain.bvh"))
        plain = bvh.forward_kinematics(bvh.parse_bvh(tmp_path / "plain.bvh"))
        grown = bvh.forward_kinematics(clip)[:, 1:]
        assert np.abs(plain[..., :3, 3] - grown[..., :3, 3]).max() < 1e-3 / walk["scale"]


CHECK_BLEND = textwrap.dedent("""
    import json, sys
    sys.path.insert(0, sys.argv[1])
    import batch
    import bpy
    batch.load_addon()
    bpy.ops.wm.open_mainfile(filepath=sys.argv[2])
    from mocap_path.blender import io, solver
    ob = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    s = ob.mocap_path
    resolves = solver.resolve(ob, force=True)
    bag = io.channelbag(s.output_action, s.output_action.slots.get(s.source_slot))
    frames = io.bone_key_frames(bag, s.fitted_bone)
    print("RESULT " + json.dumps({
        "length": s.length, "speed": s.speed, "status": s.status, "resolves": resolves,
        "marks": [[m.distance, m.frame] for m in s.marks],
        "last_key": float(frames[-1]),
        "markers": sorted(m.frame for m in bpy.context.scene.timeline_markers),
    }), flush=True)
    batch._exit(0)
""")


def test_blend_output_keeps_a_live_timed_binding(walk, tmp_path):
    half, at, end = half_mark(walk)
    check_ok(apply(walk, tmp_path, "--length", "curve", "--mark", f"{half}@{at}",
                   "--end-frame", end, "--speed", "0.9", out="out.blend"))
    result = subprocess.run([PYTHON, "-c", CHECK_BLEND, str(REPO_ROOT),
                             str(tmp_path / "out.blend")], cwd=tmp_path, capture_output=True,
                            text=True, timeout=120)
    lines = [line for line in result.stdout.splitlines() if line.startswith("RESULT ")]
    assert result.returncode == 0 and lines, f"{result.stdout}\n{result.stderr}"
    data = json.loads(lines[-1][len("RESULT "):])
    assert data["length"] == "CURVE" and data["speed"] == pytest.approx(0.9)
    assert data["status"] == "LIVE" and data["resolves"]
    assert [frame for _d, frame in data["marks"]] == [at, end]
    assert data["marks"][0][0] == pytest.approx(half, rel=1e-6)
    assert data["last_key"] == end  # the output's keys end on the end frame
    assert data["markers"] == [at, end]
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["timing"]["end_frame"] == end


def test_a_curve_only_file_with_length_curve_walks_to_its_end_on_both_routes(walk, tmp_path):
    """A drawn Poly curve alone (no fit section), ``"length": "curve"`` in the file: the
    character walks from its start to its end, and both routes write the same clip."""
    from tests.blender.test_batch_follow import curve_only, drawn_points

    path_file = curve_only(tmp_path, {"type": "POLY", "points": drawn_points()})
    document = json.loads(path_file.read_text())
    path_file.write_text(json.dumps(dict(document, length="curve")))
    for via in ("core", "blender"):
        check_ok(run_cli(tmp_path, "apply", walk["clip"], "--path", path_file, "--out",
                         f"{via}.bvh", "--via", via, "--report", f"{via}.json"))
    end = np.array(drawn_points()[-1])
    roots = [root_positions(tmp_path / f"{via}.bvh", walk["scale"]) for via in ("core", "blender")]
    assert len(roots[0]) == len(roots[1]) > walk["frames"]  # 7.1 m drawn, 5 m walked
    assert np.linalg.norm(roots[0][-1, :2] - end[:2]) / walk["leg"] <= END_TOLERANCE
    assert np.abs(roots[0] - roots[1]).max() < 1e-3
    from tests.blender.test_batch_core import same_document

    reports = [json.loads((tmp_path / f"{via}.json").read_text()) for via in ("core", "blender")]
    assert reports[0]["timing"]["length"] == "CURVE"
    assert same_document(reports[0], reports[1]) == []


@pytest.mark.parametrize("suffix", [".fbx", ".glb"])
def test_baked_exports_hold_the_timed_frames(walk, tmp_path, suffix, clean_scene):
    """A timed clip longer than the source is baked over its own frames, not the
    source's (the scene's end frame is the timed one's)."""
    import bpy

    check_ok(apply(walk, tmp_path, "--length", "curve", path="long.json", out=f"out{suffix}"))
    end = json.loads((tmp_path / "report.json").read_text())["timing"]["end_frame"]
    assert end > 1.6 * walk["frames"]
    ob = imported_armature(tmp_path / f"out{suffix}")
    first, last = ob.animation_data.action.frame_range
    # seconds: the glTF importer keys at its own scene's rate (24 fps here, the clip 30)
    fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
    frame_time = bvh.parse_bvh(walk["clip"]).frame_time
    assert (last - first) / fps == pytest.approx((end - 1) * frame_time, abs=1.5 / fps)


@pytest.mark.parametrize("end", [None, 400])
def test_length_curve_walks_round_a_closed_curve_to_the_end_frame(walk, tmp_path, end):
    """A closed curve has no end: `--length curve` walks it round at the clip's own pace
    to `--end-frame` (else to the clip's last frame), the same on both routes."""
    side = 1.5
    ring = {"format": "mocap-path/1", "curve": {
        "type": "POLY", "cyclic": True,
        "points": [[0, 0, 0], [side, 0, 0], [side, side, 0], [0, side, 0]]}}
    (tmp_path / "ring.json").write_text(json.dumps(ring))
    options = ["--length", "curve"] + ([] if end is None else ["--end-frame", str(end)])
    outputs = {}
    for via in ("core", "blender"):
        check_ok(run_cli(tmp_path, "apply", walk["clip"], "--path", "ring.json", "--out",
                         f"{via}.bvh", "--via", via, *options))
        outputs[via] = root_positions(tmp_path / f"{via}.bvh", walk["scale"])
    frames = walk["frames"] if end is None else end
    assert len(outputs["core"]) == len(outputs["blender"]) == frames
    np.testing.assert_allclose(outputs["core"], outputs["blender"], atol=1e-3)
    ground = outputs["core"][:, :2]
    assert np.all((ground > -0.4) & (ground < side + 0.4))  # round the ring, never off it
    walked = np.linalg.norm(np.diff(ground, axis=0), axis=1).sum()
    pace = walk["length"] / (walk["frames"] - 1)  # the clip's own, per frame
    assert walked == pytest.approx(pace * (frames - 1), rel=0.25)
    if end is not None:
        assert walked > 1.5 * 4 * side  # more than once round (1.7 laps)
