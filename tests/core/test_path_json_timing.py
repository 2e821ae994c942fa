"""The path file's timing keys (``core.path_json.validate_timing``)."""

from __future__ import annotations

import pytest

from core.path_json import PathFileError, validate_timing


def test_marks_length_and_speed_are_read():
    timing = validate_timing({"timing": [{"distance": 2.5, "frame": 80},
                                         {"distance": "end", "frame": 160.0}],
                              "length": "Curve", "speed": 1.1}, "p.json")
    assert timing == {"marks": [(2.5, 80), (None, 160)], "length": "curve", "speed": 1.1}
    assert validate_timing({}, "p.json") == {"marks": None, "length": None, "speed": None}


@pytest.mark.parametrize("document, words", [
    ({"timing": {"distance": 1, "frame": 2}}, "timing: expected a list"),
    ({"timing": [{"distance": 1}]}, "timing mark 1: expected"),
    ({"timing": [{"distance": -0.5, "frame": 2}]}, "distance: expected metres"),
    ({"timing": [{"distance": True, "frame": 2}]}, "distance: expected metres"),
    ({"timing": [{"distance": 1, "frame": 2.5}]}, "frame: expected a whole scene frame"),
    ({"timing": [{"distance": 1, "frame": "7"}]}, "frame: expected a whole scene frame"),
    ({"length": "loop"}, 'length: expected "clip" or "curve"'),
    ({"speed": 0}, "speed: expected a number above 0"),
    ({"speed": float("inf")}, "speed: expected a number above 0"),
])
def test_bad_timing_is_refused_with_the_key(document, words):
    with pytest.raises(PathFileError, match="^p.json: ") as caught:
        validate_timing(document, "p.json")
    assert words in str(caught.value)
