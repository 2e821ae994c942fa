"""PROJECTED progress blends into ARC_LENGTH's through held reversals (``core.held_pace``)."""

import numpy as np

from core.held_pace import paced_through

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
