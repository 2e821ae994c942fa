"""Mocap Path: bend motion capture onto any path the animator draws.

Motion path editing after Gleicher (I3D 2001): fit a path to the root's travel, store
the motion relative to it, and re-solve the root live while the curve is dragged.
"""

from __future__ import annotations

from . import operators, ui
from .blender import handlers, properties

_modules = (properties, *operators.modules, ui, handlers)


def register() -> None:
    for module in _modules:
        module.register()


def unregister() -> None:
    for module in reversed(_modules):
        module.unregister()
