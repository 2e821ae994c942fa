"""The core's rule: every module imports and works with ``bpy`` and ``mathutils`` absent.

The test venv has bpy, so a stray import would pass unnoticed in-process: each check runs
in a fresh interpreter whose import system refuses those two modules.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
CORE_MODULES = sorted(p.stem for p in (REPO_ROOT / "core").glob("*.py") if p.stem != "__init__")

BLOCKER = textwrap.dedent("""
    import sys

    class _Refuse:
        BLOCKED = {"bpy", "mathutils", "bpy_extras", "bmesh"}

        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in self.BLOCKED:
                raise ImportError(f"{name} is not available to the core")
            return None

    sys.meta_path.insert(0, _Refuse())
    sys.path.insert(0, sys.argv[1])
""")


def run_without_blender(body: str) -> subprocess.CompletedProcess:
    script = BLOCKER + textwrap.dedent(body)
    return subprocess.run([sys.executable, "-c", script, str(REPO_ROOT)],
                          capture_output=True, text=True, timeout=120)


def test_the_blocker_refuses_bpy():
    """The check can fail: importing bpy under the blocker is an ImportError."""
    result = run_without_blender("import bpy\n")
    assert result.returncode != 0 and "not available to the core" in result.stderr


@pytest.mark.parametrize("name", CORE_MODULES)
def test_core_module_imports_without_blender(name):
    result = run_without_blender(f"""
        import importlib
        module = importlib.import_module("core.{name}")
        loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("bpy", "mathutils"))
        assert not loaded, loaded
        print("ok", module.__name__)
    """)
    assert result.returncode == 0, result.stderr
    assert f"ok core.{name}" in result.stdout


def test_core_solves_a_walk_without_blender():
    """Not just imports: the sample walk is fitted, bent and solved with Blender absent."""
    result = run_without_blender("""
        import numpy as np
        from core.fit import fit_path
        from core.rotations import quat_from_matrix
        from core.sample_clip import make_walk_clip
        from core.solve import bind, solve
        from core.track import RootTrack
        from core import bvh

        clip = make_walk_clip()
        skeleton, basis = bvh.from_bvh(clip)
        world = bvh.bvh_object_matrix(0.01) @ basis[:, 0]
        track = RootTrack(np.arange(len(world), dtype=float), world[:, :3, 3],
                          quat_from_matrix(world[:, :3, :3]))
        fitted = fit_path(track, degree=3, control_points=6)
        binding = bind(track, fitted.curve, "ARC_LENGTH", "HEADING", fps=clip.fps)
        solved = solve(binding, fitted.curve)
        gap = np.abs(solved.positions - track.positions).max()
        assert gap < 1e-6, gap
        print("solved", len(solved.positions))
    """)
    assert result.returncode == 0, result.stderr
    assert "solved" in result.stdout
