"""core.cycle: lead-in, N chained loops, lead-out; seams blended without a pop; the root's
ground transform carried over; contacts merged so each plant is one contact."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core import bvh
from core.contacts import ContactOptions, intervals_of, mask_of
from core.cycle import (
    SEAM_STEP_SHARE,
    build_cycle,
    chained_bases,
    frame_plan,
    merge_contacts,
    quat_power,
    step_powers,
)
from core.loop import evaluate_window, find_loop, ground_transform
from core.motion import Motion
from core.rotations import quat_multiply, quat_normalize
from core.sample_clip import make_walk
from core.skeleton import forward_kinematics


@pytest.fixture(scope="module")
def walk():
    motion = Motion.from_bvh(make_walk(walk_seconds=4.0).clip, 0.01)
    return motion, find_loop(motion)


def largest_moves(world: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """Each joint's largest one-frame move (J,)."""
    return np.linalg.norm(np.diff(world[:, joints][:, :, :3, 3], axis=0), axis=2).max(axis=0)


def test_one_loop_is_the_source(walk) -> None:
    motion, loop = walk
    built = build_cycle(motion, loop, 1)
    assert len(built.seams) == 0
    np.testing.assert_allclose(built.motion.basis, motion.basis, atol=1e-12)
    for mine, theirs in zip(built.motion.contacts, motion.contacts):
        np.testing.assert_array_equal(mine, theirs)


@pytest.mark.parametrize("count", [0, 2, 5])
def test_lead_in_loops_and_lead_out(walk, count) -> None:
    motion, loop = walk
    period = loop.stop - loop.start
    source, steps = frame_plan(len(motion), loop, count)
    expected = np.concatenate((np.arange(loop.start),
                               np.tile(np.arange(loop.start, loop.stop), count),
                               np.arange(loop.stop, len(motion))))
    np.testing.assert_array_equal(source, expected)
    assert len(source) == len(motion) + (count - 1) * period
    assert steps[0] == 0 and steps[-1] == count - 1
    built = build_cycle(motion, loop, count)
    assert len(built.motion) == len(source)
    assert len(built.seams) == max(count - 1, 1 if count == 0 else 0)


def test_the_root_is_chained_and_continuous(walk) -> None:
    motion, loop = walk
    count = 4
    built = build_cycle(motion, loop, count)
    world = built.motion.world[:, motion.motion_joint]
    source = motion.world[:, motion.motion_joint]
    frames = built.source_frames.astype(int)
    moved = step_powers(loop.transform, built.steps) @ source[frames]
    blend = int(round(0.15 * motion.fps))
    near = np.zeros(len(frames), dtype=bool)
    for seam in built.seams:
        near[max(seam - blend, 0):seam + blend] = True
    # away from the seams: exactly the source moved by T^k (heights kept)
    np.testing.assert_allclose(world[~near], moved[~near], atol=1e-9)
    np.testing.assert_allclose(world[:, 2, 3], source[frames, 2, 3] + (world - moved)[:, 2, 3],
                               atol=1e-12)
    # each copy one step further: after the loops the lead-out is T^(count-1) of the source
    lead_out = built.motion.world[-1, motion.motion_joint]
    expected = step_powers(loop.transform, np.array([count - 1]))[0] @ source[-1]
    np.testing.assert_allclose(lead_out, expected, atol=1e-9)
    # continuous through the seams: no root step larger than the source's largest
    steps = np.linalg.norm(np.diff(world[:, :3, 3], axis=0), axis=1)
    assert steps.max() <= 1.02 * np.linalg.norm(np.diff(source[:, :3, 3], axis=0), axis=1).max()


def test_a_bad_seam_is_spread_without_a_pop(walk) -> None:
    """A window five frames longer than a stride has a seam that jumps: concatenated,
    the seam moves the joints further in one frame than the source ever does; blended,
    no joint moves more than 1.35x its largest source move."""
    motion, loop = walk
    bad = evaluate_window(motion, loop.start, loop.stop + 5)
    assert bad.pose_error_pct > 3.0 * loop.pose_error_pct
    count = 3
    joints = motion.body_joints
    source = largest_moves(motion.world, joints)
    frames, steps = frame_plan(len(motion), bad, count)
    raw = forward_kinematics(motion.skeleton, chained_bases(motion, frames, steps, bad.transform),
                             motion.object_matrix)
    assert np.max(largest_moves(raw, joints) / source) > 1.35
    built = build_cycle(motion, bad, count)
    assert np.max(largest_moves(built.motion.world, joints) / source) <= 1.35


def test_a_seam_blend_widens_with_the_mismatch(walk) -> None:
    """Dropping a window five frames longer than a stride joins poses far apart (the
    arms most, against their own small moves): the blend widens until no joint moves
    more in a frame than ``1 + SEAM_STEP_SHARE`` times its largest source move (to the
    blend's curvature), where the fixed 0.15 s blend stepped 1.29x."""
    motion, loop = walk
    bad = evaluate_window(motion, loop.start, loop.stop + 5)
    joints = motion.body_joints
    source = largest_moves(motion.world, joints)
    built = build_cycle(motion, bad, 0)
    ratio = largest_moves(built.motion.world, joints) / source
    assert np.max(ratio) <= 1.0 + SEAM_STEP_SHARE + 0.02
    # a seam that matches keeps the short blend: away from it, the source exactly
    good = build_cycle(motion, loop, 0)
    blend = int(round(0.15 * motion.fps))
    seam = int(good.seams[0])
    far = np.r_[0:max(seam - blend, 0), seam + blend:len(good.motion)]
    frames = good.source_frames.astype(int)
    np.testing.assert_allclose(good.motion.basis[far], chained_bases(
        motion, frames[far], good.steps[far], loop.transform), atol=1e-9)


def test_contacts_are_one_plant_across_each_seam(walk) -> None:
    motion, loop = walk
    count = 4
    built = build_cycle(motion, loop, count)
    for leg, (source, merged) in enumerate(zip(motion.contacts, built.motion.contacts)):
        masks = built.motion.contact_masks()[leg]
        for seam in built.seams:
            if masks[seam - 1] and masks[seam]:  # planted across the seam: one contact
                covering = (merged[:, 0] <= seam - 1) & (merged[:, 1] >= seam)
                assert covering.sum() == 1
        # each extra loop adds one landing of each leg, nothing more
        assert len(merged) == len(source) + (count - 1) * loop.cycles
    shortest = int(round(ContactOptions().min_duration * motion.fps))
    for merged in built.motion.contacts:
        lengths = merged[:, 1] - merged[:, 0] + 1
        assert lengths.min() >= shortest


@pytest.mark.parametrize("gap, joined", [(2, True), (4, False)])
def test_a_seam_that_cuts_off_a_contact_fragment_merges_it(walk, gap, joined) -> None:
    """A foot that leaves ``gap`` frames before the loop's end but is still down on its
    first frame: after the seam it touches down for one frame. Built, that frame joins
    the contact before it (a short gap) or goes (a long one): never a one-frame plant."""
    motion, loop = walk
    a, b = loop.start, loop.stop
    odd = np.array([[a - 10, a], [b - 12, b - 1 - gap], [b + 5, b + 15]])
    clip = Motion(motion.skeleton, motion.basis, motion.object_matrix, motion.motion_joint,
                  motion.fps, motion.legs, (odd,) + motion.contacts[1:], motion.world)
    built = build_cycle(clip, loop, 3)
    contacts = built.motion.contacts[0]
    seam = int(built.seams[0])
    assert np.all(contacts[:, 1] - contacts[:, 0] >= 1)  # no one-frame contact
    covering = (contacts[:, 0] <= seam) & (contacts[:, 1] >= seam)
    assert covering.sum() == (1 if joined else 0)
    if joined:
        assert contacts[covering][0].tolist() == [seam - 12, seam]  # copy 0 is the source


def test_fragments_a_seam_cuts_off_join_their_contact_or_go() -> None:
    fps, count, seam, blend = 30.0, 60, 30, 5
    runs = np.array([[10, 27], [30, 32], [45, 46], [50, 55]])
    merged = merge_contacts(mask_of(runs, count)[None], np.array([seam]), blend, fps)[0]
    # the 3-frame fragment after the seam joins the contact that left 2 frames before;
    # the 2-frame run far from the seam is the source's own and stays
    np.testing.assert_array_equal(merged, [[10, 32], [45, 46], [50, 55]])
    lone = merge_contacts(mask_of(np.array([[31, 31]]), count)[None], np.array([seam]), blend,
                          fps)[0]
    assert len(lone) == 0  # a fragment with nothing to join goes
    untouched = merge_contacts(mask_of(runs, count)[None], np.zeros(0, dtype=int), blend, fps)[0]
    np.testing.assert_array_equal(untouched, intervals_of(mask_of(runs, count)))


@settings(max_examples=40, deadline=None)
@given(turn=st.floats(-3.0, 3.0), x=st.floats(-5.0, 5.0), y=st.floats(-5.0, 5.0),
       p=st.integers(-6, 6), q=st.integers(-6, 6))
def test_step_powers_compose(turn, x, y, p, q) -> None:
    step = ground_transform(turn, np.zeros(2), np.array([x, y]))
    a, b, both = step_powers(step, np.array([p, q, p + q]))
    np.testing.assert_allclose(a @ b, both, atol=1e-9 * (1 + abs(x) + abs(y)) * 12)
    assert np.allclose(both[:3, :3], ground_transform(turn * (p + q), np.zeros(2),
                                                      np.zeros(2))[:3, :3], atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(q=st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
           lambda v: np.linalg.norm(v) > 0.1),
       a=st.floats(-2.0, 2.0), b=st.floats(-2.0, 2.0))
def test_quaternion_powers_add(q, a, b) -> None:
    q = quat_normalize(np.array(q))
    product = quat_multiply(quat_power(q, np.array(a)), quat_power(q, np.array(b)))
    total = quat_power(q, np.array(a + b))
    assert min(np.abs(product - total).max(), np.abs(product + total).max()) < 1e-9
    one = quat_power(q, np.array(1.0))
    assert min(np.abs(one - q).max(), np.abs(one + q).max()) < 1e-12


@pytest.mark.shared
def test_a_shared_walk_cycles_without_pops(shared_clip) -> None:
    clip = bvh.parse_bvh(shared_clip("bandai2_walk_normal_001_straight"))
    motion = Motion.from_bvh(clip, 0.01)
    loop = find_loop(motion)
    built = build_cycle(motion, loop, 6)
    joints = motion.body_joints
    ratio = largest_moves(built.motion.world, joints) / largest_moves(motion.world, joints)
    assert ratio.max() <= 1.05
    for source, merged in zip(motion.contacts, built.motion.contacts):
        assert len(merged) == len(source) + 5 * loop.cycles
