"""Lock Feet on a timed motion (``core.timed_lock``): a window of frames is planned on
its own frames and locks as the whole timed plan does there."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from core import foot_lock, timed_lock
from core.arc_length import ArcLengthTable
from core.curves import NurbsCurve
from core.loop import loop_candidates
from core.motion import Motion
from core.sample_clip import make_walk
from core.solve import bind, solve
from core.timing import CURVE, fit_timing
from tests.core.test_timing import fit


@pytest.fixture(scope="module")
def timed_walk():
    """The generated walk timed (loops added) to a curve 1.6x its path, bound to its own
    fitted path and solved onto that path with its second half turned 90 degrees:
    (timed, its world, its own path frames, the bent basis, the bent path frames)."""
    motion = Motion.from_bvh(make_walk(walk_seconds=6.0).clip, 0.01)
    target = 1.6 * ArcLengthTable.for_curve(fit(motion.root_track())).length
    timed = fit_timing(motion, target, length=CURVE, candidates=loop_candidates(motion))
    played = timed.motion
    track = played.root_track()
    path = fit(track)
    binding = bind(track, path, "PROJECTED", fps=motion.fps)
    points = path.points.copy()
    pivot = len(points) // 2
    turn = np.array([[0.0, 1.0], [-1.0, 0.0]])  # (x, y) @ turn: a quarter turn left
    points[pivot + 1:, :2] = points[pivot, :2] + (points[pivot + 1:, :2] - points[pivot, :2]) @ turn
    solved = solve(binding, NurbsCurve(points, order=path.order))
    bent = foot_lock.with_root_motion(played.skeleton, played.basis, played.motion_joint,
                                      solved.positions, solved.rotations,
                                      played.object_matrix)
    own_path = solve(binding, path).frame_rotations
    return timed, played.world, own_path, bent, solved.frame_rotations


def test_the_timed_walk_loops_and_has_contacts(timed_walk):
    timed = timed_walk[0]
    assert timed.count >= 1 and all(len(c) >= 4 for c in timed.contacts)


def test_a_window_planned_alone_locks_as_the_whole_plan(timed_walk):
    """The window of a frame, planned from its span of frames alone (what a drag step
    plays), gives that frame the whole timed plan's lock: in a contact, between two,
    near both ends."""
    timed, world, own_path, bent, bent_path = timed_walk
    whole = timed_lock.timed_plan(timed, world, own_path)
    locked, _ = foot_lock.lock_feet(whole, bent, bent_path)
    count = len(timed)
    contact = timed.contacts[0][len(timed.contacts[0]) // 2]
    keys = {0, 3, int(contact[0]), int(contact.mean()), int(contact[1]) + 2, count // 2,
            count - 4, count - 1}
    moved = 0
    for key in sorted(keys):
        _kept, start, stop = timed_lock.window_frames(timed, key, key)
        span = slice(start, stop + 1)
        assert stop - start + 1 < count  # a part of the frames, not all
        window = timed_lock.timed_window(timed, key, key, world[span], own_path[span])
        local = foot_lock.LockWindow(window.plan, 0, key - start, key - start)
        changes = foot_lock.lock_window_changes(local, bent[span], bent_path[span])
        shown = bent[key].copy()
        for joint, (frames, values) in changes.items():
            at = np.flatnonzero(frames == key - start)
            if len(at):
                shown[joint] = values[at[0]]
        np.testing.assert_allclose(shown, locked[key], atol=1e-9, err_msg=f"frame {key}")
        moved += not np.allclose(locked[key], bent[key])
    assert moved >= 3  # the lock changed those frames: the test compares real locks


def test_the_plan_takes_held_frames_and_hinges_as_given(timed_walk):
    """``plan_foot_lock``'s ``held`` and ``hinges``: given as it computes them, the same
    plan; the timed plan's come from the build, so they do not depend on the warp."""
    timed, world, own_path, *_ = timed_walk
    built = timed.built
    default = foot_lock.plan_foot_lock(built.skeleton, built.legs, world, own_path,
                                       timed.contacts, fps=built.fps,
                                       motion_joint=built.motion_joint)
    blend = default.blend_frames
    held = [foot_lock.hold_mask(leg.intervals, foot_lock.near_ground(
        leg.source.ankle, leg.source.toe, leg.leg.leg_length), blend) for leg in default.legs]
    given = foot_lock.plan_foot_lock(built.skeleton, built.legs, world, own_path,
                                     timed.contacts, fps=built.fps,
                                     motion_joint=built.motion_joint, held=held,
                                     hinges=[leg.hinge for leg in default.legs])
    for a, b in zip(default.legs, given.legs, strict=True):
        np.testing.assert_array_equal(a.source.held, b.source.held)
        np.testing.assert_array_equal(a.hinge, b.hinge)
        np.testing.assert_array_equal(a.frames, b.frames)
    held_timed, hinges = timed_lock.held_frames(timed)
    lows, build_hinges = timed_lock.build_ground(built)
    assert hinges is build_hinges and len(held_timed) == len(lows) == len(built.legs)
    assert all(mask.shape == (len(timed),) and mask.any() for mask in held_timed)


def test_held_frames_are_kept_per_build_and_times(timed_walk):
    """Another timing of the same build playing the same times (a drag step whose
    stretch moved but not its frame count) is given the held frames already found; other
    times get their own, as found afresh."""
    timed = timed_walk[0]
    held, _ = timed_lock.held_frames(timed)
    stretched = dataclasses.replace(timed, travel_scale=1.01 * timed.travel_scale,
                                    played=None, times=timed.times.copy())
    assert timed_lock.held_frames(stretched)[0] is held
    later = np.minimum(timed.times + 0.5, len(timed.built) - 1.0)
    other = dataclasses.replace(timed, times=later, played=None)
    other_held = timed_lock.held_frames(other)[0]
    assert other_held is not held
    lows, _ = timed_lock.build_ground(timed.built)
    nearest = np.clip(np.rint(later).astype(np.int64), 0, len(timed.built) - 1)
    blend = foot_lock.default_blend_frames(timed.built.fps)
    for mask, intervals, low in zip(other_held, other.contacts, lows, strict=True):
        np.testing.assert_array_equal(mask, foot_lock.hold_mask(intervals, low[nearest],
                                                                blend))
