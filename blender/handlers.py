"""The live re-solve: a persistent ``depsgraph_update_post`` handler.

When a bound curve's geometry or transform, the armature's transform or the source
action changes, the motion bone is re-solved in core. Headless (batch, scripts) its
F-curves are rewritten in bulk at once. In the UI a drag shows one frame, so a drag step
solves that frame alone (with Lock Feet on, locked) and puts it on the pose bones, no
key written: Blender copies a whole action for evaluation after any key change, which
would make a drag cost the take's length. The whole clip's keys (and the feet's figures)
are written once, whichever comes first: a one-shot timer once the drag has stopped for
a moment, a frame change (on the main thread), or a save. Playback then reads ordinary
keys: nothing runs per frame. The handler is re-entry guarded, looks everything up on
each call and never raises into Blender.
"""

from __future__ import annotations

import functools
import threading

import bpy
from bpy.app.handlers import persistent

from . import binding, solver, timing


def _guarded(busy_result):
    """Run the function unless one guarded call is already under way (a re-solve writes
    keys, and those updates call the handlers again); then return ``busy_result``."""
    def decorate(function):
        @functools.wraps(function)
        def guarded(*args, **kwargs):
            if _guarded.running:
                return busy_result
            _guarded.running = True
            try:
                return function(*args, **kwargs)
            finally:
                _guarded.running = False
        return guarded
    return decorate


_guarded.running = False


def has_pending() -> bool:
    """Whether a drag left some binding's whole clip to write (its stored flag)."""
    return any(ob.mocap_path.feet_pending for ob in binding.bound_armatures())


def complete_pending() -> None:
    """Write the whole clip (with Lock Feet on, locked and measured) of every armature a
    drag left pending.

    A write that fails marks its binding broken (the panel says why) and is not pending
    any more: the next re-solve writes the whole clip.
    """
    for ob in binding.bound_armatures():
        if not ob.mocap_path.feet_pending:
            continue
        solver.request_resolve(ob, complete=True)
        binding.mark_pending(ob, False)


def _changed_ids(depsgraph) -> tuple[set[str], set[str], set[str], set[str]]:
    """Names of the objects (moved or reshaped, of any type: a path curve converted to a
    mesh is one), curves, actions and armatures this update touched."""
    objects: set[str] = set()
    curves: set[str] = set()
    actions: set[str] = set()
    armatures: set[str] = set()
    for update in depsgraph.updates:
        datablock = update.id.original
        if isinstance(datablock, bpy.types.Object):
            if update.is_updated_transform or update.is_updated_geometry:
                objects.add(datablock.name)
        elif isinstance(datablock, bpy.types.Curve):
            curves.add(datablock.name)
        elif isinstance(datablock, bpy.types.Action):
            actions.add(datablock.name)
        elif isinstance(datablock, bpy.types.Armature):
            armatures.add(datablock.name)  # bones renamed, added or removed
    return objects, curves, actions, armatures


def _touched(ob, changed) -> bool:
    objects, curves, actions, armatures = changed
    settings = ob.mocap_path
    curve_object = settings.curve
    return (ob.name in objects or ob.data.name in armatures
            or settings.source_action.name in actions
            or curve_object.name in objects
            or (curve_object.data is not None and curve_object.data.name in curves))


@_guarded(busy_result=None)
def resolve_changed(depsgraph) -> int:
    """Re-solve every binding touched by this update; returns how many were rewritten.

    A binding that lost its source, curve or output is marked Broken (once: it then
    waits for a change that could mend it); one whose armature changed first follows
    renamed bones (``solver.follow_renames``).
    """
    changed = _changed_ids(depsgraph)
    scene_changed = any(isinstance(update.id.original, bpy.types.Scene)
                        for update in depsgraph.updates)
    if not any(changed) and not scene_changed:
        return 0
    armatures = changed[3]
    rewritten = 0
    for ob in binding.bound_armatures():
        if ob.library is not None or ob.override_library is not None:
            continue  # linked: read-only, it shows the library file's result
        settings = ob.mocap_path
        problem = binding.missing_part(settings)
        if problem is not None:
            if settings.status == "BROKEN" and settings.status_message == problem:
                continue  # already says why; nothing changed that could mend it
        elif not _touched(ob, changed):
            if not (scene_changed and timing.walks_to_another_end(ob)):
                continue
            solver.request_resolve(ob)  # a closed curve walked round to the new end frame
            rewritten += 1
            continue
        try:
            renamed = (problem is None and ob.data.name in armatures
                       and solver.follow_renames(ob))
            source_changed = renamed or (problem is None
                                         and settings.source_action.name in changed[2])
            if source_changed:
                solver.forget(ob)
            rewritten += solver.resolve(ob, force=source_changed)
        except Exception as error:  # noqa: BLE001 - never raise into Blender
            print(f"Mocap Path: {ob.name}: {error}")
    return rewritten


SETTLE_SECONDS = 0.3  # the whole clip is written this long after the last drag step


def complete_when_settled() -> None:
    """Run the settle timer (again) from now: one whole write after a drag, not per step."""
    if bpy.app.timers.is_registered(_on_settled):
        bpy.app.timers.unregister(_on_settled)
    bpy.app.timers.register(_on_settled, first_interval=SETTLE_SECONDS)


def _on_settled() -> None:
    if not _complete_pending():
        return SETTLE_SECONDS  # inside a re-solve: try again shortly
    _watch_frames(has_pending())
    _redraw_sidebars()  # the Feet panel's figures changed behind its back
    return None  # one shot


@_guarded(busy_result=False)
def _complete_pending() -> bool:
    """``complete_pending`` under the re-entry guard, never raising into Blender; False
    (nothing done) inside a re-solve."""
    try:
        complete_pending()
    except Exception as error:  # noqa: BLE001 - never raise into Blender
        print(f"Mocap Path: writing the whole clip: {error}")
    return True


def _redraw_sidebars() -> None:
    for window in bpy.context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


@persistent
def on_depsgraph_update(scene, depsgraph) -> None:
    rewritten = resolve_changed(depsgraph)
    if rewritten is None:
        return  # inside a re-solve
    if has_pending():
        # the settle counts from the last drag step, not from any unrelated update
        if rewritten or not bpy.app.timers.is_registered(_on_settled):
            complete_when_settled()
        _watch_frames(True)


def _watch_frames(watch: bool) -> None:
    """A frame change handler only while a drag's whole write is pending: playback otherwise
    runs no add-on code. Removed by timers only, never from inside a handler: a
    frame-change handler that updates the view layer runs the depsgraph handler inside
    that list, and a removal there makes Blender skip the handler after ours."""
    frame_handlers = bpy.app.handlers.frame_change_pre
    if watch and on_frame_change_or_save not in frame_handlers:
        frame_handlers.append(on_frame_change_or_save)
    elif not watch:
        while on_frame_change_or_save in frame_handlers:
            frame_handlers.remove(on_frame_change_or_save)


def _unwatch_frames() -> None:
    _watch_frames(has_pending())
    return None  # one shot


@persistent
def on_frame_change_or_save(*_args) -> None:
    """Another frame is about to show, or the file to be written: finish a drag's whole
    write now rather than show or store the keys from before it."""
    if not has_pending():
        return
    if threading.current_thread() is not threading.main_thread():
        return  # a render job's thread: keys are written on the main thread only
    if not _complete_pending():
        return
    if not bpy.app.timers.is_registered(_unwatch_frames):
        bpy.app.timers.register(_unwatch_frames, first_interval=0.0)


def _stop_timers() -> None:
    for timer in (_on_settled, _unwatch_frames):
        if bpy.app.timers.is_registered(timer):
            bpy.app.timers.unregister(timer)


@persistent
def on_load_pre(*_args) -> None:
    """Another file replaces this one: its drags' whole writes are moot. The timers go first
    (Blender 4.5 headless hangs at exit after a load that drops a pending timer)."""
    _stop_timers()


@persistent
def on_load_or_undo(*_args) -> None:
    """Cached bindings describe the old file state: drop them. A state a drag left
    pending (kept by undo, or saved without ``save_pre``) is written whole shortly."""
    solver.clear_cache()
    if has_pending():
        complete_when_settled()
    _watch_frames(has_pending())  # (load and undo never run inside that list)


@persistent
def on_load_failed(*_args) -> None:
    """The file stays: the writes ``on_load_pre`` stopped waiting for are pending still."""
    if has_pending():
        complete_when_settled()


_HANDLERS = (
    (bpy.app.handlers.depsgraph_update_post, on_depsgraph_update),
    (bpy.app.handlers.save_pre, on_frame_change_or_save),
    (bpy.app.handlers.load_pre, on_load_pre),
    (bpy.app.handlers.load_post_fail, on_load_failed),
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
    _watch_frames(False)
    _stop_timers()
    solver.clear_cache()
