"""Fit, re-solve, reset, bake and remove: the add-on's actions on one armature.

Operators, the live handler and the batch CLI all call these functions. Each takes the
armature object and looks everything else up through ``ob.mocap_path``; the only state
kept in Python is a cache of numpy arrays (the core binding) keyed by the armature's
``session_uid`` and a fingerprint, rebuilt from the stored data whenever it is missing.
"""

from __future__ import annotations

import hashlib
import warnings
from dataclasses import dataclass

import bpy
import numpy as np

from . import blender_io as io
from . import feet as feet_io
from .core import fit as core_fit
from .core.arc_length import ArcLengthTable
from .core.solve import PathBinding, bind, solve
from .core.track import RootTrack

GHOST_COLOR = (0.55, 0.55, 0.55, 1.0)


@dataclass
class CachedBinding:
    """Arrays derived from the source action, valid while ``fingerprint`` matches."""

    fingerprint: str
    bone: str
    frames: np.ndarray  # every key frame of the motion bone (N,)
    fitted: slice  # the fitted range within ``frames``
    source_world: np.ndarray  # (N, 4, 4) at the fit-time object matrix
    basis_from_armature: np.ndarray  # (N, 4, 4) inverse of parent pose @ rest
    euler_reference: np.ndarray | None
    path_binding: PathBinding
    feet: object = None  # feet.FeetCache when Lock Feet is on
    last_solved: str = ""
    unrotated: np.ndarray | None = None  # (M, 3, 3) R_bound^T @ linear part, fitted frames
    basis_quaternions: np.ndarray | None = None  # (N, 4) rotations of basis_from_armature
    rigid: bool = False  # no scale or shear anywhere: the re-solve may stay in quaternions
    end_inverses: np.ndarray | None = None  # (2, 4, 4) inverses of the first, last fitted
    basis_constant: bool = False  # basis_from_armature is one matrix on every frame
    writer: io.KeyWriter | None = None  # remembers the keys last written to the output

    def __post_init__(self) -> None:
        source = self.source_world[self.fitted]
        bound = io.rotations.quat_to_matrix(io.WorldTrack(self.frames[self.fitted], source)
                                            .quaternions)
        self.unrotated = np.swapaxes(bound, 1, 2) @ source[:, :3, :3]
        self.end_inverses = np.linalg.inv(source[[0, -1]])
        linear = self.basis_from_armature[:, :3, :3]
        self.rigid = bool(
            np.allclose(self.unrotated, np.eye(3), atol=1e-5)
            and np.allclose(linear @ np.swapaxes(linear, 1, 2), np.eye(3), atol=1e-5)
        )
        self.basis_quaternions = io.rotations.quat_from_matrix(linear)
        self.basis_constant = bool(np.all(self.basis_from_armature == self.basis_from_armature[:1]))
        self.writer = io.KeyWriter()


_cache: dict[int, CachedBinding] = {}
# session_uids of armatures a drag re-solved with the feet locked on the current frame
# only (and not measured): the handler's settle timer, a frame change or a save locks and
# measures the whole clip once the drag stops
_pending: set[int] = set()
# Drags lock the current frame only: None means in the UI only (headless runs have no
# timers to finish the lock, so every re-solve there locks the whole clip).
LIVE_DRAGS: bool | None = None


def live_drags() -> bool:
    return not bpy.app.background if LIVE_DRAGS is None else LIVE_DRAGS


def clear_cache() -> None:
    """Forget every cached binding (file load, undo): they are rebuilt on demand."""
    _cache.clear()
    _pending.clear()


def find_stored_pending() -> None:
    """Bindings stored half locked (a drag's state kept by undo, or saved) are pending."""
    for ob in bound_armatures():
        if ob.mocap_path.feet_pending:
            _pending.add(ob.session_uid)


def has_pending() -> bool:
    return bool(_pending)


def complete_pending() -> None:
    """Lock the whole clip, and measure the feet, of every armature a drag left pending."""
    pending = set(_pending)
    _pending.clear()
    for ob in bound_armatures():
        if ob.session_uid in pending and ob.mocap_path.lock_feet:
            request_resolve(ob)
        elif ob.session_uid in pending:
            _mark_pending(ob, False)


def _mark_pending(ob, pending: bool) -> None:
    if pending:
        _pending.add(ob.session_uid)
    else:
        _pending.discard(ob.session_uid)
    if ob.mocap_path.feet_pending != pending:
        ob.mocap_path.feet_pending = pending


def forget(ob) -> None:
    """Drop the cached binding of one armature (its source changed)."""
    _cache.pop(ob.session_uid, None)


def bound_armatures():
    """Armature objects in the file that carry a binding."""
    return [
        ob
        for ob in bpy.data.objects
        if ob.type == "ARMATURE" and ob.mocap_path.source_action is not None
    ]


# --- validation ---------------------------------------------------------------------------


def check_armature(ob) -> str | None:
    """Why ``ob`` cannot get a path, or None."""
    if ob is None or ob.type != "ARMATURE":
        return "select an armature with a mocap action"
    if ob.library is not None or ob.override_library is not None:
        return f"{ob.name!r} is linked from a library and read-only: make it local first"
    settings = ob.mocap_path
    action = settings.source_action or (ob.animation_data and ob.animation_data.action)
    if action is None:
        return f"{ob.name!r} has no action: import or assign a mocap clip first"
    return None


def _source(ob):
    settings = ob.mocap_path
    if settings.source_action is not None:
        action = settings.source_action
        slot = action.slots.get(settings.source_slot) if settings.source_slot else None
    else:
        action = ob.animation_data.action
        slot = ob.animation_data.action_slot
    bag = io.channelbag(action, slot)
    if bag is None:
        raise io.MotionError(f"action {action.name!r} has no animation for {ob.name!r}")
    return action, slot, bag


# --- fitting ------------------------------------------------------------------------------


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


def _root_track(world: io.WorldTrack, fitted: slice) -> RootTrack:
    return RootTrack(
        world.frames[fitted], world.positions[fitted], world.quaternions[fitted]
    )


def fit(ob, scene=None) -> list[str]:
    """Fit Path: create or refit the path curve, ghost, output action and binding.

    Returns warnings for the user. Raises ``MotionError``/``ValueError`` with a clear
    message and leaves nothing half-made behind.
    """
    problem = check_armature(ob)
    if problem:
        raise io.MotionError(problem)
    settings = ob.mocap_path
    _check_playing_take(ob)
    action, slot, bag = _source(ob)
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
    track = _root_track(world, fitted)
    fps = scene_fps(scene)
    units_per_metre = 1.0 / (scene.unit_settings.scale_length if scene else 1.0)
    control_points = settings.control_points or core_fit.default_control_points(
        track, settings.order, units_per_metre, fps, settings.method
    )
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
        )
    notes = [str(w.message) for w in caught]
    created = []
    first_fit = settings.source_action is None
    if settings.curve is not None and _sharers(ob, "curve", settings.curve) and \
            settings.curve.get(OWNER_KEY) != ob.name:
        settings.curve = settings.ghost = None  # a duplicate: give it curves of its own
    _own_output_action(ob)
    try:
        _install(ob, action, slot, bone, path_fit, object_matrix, world, fitted, created)
        settings.fitted_fps = fps
        _cache.pop(ob.session_uid, None)
        _store_contacts(ob, bag, world.frames[fitted], fps, notes)
        resolve(ob)
    except Exception:
        if first_fit:  # leave the armature exactly as it was: no half-made binding
            if settings.source_action is not None:
                remove(ob)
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
        _action, _slot, bag = _source(ob)
        frames = io.bone_key_frames(bag, settings.fitted_bone)
        inside = (frames >= settings.fitted_frame_start - 1e-4) & \
            (frames <= settings.fitted_frame_end + 1e-4)
        detected = feet_io.detect(ob, bag, frames[inside], settings, binding_fps(settings))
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
    request_resolve(ob)


def scene_fps(scene=None) -> float:
    scene = scene or bpy.context.scene
    return scene.render.fps / scene.render.fps_base


def binding_fps(settings) -> float:
    """The frame rate the binding was fitted at (the scene's, for files fitted before it
    was stored): changing the scene's rate later does not change the solve."""
    return settings.fitted_fps or scene_fps()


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
        _assign(ob, output, settings.source_slot)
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
    if output is not None and _sharers(ob, "output_action", output):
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
    _assign(ob, output, settings.source_slot)
    return output


def _assign(ob, action, slot_identifier: str) -> None:
    ob.animation_data.action = action
    if slot_identifier and action.slots.get(slot_identifier):
        ob.animation_data.action_slot = action.slots[slot_identifier]


def _install(ob, action, slot, bone, path_fit, object_matrix, world, fitted, created):
    settings = ob.mocap_path
    first_fit = settings.source_action is None
    collection = ob.users_collection[0] if ob.users_collection else bpy.context.scene.collection
    name = f"{ob.name}_path"
    curve_object = _replace_curve(settings.curve, name, path_fit.curve, collection, created)
    ghost = _replace_curve(settings.ghost, f"{name}_original", path_fit.curve, collection, created)
    _style_ghost(ghost)
    if first_fit:
        holders = _sharers(ob, "source_action", action)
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
    curve_object[OWNER_KEY] = ob.name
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
    settings.fit_rms = path_fit.rms
    settings.fit_max = path_fit.max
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


def original_curve(settings):
    """The fitted path as stored in the binding (world coordinates)."""
    points = settings.original_points
    co = np.array([p.co for p in points], dtype=float)
    if settings.fitted_curve_type == "BEZIER":
        left = np.array([p.handle_left for p in points], dtype=float)
        right = np.array([p.handle_right for p in points], dtype=float)
        return io.BezierCurve(co, left, right)
    weights = np.array([p.weight for p in points], dtype=float)
    return io.NurbsCurve(co, order=min(settings.fitted_order, len(co)), weights=weights)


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


# --- solving ------------------------------------------------------------------------------


def _fingerprint(ob) -> str:
    settings = ob.mocap_path
    action = settings.source_action
    bag = io.channelbag(action, action.slots.get(settings.source_slot))
    key_count = sum(len(fc.keyframe_points) for fc in bag.fcurves) if bag else 0
    parts = (
        action.name, settings.fitted_bone, settings.progress, settings.orientation,
        settings.fitted_frame_start, settings.fitted_frame_end, key_count,
        tuple(settings.fit_matrix), settings.fitted_curve_type, settings.fitted_order,
        tuple(tuple(p.co) + (p.weight,) for p in settings.original_points),
        settings.lock_feet, settings.foot_bones, binding_fps(settings),
        tuple((c.foot, c.frame_start, c.frame_end) for c in settings.contacts),
    )
    return hashlib.sha1(repr(parts).encode()).hexdigest()


def _build_cache(ob, fingerprint: str) -> CachedBinding:
    settings = ob.mocap_path
    action, _slot, bag = _source(ob)
    bone = settings.fitted_bone
    object_matrix = np.array(settings.fit_matrix).reshape(4, 4)
    world = io.read_world_track(ob, bag, bone, object_matrix)
    start = int(np.searchsorted(world.frames, settings.fitted_frame_start - 1e-4))
    stop = int(np.searchsorted(world.frames, settings.fitted_frame_end + 1e-4, side="right"))
    fitted = slice(start, stop)
    bone_data = ob.data.bones[bone]
    parent_rest = np.broadcast_to(io.rest_relative(bone_data), world.matrices.shape).copy()
    if bone_data.parent is not None:
        parent_rest = io.pose_matrices(ob, bag, bone_data.parent.name, world.frames) @ parent_rest
    path_binding = bind(
        _root_track(world, fitted), original_curve(settings), settings.progress,
        settings.orientation, fps=binding_fps(settings),
    )
    entry = CachedBinding(
        fingerprint, bone, world.frames, fitted, world.matrices, np.linalg.inv(parent_rest),
        io.first_euler(bag, bone), path_binding,
    )
    if settings.lock_feet:
        entry.feet = feet_io.build(ob, bag, entry, settings, original_curve(settings),
                                   binding_fps(settings))
    return entry


def cached_binding(ob) -> CachedBinding:
    fingerprint = _fingerprint(ob)
    entry = _cache.get(ob.session_uid)
    if entry is None or entry.fingerprint != fingerprint:
        entry = _build_cache(ob, fingerprint)
        _cache[ob.session_uid] = entry
    return entry


def _fitted_world(entry: CachedBinding, solved, frames: slice) -> np.ndarray:
    """World matrices (M, 4, 4) of the fitted frames ``frames`` (a slice), solved."""
    return _world_of(entry, solved.rotations[frames], solved.positions[frames], frames)


def _world_of(entry: CachedBinding, rotations: np.ndarray, positions: np.ndarray,
              frames: slice) -> np.ndarray:
    """World matrices (M, 4, 4) of the fitted frames ``frames`` (a slice) from their
    solved ``rotations`` (M, 4) and ``positions`` (M, 3).

    Each frame's matrix turns as a whole, from the rotation it was bound with to the
    solved one: scale, and the shear a non-uniformly scaled object adds, stay the
    source's (rebuilding rotation * column scale dropped the shear: no identity).
    """
    world = np.zeros((len(rotations), 4, 4))
    world[:, :3, :3] = io.rotations.quat_to_matrix(rotations)
    if not entry.rigid:
        world[:, :3, :3] = world[:, :3, :3] @ entry.unrotated[frames]
    world[:, :3, 3] = positions
    world[:, 3, 3] = 1.0
    return world


def _outside_world(entry: CachedBinding, solved) -> list[tuple[slice, np.ndarray]]:
    """World matrices of the frames outside the fitted range: the nearest end, rigidly."""
    start, stop = entry.fitted.start, entry.fitted.stop
    moved = []
    for end, outside, inverse in ((slice(0, 1), slice(0, start), 0),
                                  (slice(-1, None), slice(stop, len(entry.frames)), 1)):
        if outside.stop > outside.start:
            new = _fitted_world(entry, solved, end)[0]
            moved.append((outside, new @ entry.end_inverses[inverse]
                          @ entry.source_world[outside]))
    return moved


def solved_world(entry: CachedBinding, curve):
    """World matrices (N, 4, 4) of the motion bone with the fitted range on ``curve``,
    and the ``SolvedMotion``."""
    solved = solve(entry.path_binding, curve)
    world = np.empty_like(entry.source_world)
    world[entry.fitted] = _fitted_world(entry, solved, slice(None))
    for outside, matrices in _outside_world(entry, solved):
        world[outside] = matrices
    return world, solved


def solved_pose(entry: CachedBinding, curve):
    """Positions (N, 3) and rotations (N, 4) of the motion bone, for rigid rigs.

    The quaternion twin of ``solved_world``: no (N, 4, 4) matrices but on the frames
    outside the fitted range.
    """
    solved = solve(entry.path_binding, curve)
    positions = np.empty((len(entry.frames), 3))
    rotations = np.empty((len(entry.frames), 4))
    positions[entry.fitted] = solved.positions
    rotations[entry.fitted] = solved.rotations
    for outside, matrices in _outside_world(entry, solved):
        positions[outside] = matrices[:, :3, 3]
        rotations[outside] = io.rotations.quat_from_linear(matrices[:, :3, :3])
    return positions, rotations, solved


def _basis_locations(entry: CachedBinding, armature_positions: np.ndarray) -> np.ndarray:
    """Bone locations (N, 3) of armature-space positions: ``basis_from_armature`` applied
    (one matrix for all frames when the bone has no animated parent)."""
    if entry.basis_constant:
        frame = entry.basis_from_armature[0]
        return armature_positions @ frame[:3, :3].T + frame[:3, 3]
    frame = entry.basis_from_armature
    return np.einsum("nij,nj->ni", frame[:, :3, :3], armature_positions) + frame[:, :3, 3]


@dataclass
class _Solved:
    """A re-solve of the motion bone on every key frame: its basis matrices (N, 4, 4), or
    for rigid rigs its pose channels only (locations (N, 3), quaternions (N, 4))."""

    solved: object  # core.solve.SolvedMotion of the fitted frames
    basis: np.ndarray | None = None
    locations: np.ndarray | None = None
    quaternions: np.ndarray | None = None


def _solve_motion(ob, entry: CachedBinding, curve, channels_only: bool) -> _Solved:
    """The motion bone re-solved on ``curve``; in pose channels when ``channels_only``
    and the rig is rigid (no (N, 4, 4) matrices), else as basis matrices."""
    object_rotation = _rigid_rotation(ob)
    if channels_only and entry.rigid and object_rotation is not None:
        # rigid rig: stay in quaternions; only the translations need the frames
        positions, rotations, solved = solved_pose(entry, curve)
        unrotate = io.rotations.quat_conjugate(object_rotation)
        if entry.basis_constant:  # one constant factor: one product a frame
            quaternions = io.rotations.quat_multiply(
                io.rotations.quat_multiply(entry.basis_quaternions[0], unrotate), rotations)
        else:
            quaternions = io.rotations.quat_multiply(
                entry.basis_quaternions, io.rotations.quat_multiply(unrotate, rotations))
        object_inverse = np.array(ob.matrix_world.inverted())
        locations = _basis_locations(
            entry, positions @ object_inverse[:3, :3].T + object_inverse[:3, 3])
        return _Solved(solved, locations=locations, quaternions=quaternions)
    world, solved = solved_world(entry, curve)
    return _Solved(solved, basis=entry.basis_from_armature @ (np.array(
        ob.matrix_world.inverted()) @ world))


def _resolve_whole(ob, entry: CachedBinding, output_bag, motion: _Solved, curve,
                   measure: bool) -> None:
    """Lock the feet on every frame (Lock Feet on) and write whole F-curves."""
    settings = ob.mocap_path
    leg_bases = {}
    if entry.feet is not None:
        if motion.basis is None:
            motion = _solve_motion(ob, entry, curve, channels_only=False)
        leg_bases, after = feet_io.lock(entry.feet, entry, motion.basis, motion.solved, curve,
                                        np.array(ob.matrix_world), measure=measure)
        if after is not None:
            _store_slide(settings, entry.feet.source_slide, after)
    locations, quaternions = motion.locations, motion.quaternions
    if quaternions is None:
        locations, quaternions = io.pose_of_basis(motion.basis)  # the lock moved the root
    io.write_bone_motion(ob, output_bag, entry.bone, entry.frames, locations, quaternions,
                         entry.euler_reference, writer=entry.writer)
    _restore_unlocked(settings, output_bag, set(leg_bases), entry.writer)
    if leg_bases:
        io.write_rotation_frames(ob, output_bag, leg_bases, entry.feet.leg_keys,
                                 writer=entry.writer)


def _resolve_live(ob, entry: CachedBinding, output_bag, curve) -> float | None:
    """A drag's re-solve with Lock Feet on: solve, lock and write the frame on screen only
    (the motion bone is solved on the window's span of frames alone). Returns the edited
    path's length.

    None, writing nothing that a whole write would not replace, when that cannot be
    done exactly: the frame is outside the fitted range (the lock does not reach there),
    the output's leg channels are not the binding's, or the frame lies between two keys
    whose segment eases (stale handles would bend it).
    """
    frames = _current_window(entry)
    settings = ob.mocap_path
    if frames is None or (_locked_bones(settings) != set(entry.feet.leg_names.values())
                          or not _plays_directly(ob)):
        return None
    window = feet_io.window(entry.feet, *frames)
    span = slice(window.start, window.start + window.plan.frame_count)
    solved = solve(entry.path_binding, curve, np.arange(span.start, span.stop))
    world = _world_of(entry, solved.rotations, solved.positions, span)
    first_key = entry.fitted.start + span.start
    motion_span = entry.basis_from_armature[first_key:first_key + len(world)] @ (
        np.array(ob.matrix_world.inverted()) @ world)
    leg_bases, moved = feet_io.lock_live(entry.feet, entry, window, motion_span,
                                         solved.frame_rotations, np.array(ob.matrix_world))
    shown = entry.fitted.start + np.arange(frames[0], frames[1] + 1)
    basis = motion_span[shown - first_key]
    if moved is not None:
        basis[np.searchsorted(shown, moved[0])] = moved[1]
    locations, quaternions = io.pose_of_basis(basis)
    eased_ok = len(shown) == 1  # on a key, its value alone is what shows
    # legs first: they check their channels before the motion bone is written
    written = (io.write_rotation_keys_at(ob, output_bag, leg_bases, entry.feet.leg_keys,
                                         shown, entry.writer, eased_ok)
               and io.write_bone_motion_at(ob, output_bag, entry.bone, len(entry.frames),
                                           shown, locations, quaternions, entry.writer,
                                           eased_ok))
    return solved.path_length if written else None


def _plays_directly(ob) -> bool:
    """Whether the output action is the armature's active action, read at scene time
    (an NLA strip or tweak mode would show other frames than the scene's)."""
    data = ob.animation_data
    return (data is not None and data.action == ob.mocap_path.output_action
            and not data.use_tweak_mode)


def _current_window(entry: CachedBinding) -> tuple[int, int] | None:
    """The fitted frames (indices) the scene's current frame shows (subframe included):
    its key, or the two keys around it; None outside the fitted range."""
    fitted = entry.frames[entry.fitted]
    frame = bpy.context.scene.frame_current_final
    if not fitted[0] - 1e-4 <= frame <= fitted[-1] + 1e-4:
        return None
    after = int(np.searchsorted(fitted, frame - 1e-4))
    before = after if abs(fitted[after] - frame) <= 1e-4 else after - 1
    return before, after


def curve_fingerprint(ob) -> tuple[str, object]:
    """The current curve (world) and a hash of what the solve depends on live."""
    settings = ob.mocap_path
    curve = io.read_curve(settings.curve)
    data = io.curve_points_array(curve)
    matrix = np.array(ob.matrix_world).ravel()
    kind = repr((type(curve).__name__, getattr(curve, "order", 4),
                 getattr(curve, "endpoint", True))).encode()
    return hashlib.sha1(kind + data.tobytes() + matrix.tobytes()).hexdigest(), curve


def _set_status(settings, status: str, message: str = "") -> None:
    if settings.status != status:
        settings.status = status
    if settings.status_message != message:
        settings.status_message = message


def resolve(ob, force: bool = True) -> bool:
    """Re-solve the motion bone onto the current curve and rewrite the output action.

    Returns True when keys were written. Errors mark the binding broken and re-raise.
    """
    settings = ob.mocap_path
    if settings.source_action is None:
        return False
    try:
        if settings.curve is None or not settings.curve.users_collection:
            raise io.MotionError("the path curve was deleted: Fit Path makes a new one, Remove "
                                 "Path restores the source")
        if settings.output_action is None:
            raise io.MotionError("the output action was deleted: Fit Path again")
        _check_owner(ob)
        entry = cached_binding(ob)
        if entry.feet is not None:
            feet_io.check_scale(ob)  # the object may have been scaled since the cache
        fingerprint, curve = curve_fingerprint(ob)
        if not force and fingerprint == entry.last_solved:
            return False
        live = entry.feet is not None and not force and live_drags()
        output = settings.output_action
        output_bag = io.channelbag(output, output.slots.get(settings.source_slot), ensure=True)
        if force:
            entry.writer.forget()  # the output's keys may have changed since the last write
        path_length = _resolve_live(ob, entry, output_bag, curve) if live else None
        if path_length is None:
            motion = _solve_motion(ob, entry, curve, channels_only=entry.feet is None)
            path_length = motion.solved.path_length
            _resolve_whole(ob, entry, output_bag, motion, curve, measure=not live)
        _mark_pending(ob, live)
        entry.last_solved = fingerprint
    except Exception as error:
        _set_status(settings, "BROKEN", str(error))
        raise
    if abs(settings.edited_length - path_length) > 1e-9:
        settings.edited_length = path_length
    _set_status(settings, "LIVE")
    return True


OWNER_KEY = "mocap_path_owner"


def _sharers(ob, pointer: str, datablock) -> list:
    """The other bound armatures whose binding's ``pointer`` (curve, ghost, source_action,
    output_action) is ``datablock``: duplicates, or two bindings of one take."""
    return [other for other in bound_armatures() if other != ob
            and getattr(other.mocap_path, pointer) == datablock]


def _check_owner(ob) -> None:
    """A duplicated armature shares its original's curve: only the owner may drive it."""
    curve_object = ob.mocap_path.curve
    if not _sharers(ob, "curve", curve_object):
        if curve_object.get(OWNER_KEY) != ob.name:
            curve_object[OWNER_KEY] = ob.name  # follows renames
        return
    if curve_object.get(OWNER_KEY) != ob.name:
        raise io.MotionError(
            f"{ob.name!r} shares the path of {curve_object.get(OWNER_KEY)!r} (a duplicate?): "
            "Fit Path to give it its own path"
        )


def _rigid_rotation(ob) -> np.ndarray | None:
    """The object's rotation quaternion when its scale is uniform (no shear), else None."""
    scale = ob.matrix_world.to_scale()
    if max(scale) - min(scale) > 1e-6 * max(scale):
        return None
    return np.array(ob.matrix_world.to_quaternion())


def _store_slide(settings, before: list[dict], after: list[dict]) -> None:
    """The panel's foot-slide figures: means over the feet (weighted by contact steps),
    the largest single-frame slide, and the skating share, source and locked."""
    def mean(reports, key):
        steps = sum(r.get("steps", 0) for r in reports)
        return sum(r[key] * r.get("steps", 0) for r in reports) / steps if steps else 0.0

    def largest(reports, key):
        return max((r[key] for r in reports if r.get("steps")), default=0.0)

    for name, value in (("slide_before", mean(before, "mean_pct")),
                        ("slide_after", mean(after, "mean_pct")),
                        ("slide_length_before", mean(before, "mean")),
                        ("slide_length_after", mean(after, "mean")),
                        ("slide_max_before", largest(before, "max_pct")),
                        ("slide_max_after", largest(after, "max_pct")),
                        ("skating_before", 100.0 * mean(before, "skating_ratio")),
                        ("skating_after", 100.0 * mean(after, "skating_ratio"))):
        if abs(getattr(settings, name) - value) > 1e-9:
            setattr(settings, name, value)


def _locked_bones(settings) -> set[str]:
    """The leg bones whose keys Lock Feet last wrote in the output action."""
    return {name for name in settings.locked_bones.split(",") if name}


def _restore_unlocked(settings, output_bag, locked: set[str], writer: io.KeyWriter) -> None:
    """Bones Lock Feet wrote before but not now get the source's keys back.

    Only those: keys the animator edited in the output action on other bones stay.
    """
    previous = _locked_bones(settings)
    if previous - locked:
        source = settings.source_action
        source_bag = io.channelbag(source, source.slots.get(settings.source_slot))
        for name in previous - locked:
            io.copy_bone_keys(source_bag, output_bag, name)
            writer.forget(io.bone_path(name, ""))
    if previous != locked:
        settings.locked_bones = ",".join(sorted(locked))


def request_resolve(ob) -> None:
    """Re-solve after a settings change; errors only mark the binding broken."""
    if ob is None or ob.mocap_path.source_action is None:
        return
    try:
        resolve(ob)
    except Exception as error:  # noqa: BLE001 - shown in the panel, never raised into UI
        print(f"Mocap Path: {ob.name}: {error}")


# --- reset, bake, remove ------------------------------------------------------------------


def reset(ob) -> None:
    """Put the curve back to the fitted original."""
    settings = ob.mocap_path
    if settings.curve is None:
        raise io.MotionError("the path curve was deleted: Fit Path again or Remove Path")
    original = original_curve(settings)
    curve_object = settings.curve
    curve_object.matrix_world = np.eye(4).tolist()
    # New data every time: points, order, Endpoint and handle types all come back.
    old = curve_object.data
    curve_object.data = io.new_curve_data(old.name, original)
    if old.users == 0:
        bpy.data.curves.remove(old)
    resolve(ob)


def bake(ob, keep_binding: bool = True) -> bpy.types.Action:
    """Copy the current result into a standalone action; optionally drop the binding."""
    settings = ob.mocap_path
    resolve(ob)
    baked = settings.output_action.copy()
    baked.name = f"{settings.source_action.name}_baked"
    baked.use_fake_user = True
    if not keep_binding:
        slot_identifier = settings.source_slot
        remove(ob)
        _assign(ob, baked, slot_identifier)
    return baked


def remove(ob) -> None:
    """Remove curve, ghost, output action and binding; re-assign the source action."""
    settings = ob.mocap_path
    source = settings.source_action
    slot_identifier = settings.source_slot
    for pointer in ("curve", "ghost"):
        curve_object = getattr(settings, pointer)
        if curve_object is not None and _sharers(ob, pointer, curve_object):
            # a duplicate's binding: the original keeps its curves
            setattr(settings, pointer, None)
            continue
        if curve_object is not None:
            data = curve_object.data
            setattr(settings, pointer, None)
            bpy.data.objects.remove(curve_object)
            if data is not None and data.users == 0:
                bpy.data.curves.remove(data)
    output = settings.output_action
    if ob.animation_data is None:
        ob.animation_data_create()
    if source is not None:
        _assign(ob, source, slot_identifier)
        if not _sharers(ob, "source_action", source):  # else another binding keeps it
            source.use_fake_user = settings.source_had_fake_user
    settings.output_action = None
    if output is not None and output.users == 0:  # kept if an NLA strip still uses it
        bpy.data.actions.remove(output)
    settings.source_action = None
    settings.contacts.clear()
    settings.locked_bones = ""
    _mark_pending(ob, False)  # nothing is left to lock
    settings.original_points.clear()
    settings.source_slot = ""
    settings.status = "NONE"
    settings.status_message = ""
    _cache.pop(ob.session_uid, None)
