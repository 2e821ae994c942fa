"""The add-on as a package: extension loading, clean unregister, and the built zip."""

from __future__ import annotations

import ast
import importlib
import os
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import addon_utils
import bpy
import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
EXT_ID = "mocap_path"
PREFIX = "MOCAP_PATH"
INSTALLED_MODULE = f"bl_ext.user_default.{EXT_ID}"
BLENDER_EXT = Path(bpy.utils.system_resource("SCRIPTS")) / "addons_core/bl_pkg/cli/blender_ext.py"


def _module_level_names(path: Path) -> set[str]:
    """Names bound at module level (functions and plain/tuple assignments)."""
    names: set[str] = set()
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.FunctionDef):
            names.add(node.name)
        elif isinstance(node, ast.Assign):
            for target in node.targets:
                elts = target.elts if isinstance(target, ast.Tuple) else [target]
                names.update(e.id for e in elts if isinstance(e, ast.Name))
        elif isinstance(node, (ast.ImportFrom, ast.Import)):
            names.update((a.asname or a.name).split(".")[0] for a in node.names)
    return names


HAS_REGISTER = {"register", "unregister"} <= _module_level_names(REPO_ROOT / "__init__.py")
needs_register = pytest.mark.xfail(
    not HAS_REGISTER, reason="add-on not registered yet", strict=False
)


def _our_types() -> set[str]:
    return {name for name in dir(bpy.types) if name.upper().startswith(PREFIX)}


def _handler_counts() -> dict[str, int]:
    return {
        name: len(getattr(bpy.app.handlers, name))
        for name in dir(bpy.app.handlers)
        if isinstance(getattr(bpy.app.handlers, name), list)
    }


def _blender_ext(*args: str) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        [sys.executable, str(BLENDER_EXT), *args], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, f"blender_ext.py {args[0]} failed:\n{proc.stdout}\n{proc.stderr}"
    return proc


def _build(source: Path, out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    _blender_ext("build", "--source-dir", str(source), "--output-dir", str(out))
    zips = sorted(out.glob("*.zip"))
    assert len(zips) == 1, zips
    _blender_ext("validate", str(zips[0]))
    return zips[0]


# ---------------------------------------------------------------------------------------
# (a) loading through the extension repo, register/unregister hygiene
# ---------------------------------------------------------------------------------------


def test_manifest_validates():
    _blender_ext("validate", str(REPO_ROOT))


@needs_register
def test_enable_disable_through_extension_repo(empty_scene, addon):
    baseline = _our_types()
    for _ in range(2):
        mod = addon.enable()
        assert addon.is_enabled()
        assert mod is sys.modules[addon.module_name]
        assert mod is importlib.import_module(addon.module_name)
        assert mod.__addon_enabled__
        # Loaded from the dev repo, i.e. from this working tree via the symlink.
        assert Path(mod.__file__).resolve() == (REPO_ROOT / "__init__.py").resolve()
        assert Path(mod.__file__).parent.parent == addon.repo_dir
        addon.disable()
        assert not addon.is_enabled()
        assert not mod.__addon_enabled__
        assert _our_types() == baseline


@needs_register
def test_register_unregister_register_leaves_nothing(empty_scene, addon):
    baseline_types = _our_types()
    baseline_handlers = _handler_counts()
    assert not hasattr(bpy.types.Object, "mocap_path")

    mod = addon.enable()  # first register, done by the extension system
    registered = _our_types()
    addon.disable()  # unregister
    assert _our_types() == baseline_types, "classes left registered after disable"
    assert not hasattr(bpy.types.Object, "mocap_path")
    assert _handler_counts() == baseline_handlers, "app handlers left behind"

    # Direct calls, as Blender's "reload scripts" does.
    mod.register()
    try:
        assert _our_types() == registered
    finally:
        mod.unregister()
    assert _our_types() == baseline_types
    assert not hasattr(bpy.types.Object, "mocap_path")
    assert _handler_counts() == baseline_handlers

    mod = addon.enable()  # and once more through the extension system
    assert _our_types() == registered
    addon.disable()
    assert _our_types() == baseline_types


@needs_register
def test_clean_scene_enables_addon(clean_scene, addon):
    assert addon.is_enabled()
    assert clean_scene.name in bpy.data.scenes
    assert len(bpy.data.objects) == 0


# ---------------------------------------------------------------------------------------
# (b) the built zip (what `make build` produces)
# ---------------------------------------------------------------------------------------

DEV_ONLY = [
    "tests/test_x.py",
    "tests/blender/conftest.py",
    "bench/run.py",
    ".ci/run",
    ".venv/lib/site.py",
    ".venv-lts/lib/site.py",
    ".git/HEAD",
    ".gitignore",
    ".pytest_cache/v/x",
    ".ruff_cache/x",
    "out/walk.bvh",
    "dist/old.zip",
    "core/__pycache__/x.cpython-311.pyc",
    "Makefile",
    "pyproject.toml",
    "requirements-dev.txt",
    "mocap_path-0.0.1.zip",
]
SHIPPED = ["__init__.py", "blender_manifest.toml", "core/__init__.py", "batch.py", "README.md"]


def test_build_excludes_dev_files(tmp_path):
    """The manifest's exclude patterns, on a tree holding every kind of dev file."""
    src = tmp_path / "src"
    for rel in DEV_ONLY + SHIPPED:
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        (src / rel).write_text("# placeholder\n")
    shutil.copy(REPO_ROOT / "blender_manifest.toml", src / "blender_manifest.toml")
    names = set(zipfile.ZipFile(_build(src, tmp_path / "dist")).namelist())
    shipped = set(SHIPPED)
    assert names == shipped, f"unexpected: {names - shipped}, missing: {shipped - names}"


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory) -> Path:
    return _build(REPO_ROOT, tmp_path_factory.mktemp("dist"))


def test_build_of_repo(built_zip):
    names = zipfile.ZipFile(built_zip).namelist()
    with open(REPO_ROOT / "blender_manifest.toml", "rb") as fh:
        version = tomllib.load(fh)["version"]
    assert built_zip.name == f"{EXT_ID}-{version}.zip"
    assert "__init__.py" in names
    assert "blender_manifest.toml" in names
    if (REPO_ROOT / "core").is_dir():
        assert any(n.startswith("core/") for n in names)
    for bad in ("tests/", "bench/", ".ci/", ".venv", ".git", "dist/", "out/", "__pycache__"):
        assert not [n for n in names if n.startswith(bad) or f"/{bad}" in n], bad
    for bad in ("Makefile", "pyproject.toml", "requirements-dev.txt"):
        assert bad not in names


def _user_default_index() -> int:
    for i, repo in enumerate(bpy.context.preferences.extensions.repos):
        if repo.module == "user_default":
            return i
    raise LookupError("no user_default repo")


@needs_register
def test_install_built_zip(built_zip, empty_scene, addon):
    vmin = tuple(int(p) for p in addon.manifest()["blender_version_min"].split("."))
    if bpy.app.version < vmin:
        pytest.skip(f"Blender {bpy.app.version_string} is older than blender_version_min")
    prefs = bpy.context.preferences
    repo = prefs.extensions.repos[_user_default_index()]
    assert Path(os.environ["BLENDER_USER_RESOURCES"]) in Path(repo.directory).parents, (
        "tests must install into the throw-away user dir, not ~/.config"
    )
    try:
        result = bpy.ops.extensions.package_install_files(
            filepath=str(built_zip), repo="user_default", enable_on_install=True
        )
        assert result == {"FINISHED"}
        # The operator returns FINISHED even for incompatible packages: check prefs.
        assert INSTALLED_MODULE in prefs.addons
        assert (Path(repo.directory) / EXT_ID / "blender_manifest.toml").is_file()
        assert sys.modules[INSTALLED_MODULE].__addon_enabled__
    finally:
        if INSTALLED_MODULE in prefs.addons:
            addon_utils.disable(INSTALLED_MODULE, default_set=True)
        if (Path(repo.directory) / EXT_ID).exists():
            bpy.ops.extensions.package_uninstall(repo_index=_user_default_index(), pkg_id=EXT_ID)
    assert INSTALLED_MODULE not in prefs.addons
    assert not (Path(repo.directory) / EXT_ID).exists()
