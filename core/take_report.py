"""The report of an applied take (``batch.py apply --report``) on the core alone: what
``blender.report`` measures on the armature's actions, in ``core.report_document``'s
document (the one the Blender route writes).

The motion joint's horizontal travel before and after (metres); per foot its contacts
(key frames, found at the fit) and the slide during them in the source, re-solved
(``unlocked``) and, with Lock Feet, ``locked`` (``core.contacts.foot_slide``). The feet
are measured on every frame, the legs found there as the add-on does.
"""

from __future__ import annotations

import numpy as np

from . import take_feet
from .report_document import foot_contacts, horizontal_travel, report_document
from .take import Take
from .take_apply import solved_world


def take_report(take: Take, result, settings, timings: dict[str, float],
                foot_names=None) -> dict:
    """The report of ``result`` (a ``core.take_apply.TakeResult``) applied with
    ``settings`` (``ApplySettings``; the lock's slides with Lock Feet). ValueError when
    the take has no legs."""
    fit = result.fit
    legs, slides = foot_slides(take, result, foot_names, settings.lock_feet)
    rows = _contact_rows(result)
    contacts = {legs.ankle_name(leg): foot_contacts(rows.get(legs.ankle_name(leg), []),
                                                    leg.leg_length) for leg in legs.legs}
    return report_document(
        frames=take.frame_count, frame_time=take.clip.frame_time,
        motion_bone=take.names[fit.joint],
        fitted_frames=(fit.first_frame, fit.last_frame), progress=settings.progress,
        orientation=settings.orientation, fit_rms=fit.path.rms, fit_max=fit.path.max,
        quality=fit.quality.as_dict(),
        path_length=(result.binding.original_length, result.solved.path_length),
        root_travel=(horizontal_travel(fit.world[:, :3, 3]),
                     horizontal_travel(result.world[:, :3, 3])),
        timings=timings, contacts=contacts, slides=slides, fps=take.fps)


def foot_slides(take: Take, result, foot_names=None, locked: bool = False):
    """The legs found on every frame, and ``{"source": ..., "unlocked": ..., "locked":
    ...}`` (``locked`` with Lock Feet): per foot (ankle bone) ``core.contacts.foot_slide``
    during its contacts. ValueError when the take has no legs."""
    fit = result.fit
    every = slice(0, take.frame_count)
    legs = take_feet.find_legs(take, fit.joint, every, foot_names)
    bent = legs.basis.copy(order="K")
    unlocked = solved_world(fit, result.solved)  # before the lock moved the motion joint
    bent[:, legs.motion] = take_feet.motion_basis(legs, unlocked, take.object_matrix)
    bases = {"source": legs.basis, "unlocked": bent}
    if locked:
        bases["locked"] = _locked_basis(take, result, legs)
    rows = _contact_rows(result)
    return legs, {name: _slides(take, legs, basis, rows) for name, basis in bases.items()}


def _locked_basis(take: Take, result, legs) -> np.ndarray:
    basis = legs.basis.copy(order="K")
    basis[:, legs.motion] = take_feet.motion_basis(legs, result.world, take.object_matrix)
    index = {joint: k for k, joint in enumerate(legs.joints)}
    for joint, (frames, values) in result.changes.items():
        if joint != result.fit.joint:
            basis[frames, index[joint]] = values
    return basis


def _contact_rows(result) -> dict[str, list[tuple[int, int]]]:
    """The contacts found at the fit, as key frames per ankle bone name."""
    rows: dict[str, list[tuple[int, int]]] = {}
    if result.legs is None:
        return rows
    start = result.fit.fitted.start
    for leg, intervals in zip(result.legs.legs, result.contacts, strict=True):
        rows[result.legs.ankle_name(leg)] = [(int(start + a + 1), int(start + b + 1))
                                             for a, b in intervals]
    return rows


def _slides(take: Take, legs, basis: np.ndarray, rows: dict) -> dict:
    world = take_feet.joint_major_fk(legs.skeleton, basis, take.object_matrix)
    return {legs.ankle_name(leg): take_feet.slide(
        world, leg, [(a - 1, b - 1) for a, b in rows.get(legs.ankle_name(leg), [])], take.fps)
        for leg in legs.legs}
