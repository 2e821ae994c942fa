"""The re-solve: the motion bone solved in core onto the current curve and written in bulk.

The only state kept in Python is a cache of numpy arrays (the core binding) keyed by the
armature's ``session_uid`` and a fingerprint of what it was built from, rebuilt from the
stored binding whenever it is missing or stale.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from dataclasses import dataclass

import bpy
import numpy as np

from ..core.memo import array_digest, remembered
from ..core.skeleton import affine_inverse
from ..core.solve import PathBinding, bind, solve
from . import binding, io, renames, timing
from . import feet as feet_io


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
    stamp: str = ""  # _stamp of the settings it was last found current for
    contact_feet: frozenset[str] = frozenset()  # the contact rows' foot names
    timing: object = None  # timing.TimingSource when the binding is timed
    timed: object = None  # timing.TimedEntry: the last timed solve
    keep_linear: bool = False  # a timed root: its linear parts kept (``_linear_parts``)

    def __post_init__(self) -> None:
        source = self.source_world[self.fitted]
        self.end_inverses = affine_inverse(source[[0, -1]])
        self.unrotated, self.rigid, self.basis_quaternions, self.basis_constant = (
            _linear_parts(source[:, :3, :3], self.basis_from_armature, self.keep_linear))
        self.writer = io.KeyWriter()


_LINEAR_PARTS: OrderedDict[bytes, tuple] = OrderedDict()
LINEAR_PARTS_KEPT = 4


def _linear_parts(linear: np.ndarray, basis_from_armature: np.ndarray,
                  keep: bool = False) -> tuple:
    """``CachedBinding``'s arrays made of the fitted frames' linear parts ``linear``
    (M, 3, 3) and ``basis_from_armature`` (N, 4, 4) alone: ``unrotated``, ``rigid``,
    ``basis_quaternions``, ``basis_constant``. ``keep``: kept for the last
    ``LINEAR_PARTS_KEPT`` inputs (by their bytes): a Length: Curve drag makes a timed
    root on every step whose travel stretches but whose rotations stay until the frame
    count changes."""
    # one matrix broadcast to every frame (a timed root's static parent): checked once
    shared = basis_from_armature.strides[0] == 0
    if not keep:
        return _made_linear_parts(linear, basis_from_armature, shared)

    def made() -> tuple:
        parts = _made_linear_parts(linear, basis_from_armature, shared)
        for array in (parts[0], parts[2]):
            array.flags.writeable = False
        return parts

    key = array_digest(linear, np.array([*basis_from_armature.shape, shared]),
                       basis_from_armature[:1] if shared else basis_from_armature)
    return remembered(_LINEAR_PARTS, key, LINEAR_PARTS_KEPT, made)


def _made_linear_parts(linear: np.ndarray, basis_from_armature: np.ndarray,
                       shared: bool) -> tuple:
    bound = io.rotations.quat_to_matrix(io.rotations.quat_from_linear(linear))
    unrotated = np.swapaxes(bound, 1, 2) @ linear
    parent = basis_from_armature[:1 if shared else None, :3, :3]
    rigid = bool(
        np.allclose(unrotated, np.eye(3), atol=1e-5)
        and np.allclose(parent @ np.swapaxes(parent, 1, 2), np.eye(3), atol=1e-5)
    )
    basis_quaternions = io.rotations.quat_from_matrix(parent)
    if shared:
        basis_quaternions = np.broadcast_to(basis_quaternions,
                                            (len(basis_from_armature), 4))
    basis_constant = shared or bool(np.all(basis_from_armature == basis_from_armature[:1]))
    return unrotated, rigid, basis_quaternions, basis_constant


_cache: dict[int, CachedBinding] = {}


# Drags show the current frame only, on the pose bones (with Lock Feet, locked), the keys
# written whole once they stop: None means in the UI only (headless runs have no timers
# to finish them, so every re-solve there writes the whole clip).
LIVE_DRAGS: bool | None = None


def live_drags() -> bool:
    return not bpy.app.background if LIVE_DRAGS is None else LIVE_DRAGS


def clear_cache() -> None:
    """Forget every cached binding (file load, undo): they are rebuilt on demand."""
    _cache.clear()
    _LINEAR_PARTS.clear()


def forget(ob) -> None:
    """Drop the cached binding of one armature (its source changed)."""
    _cache.pop(ob.session_uid, None)


def _stamp(ob) -> str:
    """A hash of what the cached binding is built from, but for the contact rows' feet:
    their frames are read in bulk, their foot names only row by row (O(rows): a take's
    length), which ``_fingerprint`` adds."""
    settings = ob.mocap_path
    action = settings.source_action
    bag = io.channelbag(action, action.slots.get(settings.source_slot))
    key_count = sum(len(fc.keyframe_points) for fc in bag.fcurves) if bag else 0
    rows = settings.contacts
    starts, ends = np.empty(len(rows), np.int32), np.empty(len(rows), np.int32)
    rows.foreach_get("frame_start", starts)
    rows.foreach_get("frame_end", ends)
    parts = (
        action.name, settings.fitted_bone, settings.progress, settings.orientation,
        settings.fitted_frame_start, settings.fitted_frame_end, key_count,
        tuple(settings.fit_matrix), settings.fitted_curve_type, settings.fitted_order,
        tuple(tuple(p.co) + (p.weight,) for p in settings.original_points),
        _parameter_frames_bytes(settings),
        settings.lock_feet, settings.foot_bones, binding.binding_fps(settings),
        starts.tobytes(), ends.tobytes(),
    )
    return hashlib.sha1(repr(parts).encode()).hexdigest()


def _parameter_frames_bytes(settings) -> bytes:
    """The binding's parameter frames read in bulk (a drag step stamps them: up to 4 a
    knot span), as bytes (empty for uniform knots)."""
    frames = binding.parameter_frames(settings)
    return b"" if frames is None else frames.tobytes()


def _contact_feet(settings) -> tuple[str, ...]:
    return tuple(row.foot for row in settings.contacts)


def _fingerprint(ob, stamp: str) -> str:
    """``stamp`` with the contact rows' feet: the whole of what the cache is built from."""
    return hashlib.sha1(repr((stamp, _contact_feet(ob.mocap_path))).encode()).hexdigest()


def _build_cache(ob, fingerprint: str) -> CachedBinding:
    settings = ob.mocap_path
    action, _slot, bag = binding.source(ob)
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
        binding.root_track(world, fitted), binding.original_curve(settings), settings.progress,
        settings.orientation, fps=binding.binding_fps(settings),
        parameter_frames=binding.parameter_frames(settings),
    )
    entry = CachedBinding(
        fingerprint, bone, world.frames, fitted, world.matrices, np.linalg.inv(parent_rest),
        io.first_euler(bag, bone), path_binding, contact_feet=frozenset(_contact_feet(settings)),
    )
    if settings.lock_feet:
        entry.feet = feet_io.build(ob, bag, entry, settings, binding.original_curve(settings),
                                   binding.binding_fps(settings))
    return entry


def cached_binding(ob, stamp: str | None = None) -> CachedBinding:
    """The cached binding of ``ob``, rebuilt when what it is built from changed.

    ``stamp``: a drag step's ``_stamp(ob)``. While it matches the cache's, the contact
    rows' feet are taken as the cache's (every change to a row's foot goes through its
    update callback, a forced re-solve, which reads them): a drag step then reads no
    row, at any take length. The completion after the drag reads them all again.
    """
    entry = _cache.get(ob.session_uid)
    if stamp is not None and entry is not None and entry.stamp == stamp:
        return entry
    stamp = stamp or _stamp(ob)
    fingerprint = _fingerprint(ob, stamp)
    if entry is None or entry.fingerprint != fingerprint:
        entry = _build_cache(ob, fingerprint)
        _cache[ob.session_uid] = entry
    entry.stamp = stamp
    return entry


def _fitted_world(entry: CachedBinding, solved, frames: slice) -> np.ndarray:
    """World matrices (M, 4, 4) of the fitted frames ``frames`` (a slice), solved."""
    return _world_of(entry, solved.rotations[frames], solved.positions[frames], frames)


def _world_of(entry: CachedBinding, rotations: np.ndarray, positions: np.ndarray,
              frames: slice | np.ndarray) -> np.ndarray:
    """World matrices (M, 4, 4) of the fitted frames ``frames`` (a slice or indices) from their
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
    """A drag's re-solve as the viewport shows it: the frame on screen solved (with Lock
    Feet on, locked: the motion bone solved on the window's span of frames alone) and put
    on the pose bones, not a key written (Blender would copy the whole output action for
    evaluation: the cost would grow with the take). Returns the edited path's length.

    None, writing nothing, when that cannot be shown exactly (a whole write then): the
    take does not play straight from the output action (NLA, tweak mode), the frame lies
    outside the keys or (with Lock Feet on) outside the fitted range, the output's
    channels are not the ones the whole write made (another key count, leg channels not
    the binding's, muted or modified), or the frame lies between two keys whose segment
    eases (its handles are not known until the whole write).
    """
    keys = _shown_keys(entry)
    if keys is None or not _plays_directly(ob):
        return None
    frame = bpy.context.scene.frame_current_final
    key_count = len(entry.frames)
    channels = io.bone_channels(ob, output_bag, entry.bone, key_count)
    if channels is None:
        return None
    if entry.feet is None:
        basis, path_length = _motion_at(ob, entry, curve, keys)
        legs = {}
    else:
        locked = _lock_live(ob, entry, curve, keys)
        if locked is None:
            return None
        basis, legs, path_length = locked
    locations, quaternions = io.pose_of_basis(basis)
    shown = [(entry.bone, channels,
              io.motion_values(ob, entry.bone, channels, keys, locations, quaternions))]
    if legs:
        values = io.rotation_values(ob, legs, entry.feet.leg_keys, keys)
        for name, leg_values in values.items():
            leg_channels = io.bone_channels(ob, output_bag, name, key_count, location=False)
            if leg_channels is None:
                return None
            shown.append((name, leg_channels, leg_values))
    return path_length if io.show_pose(ob, shown, keys, frame) else None


def _motion_at(ob, entry: CachedBinding, curve, keys: np.ndarray) -> tuple[np.ndarray, float]:
    """The motion bone's basis matrices (K, 4, 4) on the keys ``keys`` (K,) alone, and the
    edited path's length: the fitted frames among them solved on their own, the others
    the nearest end moved rigidly (as ``_outside_world``)."""
    start, stop = entry.fitted.start, entry.fitted.stop
    fitted = np.clip(keys, start, stop - 1) - start
    solved = solve(entry.path_binding, curve, fitted)
    world = _world_of(entry, solved.rotations, solved.positions, fitted)
    for row, key in enumerate(keys.tolist()):
        if not start <= key < stop:
            world[row] = (world[row] @ entry.end_inverses[0 if key < start else 1]
                          @ entry.source_world[key])
    basis = entry.basis_from_armature[keys] @ (np.array(ob.matrix_world.inverted()) @ world)
    return basis, solved.path_length


def _lock_live(ob, entry: CachedBinding, curve, keys: np.ndarray):
    """Lock Feet's share of a live re-solve: the motion bone's bases (K, 4, 4) on ``keys``
    with the lock's root moves, the leg bones' ``{name: (key indices, bases)}`` and the
    edited path's length; None outside the fitted range or when the output's leg channels
    are not the binding's."""
    start, stop = entry.fitted.start, entry.fitted.stop
    feet = entry.feet
    if (keys[0] < start or keys[-1] >= stop
            or _locked_bones(ob.mocap_path) != set(feet.leg_names.values())):
        return None
    window = feet_io.window(feet, int(keys[0]) - start, int(keys[-1]) - start)
    span = slice(window.start, window.start + window.plan.frame_count)
    solved = solve(entry.path_binding, curve, np.arange(span.start, span.stop))
    world = _world_of(entry, solved.rotations, solved.positions, span)
    first_key = start + span.start
    motion_span = entry.basis_from_armature[first_key:first_key + len(world)] @ (
        np.array(ob.matrix_world.inverted()) @ world)
    legs, moved = feet_io.lock_live(feet, entry, window, motion_span,
                                    solved.frame_rotations, np.array(ob.matrix_world))
    basis = motion_span[keys - first_key]
    if moved is not None:
        basis[np.searchsorted(keys, moved[0])] = moved[1]
    return basis, legs, solved.path_length


def _plays_directly(ob) -> bool:
    """Whether the scene's frame shows the output action's keys as they are: it is the
    armature's active action, out of tweak mode, and replaces whatever NLA strips lie
    under it (a strip or a blend would show other frames or values)."""
    data = ob.animation_data
    if data is None or data.action != ob.mocap_path.output_action or data.use_tweak_mode:
        return False
    return (not data.use_nla or not len(data.nla_tracks)
            or (data.action_blend_type == "REPLACE" and data.action_influence == 1.0))


def _shown_keys(entry: CachedBinding) -> np.ndarray | None:
    """The key indices (into ``entry.frames``) the scene's current frame shows, subframe
    included: its key, or the two keys around it; None outside the keys."""
    frames = entry.frames
    frame = bpy.context.scene.frame_current_final
    if not frames[0] - 1e-4 <= frame <= frames[-1] + 1e-4:
        return None
    after = int(np.searchsorted(frames, frame - 1e-4))
    before = after if abs(frames[after] - frame) <= 1e-4 else after - 1
    return np.unique([before, after])


def curve_fingerprint(ob) -> tuple[str, object]:
    """The current curve (world) and a hash of what the solve depends on live."""
    settings = ob.mocap_path
    curve = io.read_curve(settings.curve)
    data = io.curve_points_array(curve)
    matrix = np.array(ob.matrix_world).ravel()
    kind = repr((type(curve).__name__, getattr(curve, "order", 4),
                 getattr(curve, "endpoint", True), curve.cyclic,
                 getattr(curve, "bezier", False))).encode()
    return hashlib.sha1(kind + data.tobytes() + matrix.tobytes()).hexdigest(), curve


def _set_status(settings, status: str, message: str = "") -> None:
    if settings.status != status:
        settings.status = status
    if settings.status_message != message:
        settings.status_message = message


def resolve(ob, force: bool = True, complete: bool = False) -> bool:
    """Re-solve the motion bone onto the current curve and rewrite the output action.

    Not ``force``d (a drag step): nothing when the curve is as the last re-solve left it;
    in the UI (``live_drags``) only the frame on screen, on the pose bones, the whole clip
    left pending (``binding.mark_pending``). ``complete``: a drag's pending whole write,
    whatever the last re-solve was (the keys the writer remembers stand: live steps write
    none). Returns True when the motion was re-solved. Errors mark the binding broken and
    re-raise.
    """
    settings = ob.mocap_path
    if not settings.is_bound:
        return False
    try:
        problem = binding.missing_part(settings)
        if problem is not None:
            raise io.MotionError(problem)
        drag = not (force or complete)
        stamp = _stamp(ob) if drag else None
        if _names_missing(ob, stamp) and follow_renames(ob):
            # the output's channels were renamed too: its keys are new to us
            force, drag, stamp = True, False, None
        _check_owner(ob)
        entry = cached_binding(ob, stamp)
        if entry.feet is not None:
            feet_io.check_scale(ob)  # the object may have been scaled since the cache
        fingerprint, curve = curve_fingerprint(ob)
        live = drag and live_drags()
        output = settings.output_action
        if timing.active(ob):
            output_bag = io.channelbag(output, output.slots.get(settings.source_slot),
                                       ensure=True)
            if force:
                entry.writer.forget()
            done = timing.resolve(ob, entry, curve, fingerprint, drag, live, output_bag)
            if done is None:
                return False
            fingerprint, path_length, shown = done
            binding.mark_pending(ob, shown)
            entry.last_solved = fingerprint
        else:
            if settings.timed_keys:  # timed before: the source's keys back first
                output_bag = io.channelbag(output, output.slots.get(settings.source_slot),
                                           ensure=True)
                timing.restore_source(ob, output_bag, entry.writer)
                force, drag, live = True, False, False
            path_length = _resolve_clip(ob, entry, curve, fingerprint, drag, live, force)
            if path_length is None:
                return False
    except Exception as error:
        _set_status(settings, "BROKEN", str(error))
        raise
    if abs(settings.edited_length - path_length) > 1e-9:
        settings.edited_length = path_length
    _set_status(settings, "LIVE")
    return True


def _resolve_clip(ob, entry: CachedBinding, curve, fingerprint: str, drag: bool, live: bool,
                  force: bool) -> float | None:
    """``resolve``'s re-solve of an untimed binding (the source's keys, the motion bone
    bent): the edited path's length, None on a drag step that changed nothing."""
    settings = ob.mocap_path
    if drag and fingerprint == entry.last_solved:
        return None
    output = settings.output_action
    output_bag = io.channelbag(output, output.slots.get(settings.source_slot), ensure=True)
    if force:
        entry.writer.forget()  # the output's keys may have changed since the last write
    path_length = _resolve_live(ob, entry, output_bag, curve) if live else None
    shown = path_length is not None
    if not shown:
        motion = _solve_motion(ob, entry, curve, channels_only=entry.feet is None)
        path_length = motion.solved.path_length
        _resolve_whole(ob, entry, output_bag, motion, curve, measure=not live)
    # pending: the keys wait (shown), or the feet's figures do (a live whole lock)
    binding.mark_pending(ob, live and (shown or entry.feet is not None))
    entry.last_solved = fingerprint
    return path_length


def _names_missing(ob, stamp: str | None) -> bool:
    """``renames.names_missing``; on a drag step (``stamp``) whose settings the cache
    still matches, with the cache's contact feet instead of reading every row."""
    entry = _cache.get(ob.session_uid)
    if stamp is not None and entry is not None and entry.stamp == stamp:
        return renames.names_missing(ob, entry.contact_feet)
    return renames.names_missing(ob)


def follow_renames(ob) -> bool:
    """Follow bones renamed since the binding last saw them (``renames.follow``); the
    bindings that changed lose their cache. Returns whether any did; raises
    ``MotionError`` when a bone's new name cannot be told."""
    try:
        changed = renames.follow(ob)
    except io.MotionError as error:
        _set_status(ob.mocap_path, "BROKEN", str(error))
        raise
    for armature in changed:
        forget(armature)
    return bool(changed)


def _check_owner(ob) -> None:
    """A duplicated armature shares its original's curve: only the owner may drive it."""
    curve_object = ob.mocap_path.curve
    if not binding.sharers(ob, "curve", curve_object):
        if curve_object.get(binding.OWNER_KEY) != ob.name:
            curve_object[binding.OWNER_KEY] = ob.name  # follows renames
        return
    if binding.is_user_curve(curve_object) and not binding.sharers(
            ob, "output_action", ob.mocap_path.output_action):
        return  # two characters may follow one curve of the animator's
    if curve_object.get(binding.OWNER_KEY) != ob.name:
        raise io.MotionError(
            f"{ob.name!r} shares the path of {curve_object.get(binding.OWNER_KEY)!r} "
            "(a duplicate?): Fit Path to give it its own path"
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


def request_resolve(ob, complete: bool = False) -> None:
    """Re-solve after a settings change (or, ``complete``, finish a drag: ``resolve``);
    errors only mark the binding broken."""
    if ob is None or not ob.mocap_path.is_bound:
        return
    try:
        if complete:
            resolve(ob, force=False, complete=True)
        else:
            resolve(ob)
    except Exception as error:  # noqa: BLE001 - shown in the panel, never raised into UI
        print(f"Mocap Path: {ob.name}: {error}")
