"""Mocap Path batch CLI: fit paths to BVH clips and bend clips onto edited paths, headless.

    blender -b --python batch.py -- fit walk.bvh --out walk_path.json
    blender -b --python batch.py -- apply walk.bvh --path bent.json --out walk_bent.bvh
    .venv/bin/python batch.py apply clips/ --path paths/ --out out/ --jobs 2

It loads the add-on from its own folder and runs the same fit and solve as the sidebar.
Exit codes: 0 success; 2 bad input (one ``error:`` line on stderr, no output written);
1 when some of many clips failed (each has a FAIL line).
"""

from __future__ import annotations

import argparse
import glob
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUTPUT_FORMATS = (".bvh", ".blend", ".fbx", ".glb", ".json")


class CliError(Exception):
    """A problem with the user's input: printed as one ``error:`` line, exit code 2."""


def load_addon():
    """Import this folder as the ``mocap_path`` package and register it."""
    if "mocap_path" in sys.modules:
        return sys.modules["mocap_path"]
    import bpy  # noqa: F401  (the add-on needs Blender)

    spec = importlib.util.spec_from_file_location(
        "mocap_path", HERE / "__init__.py", submodule_search_locations=[str(HERE)]
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules["mocap_path"] = module
    spec.loader.exec_module(module)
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


def build_parser() -> argparse.ArgumentParser:
    # no abbreviations: an abbreviated --out or --path would slip past the per-clip
    # options the parallel workers are given
    parser = argparse.ArgumentParser(prog="batch.py", description=__doc__.split("\n")[0],
                                     allow_abbrev=False)
    commands = parser.add_subparsers(dest="command", required=True)

    fit = commands.add_parser("fit", help="fit a path to clips and write path JSON",
                              allow_abbrev=False)
    fit.add_argument("input", help="a .bvh file, a folder of them or a glob")
    fit.add_argument("--out", required=True, help="path JSON file, or a folder for many")
    fit.add_argument("--degree", type=int, default=3, help="polynomial degree (1-12)")
    fit.add_argument("--control-points", type=int, default=0,
                     help="curve control points (0: auto, the fewest that follow the root; "
                     "polynomial, about one per metre or second; bspline, 16)")
    fit.add_argument("--order", type=int, default=4, help="B-spline order (2-6)")
    fit.add_argument("--curve", choices=("nurbs", "bezier"), default="nurbs")
    fit.add_argument("--method", choices=("auto", "polynomial", "bspline"), default="auto",
                     help="auto: the fewest B-spline points that follow the root, through "
                     "where it starts and stops (default); polynomial in time (Gleicher); or "
                     "a direct B-spline fit")
    fit.add_argument("--frames", help="FIRST:LAST frames to fit (default: all but a T-pose)")
    fit.add_argument("--bone", help="motion bone (default: found from the data)")
    fit.add_argument("--follow-height", action="store_true", help="fit the vertical axis too")
    fit.add_argument("--scale", type=float, default=0.0,
                     help="metres per BVH unit (default: guessed from the skeleton)")
    fit.add_argument("--jobs", type=int, default=os.cpu_count() or 1)

    apply = commands.add_parser("apply", help="bend clips onto a path and write the result",
                                allow_abbrev=False)
    apply.add_argument("input", help="a .bvh file, a folder of them or a glob")
    apply.add_argument("--path", required=True,
                       help="path JSON, or a folder holding <clip>.json for each clip")
    apply.add_argument("--out", required=True,
                       help="output file (.bvh .blend .fbx .glb), or a folder for many")
    apply.add_argument("--format", choices=("bvh", "blend", "fbx", "glb"), default="bvh",
                       help="output format when --out is a folder")
    apply.add_argument("--progress", choices=("time", "arclength", "projected"),
                       default="projected")
    apply.add_argument("--orientation", choices=("heading", "tangent"), default="heading")
    apply.add_argument("--feet", choices=("off", "lock"), default="off",
                       help="lock planted feet with leg IK (default: off)")
    apply.add_argument("--foot-bones", default="",
                       help="ankle bones, comma separated (default: found from the skeleton)")
    apply.add_argument("--report", help="write a report JSON here (with many clips: a "
                       "folder, one <clip>.report.json each)")
    apply.add_argument("--preview", help="render a top-view PNG here (with many clips: a "
                       "folder, one <clip>.png each)")
    apply.add_argument("--jobs", type=int, default=os.cpu_count() or 1)

    demo = commands.add_parser("demo", help="generate a walk, bend it 90 degrees, write out/demo",
                               allow_abbrev=False)
    demo.add_argument("--out", default=str(HERE / "out" / "demo"))
    return parser


def expand_inputs(pattern: str) -> list[Path]:
    path = Path(pattern)
    if path.is_dir():
        return sorted(path.glob("*.bvh"))
    if any(character in pattern for character in "*?["):
        return sorted(Path(p) for p in glob.glob(pattern))
    return [path]


def _argv() -> list[str]:
    if "--" in sys.argv:
        return sys.argv[sys.argv.index("--") + 1 :]
    return sys.argv[1:]


# --- one clip -----------------------------------------------------------------------------


def _temporary_beside(target: Path) -> Path:
    if not target.parent.is_dir():
        raise CliError(f"{target.parent}: output folder does not exist")
    handle, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.stem}.",
                                    suffix=target.suffix)
    os.close(handle)
    return Path(name)


def _commit(temporary: Path, target: Path) -> None:
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(temporary, 0o666 & ~umask)  # mkstemp made it 0600
    os.replace(temporary, target)


def _fresh_scene():
    import bpy

    for collection in (bpy.data.objects, bpy.data.armatures, bpy.data.curves,
                       bpy.data.actions, bpy.data.meshes, bpy.data.materials,
                       bpy.data.cameras, bpy.data.lights):
        for datablock in list(collection):
            collection.remove(datablock)
    return bpy.context.scene


def _import(input_path: Path, scale: float):
    from mocap_path import bvh_import
    from mocap_path.core.bvh import BvhError

    if not input_path.is_file():
        raise CliError(f"{input_path}: no such BVH file")
    scene = _fresh_scene()
    try:
        ob, clip, scale = bvh_import.import_clip(str(input_path), scale, scene)
    except BvhError as error:
        raise CliError(str(error)) from error
    return scene, ob, clip, scale


FIT_RANGES = {"degree": (1, 12), "control_points": (0, 64), "order": (2, 6)}


def _apply_fit_settings(ob, fit: dict, clip_frames: int, where: str) -> None:
    settings = ob.mocap_path
    for name, (low, high) in FIT_RANGES.items():  # the panel's ranges, never clamped
        value = fit.get(name)
        if value is not None and not low <= int(value) <= high:
            raise CliError(f"{where}: {name.replace('_', ' ')} {value} is out of range: "
                           f"use {low} to {high}")
    settings.degree = int(fit.get("degree", 3))
    settings.control_points = int(fit.get("control_points", 0))
    settings.order = int(fit.get("order", 4))
    settings.curve_type = str(fit.get("curve", "NURBS")).upper()
    settings.method = str(fit.get("method", "POLYNOMIAL")).upper()
    settings.follow_height = bool(fit.get("follow_height", False))
    bone = fit.get("bone")
    if bone:
        if bone not in ob.data.bones:
            raise CliError(f"{where}: bone {bone!r} is not in the clip's skeleton")
        settings.bone = bone
    frames = fit.get("frames")
    if frames:
        first, last = int(frames[0]), int(frames[1])
        if not (1 <= first < last <= clip_frames):
            raise CliError(f"{where}: frames {first}:{last} lie outside the clip's "
                           f"1:{clip_frames}")
        settings.frame_start, settings.frame_end = first, last


def _new_fit_method(settings, method: str) -> str:
    """``--method`` as the add-on's Fit setting for a new fit. Transitional: until the
    add-on's Fit enum offers AUTO (properties.py, wired outside this file), Auto falls back
    to the direct B-spline; the path file then records BSPLINE and the fit line says so.
    (``apply`` never falls back: a path file's AUTO fit cannot be reproduced without it.)"""
    method = method.upper()
    offered = {item.identifier for item in settings.bl_rna.properties["method"].enum_items}
    return "BSPLINE" if method == "AUTO" and method not in offered else method


def _fit_quality(ob):
    """The bound fit's quality (``core.fit_quality``): errors and end gaps in scene units
    and % of a leg (the armature's thigh + shin; the root's height without legs), verdict."""
    import numpy as np

    from mocap_path import binding
    from mocap_path import blender_io as io
    from mocap_path.core.fit import path_quality
    from mocap_path.core.fit_quality import mean_leg_length
    from mocap_path.core.skeleton import rest_pose
    from mocap_path.core.track import RootTrack

    settings = ob.mocap_path
    entry = binding.cached_binding(ob)
    world = io.WorldTrack(entry.frames[entry.fitted], entry.source_world[entry.fitted])
    track = RootTrack(world.frames, world.positions, world.quaternions)
    matrix = np.array(settings.fit_matrix).reshape(4, 4)
    skeleton = io.armature_skeleton(ob)
    try:
        leg = mean_leg_length(skeleton, settings.fitted_bone, rest_pose(skeleton, matrix))
    except ValueError:
        leg = None
    return path_quality(track, binding.original_curve(settings), settings.method,
                        settings.fitted_control_points, leg, settings.follow_height,
                        float(matrix[2, 3]), settings.fitted_order)


def _fit_message(settings, quality) -> str:
    """``fit RMS .. m, max .. m, ends .. / .. m (in % of a leg), N control points (method)``
    and, on the same line (parallel runs pass one line on), the verdict when the path is not
    a fair abstraction of the motion."""
    message = (f"fit RMS {quality.rms:.4f} m, max {quality.max:.4f} m, ends "
               f"{quality.start_gap:.4f} / {quality.end_gap:.4f} m ({quality.figures}), "
               f"{settings.fitted_control_points} control points ({settings.method.lower()})")
    return message if quality.good else f"{message}. {quality.verdict}"


def _fit_section(ob, scale: float, explicit_frames, quality) -> dict:
    settings = ob.mocap_path
    return {
        "degree": settings.degree,
        "control_points": settings.fitted_control_points,
        "order": settings.order if settings.curve_type == "NURBS" else 4,
        "method": settings.method,
        "curve": settings.curve_type,
        "frames": list(explicit_frames) if explicit_frames else
        [int(settings.fitted_frame_start), int(settings.fitted_frame_end)],
        "bone": settings.fitted_bone,
        "follow_height": settings.follow_height,
        "scale": scale,
        "progress": settings.progress,
        "rms": settings.fit_rms,
        "max": settings.fit_max,
        "quality": quality.as_dict(),
    }


def fit_clip(input_path: Path, out: Path, args) -> str:
    from mocap_path import binding
    from mocap_path.blender_io import read_curve
    from mocap_path.core import path_json

    frames = parse_frames(args.frames)
    scene, ob, clip, scale = _import(input_path, args.scale)
    fit = {"degree": args.degree, "control_points": args.control_points, "order": args.order,
           "curve": args.curve, "method": _new_fit_method(ob.mocap_path, args.method),
           "follow_height": args.follow_height, "bone": args.bone, "frames": frames}
    _apply_fit_settings(ob, fit, clip.num_frames, str(input_path))
    try:
        binding.fit(ob, scene)
    except ValueError as error:
        raise CliError(f"{input_path}: {error}") from error
    quality = _fit_quality(ob)
    document = path_json.make_document(read_curve(ob.mocap_path.curve),
                                       _fit_section(ob, scale, frames, quality))
    try:
        path_json.write_json_atomic(out, document)
    except FileNotFoundError as error:
        raise CliError(str(error)) from error
    message = _fit_message(ob.mocap_path, quality)
    if args.method == "auto" and ob.mocap_path.method != "AUTO":
        message += " (this add-on has no Auto fit yet)"
    return message


def _progress_mode(text: str) -> str:
    return {"time": "TIME", "arclength": "ARC_LENGTH", "projected": "PROJECTED"}[text]


def _set_curve(ob, curve) -> None:
    """Replace the bound curve's geometry by ``curve`` (world coordinates)."""
    import bpy

    from mocap_path import blender_io as io

    curve_object = ob.mocap_path.curve
    old = curve_object.data
    curve_object.data = io.new_curve_data(old.name, curve)
    curve_object.matrix_world = ((1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1))
    if old.users == 0:
        bpy.data.curves.remove(old)


def apply_clip(input_path: Path, path_file: Path, out: Path, args) -> str:
    from mocap_path import binding, bvh_export, report
    from mocap_path import blender_io as io
    from mocap_path.core import bvh, path_json

    timings: dict[str, float] = {}
    started = time.perf_counter()
    if out.suffix.lower() not in OUTPUT_FORMATS[:-1]:
        raise CliError(f"{out}: unknown output format (use .bvh, .blend, .fbx or .glb)")
    if not out.parent.is_dir():
        raise CliError(f"{out.parent}: output folder does not exist")
    for option, value in (("--report", args.report), ("--preview", args.preview)):
        if value and Path(value).is_dir():
            raise CliError(f"{option} {value}: is a folder; with one clip name a file")
        if value and not Path(value).parent.is_dir():
            raise CliError(f"{Path(value).parent}: {option} folder does not exist")
    try:
        curve, fit = path_json.read_path_file(path_file)
    except path_json.PathFileError as error:
        raise CliError(str(error)) from error
    try:
        scale = float(fit.get("scale", 0.0))
    except (TypeError, ValueError) as error:
        raise CliError(f"{path_file}: fit section: scale must be a number") from error
    scene, ob, clip, scale = _import(input_path, scale)
    timings["import"] = time.perf_counter() - started
    try:
        _apply_fit_settings(ob, fit, clip.num_frames,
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
        binding.fit(ob, scene)
    except ValueError as error:
        raise CliError(f"{input_path}: {error}") from error
    timings["fit"] = time.perf_counter() - mark
    quality = _fit_quality(ob)
    mark = time.perf_counter()
    _set_curve(ob, curve)
    _resolve(binding, ob, input_path)
    timings["solve"] = time.perf_counter() - mark
    settings = ob.mocap_path
    source_bag = io.channelbag(settings.source_action,
                               settings.source_action.slots.get(settings.source_slot))
    output_bag = io.channelbag(settings.output_action,
                               settings.output_action.slots.get(settings.source_slot))
    feet_report = {}
    if args.report:
        fps = binding.scene_fps(scene)
        feet_report = {"source": report.feet_metrics(ob, source_bag, fps),
                       "unlocked": report.feet_metrics(ob, output_bag, fps)}
    if args.feet == "lock":
        mark = time.perf_counter()
        if not settings.contacts:
            raise CliError(f"{input_path}: no foot contacts found: --feet lock needs planted "
                           "feet (try --foot-bones)")
        settings.lock_feet = True
        _resolve(binding, ob, input_path)
        timings["feet"] = time.perf_counter() - mark
        if args.report:
            feet_report["locked"] = report.feet_metrics(ob, output_bag, binding.scene_fps(scene))
    mark = time.perf_counter()
    temporary = _temporary_beside(out)
    try:
        suffix = out.suffix.lower()
        if suffix == ".bvh":
            bvh.write_bvh(temporary, bvh_export.retargeted_clip(clip, ob, source_bag,
                                                                output_bag, scale))
        elif suffix == ".blend":
            import bpy

            temporary.unlink()  # else Blender keeps the empty placeholder as a .blend1 backup
            bpy.ops.wm.save_as_mainfile(filepath=str(temporary), copy=True)
        else:
            _export_baked(ob, temporary, suffix)
        _commit(temporary, out)
    finally:
        if temporary.exists():
            temporary.unlink()
    timings["write"] = time.perf_counter() - mark
    try:  # all or nothing: a failed preview or report takes the output with it
        if args.preview:
            from mocap_path import preview

            mark = time.perf_counter()
            preview.render_preview(Path(args.preview), scene, ob, source_bag, output_bag)
            timings["preview"] = time.perf_counter() - mark
        timings["total"] = time.perf_counter() - started
        if args.report:
            document = report.clip_report(ob, clip, scene, source_bag, output_bag, timings)
            document["feet"] = feet_report
            document["fit"]["quality"] = quality.as_dict()
            path_json.write_json_atomic(args.report, document)
    except Exception:
        for written in (out, Path(args.preview) if args.preview else None):
            if written is not None and written.exists():
                written.unlink()
        raise
    message = (f"path {settings.original_length:.2f} m -> {settings.edited_length:.2f} m, "
               f"{clip.num_frames} frames, fit {quality.figures}")
    return message if quality.good else f"{message}. {quality.verdict}"


def _resolve(binding, ob, input_path: Path) -> None:
    try:
        binding.resolve(ob)
    except ValueError as error:
        raise CliError(f"{input_path}: {error}") from error


def _export_baked(ob, temporary: Path, suffix: str) -> None:
    import bpy

    for other in bpy.context.view_layer.objects:
        other.select_set(other == ob)
    bpy.context.view_layer.objects.active = ob
    if suffix == ".fbx":
        # The scene take is written only with both "all actions" and "NLA strips" off:
        # with the defaults the file held no animation at all.
        bpy.ops.export_scene.fbx(filepath=str(temporary), use_selection=True,
                                 object_types={"ARMATURE"}, add_leaf_bones=False,
                                 bake_anim=True, bake_anim_use_all_actions=False,
                                 bake_anim_use_nla_strips=False)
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
            target = out / f"{input_path.stem}.{args.format}" if many else out
            jobs.append((input_path, target, path_file))
    return jobs, many


PER_CLIP_SUFFIX = {"report": ".report.json", "preview": ".png"}


def _per_clip_files(args, input_path: Path) -> dict[str, Path]:
    """With many clips ``--report`` / ``--preview`` name folders: the clip's files there."""
    return {option: Path(getattr(args, option)) / f"{input_path.stem}{suffix}"
            for option, suffix in PER_CLIP_SUFFIX.items() if getattr(args, option, None)}


def run_one(command: str, input_path: Path, target: Path, path_file, args) -> str:
    load_addon()
    if command == "fit":
        return fit_clip(input_path, target, args)
    return apply_clip(input_path, path_file, target, args)


def _worker_command(command: str, input_path: Path, target: Path, path_file, argv,
                    input_text: str, args) -> list[str]:
    import bpy

    options = _without_input(argv[1:], input_text) if argv else []
    clip_args = [command, str(input_path), "--out", str(target), "--jobs", "1"]
    if path_file is not None:
        clip_args += ["--path", str(path_file)]
    clip_args += _passthrough(options)
    for option, path in _per_clip_files(args, input_path).items():
        clip_args += [f"--{option}", str(path)]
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
            value_next = "=" not in option and option != "--follow-height"
        elif option == input_text:
            del result[index]
            break
    return result


def _passthrough(options: list[str]) -> list[str]:
    """Options of the parent command minus those set per clip."""
    result, skip = [], False
    for option in options:
        if skip:
            skip = False
            continue
        if option in ("--out", "--path", "--jobs", "--report", "--preview"):
            skip = True
            continue
        if option.startswith(("--out=", "--path=", "--jobs=", "--report=", "--preview=")):
            continue
        result.append(option)
    return result


def run_many(command: str, jobs, args, argv) -> int:
    failures = 0
    if args.jobs <= 1:
        for input_path, target, path_file in jobs:
            started = time.perf_counter()
            clip_args = argparse.Namespace(**vars(args))
            for option, path in _per_clip_files(args, input_path).items():
                setattr(clip_args, option, str(path))
            try:
                message = run_one(command, input_path, target, path_file, clip_args)
                elapsed = time.perf_counter() - started
                print(f"ok   {input_path.name} -> {target.name} ({elapsed:.2f} s) {message}",
                      flush=True)
            except Exception as error:  # noqa: BLE001 - a failed clip must not stop the rest
                failures += 1
                print(f"FAIL {input_path.name} ({time.perf_counter() - started:.2f} s): {error}",
                      flush=True)
        return failures

    # built here, in the main thread: importing bpy first in a pool thread makes the
    # process crash at exit (SIGSEGV)
    commands = [_worker_command(command, *job, argv, args.input, args) for job in jobs]

    def work(job_and_command):
        (input_path, target, path_file), worker = job_and_command
        started = time.perf_counter()
        result = subprocess.run(worker, capture_output=True, text=True)
        elapsed = time.perf_counter() - started
        lines = [line for line in result.stdout.splitlines() if line.startswith(("ok ", "FAIL"))]
        errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
        if result.returncode == 0:
            detail = lines[-1].split(")", 1)[-1].strip() if lines else ""
            return True, f"ok   {input_path.name} -> {target.name} ({elapsed:.2f} s) {detail}"
        reason = errors[-1][len("error: "):] if errors else f"exit code {result.returncode}"
        return False, f"FAIL {input_path.name} ({elapsed:.2f} s): {reason}"

    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        for ok, line in pool.map(work, zip(jobs, commands, strict=True)):
            failures += not ok
            print(line, flush=True)
    return failures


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


def main(argv: list[str] | None = None) -> int:
    argv = _argv() if argv is None else argv
    args = build_parser().parse_args(argv)
    try:
        if args.command == "demo":
            return demo(args)
        inputs = expand_inputs(args.input)
        if not inputs:
            raise CliError(f"{args.input}: no .bvh files found")
        jobs, many = _jobs_for(args.command, args, inputs)
        if not many:
            input_path, target, path_file = jobs[0]
            started = time.perf_counter()
            message = run_one(args.command, input_path, target, path_file, args)
            print(f"ok   {input_path.name} -> {target} ({time.perf_counter() - started:.2f} s) "
                  f"{message}")
            return 0
        if not Path(args.out).is_dir():
            raise CliError(f"{args.out}: output folder does not exist")
        for option in ("report", "preview"):
            folder = getattr(args, option, None)
            if folder and not Path(folder).is_dir():
                raise CliError(f"--{option} {folder}: with {len(jobs)} clips it names a folder "
                               "(one file per clip), and that folder does not exist")
        failures = run_many(args.command, jobs, args, argv)
        if failures:  # 1, never 2: that code means bad input, whatever the clip count
            print(f"{failures} of {len(jobs)} clips failed", file=sys.stderr)
        return 1 if failures else 0
    except CliError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2


def _exit(code: int) -> None:
    """End the process with ``code``. With bpy loaded, skip interpreter teardown: the
    Blender 4.5 module can hang there after its leak report (seen with bpy 4.5.17)."""
    sys.stdout.flush()
    sys.stderr.flush()
    if "bpy" in sys.modules:
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    _exit(main())
