"""What the batch CLI shows and how it splits work: one line per clip, Blender's chatter
hidden unless --verbose, a progress counter on a terminal, every option's default in its
help, --shard K/N, and the Flamenco job type that runs the shards."""

from __future__ import annotations

import json
import os
import pty
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from core import bvh
from core.sample_clip import make_walk_clip
from tests.blender.test_batch import BATCH, PROGRESS_LINE, check_ok, progress_lines, run_cli

REPO_ROOT = Path(__file__).resolve().parents[2]
FLAMENCO_JOB = REPO_ROOT / "farm" / "flamenco" / "mocap_path.js"
CHATTER = ("zero length", "parsing bvh", "importing to blender", "Done in")


@pytest.fixture(scope="module")
def library(tmp_path_factory) -> Path:
    """Seven clips (the generated walk, each a little faster) and their fitted paths."""
    folder = tmp_path_factory.mktemp("library")
    clips = folder / "clips"
    clips.mkdir()
    walk = make_walk_clip()
    for index in range(7):
        clip = bvh.with_motion(walk, walk.motion)
        clip.frame_time = walk.frame_time * (1.0 - 0.02 * index)
        clip.frame_time_text = ""
        bvh.write_bvh(clips / f"walk_{index:02d}.bvh", clip)
    (folder / "paths").mkdir()
    check_ok(run_cli(folder, "fit", "clips", "--out", "paths", "--jobs", "1"))
    return folder


def test_every_option_says_its_default():
    from batch import build_parser

    commands = build_parser()._subparsers._group_actions[0].choices
    for name, command in commands.items():
        for action in command._actions:
            if not action.option_strings or action.dest == "help":
                continue
            assert re.search(r"\((default: [^)]+|required)\)", action.help or ""), \
                f"{name} {action.option_strings[0]}: {action.help!r}"


def test_a_blender_run_prints_one_line_unless_verbose(library, tmp_path):
    clip = library / "clips" / "walk_00.bvh"
    result = check_ok(run_cli(tmp_path, "fit", clip, "--out", "path.json", "--via", "blender"))
    assert len(result.stdout.splitlines()) == 1 and PROGRESS_LINE.match(result.stdout)
    assert not any(word in result.stdout + result.stderr for word in CHATTER)
    result = check_ok(run_cli(tmp_path, "fit", clip, "--out", "path.json", "--via", "blender",
                              "--verbose"))
    assert any(word in result.stdout + result.stderr for word in CHATTER)


def test_a_parallel_blender_run_prints_one_line_per_clip(library, tmp_path):
    result = check_ok(run_cli(tmp_path, "fit", library / "clips", "--out", tmp_path,
                              "--via", "blender", "--jobs", "2"))
    assert len(result.stdout.splitlines()) == 7 == len(progress_lines(result.stdout))
    assert not any(word in result.stdout + result.stderr for word in CHATTER)


def test_a_folder_run_shows_a_counter_with_the_time_left_on_a_terminal(library, tmp_path):
    """stderr a terminal: the counter; a pipe (the other tests): nothing but the lines."""
    leader, follower = pty.openpty()
    try:
        result = subprocess.run([sys.executable, str(BATCH), "fit", str(library / "clips"),
                                 "--out", str(tmp_path), "--jobs", "1"], cwd=tmp_path,
                                stdout=subprocess.PIPE, stderr=follower, text=True,
                                timeout=300)
        os.close(follower)
        follower = None
        shown = b""
        while True:
            try:
                chunk = os.read(leader, 65536)
            except OSError:  # the terminal closed
                break
            if not chunk:
                break
            shown += chunk
    finally:
        if follower is not None:
            os.close(follower)
        os.close(leader)
    assert result.returncode == 0, shown.decode(errors="replace")
    text = shown.decode(errors="replace")
    assert "[0/7]" in text and "[3/7]" in text and "left" in text
    assert len(progress_lines(result.stdout)) == 7


def test_shards_split_a_folder_into_disjoint_parts_with_the_same_results(library, tmp_path):
    whole = tmp_path / "whole"
    whole.mkdir()
    check_ok(run_cli(tmp_path, "apply", library / "clips", "--path", library / "paths",
                     "--out", whole, "--feet", "lock", "--jobs", "1"))
    seen: dict[str, int] = {}
    for index in (1, 2, 3):
        part = tmp_path / f"part{index}"
        part.mkdir()
        result = check_ok(run_cli(tmp_path, "apply", library / "clips", "--path",
                                  library / "paths", "--out", part, "--feet", "lock",
                                  "--shard", f"{index}/3", "--jobs", "2"))
        names = sorted(path.name for path in part.iterdir())
        assert len(progress_lines(result.stdout)) == len(names)
        for name in names:
            assert name not in seen, f"{name} in shards {seen[name]} and {index}"
            seen[name] = index
            assert (part / name).read_bytes() == (whole / name).read_bytes()
    assert sorted(seen) == sorted(path.name for path in whole.iterdir())


def test_an_empty_shard_succeeds_and_says_so(library, tmp_path):
    clip = library / "clips" / "walk_00.bvh"
    from cli.shards import shard_of

    other = 1 + shard_of(clip, 2) % 2
    result = check_ok(run_cli(tmp_path, "fit", clip, "--out", "path.json",
                              "--shard", f"{other}/2"))
    assert "no clips in this part" in result.stdout and not (tmp_path / "path.json").exists()


@pytest.mark.parametrize("shard", ["0/3", "4/3", "x"])
def test_a_bad_shard_is_one_error_line(library, tmp_path, shard):
    result = run_cli(tmp_path, "fit", library / "clips", "--out", tmp_path, "--shard", shard)
    assert result.returncode == 2
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "--shard" in errors[0]
    assert not list(tmp_path.iterdir())


HARNESS = textwrap.dedent("""
    const fs = require("fs");
    const tasks = [];
    const author = {
        Task: (name, type) => ({ name, type, commands: [],
                                 addCommand(command) { this.commands.push(command); } }),
        Command: (name, parameters) => ({ name, parameters }),
    };
    const script = eval(fs.readFileSync(process.argv[2], "utf8") +
                        "\\n({ jobType: JOB_TYPE, compile: compileJob });");
    const settings = Object.fromEntries(script.jobType.settings.filter(s => "default" in s)
        .map(s => [s.key, s.default]));
    Object.assign(settings, { batch_script: "/addons/mocap_path/batch.py", input: "/clips",
                              path: "/paths", out: "/out", shards: 3 });
    script.compile({ settings, addTask: task => tasks.push(task) });
    console.log(JSON.stringify({ settings: script.jobType.settings, tasks }));
""")


def test_flamenco_job_type_makes_one_blender_task_per_shard(tmp_path):
    node = shutil.which("node") or shutil.which("nodejs")
    if node is None:
        pytest.skip("no node to run the Flamenco job type with")
    (tmp_path / "harness.js").write_text(HARNESS)
    result = subprocess.run([node, str(tmp_path / "harness.js"), str(FLAMENCO_JOB)],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    compiled = json.loads(result.stdout)
    tasks = compiled["tasks"]
    assert [task["type"] for task in tasks] == ["blender"] * 3
    for index, task in enumerate(tasks, start=1):
        (command,) = task["commands"]
        assert command["name"] == "blender-render"
        parameters = command["parameters"]
        assert parameters["exe"] == "{blender}" and parameters["exeArgs"] == "{blenderArgs}"
        args = [parameters["blendfile"], *parameters["args"]]
        assert args[:4] == ["--factory-startup", "--python", "/addons/mocap_path/batch.py",
                            "--"]
        cli = args[4:]
        assert cli[:2] == ["apply", "/clips"]
        assert cli[cli.index("--shard") + 1] == f"{index}/3"
        # what the Worker runs parses as batch.py's own command line
        from batch import build_parser

        parsed = build_parser().parse_args(cli)
        assert (parsed.path, parsed.out, parsed.feet, parsed.shard) == \
            ("/paths", "/out", "lock", f"{index}/3")
    keys = {setting["key"] for setting in compiled["settings"]}
    assert {"batch_script", "input", "path", "out", "shards", "format", "feet"} <= keys


def test_root_motion_writes_a_floor_root_and_is_refused_where_blender_writes(library,
                                                                            tmp_path):
    clip, path = library / "clips" / "walk_00.bvh", library / "paths" / "walk_00.json"
    check_ok(run_cli(tmp_path, "apply", clip, "--path", path, "--out", "root.bvh",
                     "--root-motion", "--feet", "lock"))
    written = bvh.parse_bvh(tmp_path / "root.bvh")
    assert written.skeleton.names[0] == "root"
    assert written.skeleton.names[1:] == bvh.parse_bvh(clip).skeleton.names
    for extra in (["--out", "root.blend"], ["--out", "root2.bvh", "--via", "blender"],
                  ["--out", "root3.bvh", "--preview", "root.png"]):
        for option in ("--root-motion", "--in-place"):
            result = run_cli(tmp_path, "apply", clip, "--path", path, option, *extra)
            assert result.returncode == 2, result.stderr
            errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
            assert len(errors) == 1 and option in errors[0]
    result = run_cli(tmp_path, "apply", clip, "--path", path, "--out", "x.bvh",
                     "--root-motion", "--in-place")
    assert result.returncode == 2 and "not allowed with" in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["root.bvh"]
