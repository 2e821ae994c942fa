"""Import BVH: Blender's BVH importer with mocap defaults, then Fit Path."""

from __future__ import annotations

import os

import bpy
from bpy.props import BoolProperty, CollectionProperty, FloatProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from ..blender import bind, bvh_import
from ..core.bvh import BvhError


class MOCAP_PATH_OT_import_bvh(bpy.types.Operator, ImportHelper):
    """Import a BVH motion capture clip and fit a path to it"""

    bl_idname = "mocap_path.import_bvh"
    bl_label = "Import BVH"
    bl_options = {"REGISTER", "UNDO", "PRESET"}

    filename_ext = ".bvh"
    filter_glob: StringProperty(default="*.bvh", options={"HIDDEN"})
    files: CollectionProperty(type=bpy.types.OperatorFileListElement,
                              options={"HIDDEN", "SKIP_SAVE"})
    directory: StringProperty(subtype="DIR_PATH", options={"HIDDEN", "SKIP_SAVE"})
    scale: FloatProperty(
        name="Scale", default=0.0, min=0.0, soft_max=10.0, precision=6,
        description="Metres per BVH unit (0: guess from the skeleton's height: cm, inches, "
        "CMU units or metres)",
    )
    fit: BoolProperty(name="Fit Path", default=True,
                      description="Fit a path to the imported clip right away")

    @classmethod
    def poll(cls, context):
        if context.mode != "OBJECT":
            cls.poll_message_set("Switch to Object Mode to import")
            return False
        return True

    def _paths(self):
        if self.files and self.directory:
            return [os.path.join(self.directory, f.name) for f in self.files if f.name]
        return [self.filepath]

    def execute(self, context):
        imported = 0
        for path in self._paths():
            try:
                ob, clip, scale = bvh_import.import_clip(path, self.scale, context.scene)
            except (BvhError, OSError) as error:
                self.report({"ERROR"}, str(error))
                continue
            for other in context.view_layer.objects.selected:
                other.select_set(False)
            context.view_layer.objects.active = ob
            ob.select_set(True)
            imported += 1
            if self.fit:
                try:
                    for note in bind.fit(ob, context.scene):
                        self.report({"WARNING"}, note)
                except ValueError as error:
                    self.report({"WARNING"}, f"Imported {ob.name!r}, but Fit Path: {error}")
        return {"FINISHED"} if imported else {"CANCELLED"}


class MOCAP_PATH_FH_bvh(bpy.types.FileHandler):
    """Drop a .bvh file on the 3D viewport to import it with a path"""

    bl_idname = "MOCAP_PATH_FH_bvh"
    bl_label = "Mocap Path BVH"
    bl_import_operator = "mocap_path.import_bvh"
    bl_file_extensions = ".bvh"

    @classmethod
    def poll_drop(cls, context):
        return context.area is not None and context.area.type == "VIEW_3D"


def menu_import(self, context):
    self.layout.operator(MOCAP_PATH_OT_import_bvh.bl_idname, text="Motion Capture with Path (.bvh)")


classes = (MOCAP_PATH_OT_import_bvh, MOCAP_PATH_FH_bvh)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register() -> None:
    _register_classes()
    bpy.types.TOPBAR_MT_file_import.append(menu_import)


def unregister() -> None:
    bpy.types.TOPBAR_MT_file_import.remove(menu_import)
    _unregister_classes()
