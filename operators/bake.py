"""Bake: write the current result into a standalone action for export and hand-off."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty

from ..blender import lifecycle
from .common import active_armature, poll_armature


class MOCAP_PATH_OT_bake(bpy.types.Operator):
    """Copy the re-solved motion into a standalone action"""

    bl_idname = "mocap_path.bake"
    bl_label = "Bake Path"
    bl_options = {"REGISTER", "UNDO"}

    keep_binding: BoolProperty(
        name="Keep Path",
        default=True,
        description="Keep the live path; off: remove it and assign the baked action",
    )

    @classmethod
    def poll(cls, context):
        return poll_armature(cls, context, need_binding=True)

    def execute(self, context):
        try:
            baked = lifecycle.bake(active_armature(context), self.keep_binding)
        except ValueError as error:
            self.report({"ERROR"}, f"Bake: {error}")
            return {"CANCELLED"}
        self.report({"INFO"}, f"Baked into action {baked.name!r}")
        return {"FINISHED"}


classes = (MOCAP_PATH_OT_bake,)
register, unregister = bpy.utils.register_classes_factory(classes)
