"""Fit Path: fit the path curve, its ghost and the output action, and bind the motion.

Also the foot contacts the binding lists (detected at fit time, and again when the foot
bones change).
"""

from __future__ import annotations

import warnings

import bpy
import numpy as np

from ..core import fit as core_fit
from ..core.arc_length import ArcLengthTable
from ..core.fit_quality import mean_leg_length
from ..core.skeleton import rest_pose
from . import binding, io, lifecycle, solver
from . import feet as feet_io

GHOST_COLOR = (0.55, 0.55, 0.55, 1.0)


def _fit_range(frames: np.ndarray, settings, skip: int) -> slice:
    if settings.frame_start and settings.frame_end and settings.frame_start > settings.frame_end:
        raise io.MotionError(
            f"the frame range starts at {settings.frame_start}, after its end "
            f"{settings.frame_end}: swap them")
    start = int(np.searchsorted(frames, settings.frame_start - 1e-4)) if settings.frame_start \
        else skip
    stop = (
        int(np.searchsorted(frames, settings.frame_end + 1e-4, side="right"))
        if settings.frame_end
        else len(frames)
    )
    if stop - start < 3:
        raise io.MotionError(
            f"the frame range {settings.frame_start}-{settings.frame_end} holds {stop - start} "
            "keyed frame(s): widen it to at least 3"
        )
    return slice(start, stop)


def fit(ob, scene=None) -> list[str]:
    """Fit Path: create or refit the path curve, ghost, output action and binding.

    Returns warnings for the user. Raises ``MotionError``/``ValueError`` with a clear
    message and leaves nothing half-made behind.
    """
    problem = binding.check_armature(ob)
    if problem:
        raise io.MotionError(problem)
    settings = ob.mocap_path
    if settings.is_bound:
        _check_source_kept(ob)
        solver.follow_renames(ob)
    _check_playing_take(ob)
    action, slot, bag = binding.source(ob)
    bone = settings.bone or io.find_motion_bone(ob, bag)
    if not bone:
        raise io.MotionError(
            f"no bone of {ob.name!r} moves in {action.name!r}: the clip has no root "
            "translation to fit a path to"
        )
    if bone not in ob.data.bones:
        raise io.MotionError(f"{ob.name!r} has no bone named {bone!r}")
    object_matrix = np.array(ob.matrix_world)
    if settings.source_action is not None:
        object_matrix = np.array(settings.fit_matrix).reshape(4, 4)
    world = io.read_world_track(ob, bag, bone, object_matrix)
    skip = io.leading_rest_frames(ob, bag, bone, world.frames)
    fitted = _fit_range(world.frames, settings, skip)
    track = binding.root_track(world, fitted)
    fps = binding.scene_fps(scene)
    units_per_metre = 1.0 / (scene.unit_settings.scale_length if scene else 1.0)
    control_points = settings.control_points or (
        None if settings.method == core_fit.AUTO  # Auto picks the fewest that hug the root
        else core_fit.default_control_points(track, settings.order, units_per_metre, fps,
                                             settings.method))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        path_fit = core_fit.fit_path(
            track,
            degree=settings.degree,
            control_points=control_points,
            order=4 if settings.curve_type == "BEZIER" else settings.order,
            method=settings.method,
            curve_type=settings.curve_type,
            follow_height=settings.follow_height,
            floor_height=float(object_matrix[2, 3]),
            leg_length=leg_length(ob, bone, object_matrix),
            fps=fps,
        )
    notes = [str(w.message) for w in caught]
    created = []
    first_fit = settings.source_action is None
    binding.release_user_curve(ob)  # Fit Path binds to the fitted path: the user's is left
    if settings.curve is not None and binding.sharers(ob, "curve", settings.curve) and \
            settings.curve.get(binding.OWNER_KEY) != ob.name:
        settings.curve = settings.ghost = None  # a duplicate: give it curves of its own
    _own_output_action(ob)
    try:
        _install(ob, action, slot, bone, path_fit, object_matrix, world, fitted, created)
        settings.fitted_fps = fps
        solver.forget(ob)
        _store_contacts(ob, bag, world.frames[fitted], fps, notes)
        solver.resolve(ob)
    except Exception:
        if first_fit:  # leave the armature exactly as it was: no half-made binding
            if settings.source_action is not None:
                lifecycle.remove(ob)
            for datablock in reversed(created):
                _remove_id(datablock)
        raise
    if skip and not settings.frame_start:
        notes.append("the first frame is a T-pose: left out of the fitted range")
    for name, value, inside in (
            ("start", settings.frame_start, world.frames[0] - 1e-4 <= settings.frame_start),
            ("end", settings.frame_end, settings.frame_end <= world.frames[-1] + 1e-4)):
        if value and not inside:
            notes.append(f"the frame range {name} {value} lies outside the clip's keys "
                         f"({world.frames[0]:g}-{world.frames[-1]:g}): fitted to the clip")
    return notes


def leg_length(ob, bone: str, object_matrix: np.ndarray) -> float | None:
    """Mean thigh + shin of the armature's legs below ``bone`` (world units, at
    ``object_matrix``), the leg a fit is judged by; None without legs."""
    skeleton = io.armature_skeleton(ob)
    try:
        return mean_leg_length(skeleton, bone, rest_pose(skeleton, object_matrix))
    except ValueError:
        return None


def _store_contacts(ob, bag, frames, fps: float, notes: list[str]) -> None:
    """Detect the source's foot contacts into the binding (the panel lists them)."""
    settings = ob.mocap_path
    settings.contacts.clear()
    try:
        rows = feet_io.detect(ob, bag, frames, settings, fps)
    except ValueError as error:
        notes.append(f"no foot contacts found ({error}): Lock Feet is unavailable")
        return
    for foot, first, last in rows:
        _add_contact(settings, foot, first, last)


def _add_contact(settings, foot: str, first: int, last: int) -> None:
    row = settings.contacts.add()
    # Item assignment skips the rows' update callbacks: each would re-solve the binding
    # (three per row, with a half-filled contact list); the caller re-solves once.
    row["foot"], row["frame_start"], row["frame_end"] = foot, first, last


def redetect_contacts(ob) -> None:
    """Other foot bones: contacts are detected for the feet that have no rows yet, rows of
    feet no longer chosen are dropped, the rest (edited or not) stay; then a re-solve.
    A name that finds no foot changes no row: the re-solve says what is wrong."""
    settings = ob.mocap_path
    if settings.source_action is None:
        return
    try:
        _action, _slot, bag = binding.source(ob)
        frames = io.bone_key_frames(bag, settings.fitted_bone)
        inside = (frames >= settings.fitted_frame_start - 1e-4) & \
            (frames <= settings.fitted_frame_end + 1e-4)
        detected = feet_io.detect(ob, bag, frames[inside], settings, binding.binding_fps(settings))
    except ValueError as error:  # MotionError too: shown by the re-solve below
        print(f"Mocap Path: {ob.name}: {error}")
    else:
        feet = {foot for foot, _first, _last in detected}
        kept = {row.foot for row in settings.contacts if row.foot in feet}
        for index in reversed(range(len(settings.contacts))):
            if settings.contacts[index].foot not in feet:
                settings.contacts.remove(index)
        for foot, first, last in detected:
            if foot not in kept:
                _add_contact(settings, foot, first, last)
    solver.request_resolve(ob)


def _check_source_kept(ob) -> None:
    """A binding whose source action was deleted: refused. Its output is the source bent
    onto the path; binding it as a new source would bend the bend (and lose the edited
    path); Remove Path keeps it as the armature's action, then it may be bound."""
    settings = ob.mocap_path
    if settings.source_action is not None:
        return
    output = settings.output_action
    named = f" {output.name!r}" if output is not None else ""
    raise io.MotionError(
        f"the source action of {ob.name!r} was deleted: Fit Path does not bind the bent "
        f"output{named} in its place. Undo (Ctrl+Z) brings the source back; or Remove Path "
        "(it keeps the bent motion as the armature's action), then Fit Path binds that")


def _check_playing_take(ob) -> None:
    """A bound armature must play its output action for Fit Path to refit it.

    Playing the source again (reassigned by hand): the output goes back on, the animator's
    keys in it kept. Playing another take: refused, nothing changed; binding that take
    would drop this binding, its edited path and output, so it is the user's call
    (Remove Path, then Fit Path).
    """
    settings = ob.mocap_path
    adt = ob.animation_data
    playing = adt.action if adt is not None else None
    output = settings.output_action
    if settings.source_action is None or playing is None or playing == output:
        return
    if playing == settings.source_action and output is not None:
        binding.assign(ob, output, settings.source_slot)
        return
    raise io.MotionError(
        f"{ob.name!r} plays {playing.name!r}, not its path's output"
        f"{f' {output.name!r}' if output is not None else ''}: to bind that take, Remove "
        f"Path (it puts {settings.source_action.name!r} back), assign the take and press "
        "Fit Path; or assign the output back")


def _own_output_action(ob) -> None:
    """A duplicate (Alt+D, or Shift+D without Duplicate Action) shares its original's
    output action: before refitting, give it a copy of its own, so that it never writes
    the original's motion."""
    output = ob.mocap_path.output_action
    if output is not None and binding.sharers(ob, "output_action", output):
        _new_output(ob, output)


def _new_output(ob, template) -> bpy.types.Action:
    """A copy of ``template`` as the binding's output action, named after the source,
    playing on the armature."""
    settings = ob.mocap_path
    output = template.copy()
    source = settings.source_action
    output.name = f"{source.name}_path" if source is not None else template.name
    output.use_fake_user = False
    settings.output_action = output
    binding.assign(ob, output, settings.source_slot)
    return output


def _install(ob, action, slot, bone, path_fit, object_matrix, world, fitted, created):
    settings = ob.mocap_path
    first_fit = settings.source_action is None
    collection = ob.users_collection[0] if ob.users_collection else bpy.context.scene.collection
    name = f"{ob.name}_path"
    # a path converted to a mesh is the user's now: new curves, the mesh left as it is
    curve_object = _replace_curve(binding.own_curve(settings.curve), name, path_fit.curve,
                                  collection, created)
    ghost = _replace_curve(binding.own_curve(settings.ghost), f"{name}_original",
                           path_fit.curve, collection, created)
    _style_ghost(ghost)
    if first_fit:
        holders = binding.sharers(ob, "source_action", action)
        # a source another binding already keeps: its fake user is that binding's doing
        settings.source_had_fake_user = (holders[0].mocap_path.source_had_fake_user
                                         if holders else action.use_fake_user)
        settings.source_slot = slot.identifier if slot is not None else ""
        action.use_fake_user = True
        settings.source_action = action
    if first_fit or settings.output_action is None:  # (the output deleted: a new one)
        created.append(_new_output(ob, action))
    settings.curve = curve_object
    settings.ghost = ghost
    curve_object[binding.OWNER_KEY] = ob.name
    settings.bone = bone
    settings.fitted_bone = bone
    settings.fitted_curve_type = settings.curve_type
    settings.fitted_order = 4 if settings.curve_type == "BEZIER" else settings.order
    settings.fitted_control_points = path_fit.control_points
    settings.fit_matrix = object_matrix.ravel().tolist()
    settings.fitted_frame_start = float(world.frames[fitted][0])
    settings.fitted_frame_end = float(world.frames[fitted][-1])
    stored = io.read_curve(curve_object)  # as Blender stores it (float32)
    _store_points(settings, stored)
    _store_parameter_frames(settings, path_fit.parameter_frames)
    settings.fit_rms = path_fit.rms
    settings.fit_max = path_fit.max
    quality = path_fit.quality
    if quality is not None:
        settings.fit_start_gap, settings.fit_end_gap = quality.start_gap, quality.end_gap
        settings.fit_leg_length = quality.leg_length
        settings.fit_good, settings.fit_verdict = quality.good, quality.verdict
    settings.original_length = ArcLengthTable.for_curve(stored).length


def _replace_curve(existing, name, curve, collection, created):
    data = io.new_curve_data(name, curve)
    created.append(data)
    if existing is not None:
        old = existing.data
        existing.data = data
        existing.matrix_world = np.eye(4).T.tolist()
        if old is not None and old.users == 0:
            bpy.data.curves.remove(old)
        if not existing.users_collection:  # deleted from the scene: put it back
            collection.objects.link(existing)
        return existing
    curve_object = bpy.data.objects.new(name, data)
    created.append(curve_object)
    collection.objects.link(curve_object)
    return curve_object


def _style_ghost(ghost) -> None:
    ghost.hide_select = True
    ghost.color = GHOST_COLOR
    ghost.show_in_front = False
    ghost.lock_location = ghost.lock_rotation = ghost.lock_scale = (True, True, True)
    ghost.data.bevel_depth = 0.0


def _store_points(settings, curve) -> None:
    settings.original_points.clear()
    if isinstance(curve, io.BezierCurve):
        for co, left, right in zip(curve.co, curve.left, curve.right, strict=True):
            point = settings.original_points.add()
            point.co, point.handle_left, point.handle_right = co, left, right
    else:
        for co, weight in zip(curve.points, curve.weights, strict=True):
            point = settings.original_points.add()
            point.co, point.weight = co, weight


def _store_parameter_frames(settings, parameter_frames) -> None:
    """An adaptive fit's parameter frames into the binding (none for uniform knots)."""
    rows = settings.parameter_frames
    rows.clear()
    if parameter_frames is None:
        return
    for _ in range(len(parameter_frames)):
        rows.add()
    rows.foreach_set("frame", np.asarray(parameter_frames, dtype=np.float32))


def _remove_id(datablock) -> None:
    try:
        if isinstance(datablock, bpy.types.Object):
            bpy.data.objects.remove(datablock)
        elif isinstance(datablock, bpy.types.Curve):
            bpy.data.curves.remove(datablock)
        elif isinstance(datablock, bpy.types.Action):
            bpy.data.actions.remove(datablock)
    except ReferenceError:
        pass
