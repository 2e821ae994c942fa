"""Follow Curve: bind the armature to a curve the animator made (its first spline).

The clip is fitted as Fit Path fits it (``bind.fit``: the ghost shows the fitted path),
then the animator's curve takes the fitted curve's place as the path the motion is
solved onto (``core.follow``): the character starts at the curve's start, facing along
it, and walks along it; dragging its points re-solves live like the fitted curve. The
curve stays the animator's: tagged (``binding.USER_CURVE_KEY``), it is never replaced,
reset or deleted; Remove and Fit Path let go of it.
"""

from __future__ import annotations

import bpy

from ..core.follow import check_drawn
from . import bind, binding, io, lifecycle, solver


def selected_curves(context) -> list:
    """The selected curve objects other than the active object, by name."""
    active = context.active_object
    return sorted((ob for ob in context.selected_objects
                   if ob.type == "CURVE" and ob != active), key=lambda ob: ob.name)


def check_curve(ob, curve_object) -> None:
    """Raise ``MotionError`` unless ``ob`` can follow ``curve_object``; nothing changes."""
    if curve_object is None:
        raise io.MotionError("select a curve to follow as well as the armature (the "
                             "armature active)")
    if curve_object.type != "CURVE":
        raise io.MotionError(f"{curve_object.name!r} is a {curve_object.type.lower()}, not a "
                             "curve: select a Bezier, NURBS or Poly curve")
    if curve_object.library is not None or curve_object.override_library is not None:
        raise io.MotionError(f"{curve_object.name!r} is linked from a library: make it "
                             "local first")
    settings = ob.mocap_path
    owner = curve_object.get(binding.OWNER_KEY)
    if not binding.is_user_curve(curve_object) and (
            owner is not None or curve_object in (settings.curve, settings.ghost)):
        whose = f"of {owner!r}" if owner is not None else f"of {ob.name!r}"
        raise io.MotionError(f"{curve_object.name!r} is the fitted path {whose}: drag it, or "
                             "follow a curve of your own")
    try:
        check_drawn(io.read_curve(curve_object))
    except io.MotionError:
        raise
    except ValueError as error:
        raise io.MotionError(f"curve {curve_object.name!r}: {error}") from error


def follow(ob, curve_object, scene=None) -> list[str]:
    """Fit the clip of ``ob`` and bind it to ``curve_object``. Returns notes for the user;
    raises ``MotionError``/``ValueError`` with a clear message, nothing half-made (a
    first binding is removed again; the animator's curve is never touched)."""
    problem = binding.check_armature(ob)
    if problem:
        raise io.MotionError(problem)
    check_curve(ob, curve_object)
    settings = ob.mocap_path
    first_fit = settings.source_action is None
    notes = bind.fit(ob, scene)
    try:
        fitted = settings.curve
        curve_object[binding.USER_CURVE_KEY] = True
        curve_object[binding.OWNER_KEY] = ob.name
        settings.curve = curve_object
        if fitted is not None and fitted != curve_object:
            _delete_curve_object(fitted)
        solver.resolve(ob)
    except Exception:
        if first_fit:
            lifecycle.remove(ob)
        raise
    return notes


def _delete_curve_object(curve_object) -> None:
    """The fitted curve Fit Path made, which the animator's curve replaces."""
    data = curve_object.data
    bpy.data.objects.remove(curve_object)
    if data is not None and data.users == 0:
        bpy.data.curves.remove(data)
