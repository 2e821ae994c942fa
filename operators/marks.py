"""Add and remove the binding's marks (the panel's mark list): where the character is on
which frame (issue 15)."""

from __future__ import annotations

import bpy

from ..blender import timing
from .common import active_armature, poll_armature, poll_rows


class MOCAP_PATH_OT_mark_add(bpy.types.Operator):
    """Add a mark on the current frame at the character's current distance along the
    curve"""

    bl_idname = "mocap_path.mark_add"
    bl_label = "Add Mark"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if not poll_armature(cls, context, need_binding=True):
            return False
        if active_armature(context).mocap_path.status != "LIVE":
            cls.poll_message_set("The path is broken: see its message")
            return False
        return True

    def execute(self, context):
        ob = active_armature(context)
        try:
            timing.add_mark(ob)
        except ValueError as error:  # the mark stays, to be edited: the panel says why
            self.report({"WARNING"}, f"Add Mark: {error}")
        return {"FINISHED"}


class MOCAP_PATH_OT_mark_remove(bpy.types.Operator):
    """Remove the active mark (and its timeline marker)"""

    bl_idname = "mocap_path.mark_remove"
    bl_label = "Remove Mark"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return poll_rows(cls, context, "marks", "There is no mark to remove")

    def execute(self, context):
        ob = active_armature(context)
        settings = ob.mocap_path
        try:
            timing.remove_mark(ob, max(0, min(settings.mark_index, len(settings.marks) - 1)))
        except ValueError as error:
            self.report({"WARNING"}, f"Remove Mark: {error}")
        return {"FINISHED"}


classes = (MOCAP_PATH_OT_mark_add, MOCAP_PATH_OT_mark_remove)
register, unregister = bpy.utils.register_classes_factory(classes)
