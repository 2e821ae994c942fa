"""The live re-solve: a persistent ``depsgraph_update_post`` handler.

When a bound curve's geometry or transform, the armature's transform or the source
action changes, the motion bone is re-solved in core and its F-curves rewritten in bulk.
Playback then reads ordinary keys: nothing runs per frame. The handler is re-entry
guarded, looks everything up on each call and never raises into Blender. With Lock Feet
on, a one-shot timer measures the foot slide once a drag has stopped for a moment.
"""

from __future__ import annotations

import bpy
from bpy.app.handlers import persistent

from . import binding

_running = False


def _changed_ids(depsgraph) -> tuple[set[str], set[str], set[str]]:
    objects: set[str] = set()
    curves: set[str] = set()
    actions: set[str] = set()
    for update in depsgraph.updates:
        datablock = update.id.original
        if isinstance(datablock, bpy.types.Object):
            if datablock.type in {"ARMATURE", "CURVE"} and (
                update.is_updated_transform or update.is_updated_geometry
            ):
                objects.add(datablock.name)
        elif isinstance(datablock, bpy.types.Curve):
            curves.add(datablock.name)
        elif isinstance(datablock, bpy.types.Action):
            actions.add(datablock.name)
    return objects, curves, actions


def resolve_changed(depsgraph) -> int:
    """Re-solve every binding touched by this update; returns how many were rewritten."""
    objects, curves, actions = _changed_ids(depsgraph)
    if not (objects or curves or actions):
        return 0
    rewritten = 0
    for ob in binding.bound_armatures():
        if ob.library is not None or ob.override_library is not None:
            continue  # linked: read-only, it shows the library file's result
        settings = ob.mocap_path
        curve_object = settings.curve
        touched = (
            ob.name in objects
            or settings.source_action.name in actions
            or curve_object is None
            or curve_object.name in objects
            or (curve_object.data is not None and curve_object.data.name in curves)
        )
        if not touched:
            continue
        if curve_object is None and settings.status == "BROKEN":
            continue  # already says why; nothing changed that could mend it
        source_changed = settings.source_action.name in actions
        if source_changed:
            binding.forget(ob)
        try:
            rewritten += binding.resolve(ob, force=source_changed)
        except Exception as error:  # noqa: BLE001 - never raise into Blender
            print(f"Mocap Path: {ob.name}: {error}")
    return rewritten


SETTLE_SECONDS = 0.3  # the feet are measured this long after the last drag step


def measure_when_settled() -> None:
    """Run the settle timer (again) from now: one measurement after a drag, not per step."""
    if bpy.app.timers.is_registered(_on_settled):
        bpy.app.timers.unregister(_on_settled)
    bpy.app.timers.register(_on_settled, first_interval=SETTLE_SECONDS)


def _on_settled() -> None:
    global _running
    if _running:
        return SETTLE_SECONDS  # inside a re-solve: try again shortly
    _running = True
    try:
        binding.measure_unmeasured()
    except Exception as error:  # noqa: BLE001 - never raise into Blender
        print(f"Mocap Path: measuring the feet: {error}")
    finally:
        _running = False
    return None  # one shot


@persistent
def on_depsgraph_update(scene, depsgraph) -> None:
    global _running
    if _running:
        return
    _running = True
    try:
        resolve_changed(depsgraph)
    finally:
        _running = False
    if binding.has_unmeasured():
        measure_when_settled()


@persistent
def on_load_or_undo(*_args) -> None:
    """Cached bindings describe the old file state: drop them."""
    binding.clear_cache()


_HANDLERS = (
    (bpy.app.handlers.depsgraph_update_post, on_depsgraph_update),
    (bpy.app.handlers.load_post, on_load_or_undo),
    (bpy.app.handlers.undo_post, on_load_or_undo),
    (bpy.app.handlers.redo_post, on_load_or_undo),
)


def register() -> None:
    for handlers, function in _HANDLERS:
        if function not in handlers:
            handlers.append(function)


def unregister() -> None:
    for handlers, function in _HANDLERS:
        while function in handlers:
            handlers.remove(function)
    if bpy.app.timers.is_registered(_on_settled):
        bpy.app.timers.unregister(_on_settled)
    binding.clear_cache()
