"""Mocap Path batch CLI: fit paths to BVH clips and bend clips onto edited paths, headless.

    blender -b --python batch.py -- fit walk.bvh --out walk_path.json
    blender -b --python batch.py -- apply walk.bvh --path bent.json --out walk_bent.bvh
    .venv/bin/python batch.py apply clips/ --path paths/ --out out/ --jobs 2

It loads the add-on from its own folder and runs the same fit and solve as the sidebar.
Exit codes: 0 success; 2 bad input (one ``error:`` line on stderr, no output written);
1 when some of many clips failed (each has a FAIL line) or one clip could not be written
(e.g. a full disk: one ``error:`` line, and every file as it was before the run).

Outputs never overwrite an input or each other: every output path of the run is checked
against every input and every other output (resolved: ``.``, symlinks, hard links and
case) before any work. One clip's files are written into hidden folders beside their
targets and moved into place together at the end; SIGTERM and SIGINT remove them.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import dataclasses
import glob
import importlib.util
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import zlib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUTPUT_FORMATS = (".bvh", ".blend", ".fbx", ".glb", ".json")
VIA_CHOICES = ("auto", "core", "blender")
FLAGS = ("--follow-height", "--verbose", "--root-motion", "--in-place")  # no value
# Deepest joint chain Blender's glTF exporter writes (it recurses per joint; with bpy
# 5.0.1 a 300-joint chain exports and a 400-joint one raises RecursionError)
GLB_MAX_DEPTH = 300


class CliError(Exception):
    """A problem with the user's input: printed as one ``error:`` line, exit code 2."""


def _package():
    """This folder as the ``mocap_path`` package, its ``__init__`` not run yet: the pure
    core then imports as ``mocap_path.core`` without Blender (argument parsing, the
    parent of ``--jobs`` workers), and the add-on loaded later uses the same modules."""
    module = sys.modules.get("mocap_path")
    if module is None:
        spec = importlib.util.spec_from_file_location(
            "mocap_path", HERE / "__init__.py", submodule_search_locations=[str(HERE)]
        )
        module = importlib.util.module_from_spec(spec)
        sys.modules["mocap_path"] = module
    return module


class WriteError(Exception):
    """An output that could not be written whole (full disk, ...): one ``error:`` line,
    exit code 1, and none of the clip's files are moved into place."""


class BatchArgumentParser(argparse.ArgumentParser):
    """argparse with the CLI's error style: one ``error:`` line on stderr, exit 2."""

    def error(self, message: str):
        self.exit(2, f"error: {self.prog}: {message} (see --help)\n")


def load_addon():
    """Import this folder as the ``mocap_path`` package and register it."""
    module = _package()
    if not hasattr(module, "register"):
        import bpy  # noqa: F401  (the add-on needs Blender)

        module.__spec__.loader.exec_module(module)
        module.register()
    return module


# --- argument parsing ---------------------------------------------------------------------


def parse_frames(text: str | None):
    if not text:
        return None
    try:
        first, last = (int(part) for part in text.split(":"))
    except ValueError as error:
        raise CliError(f"--frames {text!r}: use FIRST:LAST, e.g. 10:250") from error
    if last - first < 2:
        raise CliError(f"--frames {text!r}: the range needs at least 3 frames")
    return first, last


def _common_options(command: argparse.ArgumentParser) -> None:
    """Options of fit and apply alike: parallel jobs, route, shard, verbosity."""
    cores = os.cpu_count() or 1
    command.add_argument("--jobs", type=int, default=cores,
                         help=f"clips run in parallel worker processes (default: the core "
                         f"count, {cores})")
    command.add_argument("--via", choices=VIA_CHOICES, default="auto",
                         help="auto: the core alone for a .bvh clip written as .json or .bvh "
                         "(with --report, without --preview), Blender for the rest; core: "
                         "never Blender (refused where it is needed); blender: Blender's "
                         "importer and the add-on, as the sidebar runs (default: auto)")
    command.add_argument("--shard", help="K/N: only the K-th of N disjoint parts of the "
                         "clips, by file name (stable when clips are added), for render "
                         "farms and job arrays (default: every clip)")
    command.add_argument("--object", metavar="NAME",
                         help="the armature whose active action is the clip, in an .fbx, "
                         ".glb, .gltf or .blend input (default: the only armature with an "
                         "action)")
    command.add_argument("--verbose", action="store_true",
                         help="show Blender's own messages (importer, exporters) "
                         "(default: off)")


def _timing_options(apply: argparse.ArgumentParser) -> None:
    """Length, loop, marks and speed of ``apply`` (``timing_request`` reads them)."""
    apply.add_argument("--length", choices=("clip", "curve"),
                       help="clip: the clip walks its own distance; curve: loops added or "
                       "dropped (strides stretched up to 10%%) to walk the curve to its end "
                       "(default: the path file's \"length\", else clip)")
    apply.add_argument("--cycle", default="auto", metavar="auto|A:B",
                       help="auto: the clip's best loop; A:B: the loop from frame A to frame "
                       "B (both played; B+1 should match A), with --length curve "
                       "(default: auto)")
    apply.add_argument("--end-frame", type=int, metavar="F",
                       help="arrive at the curve's end on this scene frame (a mark there) "
                       "(default: none, the clip's own pace)")
    apply.add_argument("--mark", action="append", metavar="DIST@FRAME",
                       help="be DIST metres along the curve on scene FRAME; repeatable; "
                       "--mark and --end-frame replace the path file's \"timing\" list "
                       "(default: the path file's, else none)")
    apply.add_argument("--speed", type=float, metavar="S",
                       help="playback speed, x the clip's, above 0 (default: the path "
                       "file's \"speed\", else 1)")


def build_parser() -> argparse.ArgumentParser:
    _package()
    from mocap_path.core.progress import PROGRESS_CHOICES, PROJECTED, cli_progress_name

    # no abbreviations: an abbreviated --out or --path would slip past the per-clip
    # options the parallel workers are given
    parser = BatchArgumentParser(prog="batch.py", description=__doc__.split("\n")[0],
                                 allow_abbrev=False)
    commands = parser.add_subparsers(dest="command", required=True)

    fit = commands.add_parser("fit", help="fit a path to clips and write path JSON",
                              allow_abbrev=False)
    fit.add_argument("input", help="a clip (.bvh, .fbx, .glb, .gltf, .blend), a folder of "
                     "them or a glob")
    fit.add_argument("--out", required=True,
                     help="path JSON file, or a folder for many clips (required)")
    fit.add_argument("--degree", type=int, default=3, help="polynomial degree, 1-12 "
                     "(default: 3)")
    fit.add_argument("--control-points", type=int, default=0,
                     help="curve control points, 0-64; 0: auto, the fewest that follow the "
                     "root; polynomial, about one per metre or second; bspline, 16 (default: 0)")
    fit.add_argument("--order", type=int, default=4, help="B-spline order, 2-6; a Bezier "
                     "path is 4 (default: 4)")
    fit.add_argument("--curve", choices=("nurbs", "bezier"), default="nurbs",
                     help="the path's curve type (default: nurbs)")
    fit.add_argument("--method", choices=("auto", "polynomial", "bspline"), default="auto",
                     help="auto: the fewest B-spline points that follow the root, through "
                     "where it starts and stops; polynomial in time (Gleicher); or a direct "
                     "B-spline fit (default: auto)")
    fit.add_argument("--frames", help="FIRST:LAST key frames to fit (default: all but a "
                     "leading T-pose)")
    fit.add_argument("--bone", help="motion bone (default: the topmost bone that moves)")
    fit.add_argument("--follow-height", action="store_true",
                     help="fit the vertical axis too, for stairs and slopes (default: off, "
                     "the path lies on the floor)")
    fit.add_argument("--scale", type=float, default=0.0,
                     help="metres per BVH unit (default: 0, guessed from the skeleton)")
    _common_options(fit)

    apply = commands.add_parser("apply", help="bend clips onto a path and write the result",
                                allow_abbrev=False)
    apply.add_argument("input", help="a clip (.bvh, .fbx, .glb, .gltf, .blend), a folder of "
                       "them or a glob")
    apply.add_argument("--path", required=True,
                       help="path JSON (from `fit`, or a curve alone: NURBS, BEZIER or POLY, "
                       "fitted with the defaults and followed from its start), or a folder "
                       "holding <clip>.json for each clip (required)")
    apply.add_argument("--out", required=True,
                       help="output file (.bvh .blend .fbx .glb), or a folder for many clips "
                       "(required)")
    apply.add_argument("--format", choices=("bvh", "blend", "fbx", "glb"),
                       help="output format when --out is a folder (default: the input's "
                       "own: bvh, fbx, glb for .glb and .gltf, blend)")
    apply.add_argument("--progress", choices=[cli_progress_name(m) for m in PROGRESS_CHOICES],
                       default=cli_progress_name(PROJECTED),
                       help="how far along the path each frame is (default: "
                       f"{cli_progress_name(PROJECTED)})")
    apply.add_argument("--orientation", choices=("heading", "tangent"), default="heading",
                       help="turn about the up axis only, or follow the 3D tangent "
                       "(default: heading)")
    apply.add_argument("--feet", choices=("off", "lock"), default="off",
                       help="lock planted feet with leg IK (default: off)")
    apply.add_argument("--foot-bones", default="",
                       help="ankle bones, comma separated (default: found from the skeleton)")
    apply.add_argument("--report", help="write a report JSON here (with many clips: a "
                       "folder, one <clip>.report.json each) (default: none)")
    apply.add_argument("--preview", help="render a top-view PNG here (with many clips: a "
                       "folder, one <clip>.png each) (default: none)")
    _timing_options(apply)
    root = apply.add_mutually_exclusive_group()
    root.add_argument("--root-motion", action="store_true",
                      help="BVH, FBX and GLB out: a new floor-level root joint carries the "
                      "path's frame (position and heading), the clip's top joint moves "
                      "relative to it, for engines' root motion (default: off)")
    root.add_argument("--in-place", action="store_true",
                      help="BVH, FBX and GLB out: the path's travel and turns taken out of "
                      "the top joint, the clip stays at the origin (default: off)")
    _common_options(apply)

    demo = commands.add_parser("demo", help="generate a walk, bend it 90 degrees, write out/demo",
                               allow_abbrev=False)
    demo.add_argument("--out", default=str(HERE / "out" / "demo"),
                      help="folder to write (default: out/demo beside batch.py)")
    return parser


def expand_inputs(pattern: str) -> list[Path]:
    """The clips ``pattern`` names: a file, a folder's clip files (``cli.inputs``:
    .bvh .fbx .glb .gltf .blend) or a glob."""
    _package()
    from mocap_path.cli import inputs

    path = Path(pattern)
    if path.is_dir():
        return inputs.clips_in(path)
    if any(character in pattern for character in "*?["):
        return sorted(Path(p) for p in glob.glob(pattern))
    return [path]


def _argv() -> list[str]:
    if "--" in sys.argv:
        return sys.argv[sys.argv.index("--") + 1 :]
    return sys.argv[1:]


# --- one clip -----------------------------------------------------------------------------


# --- output safety --------------------------------------------------------------------
# Every output of a run is checked against every input and every other output before any
# work (check_run_outputs). One clip's files are written into hidden staging folders
# beside their targets and moved into place together (Staging.commit); the staging
# folders go on any exit, SIGTERM and SIGINT included (_on_signal). A worker started by
# a parent batch dies with it and never commits once that parent is gone.

STAGING_PREFIX = ".mocap_path-"
PARENT_ENV = "MOCAP_PATH_BATCH_PARENT"  # a worker's parent pid, set by run_many
_LIVE_STAGINGS: set[Staging] = set()
_WORKERS: set[subprocess.Popen] = set()
_held = {"depth": 0, "signal": None}  # signals that came during a commit, handled after


def _identity(path: Path) -> str:
    """The file ``path`` names, to compare: absolute, ``.``, ``..`` and symlinks resolved,
    case folded (two names that differ only in case are one file on many disks)."""
    return os.path.realpath(path).casefold()


def _inode(path: Path) -> tuple[int, int] | None:
    try:
        status = os.stat(path)
    except OSError:
        return None
    return status.st_dev, status.st_ino


def _run_outputs(command: str, jobs, args, many: bool) -> list[tuple[Path, str, Path]]:
    """(input, option, target) of every file the run will write."""
    outputs = []
    for input_path, target, _path_file in jobs:
        outputs.append((input_path, "--out", target))
        if command != "apply":
            continue
        if many:
            files = _per_clip_files(args, input_path)
        else:
            files = {option: Path(getattr(args, option)) for option in PER_CLIP_SUFFIX
                     if getattr(args, option, None)}
        outputs += [(input_path, f"--{option}", path) for option, path in files.items()]
    return outputs


def check_run_outputs(command: str, jobs, args, many: bool) -> None:
    """Refuse (CliError) an output that is an input, another output, a folder, or lies in
    a folder that is missing or not writable. Nothing is written but a probe folder."""
    inputs = {}
    for input_path, _target, path_file in jobs:
        for path in (input_path, path_file):
            if path is not None:
                inputs[_identity(path)] = path
                if (inode := _inode(path)) is not None:
                    inputs[inode] = path
    written: dict[object, tuple[Path, str, Path]] = {}
    folders = {}
    for entry in _run_outputs(command, jobs, args, many):
        input_path, option, target = entry
        keys = [_identity(target)] + [key for key in [_inode(target)] if key is not None]
        for key in keys:
            if key in inputs:
                raise CliError(f"{option} {target}: is the input {inputs[key]}, which would "
                               "be overwritten: choose another output name")
            if key in written:
                other_input, other_option, other = written[key]
                if other_input == input_path:
                    raise CliError(f"{other_option} {other} and {option} {target} name the "
                                   "same file: give each output its own name")
                raise CliError(f"{other_input} and {input_path} would both write {target}: "
                               "rename one or give them separate runs")
        written.update(dict.fromkeys(keys, entry))
        if target.is_dir():
            raise CliError(f"{option} {target}: is a folder; name a file")
        if not target.parent.is_dir():
            raise CliError(f"{option} {target}: the folder {target.parent} does not exist")
        folders.setdefault(_identity(target.parent), (option, target.parent))
    for option, folder in folders.values():
        try:
            with _signals_held():  # the probe is never left behind
                os.rmdir(tempfile.mkdtemp(dir=folder, prefix=STAGING_PREFIX))
        except OSError as error:
            raise CliError(f"{option}: cannot write in the folder {folder} "
                           f"({error.strerror})") from error


@contextlib.contextmanager
def _signals_held():
    """SIGTERM / SIGINT that come inside wait until the block is done (see _on_signal)."""
    _held["depth"] += 1
    try:
        yield
    finally:
        _held["depth"] -= 1
    if _held["depth"] == 0 and _held["signal"] is not None:
        signum, _held["signal"] = _held["signal"], None
        _on_signal(signum, None)


def _on_signal(signum: int, _frame) -> None:
    """Stop the workers, remove every staging folder, end with 128 + the signal number."""
    if _held["depth"]:
        _held["signal"] = signum
        return
    for worker in list(_WORKERS):
        with contextlib.suppress(OSError):
            worker.send_signal(signal.SIGTERM)
    for staging in list(_LIVE_STAGINGS):
        staging.discard()
    raise SystemExit(128 + signum)


def install_signal_handlers() -> None:
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, _on_signal)


def _parent_gone() -> bool:
    """Whether this is a worker whose parent batch has ended."""
    parent = os.environ.get(PARENT_ENV)
    return bool(parent) and os.getppid() != int(parent)


def die_with_parent() -> None:
    """In a worker: end (SIGTERM, so staging is removed) as soon as the parent ends.

    Linux: prctl(PR_SET_PDEATHSIG); elsewhere, and as a fallback, a thread that watches
    the parent pid. A worker whose parent is already gone ends at once.
    """
    if not os.environ.get(PARENT_ENV):
        return
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
    if _parent_gone():
        raise SystemExit(128 + signal.SIGTERM)

    def watch():
        while not _parent_gone():
            time.sleep(0.5)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, daemon=True).start()


class Staging:
    """One clip's outputs: written via ``path_for`` into hidden folders beside their
    targets, moved into place together by ``commit``; ``discard`` removes what is left."""

    def __init__(self) -> None:
        self.moves: list[tuple[Path, Path]] = []
        self.folders: list[Path] = []

    def __enter__(self) -> Staging:
        _LIVE_STAGINGS.add(self)
        return self

    def __exit__(self, *_exc) -> None:
        self.discard()

    def path_for(self, target: Path) -> Path:
        """Where to write ``target``'s content (its folder must exist)."""
        if not target.parent.is_dir():
            raise CliError(f"{target.parent}: output folder does not exist")
        with _signals_held():
            # absolute: Blender 4.5's savers resolve a relative path elsewhere than the cwd
            folder = Path(tempfile.mkdtemp(dir=target.parent.absolute(), prefix=STAGING_PREFIX))
            self.folders.append(folder)
        temporary = folder / target.name
        self.moves.append((temporary, target))
        return temporary

    def commit(self) -> None:
        """Move every written file into place (all or none: signals wait; a worker whose
        parent has ended commits nothing). Modes: the replaced file's, else 0666 - umask."""
        with _signals_held():
            if _parent_gone():
                raise WriteError("the batch that started this worker has ended: "
                                 "nothing written")
            for temporary, target in self.moves:
                if not temporary.is_file():
                    raise WriteError(f"{target}: was not written")
            umask = os.umask(0)
            os.umask(umask)
            for temporary, target in self.moves:
                try:
                    mode = os.stat(target).st_mode & 0o7777
                except OSError:
                    mode = 0o666 & ~umask
                os.chmod(temporary, mode)
                os.replace(temporary, target)

    def discard(self) -> None:
        for folder in self.folders:
            shutil.rmtree(folder, ignore_errors=True)
        self.folders = []
        _LIVE_STAGINGS.discard(self)


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def check_png(path: Path, target: Path) -> None:
    """Raise WriteError unless ``path`` is a whole PNG: every chunk there with a right CRC,
    ending in IEND (Blender does not report a failed write: a full disk gave a cut file)."""
    data = path.read_bytes() if path.is_file() else b""
    position = len(PNG_SIGNATURE)
    if data.startswith(PNG_SIGNATURE):
        while position + 12 <= len(data):
            length = int.from_bytes(data[position:position + 4], "big")
            end = position + 12 + length
            body = data[position + 4:end - 4]
            if end > len(data) or zlib.crc32(body) != int.from_bytes(data[end - 4:end], "big"):
                break
            if body[:4] == b"IEND":
                if end == len(data):
                    return
                break
            position = end
    raise WriteError(f"{target}: the preview PNG was not written whole (is the disk full?)")


def _fresh_scene():
    from mocap_path.blender import clip_import

    return clip_import.fresh_scene()


def _import(input_path: Path, scale: float, args):
    """``(scene, armature, ImportedClip, scale)`` of any clip file
    (``blender.clip_import``: BVH, FBX, glTF, .blend; ``--object`` picks the armature)."""
    from mocap_path.blender import clip_import
    from mocap_path.core.bvh import BvhError

    try:
        scene, clip = clip_import.import_clip(input_path, scale, getattr(args, "object", None))
    except (BvhError, clip_import.InputError) as error:
        raise CliError(str(error)) from error
    return scene, clip.ob, clip, clip.scale


def _apply_fit_settings(ob, fit: dict, clip_frames: int, where: str) -> None:
    from mocap_path.cli import core_route

    settings = ob.mocap_path
    try:  # the panel's ranges (never clamped), the bone and the frames in the clip
        core_route.check_fit(fit, ob.data.bones.keys(), clip_frames, where)
    except core_route.InputError as error:
        raise CliError(str(error)) from error
    settings.degree = int(fit.get("degree", 3))
    settings.control_points = int(fit.get("control_points", 0))
    settings.order = int(fit.get("order", 4))
    settings.curve_type = str(fit.get("curve", "NURBS")).upper()
    settings.method = str(fit.get("method", "POLYNOMIAL")).upper()
    settings.follow_height = bool(fit.get("follow_height", False))
    bone = fit.get("bone")
    if bone:
        settings.bone = bone
    frames = fit.get("frames")
    if frames:
        settings.frame_start, settings.frame_end = int(frames[0]), int(frames[1])


def _fit_quality(ob):
    """The bound fit's quality (``core.fit_quality``): errors and end gaps in scene units
    and % of a leg (the armature's thigh + shin; the root's height without legs), verdict."""
    import numpy as np

    from mocap_path.blender import bind, binding, io, solver
    from mocap_path.core.fit import path_quality
    from mocap_path.core.track import RootTrack

    settings = ob.mocap_path
    entry = solver.cached_binding(ob)
    world = io.WorldTrack(entry.frames[entry.fitted], entry.source_world[entry.fitted])
    track = RootTrack(world.frames, world.positions, world.quaternions)
    matrix = np.array(settings.fit_matrix).reshape(4, 4)
    leg = bind.leg_length(ob, settings.fitted_bone, matrix)
    return path_quality(track, binding.original_curve(settings), settings.method,
                        settings.fitted_control_points, leg, settings.follow_height,
                        float(matrix[2, 3]), settings.fitted_order)


def _fit_section(ob, scale: float, explicit_frames, quality) -> dict:
    """The path file's ``fit`` section of the bound armature (``core.fit_section``)."""
    from mocap_path.core.fit_section import fit_section

    settings = ob.mocap_path
    return fit_section(
        degree=settings.degree, control_points=settings.fitted_control_points,
        order=settings.order, method=settings.method, curve=settings.curve_type,
        frames=explicit_frames or (settings.fitted_frame_start, settings.fitted_frame_end),
        bone=settings.fitted_bone, follow_height=settings.follow_height, scale=scale,
        progress=settings.progress, rms=settings.fit_rms, max_error=settings.fit_max,
        quality=quality)


def fit_clip(input_path: Path, out: Path, args) -> str:
    from mocap_path.blender import bind
    from mocap_path.blender.io import read_curve
    from mocap_path.core import path_json
    from mocap_path.core.fit_section import fit_line

    frames = parse_frames(args.frames)
    scene, ob, clip, scale = _import(input_path, args.scale, args)
    fit = {"degree": args.degree, "control_points": args.control_points, "order": args.order,
           "curve": args.curve, "method": args.method.upper(),
           "follow_height": args.follow_height, "bone": args.bone, "frames": frames}
    _apply_fit_settings(ob, fit, clip.last_frame, str(input_path))
    try:
        bind.fit(ob, scene)
    except ValueError as error:
        raise CliError(f"{input_path}: {error}") from error
    quality = _fit_quality(ob)
    document = path_json.make_document(read_curve(ob.mocap_path.curve),
                                       _fit_section(ob, scale, frames, quality))
    with Staging() as staging:
        _write(out, lambda path: path_json.write_json_atomic(path, document), staging)
        staging.commit()
    return fit_line(quality)


def _progress_mode(text: str) -> str:
    from mocap_path.core.progress import PROGRESS_MODES, cli_progress_name

    return next(mode for mode in PROGRESS_MODES if cli_progress_name(mode) == text)


def _set_curve(ob, curve) -> None:
    """Replace the bound curve's geometry by ``curve`` (world coordinates)."""
    import bpy

    from mocap_path.blender import io

    curve_object = ob.mocap_path.curve
    old = curve_object.data
    curve_object.data = io.new_curve_data(old.name, curve)
    curve_object.matrix_world = ((1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1))
    if old.users == 0:
        bpy.data.curves.remove(old)


def _check_apply_outputs(out: Path, args) -> None:
    """A known output format, and existing folders for the output, report and preview."""
    if out.suffix.lower() not in OUTPUT_FORMATS[:-1]:
        raise CliError(f"{out}: unknown output format (use .bvh, .blend, .fbx or .glb)")
    if not out.parent.is_dir():
        raise CliError(f"{out.parent}: output folder does not exist")
    for option, value in (("--report", args.report), ("--preview", args.preview)):
        if value and Path(value).is_dir():
            raise CliError(f"{option} {value}: is a folder; with one clip name a file")
        if value and not Path(value).parent.is_dir():
            raise CliError(f"{Path(value).parent}: {option} folder does not exist")


def apply_clip(input_path: Path, path_file: Path, out: Path, args) -> str:
    from mocap_path.blender import bind, binding, io, report, solver
    from mocap_path.core import path_json
    from mocap_path.core.fit_section import apply_line

    timings: dict[str, float] = {}
    started = time.perf_counter()
    _check_apply_outputs(out, args)
    try:
        curve, fit = path_json.read_path_file(path_file)
    except path_json.PathFileError as error:
        raise CliError(str(error)) from error
    request = timing_request(args, path_file)
    try:
        scale = float(fit.get("scale", 0.0))
    except (TypeError, ValueError) as error:
        raise CliError(f"{path_file}: fit section: scale must be a number") from error
    scene, ob, clip, scale = _import(input_path, scale, args)
    source_clip = clip
    timings["import"] = time.perf_counter() - started
    if out.suffix.lower() == ".glb" and clip.depth > GLB_MAX_DEPTH:
        raise CliError(f"{input_path}: the skeleton is {clip.depth} joints deep; Blender's glTF "
                       f"exporter handles at most {GLB_MAX_DEPTH}: write .fbx, .bvh or .blend")
    try:
        _apply_fit_settings(ob, fit, clip.last_frame,
                            f"{path_file} (fit section, for {input_path})")
    except (TypeError, ValueError) as error:  # a number or a name of the wrong kind
        raise CliError(f"{path_file}: fit section: {error}") from error
    ob.mocap_path.progress = _progress_mode(args.progress)
    ob.mocap_path.orientation = args.orientation.upper()
    ob.mocap_path.foot_bones = args.foot_bones
    if args.foot_bones:
        names = [name.strip() for name in args.foot_bones.split(",") if name.strip()]
        missing = [name for name in names if name not in ob.data.bones]
        if missing:
            raise CliError(f"{input_path}: --foot-bones: no bone {missing[0]!r}")
    mark = time.perf_counter()
    try:
        bind.fit(ob, scene)
    except ValueError as error:
        raise CliError(f"{input_path}: {error}") from error
    timings["fit"] = time.perf_counter() - mark
    quality = _fit_quality(ob)
    mark = time.perf_counter()
    _set_curve(ob, curve)
    timed = _set_timing(ob, request, curve, input_path) if request.active else None
    _resolve(solver, ob, input_path)
    timings["solve"] = time.perf_counter() - mark
    settings = ob.mocap_path
    source_bag = io.channelbag(settings.source_action,
                               settings.source_action.slots.get(settings.source_slot))
    output_bag = io.channelbag(settings.output_action,
                               settings.output_action.slots.get(settings.source_slot))
    fps = binding.scene_fps(scene)
    slides = {}
    if timed is not None:
        timed = solver.cached_binding(ob).timed.timed  # the TimedMotion written
        if clip.source is not None:  # a BVH clip's .bvh: its layout, the timed frames
            clip = dataclasses.replace(clip, source=_timed_layout(clip.source, ob, timed))
        scene.frame_end = timed.end_frame  # the baked exports' range, a .blend's playback
    if args.report:
        try:
            slides = {"source": report.foot_slides(ob, source_bag, fps),
                      "unlocked": report.foot_slides(ob, output_bag, fps) if timed is None
                      else _timed_slides(ob, output_bag, timed, fps)}
        except ValueError as error:  # e.g. no legs: the report measures the feet
            raise CliError(f"{input_path}: --report: {error} (--foot-bones)") from error
    if args.feet == "lock":
        mark = time.perf_counter()
        if not settings.contacts:
            raise CliError(f"{input_path}: no foot contacts found: --feet lock needs planted "
                           "feet (try --foot-bones)")
        settings.lock_feet = True
        _resolve(solver, ob, input_path)
        timings["feet"] = time.perf_counter() - mark
        if args.report:  # timed: during the carried contacts, as the unlocked slides
            slides["locked"] = (report.foot_slides(ob, output_bag, fps) if timed is None
                                else _timed_slides(ob, output_bag,
                                                   solver.cached_binding(ob).timed.timed, fps))
    with Staging() as staging:  # all or nothing: the files move into place together
        mark = time.perf_counter()
        _write(out, lambda path: _write_output(path, clip, ob, source_bag, output_bag, scale,
                                               args), staging)
        timings["write"] = time.perf_counter() - mark
        if args.preview:
            from mocap_path.blender import preview

            mark = time.perf_counter()
            target = Path(args.preview)
            temporary = _write(target, lambda path: preview.render_preview(
                path, scene, ob, source_bag, output_bag), staging)
            check_png(temporary, target)
            timings["preview"] = time.perf_counter() - mark
        timings["total"] = time.perf_counter() - started
        if args.report:
            document = report.clip_report(ob, source_clip, source_bag, output_bag, timings,
                                          quality, slides, fps)
            if timed is not None:
                document = _with_timing(document, ob, timed, request)
            _write(Path(args.report), lambda path: path_json.write_json_atomic(path, document),
                   staging)
        staging.commit()
    line = apply_line(settings.original_length, settings.edited_length,
                      source_clip.num_frames, quality)
    return line if timed is None else line + f", {timed.end_frame} frames timed"


def _set_timing(ob, request, curve, input_path: Path):
    """The binding's Length, Speed and marks of ``request`` (``core.take_timing``), set
    without their update callbacks (the batch re-solves once); with ``--cycle A:B`` the
    window, checked against the curve, is the only loop the timing may use. A .blend
    keeps a live timed binding (its loop searched afresh when re-solved)."""
    from mocap_path.blender import solver, timing
    from mocap_path.core.arc_length import ArcLengthTable
    from mocap_path.core.take import stored_curve
    from mocap_path.core.take_timing import check_cycle, cycle_window
    from mocap_path.core.timing import END

    settings = ob.mocap_path
    request = request.stored()
    length = ArcLengthTable.for_curve(stored_curve(curve)).length
    settings["length"] = [item[0] for item in timing.LENGTH_ITEMS].index(request.length)
    settings["speed"] = request.speed
    settings.marks.clear()
    closed = request.length == timing.CURVE and bool(getattr(stored_curve(curve), "cyclic",
                                                                 False))
    if closed:  # walked round to the end frame: --end-frame's, else the clip's last
        ends = [frame for distance, frame in request.marks if distance == END]
        ob.users_scene[0].frame_end = int(ends[0]) if ends else int(settings.fitted_frame_end)
    for distance, frame in request.marks:
        if closed and distance == END:
            continue  # the scene's end frame, which the closed curve is walked round to
        mark = settings.marks.add()
        mark["distance"] = length if distance == END else distance
        mark["frame"] = int(frame)
    settings["marks_length"] = length
    timing.sync_markers(ob)
    if request.cycle is not None:
        entry = solver.cached_binding(ob)
        if entry.timing is None:
            entry.timing = timing.build_source(ob, entry)
        source = entry.timing
        try:
            loop = cycle_window(source.motion, request.cycle, source.first_frame)
            check_cycle(source.motion, length, loop, source.fit)
        except ValueError as error:
            raise CliError(f"{input_path}: {error}") from error
        source.candidates, source.loop_error = [loop], None
    return True


def _timed_layout(clip, ob, timed):
    """The input's BVH layout with the timed frame count (``core.take_timing``)."""
    from mocap_path.core.take_timing import timed_layout

    return timed_layout(clip, int(timed.first_frame) - 1, timed.source_frames)


def _timed_slides(ob, output_bag, timed, fps: float) -> dict:
    """Per foot: the slide of the timed output during the timed motion's carried
    contacts (``core.take_timing.timed_slides``)."""
    import numpy as np

    from mocap_path.blender import io
    from mocap_path.core.skeleton import forward_kinematics
    from mocap_path.core.take_timing import timed_slides

    frames = io.bone_key_frames(output_bag, ob.mocap_path.fitted_bone)
    skeleton = io.armature_skeleton(ob)
    world = forward_kinematics(skeleton, io.read_all_basis(ob, output_bag, frames),
                               np.array(ob.matrix_world))
    motion = timed.motion
    return timed_slides(world, motion.legs, motion.contacts, skeleton.names, fps)


def _with_timing(document: dict, ob, timed, request) -> dict:
    from mocap_path.blender import io
    from mocap_path.core.report_document import timing_document, with_timing

    motion = timed.motion
    names = io.armature_skeleton(ob).names
    carried = {names[leg.ankle]: [(timed.first_frame + int(a), timed.first_frame + int(b))
                                  for a, b in intervals]
               for leg, intervals in zip(motion.legs, motion.contacts, strict=True)}
    return with_timing(document, timing_document(
        timed, request.stored().speed, carried,
        {names[leg.ankle]: leg.leg_length for leg in motion.legs}))


def _write(target: Path, write, staging: Staging) -> Path:
    """``write(path)`` into ``staging`` for ``target``; an OSError becomes a WriteError."""
    temporary = staging.path_for(target)
    try:
        write(temporary)
    except OSError as error:
        raise WriteError(f"{target}: cannot write ({error.strerror or error})") from error
    return temporary


def _write_output(path: Path, clip, ob, source_bag, output_bag, scale: float,
                  args=None) -> None:
    """The bent clip as .bvh, .blend, .fbx or .glb (from ``path``'s suffix): a BVH clip's
    .bvh in its own layout, another clip's with Blender's BVH exporter; .fbx and .glb with
    ``--root-motion`` / ``--in-place`` from a baked copy (``blender.root_motion``)."""
    from mocap_path.blender import bvh_export, clip_import
    from mocap_path.cli import core_route
    from mocap_path.core import bvh

    suffix = path.suffix.lower()
    if suffix == ".bvh" and clip.source is None:
        clip_import.export_bvh(ob, ob.users_scene[0], path)
    elif suffix == ".bvh":
        bvh.write_bvh(path, bvh_export.retargeted_clip(clip.source, ob, source_bag,
                                                       output_bag, scale))
    elif suffix == ".blend":
        import bpy

        bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    elif (root := core_route.root_option(args)) is not None:
        from mocap_path.blender import root_motion
        from mocap_path.core.take_apply import IN_PLACE, ROOT_MOTION

        mode = ROOT_MOTION if root == "--root-motion" else IN_PLACE
        try:
            with root_motion.exported(ob, mode) as copy:
                _export_baked(copy, path, suffix)
        except ValueError as error:
            raise CliError(f"{root}: {error}") from error
    else:
        _export_baked(ob, path, suffix)


def _resolve(solver, ob, input_path: Path) -> None:
    try:
        solver.resolve(ob)
    except ValueError as error:
        raise CliError(f"{input_path}: {error}") from error


def _export_baked(ob, temporary: Path, suffix: str) -> None:
    import bpy

    for other in bpy.context.view_layer.objects:
        other.select_set(other == ob)
    bpy.context.view_layer.objects.active = ob
    if suffix == ".fbx":
        # The scene take is written only with both "all actions" and "NLA strips" off:
        # with the defaults the file held no animation at all. Every frame's key is kept:
        # the default simplify (1.0) moved the walk's hips up to 6.5 mm (0.7% of a leg).
        bpy.ops.export_scene.fbx(filepath=str(temporary), use_selection=True,
                                 object_types={"ARMATURE"}, add_leaf_bones=False,
                                 bake_anim=True, bake_anim_use_all_actions=False,
                                 bake_anim_use_nla_strips=False,
                                 bake_anim_simplify_factor=0.0)
    else:
        # The active action only: by default the (fake-user) source went in first too,
        # and glTF importers play the first animation.
        bpy.ops.export_scene.gltf(filepath=str(temporary), export_format="GLB",
                                  use_selection=True, export_animations=True,
                                  export_animation_mode="ACTIVE_ACTIONS")
        produced = temporary.with_suffix(".glb")
        if produced != temporary and produced.exists():
            os.replace(produced, temporary)


# --- many clips ---------------------------------------------------------------------------


def _jobs_for(command: str, args, inputs: list[Path]) -> list[tuple[Path, Path, Path | None]]:
    out = Path(args.out)
    many = len(inputs) > 1 or out.is_dir()
    jobs = []
    for input_path in inputs:
        if command == "fit":
            target = out / f"{input_path.stem}.json" if many else out
            jobs.append((input_path, target, None))
        else:
            path_arg = Path(args.path)
            path_file = path_arg / f"{input_path.stem}.json" if path_arg.is_dir() else path_arg
            target = out / f"{input_path.stem}.{_output_format(input_path, args)}" if many \
                else out
            jobs.append((input_path, target, path_file))
    return jobs, many


def _output_format(input_path: Path, args) -> str:
    """A folder run's output format for ``input_path`` (``cli.inputs.output_format``)."""
    from mocap_path.cli import inputs

    return inputs.output_format(input_path, getattr(args, "format", None))


PER_CLIP_SUFFIX = {"report": ".report.json", "preview": ".png"}


def _per_clip_files(args, input_path: Path) -> dict[str, Path]:
    """With many clips ``--report`` / ``--preview`` name folders: the clip's files there."""
    return {option: Path(getattr(args, option)) / f"{input_path.stem}{suffix}"
            for option, suffix in PER_CLIP_SUFFIX.items() if getattr(args, option, None)}


def uses_core(command: str, input_path: Path, target: Path, args) -> bool:
    """Whether this clip runs on the core alone (``--via``, and what it writes)."""
    _package()
    from mocap_path.cli import core_route

    if getattr(args, "object", None) and input_path.suffix.lower() == ".bvh":
        raise CliError(f"{input_path}: --object picks an armature in an .fbx, .glb, .gltf "
                       "or .blend file; a BVH file holds one skeleton")
    if getattr(args, "scale", 0.0) and input_path.suffix.lower() != ".bvh":
        raise CliError(f"{input_path}: --scale is metres per BVH unit; Blender's importer "
                       f"sets the units of a {input_path.suffix} clip")
    via = getattr(args, "via", "auto")
    reason = core_route.blender_needed(command, input_path, target, args)
    root = core_route.root_option(args)
    if root and (via == "blender" or reason is not None):
        _check_root_output(input_path, target, root, reason or "--via blender")
    if via == "blender":
        return False
    if reason is not None and via == "core":
        raise CliError(f"{input_path}: --via core: {reason} needs Blender (use --via auto "
                       "or blender)")
    return reason is None


ROOT_OUTPUTS = (".fbx", ".glb")  # where Blender writes --root-motion / --in-place


def _check_root_output(input_path: Path, target: Path, root: str, reason: str) -> None:
    """Refuse ``root`` (--root-motion / --in-place) where the Blender route cannot write it:
    it writes .fbx and .glb (``blender.root_motion``), the core route a BVH clip's .bvh."""
    suffix = target.suffix.lower()
    if suffix in ROOT_OUTPUTS:
        return
    if suffix == ".blend":
        raise CliError(f"{input_path}: {root} is for exported clips (.fbx, .glb, or a BVH "
                       "clip's .bvh): a .blend output keeps the live path binding instead")
    raise CliError(f"{input_path}: {root} is written for .fbx and .glb outputs, and on the "
                   f"core route for a .bvh clip written as .bvh without --preview (not "
                   f"{reason})")


def run_one(command: str, input_path: Path, target: Path, path_file, args) -> str:
    if uses_core(command, input_path, target, args):
        if command == "fit":
            return fit_clip_core(input_path, target, args)
        return apply_clip_core(input_path, path_file, target, args)
    _package()
    from mocap_path.cli.console import quiet

    with quiet(not getattr(args, "verbose", False)):
        load_addon()
        if command == "fit":
            return fit_clip(input_path, target, args)
        return apply_clip(input_path, path_file, target, args)


def fit_clip_core(input_path: Path, out: Path, args) -> str:
    """``fit_clip`` on the core alone (``mocap_path.cli.core_route``)."""
    from mocap_path.cli import core_route
    from mocap_path.core import path_json

    frames = parse_frames(args.frames)
    try:
        document, message = core_route.fit(input_path, args, frames)
    except core_route.InputError as error:
        raise CliError(str(error)) from error
    with Staging() as staging:
        _write(out, lambda path: path_json.write_json_atomic(path, document), staging)
        staging.commit()
    return message


def apply_clip_core(input_path: Path, path_file: Path, out: Path, args) -> str:
    """``apply_clip`` on the core alone, for a .bvh output (and the report)."""
    from mocap_path.cli import core_route
    from mocap_path.core import bvh, path_json

    started = time.perf_counter()
    _check_apply_outputs(out, args)
    try:
        path_json.read_path_file(path_file)  # its own messages before the timing's
        request = timing_request(args, path_file)
        clip, report, message, timings = core_route.apply(input_path, path_file, args,
                                                          request)
    except path_json.PathFileError as error:
        raise CliError(str(error)) from error
    except core_route.InputError as error:
        raise CliError(str(error)) from error
    with Staging() as staging:  # all or nothing: the files move into place together
        mark = time.perf_counter()
        _write(out, lambda path: bvh.write_bvh(path, clip), staging)
        timings["write"] = time.perf_counter() - mark
        timings["total"] = time.perf_counter() - started
        if report is not None:
            document = report(timings)
            _write(Path(args.report), lambda path: path_json.write_json_atomic(path, document),
                   staging)
        staging.commit()
    return message


def _worker_command(command: str, input_path: Path, target: Path, path_file, argv,
                    input_text: str, args) -> list[str]:
    options = _without_input(argv[1:], input_text) if argv else []
    clip_args = [command, str(input_path), "--out", str(target), "--jobs", "1"]
    if path_file is not None:
        clip_args += ["--path", str(path_file)]
    clip_args += _passthrough(options)
    for option, path in _per_clip_files(args, input_path).items():
        clip_args += [f"--{option}", str(path)]
    if uses_core(command, input_path, target, args):  # this Python, Blender never loaded
        return [sys.executable, __file__, *clip_args]
    import bpy

    if bpy.app.binary_path and not bpy.app.binary_path.endswith(("python", "python3")) \
            and Path(bpy.app.binary_path).name.startswith("blender"):
        return [bpy.app.binary_path, "-b", "--factory-startup", "--python", __file__, "--",
                *clip_args]
    return [sys.executable, __file__, *clip_args]


def _without_input(options: list[str], input_text: str) -> list[str]:
    """``options`` minus the positional INPUT, wherever it was given."""
    result, value_next = list(options), False
    for index, option in enumerate(options):
        if value_next:
            value_next = False
        elif option.startswith("-") and len(option) > 1:
            value_next = "=" not in option and option not in FLAGS
        elif option == input_text:
            del result[index]
            break
    return result


PER_CLIP_OPTIONS = ("--out", "--path", "--jobs", "--report", "--preview", "--shard")


def _passthrough(options: list[str]) -> list[str]:
    """Options of the parent command minus those set per clip."""
    result, skip = [], False
    for option in options:
        if skip:
            skip = False
            continue
        if option in PER_CLIP_OPTIONS:
            skip = True
            continue
        if option.startswith(tuple(f"{name}=" for name in PER_CLIP_OPTIONS)):
            continue
        result.append(option)
    return result


def run_many(command: str, jobs, args, argv) -> int:
    from mocap_path.cli.console import Progress

    failures = 0
    progress = Progress(len(jobs))
    progress.show()
    if args.jobs <= 1:
        for input_path, target, path_file in jobs:
            started = time.perf_counter()
            clip_args = argparse.Namespace(**vars(args))
            for option, path in _per_clip_files(args, input_path).items():
                setattr(clip_args, option, str(path))
            try:
                message = run_one(command, input_path, target, path_file, clip_args)
                elapsed = time.perf_counter() - started
                line = f"ok   {input_path.name} -> {target.name} ({elapsed:.2f} s) {message}"
            except Exception as error:  # noqa: BLE001 - a failed clip must not stop the rest
                failures += 1
                line = f"FAIL {input_path.name} ({time.perf_counter() - started:.2f} s): {error}"
            progress.step(line)
        return failures

    # built here, in the main thread: importing bpy first in a pool thread makes the
    # process crash at exit (SIGSEGV)
    commands = [_worker_command(command, *job, argv, args.input, args) for job in jobs]

    def work(job_and_command):
        (input_path, target, path_file), worker = job_and_command
        started = time.perf_counter()
        result = _run_worker(worker)
        elapsed = time.perf_counter() - started
        lines = [line for line in result.stdout.splitlines() if line.startswith(("ok ", "FAIL"))]
        errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
        chatter = "" if not args.verbose else "".join(
            line + "\n" for line in result.stdout.splitlines() + result.stderr.splitlines()
            if not line.startswith(("ok ", "FAIL", "error:")))
        if result.returncode == 0:
            detail = lines[-1].split(")", 1)[-1].strip() if lines else ""
            return True, chatter + \
                f"ok   {input_path.name} -> {target.name} ({elapsed:.2f} s) {detail}"
        reason = errors[-1][len("error: "):] if errors else f"exit code {result.returncode}"
        return False, chatter + f"FAIL {input_path.name} ({elapsed:.2f} s): {reason}"

    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        for ok, line in pool.map(work, zip(jobs, commands, strict=True)):
            failures += not ok
            progress.step(line)
    return failures


def _run_worker(worker: list[str]) -> subprocess.CompletedProcess:
    """Run one worker; it knows this process as its parent (die_with_parent) and is
    stopped by _on_signal."""
    environment = {**os.environ, PARENT_ENV: str(os.getpid())}
    with subprocess.Popen(worker, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          env=environment) as process:
        _WORKERS.add(process)
        try:
            stdout, stderr = process.communicate()
        finally:
            _WORKERS.discard(process)
    return subprocess.CompletedProcess(worker, process.returncode, stdout, stderr)


# --- demo ---------------------------------------------------------------------------------


def demo(args) -> int:
    """Generate the sample walk, fit it, bend the path 90 degrees left, apply, write out/demo."""
    load_addon()
    from mocap_path.core import bvh, path_json, sample_clip

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    walk = out / "walk.bvh"
    bvh.write_bvh(walk, sample_clip.make_walk_clip())
    fit_args = build_parser().parse_args(["fit", str(walk), "--out", "-", "--control-points",
                                          "8"])
    path_file = out / "walk_path.json"
    print(f"fit:   {fit_clip(walk, path_file, fit_args)}")
    curve, fit = path_json.read_path_file(path_file)
    bent = bend_curve(curve, 90.0)
    bent_file = out / "walk_bent_path.json"
    path_json.write_json_atomic(bent_file, path_json.make_document(bent, fit))
    written = [walk, path_file, bent_file]
    for name in ("walk_bent.bvh", "walk_bent.blend"):
        apply_args = build_parser().parse_args([
            "apply", str(walk), "--path", str(bent_file), "--out", str(out / name),
        ])
        if name.endswith(".bvh"):
            apply_args.report = str(out / "report.json")
            apply_args.preview = str(out / "preview.png")
        apply_args.feet = "lock"
        print(f"apply: {name}: {apply_clip(walk, bent_file, out / name, apply_args)}")
        written.append(out / name)
    written += [out / "report.json", out / "preview.png"]
    print("wrote:")
    for path in written:
        print(f"  {path}")
    return 0


def bend_curve(curve, degrees: float):
    """The curve with every control point after the middle one turned left about it."""
    import numpy as np

    from mocap_path.core.curves import BezierCurve, NurbsCurve

    angle = np.radians(degrees)
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0],
                         [0, 0, 1]])

    def turn(points, pivot_index, pivot):
        points = points.copy()
        points[pivot_index + 1:] = (points[pivot_index + 1:] - pivot) @ rotation.T + pivot
        return points

    if isinstance(curve, BezierCurve):
        middle = len(curve.co) // 2
        pivot = curve.co[middle]
        right = curve.right.copy()
        right[middle] = (right[middle] - pivot) @ rotation.T + pivot
        return BezierCurve(turn(curve.co, middle, pivot), turn(curve.left, middle, pivot),
                           turn(right, middle, pivot))
    middle = len(curve.points) // 2
    return NurbsCurve(turn(curve.points, middle, curve.points[middle]), order=curve.order,
                      weights=curve.weights, endpoint=curve.endpoint)


# --- main ---------------------------------------------------------------------------------


def timing_request(args, path_file: Path):
    """The timing of ``apply`` (``core.take_timing.TimingRequest``): the path file's
    ``timing``, ``length`` and ``speed`` (``core.path_json.read_timing``), the options
    over them; CliError for a malformed ``--mark`` or ``--cycle``, a speed not above 0,
    or ``--cycle A:B`` without Length: Curve."""
    from mocap_path.core import path_json
    from mocap_path.core.take_timing import TimingRequest
    from mocap_path.core.timing import CLIP, CURVE, END

    try:
        stored = path_json.read_timing(path_file)
    except path_json.PathFileError as error:
        raise CliError(str(error)) from error
    marks = [(END if d is None else d, f) for d, f in stored["marks"] or []]
    flag_marks, cycle = _timing_flags(args)
    if args.mark is not None or args.end_frame is not None:
        marks = flag_marks + ([(END, args.end_frame)] if args.end_frame is not None else [])
    length = (args.length or stored["length"] or "clip").upper()
    speed = args.speed if args.speed is not None else stored["speed"]
    if cycle is not None and length != CURVE:
        raise CliError(f"--cycle {args.cycle}: a loop is played with --length curve")
    return TimingRequest(CURVE if length == CURVE else CLIP,
                         1.0 if speed is None else float(speed), tuple(marks), cycle)


def _timing_flags(args) -> tuple[list[tuple[float, int]], tuple[int, int] | None]:
    """``--mark``s and ``--cycle`` parsed and ``--speed`` checked (before any work)."""
    if getattr(args, "command", "apply") != "apply":
        return [], None
    speed = args.speed
    if speed is not None and not (math.isfinite(speed) and speed > 0.0):
        raise CliError(f"--speed {speed:g}: use a number above 0 (x the clip's speed)")
    cycle = None
    if args.cycle != "auto":
        try:
            first, last = (int(part) for part in args.cycle.split(":"))
        except ValueError as error:
            raise CliError(f"--cycle {args.cycle!r}: use auto or FIRST:LAST frames, e.g. "
                           "30:66") from error
        cycle = (first, last)
    return [_parse_mark(text) for text in args.mark or []], cycle


def _parse_mark(text: str) -> tuple[float, int]:
    distance, at, frame = text.partition("@")
    try:
        value, number = float(distance), int(frame)
    except ValueError:
        value = number = None
    if not at or value is None or not math.isfinite(value) or value < 0.0:
        raise CliError(f"--mark {text!r}: use DIST@FRAME, metres along the curve (0 or more) "
                       "and a whole scene frame, e.g. 4.5@120")
    return value, number


def check_numbers(args) -> None:
    """Refuse a non-finite or out-of-range number option."""
    scale = getattr(args, "scale", 0.0)
    if not (math.isfinite(scale) and 0.0 <= scale <= MAX_SCALE):
        raise CliError(f"--scale {scale}: use 0 (guess from the skeleton) or metres per BVH "
                       f"unit up to {MAX_SCALE:g}")
    if getattr(args, "jobs", 1) < 1:
        raise CliError(f"--jobs {args.jobs}: use 1 or more")
    _timing_flags(args)


MAX_SCALE = 1000.0  # metres per BVH unit, as core.path_json.MAX_SCALE (not imported: the
# numbers are checked before the add-on is loaded)


def main(argv: list[str] | None = None) -> int:
    argv = _argv() if argv is None else argv
    args = build_parser().parse_args(argv)
    install_signal_handlers()
    die_with_parent()
    try:
        if args.command == "demo":
            return demo(args)
        check_numbers(args)
        inputs = expand_inputs(args.input)
        if not inputs:
            raise CliError(f"{args.input}: no clips found (.bvh .fbx .glb .gltf .blend)")
        jobs, many = _jobs_for(args.command, args, inputs)
        if args.shard:
            jobs = _shard(jobs, args.shard)
            if not jobs:
                print(f"shard {args.shard}: no clips in this part of {len(inputs)}")
                return 0
        if many:
            _check_folders(args, len(jobs))
        for input_path, target, _path_file in jobs:  # --via core refused before any work
            uses_core(args.command, input_path, target, args)
        check_run_outputs(args.command, jobs, args, many)
        if not many:
            input_path, target, path_file = jobs[0]
            started = time.perf_counter()
            message = run_one(args.command, input_path, target, path_file, args)
            print(f"ok   {input_path.name} -> {target} ({time.perf_counter() - started:.2f} s) "
                  f"{message}")
            return 0
        failures = run_many(args.command, jobs, args, argv)
        if failures:  # 1, never 2: that code means bad input, whatever the clip count
            print(f"{failures} of {len(jobs)} clips failed", file=sys.stderr)
        return 1 if failures else 0
    except CliError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except (WriteError, OSError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 1


def _shard(jobs, text: str):
    """The jobs of shard K/N (``mocap_path.cli.shards``: by the clip's file name)."""
    from mocap_path.cli import shards

    try:
        index, count = shards.parse_shard(text)
    except ValueError as error:
        raise CliError(str(error)) from error
    return [job for job in jobs if shards.shard_of(job[0], count) == index]


def _check_folders(args, clip_count: int) -> None:
    """With many clips --out, --report and --preview name existing folders."""
    if not Path(args.out).is_dir():
        raise CliError(f"{args.out}: output folder does not exist")
    for option in ("report", "preview"):
        folder = getattr(args, option, None)
        if folder and not Path(folder).is_dir():
            raise CliError(f"--{option} {folder}: with {clip_count} clips it names a folder "
                           "(one file per clip), and that folder does not exist")


def _exit(code: int) -> None:
    """End the process with ``code``. With bpy loaded, skip interpreter teardown: the
    Blender 4.5 module can hang there after its leak report (seen with bpy 4.5.17)."""
    sys.stdout.flush()
    sys.stderr.flush()
    if "bpy" in sys.modules:
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    try:
        exit_code = main()
    except SystemExit as stop:  # a signal (_on_signal) or argparse
        exit_code = stop.code if isinstance(stop.code, int) else 1
    _exit(exit_code)
