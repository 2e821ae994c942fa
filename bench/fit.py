"""The fit at default settings (Auto) against the old defaults, in % of a leg.

Every figure is ``core.fit_quality``'s: closest-point RMS and max distance from the root
to the path (the point near the frame's time, horizontal), and the gaps from the path's
ends to the root's first and last positions. The leg is thigh + shin of the skeleton's
legs (``core.fit_quality.mean_leg_length``, the legs ``core.skeleton.find_feet`` finds),
as the bounds are stated: Auto aims at RMS <= 3%, max <= 10%, ends <= 5%.

Clips: the generated walk (``core.sample_tracks``: straight with a pause, turned 90°,
and with a leading T-pose frame whose root sits 1.4 m away) and the shared clips
(``bench/clips.py``, T-pose frames dropped as the add-on drops them).

Before: the cubic polynomial at the polynomial rule's control points (the default until
now) and the direct B-spline at 16 points (its default). After: Auto, with the knots it
picked (uniform, or adaptive: ``core.adaptive_knots``, where no uniform count hugs).
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from bench import clips as clip_io
from bench.report import Section, Table
from core import bvh, skeleton
from core.fit import default_control_points, fit_path
from core.fit_quality import BOUNDS, FitQuality, mean_leg_length
from core.sample_tracks import turned, walk_track, with_leading_jump
from core.track import RootTrack

ORDER = 4
BEFORE = (("POLYNOMIAL", "cubic"), ("BSPLINE", "B-spline 16"))
TPOSE_OFFSET = (1.2, 0.7, 0.0)  # m, the leading T-pose frame's root from the walk's start


def generated() -> list[tuple[str, RootTrack, float, float]]:
    """(name, track, leg m, fps) of the generated walks."""
    track, leg = walk_track()
    return [
        ("generated walk, pause", track, leg, 30.0),
        ("generated walk, 90° turn", turned(track), leg, 30.0),
        ("generated walk, T-pose frame", with_leading_jump(track, TPOSE_OFFSET), leg, 30.0),
    ]


def shared(quick: bool) -> tuple[list[tuple[str, RootTrack, float, float]], str | None]:
    paths, note = clip_io.available(quick)
    rows = []
    for path in paths:
        clip = clip_io.load(path)
        skel, basis = bvh.from_bvh(clip.bvh_clip)
        top = bvh.bvh_object_matrix(clip.metres_per_unit)
        world = skeleton.forward_kinematics(skel, basis[clip.dropped_tpose:: 50], top)
        leg = mean_leg_length(skel, clip.joint, skeleton.rest_pose(skel, top), world)
        rows.append((clip.short, clip.track, leg, clip.fps))
    return rows, note


def _fit(track: RootTrack, leg: float, method: str, points: int | None, fps: float):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fit_path(track, 3, points, ORDER, method=method, leg_length=leg, fps=fps)


def _status(quality: FitQuality) -> str:
    if quality.in_place:
        return "in place"
    return "hugs" if quality.hugs else "POOR"


def _cells(quality: FitQuality) -> list[str]:
    """RMS, max, start and end gap in % of a leg, one decimal."""
    values = (quality.rms, quality.max, quality.start_gap, quality.end_gap)
    return [f"{quality.percent(value):.1f}" for value in values]


def run(quick: bool) -> tuple[Section, list[dict]]:
    """The section, and one row per clip and method (for the report)."""
    section = Section("Fit at default settings")
    clips, note = shared(quick)
    if note:
        section.text.append(f"Note: {note}.")
    clips = generated() + clips
    after = Table(
        "Default fit (Auto): % of a leg",
        ["clip", "leg m", "points", "cap", "knots", "RMS", "max", "start gap", "end gap",
         "verdict", "fit ms"],
    )
    before = Table(
        "Before (the old defaults) and after: RMS / max / start gap / end gap, % of a leg",
        ["clip", *(f"{label} (points)" for _, label in BEFORE), "Auto (points)"],
    )
    rows = []
    poor = []
    for name, track, leg, fps in clips:
        start = time.perf_counter()
        auto = _fit(track, leg, "AUTO", None, fps)
        elapsed = 1e3 * (time.perf_counter() - start)
        quality = auto.quality
        knots = "adaptive" if auto.choice is not None and auto.choice.adaptive else "uniform"
        after.add(name, leg, auto.control_points, quality.point_cap, knots, *_cells(quality),
                  _status(quality), round(elapsed, 1))
        if not quality.good:
            poor.append(f"- *{name}*: {quality.verdict}")
        cells = []
        for method, _label in BEFORE:
            points = default_control_points(track, ORDER, units_per_metre=1.0, fps=fps,
                                            method=method)
            fit = _fit(track, leg, method, points, fps)
            cells.append(_summary(fit.quality))
            rows.append(_row(name, fit.quality))
        cells.append(_summary(quality))
        rows.append(_row(name, quality))
        before.add(name, *cells)
    hugged = sum(r["hugs"] for r in rows if r["method"] == "AUTO")
    auto_rows = [r for r in rows if r["method"] == "AUTO"]
    after.notes = [
        f"Bounds: RMS ≤ {100 * BOUNDS.rms:g}%, max ≤ {100 * BOUNDS.max:g}%, ends ≤ "
        f"{100 * BOUNDS.end_gap:g}% of a leg (thigh + shin). Cap: one control point per leg "
        "of travel plus 6 (at most 64). Knots: uniform, or where no uniform count within "
        "the cap hugs, adaptive (`core.adaptive_knots`: each frame's parameter corrected to "
        "its closest point and smoothed, within half a knot span of its time; the binding "
        "reads the path at it). Auto hugs "
        f"{hugged} of {len(auto_rows)} clips. Verdicts where the path is not a fair "
        "abstraction of the motion:" + ("" if poor else " none."),
        *([""] + poor if poor else []),
    ]
    before.notes = [
        "Cubic: `fit_path(method='POLYNOMIAL', degree=3)` at "
        "`default_control_points(method='POLYNOMIAL')`; B-spline 16: `method='BSPLINE'` at "
        "16 points; Auto: `fit_path()` with the skeleton's leg.",
    ]
    section.tables = [after, before]
    return section, rows


def _summary(quality: FitQuality) -> str:
    return f"{' / '.join(_cells(quality))} ({quality.control_points})"


def _row(name: str, quality: FitQuality) -> dict:
    data = quality.as_dict()
    data["clip"] = name
    return {key: (float(value) if isinstance(value, np.floating) else value)
            for key, value in data.items()}
