"""The path file's ``fit`` section and the clip lines that quote a fit, built from plain
numbers: the same whichever route fitted the clip (``batch.py``'s Blender route on the
armature's binding, ``core.take_fit`` on the file's channels).

The section holds the settings that refit the clip (``apply`` reads them back), the
fitted range and bone, the scale (metres per file unit), the fit error (metres) and its
quality (``core.fit_quality.FitQuality.as_dict``: metres and % of a leg, the verdict).
"""

from __future__ import annotations

from .fit import NURBS
from .fit_quality import FitQuality


def fit_section(
    *,
    degree: int,
    control_points: int,
    order: int,
    method: str,
    curve: str,
    frames: tuple[float, float],
    bone: str,
    follow_height: bool,
    scale: float,
    progress: str,
    rms: float,
    max_error: float,
    quality: FitQuality,
) -> dict:
    """The ``fit`` section: ``control_points`` the fitted count, ``order`` the asked
    order (4 for a Bezier path), ``frames`` the range asked for or else the fitted one
    (first, last key frames), ``rms``/``max_error`` metres."""
    return {
        "degree": int(degree),
        "control_points": int(control_points),
        "order": int(order) if curve == NURBS else 4,
        "method": method,
        "curve": curve,
        "frames": [int(frames[0]), int(frames[1])],
        "bone": bone,
        "follow_height": bool(follow_height),
        "scale": float(scale),
        "progress": progress,
        "rms": float(rms),
        "max": float(max_error),
        "quality": quality.as_dict(),
    }


def fit_line(quality: FitQuality) -> str:
    """``fit RMS .. m, max .. m, ends .. / .. m (in % of a leg), N control points (method)``
    and, on the same line (parallel runs pass one line on), the verdict when the path is
    not a fair abstraction of the motion."""
    message = (f"fit RMS {quality.rms:.4f} m, max {quality.max:.4f} m, ends "
               f"{quality.start_gap:.4f} / {quality.end_gap:.4f} m ({quality.figures}), "
               f"{quality.control_points} control points ({quality.method.lower()})")
    return message if quality.good else f"{message}. {quality.verdict}"


def apply_line(original_length: float, new_length: float, frames: int,
               quality: FitQuality) -> str:
    """``path .. m -> .. m, N frames, fit (in % of a leg)`` and the verdict of a poor fit."""
    message = (f"path {original_length:.2f} m -> {new_length:.2f} m, {frames} frames, "
               f"fit {quality.figures}")
    return message if quality.good else f"{message}. {quality.verdict}"
