"""A small BVH file (two joints, three frames) and line edits of it, for the reader's tests."""

from __future__ import annotations

SMALL = """HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Leg
\t{
\t\tOFFSET 0 -10 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 -10 0
\t\t}
\t}
}
MOTION
Frames: 3
Frame Time: .0333333
0 10 0 0 0 0 0 0 0
1 10 0 0 0 0 10 0 0
2 10 0 0 0 0 20 0 0
"""


def small_lines() -> list[str]:
    return SMALL.split("\n")


def with_line(number: int, text: str | None) -> str:
    """SMALL with 1-based line ``number`` replaced (None: deleted)."""
    lines = small_lines()
    if text is None:
        del lines[number - 1]
    else:
        lines[number - 1] = text
    return "\n".join(lines)
