"""The Auto fit: the fewest control points that hug the root, through its start and end.

Bounds (``core.fit_quality.BOUNDS``): closest-point RMS <= 3% and max <= 10% of a leg,
ends within 5% (Auto puts them on the actor exactly). Checked on the generated walk
(straight with a stop, turned 90 degrees, with a leading frame that jumps), on random
wandering tracks (hypothesis) and on every shared clip (skipped without ../shared).
"""

from __future__ import annotations

import warnings
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from core import bvh, skeleton
from core.curves import NurbsCurve
from core.fit import (
    AUTO_EXTRA_POINTS,
    auto_fit,
    auto_point_cap,
    fit_error,
    fit_path,
    fit_through_ends,
)
from core.fit_quality import BOUNDS, mean_leg_length
from core.rotations import quat_from_matrix, yaw_quat
from core.sample_tracks import turned, walk_track, with_leading_jump
from core.track import RootTrack

SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "mocap"
SHARED_CLIPS = sorted(p.name for p in SHARED.glob("*.bvh")) if SHARED.is_dir() else []
JUMP = np.array([1.2, 0.7, 0.0])  # where the leading T-pose frame's root sits, m


@pytest.fixture(scope="module")
def walk():
    return walk_track()


@pytest.fixture(scope="module", params=["stop", "turn", "tpose"])
def generated(request, walk):
    """(name, track, leg, index of the actor's first frame) of a generated walk."""
    track, leg = walk
    if request.param == "turn":
        return request.param, turned(track), leg, 0
    if request.param == "tpose":
        return request.param, with_leading_jump(track, JUMP), leg, 1
    return request.param, track, leg, 0


def closest_distances(track: RootTrack, curve, samples: int = 20001) -> np.ndarray:
    """Horizontal distance of each root position from a dense sampling of the curve:
    the global closest point, independent of the fit's own local projection."""
    dense = curve.evaluate(np.linspace(0.0, 1.0, samples), derivatives=0)[0][:, :2]
    points = track.positions[:, :2]
    best = np.full(len(points), np.inf)
    for chunk in range(0, samples, 2000):  # (frames x 2000) at a time
        gaps = points[:, None, :] - dense[None, chunk:chunk + 2000]
        best = np.minimum(best, np.sqrt((gaps**2).sum(axis=2)).min(axis=1))
    return best


def misses_bounds(track: RootTrack, curve, leg: float) -> bool:
    rms, worst = fit_error(track, curve)
    return rms > BOUNDS.rms * leg or worst > BOUNDS.max * leg


def assert_auto_fit_hugs(track: RootTrack, leg: float, first: int) -> None:
    """Auto's fit hugs the actor's frames, starts and ends on them, with few points."""
    fit = fit_path(track, leg_length=leg)
    actor = track.slice(first, len(track))
    distance = closest_distances(actor, fit.curve)
    assert np.sqrt(np.mean(distance**2)) <= BOUNDS.rms * leg
    assert distance.max() <= BOUNDS.max * leg
    ends = fit.curve.evaluate(np.array([0.0, 1.0]), derivatives=0)[0][:, :2]
    gaps = np.linalg.norm(ends - actor.positions[[0, -1], :2], axis=1)
    assert gaps.max() <= 1e-9 * leg  # on the actor (the bound allows 5%)
    assert fit.control_points <= int(actor.travel() // leg) + AUTO_EXTRA_POINTS
    quality = fit.quality
    assert quality.hugs and quality.good and quality.verdict.startswith("Good fit")
    assert quality.rms == pytest.approx(fit.rms) and quality.max == pytest.approx(fit.max)


def test_auto_hugs_the_generated_walks(generated):
    _name, track, leg, first = generated
    assert_auto_fit_hugs(track, leg, first)


def test_auto_uses_the_fewest_points(generated):
    """One point fewer misses a bound (and so does every count below it)."""
    _name, track, leg, _first = generated
    choice = auto_fit(track, leg)
    assert choice.hugs
    assert not misses_bounds(track.from_motion_start(), choice.curve, leg)
    for count in range(4, choice.control_points):
        assert misses_bounds(track.from_motion_start(), fit_through_ends(track, count), leg)


def test_the_turning_walk_needs_more_points_than_the_straight_one(walk):
    track, leg = walk
    assert auto_fit(turned(track), leg).control_points > auto_fit(track, leg).control_points


def test_auto_fit_passes_through_the_first_and_last_positions(walk):
    """The end control points are the root's first and last ground positions (exactly),
    for NURBS and Bezier paths, on the ground plane and with Follow Height."""
    track, leg = walk
    track = turned(track)
    first, last = track.positions[0], track.positions[-1]
    for curve_type in ("NURBS", "BEZIER"):
        curve = fit_path(track, leg_length=leg, curve_type=curve_type).curve
        ends = curve.evaluate(np.array([0.0, 1.0]), derivatives=0)[0]
        assert np.allclose(ends[:, :2], [first[:2], last[:2]], rtol=0.0, atol=1e-12)
        assert np.allclose(ends[:, 2], 0.0)
    high = fit_path(track, leg_length=leg, follow_height=True, floor_height=0.1).curve
    assert np.allclose(high.points[[0, -1]], [first, last], rtol=0.0, atol=1e-12)


def test_a_given_count_is_fitted_through_the_ends(walk):
    """Auto with Control Points set fits that many, still through the ends (what the path
    file's recorded count reproduces)."""
    track, leg = walk
    picked = fit_path(track, leg_length=leg)
    again = fit_path(track, control_points=picked.control_points, leg_length=leg)
    assert np.array_equal(again.curve.points, picked.curve.points)
    seven = fit_path(track, control_points=7, leg_length=leg).curve
    assert len(seven.points) == 7
    assert np.allclose(seven.points[[0, -1], :2], track.positions[[0, -1], :2], atol=1e-12)


def test_a_leading_frame_that_jumps_is_not_the_start(walk):
    """A T-pose frame with a root position of its own is left out: the path starts where
    the actor does, and the quality measures the gap from there."""
    track, leg = walk
    jumped = with_leading_jump(track, JUMP)
    assert jumped.motion_start() == 1 and track.motion_start() == 0
    fit = fit_path(jumped, leg_length=leg)
    assert np.allclose(fit.curve.points[0, :2], track.positions[0, :2], atol=1e-12)
    assert fit.quality.start_gap <= 1e-9 * leg
    # the old cubic is measured from the actor's start too: its gap is the cubic's own
    cubic = fit_path(jumped, method="POLYNOMIAL", leg_length=leg)
    start = cubic.curve.evaluate(np.array([0.0]), derivatives=0)[0][0, :2]
    assert cubic.quality.start_gap == pytest.approx(np.linalg.norm(start - track.positions[0, :2]))


def test_a_tpose_frame_at_the_start_position_is_kept():
    """The CMU T-pose frame sits where frame 1 does (only its rotation jumps): nothing
    jumps, nothing is left out. A standing start followed by a walk keeps frame 0 too."""
    count = 120
    x = np.concatenate((np.zeros(40), np.linspace(0.0, 3.0, count - 40)))
    positions = np.stack((x, np.zeros(count), np.full(count, 0.9)), axis=1)
    headings = np.zeros(count)
    headings[0] = 1.0  # a turned first frame at the same position
    track = RootTrack(np.arange(count), positions, yaw_quat(headings))
    assert track.motion_start() == 0
    positions[0, 0] -= 0.01  # a small first step, no bigger than the walk's
    assert RootTrack(np.arange(count), positions, yaw_quat(headings)).motion_start() == 0


def test_the_verdict_names_a_poor_fit_and_what_to_try(walk):
    track, leg = walk
    cubic = fit_path(turned(track), method="POLYNOMIAL", leg_length=leg).quality
    assert not cubic.hugs and not cubic.good
    assert cubic.verdict.startswith("Poor abstraction of the motion")
    assert "ends" in cubic.verdict and "Try the Auto fit" in cubic.verdict
    figures = cubic.as_dict()
    assert figures["rms_pct_leg"] == pytest.approx(100 * cubic.rms / leg, abs=1e-3)
    assert figures["start_gap_pct_leg"] > 100 * BOUNDS.end_gap
    assert figures["verdict"] == cubic.verdict and figures["leg_length"] == leg


def test_auto_at_its_cap_says_so_and_how_many_points_would_do(walk):
    """A clip that wanders more than its travel allows for: the cap's fit, a poor verdict
    that names the count that would hug (Auto with that many points does)."""
    track, leg = walk
    t = track.time_parameter
    zigzag = track.positions.copy()
    zigzag[:, 0] += 0.3 * leg * np.sin(2 * np.pi * 9 * t)  # nine side steps, little travel
    wandering = RootTrack(track.frames, zigzag, track.rotations)
    fit = fit_path(wandering, leg_length=leg)
    quality = fit.quality
    assert fit.control_points == quality.point_cap == auto_point_cap(wandering, leg)
    assert not quality.hugs and "Poor abstraction" in quality.verdict
    assert quality.points_needed > quality.point_cap
    assert f"Set Control Points to {quality.points_needed}" in quality.verdict
    more = fit_path(wandering, control_points=quality.points_needed, leg_length=leg)
    assert more.quality.hugs


def test_a_motion_in_place_is_called_so(walk):
    track, leg = walk
    still = track.positions.copy()
    still[:, :2] = track.positions[:, :2] * 0.05  # 5% of the walk's travel
    fit = fit_path(RootTrack(track.frames, still, track.rotations), leg_length=leg)
    assert fit.quality.hugs and fit.quality.in_place and not fit.quality.good
    assert "a path says little about this motion" in fit.quality.verdict


def test_without_a_leg_auto_measures_by_the_root_height(walk):
    track, _leg = walk
    fit = fit_path(track)
    height = float(np.median(track.positions[:, 2]))
    assert fit.quality.leg_estimated and fit.quality.leg_length == pytest.approx(height)
    with pytest.raises(ValueError, match="not above the floor"):
        fit_path(track, floor_height=2.0)
    with pytest.raises(ValueError, match="leg length must be positive"):
        fit_path(track, leg_length=-1.0)


@st.composite
def wandering_tracks(draw):
    """Smooth random walks on the floor: a few random way-points, pauses included."""
    count = draw(st.integers(60, 400))
    points = np.array(draw(st.lists(
        st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0)), min_size=2, max_size=7)))
    assume(np.linalg.norm(np.diff(points, axis=0), axis=1).min() > 0.3)  # the root travels
    hold = np.array(draw(st.lists(st.floats(0.0, 1.0), min_size=len(points),
                                  max_size=len(points))))
    # time per segment, then a hold at each way-point: stop-and-go
    knots = np.cumsum(np.concatenate(([0.0], np.ravel(np.stack(
        (np.ones(len(points) - 1), hold[1:]), axis=1)))))
    way = np.repeat(points, 2, axis=0)[1:]
    u = np.linspace(0.0, knots[-1], count)
    x = np.interp(u, knots, way[:, 0])
    y = np.interp(u, knots, way[:, 1])
    smooth = np.ones(7) / 7
    x = np.convolve(np.pad(x, 3, mode="edge"), smooth, mode="valid")
    y = np.convolve(np.pad(y, 3, mode="edge"), smooth, mode="valid")
    positions = np.stack((x, y, np.full(count, 0.93)), axis=1)
    return RootTrack(np.arange(count), positions, yaw_quat(np.zeros(count)))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(wandering_tracks())
def test_auto_is_the_fewest_points_that_hug_or_says_it_cannot(track):
    leg = 0.85
    choice = auto_fit(track, leg)
    moving = track.from_motion_start()
    assert np.allclose(choice.curve.points[[0, -1], :2], moving.positions[[0, -1], :2],
                       atol=1e-12)
    assert choice.control_points <= choice.cap <= int(moving.travel() // leg) + 6
    if choice.hugs:
        assert not misses_bounds(moving, choice.curve, leg)
    else:
        assert choice.control_points == choice.cap
    for count in range(4, choice.control_points):
        assert misses_bounds(moving, fit_through_ends(track, count), leg)


# --- the shared clips ------------------------------------------------------------------------


@cache
def shared_track(name: str) -> tuple[RootTrack, float]:
    """A shared clip's motion joint (Z up, BVH units) without its leading T-pose frames
    (as the add-on and the bench read it), and its mean leg length in the same units."""
    clip = bvh.parse_bvh(SHARED / name)
    skel, basis = bvh.from_bvh(clip)
    drop = bvh.leading_tpose_frames(clip)
    top = bvh.bvh_object_matrix(1.0)
    world = skeleton.forward_kinematics(skel, basis[drop:], top)
    motion = bvh.motion_joint(clip)
    track = RootTrack(np.arange(len(world), dtype=float), world[:, motion, :3, 3],
                      quat_from_matrix(world[:, motion, :3, :3]))
    sample = world[:: max(1, len(world) // 64)]
    return track, mean_leg_length(skel, motion, skeleton.rest_pose(skel, top), sample)


@pytest.mark.shared
@pytest.mark.parametrize("name", SHARED_CLIPS or ["(no shared clips)"])
def test_auto_on_the_shared_clips(name, shared_clip):
    """Every shared clip: Auto hugs it with the fewest points, or it wanders more than its
    cap allows and the verdict says so (and names a count that would hug, if any)."""
    shared_clip(name)  # skips without ../shared/mocap
    track, leg = shared_track(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fit = fit_path(track, leg_length=leg)
    quality = fit.quality
    ends = fit.curve.evaluate(np.array([0.0, 1.0]), derivatives=0)[0][:, :2]
    assert np.allclose(ends, track.positions[[0, -1], :2], rtol=0.0, atol=1e-9 * leg)
    if quality.hugs:
        distance = closest_distances(track, fit.curve)
        assert np.sqrt(np.mean(distance**2)) <= BOUNDS.rms * leg
        assert distance.max() <= BOUNDS.max * leg
    else:
        assert fit.control_points == quality.point_cap
        assert quality.verdict.startswith("Poor abstraction") and not quality.good
        if quality.points_needed:
            needed = fit_through_ends(track, quality.points_needed)
            assert not misses_bounds(track, needed, leg)
    if fit.control_points > 4:
        fewer = fit_through_ends(track, fit.control_points - 1)
        assert misses_bounds(track, fewer, leg)


@pytest.mark.shared
def test_auto_hugs_most_shared_clips(shared_mocap_dir):
    """The cap binds only where the motion wanders far more than it travels (of the ten
    clips, the 30 s dance that winds round a 2.7 x 1.6 m floor)."""
    hugged = []
    for name in SHARED_CLIPS:
        track, leg = shared_track(name)
        hugged.append(auto_fit(track, leg).hugs)
    assert sum(hugged) >= len(SHARED_CLIPS) - 1


def test_nurbs_of_the_fit_is_what_blender_draws(walk):
    """The Auto path is a plain clamped uniform NURBS (Blender's Endpoint on)."""
    track, leg = walk
    curve = fit_path(track, leg_length=leg).curve
    assert isinstance(curve, NurbsCurve) and curve.endpoint and not curve.is_rational
