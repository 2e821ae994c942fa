"""The report JSON of a batch ``apply``, measured on the armature's actions.

What this reads from Blender: the motion bone's world positions in the source and output
actions, the bound legs and the binding's foot contacts, and the foot slides in an
action. The document itself (its format, units and layout) is ``core.report_document``'s,
the one the core route writes too.
"""

from __future__ import annotations

import numpy as np

from ..core.report_document import foot_contacts, horizontal_travel, report_document
from ..core.skeleton import forward_kinematics
from . import feet as feet_io
from . import io


def clip_report(ob, clip, source_bag, output_bag, timings: dict[str, float], quality,
                slides: dict[str, dict], fps: float) -> dict:
    """The report of the bound armature ``ob`` applied from ``source_bag`` into
    ``output_bag``: ``quality`` the fit's ``FitQuality``, ``slides`` per stage
    ``foot_slides``, ``fps`` the scene's frame rate."""
    settings = ob.mocap_path
    bone = settings.fitted_bone
    frames = io.bone_key_frames(source_bag, bone)
    matrix = np.array(ob.matrix_world)
    before = (matrix @ io.pose_matrices(ob, source_bag, bone, frames))[:, :3, 3]
    # on the output's own keys: a timed output has other frames than the source
    output_frames = io.bone_key_frames(output_bag, bone)
    after = (matrix @ io.pose_matrices(ob, output_bag, bone, output_frames))[:, :3, 3]
    return report_document(
        frames=clip.num_frames, frame_time=clip.frame_time, motion_bone=settings.fitted_bone,
        fitted_frames=(settings.fitted_frame_start, settings.fitted_frame_end),
        progress=settings.progress, orientation=settings.orientation,
        fit_rms=settings.fit_rms, fit_max=settings.fit_max, quality=quality.as_dict(),
        path_length=(settings.original_length, settings.edited_length),
        root_travel=(horizontal_travel(before), horizontal_travel(after)),
        timings=timings, contacts=contacts(ob, source_bag), slides=slides, fps=fps)


def bound_legs(ob, bag):
    """The bound motion's key frames, world matrices (N, B, 4, 4) in ``bag`` and legs."""
    settings = ob.mocap_path
    frames = io.bone_key_frames(bag, settings.fitted_bone)
    skeleton = io.armature_skeleton(ob)
    world = forward_kinematics(skeleton, io.read_all_basis(ob, bag, frames),
                               np.array(ob.matrix_world))
    legs = feet_io.find_legs(ob, skeleton, settings.fitted_bone, world, settings)
    return frames, skeleton, world, legs


def _rows(settings, foot: str) -> list[tuple[float, float]]:
    return [(c.frame_start, c.frame_end) for c in settings.contacts if c.foot == foot]


def contact_intervals(settings, foot: str, frames: np.ndarray) -> list[tuple[int, int]]:
    """The foot's contacts as (first, last) indices into the key ``frames``."""
    return [(int(np.searchsorted(frames, a - 1e-4)),
             int(np.searchsorted(frames, b + 1e-4, side="right")) - 1)
            for a, b in _rows(settings, foot)]


def contacts(ob, bag) -> dict:
    """Per foot (ankle bone): ``core.report_document.foot_contacts`` of its contacts."""
    settings = ob.mocap_path
    _frames, skeleton, _world, legs = bound_legs(ob, bag)
    return {skeleton.names[leg.ankle]: foot_contacts(_rows(settings, skeleton.names[leg.ankle]),
                                                     leg.leg_length)
            for leg in legs}


def foot_slides(ob, bag, fps: float) -> dict:
    """Per foot: the foot slide during its contacts in ``bag`` (``core.contacts.foot_slide``;
    ``fps``: the scene's frame rate)."""
    settings = ob.mocap_path
    frames, skeleton, world, legs = bound_legs(ob, bag)
    return {skeleton.names[leg.ankle]: feet_io.slide(
        world, leg, contact_intervals(settings, skeleton.names[leg.ankle], frames), fps)
        for leg in legs}
