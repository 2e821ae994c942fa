"""Reset Path: put the curve back to the fitted original."""

from __future__ import annotations

import bpy

from ..blender import binding, lifecycle
from .common import active_armature, poll_armature


class MOCAP_PATH_OT_reset_path(bpy.types.Operator):
    """Put the path curve back to the fitted original"""

    bl_idname = "mocap_path.reset_path"
    bl_label = "Reset Path"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if not poll_armature(cls, context, need_binding=True):
            return False
        curve_object = active_armature(context).mocap_path.curve
        if binding.is_user_curve(curve_object):
            cls.poll_message_set(f"The path is your curve {curve_object.name!r} (Follow "
                                 "Curve): Reset would overwrite it; Fit Path goes back to "
                                 "the fitted path")
            return False
        return True

    def execute(self, context):
        try:
            lifecycle.reset(active_armature(context))
        except ValueError as error:
            self.report({"ERROR"}, f"Reset Path: {error}")
            return {"CANCELLED"}
        return {"FINISHED"}


classes = (MOCAP_PATH_OT_reset_path,)
register, unregister = bpy.utils.register_classes_factory(classes)
