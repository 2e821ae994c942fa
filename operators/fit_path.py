"""Fit Path: fit a draggable path curve to the active armature's root motion."""

from __future__ import annotations

import bpy

from ..blender import bind
from .common import active_armature, poll_armature


class MOCAP_PATH_OT_fit_path(bpy.types.Operator):
    """Fit a path to the root motion and bind the motion to it (refits a bound armature)"""

    bl_idname = "mocap_path.fit_path"
    bl_label = "Fit Path"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return poll_armature(cls, context, need_binding=False)

    def execute(self, context):
        ob = active_armature(context)
        try:
            notes = bind.fit(ob, context.scene)
        except ValueError as error:  # the project's errors (MotionError, BvhError, ...)
            self.report({"ERROR"}, f"Fit Path: {error}")
            return {"CANCELLED"}
        for note in notes:
            self.report({"WARNING"}, note)
        settings = ob.mocap_path
        if not settings.fit_good:
            self.report({"WARNING"}, settings.fit_verdict)
        self.report(
            {"INFO"},
            f"Path fitted to {settings.fitted_bone!r}: RMS {settings.fit_rms:.3f}, "
            f"max {settings.fit_max:.3f}",
        )
        return {"FINISHED"}


classes = (MOCAP_PATH_OT_fit_path,)
register, unregister = bpy.utils.register_classes_factory(classes)
