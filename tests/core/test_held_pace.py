"""PROJECTED progress blends into ARC_LENGTH's through held reversals (``core.held_pace``)."""

import numpy as np

from core.held_pace import paced_through, standing_weights

DISTANCE = np.linspace(0.0, 10.0, 201) + 0.05 * np.sin(np.linspace(0.0, 40.0, 201))
ARC = np.linspace(0.0, 10.0, 201)


def test_without_held_reversals_the_distances_are_kept_bit_for_bit():
    assert np.array_equal(paced_through(DISTANCE, ARC, np.empty((0, 2)), 0.5), DISTANCE)


def test_inside_a_region_the_progress_is_arc_lengths_and_beyond_the_margin_its_own():
    paced = paced_through(DISTANCE, ARC, np.array([[4.0, 5.0]]), 0.5)
    inside = (DISTANCE >= 4.0) & (DISTANCE <= 5.0)
    beyond = (DISTANCE <= 3.5) | (DISTANCE >= 5.5)
    np.testing.assert_allclose(paced[inside], ARC[inside], atol=1e-12)
    assert np.array_equal(paced[beyond], DISTANCE[beyond])
    # eased: no step larger than the larger of the two progressions' plus their gap's
    # share of the margin
    gap = np.abs(DISTANCE - ARC).max()
    step = max(np.abs(np.diff(DISTANCE)).max(), np.abs(np.diff(ARC)).max())
    assert np.abs(np.diff(paced)).max() <= step + 1.5 * gap * step / 0.5


def test_overlapping_eases_blend_as_one_minus_the_product_of_what_each_leaves():
    """Two regions closer than two margins: between them the progress stays nearer the
    arc length than either ease alone would keep it (the gap is not a dip back)."""
    regions = np.array([[3.0, 4.0], [4.6, 5.6]])
    both = paced_through(DISTANCE, ARC, regions, 0.5)
    first = paced_through(DISTANCE, ARC, regions[:1], 0.5)
    second = paced_through(DISTANCE, ARC, regions[1:], 0.5)
    between = (DISTANCE > 4.0) & (DISTANCE < 4.6)
    left = np.abs(both - ARC)[between]
    assert (left <= np.abs(first - ARC)[between] + 1e-12).all()
    assert (left <= np.abs(second - ARC)[between] + 1e-12).all()


def test_a_stretch_stretches_the_progress():
    regions = np.array([[4.0, 5.0]])
    paced = paced_through(DISTANCE, ARC, regions, 0.5)
    np.testing.assert_allclose(paced_through(1.7 * DISTANCE, 1.7 * ARC, 1.7 * regions, 0.85),
                               1.7 * paced, atol=1e-12)


def test_without_stands_the_blend_is_the_same_and_over_a_stand_it_is_the_projection():
    regions = np.array([[4.0, 5.0]])
    paced = paced_through(DISTANCE, ARC, regions, 0.5)
    assert np.array_equal(paced_through(DISTANCE, ARC, regions, 0.5, np.zeros(201)), paced)
    assert np.array_equal(paced_through(DISTANCE, ARC, regions, 0.5, np.ones(201)), DISTANCE)


U = np.linspace(0.0, 1.0, 201)
BREAKPOINTS = np.linspace(0.0, 1.0, 6)  # five knot spans of 0.2 (40 frames)


def test_standing_weights_are_one_over_the_run_and_ease_out_over_a_knot_span():
    weights = standing_weights(U, [(90, 101)], BREAKPOINTS)
    assert np.array_equal(weights[90:101], np.ones(11))
    assert (weights[(U <= U[90] - 0.2) | (U >= U[100] + 0.2)] < 1e-12).all()
    assert (np.diff(weights[50:91]) > 0.0).all() and (np.diff(weights[100:141]) < 0.0).all()
    # smoothstep over 40 frames: its steepest step is 1.5 / 40
    assert np.abs(np.diff(weights)).max() <= 1.5 / 40 + 1e-12


def test_standing_weights_take_the_larger_of_two_runs_and_the_span_at_each_edge():
    breakpoints = np.array([0.0, 0.1, 0.5, 1.0])  # spans 0.1, 0.4, 0.5
    weights = standing_weights(U, [(30, 41), (50, 61)], breakpoints)
    assert np.array_equal(weights, np.maximum(standing_weights(U, [(30, 41)], breakpoints),
                                              standing_weights(U, [(50, 61)], breakpoints)))
    assert (weights[41:50] < 1.0).all() and (weights[41:50] > 0.9).all()  # between: eased
    # the first run's edge at u = 0.15 lies in the span 0.1 .. 0.5: eased over 0.4
    assert (weights[:30] > 0.0).all() and (np.diff(weights[:31]) > 0.0).all()
    # the second run's at u = 0.3 too; the span 0.4 reaches past u = 0.7
    assert (weights[60:140] > 0.0).all() and (weights[141:] < 1e-12).all()
    assert np.array_equal(standing_weights(U, [], breakpoints), np.zeros(201))
