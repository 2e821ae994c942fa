"""core.foot_lock: planted feet stay planted on a bent path; no NaN, no stretch, fast."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest

from core import bvh, pelvis_reach
from core.bvh import bvh_object_matrix, from_bvh
from core.contacts import foot_slide, mask_of
from core.curves import NurbsCurve
from core.fit import default_control_points, fit_path
from core.foot_lock import (
    SPLIT_STEP,
    detect_leg_contacts,
    foot_lock,
    lock_feet,
    lock_feet_changes,
    lock_window,
    lock_window_changes,
    path_rotations,
    plan_foot_lock,
    replanned,
    with_root_motion,
)
from core.leg_ik import MAX_EXTENSION, knee_angle
from core.rotations import quat_from_matrix
from core.sample_clip import make_walk
from core.skeleton import find_feet, forward_kinematics, rest_pose
from core.solve import bind, solve
from core.track import RootTrack


@dataclass
class Case:
    skeleton: object
    legs: list
    motion: int
    top: np.ndarray
    fps: float
    source_basis: np.ndarray
    source_world: np.ndarray
    binding: object
    curve: object
    contacts: list

    def edit(self, curve):
        solved = solve(self.binding, curve)
        basis = with_root_motion(
            self.skeleton,
            self.source_basis,
            self.motion,
            solved.positions,
            solved.rotations,
            self.top,
        )
        return basis, path_rotations(self.binding, curve, solved.parameters)

    def plan(self, contacts=None, **options):
        return plan_foot_lock(
            self.skeleton,
            self.legs,
            self.source_world,
            path_rotations(self.binding, self.curve),
            self.contacts if contacts is None else contacts,
            fps=self.fps,
            motion_joint=self.motion,
            **options,
        )

    def world(self, basis):
        return forward_kinematics(self.skeleton, basis, self.top)


def root_track(world, motion):
    """The motion joint's world track (positions, unit rotations) of ``world``."""
    linear = world[:, motion, :3, :3]
    rotation = quat_from_matrix(linear / np.linalg.norm(linear[:, :, 0], axis=1)[:, None, None])
    return RootTrack(np.arange(len(world), dtype=float), world[:, motion, :3, 3], rotation)


def make_case(skeleton, basis, motion, top, fps, progress="PROJECTED"):
    world = forward_kinematics(skeleton, basis, top)
    track = root_track(world, motion)
    curve = fit_path(track, method="POLYNOMIAL").curve
    binding = bind(track, curve, progress)
    legs = find_feet(skeleton, motion, rest_pose(skeleton, top))
    contacts = detect_leg_contacts(legs, world, fps)
    return Case(skeleton, legs, motion, top, fps, basis, world, binding, curve, contacts)


def bent(curve, degrees=90.0):
    """The curve with every control point after the middle one turned about it."""
    points = curve.points.copy()
    middle = len(points) // 2
    angle = np.radians(degrees)
    turn = np.array(
        [[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]]
    )
    points[middle + 1 :] = (points[middle + 1 :] - points[middle]) @ turn.T + points[middle]
    return NurbsCurve(points, order=curve.order, weights=curve.weights)


@dataclass
class Contact:
    mask: np.ndarray


def sample_case(fps=30.0, progress="PROJECTED", **walk):
    sample = make_walk(fps=fps, **walk)
    skeleton, basis = from_bvh(sample.clip)
    return sample, make_case(skeleton, basis, 0, bvh_object_matrix(0.01), fps, progress)


def clip_case(path, scale):
    clip = bvh.parse_bvh(path)
    skeleton, basis = from_bvh(clip)
    basis = basis[bvh.leading_tpose_frames(clip) :]
    return make_case(skeleton, basis, bvh.motion_joint(clip), bvh_object_matrix(scale), clip.fps)


def slide(case, world, leg, contact):
    toe = None if leg.toe is None else world[:, leg.toe, :3, 3]
    return foot_slide(world[:, leg.ankle, :3, 3], contact.mask, leg.leg_length, case.fps, toe)


def knee_steps(world, leg):
    bend = knee_angle(
        world[:, leg.hip, :3, 3], world[:, leg.knee, :3, 3], world[:, leg.ankle, :3, 3]
    )
    return np.degrees(np.abs(np.diff(bend)))


def bone_lengths(skeleton, world, skip):
    joints = [j for j in range(skeleton.joint_count) if skeleton.parents[j] >= 0 and j not in skip]
    parents = skeleton.parents[joints]
    return np.linalg.norm(world[:, joints, :3, 3] - world[:, parents, :3, 3], axis=2)


def check_rig_intact(case, before, after):
    """No NaN; only hips, knees, ankles rotate and the motion joint translates; no bone
    changes length (the motion joint's offset from its parent is a translation)."""
    assert np.all(np.isfinite(after))
    changed = set(np.flatnonzero(np.any(np.abs(after - before) > 1e-12, axis=(0, 2, 3))))
    allowed = {j for leg in case.legs for j in (leg.hip, leg.knee, leg.ankle)} | {case.motion}
    assert changed <= allowed, changed - allowed
    np.testing.assert_allclose(
        after[:, case.motion, :3, :3], before[:, case.motion, :3, :3], atol=1e-12
    )
    skip = {case.motion}
    scale = np.mean([leg.leg_length for leg in case.legs])
    lengths_before = bone_lengths(case.skeleton, case.world(before), skip)
    lengths_after = bone_lengths(case.skeleton, case.world(after), skip)
    assert np.abs(lengths_after - lengths_before).max() < 1e-9 * scale


def test_unedited_path_changes_nothing():
    sample, case = sample_case()
    truth = [sample.contacts[case.skeleton.names[leg.ankle]] for leg in case.legs]
    basis, edited_path = case.edit(case.curve)
    locked, report = lock_feet(case.plan(truth), basis, edited_path, case.top)
    np.testing.assert_allclose(locked, basis, atol=1e-9)
    assert report["max_root_offset"] < 1e-9


def test_bent_path_plants_the_sample_walk():
    sample, case = sample_case()
    basis, edited_path = case.edit(bent(case.curve))
    before = case.world(basis)
    truth = [sample.contacts[case.skeleton.names[leg.ankle]] for leg in case.legs]
    for contacts, limit in ((case.contacts, 0.1), (truth, 1e-6)):
        locked, report = lock_feet(case.plan(contacts), basis, edited_path, case.top)
        check_rig_intact(case, basis, locked)
        after = case.world(locked)
        for leg, contact in zip(case.legs, contacts):
            contact = Contact(mask_of(getattr(contact, "intervals", contact), len(basis)))
            slid = slide(case, before, leg, contact)
            kept = slide(case, after, leg, contact)
            assert slid["max_pct"] > 0.5  # the bend makes the feet skate
            assert kept["max_pct"] < limit and kept["mean_pct"] < limit
        for entry in report["legs"]:
            assert entry["max_miss_pct"] < 1e-4
    # The ground-truth plants are flat: the ankle itself is fixed during each one.
    for leg, intervals in zip(case.legs, truth):
        ankle = after[:, leg.ankle, :3, 3]
        for start, end in intervals:
            spread = np.ptp(ankle[start : end + 1], axis=0)
            assert spread.max() < 1e-6 * leg.leg_length


def test_plan_once_lock_many():
    """Contacts and the plan are made once; each re-solve reuses them."""
    _, case = sample_case()
    plan = case.plan()
    for degrees in (30.0, -60.0, 90.0):
        basis, edited_path = case.edit(bent(case.curve, degrees))
        locked, _ = lock_feet(plan, basis, edited_path, case.top)
        again, _ = foot_lock(
            case.skeleton,
            case.legs,
            basis,
            case.source_world,
            path_rotations(case.binding, case.curve),
            edited_path,
            case.contacts,
            object_matrix=case.top,
            fps=case.fps,
            motion_joint=case.motion,
        )
        np.testing.assert_array_equal(locked, again)
        changes, _ = lock_feet_changes(plan, basis, edited_path, case.top)
        rebuilt = basis.copy()
        for joint, (frames, values) in changes.items():
            rebuilt[frames, joint] = values
        np.testing.assert_array_equal(rebuilt, locked)


def test_out_of_reach_moves_the_root_without_nan_or_stretch():
    """TIME progress on a path twice as long: the root runs away from planted feet."""
    _, case = sample_case(progress="TIME")
    longer = NurbsCurve(case.curve.points * [2.0, 2.0, 1.0], order=case.curve.order)
    basis, edited_path = case.edit(bent(longer, 45.0))
    plan = case.plan()
    locked, report = lock_feet(plan, basis, edited_path, case.top)
    check_rig_intact(case, basis, locked)
    assert report["max_root_offset"] > 0.0
    assert report["max_root_offset_pct"] <= 100 * plan.max_root_offset + 1e-9
    assert sum(entry["clamped_frames"] for entry in report["legs"]) > 0
    world = case.world(locked)
    for leg in case.legs:
        reach = np.linalg.norm(world[:, leg.ankle, :3, 3] - world[:, leg.hip, :3, 3], axis=1)
        assert reach.max() <= MAX_EXTENSION * leg.leg_length * (1 + 1e-9)
        assert (
            knee_angle(
                world[:, leg.hip, :3, 3], world[:, leg.knee, :3, 3], world[:, leg.ankle, :3, 3]
            ).min()
            >= 0.0
        )


def test_blending_is_smooth():
    """Around contacts the foot eases in and out: no jump bigger than the motion's own."""
    _, case = sample_case()
    basis, edited_path = case.edit(bent(case.curve))
    locked, _ = lock_feet(case.plan(), basis, edited_path, case.top)
    before, after = case.world(basis), case.world(locked)
    for leg in case.legs:
        step_before = np.linalg.norm(np.diff(before[:, leg.ankle, :3, 3], axis=0), axis=1)
        step_after = np.linalg.norm(np.diff(after[:, leg.ankle, :3, 3], axis=0), axis=1)
        assert step_after.max() <= 1.5 * step_before.max()
        assert knee_steps(after, leg).max() <= knee_steps(before, leg).max() + 5.0


# Real clips with the path bent 90 degrees: (file, scale to metres).
REAL = {
    "bandai2_walk_turn_left_normal_007.bvh": 0.01,
    "bandai2_walk_normal_001_straight.bvh": 0.01,
    "bandai1_walk_back_happy_001.bvh": 0.01,
    "cmu_02_01_walk_straight.bvh": 0.056444,
}


@pytest.mark.parametrize("name", sorted(REAL))
def test_real_clip_bent_90_degrees_meets_the_targets(shared_clip, name):
    case = clip_case(shared_clip(name), REAL[name])
    basis, edited_path = case.edit(bent(case.curve))
    locked, report = lock_feet(case.plan(), basis, edited_path, case.top)
    check_rig_intact(case, basis, locked)
    source, after = case.source_world, case.world(locked)
    for leg, contact in zip(case.legs, case.contacts):
        own = slide(case, source, leg, contact)
        kept = slide(case, after, leg, contact)
        assert kept["mean"] <= 2.0 * own["mean"]
        assert kept["max_pct"] <= 1.0
        assert kept["skating_ratio"] == 0.0
        # ankle alone too (a rolling foot moves its ankle as in the source)
        ankle_own = foot_slide(source[:, leg.ankle, :3, 3], contact.mask, leg.leg_length, case.fps)
        ankle_kept = foot_slide(after[:, leg.ankle, :3, 3], contact.mask, leg.leg_length, case.fps)
        assert ankle_kept["mean"] <= 2.0 * ankle_own["mean"]
        assert knee_steps(after, leg).max() <= knee_steps(source, leg).max() + 5.0
    assert report["max_root_offset_pct"] < 10.0


def test_bend_without_lock_skates_on_the_turning_walk(shared_clip):
    """The problem being solved: bending the turn walk 90 degrees makes the feet skate."""
    case = clip_case(shared_clip("bandai2_walk_turn_left_normal_007.bvh"), 0.01)
    basis, _ = case.edit(bent(case.curve))
    before = case.world(basis)
    worst = max(slide(case, before, leg, c)["max_pct"] for leg, c in zip(case.legs, case.contacts))
    assert worst > 2.0


def test_a_3600_frame_walk_locks_through():
    """3,600 frames x 2 legs, plan made once (its cost is the benchmark's, bench/)."""
    _, case = sample_case(fps=120.0, walk_seconds=14.5)
    assert len(case.source_basis) >= 3600
    case = make_case(case.skeleton, case.source_basis[:3600], 0, case.top, 120.0)
    basis, edited_path = case.edit(bent(case.curve))
    locked, _report = lock_feet(case.plan(), basis, edited_path, case.top)
    check_rig_intact(case, basis, locked)
    after = case.world(locked)
    for leg, contact in zip(case.legs, case.contacts):
        own = slide(case, case.source_world, leg, contact)
        assert slide(case, after, leg, contact)["mean"] <= 2.0 * own["mean"]


def test_real_long_clip_sanity(shared_clip):
    """The longest shared clip (3,602 frames at 120 fps, a wandering dance)."""
    case = clip_case(shared_clip("cmu_94_01_indian_dance_long.bvh"), 0.056444)
    basis, edited_path = case.edit(bent(case.curve))
    locked, _report = lock_feet(case.plan(), basis, edited_path, case.top)
    check_rig_intact(case, basis, locked)


def test_contacts_from_intervals_or_results_and_bad_inputs():
    sample, case = sample_case()
    truth = [sample.contacts[case.skeleton.names[leg.ankle]] for leg in case.legs]
    from_lists = case.plan(truth)
    count = len(case.source_basis)
    for leg_plan, intervals in zip(from_lists.legs, truth):
        np.testing.assert_array_equal(mask_of(leg_plan.intervals, count), mask_of(intervals, count))
    with pytest.raises(ValueError, match="contact lists"):
        case.plan(truth[:1])
    basis, edited_path = case.edit(case.curve)
    with pytest.raises(ValueError, match="basis"):
        lock_feet(from_lists, basis[:-1], edited_path, case.top)
    empty = case.plan([[], []])
    locked, report = lock_feet(empty, basis, edited_path, case.top)
    np.testing.assert_array_equal(locked, basis)
    assert report["root_offset_frames"] == 0


def test_path_rotations_are_the_solve_path_frames():
    """Root rotation = path frame * residual: the frames foot_lock uses are solve's."""
    _, case = sample_case()
    from core.rotations import quat_multiply

    source = path_rotations(case.binding, case.curve)
    rebuilt = quat_multiply(source, case.binding.residual_rotation)
    linear = case.source_world[:, case.motion, :3, :3]
    root = quat_from_matrix(linear / np.linalg.norm(linear[:, :, 0], axis=1)[:, None, None])
    assert np.abs(np.abs(np.sum(rebuilt * root, axis=1)) - 1.0).max() < 1e-9
    solved = solve(case.binding, case.curve)
    np.testing.assert_allclose(
        path_rotations(case.binding, case.curve, solved.parameters), source, atol=1e-12
    )


def test_a_leg_without_a_toe():
    from core.skeleton import Leg

    _, case = sample_case()
    case.legs = [
        Leg(leg.hip, leg.knee, leg.ankle, None, leg.side, leg.thigh_length, leg.shin_length)
        for leg in case.legs
    ]
    case.contacts = detect_leg_contacts(case.legs, case.source_world, case.fps)
    assert all(len(c.intervals) >= 5 for c in case.contacts)
    basis, edited_path = case.edit(bent(case.curve))
    locked, _ = lock_feet(case.plan(), basis, edited_path, case.top)
    check_rig_intact(case, basis, locked)
    after = case.world(locked)
    for leg, contact in zip(case.legs, case.contacts):
        assert slide(case, after, leg, contact)["max_pct"] < 0.1


def test_a_jump_of_the_re_solved_root_is_followed_once_not_stretched():
    """A broken re-solve teleports the root mid-contact: the contact splits there, the
    foot jumps with the body once, the knee does not pop and no bone stretches."""
    _, case = sample_case()
    basis, edited_path = case.edit(bent(case.curve))
    leg, contact = case.legs[0], case.contacts[0]
    start, end = max(contact.intervals, key=lambda run: run[1] - run[0])
    jump_frame = (start + end) // 2 + 3
    jump = np.array([0.6 * leg.leg_length, 0.0, 0.0])
    jumped = basis.copy()
    jumped[jump_frame:, case.motion, :3, 3] += jump / 0.01  # object scale 0.01
    locked, report = lock_feet(case.plan(), jumped, edited_path, case.top)
    check_rig_intact(case, jumped, locked)
    assert report["legs"][0]["contacts"] > report["legs"][0]["source_contacts"]
    before, after = case.world(jumped), case.world(locked)
    for other in case.legs:
        step = np.linalg.norm(np.diff(after[:, other.ankle, :3, 3], axis=0), axis=1)
        assert step.max() <= 1.25 * np.linalg.norm(jump)
        assert knee_steps(after, other).max() <= knee_steps(before, other).max() + 5.0
        reach = np.linalg.norm(after[:, other.ankle, :3, 3] - after[:, other.hip, :3, 3], axis=1)
        assert reach.max() <= MAX_EXTENSION * other.leg_length * (1 + 1e-9)
    # the contact's two parts are each planted
    ankle = after[:, leg.ankle, :3, 3]
    assert np.ptp(ankle[start + 1 : jump_frame - 1, :2], axis=0).max() < 0.01 * leg.leg_length
    assert np.ptp(ankle[jump_frame + 1 : end, :2], axis=0).max() < 0.01 * leg.leg_length


def test_edited_only_keeps_untouched_contacts_and_locks_the_rest(shared_clip):
    case = clip_case(shared_clip("bandai2_walk_turn_left_normal_007.bvh"), 0.01)
    plan = case.plan()
    basis, edited_path = case.edit(case.curve)
    same, report = lock_feet(plan, basis, edited_path, case.top, edited_only=True)
    np.testing.assert_array_equal(same, basis)  # nothing edited, nothing changed
    assert all(entry["locked_frames"] == 0 for entry in report["legs"])
    # Bend only the end of the path: the contacts before the bend are untouched.
    points = case.curve.points.copy()
    pivot = len(points) - 3
    turn = np.radians(60.0)
    rotation = np.array(
        [[np.cos(turn), -np.sin(turn), 0], [np.sin(turn), np.cos(turn), 0], [0, 0, 1]]
    )
    points[pivot + 1 :] = (points[pivot + 1 :] - points[pivot]) @ rotation.T + points[pivot]
    basis, edited_path = case.edit(NurbsCurve(points, order=case.curve.order))
    full, _ = lock_feet(plan, basis, edited_path, case.top)
    quick, report = lock_feet(plan, basis, edited_path, case.top, edited_only=True)
    check_rig_intact(case, basis, quick)
    untouched = np.all(np.abs(quick - basis) == 0.0, axis=(1, 2, 3))
    assert 0.2 < untouched.mean() < 0.9  # the start keeps the source exactly
    assert sum(e["locked_contacts"] for e in report["legs"]) < sum(
        e["contacts"] for e in report["legs"]
    )
    source, after, locked_all = case.source_world, case.world(quick), case.world(full)
    for leg, contact in zip(case.legs, case.contacts):
        own = slide(case, source, leg, contact)
        kept = slide(case, after, leg, contact)
        assert kept["mean"] <= 2.0 * own["mean"]
        assert kept["max"] <= max(own["max"], slide(case, locked_all, leg, contact)["max"]) + 1e-9


def _locked_at(changes, basis, frame):
    """Bases (J, 4, 4) at ``frame`` with ``changes`` applied."""
    pose = np.array(basis[frame])
    for joint, (frames, values) in changes.items():
        at = np.flatnonzero(frames == frame)
        if len(at):
            pose[joint] = values[at[0]]
    return pose


def _check_windows(plan, basis, edited_path, top, windows):
    """Each window's lock equals the whole clip's on its frames (up to rounding)."""
    whole, report = lock_feet_changes(plan, basis, edited_path, top)
    scale = np.mean([leg.leg.leg_length for leg in plan.legs]) / 0.01
    for first, last in windows:
        window = lock_window(plan, first, last)
        assert window.plan.frame_count < plan.frame_count or (first, last) == (0, len(basis) - 1)
        part = lock_window_changes(window, basis, edited_path, top)
        for frames, _values in part.values():
            assert frames.min() >= first and frames.max() <= last
        for frame in range(first, last + 1):
            expected = _locked_at(whole, basis, frame)
            got = _locked_at(part, basis, frame)
            np.testing.assert_allclose(got[:, :3, :3], expected[:, :3, :3], atol=1e-9)
            np.testing.assert_allclose(got[:, :3, 3], expected[:, :3, 3], atol=1e-9 * scale)
    return report


def test_a_window_locks_its_frames_exactly_as_the_whole_clip():
    """The live lock of a drag (a few frames) equals the whole lock there: on a bend, on
    a path so long the root must move (offsets coupling both legs) and across a jump
    that splits a contact."""
    _, case = sample_case()
    count = len(case.source_basis)
    windows = [(f, f) for f in range(0, count, 7)] + [(count - 1, count - 1), (20, 45)]
    basis, edited_path = case.edit(bent(case.curve))
    _check_windows(case.plan(), basis, edited_path, case.top, windows)

    _, far = sample_case(progress="TIME")
    longer = NurbsCurve(far.curve.points * [2.0, 2.0, 1.0], order=far.curve.order)
    basis, edited_path = far.edit(bent(longer, 45.0))
    report = _check_windows(far.plan(), basis, edited_path, far.top, windows)
    assert report["root_offset_frames"] > 0.3 * count  # the coupling is exercised

    leg, contact = case.legs[0], case.contacts[0]
    start, end = max(contact.intervals, key=lambda run: run[1] - run[0])
    jumped, edited_path = case.edit(bent(case.curve))
    jumped[(start + end) // 2 + 3 :, case.motion, :3, 3] += 0.6 * leg.leg_length / 0.01
    report = _check_windows(case.plan(), jumped, edited_path, case.top,
                            [(f, f) for f in range(start - 12, end + 12)])
    assert report["legs"][0]["contacts"] > report["legs"][0]["source_contacts"]
    # no blending, a jump on a contact's first frame: the window still sees the step
    start, end = contact.intervals[2]
    jumped, edited_path = case.edit(bent(case.curve))
    jumped[start:, case.motion, :3, 3] += 0.6 * leg.leg_length / 0.01
    _check_windows(case.plan(blend_frames=0), jumped, edited_path, case.top,
                   [(f, f) for f in range(start, end + 1)])


def test_a_window_on_a_real_clip_is_exact_and_small(shared_clip):
    case = clip_case(shared_clip("cmu_94_01_indian_dance_long.bvh"), 0.056444)
    basis, edited_path = case.edit(bent(case.curve))
    plan = case.plan()
    count = len(basis)
    _check_windows(plan, basis, edited_path, case.top, [(f, f) for f in range(0, count, 97)])
    sizes = [lock_window(plan, f, f).plan.frame_count for f in range(0, count, 97)]
    assert np.median(sizes) < 0.1 * count


def _skating_share(world, legs, fps):
    """% of foot-point samples near the point's lowest height (6% of a leg) moving faster
    than 0.55 legs/s over 0.05 s (the 20 fps skate metric of bench/cycle.py)."""
    lag = fps / 20.0
    frames = np.arange(int(np.floor(len(world) - 1 - lag)) + 1)
    later = frames + lag
    low_index = np.minimum(np.floor(later).astype(np.int64), len(world) - 2)
    fraction = (later - low_index)[:, None]
    skating = total = 0
    for leg in legs:
        for joint in (leg.ankle, leg.toe):
            point = world[:, joint, :3, 3]
            ahead = point[low_index] * (1.0 - fraction) + point[low_index + 1] * fraction
            low = point[frames, 2] - point[:, 2].min() < 0.06 * leg.leg_length
            speed = np.linalg.norm(ahead[:, :2] - point[frames, :2], axis=1) * 20.0
            skating += int(np.sum(low & (speed > 0.55 * leg.leg_length)))
            total += len(frames)
    return 100.0 * skating / total


@pytest.mark.parametrize("fps", [30.0, 120.0])
def test_a_lock_with_no_edit_adds_no_skating_near_the_ground(fps):
    """A source whose planted feet slide a little (the root sways 3 cm back and forth):
    the lock pins each contact at its middle, so its ends carry a correction. Blended
    while the foot is still near the ground (the approach before a heel strike, the
    toe-off after) it moved the foot faster there than the source: at 120 fps +0.7
    points of skating with no edit at all. Held while the foot is low and blended in the
    air, the lock adds none."""
    sample = make_walk(fps=fps)
    skeleton, basis = from_bvh(sample.clip)
    basis[:, 0, 2, 3] += 3.0 * np.sin(2.0 * np.pi * np.arange(len(basis)) / fps / 0.9)
    case = make_case(skeleton, basis, 0, bvh_object_matrix(0.01), fps)
    locked, report = lock_feet(
        case.plan(), case.source_basis, path_rotations(case.binding, case.curve), case.top
    )
    assert all(leg["locked_contacts"] > 0 for leg in report["legs"])
    source = _skating_share(case.source_world, case.legs, fps)
    assert _skating_share(case.world(locked), case.legs, fps) <= source + 1e-9


def _worst_drift_excess(case, world):
    """Largest (over contacts of both feet) of the ankle's horizontal drift from where
    its contact starts, ``world`` minus the source, in leg lengths; a contact is cut
    where the source ankle itself jumps ``SPLIT_STEP`` legs in a frame (a capture
    glitch, as in bench/robustness.py)."""
    worst = -np.inf
    for leg, contact in zip(case.legs, case.contacts):
        ankle = case.source_world[:, leg.ankle, :2, 3]
        jumps = np.linalg.norm(np.diff(ankle, axis=0), axis=1) >= SPLIT_STEP * leg.leg_length
        for first, last in contact.intervals:
            cuts = first + 1 + np.flatnonzero(jumps[first:last])
            bounds = np.concatenate(([first], cuts, [last + 1]))
            for a, b in zip(bounds[:-1], bounds[1:]):
                drifts = [
                    np.linalg.norm(w[a:b, leg.ankle, :2, 3] - w[a, leg.ankle, :2, 3], axis=1).max()
                    for w in (case.source_world, world)
                ]
                worst = max(worst, (drifts[1] - drifts[0]) / leg.leg_length)
    return worst


def scaled(curve, factor):
    """The curve scaled horizontally about its first control point."""
    points = curve.points.copy()
    points[:, :2] = points[0, :2] + factor * (points[:, :2] - points[0, :2])
    return NurbsCurve(points, order=curve.order, weights=curve.weights)


def test_a_large_reachable_correction_is_locked_not_released():
    """TIME on a path scaled 1.5x: the root runs 1.5x faster than the legs step, so by
    a contact's end the unlocked foot is far from where the lock plants it, though the
    target is still within the leg's reach (with a root offset of 13% of a leg). The
    release used to measure the correction's size and let such a contact go (the foot
    slid 2.1% of a leg beyond the source); it measures how far a target lies beyond the
    leg's reach now, and every contact holds."""
    _, case = sample_case(progress="TIME")
    basis, edited_path = case.edit(scaled(case.curve, 1.5))
    locked, report = lock_feet(case.plan(), basis, edited_path, case.top)
    assert sum(leg["released_contacts"] for leg in report["legs"]) == 0
    assert max(leg["max_miss_pct"] for leg in report["legs"]) < 1e-6
    assert _worst_drift_excess(case, case.world(locked)) <= 0.005


def test_a_dancer_pivoting_through_a_bend_stays_planted(shared_clip):
    """cmu_05_20: the right foot stays planted 3.4 s while the dancer moves about it,
    and the 90-degree bend of the default fit turns the path during that contact: the
    unlocked foot swings most of a leg with the path frame, yet the planted target stays
    within the leg's reach. Released by the correction's size (2 contacts), that foot
    slid 62% of a leg beyond the source."""
    case = clip_case(shared_clip("cmu_05_20_modern_dance_mb.bvh"), 0.056444)
    track = root_track(case.source_world, case.motion)
    points = default_control_points(track, 4, units_per_metre=1.0, fps=case.fps)
    case.curve = fit_path(track, 3, points, 4).curve
    case.binding = bind(track, case.curve, "PROJECTED", fps=case.fps)
    basis, edited_path = case.edit(bent(case.curve))
    locked, report = lock_feet(case.plan(), basis, edited_path, case.top)
    assert sum(leg["released_contacts"] for leg in report["legs"]) == 0
    assert _worst_drift_excess(case, case.world(locked)) <= 0.005


def test_a_foot_carried_fast_and_evenly_is_not_split_as_a_jump():
    """TIME on a path scaled 1.5x at 10 fps: the unlocked foot of a planted contact is
    carried a tenth of a leg and more every frame, evenly, by a root that runs fast
    along the path (a run does the same at 30 fps). Every such frame counted as a jump
    and left the contact, which fell apart into parts anchored on their own: the foot
    slid 39% of a leg beyond the source. A jump departs from the contact's steady
    motion now; these contacts stay whole and planted."""
    _, case = sample_case(fps=10.0, progress="TIME")
    basis, edited_path = case.edit(scaled(case.curve, 1.5))
    locked, report = lock_feet(case.plan(), basis, edited_path, case.top)
    for leg in report["legs"]:
        assert leg["contacts"] == leg["source_contacts"]
        assert leg["max_miss_pct"] < 1e-6
    assert _worst_drift_excess(case, case.world(locked)) <= 0.005


def test_a_foot_the_body_passes_far_over_is_planted_where_it_passes(shared_clip):
    """cmu_05_20, Time progress on the default fit scaled 1.7x: the root runs 1.7x
    faster than the legs step, and the dancer's hip passes 0.8 of a leg over the right
    foot during its 3.4 s contact. Planted where the unlocked foot is at the contact's
    middle, the leg would need 1.30 legs at the worst frame, beyond its reach and the
    root offset (0.98 + 0.15); the contact was let go and the foot slid 15% of a leg.
    Planted toward the middle of the hip's track (1.03 legs suffice), it holds."""
    case = clip_case(shared_clip("cmu_05_20_modern_dance_mb.bvh"), 0.056444)
    track = root_track(case.source_world, case.motion)
    points = default_control_points(track, 4, units_per_metre=1.0, fps=case.fps)
    case.curve = fit_path(track, 3, points, 4).curve
    case.binding = bind(track, case.curve, "TIME", fps=case.fps)
    basis, edited_path = case.edit(scaled(case.curve, 1.7))
    locked, report = lock_feet(case.plan(), basis, edited_path, case.top)
    assert sum(leg["released_contacts"] for leg in report["legs"]) == 0
    assert _worst_drift_excess(case, case.world(locked)) <= 0.005


def _leg_changes(changes: dict, leg) -> list:
    """The (frames, bases) a lock's changes give a leg's hip, knee and ankle."""
    return [changes[joint] for joint in (leg.hip, leg.knee, leg.ankle)]


def test_every_leg_is_locked_at_once_exactly_as_each_leg_alone(monkeypatch):
    """The lock finds every leg's targets and solves every leg's IK at once (the legs'
    contacts numbered one after another; the hinge, reach, scale and leg length row by
    row): each leg's bases equal its lock alone bit for bit, with the legs made to
    differ (one leg's length 12% longer, its knee's hinge turned), in either order, after
    a lock of the legs unchanged on the same frames. Neither the root nor the pelvis
    moves (which would couple the legs), so targets lie beyond the legs' reach: the soft
    reach and the anchors' move toward the hip track use each leg's own length."""
    monkeypatch.setattr(pelvis_reach, "pelvis_offsets", lambda *args, **kwargs: None)
    _, case = sample_case()
    basis, edited_path = case.edit(bent(case.curve))
    plan = case.plan(max_root_offset=0.0)
    left, right = plan.legs
    longer = replace(right.leg, thigh_length=1.12 * right.leg.thigh_length,
                     shin_length=1.12 * right.leg.shin_length)
    hinge = np.array([0.9, 0.3, -0.2]) / np.linalg.norm([0.9, 0.3, -0.2])
    lock_feet_changes(plan, basis, edited_path, case.top)  # the same frames, other legs
    right = replace(right, leg=longer, hinge=hinge)
    for legs in ((left, right), (right, left)):
        both, report = lock_feet_changes(replace(plan, legs=legs), basis, edited_path, case.top)
        assert report["root_offset_frames"] == 0
        for index, leg_plan in enumerate(legs):
            alone, alone_report = lock_feet_changes(replace(plan, legs=(leg_plan,)), basis,
                                                    edited_path, case.top)
            assert alone_report["legs"][0] == report["legs"][index]
            assert report["legs"][index]["clamped_frames"] > 0
            for (frames, values), (alone_frames, alone_values) in zip(
                    _leg_changes(both, leg_plan.leg), _leg_changes(alone, leg_plan.leg)):
                np.testing.assert_array_equal(frames, alone_frames)
                np.testing.assert_array_equal(values, alone_values)
    assert report["legs"][0]["contacts"] != report["legs"][1]["contacts"]


def test_a_replanned_lock_equals_the_lock_of_its_plan_made_afresh():
    """A drag re-plans the same frames on other poses (``replanned``: the frames and
    weights kept, and what the lock derives from them kept with them); its lock equals
    the lock of the plan made afresh on those poses, after a lock of the first plan."""
    _, case = sample_case()
    basis, edited_path = case.edit(bent(case.curve))
    plan = case.plan()
    lock_feet_changes(plan, basis, edited_path, case.top)
    frames = np.arange(len(basis))
    world = case.source_world.copy()
    world[:, :, 2, 3] += 0.03 * np.sin(frames / 5.0)[:, None]
    world[:, :, 0, 3] += 0.002 * frames[:, None]
    path = path_rotations(case.binding, case.curve)
    points = {joint: world[:, joint] for leg in case.legs for joint in (leg.ankle, leg.toe)}
    again = replanned(plan, points, path)
    fresh = plan_foot_lock(case.skeleton, case.legs, world, path, case.contacts, fps=case.fps,
                           motion_joint=case.motion, held=[leg.source.held for leg in plan.legs],
                           hinges=[leg.hinge for leg in plan.legs])
    changes, report = lock_feet_changes(again, basis, edited_path, case.top)
    expected, expected_report = lock_feet_changes(fresh, basis, edited_path, case.top)
    report.pop("time_ms"), expected_report.pop("time_ms")
    assert report == expected_report
    assert sorted(changes) == sorted(expected)
    for joint, (frames, values) in expected.items():
        np.testing.assert_array_equal(changes[joint][0], frames)
        np.testing.assert_array_equal(changes[joint][1], values)
    unplanned, _ = lock_feet_changes(plan, basis, edited_path, case.top)  # the poses matter
    assert any(not np.array_equal(unplanned[j][1], values) for j, (_, values) in expected.items())
