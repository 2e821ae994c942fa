"""Curve-only path files: a drawn NURBS, Bezier or Poly curve (open or cyclic) with no
fit section reads with the add-on's fit defaults; bad curves are refused with the file,
the key and what was expected; a property test round-trips any valid curve."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from core import path_json
from core.curves import BezierCurve, NurbsCurve, PolyCurve
from core.path_json import PathFileError

POINTS = [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [2.0, 3.0, 0.0], [0.0, 3.0, 0.5]]


def document(curve: dict, **extra) -> dict:
    return {"format": "mocap-path/1", "space": "world", "up": "Z", "curve": curve, **extra}


def read(tmp_path: Path, data) -> tuple:
    path = tmp_path / "drawn.json"
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path_json.read_path_file(path)


@pytest.mark.parametrize("cyclic", [False, True])
def test_a_poly_curve_only_file_reads_with_the_default_fit(tmp_path, cyclic):
    curve, fit = read(tmp_path, document({"type": "POLY", "points": POINTS, "cyclic": cyclic}))
    assert isinstance(curve, PolyCurve) and curve.cyclic is cyclic
    np.testing.assert_array_equal(curve.points, POINTS)
    assert fit == path_json.DEFAULT_FIT and fit["method"] == "AUTO"
    fit["method"] = "BSPLINE"  # a copy: the next file still gets the defaults
    assert read(tmp_path, document({"type": "POLY", "points": POINTS}))[1]["method"] == "AUTO"


def test_bezier_and_nurbs_curve_only_files_read_cyclic_or_not(tmp_path):
    bezier = {"type": "BEZIER", "cyclic": True, "points": [
        {"co": p, "left": [p[0] - 0.5, p[1], p[2]], "right": [p[0] + 0.5, p[1], p[2]]}
        for p in POINTS]}
    curve, _fit = read(tmp_path, document(bezier))
    assert isinstance(curve, BezierCurve) and curve.cyclic and curve.segment_count == 4
    nurbs = {"type": "NURBS", "order": 3, "endpoint": False, "points": POINTS}
    curve, _fit = read(tmp_path, document(nurbs))
    assert isinstance(curve, NurbsCurve) and not curve.cyclic and curve.order == 3


def test_a_file_with_a_fit_section_keeps_it(tmp_path):
    fit = {"method": "POLYNOMIAL", "degree": 3}
    assert read(tmp_path, document({"type": "POLY", "points": POINTS}, fit=fit))[1] == fit


BAD = {
    "no curve": (document(None) | {"curve": None}, "curve: must be an object"),
    "curve missing": ({"format": "mocap-path/1"}, "no curve section"),
    "unknown type": (document({"type": "SPIRAL", "points": POINTS}),
                     "unknown curve type \"SPIRAL\" (use NURBS, BEZIER, POLY)"),
    "one poly point": (document({"type": "POLY", "points": POINTS[:1]}),
                       "a Poly path needs at least 2 points, got 1"),
    "no poly points": (document({"type": "POLY", "points": []}), "at least 2 points, got 0"),
    "poly pairs": (document({"type": "POLY", "points": [[0, 0], [1, 1]]}),
                   "points must be [x, y, z] triples"),
    "poly NaN": (document({"type": "POLY", "points": [[0, 0, 0], [float("nan"), 0, 0]]}),
                 "point 1: expected finite coordinates"),
    "all at one place": (document({"type": "POLY", "points": [[1, 2, 3]] * 3}),
                         "all its points are at one place [1.0, 2.0, 3.0]: the curve has no "
                         "length"),
    "bezier at one place": (document({"type": "BEZIER", "points": [
        {"co": [0, 0, 0], "left": [0, 0, 0], "right": [0, 0, 0]}] * 2}), "no length"),
    "cyclic string": (document({"type": "POLY", "points": POINTS, "cyclic": "yes"}),
                      "cyclic: expected true or false, got \"yes\""),
    "cyclic number": (document({"type": "NURBS", "points": POINTS, "cyclic": 1}),
                      "cyclic: expected true or false"),
    "bezier string": (document({"type": "NURBS", "points": POINTS, "bezier": "on"}),
                      "bezier: expected true or false"),
    "bezier knots too few": (document({"type": "NURBS", "points": POINTS[:3], "order": 3,
                                       "bezier": True, "cyclic": True, "endpoint": False}),
                             "needs a multiple of 2 points"),
    "fit not an object": (document({"type": "POLY", "points": POINTS}, fit=None),
                          "fit section: expected an object"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_curves_are_refused_naming_the_file_and_the_key(tmp_path, case):
    data, words = BAD[case]
    with pytest.raises(PathFileError) as info:
        read(tmp_path, data)
    assert str(info.value).startswith(str(tmp_path / "drawn.json")), str(info.value)
    assert words in str(info.value), str(info.value)


# --- properties ---------------------------------------------------------------------------

COORDINATE = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)
POINT = st.lists(COORDINATE, min_size=3, max_size=3)


@st.composite
def drawn_curve(draw):
    """Any valid curve of the three kinds, open or cyclic, as the core holds it."""
    kind = draw(st.sampled_from(("POLY", "BEZIER", "NURBS")))
    cyclic = draw(st.booleans())
    points = np.array(draw(st.lists(POINT, min_size=2, max_size=12)))
    if np.ptp(points, axis=0).max() == 0.0:
        points[-1, 0] += 1.0
    if kind == "POLY":
        return PolyCurve(points, cyclic=cyclic)
    if kind == "BEZIER":
        offsets = np.array(draw(st.lists(POINT, min_size=2 * len(points),
                                         max_size=2 * len(points)))) * 1e-3
        return BezierCurve(points, points + offsets[::2], points + offsets[1::2], cyclic)
    order = draw(st.integers(2, min(6, len(points))))
    weights = draw(st.lists(st.floats(0.1, 10.0), min_size=len(points), max_size=len(points)))
    try:
        return NurbsCurve(points, order=order, weights=np.array(weights),
                          endpoint=draw(st.booleans()), cyclic=cyclic,
                          bezier=draw(st.booleans()))
    except ValueError:  # flags Blender draws no curve for (test_follow covers them)
        assume(False)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                   HealthCheck.data_too_large])
@given(drawn_curve())
def test_any_valid_curve_round_trips_through_a_curve_only_file(curve):
    with tempfile.TemporaryDirectory() as folder:
        back, fit = read(Path(folder), document(path_json.curve_to_dict(curve)))
    assert type(back) is type(curve) and back.cyclic == curve.cyclic
    assert getattr(back, "bezier", False) == getattr(curve, "bezier", False)
    assert fit == path_json.DEFAULT_FIT
    u = np.linspace(0.0, 1.0, 17)
    np.testing.assert_array_equal(back.evaluate(u, 1)[0], curve.evaluate(u, 1)[0])
    if curve.cyclic:  # closed: it ends where it starts
        ends = back.evaluate(np.array([0.0, 1.0]), 0)[0]
        np.testing.assert_allclose(ends[0], ends[1], atol=1e-6 * (1 + np.abs(ends).max()))


JUNK = st.recursive(st.none() | st.booleans() | st.integers(-5, 5) | st.floats()
                    | st.sampled_from(["POLY", "BEZIER", "NURBS", "co"]),
                    lambda inner: st.lists(inner, max_size=4)
                    | st.dictionaries(st.sampled_from(["type", "points", "cyclic", "co",
                                                       "left", "right", "order"]),
                                      inner, max_size=4), max_leaves=10)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(curve=JUNK, kind=st.sampled_from(["POLY", "BEZIER", "NURBS"]))
def test_any_curve_section_reads_to_a_usable_curve_or_a_path_file_error(curve, kind):
    if isinstance(curve, dict) and "type" not in curve:
        curve = {**curve, "type": kind}
    with tempfile.TemporaryDirectory() as folder:
        try:
            back, _fit = read(Path(folder), document(curve))
        except PathFileError:
            return
    values = back.evaluate(np.linspace(0.0, 1.0, 9), 1)
    assert all(np.all(np.isfinite(value)) for value in values)
