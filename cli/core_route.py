"""``fit`` and ``apply`` of a BVH clip on the core alone: no Blender imported.

``fit CLIP.bvh --out PATH.json`` and ``apply CLIP.bvh --out OUT.bvh`` (with ``--report``,
without ``--preview``) read the file with ``core.bvh``, fit and solve with ``core.take_fit``
and ``core.take_apply`` (Lock Feet with ``core.take_feet``) and write with ``core.bvh``:
the same numbers the add-on's Blender route gives (``tests/blender/test_batch_core.py``
says how close), in a fraction of the time and memory of Blender's importer. The checks
and messages are the Blender route's; the path file's fit section, the report and the
clip's line are built by the functions that build the Blender route's
(``core.fit_section``, ``core.report_document``), so the documents are the same.
"""

from __future__ import annotations

import time
from pathlib import Path

from ..core import bvh, path_json
from ..core.fit_section import apply_line, fit_line
from ..core.path_json import FIT_RANGES
from ..core.progress import PROGRESS_MODES, cli_progress_name
from ..core.report_document import horizontal_travel, timing_document, timings_seconds, with_timing
from ..core.take import Take
from ..core.take_apply import IN_PLACE, ROOT_MOTION, ApplySettings, apply_take
from ..core.take_fit import FitSettings, fit_section, fit_take
from ..core.take_report import take_report
from ..core.take_timing import time_take, timed_slides

CORE_OUTPUTS = {"apply": (".bvh",)}  # fit writes path JSON whatever the name


class InputError(ValueError):
    """Bad input: one ``error:`` line, exit code 2 (batch's CliError)."""


def blender_needed(command: str, input_path: Path, target: Path, args) -> str | None:
    """Why this clip's job needs Blender, or None when the core alone does it."""
    if input_path.suffix.lower() != ".bvh":
        return f"{input_path.suffix or 'a file without an extension'} input"
    if command == "apply" and target.suffix.lower() not in CORE_OUTPUTS["apply"]:
        return f"{target.suffix or 'extensionless'} output"  # fit writes JSON, any name
    if command == "apply" and getattr(args, "preview", None):
        return "--preview (it renders)"
    return None


def root_option(args) -> str | None:
    """``--root-motion`` or ``--in-place`` when given (the core route writes them)."""
    for option in ("root_motion", "in_place"):
        if getattr(args, option, False):
            return "--" + option.replace("_", "-")
    return None


def read_take(input_path: Path, scale: float) -> Take:
    """The clip as a ``core.take.Take`` at ``scale`` metres per unit (0: guessed)."""
    if not input_path.is_file():
        raise InputError(f"{input_path}: no such BVH file")
    try:
        clip = bvh.parse_bvh(input_path)
        return Take.of(clip, scale)
    except bvh.BvhError as error:
        raise InputError(str(error)) from error
    except ValueError as error:
        raise InputError(f"{input_path}: {error}") from error


def check_fit(fit: dict, names, clip_frames: int, where: str) -> None:
    """The fit section's whole numbers in the panel's ranges (never clamped), its bone in
    the clip and its frames inside it."""
    for name, (low, high) in FIT_RANGES.items():
        value = fit.get(name)
        if value is not None and not low <= int(value) <= high:
            raise InputError(f"{where}: {name.replace('_', ' ')} {value} is out of range: "
                             f"use {low} to {high}")
    bone = fit.get("bone")
    if bone and bone not in names:
        raise InputError(f"{where}: bone {bone!r} is not in the clip's skeleton")
    frames = fit.get("frames")
    if frames:
        first, last = int(frames[0]), int(frames[1])
        if not (1 <= first < last <= clip_frames):
            raise InputError(f"{where}: frames {first}:{last} lie outside the clip's "
                             f"1:{clip_frames}")


def progress_mode(text: str) -> str:
    """The core's progress mode of a ``--progress`` choice."""
    return next(mode for mode in PROGRESS_MODES if cli_progress_name(mode) == text)


def fit(input_path: Path, args, frames) -> tuple[dict, str]:
    """The path document of ``input_path`` fitted with the command line's settings, and
    the clip's line."""
    take = read_take(input_path, args.scale)
    section = {"degree": args.degree, "control_points": args.control_points,
               "order": args.order, "bone": args.bone, "frames": frames}
    check_fit(section, take.names, take.frame_count, str(input_path))
    settings = FitSettings(args.degree, args.control_points, args.order, args.method.upper(),
                           args.curve.upper(), args.follow_height, args.bone or None,
                           tuple(frames) if frames else None)
    try:
        fitted = fit_take(take, settings)
    except ValueError as error:
        raise InputError(f"{input_path}: {error}") from error
    document = path_json.make_document(fitted.curve, fit_section(take, fitted, settings))
    return document, fit_line(fitted.quality)


def _read_apply_inputs(input_path: Path, path_file: Path, args):
    """What ``apply`` and ``apply_timed`` read first: ``(curve, fit section, take, foot
    bones, timings)``, the path file, clip, fit section and ``--foot-bones`` checked."""
    timings: dict[str, float] = {}
    started = time.perf_counter()
    try:
        curve, fit = path_json.read_path_file(path_file)
    except path_json.PathFileError as error:
        raise InputError(str(error)) from error
    take = read_take(input_path, float(fit.get("scale", 0.0) or 0.0))
    timings["import"] = time.perf_counter() - started
    check_fit(fit, take.names, take.frame_count, f"{path_file} (fit section, for {input_path})")
    foot_bones = tuple(name.strip() for name in args.foot_bones.split(",") if name.strip())
    missing = [name for name in foot_bones if name not in take.names]
    if missing:
        raise InputError(f"{input_path}: --foot-bones: no bone {missing[0]!r}")
    return curve, fit, take, foot_bones, timings


def apply(input_path: Path, path_file: Path, args, request=None):
    """``input_path`` bent onto the path file's curve: ``(clip, report, message,
    timings)``; ``report(timings)`` (None without ``--report``) is the report document
    with the timings up to the write, ``core.report_document``'s as the Blender route
    writes it. ``request``: a ``core.take_timing.TimingRequest`` (``apply_timed``)."""
    if request is not None and request.active:
        return apply_timed(input_path, path_file, args, request)
    curve, fit, take, foot_bones, timings = _read_apply_inputs(input_path, path_file, args)
    root = ROOT_MOTION if args.root_motion else IN_PLACE if args.in_place else ""
    settings = ApplySettings(progress_mode(args.progress), args.orientation.upper(),
                             args.feet == "lock", foot_bones, root)
    try:
        result = apply_take(take, FitSettings.of_section(fit), curve, settings,
                            feet=bool(args.report), timings=timings)
    except ValueError as error:
        raise InputError(f"{input_path}: {error}") from error
    report = None
    if args.report:
        try:  # measured now, written with the timings up to the write
            document = take_report(take, result, settings, timings, list(foot_bones) or None)
        except ValueError as error:
            raise InputError(f"{input_path}: --report: {error} (--foot-bones)") from error

        def report(final: dict[str, float]) -> dict:
            return {**document, "timings_s": timings_seconds(final)}
    message = apply_line(result.binding.original_length, result.solved.path_length,
                         take.frame_count, result.fit.quality)
    return result.clip, report, message, timings


def apply_timed(input_path: Path, path_file: Path, args, request):
    """``apply`` of a timed request (``core.take_timing``): the clip with the timed frame
    count, its report with the ``timing`` section; the Blender route's checks and
    messages (``TimingError``, ``LoopError``: exit 2)."""
    curve, fit, take, foot_bones, timings = _read_apply_inputs(input_path, path_file, args)
    settings = ApplySettings(progress_mode(args.progress), args.orientation.upper(), False,
                             foot_bones, "")
    fit_settings = FitSettings.of_section(fit)
    lock = args.feet == "lock"
    try:
        # the untimed apply: the fit, the source's contacts and (for the report) its feet
        result = apply_take(take, fit_settings, curve, settings,
                            feet=bool(args.report) or lock, timings=timings)
        if lock and not any(len(c) for c in result.contacts or []):
            raise ValueError("no foot contacts found: --feet lock needs planted feet (try "
                             "--foot-bones)")
        timed = time_take(take, result.fit, curve, request, settings.progress,
                          settings.orientation, lock, fit_settings.follow_height, timings)
    except ValueError as error:  # TimingError, LoopError and the rest
        raise InputError(f"{input_path}: {error}") from error
    clip = timed.clip
    root = ROOT_MOTION if args.root_motion else IN_PLACE if args.in_place else ""
    if root:
        clip = _timed_root(take, result, timed, root, input_path)
    report = None
    if args.report:
        try:
            document = take_report(take, result, settings, timings, list(foot_bones) or None)
        except ValueError as error:
            raise InputError(f"{input_path}: --report: {error} (--foot-bones)") from error
        motion = timed.timed.motion
        slides = {"unlocked": _slides(take, motion, timed.unlocked)}
        if lock:
            slides["locked"] = _slides(take, motion, timed.basis)
        names = take.names
        carried = {names[leg.ankle]: [(timed.first + int(a), timed.first + int(b))
                                      for a, b in intervals]
                   for leg, intervals in zip(motion.legs, motion.contacts, strict=True)}
        document = with_timing(
            document, timing_document(timed.timed, request.stored().speed, carried,
                                      {names[leg.ankle]: leg.leg_length for leg in motion.legs}),
            slides, horizontal_travel(timed.world[:, :3, 3]), take.fps)

        def report(final: dict[str, float]) -> dict:
            return {**document, "timings_s": timings_seconds(final)}
    message = apply_line(result.binding.original_length, result.solved.path_length,
                         take.frame_count, result.fit.quality)
    return clip, report, message + f", {timed.end_frame} frames timed", timings


def _slides(take, motion, basis) -> dict:
    from ..core.skeleton import forward_kinematics

    world = forward_kinematics(motion.skeleton, basis, motion.object_matrix)
    return timed_slides(world, motion.legs, motion.contacts, take.names, take.fps)


def _timed_root(take, result, timed, root: str, input_path: Path):
    """``--root-motion`` / ``--in-place`` of the timed clip (``core.take_root`` on the
    timed rows; the motion joint must be the file's ROOT)."""
    from dataclasses import replace

    import numpy as np

    from ..core import take_root

    if result.fit.joint != 0:
        raise InputError(f"{input_path}: --{root.lower().replace('_', '-')} with timing needs "
                         "the motion joint to be the file's ROOT")
    lead = result.fit.fitted.start
    world = np.concatenate((np.repeat(timed.world[:1], lead, axis=0), timed.world))
    fit = replace(result.fit, world=world, fitted=slice(lead, lead + len(timed.world)))
    shaped = replace(result, clip=timed.clip, fit=fit, binding=timed.binding,
                     solved=timed.solved, world=world)
    try:
        if root == ROOT_MOTION:
            return take_root.with_root_joint(take, shaped)
        return take_root.in_place(take, shaped)
    except ValueError as error:
        raise InputError(f"{input_path}: {error}") from error
