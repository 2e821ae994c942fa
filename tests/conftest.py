"""Fixtures shared by every test tier (numpy-only and Blender).

- ``repo_root``: the add-on package root (this repository).
- ``shared_mocap_dir``: ``<repo>/../shared/mocap`` (real BVH clips, not in the repo).
- ``shared_clip(name)``: path of one shared clip; skips the test cleanly if absent.
- ``tmp_out``: a fresh per-test output directory.
- Hypothesis profile ``ci`` (``HYPOTHESIS_PROFILE=ci``, set by .ci/run): derandomized.

Tests that use the shared clips should also carry ``@pytest.mark.shared``; the
``shared_clip`` fixture adds that marker itself, so ``-m "not shared"`` deselects them
only when marked explicitly.
"""

from __future__ import annotations

import atexit
import os
import shutil
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import settings

REPO_ROOT = Path(__file__).resolve().parent.parent
SHARED_MOCAP_DIR = REPO_ROOT.parent / "shared" / "mocap"


def _isolate_blender_user_dirs() -> None:
    """Point Blender's user config/extensions at a throw-away dir, before any ``import bpy``.

    Done here (the first conftest pytest loads) so that it also holds for tests outside
    tests/blender; tests/blender/conftest.py repeats the same guarded call.
    """
    if os.environ.get("MOCAP_PATH_TEST_USER_RESOURCES"):
        return  # already done in this process (or by a parent pytest process)
    if "bpy" in sys.modules:
        raise RuntimeError("bpy was imported before the test user dirs were isolated")
    path = tempfile.mkdtemp(prefix="mocap_path_blender_user_")
    atexit.register(shutil.rmtree, path, ignore_errors=True)
    for var in ("BLENDER_USER_CONFIG", "BLENDER_USER_SCRIPTS", "BLENDER_USER_EXTENSIONS",
                "BLENDER_USER_DATAFILES"):
        os.environ.pop(var, None)
    os.environ["BLENDER_USER_RESOURCES"] = path
    os.environ["MOCAP_PATH_TEST_USER_RESOURCES"] = path


_isolate_blender_user_dirs()

# Property tests draw new examples on every local run (a failure found is pinned with
# @example); CI (.ci/run) runs them derandomized, so a run there is repeatable.
settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository root, which is also the add-on package directory."""
    return REPO_ROOT


@pytest.fixture(scope="session")
def shared_mocap_dir() -> Path:
    """``../shared/mocap`` next to the repository; skips when it does not exist."""
    if not SHARED_MOCAP_DIR.is_dir():
        pytest.skip(f"shared mocap clips not found at {SHARED_MOCAP_DIR}")
    return SHARED_MOCAP_DIR


@pytest.fixture
def shared_clip(request: pytest.FixtureRequest) -> Callable[[str], Path]:
    """Return a function ``shared_clip(name) -> Path`` for a clip in ``../shared/mocap``.

    ``name`` may omit the ``.bvh`` suffix. The test is skipped (not failed) when the
    directory or the file is missing, e.g. in a checkout without the shared data.
    """
    request.node.add_marker(pytest.mark.shared)

    def _get(name: str) -> Path:
        if not SHARED_MOCAP_DIR.is_dir():
            pytest.skip(f"shared mocap clips not found at {SHARED_MOCAP_DIR}")
        path = SHARED_MOCAP_DIR / name
        if not path.exists() and path.suffix.lower() != ".bvh":
            path = path.with_name(path.name + ".bvh")
        if not path.is_file():
            pytest.skip(f"shared clip {name!r} not found in {SHARED_MOCAP_DIR}")
        return path

    return _get


@pytest.fixture
def tmp_out(tmp_path: Path) -> Path:
    """A fresh empty output directory for one test (under pytest's tmp_path)."""
    out = tmp_path / "out"
    out.mkdir()
    return out


def pytest_sessionfinish(session, exitstatus) -> None:
    session.config.stash[_EXIT_STATUS] = int(exitstatus)


_EXIT_STATUS = pytest.StashKey[int]()


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config) -> None:
    """With the bpy 4.5 module loaded, end the process once pytest has reported, after
    the ``atexit`` clean-ups, skipping the interpreter's teardown: Blender 4.5's exit
    handlers can deadlock there (its global state's destructor waits on its
    delayed-close thread; seen with bpy 4.5.17 after the whole suite passed), as
    ``batch._exit`` does for the CLI. bpy 5.0 exits normally."""
    bpy = sys.modules.get("bpy")
    if bpy is None or tuple(bpy.app.version) >= (5, 0, 0):
        return
    atexit._run_exitfuncs()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(config.stash.get(_EXIT_STATUS, 0))
