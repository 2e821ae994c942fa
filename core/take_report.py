"""The report of an applied take (``batch.py apply --report``) on the core alone: the same
document ``blender.report`` measures on the armature's actions.

Frames, frame rate, motion bone, fitted range, modes, fit error (metres), path lengths,
the motion joint's horizontal travel before and after (metres), timings; and per foot its
contacts (key frames) and the slide during them in the source, re-solved (``unlocked``)
and, with Lock Feet, ``locked`` (``core.contacts.foot_slide``: per frame, metres and % of
the leg). The feet are measured on every frame, the legs found there as the add-on does.
"""

from __future__ import annotations

import numpy as np

from . import take_feet
from .take import Take
from .take_apply import solved_world

SLIDE_KEYS = ("mean", "max", "mean_pct", "max_pct", "skating_ratio")


def _travel(positions: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(positions[:, :2], axis=0), axis=1).sum())


def take_report(take: Take, result, settings, timings: dict[str, float]) -> dict:
    """The report's main part; ``result`` a ``core.take_apply.TakeResult`` applied with
    ``settings`` (``ApplySettings``)."""
    fit = result.fit
    return {
        "frames": int(take.frame_count),
        "fps": round(1.0 / take.clip.frame_time, 6),
        "motion_bone": take.names[fit.joint],
        "fitted_frames": [float(fit.first_frame), float(fit.last_frame)],
        "progress": settings.progress,
        "orientation": settings.orientation,
        "fit": {"rms": fit.path.rms, "max": fit.path.max, "units": "m"},
        "path_length": {"original": result.binding.original_length,
                        "new": result.solved.path_length},
        "root_travel": {"original": _travel(fit.world[:, :3, 3]),
                        "new": _travel(result.world[:, :3, 3])},
        "timings_s": {name: round(value, 4) for name, value in timings.items()},
    }


def feet_report(take: Take, result, foot_names=None, locked: bool = False) -> dict:
    """``{"source": ..., "unlocked": ..., "locked": ...}`` (``locked`` with Lock Feet):
    per foot (ankle bone) its contacts, contact frames, leg length and slide. ValueError
    when the take has no legs."""
    fit = result.fit
    every = slice(0, take.frame_count)
    legs = take_feet.find_legs(take, fit.joint, every, foot_names)
    bent = legs.basis.copy(order="K")
    unlocked = solved_world(fit, result.solved)  # before the lock moved the motion joint
    bent[:, legs.motion] = take_feet.motion_basis(legs, unlocked, take.object_matrix)
    bases = {"source": legs.basis, "unlocked": bent}
    if locked:
        bases["locked"] = _locked_basis(take, result, legs)
    rows = _contact_rows(take, result)
    return {name: _feet(take, legs, basis, rows) for name, basis in bases.items()}


def _locked_basis(take: Take, result, legs) -> np.ndarray:
    basis = legs.basis.copy(order="K")
    basis[:, legs.motion] = take_feet.motion_basis(legs, result.world, take.object_matrix)
    index = {joint: k for k, joint in enumerate(legs.joints)}
    for joint, (frames, values) in result.changes.items():
        if joint != result.fit.joint:
            basis[frames, index[joint]] = values
    return basis


def _contact_rows(take: Take, result) -> dict[str, list[tuple[int, int]]]:
    """The contacts found at the fit, as key frames per ankle bone name."""
    rows: dict[str, list[tuple[int, int]]] = {}
    if result.legs is None:
        return rows
    start = result.fit.fitted.start
    for leg, intervals in zip(result.legs.legs, result.contacts, strict=True):
        rows[result.legs.ankle_name(leg)] = [(int(start + a + 1), int(start + b + 1))
                                             for a, b in intervals]
    return rows


def _feet(take: Take, legs, basis: np.ndarray, rows: dict) -> dict:
    world = take_feet.joint_major_fk(legs.skeleton, basis, take.object_matrix)
    report = {}
    for leg in legs.legs:
        name = legs.ankle_name(leg)
        contacts = rows.get(name, [])
        intervals = [(a - 1, b - 1) for a, b in contacts]
        slide = take_feet.slide(world, leg, intervals, take.fps)
        report[name] = {
            "contacts": [list(row) for row in contacts],
            "contact_frames": int(sum(b - a + 1 for a, b in contacts)),
            "leg_length": leg.leg_length,
            "slide": {key: slide[key] for key in SLIDE_KEYS if key in slide},
        }
    return report
