"""Reset, Bake and Remove: what happens to a binding after it is made."""

from __future__ import annotations

import bpy
import numpy as np

from . import binding, io, solver, timing


def reset(ob) -> None:
    """Put the curve back to the fitted original."""
    settings = ob.mocap_path
    problem = binding.missing_part(settings)
    if problem is not None:
        raise io.MotionError(problem)
    curve_object = settings.curve
    if binding.is_user_curve(curve_object):
        raise io.MotionError(
            f"the path is your curve {curve_object.name!r} (Follow Curve): Reset leaves it "
            "as it is; Fit Path puts the fitted path back")
    original = binding.original_curve(settings)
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


def remove(ob) -> list[str]:
    """Remove curve, ghost, output action and binding; re-assign the source action.

    A curve the animator made and the binding follows (Follow Curve) is never deleted:
    the binding lets go of it.

    Bones renamed since the fit are followed first, so that the source plays on the rig as
    it is. An object converted from the path curve (a mesh now) is the user's: unlinked
    and left. With the source action deleted, the output, the only motion left of the
    take, stays as the armature's action. Returns notes for the user.
    """
    settings = ob.mocap_path
    if settings.feet_pending and binding.missing_part(settings) is None:
        # a drag's whole write first: the output may outlive the binding (an NLA strip)
        solver.request_resolve(ob, complete=True)
    notes = []
    source = settings.source_action
    slot_identifier = settings.source_slot
    if source is not None:
        try:
            solver.follow_renames(ob)
        except io.MotionError as error:
            notes.append(f"{source.name!r} is back, but not all its channels play: {error}")
    binding.release_user_curve(ob)  # the animator's curve (Follow Curve) is theirs: kept
    for pointer in ("curve", "ghost"):
        curve_object = getattr(settings, pointer)
        if curve_object is None:
            continue
        if binding.sharers(ob, pointer, curve_object) or binding.own_curve(curve_object) is None:
            # a duplicate's binding (the original keeps its curves), or no curve any more
            # (converted: the user's object now): unlinked, left as it is
            setattr(settings, pointer, None)
            continue
        data = curve_object.data
        setattr(settings, pointer, None)
        bpy.data.objects.remove(curve_object)
        if isinstance(data, bpy.types.Curve) and data.users == 0:
            bpy.data.curves.remove(data)
    output = settings.output_action
    if ob.animation_data is None:
        ob.animation_data_create()
    settings.output_action = None
    if source is not None:
        binding.assign(ob, source, slot_identifier)
        if not binding.sharers(ob, "source_action", source):  # else another binding keeps it
            source.use_fake_user = settings.source_had_fake_user
        if output is not None and output.users == 0:  # kept if an NLA strip still uses it
            bpy.data.actions.remove(output)
    elif output is not None:
        notes.append(_keep_output(ob, output, slot_identifier))
    settings.source_action = None
    settings.contacts.clear()
    timing.remove_markers(ob)
    settings.marks.clear()
    settings.marks_length = 0.0
    settings.timed_keys = False
    settings.locked_bones = ""
    binding.mark_pending(ob, False)  # nothing is left to lock
    settings.original_points.clear()
    settings.parameter_frames.clear()
    settings.source_slot = ""
    settings.status = "NONE"
    settings.status_message = ""
    solver.forget(ob)
    return notes


def _keep_output(ob, output, slot_identifier: str) -> str:
    """The source action is gone: the bent output is all that is left of the take. It
    plays on the armature (unless the armature plays another action: then a fake user
    keeps it in the file). Returns the note for the user."""
    playing = ob.animation_data.action
    if playing is None or playing == output:
        binding.assign(ob, output, slot_identifier)
        return (f"the source action was deleted: {ob.name!r} keeps the bent motion "
                f"{output.name!r} as its action")
    output.use_fake_user = True
    return (f"the source action was deleted: the bent motion {output.name!r} is kept in the "
            f"file (fake user); {ob.name!r} plays {playing.name!r}")
