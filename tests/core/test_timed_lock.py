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


def _assert_same_plan(got: foot_lock.FootLockPlan, expected: foot_lock.FootLockPlan) -> None:
    """Every array of every leg's plan equal (to rounding: the poses come by other products)."""
    assert got.frame_count == expected.frame_count and got.joints == expected.joints
    for a, b in zip(got.legs, expected.legs, strict=True):
        for field in dataclasses.fields(foot_lock.LegPlan):
            x, y = getattr(a, field.name), getattr(b, field.name)
            if field.name == "leg":
                assert x is y
            elif field.name == "source":
                for name in ("ankle", "rotation", "toe", "path", "held"):
                    u, v = getattr(x, name), getattr(y, name)
                    assert (u is None) == (v is None), name
                    if u is not None:
                        np.testing.assert_allclose(u, v, rtol=0, atol=1e-12, err_msg=name)
            else:
                np.testing.assert_allclose(x, y, rtol=0, atol=1e-12, err_msg=field.name)


def _turned(path: np.ndarray, angle: float) -> np.ndarray:
    """Path frames (N, 4) turned ``angle`` radians about the vertical more each frame."""
    half = 0.5 * angle * np.arange(len(path))
    turn = np.stack((np.cos(half), 0 * half, 0 * half, np.sin(half)), axis=1)
    w1, v1 = turn[:, :1], turn[:, 1:]
    w2, v2 = path[:, :1], path[:, 1:]
    return np.concatenate((w1 * w2 - np.sum(v1 * v2, 1, keepdims=True),
                           w1 * v2 + w2 * v1 + np.cross(v1, v2)), axis=1)


def test_replanned_is_the_plan_of_the_other_poses(timed_walk):
    """``foot_lock.replanned``: a plan put on other poses and path frames of the same
    frames (a drag step's stretched travel) is the plan made afresh on them."""
    timed, world, own_path, *_ = timed_walk
    plan = timed_lock.timed_plan(timed, world, own_path)
    stretched = dataclasses.replace(timed, travel_scale=1.04 * timed.travel_scale,
                                    played=None, times=timed.times.copy())
    other_world = stretched.played_joints(timed_lock.leg_joints(timed.built.legs))[1]
    other_path = _turned(own_path, 1e-3)
    fresh = timed_lock.timed_plan(stretched, other_world, other_path)
    legs = timed.built.legs
    poses = {j: other_world[:, j] for leg in legs for j in (leg.ankle, leg.toe) if j is not None}
    got = foot_lock.replanned(plan, poses, other_path)
    _assert_same_plan(got, fresh)
    assert not np.allclose(got.legs[0].contact_roll, plan.legs[0].contact_roll)  # it moved
    # the same path frames (a drag step stretches the travel alone): their anchors kept
    kept = foot_lock.replanned(plan, poses, own_path.copy())
    _assert_same_plan(kept, timed_lock.timed_plan(stretched, other_world, own_path))
    assert kept.legs[0].source_path_middle is plan.legs[0].source_path_middle
    with pytest.raises(ValueError, match="source_path"):
        foot_lock.replanned(plan, poses, other_path[1:])


def _window_lock(window: foot_lock.LockWindow, basis: np.ndarray, path: np.ndarray,
                 key: int, start: int) -> np.ndarray:
    """The bases (J, 4, 4) ``window`` (renumbered from ``start``) locks on ``key``."""
    changes = foot_lock.lock_window_changes(window, basis, path)
    shown = basis[key - start].copy()
    for joint, (frames, values) in changes.items():
        at = np.flatnonzero(frames == key - start)
        if len(at):
            shown[joint] = values[at[0]]
    return shown


def test_a_kept_key_window_locks_as_a_fresh_one_after_the_stretch_or_times_change(
        timed_walk):
    """``key_window`` keeps what does not depend on the travel's stretch (a Length: Curve
    drag's steps): a timing of the same build and times stretched further gets the same
    window, and its lock is the one planned afresh on the stretched motion (no pose of
    the earlier stretch kept); other times (another frame count) get their own window."""
    timed, world, own_path, bent, bent_path = timed_walk
    contact = timed.contacts[0][len(timed.contacts[0]) // 2]
    key = int(contact.mean())
    joints = timed_lock.leg_joints(timed.built.legs)

    def fresh_and_kept(timing, path):
        _kept, start, stop = timed_lock.window_frames(timing, key, key)
        span = slice(start, stop + 1)
        played = timing.played_joints(joints, np.arange(start, stop + 1))[1]
        fresh = timed_lock.timed_window(timing, key, key, played, path[span])
        window = timed_lock.key_window(timing, key, key)
        assert (window.start, window.stop) == (start, stop)
        kept = timed_lock.key_window_lock(timing, window, path[span])
        assert (kept.first, kept.last) == (key - start, key - start)
        _assert_same_plan(kept.plan, fresh.plan)
        local = foot_lock.LockWindow(fresh.plan, 0, key - start, key - start)
        expected = _window_lock(local, bent[span], bent_path[span], key, start)
        got = _window_lock(kept, bent[span], bent_path[span], key, start)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
        assert not np.allclose(got, bent[key])  # a real lock
        return window, kept

    first, first_lock = fresh_and_kept(timed, own_path)
    stretched = dataclasses.replace(timed, travel_scale=1.05 * timed.travel_scale,
                                    played=None, times=timed.times.copy())
    again, again_lock = fresh_and_kept(stretched, _turned(own_path, 1e-3))
    assert again is first  # kept: the same build and times
    assert not np.allclose(again_lock.plan.legs[0].contact_roll,
                           first_lock.plan.legs[0].contact_roll)  # yet planned on its poses
    later = np.minimum(timed.times + 0.5, len(timed.built) - 1.0)
    other, _ = fresh_and_kept(dataclasses.replace(timed, times=later, played=None),
                              own_path)
    assert other is not first


def test_a_window_spans_the_holds_that_reach_its_frame_and_locks_every_frame_exactly(
        timed_walk):
    """The window takes a contact as far as its own hold and blend reach (the held runs
    the whole plan finds), not the longest hold: a smaller span, and every frame's lock
    from its own window is still the whole plan's."""
    timed, world, own_path, bent, bent_path = timed_walk
    whole = timed_lock.timed_plan(timed, world, own_path)
    locked, _ = foot_lock.lock_feet(whole, bent, bent_path)
    blend = whole.blend_frames
    tight, longest = [], []
    for key in range(0, len(timed), 3):
        _kept, start, stop = timed_lock.window_frames(timed, key, key)
        tight.append(stop - start + 1)
        _, wide_start, wide_stop = foot_lock.window_span(timed.contacts, len(timed), blend,
                                                         key, key)
        longest.append(wide_stop - wide_start + 1)
        assert wide_start <= start and stop <= wide_stop
        span = slice(start, stop + 1)
        window = timed_lock.timed_window(timed, key, key, world[span], own_path[span])
        local = foot_lock.LockWindow(window.plan, 0, key - start, key - start)
        got = _window_lock(local, bent[span], bent_path[span], key, start)
        np.testing.assert_allclose(got, locked[key], rtol=0, atol=1e-9, err_msg=f"frame {key}")
    assert np.mean(np.less(tight, longest)) > 0.25  # a share of the frames' windows...
    assert np.sum(tight) < 0.95 * np.sum(longest)  # ...are smaller
