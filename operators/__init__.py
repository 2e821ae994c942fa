"""Operators: one module per user action, each a thin shell around ``blender/``."""

from __future__ import annotations

from . import bake, contacts, fit_path, import_bvh, remove_path, reset_path

_modules = (import_bvh, fit_path, reset_path, bake, remove_path, contacts)


def register() -> None:
    for module in _modules:
        module.register()


def unregister() -> None:
    for module in reversed(_modules):
        module.unregister()
