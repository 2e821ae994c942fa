"""The BVH reader refuses every value outside a sane range, and nothing else gets out.

Hand-picked bad values (each refused with the file, the line and what was expected), and
a property-based fuzz test: any text, or a valid file with tokens and lines mangled,
either parses to finite data within the reader's ranges or raises ``BvhError``.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core import bvh
from core.bvh import BvhError
from tests.core.bvh_texts import SMALL, with_line

ZERO_FRAMES = "\n".join(SMALL.split("\n")[:16] + ["Frames: 0", "Frame Time: .0333333", ""])
TWO_LEGS = SMALL.replace("\t}\n}\n", "\t}\n\tJOINT Leg\n\t{\n\t\tOFFSET 0 -10 0\n"
                         "\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n\t\tEnd Site\n\t\t{\n"
                         "\t\t\tOFFSET 0 -10 0\n\t\t}\n\t}\n}\n", 1)

BAD_VALUES = {
    # name: (text, line, words in the message)
    "zero frames": (ZERO_FRAMES, 17, "at least one frame"),
    "frame time 1e-300": (with_line(18, "Frame Time: 1e-300"), 18, "out of range"),
    "frame time 1e300": (with_line(18, "Frame Time: 1e300"), 18, "out of range"),
    "frame time 5 s": (with_line(18, "Frame Time: 5"), 18, "seconds"),
    "offset 1e200": (with_line(8, "\t\tOFFSET 0 1e200 0"), 8, "OFFSET 0 1e200 0 is out of range"),
    "end site offset 1e200": (with_line(12, "\t\t\tOFFSET 1e200 0 0"), 12, "out of range"),
    "value 1e300": (with_line(20, "1 10 0 0 0 0 1e300 0 0"), 20, "value 1e300 is out of range"),
    "value -1e7": (with_line(21, "-1e7 10 0 0 0 0 0 0 0"), 21, "out of range"),
    "duplicate joint name": (TWO_LEGS, 15, "'Leg' is used twice (first at line 6)"),
}


@pytest.mark.parametrize("case", sorted(BAD_VALUES))
def test_bad_values_are_refused_with_file_line_and_expectation(case: str) -> None:
    text, line, words = BAD_VALUES[case]
    with pytest.raises(BvhError) as info:
        bvh.parse_bvh_text(text, "walk.bvh")
    assert info.value.line == line, str(info.value)
    assert str(info.value).startswith(f"walk.bvh:{line}: "), str(info.value)
    assert words in str(info.value)


def test_values_at_the_limits_pass() -> None:
    edges = with_line(18, f"Frame Time: {bvh.MIN_FRAME_TIME}")
    edges = edges.replace("2 10 0 0 0 0 20 0 0", f"2 10 0 0 0 0 {bvh.MAX_ABS_VALUE:g} 0 0")
    clip = bvh.parse_bvh_text(edges, "edges.bvh")
    assert clip.frame_time == bvh.MIN_FRAME_TIME
    assert clip.motion.max() == bvh.MAX_ABS_VALUE


def test_bom_and_latin1_files_parse(tmp_path: Path) -> None:
    (tmp_path / "bom.bvh").write_bytes(b"\xef\xbb\xbf" + SMALL.encode())
    (tmp_path / "latin.bvh").write_bytes(SMALL.replace("Leg", "Bein\xe9").encode("latin-1"))
    assert bvh.parse_bvh(tmp_path / "bom.bvh").skeleton.names == ["Hips", "Leg"]
    latin = bvh.parse_bvh(tmp_path / "latin.bvh")
    assert latin.skeleton.names == ["Hips", "Bein\xe9"] and latin.encoding == "latin-1"


# --- fuzz -------------------------------------------------------------------------------------

NASTY_TOKENS = ["nan", "-inf", "inf", "1e400", "1e200", "-1e7", "1e-300", "0", "-0", "3",
                "99999999999999999999", "1.5", "", "{", "}", "ROOT", "JOINT", "End", "Site",
                "OFFSET", "CHANNELS", "MOTION", "Frames:", "Frame", "Time:", "Xrotation",
                "Xposition", "\ufeff", "\x00", "é", "Hips", "Leg"]


@st.composite
def mangled_bvh(draw) -> str:
    """SMALL with a few tokens replaced, lines deleted or doubled, line ends changed."""
    lines = [line.split(" ") for line in SMALL.split("\n")]
    for _ in range(draw(st.integers(1, 4))):
        row = draw(st.integers(0, len(lines) - 1))
        action = draw(st.sampled_from(["replace", "delete", "double", "append"]))
        if action == "replace" and lines[row]:
            column = draw(st.integers(0, len(lines[row]) - 1))
            lines[row][column] = draw(st.sampled_from(NASTY_TOKENS) | st.text(max_size=6))
        elif action == "delete" and len(lines) > 1:
            del lines[row]
        elif action == "double":
            lines.insert(row, list(lines[row]))
        else:
            lines[row].append(draw(st.sampled_from(NASTY_TOKENS)))
    newline = draw(st.sampled_from(["\n", "\r\n", "\r"]))
    return newline.join(" ".join(line) for line in lines)


def assert_sane(clip: bvh.BvhClip) -> None:
    """What a parsed clip promises: finite data in the reader's ranges, unique names."""
    skeleton = clip.skeleton
    assert clip.num_frames >= 1
    assert bvh.MIN_FRAME_TIME <= clip.frame_time <= bvh.MAX_FRAME_TIME
    for values in (clip.motion, skeleton.offsets, *skeleton.end_sites.values()):
        assert np.all(np.abs(values) <= bvh.MAX_ABS_VALUE)  # NaN fails this too
    assert len(set(skeleton.names)) == skeleton.num_joints
    assert clip.motion.shape == (clip.num_frames, skeleton.num_channels)


FUZZ = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FUZZ
@given(st.one_of(mangled_bvh(), st.text(max_size=300)))
def test_fuzz_text_parses_to_sane_data_or_raises_bvh_error(text: str) -> None:
    try:
        clip = bvh.parse_bvh_text(text, "fuzz.bvh")
    except BvhError:
        return
    assert_sane(clip)


@FUZZ
@given(st.one_of(mangled_bvh().map(lambda text: text.encode("utf-8", "surrogatepass")),
                 st.binary(max_size=200),
                 mangled_bvh().map(lambda text: b"\xef\xbb\xbf" + text.encode("utf-8")
                                   .replace(b"Leg", b"B\xe9in"))))
def test_fuzz_bytes_parse_to_sane_data_or_raise_bvh_error(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "fuzz.bvh"
        path.write_bytes(data)
        try:
            clip = bvh.parse_bvh(path)
        except BvhError:
            return
    assert_sane(clip)
