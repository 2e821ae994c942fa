"""Reset, Bake and Remove: what happens to a binding after it is made."""

from __future__ import annotations

import bpy
import numpy as np

from . import binding, io, solver


def reset(ob) -> None:
    """Put the curve back to the fitted original."""
    settings = ob.mocap_path
    if settings.curve is None:
        raise io.MotionError("the path curve was deleted: Fit Path again or Remove Path")
    original = binding.original_curve(settings)
    curve_object = settings.curve
    curve_object.matrix_world = np.eye(4).tolist()
    # New data every time: points, order, Endpoint and handle types all come back.
    old = curve_object.data
    curve_object.data = io.new_curve_data(old.name, original)
    if old.users == 0:
        bpy.data.curves.remove(old)
    solver.resolve(ob)


def bake(ob, keep_binding: bool = True) -> bpy.types.Action:
    """Copy the current result into a standalone action; optionally drop the binding."""
    settings = ob.mocap_path
    solver.resolve(ob)
    baked = settings.output_action.copy()
    baked.name = f"{settings.source_action.name}_baked"
    baked.use_fake_user = True
    if not keep_binding:
        slot_identifier = settings.source_slot
        remove(ob)
        binding.assign(ob, baked, slot_identifier)
    return baked


def remove(ob) -> None:
    """Remove curve, ghost, output action and binding; re-assign the source action."""
    settings = ob.mocap_path
    source = settings.source_action
    slot_identifier = settings.source_slot
    for pointer in ("curve", "ghost"):
        curve_object = getattr(settings, pointer)
        if curve_object is not None and binding.sharers(ob, pointer, curve_object):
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
        binding.assign(ob, source, slot_identifier)
        if not binding.sharers(ob, "source_action", source):  # else another binding keeps it
            source.use_fake_user = settings.source_had_fake_user
    settings.output_action = None
    if output is not None and output.users == 0:  # kept if an NLA strip still uses it
        bpy.data.actions.remove(output)
    settings.source_action = None
    settings.contacts.clear()
    settings.locked_bones = ""
    binding.mark_pending(ob, False)  # nothing is left to lock
    settings.original_points.clear()
    settings.source_slot = ""
    settings.status = "NONE"
    settings.status_message = ""
    solver.forget(ob)
