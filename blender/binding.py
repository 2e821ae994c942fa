"""The binding as the armature stores it (``Object.mocap_path``): the lookups that fitting,
the re-solve and the lifecycle share.

Nothing here keeps Python state: every function reads the stored binding afresh.
"""

from __future__ import annotations

import bpy
import numpy as np

from ..core.track import RootTrack
from . import io


def bound_armatures():
    """Armature objects in the file that carry a binding (its source action may be gone:
    the binding stands, Broken, until Remove Path)."""
    return [ob for ob in bpy.data.objects if ob.type == "ARMATURE" and ob.mocap_path.is_bound]


def missing_part(settings) -> str | None:
    """What the binding lost that it cannot be solved without (the message the panel
    shows, with how to recover), or None when its source, curve and output are there."""
    if settings.source_action is None:
        output = settings.output_action
        kept = f" ({output.name!r})" if output is not None else ""
        return ("the source action was deleted: Undo (Ctrl+Z) brings it back; Remove Path "
                f"keeps the bent motion{kept} as the armature's action")
    curve_object = settings.curve
    if curve_object is None or not curve_object.users_collection:
        return ("the path curve was deleted: Fit Path makes a new one, Remove Path restores "
                "the source")
    if curve_object.type != "CURVE":
        return (f"the path curve {curve_object.name!r} is a {curve_object.type.lower()} now "
                "(converted?): Undo (Ctrl+Z) brings the curve back; Fit Path makes a new "
                f"curve, Remove Path restores the source, and both leave {curve_object.name!r} "
                "to you")
    if settings.output_action is None:
        return "the output action was deleted: Fit Path again"
    return None


def own_curve(curve_object):
    """``curve_object`` when it is still a curve (the binding's to replace or delete); an
    object converted to another type is the user's now: None, and our tag comes off it."""
    if curve_object is None or curve_object.type == "CURVE":
        return curve_object
    if OWNER_KEY in curve_object:
        del curve_object[OWNER_KEY]
    return None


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


def source(ob):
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


def root_track(world: io.WorldTrack, fitted: slice) -> RootTrack:
    return RootTrack(
        world.frames[fitted], world.positions[fitted], world.quaternions[fitted]
    )


def scene_fps(scene=None) -> float:
    scene = scene or bpy.context.scene
    return scene.render.fps / scene.render.fps_base


def binding_fps(settings) -> float:
    """The frame rate the binding was fitted at (the scene's, for files fitted before it
    was stored): changing the scene's rate later does not change the solve."""
    return settings.fitted_fps or scene_fps()


def assign(ob, action, slot_identifier: str) -> None:
    ob.animation_data.action = action
    if slot_identifier and action.slots.get(slot_identifier):
        ob.animation_data.action_slot = action.slots[slot_identifier]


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


def parameter_frames(settings) -> np.ndarray | None:
    """The fit's parameter frames as stored (adaptive knots, ``core.adaptive_knots``);
    None for uniform knots (the path read at the frames' normalized time)."""
    rows = settings.parameter_frames
    if not len(rows):
        return None
    frames = np.empty(len(rows), dtype=np.float32)
    rows.foreach_get("frame", frames)
    return frames.astype(float)


OWNER_KEY = "mocap_path_owner"
# on a curve the animator made and an armature follows (Follow Curve): it is the user's
# data, never replaced, reset or deleted by the binding
USER_CURVE_KEY = "mocap_path_followed"


def is_user_curve(curve_object) -> bool:
    """Whether ``curve_object`` is the animator's own curve that a binding follows."""
    return curve_object is not None and bool(curve_object.get(USER_CURVE_KEY))


def release_user_curve(ob) -> None:
    """Let go of the animator's curve ``ob`` follows (Fit Path and Remove): the binding
    points to it no more, and its tags come off unless another binding follows it too.
    A ghost another binding shares (a duplicated armature) is left to that one."""
    settings = ob.mocap_path
    curve_object = settings.curve
    if not is_user_curve(curve_object):
        return
    settings.curve = None
    if settings.ghost is not None and sharers(ob, "ghost", settings.ghost):
        settings.ghost = None
    if not sharers(ob, "curve", curve_object):
        for key in (USER_CURVE_KEY, OWNER_KEY):
            if key in curve_object:
                del curve_object[key]


def sharers(ob, pointer: str, datablock) -> list:
    """The other bound armatures whose binding's ``pointer`` (curve, ghost, source_action,
    output_action) is ``datablock``: duplicates, or two bindings of one take."""
    return [other for other in bound_armatures() if other != ob
            and getattr(other.mocap_path, pointer) == datablock]


def mark_pending(ob, pending: bool) -> None:
    """Record whether a drag left the whole clip's keys to write (it showed the frame on
    screen only): the stored flag that undo and save keep, and that the handlers' settle
    timer, frame watch and save finish. (Stored as ``feet_pending``, its name from when
    only Lock Feet had a live mode: files keep it.)"""
    if ob.mocap_path.feet_pending != pending:
        ob.mocap_path.feet_pending = pending
