"""Mocap Path: bend motion capture onto any path the animator draws.

Motion path editing after Gleicher (I3D 2001): fit a path to the root's travel, store
the motion relative to it, and re-solve the root live while the curve is dragged.
"""

from __future__ import annotations

import bpy

from . import handlers, operators, properties, ui
from .operators import import_bvh

_modules = (properties, operators, ui, handlers)


def register() -> None:
    for module in _modules:
        module.register()
    bpy.types.TOPBAR_MT_file_import.append(import_bvh.menu_import)


def unregister() -> None:
    bpy.types.TOPBAR_MT_file_import.remove(import_bvh.menu_import)
    for module in reversed(_modules):
        module.unregister()
