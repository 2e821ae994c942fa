"""The batch's documents built from plain numbers (``core.report_document``,
``core.fit_section``): what both routes, Blender's and the core's, write."""

from __future__ import annotations

import numpy as np
import pytest

from core.fit_quality import FitQuality
from core.fit_section import apply_line, fit_line, fit_section
from core.report_document import (
    REPORT_FORMAT,
    foot_contacts,
    horizontal_travel,
    nominal_fps,
    report_document,
)


@pytest.mark.parametrize(("frame_time", "expected"), [
    (0.0333333, 30), (0.033333, 30), (0.0083333, 120), (0.008333, 120), (0.04, 25),
    (0.004167, 240), (0.01667, 60), (1001 / 30000, 29.97), (0.0333667, 29.97),
    (1001 / 60000, 59.94), (0.0123, 81.301), (0.0083, 120.482),
])
def test_report_frame_rate_is_the_rate_people_name(frame_time, expected):
    """A frame time written to 5-7 digits stands for a whole-number or NTSC rate; one that
    stands for none is given as it is, to 3 decimals."""
    rate = nominal_fps(frame_time)
    assert rate == expected and isinstance(rate, int) == isinstance(expected, int)


def _quality(**changes) -> FitQuality:
    values = {"method": "AUTO", "control_points": 6, "rms": 0.01, "max": 0.02,
              "start_gap": 0.0, "end_gap": 0.0, "leg_length": 0.9, "travel": 9.0,
              "point_cap": 16}
    values.update(changes)
    return FitQuality(**values)


def test_report_lists_contacts_once_and_slides_per_frame_and_second():
    slide = {"steps": 10, "mean": 0.002, "max": 0.004, "mean_pct": 0.2, "max_pct": 0.4,
             "max_drift": 0.01, "max_drift_pct": 1.1, "skating_ratio": 0.1,
             "skate_threshold": 0.005, "not_kept": 1.0}
    contacts = {"LeftFoot": foot_contacts([(3.0, 12.0), (40, 52)], 0.9)}
    document = report_document(
        frames=100, frame_time=0.033333, motion_bone="Hips", fitted_frames=(2, 100),
        progress="PROJECTED", orientation="HEADING", fit_rms=0.01, fit_max=0.02,
        quality=_quality().as_dict(), path_length=(5.0, 6.0),
        root_travel=(5.1, 6.1), timings={"fit": 0.123456}, contacts=contacts,
        slides={"source": {"LeftFoot": slide}, "unlocked": {"LeftFoot": slide}}, fps=30.0)
    assert document["format"] == REPORT_FORMAT and document["fps"] == 30
    assert document["fps_exact"] == pytest.approx(1 / 0.033333)
    assert document["contacts"]["LeftFoot"] == {
        "intervals": [[3, 12], [40, 52]], "frame_count": 23, "leg_length": 0.9}
    figures = document["feet"]["unlocked"]["LeftFoot"]["slide"]
    assert "not_kept" not in figures
    assert figures["mean_per_s"] == pytest.approx(0.06) and figures["max_per_s"] == 0.12
    assert document["fit"]["quality"]["verdict"].startswith("Good fit")
    assert document["timings_s"] == {"fit": 0.1235}
    assert document["fitted_frames"] == [2.0, 100.0]


def test_horizontal_travel_ignores_height():
    positions = np.array([[0.0, 0.0, 1.0], [3.0, 4.0, 5.0], [3.0, 4.0, 0.0]])
    assert horizontal_travel(positions) == pytest.approx(5.0)


def test_fit_section_holds_the_settings_and_the_quality():
    section = fit_section(degree=3, control_points=7, order=5, method="AUTO", curve="BEZIER",
                          frames=(2.0, 90.0), bone="Hips", follow_height=False, scale=0.01,
                          progress="PROJECTED", rms=0.01, max_error=0.02, quality=_quality())
    assert section["order"] == 4  # a Bezier path is cubic
    assert section["frames"] == [2, 90] and isinstance(section["frames"][0], int)
    assert section["quality"]["control_points"] == 6 and section["max"] == 0.02


def test_lines_add_the_verdict_only_to_a_poor_fit():
    good, poor = _quality(), _quality(method="POLYNOMIAL", start_gap=0.3)
    assert fit_line(good).endswith("6 control points (auto)")
    assert fit_line(poor).endswith(poor.verdict) and "Try the Auto fit" in fit_line(poor)
    assert apply_line(5.0, 6.0, 100, good).startswith("path 5.00 m -> 6.00 m, 100 frames")
    assert apply_line(5.0, 6.0, 100, poor).endswith(poor.verdict)
