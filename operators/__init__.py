"""Operators: one module per user action, each a thin shell around ``binding``."""

from __future__ import annotations

import bpy

from . import bake, contacts, fit_path, import_bvh, remove_path, reset_path

_modules = (import_bvh, fit_path, reset_path, bake, remove_path, contacts)
classes = tuple(cls for module in _modules for cls in module.classes)
register, unregister = bpy.utils.register_classes_factory(classes)
