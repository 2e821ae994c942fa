"""Add and remove foot contacts of the binding (the panel's contact list)."""

from __future__ import annotations

import bpy

from ..blender import solver
from .common import active_armature, poll_armature, poll_rows


def _active_index(settings) -> int:
    """The active row, clamped: a refit that finds fewer contacts leaves the index stale."""
    return max(0, min(settings.contact_index, len(settings.contacts) - 1))


class MOCAP_PATH_OT_contact_add(bpy.types.Operator):
    """Add a foot contact at the current frame (copies the active one's foot)"""

    bl_idname = "mocap_path.contact_add"
    bl_label = "Add Contact"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return poll_armature(cls, context, need_binding=True)

    def execute(self, context):
        settings = active_armature(context).mocap_path
        active = settings.contacts[_active_index(settings)] if settings.contacts else None
        row = settings.contacts.add()
        # item assignment skips the update callbacks: one re-solve below, not three
        row["foot"] = active.foot if active else ""
        row["frame_start"] = context.scene.frame_current
        row["frame_end"] = context.scene.frame_current + 10
        settings.contact_index = len(settings.contacts) - 1
        solver.request_resolve(active_armature(context))
        return {"FINISHED"}


class MOCAP_PATH_OT_contact_remove(bpy.types.Operator):
    """Remove the active foot contact"""

    bl_idname = "mocap_path.contact_remove"
    bl_label = "Remove Contact"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return poll_rows(cls, context, "contacts", "There is no contact to remove")

    def execute(self, context):
        settings = active_armature(context).mocap_path
        settings.contacts.remove(_active_index(settings))
        settings.contact_index = _active_index(settings)
        solver.request_resolve(active_armature(context))
        return {"FINISHED"}


classes = (MOCAP_PATH_OT_contact_add, MOCAP_PATH_OT_contact_remove)


MARKER_PREFIX = "MP "


class MOCAP_PATH_OT_contacts_to_markers(bpy.types.Operator):
    """Show the foot contacts on the timeline: a marker where each plant starts and ends
    (markers from an earlier run are replaced; other markers are left alone)"""

    bl_idname = "mocap_path.contacts_to_markers"
    bl_label = "Contacts to Timeline Markers"
    bl_options = {"REGISTER", "UNDO"}

    clear: bpy.props.BoolProperty(
        name="Clear Only", default=False,
        description="Only remove the contact markers this operator made",
    )

    @classmethod
    def poll(cls, context):
        return poll_armature(cls, context, need_binding=True)

    def execute(self, context):
        markers = context.scene.timeline_markers
        for marker in [m for m in markers if m.name.startswith(MARKER_PREFIX)]:
            markers.remove(marker)
        if self.clear:
            return {"FINISHED"}
        settings = active_armature(context).mocap_path
        for row in settings.contacts:
            markers.new(f"{MARKER_PREFIX}{row.foot} down", frame=row.frame_start)
            markers.new(f"{MARKER_PREFIX}{row.foot} up", frame=row.frame_end)
        self.report({"INFO"}, f"{2 * len(settings.contacts)} contact markers on the timeline")
        return {"FINISHED"}


classes = classes + (MOCAP_PATH_OT_contacts_to_markers,)
register, unregister = bpy.utils.register_classes_factory(classes)
