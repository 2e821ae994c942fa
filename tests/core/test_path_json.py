"""The path-file reader refuses every bad value (naming the file, the key and what was
expected) and lets nothing else out: hand-picked cases and a property-based fuzz test."""

from __future__ import annotations

import copy
import json
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core import path_json
from core.curves import BezierCurve, NurbsCurve
from core.path_json import PathFileError

GOOD = {
    "format": "mocap-path/1", "space": "world", "up": "Z",
    "curve": {"type": "NURBS", "order": 4, "endpoint": True,
              "points": [[0.0, 0.0, 0.0], [1.0, 0.2, 0.0], [2.0, -0.1, 0.0], [3.0, 0.0, 0.0],
                         [4.0, 0.3, 0.0]],
              "weights": [1.0, 1.0, 1.0, 1.0, 1.0]},
    "fit": {"degree": 3, "control_points": 5, "order": 4, "method": "POLYNOMIAL",
            "curve": "NURBS", "frames": [1, 189], "bone": "Hips", "follow_height": False,
            "scale": 0.01, "progress": "PROJECTED", "rms": 0.011, "max": 0.023},
}


def read(tmp_path: Path, text: str):
    path = tmp_path / "p.json"
    path.write_text(text)
    return path_json.read_path_file(path)


def edited(section: str, key: str, value) -> str:
    document = copy.deepcopy(GOOD)
    document[section][key] = value
    return json.dumps(document)  # NaN and Infinity as JSON's NaN / Infinity


def scaled_points(factor: float) -> str:
    document = copy.deepcopy(GOOD)
    document["curve"]["points"] = [[c * factor for c in p] for p in GOOD["curve"]["points"]]
    return json.dumps(document)


BAD = {
    # name: (file text, words the message must hold)
    "frames one number": (edited("fit", "frames", [1]), "frames: expected [first, last]"),
    "frames fraction": (edited("fit", "frames", [1.5, 100]), "frames"),
    "frames reversed": (edited("fit", "frames", [100, 10]), "first < last"),
    "frames true": (edited("fit", "frames", [True, 100]), "frames"),
    "scale NaN": (edited("fit", "scale", math.nan), "scale"),
    "scale Infinity": (edited("fit", "scale", math.inf), "scale"),
    "scale 1e300": (edited("fit", "scale", 1e300), "scale"),
    "scale negative": (edited("fit", "scale", -0.01), "scale"),
    "scale text": (edited("fit", "scale", "0.01"), "expected a number, got"),
    "follow_height no": (edited("fit", "follow_height", "no"), "follow_height: expected true"),
    "follow_height 1": (edited("fit", "follow_height", 1), "follow_height"),
    "degree true": (edited("fit", "degree", True), "degree: expected a whole number"),
    "degree 3.7": (edited("fit", "degree", 3.7), "degree: expected a whole number 1 to 12"),
    "degree 3.0": (edited("fit", "degree", 3.0), "degree"),
    "control_points 65": (edited("fit", "control_points", 65), "control_points"),
    "order true": (edited("fit", "order", True), "order"),
    "method unknown": (edited("fit", "method", "SPLINE"), "method: expected one of"),
    "bone number": (edited("fit", "bone", 3), "bone"),
    "rms NaN": (edited("fit", "rms", math.nan), "rms"),
    "curve order true": (edited("curve", "order", True), "order"),
    "curve order 3.7": (edited("curve", "order", 3.7), "order"),
    "endpoint text": (edited("curve", "endpoint", "yes"), "endpoint"),
    "points x1e10": (scaled_points(1e10), "point 1"),
    "point NaN": (edited("curve", "points", [[math.nan, 0, 0]] * 5), "point 0"),
    "point true": (edited("curve", "points", [[True, 0, 0]] * 5), "triples of numbers"),
    "point pair": (edited("curve", "points", [[0, 0]] * 5), "triples"),
    "weight NaN": (edited("curve", "weights", [1, 1, math.nan, 1, 1]), "weights: 2"),
    "weight zero": (edited("curve", "weights", [1, 1, 0, 1, 1]), "weights: 2"),
    "weights short": (edited("curve", "weights", [1, 1]), "one number per point"),
    "too many points": (edited("curve", "points", [[0.0, 0.0, 0.0]] * 100_001), "at most"),
    "nested 100000 deep": ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    "integer of 5000 digits": (json.dumps(GOOD).replace('"degree": 3', '"degree": ' + "9" * 5000),
                               "JSON"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_values_are_refused_naming_file_and_key(case: str, tmp_path: Path) -> None:
    text, words = BAD[case]
    with pytest.raises(PathFileError) as info:
        read(tmp_path, text)
    assert str(info.value).startswith(str(tmp_path / "p.json")), str(info.value)
    assert words in str(info.value), str(info.value)


def test_a_good_file_reads_back() -> None:
    with tempfile.TemporaryDirectory() as folder:
        curve, fit = read(Path(folder), json.dumps(GOOD))
    assert isinstance(curve, NurbsCurve) and curve.order == 4
    np.testing.assert_array_equal(curve.points, GOOD["curve"]["points"])
    assert fit == GOOD["fit"]


# --- fuzz -------------------------------------------------------------------------------------

JSON_LEAVES = (st.none() | st.booleans() | st.integers() | st.integers(-10**30, 10**30)
               | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=8)
               | st.sampled_from(["NURBS", "BEZIER", "POLYNOMIAL", "Hips", "world", "Z"]))
JSON_VALUES = st.recursive(JSON_LEAVES, lambda inner: st.lists(inner, max_size=4)
                           | st.dictionaries(st.text(max_size=6) | st.sampled_from(
                               ["co", "left", "right", "points", "type", "order"]), inner,
                               max_size=4), max_leaves=12)


@st.composite
def mangled_document(draw) -> str:
    """GOOD (or its Bezier twin) with one to three values replaced anywhere in the tree."""
    document = copy.deepcopy(GOOD)
    if draw(st.booleans()):
        document["curve"] = {"type": "BEZIER", "points": [
            {"co": [float(i), 0.0, 0.0], "left": [i - 0.3, 0.0, 0.0], "right": [i + 0.3, 0, 0]}
            for i in range(3)]}
    for _ in range(draw(st.integers(1, 3))):
        parent, key = None, None
        node = document
        while isinstance(node, (dict, list)) and node and draw(st.integers(0, 3)):
            keys = list(node) if isinstance(node, dict) else list(range(len(node)))
            parent, key = node, draw(st.sampled_from(keys))
            node = node[key]
        value = draw(JSON_VALUES)
        if parent is None:
            document = value
        else:
            parent[key] = value
    return json.dumps(document)


def assert_sane(curve, fit) -> None:
    if isinstance(curve, BezierCurve):
        arrays = (curve.co, curve.left, curve.right)
    else:
        arrays = (curve.points,)
        assert np.all((curve.weights >= path_json.MIN_WEIGHT)
                      & (curve.weights <= path_json.MAX_WEIGHT))
    for array in arrays:
        assert np.all(np.abs(array) <= path_json.MAX_COORDINATE)  # NaN fails this too
    for key, (low, high) in path_json.FIT_RANGES.items():
        value = fit.get(key)
        assert value is None or (type(value) is int and low <= value <= high)
    assert isinstance(fit.get("follow_height", False), bool)
    scale = fit.get("scale", 0.0)
    assert scale is None or 0.0 <= scale <= path_json.MAX_SCALE
    frames = fit.get("frames")
    assert frames is None or (len(frames) == 2 and all(type(f) is int for f in frames))
    u = np.linspace(0.0, 1.0, 11)
    assert np.all(np.isfinite(curve.evaluate(u, 1)[0]))


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(mangled_document(), st.text(max_size=200),
                 JSON_VALUES.map(lambda value: json.dumps(value))))
def test_fuzz_any_file_reads_to_sane_data_or_raises_path_file_error(text: str) -> None:
    with tempfile.TemporaryDirectory() as folder:
        try:
            curve, fit = read(Path(folder), text)
        except PathFileError:
            return
    assert_sane(curve, fit)
