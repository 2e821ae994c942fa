"""core.timing_path: the add-on's timed solve in numbers (the fit it measures and binds
a timed motion by, the motion joint's arrays, marks stretched with the curve)."""

from __future__ import annotations

import numpy as np
import pytest

from core.arc_length import ArcLengthTable
from core.curves import PolyCurve
from core.length import path_distances
from core.loop import loop_candidates
from core.motion import Motion
from core.sample_clip import make_walk_clip
from core.solve import bind, solve
from core.timing import CLIP, CURVE, Mark, closest_distances, fit_timing
from core.timing_path import (
    closed_walk,
    lap_distance,
    motion_joint_arrays,
    stretched_distances,
    timing_fit,
    timing_points,
)


@pytest.fixture(scope="module")
def walk() -> Motion:
    return Motion.from_bvh(make_walk_clip(), 0.01)


def test_motion_joint_arrays_give_back_the_basis(walk):
    top = np.eye(4)
    top[:3, 3] = (1.0, -2.0, 0.5)
    moved = Motion.from_basis(walk.skeleton, walk.basis, top, walk.motion_joint, walk.fps,
                              walk.legs, walk.contacts)
    world, from_object = motion_joint_arrays(moved)
    np.testing.assert_allclose(world, moved.world[:, moved.motion_joint])
    basis = from_object @ np.linalg.inv(top) @ world
    np.testing.assert_allclose(basis, moved.basis[:, moved.motion_joint], atol=1e-9)


def test_timing_points_grow_with_travel_and_time(walk):
    track = walk.root_track()
    points = timing_points(track, walk.leg_length, walk.fps)
    assert points >= 16
    longer = type(track)(np.arange(3 * len(track), dtype=float),
                         np.concatenate([track.positions + (k * 10.0, 0.0, 0.0)
                                         for k in range(3)]),
                         np.concatenate([track.rotations] * 3))
    assert timing_points(longer, walk.leg_length, walk.fps) > points


def test_stretched_distances_keep_their_share_of_the_curve():
    np.testing.assert_allclose(stretched_distances([1.0, 2.5], 5.0, 7.5), [1.5, 3.75])
    np.testing.assert_allclose(stretched_distances([1.0], 0.0, 7.5), [1.0])  # never measured


def test_a_timed_motion_bound_to_its_timing_fit_ends_at_the_curve_end(walk):
    """The add-on's route: fit_timing measured by the timing fit, the result bound to its
    own fitted path and solved on a curve twice the clip's: the root ends there."""
    fit = timing_fit(walk.leg_length, walk.fps)
    source_curve = fit(walk.root_track())
    length = 2.0 * ArcLengthTable.for_curve(source_curve).length
    timed = fit_timing(walk, length, length=CURVE, candidates=loop_candidates(walk),
                       distances=closest_distances(fit))
    assert len(timed.motion) > 1.5 * len(walk)
    world, _ = motion_joint_arrays(timed.motion)
    track = timed.motion.root_track()
    own = fit(track)
    assert abs(ArcLengthTable.for_curve(own).length - length) < 0.05 * length
    points = source_curve.points.copy()
    start = points[0].copy()
    points[:, :2] = start[:2] + 2.0 * (points[:, :2] - start[:2])
    target = type(source_curve)(points, order=source_curve.order,
                                weights=source_curve.weights)
    solved = solve(bind(track, own, "PROJECTED", fps=walk.fps), target)
    end = target.evaluate(np.ones(1), 0)[0][0]
    source_gap = np.linalg.norm(walk.root_track().positions[-1, :2]
                                - source_curve.evaluate(np.ones(1), 0)[0][0][:2])
    gap = np.linalg.norm(solved.positions[-1, :2] - end[:2])
    assert gap <= source_gap + 0.25 * walk.leg_length
    np.testing.assert_allclose(world[:, :3, 3], track.positions)


RING = np.array([[0.0, 0, 0], [2, 0, 0], [2, 2, 0], [0, 2, 0]])


def test_a_closed_curve_is_walked_round_at_the_clips_pace_to_the_end_frame(walk):
    """Length: Curve on a closed curve: the distance the clip walks at its own pace from
    its first frame to the end (an end mark's, else the scene's), an end mark added."""
    ring = PolyCurve(RING, cyclic=True)
    pace = path_distances(walk.root_track(), walk.fps)[-1] / (len(walk) - 1)
    assert lap_distance(walk, 300) == pytest.approx(300 * pace)
    distance, marks, last = closed_walk(walk, ring, CURVE, [Mark(1.0, 50)], 1, 401)
    assert last == 401 and distance == pytest.approx(400 * pace)
    assert marks[0] == Mark(1.0, 50) and marks[-1].is_end and marks[-1].frame == 401
    distance, marks, last = closed_walk(walk, ring, CURVE, [Mark.end(201)], 1, 401)
    assert last == 201 and len(marks) == 1 and distance == pytest.approx(200 * pace)
    assert closed_walk(walk, PolyCurve(RING), CURVE, [], 1, 401) is None  # open: its end
    assert closed_walk(walk, ring, CLIP, [], 1, 401) is None  # the clip's own distance
    with pytest.raises(ValueError, match="end frame"):
        closed_walk(walk, ring, CURVE, [], 10, 11)
