"""View3D > Sidebar > Mocap Path. ``draw()`` only reads."""

from __future__ import annotations

import textwrap

import bpy

from ..blender import binding
from ..operators.common import active_armature


def _split_layout(panel):
    """The panel's layout with labels beside their fields, Blender's property style."""
    layout = panel.layout
    layout.use_property_split = True
    layout.use_property_decorate = False
    return layout


class SidebarPanel:
    """Where every Mocap Path panel lives: View3D > Sidebar > Mocap Path."""

    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Mocap Path"


class BoundSubPanel(SidebarPanel):
    """A sub-panel of the main one, shown once the active armature has a path."""

    bl_parent_id = "MOCAP_PATH_PT_main"

    @classmethod
    def poll(cls, context):
        ob = active_armature(context)
        return ob is not None and ob.mocap_path.is_bound


class MOCAP_PATH_PT_main(SidebarPanel, bpy.types.Panel):
    bl_label = "Mocap Path"

    def draw(self, context):
        layout = _split_layout(self)
        layout.operator("mocap_path.import_bvh", icon="IMPORT")
        ob = active_armature(context)
        if ob is None:
            layout.label(text="Select a mocap armature", icon="INFO")
            return
        settings = ob.mocap_path
        column = layout.column()
        column.prop(settings, "method")
        if settings.method == "POLYNOMIAL":
            column.prop(settings, "degree")
        column.prop(settings, "control_points")
        column.prop(settings, "curve_type")
        text = "Refit Path" if settings.is_bound else "Fit Path"
        row = layout.row(align=True)
        row.operator("mocap_path.fit_path", text=text, icon="CURVE_PATH")
        row.operator("mocap_path.follow_curve", text="Follow Curve", icon="CURVE_BEZCURVE")
        column = layout.column()
        column.prop(settings, "progress")
        column.prop(settings, "orientation")
        if not settings.is_bound:
            return
        box = layout.box()
        if settings.status == "BROKEN":
            box.label(text="Broken", icon="ERROR")
            box.label(text=settings.status_message)
        else:
            box.label(text=f"Live on {settings.fitted_bone}", icon="CHECKMARK")
        if binding.is_user_curve(settings.curve):
            box.label(text=f"Follows your curve {settings.curve.name}", icon="CURVE_BEZCURVE")
        unit = context.scene.unit_settings
        fmt = bpy.utils.units.to_string
        system = unit.system if unit.system != "NONE" else "METRIC"
        def length(value):
            return fmt(system, "LENGTH", value * unit.scale_length, precision=3)
        leg = settings.fit_leg_length or 1.0

        def share(value):
            return f"{100 * value / leg:.1f}%"
        box.label(text=f"Fit RMS {length(settings.fit_rms)} ({share(settings.fit_rms)} of a "
                  f"leg), max {length(settings.fit_max)} ({share(settings.fit_max)})")
        box.label(text=f"Ends {length(settings.fit_start_gap)} / {length(settings.fit_end_gap)} "
                  f"({share(settings.fit_start_gap)} / {share(settings.fit_end_gap)}) from the "
                  "actor's")
        if not settings.fit_good:
            for number, line in enumerate(textwrap.wrap(settings.fit_verdict, 60)):
                box.label(text=line, icon="ERROR" if number == 0 else "BLANK1")
        box.label(text=f"Path {length(settings.original_length)} -> "
                  f"{length(settings.edited_length)}")
        pending = pending_text(settings)
        if pending and not settings.lock_feet:  # the Feet panel says it with Lock Feet on
            box.label(text=pending, icon="TIME")
        row = layout.row(align=True)
        row.operator("mocap_path.reset_path", text="Reset", icon="LOOP_BACK")
        row.operator("mocap_path.bake", text="Bake", icon="ACTION")
        row.operator("mocap_path.remove_path", text="Remove", icon="X")


class MOCAP_PATH_UL_contacts(bpy.types.UIList):
    """Foot contacts: which foot is planted on which frames."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_property,
                  index=0, flt_flag=0):
        row = layout.row(align=True)
        row.prop(item, "foot", text="", emboss=False)
        row.prop(item, "frame_start", text="")
        row.prop(item, "frame_end", text="")


def length_text(scene, value: float) -> str:
    """A length in the scene's units, as Blender shows it (Unit Scale for Metric and
    Imperial only)."""
    units = scene.unit_settings
    scale = units.scale_length if units.system != "NONE" else 1.0
    return bpy.utils.units.to_string(units.system, "LENGTH", value * scale, precision=2)


def slide_rows(scene, settings) -> tuple[tuple[str, str, str], ...]:
    """The Feet panel's table: foot slide during contacts, per frame, source vs locked."""
    return (
        ("Foot slide", "Source", "Locked"),
        ("Mean", f"{settings.slide_before:.3f}%", f"{settings.slide_after:.3f}%"),
        ("", length_text(scene, settings.slide_length_before),
         length_text(scene, settings.slide_length_after)),
        ("Largest", f"{settings.slide_max_before:.3f}%", f"{settings.slide_max_after:.3f}%"),
        ("Skating", f"{settings.skating_before:.1f}%", f"{settings.skating_after:.1f}%"),
    )


def pending_text(settings) -> str | None:
    """What the panel says while a drag's whole write is still to come."""
    if not settings.feet_pending:
        return None
    if settings.lock_feet:
        return "Dragged: the frame on screen is locked, the whole clip when you stop"
    return "Dragged: the frame on screen is shown, the whole clip's keys when you stop"


def _slide_table(box, scene, settings) -> None:
    grid = box.grid_flow(row_major=True, columns=3, even_columns=True, align=True)
    for row in slide_rows(scene, settings):
        for text in row:
            grid.label(text=text)
    box.label(text="% of leg length a frame; skating: frames over 2.5 cm", icon="INFO")
    pending = pending_text(settings)
    if pending:
        box.label(text=pending, icon="TIME")


def _row_list(layout, settings, collection: str, row: str, shown: int):
    """The binding's ``collection`` as a list of ``shown`` rows (``MOCAP_PATH_UL_<collection>``,
    active ``<row>_index``), its Add and Remove buttons beside it; returns their column."""
    line = layout.row()
    line.template_list(f"MOCAP_PATH_UL_{collection}", "", settings, collection, settings,
                       f"{row}_index", rows=shown)
    column = line.column(align=True)
    column.operator(f"mocap_path.{row}_add", icon="ADD", text="")
    column.operator(f"mocap_path.{row}_remove", icon="REMOVE", text="")
    return column


class MOCAP_PATH_PT_feet(BoundSubPanel, bpy.types.Panel):
    bl_label = "Feet"

    def draw(self, context):
        layout = _split_layout(self)
        settings = context.active_object.mocap_path
        layout.prop(settings, "lock_feet")
        layout.prop(settings, "foot_bones")
        if settings.lock_feet:
            _slide_table(layout.box(), context.scene, settings)
        column = _row_list(layout, settings, "contacts", "contact", 4)
        column.separator()
        column.operator("mocap_path.contacts_to_markers", icon="MARKER_HLT", text="")


class MOCAP_PATH_UL_marks(bpy.types.UIList):
    """Marks: how far along the curve the character is on which frame."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_property,
                  index=0, flt_flag=0):
        row = layout.row(align=True)
        row.prop(item, "distance", text="")
        row.prop(item, "frame", text="")


def timing_problem(settings) -> list[str]:
    """The panel's warning lines when the binding is Broken (a mark it cannot meet says
    the speed it would need), else none."""
    if settings.status != "BROKEN":
        return []
    return textwrap.wrap(settings.status_message, 60)


class MOCAP_PATH_PT_timing(BoundSubPanel, bpy.types.Panel):
    bl_label = "Length and Timing"

    def draw(self, context):
        layout = _split_layout(self)
        settings = context.active_object.mocap_path
        layout.prop(settings, "length")
        layout.prop(settings, "speed")
        layout.prop(settings, "set_scene_end")
        for number, line in enumerate(timing_problem(settings)):
            layout.label(text=line, icon="ERROR" if number == 0 else "BLANK1")
        _row_list(layout, settings, "marks", "mark", 3)


class MOCAP_PATH_PT_advanced(SidebarPanel, bpy.types.Panel):
    bl_label = "Advanced"
    bl_parent_id = "MOCAP_PATH_PT_main"
    bl_options = {"DEFAULT_CLOSED"}

    @classmethod
    def poll(cls, context):
        return active_armature(context) is not None

    def draw(self, context):
        layout = _split_layout(self)
        settings = context.active_object.mocap_path
        layout.prop(settings, "order")
        layout.prop(settings, "follow_height")
        layout.prop_search(settings, "bone", context.active_object.data, "bones")
        column = layout.column(align=True)
        column.prop(settings, "frame_start", text="Frames Start")
        column.prop(settings, "frame_end", text="End")
        if settings.is_bound:
            # shown, not edited here: assign another take to the armature and press
            # Fit Path to bind that one
            column = layout.column()
            column.enabled = False
            column.prop(settings, "source_action")
            column.prop(settings, "output_action")


classes = (MOCAP_PATH_PT_main, MOCAP_PATH_UL_contacts, MOCAP_PATH_PT_feet,
           MOCAP_PATH_UL_marks, MOCAP_PATH_PT_timing, MOCAP_PATH_PT_advanced)
