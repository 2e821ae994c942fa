"""core.pelvis_reach: the hips move toward a planted foot the leg cannot reach, eased,
and only where needed; the offset reaches the output root (core.take_apply)."""

from __future__ import annotations

import numpy as np
import pytest

from core import bvh, pelvis_reach
from core.foot_lock import _root_offsets, lock_feet
from core.leg_ik import MAX_EXTENSION
from core.pelvis_reach import ease, ease_radius, pelvis_offsets
from core.sample_clip import make_walk_clip
from core.take import Take
from core.take_apply import ApplySettings, apply_take
from core.take_fit import FitSettings, fit_take
from tests.core.test_foot_lock import (
    _check_windows,
    _worst_drift_excess,
    bent,
    check_rig_intact,
    sample_case,
    scaled,
)

# Time progress on the generated walk's path scaled 1.8x: the root runs 1.8x as far in
# the same time, and holding a planted foot needs more than the leg's reach plus the
# root offset's cap (0.98 + 0.15 legs).
FAR = 1.8


def far_case():
    _, case = sample_case(progress="TIME")
    basis, edited_path = case.edit(scaled(case.curve, FAR))
    return case, basis, edited_path


def test_a_foot_beyond_the_root_offset_is_held_by_the_pelvis():
    """Without the pelvis offset the leg fell 7.6% of a leg short of its anchor and the
    foot slid 9.5% of a leg beyond the source; with it, every contact holds."""
    case, basis, edited_path = far_case()
    plan = case.plan()
    locked, report = lock_feet(plan, basis, edited_path, case.top)
    check_rig_intact(case, basis, locked)
    assert _worst_drift_excess(case, case.world(locked)) <= 0.005
    assert max(leg["max_miss_pct"] for leg in report["legs"]) < 1.0
    assert sum(leg["released_contacts"] for leg in report["legs"]) == 0
    assert report["max_pelvis_offset_pct"] > 1.0
    assert report["max_root_offset_pct"] <= 100 * plan.max_root_offset + 1e-9
    world = case.world(locked)
    for leg in case.legs:
        reach = np.linalg.norm(world[:, leg.ankle, :3, 3] - world[:, leg.hip, :3, 3], axis=1)
        assert reach.max() <= MAX_EXTENSION * leg.leg_length * (1 + 1e-9)


def test_the_pelvis_offset_eases_in_and_out(monkeypatch):
    """The hips never jump: what the pelvis offset adds to the locked root (against the
    lock with the root offset alone) changes at most 1.5 x its largest / (radius + 1)
    a frame, and each stretch of it lasts longer than the ease radius."""
    case, basis, edited_path = far_case()
    plan = case.plan()
    locked, report = lock_feet(plan, basis, edited_path, case.top)
    monkeypatch.setattr(pelvis_reach, "pelvis_offsets", lambda *args, **kwargs: None)
    root_only, _ = lock_feet(plan, basis, edited_path, case.top)
    pelvis = (case.world(locked)[:, case.motion, :3, 3]
              - case.world(root_only)[:, case.motion, :3, 3])
    size = np.linalg.norm(pelvis, axis=1)
    assert size.max() == pytest.approx(report["max_pelvis_offset"], rel=1e-9)
    assert size.max() > 0.01 * np.mean([leg.leg_length for leg in case.legs])
    radius = ease_radius(plan.blend_frames)
    steps = np.linalg.norm(np.diff(pelvis, axis=0), axis=1)
    assert steps.max() <= 1.5 * np.sqrt(3.0) * size.max() / (radius + 1)
    engaged = np.flatnonzero(size > 1e-12)
    runs = np.split(engaged, np.flatnonzero(np.diff(engaged) > 1) + 1)
    assert all(len(run) > radius for run in runs)  # eased over the radius, not a blip


def test_no_pelvis_offset_where_every_target_is_reachable():
    """A 90-degree bend keeps every planted foot within the leg's reach: the lock is
    what it was (no pelvis offset)."""
    _, case = sample_case()
    basis, edited_path = case.edit(bent(case.curve))
    _, report = lock_feet(case.plan(), basis, edited_path, case.top)
    assert report["max_pelvis_offset"] == 0.0
    assert report["pelvis_offset_frames"] == 0


def test_a_window_locks_exactly_where_the_pelvis_moves():
    """The live lock of a drag equals the whole clip's lock where the pelvis offset
    engages (lock_window spans the ease's reach)."""
    case, basis, edited_path = far_case()
    plan = case.plan()
    count = len(basis)
    report = _check_windows(plan, basis, edited_path, case.top,
                            [(f, f) for f in range(0, count, 5)] + [(30, 60)])
    assert report["max_pelvis_offset"] > 0.0


def test_ease_keeps_peaks_dominates_and_stays_local():
    radius = 6
    extra = np.zeros((80, 3))
    extra[30] = (0.2, -0.1, 0.0)
    extra[33] = (0.1, -0.3, 0.05)
    eased = ease(extra, radius)
    np.testing.assert_allclose(eased[30, 0], 0.2)
    np.testing.assert_allclose(eased[33, 1], -0.3)
    need = np.flatnonzero(np.any(extra != 0.0, axis=1))
    assert np.all(np.sign(eased[need]) * eased[need] >= np.abs(extra[need]) - 1e-12)
    assert not np.any(eased[: 30 - radius]) and not np.any(eased[33 + radius + 1:])
    steps = np.abs(np.diff(eased, axis=0))
    assert steps.max() <= 1.5 * 0.3 / (radius + 1) + 1e-12


def _rows(*legs, count=40):
    """Legs' targets (frames, offsets, weights, reaches each) as the rows of ``count``
    frames."""
    index = np.concatenate([np.full(len(leg[0]), number) for number, leg in enumerate(legs)])
    frames, offset, weight, reach = (np.concatenate(parts) for parts in zip(*legs))
    return pelvis_reach.target_rows(index.astype(np.int64), frames.astype(np.int64), offset,
                                    weight, reach, len(legs), count)


def test_pelvis_offsets_reach_just_enough_and_only_where_needed():
    """One leg whose target lies 0.3 beyond its reach of 1 on frame 20: the root moves
    0.3 toward it there (the least move), eased to zero away from it, and not at all
    where the target is within reach."""
    frames = np.arange(10, 31)
    offset = np.tile([0.8, 0.0, -0.5], (len(frames), 1))
    offset[10] = (1.3, 0.0, 0.0)
    leg = (frames, offset, np.ones(len(frames)), np.ones(len(frames)))
    extra = pelvis_offsets(_rows(leg), None, 4, 1.0)
    np.testing.assert_allclose(extra[20], (0.3, 0.0, 0.0), atol=1e-12)
    assert not np.any(extra[:16]) and not np.any(extra[25:])
    reachable = (frames, np.tile([0.8, 0.0, -0.5], (len(frames), 1)),
                 np.ones(len(frames)), np.ones(len(frames)))
    assert pelvis_offsets(_rows(reachable), None, 4, 1.0) is None
    capped = pelvis_offsets(_rows(leg), np.zeros((40, 3)), 4, 0.1)
    np.testing.assert_allclose(np.linalg.norm(capped, axis=1).max(), 0.1)


def test_a_leg_without_targets_moves_nothing():
    """A leg with no target on any frame (a window's leg whose contacts lie beyond the
    frames that move the offsets) adds no row to the offsets: the other leg's as alone."""
    frames = np.arange(10, 31)
    offset = np.tile([0.8, 0.0, -0.5], (len(frames), 1))
    offset[10] = (1.3, 0.0, 0.0)
    leg = (frames, offset, np.ones(len(frames)), np.ones(len(frames)))
    empty = (np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros(0), np.zeros(0))
    both = _rows(leg, empty)
    assert not np.any(both.offset[1]) and not np.any(both.weight[1])
    assert np.all(np.isinf(both.reach[1]))
    np.testing.assert_array_equal(pelvis_offsets(both, None, 4, 1.0),
                                  pelvis_offsets(_rows(leg), None, 4, 1.0))


def test_the_batch_route_writes_the_pelvis_offset_on_the_output_root():
    """core.take_apply (the batch route): with Lock Feet on Time progress and the path
    scaled 1.8x, the output clip's hips move beyond the root offset's cap (0.15 legs)
    and the planted feet hold (without the pelvis offset they slid 2.8% of a leg)."""
    walk = Take.of(make_walk_clip())
    curve = scaled(fit_take(walk, FitSettings()).curve, FAR)
    locked = apply_take(walk, FitSettings(), curve, ApplySettings(progress="TIME",
                                                                   lock_feet=True))
    loose = apply_take(walk, FitSettings(), curve, ApplySettings(progress="TIME"))
    world = bvh.forward_kinematics(locked.clip)[..., :3, 3] * walk.scale
    source = bvh.forward_kinematics(walk.clip)[..., :3, 3] * walk.scale
    hips_loose = bvh.forward_kinematics(loose.clip)[:, 0, :3, 3] * walk.scale
    legs = locked.legs
    leg_length = np.mean([leg.leg_length for leg in legs.legs])
    worst = -np.inf
    for leg, intervals in zip(legs.legs, locked.contacts, strict=True):
        joint = legs.take_joint(leg.ankle)
        for first, last in intervals:
            drifts = [np.linalg.norm(w[first:last + 1, joint][:, [0, 2]]
                                     - w[first, joint, [0, 2]], axis=1).max()
                      for w in (source, world)]  # BVH floor axes
            worst = max(worst, (drifts[1] - drifts[0]) / leg.leg_length)
    assert worst <= 0.005
    moved = np.linalg.norm(world[:, 0] - hips_loose, axis=1).max() / leg_length
    assert moved > 0.15 + 0.01
    assert moved <= pelvis_reach.MAX_PELVIS_OFFSET + 1e-9


def _reference_root_offsets(legs, count, radius, cap):
    """``foot_lock._root_offsets`` written plainly, leg by leg on each leg's own frames
    (``legs``: (frames, offsets, weights, reaches) each), every sweep of the projections
    made; and the passes it took (1 to 3)."""
    kernel = 1.0 - np.abs(np.arange(-radius, radius + 1)) / (radius + 1.0)

    def over(shift):
        found = []
        for frames, offset, weight, reach in legs:
            error = offset - weight[:, None] * shift[frames]
            beyond = np.sum(error * error, axis=1) > (reach * (1.0 + 1e-9)) ** 2
            found.append(frames[beyond & (weight > 1e-3)])
        return np.unique(np.concatenate(found))

    shift, passes = np.zeros((count, 3)), 0
    for attempt in range(3):
        need = over(shift)
        if len(need) == 0:
            break
        passes += 1
        moved = shift[need].copy()
        for _ in range(4):
            for frames, offset, weight, reach in legs:
                for row, frame in enumerate(need):
                    at = np.flatnonzero(frames == frame)
                    if len(at) == 0 or weight[at[0]] <= 1e-3:
                        continue
                    error = offset[at[0]] - weight[at[0]] * moved[row]
                    length = np.linalg.norm(error)
                    if length > reach[at[0]]:
                        moved[row] += (length - reach[at[0]]) / (weight[at[0]] * length) * error
        extra = np.zeros((count, 3))
        extra[need] = moved - shift[need]
        if attempt < 2:
            indicator = np.zeros(count)
            indicator[need] = 1.0
            cover = np.maximum(np.convolve(indicator, kernel, mode="same"), 1.0)
            extra = np.stack([np.convolve(extra[:, axis], kernel, mode="same") / cover
                              for axis in range(3)], axis=1)
        shift = shift + extra
        length = np.linalg.norm(shift, axis=1)
        shift *= np.minimum(1.0, cap / np.maximum(length, 1e-300))[:, None]
    return shift, passes


def test_the_root_offsets_over_every_legs_rows_equal_a_plain_reference():
    """The root offsets (``foot_lock._root_offsets``) read every leg's targets as rows
    stacked over legs and frames and project all frames at once, stopping a pass's
    sweeps once one moves nothing: equal (to rounding) to the same passes made leg by
    leg and frame by frame, on targets (two legs over different frames, some not
    weighted) that need all three passes, and on one leg alone."""
    rng = np.random.default_rng(7)
    count, radius = 60, 3
    legs = []
    for frames in (np.arange(5, 50), np.arange(12, 58, 2)):
        offset = rng.normal(size=(len(frames), 3)) * [0.6, 0.6, 0.3] + [0.0, 0.0, -0.8]
        weight = rng.uniform(0.0, 1.0, len(frames))
        weight[::7] = 0.0
        legs.append((frames, offset, weight, rng.uniform(0.85, 1.0, len(frames))))
    for chosen, cap in ((legs, 0.3), (legs, 10.0), (legs[:1], 0.3)):
        expected, passes = _reference_root_offsets(chosen, count, radius, cap)
        got = _root_offsets(_rows(*chosen, count=count), radius, cap)
        np.testing.assert_allclose(got, expected, rtol=0.0, atol=1e-12)
        assert passes == 3
