"""Follow Curve: bind the active armature to another selected curve the animator made."""

from __future__ import annotations

import bpy

from ..blender import follow
from .common import active_armature, poll_armature


class MOCAP_PATH_OT_follow_curve(bpy.types.Operator):
    """Fit the clip, then make it walk along the other selected curve (its first spline: a
    drawn, Bezier, NURBS or Poly curve), starting at its start facing along it. Drag the
    curve's points and the motion follows; Remove restores the source and keeps the curve"""

    bl_idname = "mocap_path.follow_curve"
    bl_label = "Follow Curve"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if not poll_armature(cls, context, need_binding=False):
            return False
        if not follow.selected_curves(context):
            cls.poll_message_set("Select a curve to follow as well (Shift+click it, then the "
                                 "armature last, so that it is active)")
            return False
        return True

    def execute(self, context):
        ob = active_armature(context)
        curves = follow.selected_curves(context)
        if len(curves) != 1:
            names = ", ".join(repr(curve.name) for curve in curves) or "none"
            self.report({"ERROR"}, f"Follow Curve: select one curve to follow besides the "
                        f"armature (selected: {names})")
            return {"CANCELLED"}
        try:
            notes = follow.follow(ob, curves[0], context.scene)
        except ValueError as error:  # the project's errors (MotionError, ...)
            self.report({"ERROR"}, f"Follow Curve: {error}")
            return {"CANCELLED"}
        for note in notes:
            self.report({"WARNING"}, note)
        settings = ob.mocap_path
        self.report({"INFO"}, f"{ob.name!r} follows {curves[0].name!r}: "
                    f"{settings.original_length:.2f} -> {settings.edited_length:.2f} along "
                    "the path")
        return {"FINISHED"}


classes = (MOCAP_PATH_OT_follow_curve,)
register, unregister = bpy.utils.register_classes_factory(classes)
