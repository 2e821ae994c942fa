"""Reset Path: put the curve back to the fitted original."""

from __future__ import annotations

import bpy

from ..blender import lifecycle
from .common import active_armature, poll_armature


class MOCAP_PATH_OT_reset_path(bpy.types.Operator):
    """Put the path curve back to the fitted original"""

    bl_idname = "mocap_path.reset_path"
    bl_label = "Reset Path"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return poll_armature(cls, context, need_binding=True)

    def execute(self, context):
        try:
            lifecycle.reset(active_armature(context))
        except ValueError as error:
            self.report({"ERROR"}, f"Reset Path: {error}")
            return {"CANCELLED"}
        return {"FINISHED"}


classes = (MOCAP_PATH_OT_reset_path,)
register, unregister = bpy.utils.register_classes_factory(classes)
