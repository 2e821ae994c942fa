"""core.take*: a BVH clip fitted, bent, locked and given root motion without Blender (the
batch's core route; tests/blender/test_batch_core.py compares it with the Blender route)."""

from __future__ import annotations

import numpy as np
import pytest

from core import bvh
from core.curves import BezierCurve, NurbsCurve, PolyCurve
from core.sample_clip import make_walk_clip
from core.take import Take, blender_name, stored_curve
from core.take_apply import IN_PLACE, ROOT_MOTION, ApplySettings, apply_take
from core.take_fit import FitSettings, fit_range, fit_section, fit_take


def bent(curve: NurbsCurve, degrees: float = 90.0) -> NurbsCurve:
    points = curve.points.copy()
    middle = len(points) // 2
    angle = np.radians(degrees)
    turn = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0],
                     [0, 0, 1]])
    points[middle + 1:] = (points[middle + 1:] - points[middle]) @ turn.T + points[middle]
    return NurbsCurve(points, order=curve.order, weights=curve.weights)


@pytest.fixture(scope="module")
def walk() -> Take:
    return Take.of(make_walk_clip())


@pytest.fixture(scope="module")
def walk_fit(walk):
    return fit_take(walk, FitSettings())


def world_points(clip: bvh.BvhClip) -> np.ndarray:
    return bvh.forward_kinematics(clip)[..., :3, 3]


def test_blender_names_join_words_and_stop_at_63_bytes():
    assert blender_name("Left Up  Leg") == "Left_Up_Leg"
    assert blender_name("x" * 70) == "x" * 63
    assert blender_name("é" * 40).encode() == ("é" * 31).encode()  # never half a character


def test_a_cut_name_shared_by_two_joints_is_refused():
    clip = make_walk_clip()
    names = list(clip.skeleton.names)
    names[1], names[2] = "a" * 63 + "1", "a" * 63 + "2"
    clip.skeleton.names = names
    with pytest.raises(ValueError, match="one name in Blender"):
        Take.of(clip)


def test_stored_curve_is_float32():
    curve = NurbsCurve(np.array([[0.1, 0.2, 0.0], [1.3, 0.7, 0.0], [2.9, -0.4, 0.0],
                                 [4.1, 0.33, 0.0]]))
    stored = stored_curve(curve)
    assert np.array_equal(stored.points, curve.points.astype(np.float32).astype(float))
    assert not np.array_equal(stored.points, curve.points)


def with_static_root(channels: tuple[str, ...], still: bool = False) -> bvh.BvhClip:
    """The generated walk under a ROOT ``joint_Root`` with ``channels``, all zero (as in
    the Bandai files); ``still``: every channel zero, nothing moves."""
    clip = make_walk_clip()
    skeleton = clip.skeleton
    static = bvh.BvhSkeleton(["joint_Root", *skeleton.names],
                             np.concatenate(([-1], np.where(skeleton.parents < 0, 0,
                                                            skeleton.parents + 1))),
                             np.vstack((np.zeros(3), skeleton.offsets)),
                             [channels, *skeleton.channels],
                             {joint + 1: offset for joint, offset in skeleton.end_sites.items()})
    motion = np.hstack((np.zeros((clip.num_frames, len(channels))), clip.motion))
    return bvh.make_clip(static, np.zeros_like(motion) if still else motion, clip.frame_time)


SIX = bvh.POSITION_CHANNELS + ("Zrotation", "Xrotation", "Yrotation")


def test_the_motion_joint_is_the_topmost_that_moves():
    """A static ROOT with position channels above the moving Hips: the Hips."""
    take = Take.of(with_static_root(SIX), 0.01)
    assert take.names[take.motion_joint()] == "Hips"
    assert Take.of(with_static_root(SIX, still=True), 0.01).motion_joint() is None


def test_a_leading_t_pose_is_left_out_of_the_fit(walk):
    clip = make_walk_clip()
    motion = clip.motion.copy()
    rotations = [c for j in range(clip.skeleton.num_joints)
                 for _axis, c in clip.skeleton.rotation_columns(j)]
    motion[0, rotations] = 0.0
    take = Take.of(bvh.with_motion(clip, motion))
    fitted = fit_take(take, FitSettings())
    assert fitted.fitted.start == 1 and fitted.first_frame == 2
    assert any("T-pose" in note for note in fitted.notes)
    assert fit_take(walk, FitSettings()).fitted.start == 0


def test_the_default_fit_is_auto_judged_by_the_skeletons_leg(walk, walk_fit):
    """As Fit Path: Auto picks the count (the fewest that hug the root), and the fit is
    judged in % of the skeleton's thigh + shin (not the root's height), on the curve as
    Blender stores it; the path file's fit section carries that judgement."""
    skeleton = walk.clip.skeleton
    shin = skeleton.offsets[skeleton.index("LeftFoot")]
    thigh = skeleton.offsets[skeleton.index("LeftLeg")]
    leg = (np.linalg.norm(shin) + np.linalg.norm(thigh)) * walk.scale
    quality = walk_fit.quality
    assert walk_fit.path.method == "AUTO" and quality.method == "AUTO"
    assert not quality.leg_estimated and quality.leg_length == pytest.approx(leg, rel=1e-9)
    assert quality.hugs and quality.control_points == walk_fit.path.control_points
    assert walk_fit.path.control_points <= quality.point_cap
    section = fit_section(walk, walk_fit, FitSettings())
    assert section["method"] == "AUTO" and section["quality"] == quality.as_dict()
    polynomial = fit_take(walk, FitSettings(method="POLYNOMIAL"))
    assert polynomial.quality.method == "POLYNOMIAL" and not polynomial.quality.good


@pytest.mark.parametrize(("wanted", "message"), [((5, 2), "swap them"), ((3, 4), "widen it")])
def test_a_bad_frame_range_is_refused(wanted, message):
    with pytest.raises(ValueError, match=message):
        fit_range(np.arange(1.0, 11.0), wanted, 0)


def test_the_unedited_path_gives_the_clip_back(walk, walk_fit):
    result = apply_take(walk, FitSettings(), walk_fit.curve, ApplySettings())
    gap = np.abs(world_points(result.clip) - world_points(walk.clip)).max()
    assert gap < 1e-6  # file units (cm)


def test_lock_feet_changes_the_legs_and_the_motion_joint_only(walk, walk_fit):
    result = apply_take(walk, FitSettings(), bent(walk_fit.curve), ApplySettings(lock_feet=True))
    legs = result.legs
    allowed = {walk_fit.joint} | {legs.take_joint(j) for leg in legs.legs
                                  for j in (leg.hip, leg.knee, leg.ankle)}
    assert set(result.changes) <= allowed
    skeleton = walk.clip.skeleton
    changed = np.flatnonzero(np.abs(result.clip.motion - walk.clip.motion).max(axis=0) > 1e-9)
    owners = {int(np.searchsorted(skeleton.channel_starts, column, side="right") - 1)
              for column in changed}
    assert owners <= allowed


def test_lock_feet_keeps_planted_feet_still_on_a_bent_path(walk, walk_fit):
    curve = bent(walk_fit.curve)
    loose = apply_take(walk, FitSettings(), curve, ApplySettings(), feet=True)
    locked = apply_take(walk, FitSettings(), curve, ApplySettings(lock_feet=True))
    slides = []
    for result in (loose, locked):
        world = world_points(result.clip) * walk.scale
        legs = locked.legs
        steps = []
        for leg, intervals in zip(legs.legs, locked.contacts, strict=True):
            ankle = world[:, legs.take_joint(leg.ankle), [0, 2]]  # BVH floor axes
            for first, last in intervals:
                steps.append(np.linalg.norm(np.diff(ankle[first:last + 1], axis=0), axis=1))
        slides.append(float(np.concatenate(steps).mean()))
    assert slides[1] < 0.5 * slides[0]
    assert locked.changes and not loose.changes


def test_root_motion_adds_a_floor_root_and_keeps_every_joint(walk, walk_fit):
    curve = bent(walk_fit.curve)
    plain = apply_take(walk, FitSettings(), curve, ApplySettings())
    rooted = apply_take(walk, FitSettings(), curve, ApplySettings(root=ROOT_MOTION))
    clip = rooted.clip
    assert clip.skeleton.names[0] == "root" and clip.skeleton.parents[1] == 0
    assert clip.skeleton.names[1:] == plain.clip.skeleton.names
    reread = bvh.parse_bvh_text(bvh.format_bvh(clip))
    assert reread.skeleton.names == clip.skeleton.names
    world = bvh.forward_kinematics(reread)
    assert np.abs(world[:, 1:, :3, 3] - world_points(plain.clip)).max() < 1e-4
    root = world[:, 0]
    assert np.abs(root[:, 1, 3]).max() < 1e-9  # on the floor (BVH +Y up)
    assert np.abs(root[:, :3, 1] - [0.0, 1.0, 0.0]).max() < 1e-9  # turned about up only
    # it carries the travel: the hips stay within a stride of it
    hips = world[:, 1, :3, 3]
    assert np.ptp(root[:, [0, 2], 3], axis=0).min() > 100.0
    assert np.abs(hips[:, [0, 2]] - root[:, [0, 2], 3]).max() < 30.0


def test_in_place_takes_the_travel_out(walk, walk_fit):
    curve = bent(walk_fit.curve)
    plain = apply_take(walk, FitSettings(), curve, ApplySettings())
    still = apply_take(walk, FitSettings(), curve, ApplySettings(root=IN_PLACE))
    hips = world_points(still.clip)[:, 0]
    assert np.ptp(world_points(plain.clip)[:, 0, [0, 2]], axis=0).min() > 100.0
    assert np.ptp(hips[:, [0, 2]], axis=0).max() < 30.0
    # the pose relative to the hips is the bent clip's
    relative = world_points(still.clip) - hips[:, None]
    plain_relative = world_points(plain.clip) - world_points(plain.clip)[:, :1]
    assert np.allclose(np.linalg.norm(relative, axis=2), np.linalg.norm(plain_relative, axis=2),
                       atol=1e-4)


def test_root_motion_under_a_static_root_moves_that_root(walk_fit):
    take = Take.of(with_static_root(SIX), 0.01)
    fitted = fit_take(take, FitSettings())
    curve = bent(fitted.curve)
    plain = apply_take(take, FitSettings(), curve, ApplySettings())
    rooted = apply_take(take, FitSettings(), curve, ApplySettings(root=ROOT_MOTION))
    assert rooted.clip.skeleton.names[:3] == ["root", "joint_Root", "Hips"]
    world = bvh.forward_kinematics(rooted.clip)[..., 1:, :3, 3]
    assert np.abs(world - world_points(plain.clip)).max() < 1e-4


def test_root_motion_needs_the_root_to_have_six_channels():
    take = Take.of(with_static_root(bvh.POSITION_CHANNELS), 0.01)
    fitted = fit_take(take, FitSettings())
    for root in (ROOT_MOTION, IN_PLACE):
        with pytest.raises(ValueError, match="position and rotation channels"):
            apply_take(take, FitSettings(), fitted.curve, ApplySettings(root=root))


def test_rotations_asked_for_part_of_the_clip_then_all_of_it():
    """Most frames first (the fitted range after a T-pose), then every frame: each call
    gets its own frames (a cache of the first call's frames gave the second too few)."""
    clip = make_walk_clip()
    take = Take.of(clip)
    joint = 1
    first = take.rotations(joint, slice(1, None))
    every = take.rotations(joint)
    few = Take.of(clip).rotations(joint, np.arange(0, clip.num_frames, 16))
    reference = bvh.joint_rotation_matrices(clip, joint)
    assert first.shape == (clip.num_frames - 1, 3, 3) and every.shape == (clip.num_frames, 3, 3)
    assert np.allclose(every, reference, atol=1e-12)
    assert np.allclose(first, reference[1:], atol=1e-12)
    assert np.allclose(few, reference[::16], atol=1e-12)


@pytest.mark.parametrize("curve", [
    PolyCurve(np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]), cyclic=True),
    NurbsCurve(np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 2, 0]]), order=3,
               endpoint=False, cyclic=True),
    NurbsCurve(np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]), order=3, bezier=True),
    BezierCurve(np.array([[0.0, 0, 0], [2, 0, 0]]), np.array([[-1.0, 0, 0], [1, 0, 0]]),
                np.array([[1.0, 0, 0], [3, 0, 0]]), cyclic=True),
], ids=["poly cyclic", "nurbs cyclic", "nurbs bezier knots", "bezier cyclic"])
def test_stored_curve_keeps_the_type_and_flags(curve):
    """The core route binds the curve as Blender stores it: float32 numbers, the same
    type and flags (a drawn Poly or a closed curve from a curve-only path file)."""
    stored = stored_curve(curve)
    assert type(stored) is type(curve)
    for flag in ("cyclic", "endpoint", "bezier", "order"):
        assert getattr(stored, flag, None) == getattr(curve, flag, None)
    u = np.linspace(0.0, 1.0, 9)
    assert np.allclose(stored.evaluate(u, 0)[0], curve.evaluate(u, 0)[0], atol=1e-6)
