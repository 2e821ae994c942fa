"""Shared poll and error handling for the operators."""

from __future__ import annotations

from ..blender import binding


def active_armature(context):
    ob = context.active_object
    return ob if ob is not None and ob.type == "ARMATURE" else None


def poll_armature(cls, context, need_binding: bool) -> bool:
    """True when the active object can take the operator; otherwise say why."""
    ob = active_armature(context)
    problem = binding.check_armature(ob)
    if problem is None and context.mode == "EDIT_ARMATURE":
        problem = "leave Edit Mode first: the bones' rest pose is being edited"
    if problem is None and need_binding and not ob.mocap_path.is_bound:
        problem = f"{ob.name!r} has no path: press Fit Path first"
    if problem is not None:
        cls.poll_message_set(problem[0].upper() + problem[1:])
        return False
    return True


def poll_rows(cls, context, rows: str, empty_message: str) -> bool:
    """``poll_armature`` with a binding whose collection ``rows`` (``contacts``,
    ``marks``) has a row to act on; otherwise ``empty_message``."""
    if not poll_armature(cls, context, need_binding=True):
        return False
    if not getattr(active_armature(context).mocap_path, rows):
        cls.poll_message_set(empty_message)
        return False
    return True
