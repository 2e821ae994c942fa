"""Edit robustness: everyday edits on every clip and progress mode (issue 12).

* **One-frame ratio** (``bench.edits``): each edit of ``bench.edits.EDITS`` applied to
  the default fit, re-solved; the worst joint's largest one-frame move over its largest
  in the source (floored at 0.1 leg lengths a second); TIME's steps taken over the
  path's own speed-up first (``bench.edits.stretch``). Target: at most ``BOUND`` for
  every clip, edit and progress mode; a rigid edit changes no step (1 to rounding).
* **Planted-foot drift** after the 90° bend and after a 1.7× scale, feet locked
  (``core.foot_lock``): per contact of the source, the ankle's largest horizontal
  distance from where the contact started, locked minus source, in % of the leg (hip
  to ankle); the worst contact counts. A contact is measured in parts where the source
  ankle itself jumps in one frame by ``core.foot_lock.SPLIT_STEP`` legs or more (a
  glitch in the capture, which the lock also splits at). Target: at most
  ``DRIFT_MARGIN`` % of a leg. ``released``: contacts the lock let go, partly or
  wholly, because a target lay ``release[0]`` legs or more beyond the leg's reach from
  the re-solved hip.

The clips: the shared ones the quality section loaded and the generated walk
(``core.sample_clip``). The fit: the default, Auto (``core.fit.fit_path`` at the count
``default_control_points`` picks: the fewest points that hug the root).
"""

from __future__ import annotations

import warnings

import numpy as np

from bench import clips as clip_io
from bench import edits
from bench.feet import Rig
from bench.report import Section, Table, verdict
from core.curves import NurbsCurve
from core.fit import default_control_points, fit_path
from core.progress import PROGRESS_MODES, TIME
from core.sample_clip import make_walk_clip
from core.solve import bind, solve

BOUND = 1.3  # issue 12: a joint moves in one frame at most this x its largest in the source
DRIFT_MARGIN = 0.5  # % of a leg beyond the source's own drift
FOOT_EDITS = ("bend 90°", "scale 1.7")
QUICK_EDITS = ("scale 0.6", "scale 1.7", "bend 90°", "drag middle point", "turn whole")


def default_fit(clip: clip_io.Clip):
    """The clip's Auto fit at its default count (``PathFit``: the curve and, with adaptive
    knots, the parameter frames its bindings read)."""
    points = default_control_points(clip.track, 4, units_per_metre=1.0, fps=clip.fps)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fit_path(clip.track, 3, points, 4)


def generated_walk() -> clip_io.Clip:
    return clip_io.from_bvh("generated_walk", make_walk_clip(), scale=0.01)


def ratio_table(clips: list[clip_io.Clip], edit_names) -> tuple[Table, dict]:
    table = Table(
        "Edit robustness: worst one-frame ratio (joint move / its largest in the source)",
        ["clip", "edit", *PROGRESS_MODES, f"≤ {BOUND}"],
    )
    worst = {mode: (0.0, "") for mode in PROGRESS_MODES}
    for clip in clips:
        body = edits.Body.of(clip)
        fitted = default_fit(clip)
        curve = fitted.curve
        bindings = {mode: bind(clip.track, curve, mode, fps=clip.fps,
                               parameter_frames=fitted.parameter_frames)
                    for mode in PROGRESS_MODES}
        for name in edit_names:
            edited = NurbsCurve(edits.EDITS[name](curve.points, clip.leg_length), order=4)
            cells = []
            for mode, binding in bindings.items():
                solved = solve(binding, edited)
                allowance = edits.stretch(curve, edited, binding.u_time) if mode == TIME else None
                jump = edits.one_frame_ratio(body, solved.positions, solved.rotations, allowance)
                cells.append(jump.ratio)
                if jump.ratio > worst[mode][0]:
                    worst[mode] = (jump.ratio, f"{clip.short}, {name}")
            table.add(clip.short, name, *cells, verdict(max(cells) <= BOUND))
    table.notes = [
        "Definitions: `bench/edits.py` (edits, ratio, TIME's allowance) and "
        "`bench/robustness.py`. Scale: about the first control point; bend: the points "
        "after the middle one turned 90° left about it; drag: one control point moved two "
        "legs to the left of the start-to-end chord; turn / move whole: rigid (30° about "
        "the first point; 2 legs, 1 leg). TIME columns: steps over the path's own speed-up.",
        "Worst per mode: " + "; ".join(
            f"{mode} {value:.2f} ({where})" for mode, (value, where) in worst.items()) + ".",
    ]
    return table, worst


def _parts(intervals, ankle: np.ndarray, step: float) -> list[tuple[int, int]]:
    """Contact intervals cut where the source ankle (N, 3) moves ``step`` or more in one
    frame (horizontally); parts of a single frame dropped."""
    moves = np.linalg.norm(np.diff(ankle[:, :2], axis=0), axis=1) >= step
    parts = []
    for first, last in intervals:
        cuts = first + 1 + np.flatnonzero(moves[first:last])
        bounds = np.concatenate(([first], cuts, [last + 1]))
        parts += [(int(a), int(b) - 1) for a, b in zip(bounds[:-1], bounds[1:]) if b - a > 1]
    return parts


def contact_drifts(world: np.ndarray, ankle_joint: int, parts) -> np.ndarray:
    """Per contact part, the ankle's largest horizontal distance from its first frame."""
    ankle = world[:, ankle_joint, :3, 3][:, :2]
    return np.array([np.linalg.norm(ankle[a:b + 1] - ankle[a], axis=1).max()
                     for a, b in parts])


def drift_table(clips: list[clip_io.Clip]) -> tuple[Table, float]:
    from core import foot_lock

    table = Table(
        "Planted-foot drift, feet locked: worst contact, locked minus source (% of a leg)",
        ["clip", "edit", *(f"{mode} (released)" for mode in PROGRESS_MODES),
         f"≤ {DRIFT_MARGIN}"],
    )
    worst = -np.inf
    for clip in clips:
        rig = Rig.of(clip)
        fitted = default_fit(clip)
        curve = fitted.curve
        legs = []
        for leg, contact in zip(rig.legs, rig.contacts, strict=True):
            ankle = rig.source_world[:, leg.ankle, :3, 3]
            parts = _parts(contact.intervals, ankle, foot_lock.SPLIT_STEP * leg.leg_length)
            legs.append((leg, parts, contact_drifts(rig.source_world, leg.ankle, parts)))
        rows = {name: [] for name in FOOT_EDITS}
        for mode in PROGRESS_MODES:
            binding = bind(clip.track, curve, mode, fps=clip.fps,
                           parameter_frames=fitted.parameter_frames)
            plan = rig.plan(binding, curve, clip.fps)
            for name in FOOT_EDITS:
                edited = NurbsCurve(edits.EDITS[name](curve.points, clip.leg_length), order=4)
                solved = solve(binding, edited)
                basis = rig.moved_basis(clip.track, solved)
                locked, report = foot_lock.lock_feet(plan, basis, solved.frame_rotations, rig.top)
                world = rig.world(locked)
                excess = max(
                    (float((contact_drifts(world, leg.ankle, parts) - source).max())
                     * 100.0 / leg.leg_length for leg, parts, source in legs if parts),
                    default=0.0,
                )
                released = sum(entry["released_contacts"] for entry in report["legs"])
                rows[name].append((excess, released))
        for name, cells in rows.items():
            worst = max(worst, max(excess for excess, _ in cells))
            table.add(clip.short, name, *(f"{excess:+.2f} ({released})"
                                          for excess, released in cells),
                      verdict(max(excess for excess, _ in cells) <= DRIFT_MARGIN))
    table.notes = [
        "Per contact of the source (cut where the source ankle itself jumps "
        "`core.foot_lock.SPLIT_STEP` legs in a frame): the ankle's largest horizontal "
        "distance from where the contact started, after `core.foot_lock.lock_feet`, minus "
        "the same in the source; the worst contact of both feet, in % of the hip-to-ankle "
        "leg. Negative: the locked foot drifts less than the capture. (n): contacts the "
        "lock released partly or wholly (a target lay `release[0]` = 0.25 legs or more "
        "beyond the leg's reach from the re-solved hip).",
    ]
    return table, worst


def run(quick: bool, quality_state: dict) -> Section:
    section = Section("Edit robustness")
    clips = [generated_walk()] + list(quality_state.get("loaded") or [])
    names = QUICK_EDITS if quick else tuple(edits.EDITS)
    ratios, worst = ratio_table(clips, names)
    drifts, worst_drift = drift_table(clips)
    section.tables += [ratios, drifts]
    section.text = [
        f"Over {len(clips)} clips × {len(names)} edits × {len(PROGRESS_MODES)} progress "
        "modes: worst one-frame ratio "
        + ", ".join(f"{value:.2f} ({mode})" for mode, (value, _) in worst.items())
        + f" (target ≤ {BOUND}); worst planted-foot drift beyond the source "
        f"{worst_drift:+.2f}% of a leg (target ≤ {DRIFT_MARGIN}%).",
    ]
    return section
