"""Operators: one module per user action, each a thin shell around ``binding``."""

from __future__ import annotations

import bpy

from . import bake, fit_path, import_bvh, remove_path, reset_path

_modules = (import_bvh, fit_path, reset_path, bake, remove_path)
classes = tuple(cls for module in _modules for cls in module.classes)
register, unregister = bpy.utils.register_classes_factory(classes)
