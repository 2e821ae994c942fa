"""Remove Path: delete the path and restore the source action exactly."""

from __future__ import annotations

import bpy

from ..blender import lifecycle
from .common import active_armature, poll_armature


class MOCAP_PATH_OT_remove_path(bpy.types.Operator):
    """Remove the path curve, its ghost and the output action; restore the source motion"""

    bl_idname = "mocap_path.remove_path"
    bl_label = "Remove Path"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return poll_armature(cls, context, need_binding=True)

    def execute(self, context):
        for note in lifecycle.remove(active_armature(context)):
            self.report({"WARNING"}, f"Remove Path: {note}")
        return {"FINISHED"}


classes = (MOCAP_PATH_OT_remove_path,)
register, unregister = bpy.utils.register_classes_factory(classes)
