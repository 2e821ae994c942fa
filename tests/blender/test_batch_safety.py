"""The batch CLI never loses a user's file: collisions, failed writes, signals, workers.

Run as a user runs it (subprocesses, a temporary working folder), like test_batch.py.
Each test snapshots the folder (names and bytes) and checks what is left after the run:
refused runs leave it exactly as it was, failed writes leave every earlier file as it was,
and nothing hidden (temporaries, staging folders) remains.
"""

from __future__ import annotations

import hashlib
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from core import bvh
from core.sample_clip import make_walk_clip

REPO_ROOT = Path(__file__).resolve().parents[2]
BATCH = REPO_ROOT / "batch.py"
PYTHON = sys.executable


def run_cli(cwd: Path, *args, timeout: float = 180, **options) -> subprocess.CompletedProcess:
    return subprocess.run([PYTHON, str(BATCH), *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout, **options)


def snapshot(folder: Path) -> dict[str, str]:
    """Relative path -> sha1 of every file under ``folder`` (hidden ones too)."""
    return {str(path.relative_to(folder)): hashlib.sha1(path.read_bytes()).hexdigest()
            for path in sorted(folder.rglob("*")) if path.is_file() and not path.is_symlink()}


def hidden(folder: Path) -> list[str]:
    return [str(path) for path in folder.rglob(".*")]


def one_error_line(result: subprocess.CompletedProcess, code: int) -> str:
    assert result.returncode == code, f"exit {result.returncode}\n{result.stdout}\n{result.stderr}"
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    return lines[0]


@pytest.fixture(scope="module")
def clip_and_path(tmp_path_factory) -> tuple[Path, Path]:
    """The generated walk and its fitted path file."""
    folder = tmp_path_factory.mktemp("walk")
    bvh.write_bvh(folder / "walk.bvh", make_walk_clip())
    result = run_cli(folder, "fit", "walk.bvh", "--out", "walk_path.json")
    assert result.returncode == 0, result.stderr
    return folder / "walk.bvh", folder / "walk_path.json"


@pytest.fixture
def work(clip_and_path, tmp_path) -> Path:
    """walk.bvh, p.json, in/x.bvh, paths/x.json, a/x.bvh, b/x.bvh, links, out/ and old
    output files (o.bvh, r.json, v.png holding "OLD")."""
    clip, path = clip_and_path
    shutil.copy(clip, tmp_path / "walk.bvh")
    shutil.copy(path, tmp_path / "p.json")
    for folder in ("in", "paths", "a", "b", "out"):
        (tmp_path / folder).mkdir()
    for folder in ("in", "a", "b"):
        shutil.copy(clip, tmp_path / folder / "x.bvh")
    shutil.copy(path, tmp_path / "paths" / "x.json")
    (tmp_path / "link.bvh").symlink_to("walk.bvh")
    os.link(tmp_path / "walk.bvh", tmp_path / "hard.bvh")
    for name in ("o.bvh", "r.json", "v.png"):
        (tmp_path / name).write_text("OLD")
    return tmp_path


APPLY = ("apply", "walk.bvh", "--path", "p.json")
COLLISIONS = {
    "apply_out_is_input": [*APPLY, "--out", "walk.bvh"],
    "apply_out_dot": [*APPLY, "--out", "."],
    "apply_out_absolute": [*APPLY, "--out", "{work}/walk.bvh"],
    "apply_out_through_symlinked_input": ["apply", "link.bvh", "--path", "p.json",
                                          "--out", "walk.bvh"],
    "apply_out_is_symlink_to_input": [*APPLY, "--out", "link.bvh"],
    "apply_out_is_hard_link_of_input": [*APPLY, "--out", "hard.bvh"],
    "apply_out_differs_in_case": [*APPLY, "--out", "WALK.bvh"],
    "fit_out_is_input": ["fit", "walk.bvh", "--out", "walk.bvh"],
    "report_is_input": [*APPLY, "--out", "o.bvh", "--report", "walk.bvh"],
    "report_is_path_file": [*APPLY, "--out", "o.bvh", "--report", "p.json"],
    "preview_is_input": [*APPLY, "--out", "o.bvh", "--preview", "./walk.bvh"],
    "folder_out_is_input_folder": ["apply", "in", "--path", "paths", "--out", "in"],
    "report_is_out": [*APPLY, "--out", "o.bvh", "--report", "o.bvh"],
    "preview_is_out": [*APPLY, "--out", "o.bvh", "--preview", "o.bvh"],
    "report_is_preview": [*APPLY, "--out", "o.bvh", "--report", "v.png", "--preview", "v.png"],
    "two_inputs_one_stem_fit": ["fit", "*/x.bvh", "--out", "out"],
    "two_inputs_one_stem_apply": ["apply", "[ab]/x.bvh", "--path", "p.json", "--out", "out"],
}


@pytest.mark.parametrize("case", sorted(COLLISIONS))
def test_an_output_that_is_an_input_or_another_output_is_refused(case, work):
    """Exit 2, one error: line naming both files, and the folder exactly as it was."""
    before = snapshot(work)
    args = [arg.format(work=work) for arg in COLLISIONS[case]]
    error = one_error_line(run_cli(work, *args), 2)
    assert "would" in error or "same file" in error, error
    assert snapshot(work) == before
    assert hidden(work) == []


@pytest.mark.parametrize("args", [
    ["apply"],
    ["apply", "walk.bvh", "--path", "p.json", "--out", "o.bvh", "--bogus"],
    ["apply", "walk.bvh", "--path", "p.json", "--out", "o.bvh", "--feet", "maybe"],
    ["fit", "walk.bvh", "--out", "q.json", "--degree", "three"],
    ["transmogrify"],
])
def test_argparse_errors_are_one_error_line(args, work):
    result = run_cli(work, *args)
    error = one_error_line(result, 2)
    assert "usage" not in result.stderr + result.stdout, result.stderr
    assert len(error) > len("error: ") + 10, error


@pytest.mark.parametrize("option", [("--scale", "nan"), ("--scale", "inf"), ("--scale", "-1"),
                                    ("--scale", "1e300"), ("--jobs", "0")])
def test_number_options_out_of_range_are_refused(option, work):
    before = snapshot(work)
    error = one_error_line(run_cli(work, "fit", "walk.bvh", "--out", "q.json", *option), 2)
    assert option[0] in error, error
    assert snapshot(work) == before


def _without_write_permission() -> list[str]:
    """A command prefix under which root cannot write into a read-only folder either."""
    if os.geteuid() != 0:
        return []
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("running as root and setpriv is missing: root writes anywhere")
    return [setpriv, "--inh-caps=-dac_override,-fowner",
            "--bounding-set=-dac_override,-fowner"]


@pytest.mark.parametrize("many", [False, True])
def test_a_read_only_output_folder_is_found_before_the_solve(many, work):
    locked = work / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    before = snapshot(work)
    source = "in" if many else "walk.bvh"
    paths = "paths" if many else "p.json"
    out = "locked" if many else "locked/o.bvh"
    result = subprocess.run([*_without_write_permission(), PYTHON, str(BATCH), "apply", source,
                             "--path", paths, "--out", out], cwd=work, capture_output=True,
                            text=True, timeout=180)
    error = one_error_line(result, 2)
    assert "locked" in error and "cannot write" in error, error
    assert "parsing bvh" not in result.stdout  # refused before Blender's importer ran
    assert snapshot(work) == before


def _fail_the_report_write() -> str:
    """Python run as batch.py, with json.dump of the report raising ENOSPC (a full disk)."""
    return (
        "import errno, json, runpy, sys\n"
        "real = json.dump\n"
        "def dump(document, stream, **options):\n"
        "    if isinstance(document, dict) and 'timings_s' in document:\n"
        "        raise OSError(errno.ENOSPC, 'No space left on device')\n"
        "    return real(document, stream, **options)\n"
        "json.dump = dump\n"
        f"sys.argv = [{str(BATCH)!r}, *sys.argv[1:]]\n"
        f"runpy.run_path({str(BATCH)!r}, run_name='__main__')\n"
    )


def test_a_full_disk_while_writing_the_report_keeps_every_earlier_file(work):
    before = snapshot(work)
    result = subprocess.run([PYTHON, "-c", _fail_the_report_write(), *APPLY, "--out", "o.bvh",
                             "--report", "r.json"], cwd=work, capture_output=True, text=True,
                            timeout=180)
    error = one_error_line(result, 1)
    assert "r.json" in error and "space" in error, error
    assert snapshot(work) == before  # o.bvh still holds "OLD"
    assert hidden(work) == []


def test_a_preview_cut_short_by_a_full_disk_is_not_committed(work):
    """A 300 kB file size limit: the BVH (110 kB) fits, the PNG (about 0.9 MB) does not;
    Blender writes the cut PNG without a word."""

    def limit_file_size():
        resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, 300_000))

    before = snapshot(work)
    result = run_cli(work, *APPLY, "--out", "o.bvh", "--report", "r.json", "--preview", "v.png",
                     preexec_fn=limit_file_size)
    error = one_error_line(result, 1)
    assert "v.png" in error, error
    assert snapshot(work) == before
    assert hidden(work) == []


def _wait_for(condition, timeout: float = 120.0, what="") -> None:
    """Poll ``condition``; ``what`` (text, or a function giving it at the timeout) names it."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() >= deadline:
            pytest.fail(f"timed out waiting for {what() if callable(what) else what}")
        time.sleep(0.01)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_while_writing_leaves_no_temporaries(signum, work):
    """Signalled once its first temporary exists (the preview render follows, seconds)."""
    before = snapshot(work)
    process = subprocess.Popen([PYTHON, str(BATCH), *APPLY, "--out", "o.bvh", "--report",
                                "r.json", "--preview", "v.png"], cwd=work,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(lambda: hidden(work) or process.poll() is not None, what="a temporary")
        assert process.poll() is None, "the run ended before it wrote a temporary"
        process.send_signal(signum)
        _stdout, stderr = process.communicate(timeout=120)
    finally:
        process.kill()
    assert process.returncode == 128 + signum, (process.returncode, stderr)
    assert hidden(work) == []
    assert snapshot(work) == before


def _worker_children(pid: int) -> set[int]:
    """Pids whose parent is ``pid`` (field 4 of /proc/PID/stat, after the name in parens)
    and that run batch.py: Blender's own short-lived helpers are not workers."""
    children = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            command = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue  # ended meanwhile
        if int(fields[1]) == pid and BATCH.name.encode() in command:
            children.add(int(stat.parent.name))
    return children


def _state(pid: int) -> str:
    """The state letter of /proc/PID/stat (field 3), or "gone" once it is reaped."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "gone"


def _running(pid: int) -> bool:
    """Whether ``pid`` still runs: an orphan that has ended stays a zombie ("Z") until
    the container's init reaps it, which may take seconds."""
    return _state(pid) not in ("gone", "Z", "X")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_workers_die_with_their_killed_parent_and_commit_nothing(work):
    """SIGKILL the parent of two workers once one of them writes (the previews follow)."""
    shutil.copy(work / "in" / "x.bvh", work / "in" / "y.bvh")
    shutil.copy(work / "p.json", work / "paths" / "y.json")
    (work / "previews").mkdir()
    before = snapshot(work)
    parent = subprocess.Popen([PYTHON, str(BATCH), "apply", "in", "--path", "paths", "--out",
                               "out", "--preview", "previews", "--jobs", "2"], cwd=work,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers: set[int] = set()

    def writing() -> bool:
        workers.update(_worker_children(parent.pid))
        return len(workers) == 2 and bool(hidden(work / "out"))

    try:
        _wait_for(writing, what=lambda: f"two workers, one of them writing: workers "
                  f"{[(pid, _state(pid)) for pid in workers]}, parent {parent.poll()}, "
                  f"out {sorted(p.name for p in (work / 'out').rglob('*'))}")
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=30)
        _wait_for(lambda: not any(_running(pid) for pid in workers), timeout=120,
                  what=lambda: f"the workers to end: {[_state(pid) for pid in workers]}")
    finally:
        parent.kill()
        for pid in workers:
            if Path(f"/proc/{pid}").exists():
                os.kill(pid, signal.SIGKILL)
    assert snapshot(work) == before, "a worker committed after its parent died"
    assert hidden(work) == []


def test_a_good_run_commits_every_file_and_leaves_nothing_hidden(work):
    result = run_cli(work, *APPLY, "--out", "o.bvh", "--report", "r.json", "--preview", "v.png")
    assert result.returncode == 0, result.stderr
    assert bvh.parse_bvh(work / "o.bvh").num_frames == bvh.parse_bvh(work / "walk.bvh").num_frames
    assert json.loads((work / "r.json").read_text())["frames"] > 0
    assert (work / "v.png").read_bytes().startswith(b"\x89PNG")
    assert hidden(work) == []


# --- clips the core reads pass Blender too; odd ones get one error line --------------------------


def _motion(path: Path):
    return bvh.parse_bvh(path).motion


@pytest.fixture(scope="module")
def plain_outputs(clip_and_path, tmp_path_factory) -> dict[str, Path]:
    """``apply`` of the plain walk, feet off and feet locked: what the variants must match."""
    clip, path = clip_and_path
    folder = tmp_path_factory.mktemp("plain")
    outputs = {"off": folder / "off.bvh", "lock": folder / "lock.bvh"}
    for feet, out in outputs.items():
        result = run_cli(folder, "apply", clip, "--path", path, "--out", out, "--feet", feet)
        assert result.returncode == 0, result.stderr
    return outputs


@pytest.mark.parametrize("variant", ["bom", "latin1"])
def test_bom_and_latin1_clips_pass_blenders_importer(variant, clip_and_path, plain_outputs,
                                                     tmp_path):
    """The core read them and Blender's importer raised; now both read the same clip."""
    clip, path = clip_and_path
    data = clip.read_bytes()
    if variant == "bom":
        data = b"\xef\xbb\xbf" + data
    else:
        data = data.replace(b"JOINT LeftToeBase", "JOINT LeftToeBasé".encode("latin-1"))
    (tmp_path / "odd.bvh").write_bytes(data)
    result = run_cli(tmp_path, "apply", "odd.bvh", "--path", path, "--out", "out.bvh")
    assert result.returncode == 0, result.stderr
    assert (_motion(tmp_path / "out.bvh") == _motion(plain_outputs["off"])).all()
    if variant == "latin1":  # written back in the file's own encoding
        assert "JOINT LeftToeBasé".encode("latin-1") in (tmp_path / "out.bvh").read_bytes()


@pytest.mark.parametrize("name", ["Left Leg", "LeftLeg" + "x" * 60])
def test_joint_names_blender_changes_still_lock_the_feet(name, clip_and_path, plain_outputs,
                                                        tmp_path):
    """Blender names the bone "Left_Leg", or cuts the name at 63 bytes: the lock raised
    KeyError; now the clip is keyed by Blender's names and the file keeps its own."""
    clip, path = clip_and_path
    text = clip.read_text().replace("JOINT LeftLeg", f"JOINT {name}")
    (tmp_path / "odd.bvh").write_text(text)
    result = run_cli(tmp_path, "apply", "odd.bvh", "--path", path, "--out", "out.bvh",
                     "--feet", "lock")
    assert result.returncode == 0, result.stderr
    assert f"JOINT {name}\n" in (tmp_path / "out.bvh").read_text()
    assert (_motion(tmp_path / "out.bvh") == _motion(plain_outputs["lock"])).all()


def _chain_clip(joints: int, frames: int = 30) -> str:
    """A straight chain of ``joints`` joints whose root walks along x."""
    lines = ["HIERARCHY", "ROOT J0", "{", "OFFSET 0 0 0",
             "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"]
    for joint in range(1, joints):
        lines += [f"JOINT J{joint}", "{", "OFFSET 0 0.3 0", "CHANNELS 3 Zrotation Xrotation "
                  "Yrotation"]
    lines += ["End Site", "{", "OFFSET 0 0.3 0", "}"] + ["}"] * joints
    rotations = " 0" * (3 * joints)
    rows = [f"{frame * 2.0:.2f} 90 0{rotations}" for frame in range(frames)]
    return "\n".join([*lines, "MOTION", f"Frames: {frames}", "Frame Time: 0.033333", *rows, ""])


def _path_without_bone(path: Path, folder: Path) -> Path:
    document = json.loads(path.read_text())
    for key in ("bone", "frames", "scale"):
        document["fit"].pop(key)
    (folder / "path.json").write_text(json.dumps(document))
    return folder / "path.json"


@pytest.mark.parametrize("case", ["one_joint_report", "glb_500_chain"])
def test_clips_a_step_cannot_handle_get_one_error_line(case, clip_and_path, tmp_path):
    """A report of a clip without legs (no feet to measure) and a .glb of a 500-joint chain
    (the glTF exporter recursed too deep) raised tracebacks; nothing may be written."""
    path = _path_without_bone(clip_and_path[1], tmp_path)
    joints, out, extra, words = {
        "one_joint_report": (1, "out.bvh", ["--report", "report.json"], "--report"),
        "glb_500_chain": (500, "out.glb", [], "deep"),
    }[case]
    (tmp_path / "clip.bvh").write_text(_chain_clip(joints))
    before = snapshot(tmp_path)
    error = one_error_line(run_cli(tmp_path, "apply", "clip.bvh", "--path", path, "--out", out,
                                   *extra), 2)
    assert words in error and "clip.bvh" in error, error
    assert snapshot(tmp_path) == before
