"""Foot slide and skating ratio after the 90° bend, without and with foot locking.

Needs ``core.contacts`` and ``core.foot_lock``; without them this section says so and
prints no numbers.

Pipeline per clip (the default fit: cubic polynomial, default control points):

* skeleton and bases from the BVH (``core.skeleton.from_bvh``), leading T-pose frames
  dropped, in Blender's Z-up metres (``bvh_object_matrix(metres per unit)``);
* legs by ``core.skeleton.find_feet``; contacts on the source by
  ``core.foot_lock.detect_leg_contacts``;
* per progress mode: bind, solve on the bent curve, the motion joint's basis set so the
  joint lands on the solved root (``local_basis_from_world``): that is the *bent* motion,
  whose feet slide; then ``plan_foot_lock`` + ``lock_feet``: the *locked* motion;
* ``core.contacts.foot_slide`` on each ankle over the source's contact frames: worst
  drift within a contact (% of leg length, hip to ankle) and the skating ratio (share of
  contact steps faster than 2.5 cm per 1/20 s for a 0.85 m leg).
"""

from __future__ import annotations

import importlib.util
import time
import warnings

import numpy as np

from bench import clips as clip_io
from bench.report import Section, Table
from bench.speed import bend_points
from core.curves import NurbsCurve
from core.fit import default_control_points, fit_path
from core.progress import PROGRESS_MODES
from core.rotations import quat_to_matrix
from core.solve import bind, solve

ORDER = 4
DEGREE = 3


def _missing() -> list[str]:
    names = ("core.contacts", "core.foot_lock")
    return [name for name in names if importlib.util.find_spec(name) is None]


def _slide(contacts, foot_slide, legs, world, results, fps) -> tuple[float, float]:
    """Worst contact drift (% leg) and skating ratio (%) over both feet."""
    drift = 0.0
    skating_steps = 0.0
    steps = 0
    for leg, contact in zip(legs, results):
        ankle = world[:, leg.ankle, :3, 3]
        slide = foot_slide(ankle, contact.mask, leg.leg_length, fps)
        drift = max(drift, slide["max_drift_pct"])
        skating_steps += slide["skating_ratio"] * slide["steps"]
        steps += slide["steps"]
    return drift, 100.0 * skating_steps / max(steps, 1)


def clip_rows(clip: clip_io.Clip, table: Table, summary: list[dict]) -> None:
    from core import foot_lock, skeleton
    from core.contacts import foot_slide

    skel, basis = skeleton.from_bvh(clip.bvh_clip)
    basis = basis[clip.dropped_tpose :]
    top = skeleton.bvh_object_matrix(clip.metres_per_unit)
    source_world = skeleton.forward_kinematics(skel, basis, top)
    motion = skel.index(clip.joint)
    track = clip.track
    mismatch = np.abs(source_world[:, motion, :3, 3] - track.positions).max()
    if mismatch > 1e-6 * max(1.0, float(np.abs(track.positions).max())):
        raise RuntimeError(f"{clip.name}: core.skeleton and core.bvh disagree by {mismatch:g} m")
    sample = source_world[:: max(1, len(source_world) // 64)]
    legs = skeleton.find_feet(skel, motion, skeleton.rest_pose(skel, top), poses=sample)
    contacts = foot_lock.detect_leg_contacts(legs, source_world, clip.fps)
    count = sum(len(c.intervals) for c in contacts)
    source = _slide(contacts, foot_slide, legs, source_world, contacts, clip.fps)
    control = default_control_points(track, ORDER, units_per_metre=1.0, fps=clip.fps)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        curve = fit_path(track, DEGREE, control, ORDER).curve
    bent = NurbsCurve(bend_points(curve.points), order=ORDER)
    old_rotation = quat_to_matrix(track.rotations)
    for mode in PROGRESS_MODES:
        binding = bind(track, curve, mode, fps=clip.fps)
        solved = solve(binding, bent)
        turn = quat_to_matrix(solved.rotations) @ np.swapaxes(old_rotation, 1, 2)
        world = source_world.copy()
        world[:, motion, :3, :3] = turn @ source_world[:, motion, :3, :3]
        world[:, motion, :3, 3] = solved.positions
        bent_basis = basis.copy()
        bent_basis[:, motion] = skeleton.local_basis_from_world(skel, world, [motion], top)[:, 0]
        bent_world = skeleton.forward_kinematics(skel, bent_basis, top)
        plan = foot_lock.plan_foot_lock(
            skel,
            legs,
            source_world,
            foot_lock.path_rotations(binding, curve),
            contacts,
            fps=clip.fps,
            motion_joint=motion,
        )
        edited_path = foot_lock.path_rotations(binding, bent, solved.parameters)
        start = time.perf_counter()
        locked_basis, report = foot_lock.lock_feet(plan, bent_basis, edited_path, top)
        lock_ms = 1e3 * (time.perf_counter() - start)
        locked_world = skeleton.forward_kinematics(skel, locked_basis, top)
        unlocked = _slide(contacts, foot_slide, legs, bent_world, contacts, clip.fps)
        locked = _slide(contacts, foot_slide, legs, locked_world, contacts, clip.fps)
        miss = max((leg["max_miss_pct"] for leg in report["legs"]), default=0.0)
        table.add(
            clip.short,
            mode,
            count,
            source[0],
            source[1],
            unlocked[0],
            unlocked[1],
            locked[0],
            locked[1],
            miss,
            report["max_root_offset_pct"],
            lock_ms,
        )
        summary.append(
            {
                "clip": clip.short,
                "mode": mode,
                "source": source[0],
                "bent": unlocked[0],
                "locked": locked[0],
            }
        )


def run(quick: bool, quality_state: dict) -> Section:
    section = Section("Foot sliding")
    missing = _missing()
    if missing:
        section.text = [
            "Not measured: "
            + ", ".join(f"`{name.replace('.', '/')}.py`" for name in missing)
            + " not in the tree when this ran, so the foot-slide and skating-ratio columns "
            "are left out (no placeholder numbers).",
        ]
        return section
    loaded = quality_state.get("loaded") or []
    if not loaded:
        section.text = ["Not measured: no clips loaded (see the quality section)."]
        return section
    table = Table(
        "Foot slide after the 90° bend (cubic polynomial fit, default control points)",
        [
            "clip",
            "progress",
            "contacts",
            "source drift % leg",
            "source skate %",
            "bent drift % leg",
            "bent skate %",
            "locked drift % leg",
            "locked skate %",
            "lock max miss % leg",
            "lock root offset % leg",
            "lock ms",
        ],
    )
    summary: list[dict] = []
    for clip in loaded:
        clip_rows(clip, table, summary)
    table.notes = [
        "Drift: the largest horizontal distance an ankle moves from where its contact "
        "started, over all contacts of both feet (contacts detected on the source). Skate: "
        "share of contact steps faster than the skating threshold "
        "(`core.contacts.SKATE_DISTANCE` per 1/20 s, scaled by the leg length). Bent: the "
        "re-solved root carrying the unchanged skeleton; locked: after "
        "`core.foot_lock.lock_feet`. Leg length here is `core.skeleton`'s hip-to-ankle "
        "length, not the hip height used elsewhere.",
    ]
    section.tables.append(table)
    if summary:
        bent = np.array([row["bent"] for row in summary])
        locked = np.array([row["locked"] for row in summary])
        source = np.array([row["source"] for row in summary])
        worst = summary[int(np.argmax(locked - source))]
        section.text = [
            f"Over {len(loaded)} clips × {len(PROGRESS_MODES)} progress modes: worst contact "
            f"drift median {np.median(source):.1f}% of a leg in the source, "
            f"{np.median(bent):.1f}% bent, {np.median(locked):.1f}% locked (the ankle's drift "
            "includes the foot rolling over its toe, which the source does too). Worst case of "
            f"locked minus source: {worst['locked'] - worst['source']:+.1f}% of a leg "
            f"({worst['clip']}, {worst['mode']}).",
        ]
    return section
