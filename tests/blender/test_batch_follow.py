"""``batch.py apply CLIP --path DRAWN.json``: a path file with only a curve (a drawn
Poly, open or closed; no fit section) fits the clip with Fit Path's defaults and walks
it along the curve from its start; a curve-only file that cannot be followed exits 2
with one ``error:`` line and writes nothing. Run in subprocesses, as users run it."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from core import bvh
from core.sample_clip import make_walk_clip

REPO_ROOT = Path(__file__).resolve().parents[2]
START = np.array([3.0, 2.0])  # metres, Blender ground (x, y)
CM = 0.01  # the sample walk's unit: metres per BVH unit


def run_cli(cwd: Path, *args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO_ROOT / "batch.py"), *map(str, args)],
                          cwd=cwd, capture_output=True, text=True, timeout=240)


def drawn_points() -> list[list[float]]:
    """4 m along +X from START, then a quarter turn left of radius 2 m (a drawn stroke)."""
    along = [[START[0] + x, START[1], 0.0] for x in np.linspace(0.0, 4.0, 17)]
    turn = [[START[0] + 4 + 2 * math.sin(a), START[1] + 2 - 2 * math.cos(a), 0.0]
            for a in np.linspace(0.0, math.pi / 2, 11)[1:]]
    return along + turn


def curve_only(folder: Path, curve: dict) -> Path:
    path = folder / "drawn.json"
    path.write_text(json.dumps({"format": "mocap-path/1", "space": "world", "up": "Z",
                                "curve": curve}))
    return path


def root_ground(path: Path) -> np.ndarray:
    """The output BVH's root ground track (N, 2) in Blender metres: (x, -z) x scale."""
    clip = bvh.parse_bvh(path)
    root = bvh.joint_positions(clip)[:, 0]
    return np.column_stack((root[:, 0], -root[:, 2])) * CM


@pytest.fixture(scope="module")
def walk(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("follow") / "walk.bvh"
    bvh.write_bvh(path, make_walk_clip())
    return path


def test_apply_with_a_curve_only_poly_file_walks_the_curve_from_its_start(walk, tmp_path):
    path_file = curve_only(tmp_path, {"type": "POLY", "points": drawn_points()})
    result = run_cli(tmp_path, "apply", walk, "--path", path_file, "--out", "out.bvh",
                     "--report", "report.json")
    assert result.returncode == 0, result.stderr
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["fit"]["quality"]["method"] == "AUTO"  # Fit Path's default fit
    polyline = np.linalg.norm(np.diff(np.array(drawn_points()), axis=0), axis=1).sum()
    assert report["path_length"]["new"] == pytest.approx(polyline, rel=1e-4)
    ground = root_ground(tmp_path / "out.bvh")
    assert np.linalg.norm(ground[0] - START) < 0.05, ground[0]
    step = ground[30] - ground[0]  # one second on: along +X, the curve's start
    assert abs(math.degrees(math.atan2(step[1], step[0]))) < 10.0, step
    points = np.array(drawn_points())[:, :2]
    dense = np.concatenate([np.linspace(a, b, 40) for a, b in zip(points[:-1], points[1:])])
    off = np.linalg.norm(ground[:, None] - dense[None], axis=2).min(axis=1)
    assert np.percentile(off, 90) < 0.15


def test_apply_along_a_closed_curve_walks_round_it(walk, tmp_path):
    square = [[START[0], START[1], 0.0], [START[0] + 1, START[1], 0.0],
              [START[0] + 1, START[1] + 1, 0.0], [START[0], START[1] + 1, 0.0]]
    path_file = curve_only(tmp_path, {"type": "POLY", "points": square, "cyclic": True})
    result = run_cli(tmp_path, "apply", walk, "--path", path_file, "--out", "ring.bvh")
    assert result.returncode == 0, result.stderr
    ground = root_ground(tmp_path / "ring.bvh")  # the walk is 5 m: more than once round
    assert np.all((ground >= START - 0.35) & (ground <= START + 1.35)), ground


@pytest.mark.parametrize("curve, words", [
    ({"type": "POLY", "points": [[1.0, 2.0, 0.0]]}, "a Poly path needs at least 2 points"),
    ({"type": "POLY", "points": [[1.0, 2.0, 0.0]] * 3}, "the curve has no length"),
    ({"type": "POLY", "points": [[0, 0, 0], [1, 0, 0]], "cyclic": "no"}, "cyclic"),
])
def test_a_curve_only_file_that_cannot_be_followed_exits_2(walk, tmp_path, curve, words):
    path_file = curve_only(tmp_path, curve)
    result = run_cli(tmp_path, "apply", walk, "--path", path_file, "--out", "out.bvh")
    assert result.returncode == 2, result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and words in errors[0], result.stderr
    assert not (tmp_path / "out.bvh").exists()
