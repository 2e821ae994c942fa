"""The binding stored on the armature: ``Object.mocap_path``.

Everything needed to rebuild the live path after save and reload lives here (pointers,
settings, the fitted control points and the fit-time object matrix); the add-on keeps
no Blender references in Python.
"""

from __future__ import annotations

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    FloatVectorProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from ..core.progress import PROGRESS_CHOICES, PROJECTED
from . import bind, solver, timing

PROGRESS_ITEMS = tuple((mode, label, description)
                       for mode, (label, description) in PROGRESS_CHOICES.items())
ORIENTATION_ITEMS = (
    ("HEADING", "Heading", "Turn the character about the up axis only: slopes do not pitch it"),
    ("TANGENT", "Tangent", "Follow the full 3D tangent, pitch included (the original method)"),
)
METHOD_ITEMS = (
    ("AUTO", "Auto", "The fewest B-spline control points that follow the root (within 3% of a "
     "leg, 10% at most), through where the actor starts and stops (recommended)"),
    ("POLYNOMIAL", "Polynomial", "Least-squares polynomial in time (Gleicher 2001): a smooth, "
     "abstract path"),
    ("BSPLINE", "B-Spline", "Least-squares B-spline of the root: follows turns and wandering "
     "paths closely"),
)
CURVE_ITEMS = (
    ("NURBS", "NURBS", "A NURBS curve with Endpoint on: drag its control points"),
    ("BEZIER", "Bezier", "A cubic Bezier curve: drag its points and handles"),
)
STATUS_ITEMS = (
    ("NONE", "None", "No path"),
    ("LIVE", "Live", "The motion follows the curve"),
    ("BROKEN", "Broken", "The binding cannot be solved; see the message"),
)


def _resolve_now(self, context):
    """Settings that need no refit re-solve at once (new progress, orientation, feet)."""
    solver.request_resolve(self.id_data)


def _feet_changed(self, context):
    """Other foot bones: their contacts are detected afresh, then the binding re-solves."""
    bind.redetect_contacts(self.id_data)


class MOCAP_PATH_PG_point(bpy.types.PropertyGroup):
    """One control point of the fitted (original) path, world coordinates."""

    co: FloatVectorProperty(name="Point", size=3, subtype="TRANSLATION", unit="LENGTH")
    handle_left: FloatVectorProperty(name="Left Handle", size=3, subtype="TRANSLATION",
                                     unit="LENGTH")
    handle_right: FloatVectorProperty(name="Right Handle", size=3, subtype="TRANSLATION",
                                      unit="LENGTH")
    weight: FloatProperty(name="Weight", default=1.0, min=1e-6)


class MOCAP_PATH_PG_parameter_frame(bpy.types.PropertyGroup):
    """One of an adaptive fit's parameter frames (``core.adaptive_knots``)."""

    frame: FloatProperty(name="Frame",
                         description="Frame at which the path's parameter reaches its next "
                                     "evenly spaced value (adaptive knots)")


def _marks_changed(self, context):
    """A mark's frame or distance edited: its timeline marker follows, then a re-solve."""
    timing.sync_markers(self.id_data)
    solver.request_resolve(self.id_data)


class MOCAP_PATH_PG_mark(bpy.types.PropertyGroup):
    """A mark: the character is this far along the curve on this frame (issue 15)."""

    distance: FloatProperty(name="Distance", unit="LENGTH", min=0.0, update=_marks_changed,
                            description="Distance along the curve from its start, scene "
                            "units (a drag stretches it with the curve)")
    frame: IntProperty(name="Frame", update=_marks_changed,
                       description="The scene frame the character is there on")


class MOCAP_PATH_PG_contact(bpy.types.PropertyGroup):
    """One foot contact of the source motion: the foot stays planted on these frames."""

    foot: StringProperty(name="Foot", description="Ankle bone of the planted foot",
                         update=_resolve_now)
    frame_start: IntProperty(name="Start", description="First planted frame",
                             update=_resolve_now)
    frame_end: IntProperty(name="End", description="Last planted frame", update=_resolve_now)


_MEAN_SLIDE = "Mean foot slide per frame during contacts, % of leg length"
_MEAN_LENGTH = "Mean foot slide per frame during contacts, scene units"
_LARGEST_SLIDE = "Largest foot slide in one frame during contacts, % of leg length"
_SKATING = ("Share of contact frames whose foot moves more than 2.5 cm (scaled by leg "
            "length)")


def _foot_figure(name: str, what: str, before: bool, unit: str = "") -> dict:
    """Keywords of one read-out foot-slide figure, source ("Before") or locked ("After")."""
    when = "in the source clip" if before else "with the feet locked"
    figure = {"name": f"{name} {'Before' if before else 'After'}",
              "description": f"{what}, {when}"}
    if unit:
        figure["unit"] = unit
    else:
        figure["subtype"] = "PERCENTAGE"
    return figure


class MOCAP_PATH_PG_binding(bpy.types.PropertyGroup):
    """Path settings and the live binding of one armature."""

    # binding
    curve: PointerProperty(name="Path Curve", type=bpy.types.Object,
                           description="The editable path: drag its control points")
    ghost: PointerProperty(name="Original Path", type=bpy.types.Object,
                           description="A locked copy of the fitted path, for reference")
    source_action: PointerProperty(name="Source Action", type=bpy.types.Action,
                                   description="The mocap action; never modified")
    source_slot: StringProperty(name="Source Slot",
                                description="Identifier of the source action's slot")
    source_had_fake_user: BoolProperty(name="Source Had Fake User")
    output_action: PointerProperty(name="Output Action", type=bpy.types.Action,
                                   description="The re-solved copy of the source action")
    bone: StringProperty(name="Motion Bone",
                         description="Bone carrying the root motion (empty: found from the data)")
    original_points: CollectionProperty(type=MOCAP_PATH_PG_point)
    parameter_frames: CollectionProperty(
        type=MOCAP_PATH_PG_parameter_frame, name="Parameter Frames",
        description="Adaptive knots: the frames at which the fitted path's parameter "
                    "reaches evenly spaced values (empty: uniform, the frame's time)")
    fit_matrix: FloatVectorProperty(name="Fit Matrix", size=16,
                                    description="The armature's world matrix at fit time")
    fitted_frame_start: FloatProperty(name="First Fitted Frame",
                                      description="First key frame of the fitted range")
    fitted_frame_end: FloatProperty(name="Last Fitted Frame",
                                    description="Last key frame of the fitted range")
    fitted_bone: StringProperty(name="Bound Motion Bone",
                                description="The motion bone the binding was fitted to")
    fitted_curve_type: StringProperty(name="Bound Curve Type", default="NURBS",
                                      description="Curve type the path was fitted as")
    fitted_fps: FloatProperty(name="Bound Frame Rate", default=0.0,
                              description="Scene frames per second at fit time (the standing "
                              "hold counts seconds at this rate)")
    fitted_control_points: IntProperty(name="Bound Control Points", default=0,
                                       description="Control points of the B-spline fit "
                                       "(a Bezier path shows fewer, converted exactly)")
    fitted_order: IntProperty(name="Bound Order", default=4,
                              description="B-spline order the path was fitted with")
    locked_bones: StringProperty(name="Locked Bones",
                                 description="Leg bones whose keys Lock Feet wrote, comma "
                                 "separated (restored when they are no longer locked)")
    feet_pending: BoolProperty(name="Feet Pending",
                               description="A drag showed the current frame only (on the "
                               "pose bones); the whole clip's keys are written once the drag "
                               "stops",
                               options={"HIDDEN"})

    # fit settings
    method: EnumProperty(name="Fit", items=METHOD_ITEMS, default="AUTO",
                         description="How the path is fitted to the root's translation")
    degree: IntProperty(name="Degree", default=3, min=1, max=12,
                        description="Polynomial degree in time: low is smooth and abstract")
    control_points: IntProperty(name="Control Points", default=0, min=0, max=64,
                                description="Control points of the curve (0: Auto picks the fewest "
                                "that follow the root; polynomial, about one per metre of "
                                "travel or per second; B-spline, 16)")
    order: IntProperty(name="Order", default=4, min=2, max=6,
                       description="B-spline order (degree + 1); Bezier paths use 4")
    curve_type: EnumProperty(name="Curve", items=CURVE_ITEMS, default="NURBS",
                             description="Kind of curve the path is drawn as")
    follow_height: BoolProperty(name="Follow Height", default=False,
                                description="Fit the vertical axis too (stairs, slopes); off: "
                                "the path lies on the ground")
    frame_start: IntProperty(name="Start", default=0, min=0,
                             description="First frame to fit (0: the clip's first, skipping "
                             "a leading T-pose)")
    frame_end: IntProperty(name="End", default=0, min=0,
                           description="Last frame to fit (0: the clip's last)")

    # solve settings (live)
    progress: EnumProperty(name="Progress", items=PROGRESS_ITEMS, default=PROJECTED,
                           update=_resolve_now,
                           description="How each frame maps to a distance along the path")
    orientation: EnumProperty(name="Orientation", items=ORIENTATION_ITEMS, default="HEADING",
                              update=_resolve_now,
                              description="How the path turns the character")
    lock_feet: BoolProperty(name="Lock Feet", default=False, update=_resolve_now,
                            description="Keep planted feet where the actor planted them "
                            "(two-bone IK on the legs during the contacts)")
    foot_bones: StringProperty(name="Foot Bones", default="", update=_feet_changed,
                               description="Ankle bones of the feet, comma separated (empty: "
                               "the lowest leg chains below the motion bone)")
    contacts: CollectionProperty(type=MOCAP_PATH_PG_contact)
    length: EnumProperty(name="Length", items=timing.LENGTH_ITEMS, default=timing.CLIP,
                         update=_resolve_now,
                         description="How far the character walks: the clip's own distance, "
                         "or the curve to its end (loops added or dropped)")
    speed: FloatProperty(name="Speed", default=1.0, min=0.0, soft_max=2.0,
                         update=_resolve_now,
                         description="Playback speed, x the clip's (key it to ease the "
                         "character into a stop; between marks it shapes the rate, the "
                         "marks set its mean)")
    marks: CollectionProperty(type=MOCAP_PATH_PG_mark)
    mark_index: IntProperty(name="Active Mark", description="The mark selected in the list")
    marks_length: FloatProperty(name="Marks Length", unit="LENGTH", options={"HIDDEN"},
                                description="The curve's length the marks' distances were "
                                "measured on (a drag stretches them to the new length)")
    set_scene_end: BoolProperty(name="Set Scene End", default=False, update=_resolve_now,
                                description="Set the scene's end frame to the output's last "
                                "frame whenever the whole clip is written")
    timed_keys: BoolProperty(name="Timed Keys", default=False, options={"HIDDEN"},
                             description="The output holds a timed solve's keys on every "
                             "bone (restored from the source when the timing goes)")
    contact_index: IntProperty(name="Active Contact",
                               description="The contact selected in the list")

    # results (written by the solver, shown in the panel)
    fit_rms: FloatProperty(name="Fit RMS", unit="LENGTH",
                           description="Root-mean-square distance of the root from the path")
    fit_max: FloatProperty(name="Fit Max", unit="LENGTH",
                           description="Largest distance of the root from the path")
    fit_start_gap: FloatProperty(name="Fit Start Gap", unit="LENGTH",
                                 description="Distance of the path's start from the root's")
    fit_end_gap: FloatProperty(name="Fit End Gap", unit="LENGTH",
                               description="Distance of the path's end from the root's")
    fit_leg_length: FloatProperty(name="Fit Leg Length", unit="LENGTH",
                                  description="The leg the fit is judged by (thigh + shin)")
    fit_good: BoolProperty(name="Fit Good", default=True,
                           description="The path follows the root closely and ends on it")
    fit_verdict: StringProperty(name="Fit Verdict",
                                description="Whether the path is a fair abstraction of the "
                                "motion, and what to try if not")
    original_length: FloatProperty(name="Original Length", unit="LENGTH",
                                   description="Arc length of the fitted path")
    edited_length: FloatProperty(name="Edited Length", unit="LENGTH",
                                 description="Arc length of the path as edited")
    # foot slide during contacts, measured on the source ("before") and the locked result
    slide_before: FloatProperty(**_foot_figure("Foot Slide", _MEAN_SLIDE, before=True))
    slide_after: FloatProperty(**_foot_figure("Foot Slide", _MEAN_SLIDE, before=False))
    slide_length_before: FloatProperty(**_foot_figure("Foot Slide (Length)", _MEAN_LENGTH,
                                                      before=True, unit="LENGTH"))
    slide_length_after: FloatProperty(**_foot_figure("Foot Slide (Length)", _MEAN_LENGTH,
                                                     before=False, unit="LENGTH"))
    slide_max_before: FloatProperty(**_foot_figure("Largest Foot Slide", _LARGEST_SLIDE,
                                                   before=True))
    slide_max_after: FloatProperty(**_foot_figure("Largest Foot Slide", _LARGEST_SLIDE,
                                                  before=False))
    skating_before: FloatProperty(**_foot_figure("Skating", _SKATING, before=True))
    skating_after: FloatProperty(**_foot_figure("Skating", _SKATING, before=False))
    status: EnumProperty(name="Status", items=STATUS_ITEMS, default="NONE",
                         description="Whether the motion follows the curve")
    status_message: StringProperty(name="Message",
                                   description="Why the binding is broken, if it is")

    @property
    def is_bound(self) -> bool:
        """A binding stands from Fit Path to Remove Path, even when its source action was
        deleted (then it is Broken: the status says so)."""
        return self.source_action is not None or self.status != "NONE"


classes = (MOCAP_PATH_PG_point, MOCAP_PATH_PG_parameter_frame, MOCAP_PATH_PG_mark,
           MOCAP_PATH_PG_contact, MOCAP_PATH_PG_binding)


def register() -> None:
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Object.mocap_path = PointerProperty(type=MOCAP_PATH_PG_binding)


def unregister() -> None:
    del bpy.types.Object.mocap_path
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
