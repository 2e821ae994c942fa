"""core.bvh_numbers: the bulk reader and writer give exactly what the line-by-line code
gives (the exact reader ``core.bvh._parse_exact`` and Python's own % formatting)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core import bvh, bvh_numbers
from tests.core.test_bvh import CLIPS, clip_path

HEADER = """HIERARCHY
ROOT Hips
{
\tOFFSET 0.0 0.0 0.0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Leg
\t{
\t\tOFFSET 0.0 -1.0 0.0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0.0 -1.0 0.0
\t\t}
\t}
}
MOTION
"""
COLUMNS = 9


def same_clip(a: bvh.BvhClip, b: bvh.BvhClip) -> None:
    """Every field equal; the motion bit for bit (signs of zero included)."""
    assert a.motion.shape == b.motion.shape
    assert a.motion.tobytes() == b.motion.tobytes()
    for name in ("frame_time", "frame_time_text", "hierarchy_text", "newline",
                 "motion_header_text", "line_suffix", "number_format", "column_formats",
                 "final_newline", "source"):
        assert getattr(a, name) == getattr(b, name), name
    assert a.skeleton.names == b.skeleton.names
    assert a.skeleton.channels == b.skeleton.channels
    assert np.array_equal(a.skeleton.offsets, b.skeleton.offsets)


def reference_text(value: float, fmt: str) -> str:
    """The line-by-line writer's rule, written out: ``fmt`` (a "~" trimming trailing
    zeros to one decimal), or "%.6f" trimmed to ``fmt``'s decimals when that text would
    not read back as ``value``."""
    if fmt.endswith("~"):
        text = fmt[:-1] % value
        if "." in text and "e" not in text:
            text = text.rstrip("0")
            text += "0" if text.endswith(".") else ""
    else:
        text = fmt % value
    if float(text) == value:
        return text
    text = f"{value:.6f}"
    match = re.fullmatch(r"%\.(\d+)f(~?)", fmt)
    keep = 1 if (match is None or match.group(2)) else int(match.group(1))
    if keep < 6:
        head, tail = text.split(".")
        tail = tail.rstrip("0")
        tail += "0" * max(keep - len(tail), 0)
        text = f"{head}.{tail}" if tail else head
    return text


@pytest.mark.shared
@pytest.mark.parametrize("name", sorted(CLIPS))
def test_bulk_reader_equals_the_line_reader_on_real_clips(name: str) -> None:
    text = clip_path(name).read_bytes().decode("utf-8")
    fast = bvh._parse_fast(text, name)
    assert fast is not None, "a well-formed real clip must take the bulk path"
    same_clip(fast, bvh._parse_exact(text, name))


number = st.one_of(
    st.floats(-1e5, 1e5, allow_nan=False),
    st.integers(-999, 999).map(float),
    st.sampled_from([0.0, -0.0, 0.5, -0.5, 1e-7, 123456.5, 2.5e-5]),
)
token_style = st.sampled_from(["%.6f", "%.4f", "%.2f", "%.0f", "%g", "%.3e", "%+.3f", "%.1f"])


@st.composite
def bvh_texts(draw) -> str:
    """Small well-formed (and some malformed) files: number styles, signs, exponents,
    CRLF, tabs, blank lines, trailing spaces, a missing final line end."""
    frames = draw(st.integers(1, 6))
    newline = draw(st.sampled_from(["\n", "\r\n"]))
    rows = []
    for _ in range(frames):
        values = draw(st.lists(number, min_size=COLUMNS, max_size=COLUMNS))
        style = draw(token_style)
        separator = draw(st.sampled_from([" ", "\t", "  ", " \t"]))
        rows.append(separator.join(style % v for v in values) + draw(
            st.sampled_from(["", " ", "\t"])))
        if draw(st.integers(0, 5)) == 0:
            rows.append(draw(st.sampled_from(["", "   ", "\t"])))  # a blank line
    if draw(st.integers(0, 7)) == 0:  # malformed: a value dropped or garbled
        row = draw(st.integers(0, len(rows) - 1))
        line = rows[row] or "0"
        rows[row] = draw(st.sampled_from([(line.rsplit(None, 1) or [""])[0], line + " x",
                                          line + " 1e999", line + " 7"]))
    head = HEADER.replace("\n", newline) + f"Frames: {frames}{newline}Frame Time: 0.0333333"
    return head + newline + newline.join(rows) + draw(st.sampled_from([newline, ""]))


@settings(max_examples=300, deadline=None)
@given(bvh_texts())
def test_bulk_reader_equals_the_line_reader(text: str) -> None:
    try:
        exact = bvh._parse_exact(text, "fuzz.bvh")
    except bvh.BvhError as error:
        with pytest.raises(bvh.BvhError) as raised:
            bvh.parse_bvh_text(text, "fuzz.bvh")
        assert str(raised.value) == str(error)
        return
    fast = bvh._parse_fast(text, "fuzz.bvh")
    assert fast is not None
    same_clip(fast, exact)


def test_bulk_reader_leaves_odd_text_to_the_line_reader() -> None:
    """Lone CR line ends, control characters, non-ASCII text and bad tokens are not read
    in bulk (the line reader reads or refuses them, naming the line)."""
    assert bvh_numbers.read_lines(b"1 2\r3 4\n") is None
    assert bvh_numbers.read_lines(b"1 2\x00 3\n") is None
    assert bvh_numbers.read_lines("1 2\u00a03\n".encode()) is None
    assert bvh_numbers.read_lines(b"1 2 abc\n") is None
    lines = bvh_numbers.read_lines(b"-0.000 +2.5 1e3 .5 5. -.25\n\n 7\r\n")
    assert lines.values.tolist() == [-0.0, 2.5, 1000.0, 0.5, 5.0, -0.25, 7.0]
    assert np.signbit(lines.values[0])
    assert lines.counts.tolist() == [6, 0, 1, 0]
    assert lines.crlf.tolist() == [False, False, True, False]


formats = st.sampled_from(["%.6f", "%.4f", "%.4f~", "%.2f", "%.1f", "%.0f", "%.0f~", "%g",
                           "%.8f", "%.3f~"])
values = st.one_of(
    st.floats(-1e7, 1e7, allow_nan=False),
    st.floats(-1.0, 1.0),
    st.sampled_from([0.0, -0.0, 0.5, 2.5, -2.5, 0.125, 1e-7, -4.9999995e-7, 5e-7, 1e15,
                     -1e17, float("inf"), float("-inf"), 0.0000005, 123.4565]),
    st.decimals(-1000, 1000, places=4, allow_nan=False).map(float),
)


@settings(max_examples=300, deadline=None)
@given(st.lists(values, min_size=1, max_size=40), st.integers(1, 5),
       st.lists(formats, min_size=5, max_size=5), st.sampled_from(["", " ", "\t"]),
       st.sampled_from(["\n", "\r\n"]), st.booleans())
def test_writer_equals_python_formatting(numbers, columns, column_formats, suffix, newline,
                                         final):
    rows = max(1, len(numbers) // columns)
    table = np.resize(np.array(numbers, dtype=float), (rows, columns))
    chosen = column_formats[:columns]
    expected = []
    for r in range(rows):
        line = " ".join(reference_text(float(v), chosen[c]) for c, v in enumerate(table[r]))
        expected.append(line + suffix + (newline if (r < rows - 1 or final) else ""))
    written = bvh_numbers.format_rows(table, chosen, suffix, newline, final).decode()
    assert written == "".join(expected)


def test_writer_reads_back_a_long_table_exactly(tmp_path) -> None:
    """Many pieces: 300,000 values written and read back, the same numbers."""
    rng = np.random.default_rng(7)
    table = np.round(rng.normal(0.0, 50.0, (5000, 60)), 4)
    text = bvh_numbers.format_rows(table, ["%.4f"] * 60, "", "\n", True)
    lines = bvh_numbers.read_lines(text)
    assert lines.values.tobytes() == table.ravel().tobytes()
    assert np.all(lines.counts[:-1] == 60) and lines.counts[-1] == 0
