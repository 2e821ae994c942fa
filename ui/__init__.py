"""User interface: the sidebar panels."""

from __future__ import annotations

import bpy

from . import panel

register, unregister = bpy.utils.register_classes_factory(panel.classes)
