"""Foot slide and skating ratio after the 90° bend, without and with foot locking.

Needs ``core.contacts`` and ``core.foot_lock``; without them this section says so and
prints no numbers.

Pipeline per clip (the default fit: cubic polynomial, default control points):

* skeleton and bases from the BVH (``core.bvh.from_bvh``), leading T-pose frames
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
from dataclasses import dataclass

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


# The target clips (straight walk, turning walk, run, backwards walk,
# start-walk-stop), measured with the default progress mode.
TARGET_CLIPS = {
    "cmu_02_01_walk_straight": "straight walk",
    "bandai2_walk_normal_001_straight": "straight walk",
    "bandai2_walk_turn_left_normal_007": "turning walk",
    "bandai2_run_normal_040": "run",
    "bandai1_walk_back_happy_001": "backwards walk",
    "cmu_131_02_start_walk_stop": "start-walk-stop",
}
TARGET_MODE = "PROJECTED"
SLIDE_RATIO_TARGET = 2.0  # locked mean slide at most this x the source's
MAX_SLIDE_TARGET = 1.0  # % of leg length per frame
KNEE_MARGIN = 5.0  # degrees per frame beyond the source's largest knee change


def _leg_slides(legs, contacts, world, fps, toe: bool) -> dict:
    """Mean and max slide per frame (% leg) over both feet's contact steps."""
    from core.contacts import foot_slide

    means, maxima, steps = [], [], []
    for leg, contact in zip(legs, contacts, strict=True):
        toes = world[:, leg.toe, :3, 3] if toe and leg.toe is not None else None
        slide = foot_slide(world[:, leg.ankle, :3, 3], contact.mask, leg.leg_length, fps,
                           toe_positions=toes)
        means.append(slide["mean_pct"] * slide["steps"])
        maxima.append(slide["max_pct"])
        steps.append(slide["steps"])
    return {"mean": sum(means) / max(sum(steps), 1), "max": max(maxima, default=0.0)}


def _knee_steps(world, leg) -> np.ndarray:
    from core.leg_ik import knee_angle

    bend = knee_angle(world[:, leg.hip, :3, 3], world[:, leg.knee, :3, 3],
                      world[:, leg.ankle, :3, 3])
    return np.degrees(np.abs(np.diff(bend)))


def _stretch(world, source_world, leg) -> float:
    """Largest relative change of the thigh or shin length against the source."""
    worst = 0.0
    for top, bottom in ((leg.hip, leg.knee), (leg.knee, leg.ankle)):
        length = np.linalg.norm(world[:, bottom, :3, 3] - world[:, top, :3, 3], axis=1)
        source = np.linalg.norm(source_world[:, bottom, :3, 3] - source_world[:, top, :3, 3],
                                axis=1)
        worst = max(worst, float(np.abs(length / source - 1.0).max()))
    return worst


def _target_row(clip, legs, contacts, source_world, bent_world, locked_world) -> list:
    stance = [_leg_slides(legs, contacts, world, clip.fps, toe=True)
              for world in (source_world, bent_world, locked_world)]
    ankle = [_leg_slides(legs, contacts, world, clip.fps, toe=False)
             for world in (source_world, locked_world)]
    knee = max(float(_knee_steps(locked_world, leg).max() - _knee_steps(source_world, leg).max())
               for leg in legs)
    stretch = max(_stretch(locked_world, source_world, leg) for leg in legs)
    ratio = stance[2]["mean"] / stance[0]["mean"] if stance[0]["mean"] > 0 else float("inf")
    met = (ratio <= SLIDE_RATIO_TARGET and stance[2]["max"] <= MAX_SLIDE_TARGET
           and knee <= KNEE_MARGIN and stretch < 1e-6)
    return [
        f"{clip.short} ({TARGET_CLIPS[clip.short]})", round(clip.fps, 1),
        stance[0]["mean"], stance[1]["mean"], stance[2]["mean"], ratio,
        stance[0]["max"], stance[2]["max"], ankle[0]["max"], ankle[1]["max"], knee, stretch,
        "met" if met else "missed",
    ]


def _targets_table(rows: list[list]) -> Table:
    table = Table(
        f"Issue targets on the walk, run and stop clips ({TARGET_MODE}, 90° bend, locked)",
        ["clip", "fps", "mean slide source % leg/frame", "mean bent", "mean locked",
         "locked / source (≤ 2)", "max source % leg/frame", "max locked (≤ 1)",
         "ankle alone: max source", "max locked", "knee step beyond source ° (≤ 5)", "bone stretch",
         "targets"],
    )
    for row in rows:
        table.add(*row)
    table.notes = [
        "Slide per frame of the planted point: the smaller of the ankle's and the toe's "
        "horizontal step (`core.contacts.foot_slide` with toes), over the source's contact "
        "steps of both feet; mean weighted by steps. The ankle-alone column counts the "
        "ankle only, which also moves while the foot rolls over its toe (as in the "
        "source). Knee: the largest per-frame change of the knee angle, locked, minus the "
        "source's largest. Stretch: largest relative change of a thigh or shin length.",
    ]
    return table


@dataclass
class Rig:
    """A clip's skeleton in Blender's Z-up metres, its source pose and its feet."""

    skeleton: object  # core.skeleton.Skeleton
    basis: np.ndarray  # (N, J, 4, 4) source bases
    top: np.ndarray  # object matrix
    source_world: np.ndarray  # (N, J, 4, 4)
    motion: int
    legs: list
    contacts: list  # core.contacts.ContactResult per leg, on the source

    @classmethod
    def of(cls, clip: clip_io.Clip) -> Rig:
        from core import bvh, foot_lock, skeleton

        skel, basis = bvh.from_bvh(clip.bvh_clip)
        basis = basis[clip.dropped_tpose :]
        top = bvh.bvh_object_matrix(clip.metres_per_unit)
        source_world = skeleton.forward_kinematics(skel, basis, top)
        motion = skel.index(clip.joint)
        track = clip.track
        mismatch = np.abs(source_world[:, motion, :3, 3] - track.positions).max()
        if mismatch > 1e-6 * max(1.0, float(np.abs(track.positions).max())):
            raise RuntimeError(
                f"{clip.name}: core.skeleton and core.bvh disagree by {mismatch:g} m")
        sample = source_world[:: max(1, len(source_world) // 64)]
        legs = skeleton.find_feet(skel, motion, skeleton.rest_pose(skel, top), poses=sample)
        contacts = foot_lock.detect_leg_contacts(legs, source_world, clip.fps)
        return cls(skel, basis, top, source_world, motion, legs, contacts)

    def moved_basis(self, track, solved) -> np.ndarray:
        """Bases (N, J, 4, 4) with the motion joint on the re-solved root ``solved`` (a
        ``core.solve.SolvedMotion`` of ``track``): the unlocked, *bent* motion."""
        from core import skeleton

        turn = quat_to_matrix(solved.rotations) @ np.swapaxes(quat_to_matrix(track.rotations), 1, 2)
        world = self.source_world.copy()
        world[:, self.motion, :3, :3] = turn @ self.source_world[:, self.motion, :3, :3]
        world[:, self.motion, :3, 3] = solved.positions
        basis = self.basis.copy()
        basis[:, self.motion] = skeleton.local_basis_from_world(
            self.skeleton, world, [self.motion], self.top)[:, 0]
        return basis

    def world(self, basis: np.ndarray) -> np.ndarray:
        from core import skeleton

        return skeleton.forward_kinematics(self.skeleton, basis, self.top)

    def plan(self, binding, curve, fps: float):
        from core import foot_lock

        return foot_lock.plan_foot_lock(
            self.skeleton, self.legs, self.source_world,
            foot_lock.path_rotations(binding, curve), self.contacts, fps=fps,
            motion_joint=self.motion,
        )


def clip_rows(clip: clip_io.Clip, table: Table, summary: list[dict],
              targets: list[list]) -> None:
    from core import foot_lock
    from core.contacts import foot_slide

    rig = Rig.of(clip)
    legs, contacts, source_world = rig.legs, rig.contacts, rig.source_world
    track = clip.track
    count = sum(len(c.intervals) for c in contacts)
    source = _slide(contacts, foot_slide, legs, source_world, contacts, clip.fps)
    control = default_control_points(track, ORDER, units_per_metre=1.0, fps=clip.fps,
                                     method="POLYNOMIAL")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        curve = fit_path(track, DEGREE, control, ORDER, method="POLYNOMIAL").curve
    bent = NurbsCurve(bend_points(curve.points), order=ORDER)
    for mode in PROGRESS_MODES:
        binding = bind(track, curve, mode, fps=clip.fps)
        solved = solve(binding, bent)
        bent_basis = rig.moved_basis(track, solved)
        bent_world = rig.world(bent_basis)
        plan = rig.plan(binding, curve, clip.fps)
        edited_path = foot_lock.path_rotations(binding, bent, solved.parameters)
        start = time.perf_counter()
        locked_basis, report = foot_lock.lock_feet(plan, bent_basis, edited_path, rig.top)
        lock_ms = 1e3 * (time.perf_counter() - start)
        locked_world = rig.world(locked_basis)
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
        if mode == TARGET_MODE and clip.short in TARGET_CLIPS:
            targets.append(_target_row(clip, legs, contacts, source_world, bent_world,
                                       locked_world))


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
    targets: list[list] = []
    for clip in loaded:
        clip_rows(clip, table, summary, targets)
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
    if targets:
        section.tables.append(_targets_table(targets))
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
