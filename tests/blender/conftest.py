"""Blender fixtures: the add-on loaded as a real extension from this working tree.

How tests load the add-on
-------------------------
A session temp dir holds one symlink, ``mocap_path -> <repo root>``, and is added as a
local extensions repo with module ``mocap_dev``. The add-on is then the extension
``bl_ext.mocap_dev.mocap_path`` (manifest checked, relative imports as in a real install),
with no zip and no copy: edits in the tree are what is tested.

Fixtures
--------
- ``clean_scene``: ``wm.read_factory_settings(use_empty=True)``, then the dev repo is
  re-created and the add-on re-enabled (the reset disables add-ons and deletes custom
  repos); yields the scene; disables the add-on afterwards.
- ``empty_scene``: the same reset, add-on left disabled.
- ``addon``: an :class:`AddonHandle` (``.module_name``, ``.enable()``, ``.disable()``,
  ``.is_enabled()``, ``.module()``, ``.ensure_repo()``).
- ``addon_module_name``: ``"bl_ext.mocap_dev.mocap_path"``, for
  ``importlib.import_module(addon_module_name)`` after enabling.
- ``enable_addon``: the ``addon.enable`` function (raises on failure).

Every test under tests/blender is marked ``blender``; when ``import bpy`` fails, each test
module there is reported as skipped instead of erroring.
"""

from __future__ import annotations

import atexit
import os
import shutil
import sys
import tempfile
import tomllib
import traceback
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
REPO_ROOT = HERE.parent.parent

ADDON_PACKAGE = "mocap_path"  # extension id == directory name inside the repo dir
DEV_REPO_MODULE = "mocap_dev"
DEV_REPO_NAME = "Mocap Path (dev tree)"
ADDON_MODULE = f"bl_ext.{DEV_REPO_MODULE}.{ADDON_PACKAGE}"

# --- isolate Blender's user dirs BEFORE importing bpy (tests/conftest.py normally did it) --
if not os.environ.get("MOCAP_PATH_TEST_USER_RESOURCES"):
    if "bpy" in sys.modules:
        raise RuntimeError("bpy was imported before BLENDER_USER_RESOURCES was set")
    _user_res = tempfile.mkdtemp(prefix="mocap_path_blender_user_")
    atexit.register(shutil.rmtree, _user_res, ignore_errors=True)
    os.environ["BLENDER_USER_RESOURCES"] = _user_res
    os.environ["MOCAP_PATH_TEST_USER_RESOURCES"] = _user_res

try:
    import bpy  # noqa: I001  (must come after the environment set-up above)

    import addon_utils

    BPY_IMPORT_ERROR: str | None = None
except Exception as ex:  # ImportError, or a missing system library (OSError)
    bpy = None
    addon_utils = None
    BPY_IMPORT_ERROR = f"{type(ex).__name__}: {ex}"

# The extensions repo dir: <tmp>/mocap_path -> REPO_ROOT. Made once per process.
DEV_REPO_DIR = Path(tempfile.mkdtemp(prefix="mocap_path_ext_repo_"))
atexit.register(shutil.rmtree, DEV_REPO_DIR, ignore_errors=True)
(DEV_REPO_DIR / ADDON_PACKAGE).symlink_to(REPO_ROOT, target_is_directory=True)


def manifest() -> dict:
    with open(REPO_ROOT / "blender_manifest.toml", "rb") as fh:
        return tomllib.load(fh)


def blender_version_ok() -> tuple[bool, str]:
    """Whether the running bpy satisfies the manifest's blender_version_min."""
    vmin = manifest().get("blender_version_min", "0.0.0")
    need = tuple(int(p) for p in vmin.split("."))
    have = tuple(bpy.app.version)
    return have >= need, f"Blender {bpy.app.version_string} < blender_version_min {vmin}"


# ---------------------------------------------------------------------------------------
# Collection hooks
# ---------------------------------------------------------------------------------------


class _BpyMissingFile(pytest.File):
    """Stands in for a test module under tests/blender when bpy cannot be imported."""

    def collect(self):
        pytest.skip(f"bpy not importable ({BPY_IMPORT_ERROR})")


def pytest_pycollect_makemodule(module_path, parent):
    if BPY_IMPORT_ERROR is not None:
        return _BpyMissingFile.from_parent(parent, path=module_path)
    return None


def pytest_collection_modifyitems(config, items):
    for item in items:
        if HERE in Path(item.path).resolve().parents:
            item.add_marker(pytest.mark.blender)


def pytest_report_header(config):
    if BPY_IMPORT_ERROR is not None:
        return f"bpy: not importable ({BPY_IMPORT_ERROR}); tests/blender skipped"
    return (
        f"bpy: Blender {bpy.app.version_string}, add-on as {ADDON_MODULE} "
        f"(repo {DEV_REPO_DIR} -> {REPO_ROOT})"
    )


# ---------------------------------------------------------------------------------------
# Add-on loading
# ---------------------------------------------------------------------------------------


class AddonError(RuntimeError):
    """Enabling or disabling the add-on failed; the message carries the traceback."""


def _format(errors: list[BaseException]) -> str:
    return "\n".join("".join(traceback.format_exception(e)) for e in errors)


def dev_repo():
    """The dev extensions repo (``UserExtensionRepo``), or None if not registered."""
    for repo in bpy.context.preferences.extensions.repos:
        if repo.module == DEV_REPO_MODULE:
            return repo
    return None


def ensure_repo():
    """Register the dev extensions repo if missing (read_factory_settings deletes it)."""
    repo = dev_repo()
    if repo is None:
        repo = bpy.context.preferences.extensions.repos.new(
            name=DEV_REPO_NAME,
            module=DEV_REPO_MODULE,
            custom_directory=str(DEV_REPO_DIR),
            source="USER",
        )
    repo.enabled = True
    return repo


def is_enabled(module_name: str = ADDON_MODULE) -> bool:
    return module_name in bpy.context.preferences.addons


def enable_addon(module_name: str = ADDON_MODULE):
    """Enable the add-on through the extension system; return its module or raise.

    Skips the calling test when this Blender is older than the manifest's
    ``blender_version_min`` (e.g. under ``make test-lts``): Blender refuses to load it.
    """
    ok, why = blender_version_ok()
    if not ok:
        pytest.skip(why)
    if module_name.startswith(f"bl_ext.{DEV_REPO_MODULE}."):
        ensure_repo()
    errors: list[BaseException] = []
    mod = addon_utils.enable(module_name, default_set=True, handle_error=errors.append)
    if errors or mod is None or not is_enabled(module_name):
        # Leave no half-enabled state behind for the next test.
        if is_enabled(module_name):
            addon_utils.disable(module_name, default_set=True, handle_error=errors.append)
        raise AddonError(f"enabling {module_name} failed:\n{_format(errors) or 'no detail'}")
    return mod


def disable_addon(module_name: str = ADDON_MODULE) -> None:
    """Disable the add-on (unregister + remove from preferences); raise on errors."""
    mod = sys.modules.get(module_name)
    if not is_enabled(module_name) and not getattr(mod, "__addon_enabled__", False):
        return
    errors: list[BaseException] = []
    addon_utils.disable(module_name, default_set=True, handle_error=errors.append)
    if errors:
        raise AddonError(f"disabling {module_name} failed:\n{_format(errors)}")


def reset_factory() -> None:
    """Empty factory scene. Unregisters add-ons and drops custom repos (see notes)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)


class AddonHandle:
    """What tests need to know about the add-on under test (see module docstring)."""

    module_name = ADDON_MODULE
    package = ADDON_PACKAGE
    repo_module = DEV_REPO_MODULE
    repo_dir = DEV_REPO_DIR
    source_dir = REPO_ROOT

    ensure_repo = staticmethod(ensure_repo)
    manifest = staticmethod(manifest)
    reset_factory = staticmethod(reset_factory)

    @staticmethod
    def enable():
        return enable_addon(ADDON_MODULE)

    @staticmethod
    def disable() -> None:
        disable_addon(ADDON_MODULE)

    @staticmethod
    def is_enabled() -> bool:
        return is_enabled(ADDON_MODULE)

    @staticmethod
    def module():
        """The imported add-on package (enable first)."""
        return sys.modules[ADDON_MODULE]


# ---------------------------------------------------------------------------------------
# Fixtures
# ---------------------------------------------------------------------------------------


@pytest.fixture(scope="session")
def addon() -> AddonHandle:
    ensure_repo()
    return AddonHandle()


@pytest.fixture(scope="session")
def addon_module_name() -> str:
    return ADDON_MODULE


@pytest.fixture(scope="session", name="enable_addon")
def _enable_addon_fixture():
    """The ``enable_addon()`` function: enables the add-on, returns its module or raises."""
    return AddonHandle.enable


@pytest.fixture
def empty_scene():
    """Factory-empty file, add-on disabled. Yields the scene."""
    reset_factory()
    ensure_repo()
    yield bpy.context.scene
    if is_enabled():
        disable_addon()


@pytest.fixture
def clean_scene(addon):
    """Factory-empty file with the add-on enabled from the working tree. Yields the scene."""
    reset_factory()
    enable_addon()
    yield bpy.context.scene
    if is_enabled():
        disable_addon()


@pytest.fixture(scope="session")
def sample_walk_bvh(tmp_path_factory) -> Path:
    """The generated walk (``core.sample_clip``: 30 fps, cm, known plants and a pause),
    written once per session."""
    from core.bvh import write_bvh
    from core.sample_clip import make_walk_clip

    path = tmp_path_factory.mktemp("sample") / "walk.bvh"
    write_bvh(path, make_walk_clip())
    return path
