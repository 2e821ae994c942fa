"""The closest-point projection (``core.progress.project_onto_curve``) and the ground
evaluation it runs on (``core.curves.evaluate_ground``): bit for bit the numbers of the
plain formulas they replace (every frame iterated to the end, whole-curve evaluation
sliced, sums of ``axis=1``), on every curve kind; and the frames that cannot move any
more leave the iteration."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.curves import BezierCurve, NurbsCurve, PolyCurve, evaluate_ground, nurbs_to_bezier
from core.progress import project_onto_curve

RNG = np.random.default_rng(11)


def reference_projection(curve, positions, u_guess, window, iterations=10):
    """``project_onto_curve`` as it was: every frame iterated until all have converged."""
    positions = np.asarray(positions, dtype=float)
    low = np.clip(u_guess - window, 0.0, 1.0)
    high = np.clip(u_guess + window, 0.0, 1.0)
    u = np.clip(np.asarray(u_guess, dtype=float), 0.0, 1.0)
    point = curve.evaluate(u, derivatives=0)[0]
    best_distance = np.sum((point[:, :2] - positions[:, :2]) ** 2, axis=1)
    trust = np.full(len(u), 0.25 * window)
    for _ in range(iterations):
        point, first, second = curve.evaluate(u, derivatives=2)
        offset = (point - positions)[:, :2]
        gradient = np.sum(offset * first[:, :2], axis=1)
        speed_squared = np.sum(first[:, :2] ** 2, axis=1)
        hessian = speed_squared + np.sum(offset * second[:, :2], axis=1)
        hessian = np.maximum(hessian, 0.1 * speed_squared)
        step = np.where(hessian > 0.0, gradient / np.where(hessian > 0.0, hessian, 1.0), 0.0)
        candidate = np.clip(u - np.clip(step, -trust, trust), low, high)
        if np.abs(candidate - u).max(initial=0.0) < 1e-12:
            break
        moved = curve.evaluate(candidate, derivatives=0)[0]
        candidate_distance = np.sum((moved[:, :2] - positions[:, :2]) ** 2, axis=1)
        better = candidate_distance < best_distance
        u = np.where(better, candidate, u)
        best_distance = np.where(better, candidate_distance, best_distance)
        trust = np.where(better, np.minimum(2.0 * trust, window), 0.25 * trust)
    return u


def wandering_walk(count):
    """Root positions of a wandering 20 m walk with sway, and its normalized times."""
    t = np.linspace(0.0, 1.0, count)
    positions = np.stack((20.0 * t, 3.0 * np.sin(3 * np.pi * t) + 0.05 * np.sin(90 * t),
                          0.9 + 0.02 * np.sin(150 * t)), axis=1)
    return positions, t


def curves_of_every_kind():
    points = np.stack((np.linspace(0.0, 20.0, 12), 3.0 * np.sin(np.linspace(0, 3 * np.pi, 12)),
                       np.zeros(12)), axis=1)
    nurbs = NurbsCurve(points, order=4)
    yield "nurbs", nurbs
    yield "order 3", NurbsCurve(points, order=3)
    yield "rational", NurbsCurve(points, order=4, weights=RNG.uniform(0.5, 2.0, 12))
    yield "unclamped", NurbsCurve(points, order=4, endpoint=False)
    yield "cyclic", NurbsCurve(points, order=4, cyclic=True)
    yield "bezier", nurbs_to_bezier(nurbs)
    yield "poly", PolyCurve(points)
    yield "hairpin", NurbsCurve(np.array([[0, 0, 0], [10, 0, 0], [10, 2, 0], [0, 2, 0],
                                          [0, 4, 0], [10, 4, 0.5]], float), order=4)


@pytest.mark.parametrize("name, curve", list(curves_of_every_kind()))
@pytest.mark.parametrize("iterations", [1, 3, 10, 25])
def test_projection_equals_the_plain_iteration(name, curve, iterations):
    positions, u_time = wandering_walk(1500)
    for window in (0.02, 2.0 / max(len(curve.breakpoints()) - 1, 1), 0.5):
        fast = project_onto_curve(curve, positions, u_time, window, iterations)
        plain = reference_projection(curve, positions, u_time, window, iterations)
        assert np.array_equal(fast, plain), (name, window)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), count=st.integers(1, 300),
       iterations=st.integers(1, 12), window=st.floats(1e-3, 1.0))
def test_projection_equals_the_plain_iteration_on_random_curves(seed, count, iterations,
                                                                window):
    rng = np.random.default_rng(seed)
    points = np.cumsum(rng.normal(size=(rng.integers(4, 20), 3)), axis=0)
    curve = NurbsCurve(points, order=int(rng.integers(2, 7)) if len(points) >= 6 else 4)
    positions = curve.evaluate(rng.random(count), 0)[0] + rng.normal(scale=0.5,
                                                                      size=(count, 3))
    u_guess = np.sort(rng.random(count))
    fast = project_onto_curve(curve, positions, u_guess, window, iterations)
    assert np.array_equal(fast, reference_projection(curve, positions, u_guess, window,
                                                     iterations))


class CountingCurve(NurbsCurve):
    """A NURBS that counts the parameters it is evaluated at (a subclass: evaluated whole)."""

    def evaluate(self, u, derivatives=1):
        self.counts.append(len(u))
        return super().evaluate(u, derivatives)


def test_frames_that_cannot_move_leave_the_iteration():
    positions, u_time = wandering_walk(2000)
    points = np.stack((np.linspace(0.0, 20.0, 10), 3.0 * np.sin(np.linspace(0, 3 * np.pi, 10)),
                       np.zeros(10)), axis=1)
    curve = CountingCurve(points, order=4)
    object.__setattr__(curve, "counts", [])
    u = project_onto_curve(curve, positions, u_time, 0.2)
    assert np.array_equal(u, reference_projection(NurbsCurve(points, order=4), positions,
                                                  u_time, 0.2))
    # the first evaluations see every frame; once converged, the iteration sees none
    assert curve.counts[0] == curve.counts[1] == len(u_time)
    assert len(curve.counts) == 21  # ten Newton steps (never all within 1e-12 at once)
    assert curve.counts[-1] < 0.01 * len(u_time)


@pytest.mark.parametrize("name, curve", list(curves_of_every_kind()))
@pytest.mark.parametrize("derivatives", [0, 1, 2])
def test_ground_evaluation_is_the_whole_evaluation_sliced(name, curve, derivatives):
    u = np.concatenate((RNG.random(400), [0.0, 1.0]))
    ground = evaluate_ground(curve, u, derivatives)
    whole = curve.evaluate(u, derivatives)
    assert len(ground) == derivatives + 1
    for mine, theirs in zip(ground, whole, strict=True):
        assert mine.shape == (len(u), 2)
        assert np.array_equal(mine, theirs[:, :2]), name


def test_ground_evaluation_of_a_bezier_built_by_hand():
    co = RNG.normal(size=(4, 3))
    curve = BezierCurve(co, co - 0.3, co + 0.3, cyclic=True)
    u = RNG.random(100)
    assert np.array_equal(evaluate_ground(curve, u, 2)[2], curve.evaluate(u, 2)[2][:, :2])
