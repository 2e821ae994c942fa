"""BVH motion capture files: read, forward kinematics, channel editing, write.

Pure Python + numpy (no bpy, no mathutils).  Everything is in BVH space: the file's
own axes and units, angles in degrees in the motion table and radians in the
rotation helpers of :mod:`core.rotations`.

Conventions
-----------
* A joint's local transform is ``T(p) @ R``.  ``p`` is the joint's OFFSET, with each
  component replaced by the joint's position channel for that axis when it has one
  (as in the Bandai files, where every joint has position channels equal to its
  offset; they replace the offset, they are not added to it).
* ``R`` is the product of the joint's rotation channels in the order they are
  listed: ``Zrotation Xrotation Yrotation`` gives ``R = Rz @ Rx @ Ry``.
* World transforms: ``W[j] = W[parent[j]] @ local[j]``.  Joints are stored in file
  order, so a parent always comes before its children.
"""

from __future__ import annotations

import itertools
import os
import re
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import bvh_numbers
from .rotations import matrix_to_euler
from .skeleton import Skeleton, ancestors, children, joint_index

__all__ = [
    "POSITION_CHANNELS",
    "ROTATION_CHANNELS",
    "BvhError",
    "BvhSkeleton",
    "BvhClip",
    "parse_bvh",
    "parse_bvh_text",
    "make_clip",
    "format_hierarchy",
    "format_bvh",
    "write_bvh",
    "axis_rotation_matrices",
    "joint_rotation_matrices",
    "joint_local_matrices",
    "forward_kinematics",
    "joint_positions",
    "end_site_positions",
    "with_motion",
    "set_joint_rotations",
    "set_joint_positions",
    "skeleton_extent",
    "motion_joint",
    "leading_tpose_frames",
    "BVH_TO_Z_UP",
    "bvh_object_matrix",
    "from_bvh",
]

POSITION_CHANNELS: tuple[str, str, str] = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS: tuple[str, str, str] = ("Xrotation", "Yrotation", "Zrotation")
_CANONICAL_CHANNEL = {name.lower(): name for name in POSITION_CHANNELS + ROTATION_CHANNELS}
_AXIS = {"X": 0, "Y": 1, "Z": 2}

_NEWLINE_SPLIT = re.compile(r"(\r\n|\r|\n)")
_FRAMES_RE = re.compile(r"^\s*Frames\s*:\s*(.*?)\s*$", re.IGNORECASE)
_FRAME_TIME_RE = re.compile(r"^\s*Frame\s+Time\s*:\s*(.*?)\s*$", re.IGNORECASE)
_FRAMES_SUB = re.compile(r"(Frames\s*:[ \t]*)[^\s]*", re.IGNORECASE)
_FRAME_TIME_SUB = re.compile(r"(Frame\s+Time\s*:[ \t]*)[^\s]*", re.IGNORECASE)
_INT_RE = re.compile(r"^[0-9]+$")
_KEYWORDS = {"ROOT", "JOINT", "END", "OFFSET", "CHANNELS", "{", "}", "MOTION"}
_FALLBACK_FORMAT = "%.6f"

# Sane ranges: what a motion capture file holds (anything else is refused, not clamped)
MAX_ABS_VALUE = 1e6  # |OFFSET| and |channel value|, file units or degrees
MIN_FRAME_TIME = 1e-4  # seconds: 10,000 frames per second
MAX_FRAME_TIME = 1.0  # seconds: one frame per second


class BvhError(ValueError):
    """A BVH file could not be read.  ``str(err)`` reads ``walk.bvh:412: reason``.

    Attributes: ``source`` (file name as given), ``line`` (1-based, or None when the
    problem is not on one line, e.g. a missing file) and ``reason`` (text alone).
    """

    def __init__(self, reason: str, source: str = "<string>", line: int | None = None):
        self.reason = reason
        self.source = source
        self.line = line
        where = f"{source}:{line}" if line is not None else source
        super().__init__(f"{where}: {reason}")


# --------------------------------------------------------------------------------------
# Data classes
# --------------------------------------------------------------------------------------


@dataclass(eq=False)
class BvhSkeleton:
    """Joint hierarchy of a BVH file, joints in file (depth-first) order.

    names: (J,) joint names.  parents: (J,) int, -1 for a ROOT.  offsets: (J, 3) OFFSET
    of each joint in its parent's frame (file units).  channels: per joint, the tuple
    of canonical channel names as listed, e.g. ("Zrotation", "Xrotation", "Yrotation").
    end_sites: joint index -> (3,) End Site offset in that joint's frame.
    """

    names: list[str]
    parents: np.ndarray
    offsets: np.ndarray
    channels: list[tuple[str, ...]]
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.names = list(self.names)
        self.parents = np.asarray(self.parents, dtype=np.int64).reshape(-1)
        self.offsets = np.asarray(self.offsets, dtype=np.float64).reshape(-1, 3)
        self.channels = [tuple(c) for c in self.channels]
        self.end_sites = {
            int(k): np.asarray(v, dtype=np.float64).reshape(3) for k, v in self.end_sites.items()
        }
        n = len(self.names)
        if not (len(self.parents) == len(self.offsets) == len(self.channels) == n):
            raise ValueError("names, parents, offsets and channels must have one entry per joint")
        for j, p in enumerate(self.parents):
            if not -1 <= p < j:
                raise ValueError(f"joint {j} ({self.names[j]}): parent {p} must come before it")
        for j, chans in enumerate(self.channels):
            for c in chans:
                if c not in _CANONICAL_CHANNEL.values():
                    raise ValueError(f"joint {self.names[j]}: unknown channel {c!r}")
        starts = np.zeros(n, dtype=np.int64)
        if n:
            starts[1:] = np.cumsum([len(c) for c in self.channels])[:-1]
        self._starts = starts

    # ---- sizes and lookup -------------------------------------------------------------
    @property
    def num_joints(self) -> int:
        """Number of joints J (End Sites are not joints)."""
        return len(self.names)

    @property
    def num_channels(self) -> int:
        """Total number of motion columns C."""
        return int(sum(len(c) for c in self.channels))

    @property
    def channel_starts(self) -> np.ndarray:
        """(J,) first motion column of each joint."""
        return self._starts.copy()

    def index(self, joint: int | str) -> int:
        """Joint index from an index or a name (raises KeyError/IndexError)."""
        return joint_index(self.names, joint)

    def children(self, joint: int | str) -> list[int]:
        """Indices of the direct children of a joint."""
        return children(self, joint)

    @property
    def depths(self) -> np.ndarray:
        """(J,) hierarchy depth, 0 for a ROOT."""
        d = np.zeros(self.num_joints, dtype=np.int64)
        for j, p in enumerate(self.parents):
            if p >= 0:
                d[j] = d[p] + 1
        return d

    def ancestors(self, joint: int | str) -> list[int]:
        """Chain from the ROOT down to ``joint`` (inclusive), root first."""
        return ancestors(self, joint)

    # ---- channels -----------------------------------------------------------------------
    def column(self, joint: int | str, channel: str) -> int | None:
        """Motion column of ``channel`` (e.g. "Yrotation", any case) of a joint, or None."""
        j = self.index(joint)
        name = _CANONICAL_CHANNEL.get(channel.lower(), channel)
        try:
            return int(self._starts[j]) + self.channels[j].index(name)
        except ValueError:
            return None

    def channel_columns(self, joint: int | str) -> dict[str, int]:
        """Channel name -> motion column, for one joint."""
        j = self.index(joint)
        return {c: int(self._starts[j]) + k for k, c in enumerate(self.channels[j])}

    def position_columns(self, joint: int | str) -> list[tuple[int, int]]:
        """(axis 0..2, column) of the joint's position channels, in listed order."""
        j = self.index(joint)
        s = int(self._starts[j])
        chans = self.channels[j]
        return [(_AXIS[c[0]], s + k) for k, c in enumerate(chans) if c in POSITION_CHANNELS]

    def rotation_columns(self, joint: int | str) -> list[tuple[int, int]]:
        """(axis 0..2, column) of the joint's rotation channels, in listed order."""
        j = self.index(joint)
        s = int(self._starts[j])
        chans = self.channels[j]
        return [(_AXIS[c[0]], s + k) for k, c in enumerate(chans) if c in ROTATION_CHANNELS]

    def has_position(self, joint: int | str) -> bool:
        """Whether the joint has any position channel."""
        return bool(self.position_columns(joint))

    def rotation_order(self, joint: int | str) -> str:
        """Rotation channel axes as listed, e.g. "ZXY" for Zrotation Xrotation Yrotation.

        The rotation matrix is the product in this order: "ZXY" -> Rz @ Rx @ Ry.
        """
        return "".join("XYZ"[a] for a, _ in self.rotation_columns(joint))

    def blender_rotation_order(self, joint: int | str) -> str:
        """Blender euler order string of the joint ("ZXY" listed -> "YXZ")."""
        return self.rotation_order(joint)[::-1]

    @property
    def rotation_orders(self) -> list[str]:
        """rotation_order() of every joint."""
        return [self.rotation_order(j) for j in range(self.num_joints)]

    def rest_positions(self) -> np.ndarray:
        """(J, 3) world joint positions of the rest pose (offsets only, no channels)."""
        pos = np.zeros((self.num_joints, 3))
        for j, p in enumerate(self.parents):
            pos[j] = self.offsets[j] + (pos[p] if p >= 0 else 0.0)
        return pos


@dataclass(eq=False)
class BvhClip:
    """One BVH file: skeleton plus motion table.

    frame_time: seconds per frame.  frame_time_text: that value exactly as written in
    the file (e.g. ".0083333").  motion: (N, C) float64, channel values per frame
    (degrees and file units).  hierarchy_text: the file's text from "HIERARCHY" up to
    but excluding "MOTION", verbatim (line endings included).  newline: line ending of
    the motion data lines.  The remaining fields record the file's layout so that
    write_bvh reproduces it: motion_header_text (verbatim "MOTION"..."Frame Time: x"
    lines with their line endings), line_suffix (trailing whitespace of data lines),
    number_format (printf format matching the file's numbers; a trailing "~" means
    trailing zeros trimmed), column_formats (per-column override or None),
    final_newline, encoding, source (file name used in messages).  Values that a
    format would not reproduce exactly are written with "%.6f" instead.
    """

    skeleton: BvhSkeleton
    frame_time: float
    frame_time_text: str
    motion: np.ndarray
    hierarchy_text: str
    newline: str = "\n"
    motion_header_text: str = ""
    line_suffix: str = ""
    number_format: str = _FALLBACK_FORMAT
    column_formats: tuple[str, ...] | None = None
    final_newline: bool = True
    encoding: str = "utf-8"
    source: str = "<string>"

    def __post_init__(self) -> None:
        self.motion = np.asarray(self.motion, dtype=np.float64)
        c = self.skeleton.num_channels
        if self.motion.ndim == 1 and self.motion.size == 0:
            self.motion = self.motion.reshape(0, c)
        if self.motion.ndim != 2 or self.motion.shape[1] != c:
            raise ValueError(f"motion must have shape (N, {c}), got {self.motion.shape}")
        self.frame_time = float(self.frame_time)
        if not self.frame_time_text:
            self.frame_time_text = _format_frame_time(self.frame_time)

    @property
    def num_frames(self) -> int:
        """Number of frames N."""
        return int(self.motion.shape[0])

    @property
    def fps(self) -> float:
        """Frames per second, 1 / frame_time."""
        return 1.0 / self.frame_time

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame, (N - 1) * frame_time."""
        return max(self.num_frames - 1, 0) * self.frame_time

    def column(self, joint: int | str, channel: str) -> int | None:
        """Motion column of a joint's channel (see BvhSkeleton.column)."""
        return self.skeleton.column(joint, channel)

    def rotation_order(self, joint: int | str) -> str:
        """Listed rotation order of a joint, e.g. "ZXY" (see BvhSkeleton.rotation_order)."""
        return self.skeleton.rotation_order(joint)

    def channel_values(self, joint: int | str, channel: str) -> np.ndarray:
        """(N,) values of one channel (a view; raises KeyError if the joint lacks it)."""
        col = self.column(joint, channel)
        if col is None:
            raise KeyError(f"joint {joint!r} has no {channel} channel")
        return self.motion[:, col]


# --------------------------------------------------------------------------------------
# Parsing
# --------------------------------------------------------------------------------------


def parse_bvh(path: str | os.PathLike) -> BvhClip:
    """Read a BVH file.  Raises BvhError naming the file and line on any problem."""
    source = os.fspath(path)
    p = Path(source)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise BvhError("file not found", source) from None
    except IsADirectoryError:
        raise BvhError("is a directory, not a BVH file", source) from None
    except OSError as exc:
        raise BvhError(f"cannot read file ({exc.strerror or exc})", source) from None
    encoding = "utf-8"
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        encoding = "latin-1"
        text = data.decode("latin-1")
    clip = parse_bvh_text(text, source=source)
    clip.encoding = encoding
    return clip


def parse_bvh_text(text: str, source: str = "<string>") -> BvhClip:
    """Parse BVH text (any mix of LF / CRLF line endings, tabs or spaces).

    The frame lines of a well-formed file are read in bulk (``core.bvh_numbers``); any
    other file goes through the line-by-line reader, which names the line of a problem.
    Both give the same clip, bit for bit.
    """
    if text.startswith("\ufeff"):
        text = text[1:]
    if not text or text.isspace():
        raise BvhError("empty file", source, 1)
    clip = _parse_fast(text, source)
    return clip if clip is not None else _parse_exact(text, source)


@dataclass(frozen=True)
class _Header:
    """What the lines up to ``Frame Time`` say; ``i_time`` is that line's index."""

    skeleton: BvhSkeleton
    hierarchy_text: str
    motion_header_text: str
    n_frames: int
    frame_time: float
    frame_time_text: str
    i_time: int


def _split_lines(text: str) -> tuple[list[str], list[str], list[int]]:
    """Lines (without their ends), their ends ("" for the last) and start offsets."""
    parts = _NEWLINE_SPLIT.split(text)
    lines = parts[0::2]
    ends = parts[1::2] + [""]
    line_starts = [0, *itertools.accumulate(len(a) + len(b) for a, b in zip(lines, ends))]
    return lines, ends, line_starts


def _clip(header: _Header, motion, newline, line_suffix, number_format, column_formats,
          final_newline, source) -> BvhClip:
    return BvhClip(
        skeleton=header.skeleton,
        frame_time=header.frame_time,
        frame_time_text=header.frame_time_text,
        motion=motion,
        hierarchy_text=header.hierarchy_text,
        newline=newline,
        motion_header_text=header.motion_header_text,
        line_suffix=line_suffix,
        number_format=number_format,
        column_formats=column_formats,
        final_newline=final_newline,
        source=source,
    )


def _parse_exact(text: str, source: str) -> BvhClip:
    """The line-by-line reader: every problem raised with its line."""
    lines, ends, line_starts = _split_lines(text)
    header = _parse_header(text, lines, ends, line_starts, source)
    return _parse_frame_lines(header, lines, ends, source)


def _parse_header(text: str, lines: list[str], ends: list[str], line_starts: list[int],
                  source: str) -> _Header:
    """HIERARCHY, MOTION, Frames and Frame Time of ``lines`` (``_split_lines(text)``)."""
    # ---- HIERARCHY keyword ----------------------------------------------------------
    first = next(i for i, ln in enumerate(lines) if ln.strip())
    first_tokens = lines[first].split()
    if first_tokens[0].upper() != "HIERARCHY":
        raise BvhError(
            f"no HIERARCHY: the file must start with 'HIERARCHY', found {first_tokens[0]!r}",
            source,
            first + 1,
        )
    hier_start = line_starts[first] + lines[first].index(first_tokens[0])

    # ---- find MOTION ------------------------------------------------------------------
    motion_line = None
    for i in range(first + 1, len(lines)):
        toks = lines[i].split(None, 1)
        if toks and toks[0].upper() == "MOTION":
            motion_line = i
            break
    end_of_hier = motion_line if motion_line is not None else len(lines)

    tokens: list[tuple[str, int]] = [(t, first + 1) for t in first_tokens[1:]]
    for i in range(first + 1, end_of_hier):
        tokens.extend((t, i + 1) for t in lines[i].split())
    last_line = _last_nonblank_line(lines)
    skeleton = _parse_hierarchy(tokens, source, motion_line, last_line)

    if motion_line is None:
        raise BvhError("no MOTION section after the HIERARCHY", source, last_line)
    motion_tok = lines[motion_line].split()
    if len(motion_tok) > 1:
        raise BvhError(f"unexpected text after MOTION: {motion_tok[1]!r}", source, motion_line + 1)
    motion_pos = line_starts[motion_line] + lines[motion_line].index(motion_tok[0])
    hierarchy_text = text[hier_start:motion_pos]

    # ---- Frames / Frame Time --------------------------------------------------------
    i_frames = _next_nonblank(lines, motion_line + 1)
    if i_frames is None:
        raise BvhError("missing 'Frames:' line after MOTION", source, motion_line + 1)
    m = _FRAMES_RE.match(lines[i_frames])
    if m is None:
        raise BvhError(
            f"expected 'Frames: <count>' after MOTION, found {_snippet(lines[i_frames])}",
            source,
            i_frames + 1,
        )
    if not _INT_RE.match(m.group(1)):
        raise BvhError(
            f"bad frame count {m.group(1)!r} (expected a whole number)", source, i_frames + 1
        )
    n_frames = int(m.group(1))
    if n_frames == 0:
        raise BvhError("'Frames: 0': a clip needs at least one frame", source, i_frames + 1)

    i_time = _next_nonblank(lines, i_frames + 1)
    if i_time is None:
        raise BvhError("missing 'Frame Time:' line after 'Frames:'", source, i_frames + 1)
    m = _FRAME_TIME_RE.match(lines[i_time])
    if m is None:
        raise BvhError(
            f"expected 'Frame Time: <seconds>', found {_snippet(lines[i_time])}",
            source,
            i_time + 1,
        )
    frame_time_text = m.group(1)
    try:
        frame_time = float(frame_time_text)
    except ValueError:
        frame_time = float("nan")
    if not (np.isfinite(frame_time) and frame_time > 0.0) or frame_time_text.count(" "):
        raise BvhError(
            f"bad Frame Time {frame_time_text!r} (expected a positive number of seconds)",
            source,
            i_time + 1,
        )
    if not MIN_FRAME_TIME <= frame_time <= MAX_FRAME_TIME:
        raise BvhError(
            f"Frame Time {frame_time_text} is out of range (expected {MIN_FRAME_TIME:g} to "
            f"{MAX_FRAME_TIME:g} seconds, {1 / MAX_FRAME_TIME:g} to {1 / MIN_FRAME_TIME:g} "
            "frames per second)",
            source,
            i_time + 1,
        )
    motion_header_text = text[motion_pos : line_starts[i_time + 1]]
    return _Header(skeleton, hierarchy_text, motion_header_text, n_frames, frame_time,
                   frame_time_text, i_time)



def _parse_frame_lines(header: _Header, lines: list[str], ends: list[str],
                       source: str) -> BvhClip:
    """The clip, its frame lines (after ``header.i_time``) read one by one."""
    # ---- frame lines ------------------------------------------------------------------
    skeleton, n_frames, i_time = header.skeleton, header.n_frames, header.i_time
    n_cols = skeleton.num_channels
    data_idx = [i for i in range(i_time + 1, len(lines)) if lines[i] and not lines[i].isspace()]
    if len(data_idx) < n_frames:
        where = (data_idx[-1] if data_idx else i_time) + 2
        raise BvhError(
            f"truncated motion: 'Frames: {n_frames}' but only {len(data_idx)} frame lines",
            source,
            where,
        )
    if len(data_idx) > n_frames:
        extra = data_idx[n_frames]
        raise BvhError(
            f"more frame lines than 'Frames: {n_frames}' ({len(data_idx)} lines)",
            source,
            extra + 1,
        )
    split_lines = [lines[i].split() for i in data_idx]
    counts = np.fromiter((len(t) for t in split_lines), dtype=np.int64, count=n_frames)
    bad = np.flatnonzero(counts != n_cols)
    if bad.size:
        k = int(bad[0])
        raise BvhError(f"expected {n_cols} values, got {int(counts[k])}", source, data_idx[k] + 1)
    flat = list(itertools.chain.from_iterable(split_lines))
    try:
        values = np.array(flat, dtype=np.float64)
    except ValueError:
        values = None
    if values is None or not np.all(np.isfinite(values)):
        k = _first_bad_number(flat)
        frame, col = divmod(k, max(n_cols, 1))
        raise BvhError(
            f"not a number: {_snippet(flat[k])} (frame index {frame}, value {col + 1} of {n_cols})",
            source,
            data_idx[frame] + 1,
        )
    too_large = np.flatnonzero(np.abs(values) > MAX_ABS_VALUE)
    if too_large.size:
        frame, col = divmod(int(too_large[0]), max(n_cols, 1))
        raise BvhError(
            f"value {flat[too_large[0]]} is out of range (frame index {frame}, value {col + 1} "
            f"of {n_cols}; expected at most {MAX_ABS_VALUE:g} in size)",
            source,
            data_idx[frame] + 1,
        )
    motion = values.reshape(n_frames, n_cols)

    column_formats = None
    if data_idx:
        data_ends = [ends[i] for i in data_idx[:-1]] or [ends[i_time] or "\n"]
        newline = max(("\n", "\r\n", "\r"), key=data_ends.count)
        probe = lines[data_idx[min(1, n_frames - 1)]]
        line_suffix = probe[len(probe.rstrip()) :]
        final_newline = bool(ends[data_idx[-1]])
        sample = [split_lines[r] for r in _format_sample_rows(n_frames)]
        number_format, column_formats = _detect_number_format(sample)
    else:
        newline = ends[i_time] or "\n"
        line_suffix = ""
        final_newline = True
        number_format = _FALLBACK_FORMAT

    return _clip(header, motion, newline, line_suffix, number_format, column_formats,
                 final_newline, source)




_LINE_WITH_END = re.compile(r"[^\r\n]*(?:\r\n|\r|\n)")


def _header_end(text: str) -> int | None:
    """Offset just after the ``Frame Time`` line's end: the lines the exact reader takes
    for HIERARCHY, MOTION, Frames and Frame Time (None when they are not all there)."""
    stage = 0  # 0: the HIERARCHY line, 1: MOTION, 2: Frames, 3: Frame Time
    for line in _LINE_WITH_END.finditer(text):
        tokens = line.group().split(None, 1)
        if not tokens:
            continue
        if stage == 3:
            return line.end()
        if stage != 1 or tokens[0].upper() == "MOTION":
            stage += 1
    return None


def _parse_fast(text: str, source: str) -> BvhClip | None:
    """The clip of a well-formed file, its frame lines read in bulk; None for anything
    else (then ``_parse_exact`` reads it and raises what is wrong)."""
    head_end = _header_end(text)
    if head_end is None:
        return None
    head = text[:head_end]
    lines, ends, line_starts = _split_lines(head)
    try:
        header = _parse_header(head, lines, ends, line_starts, source)
    except BvhError:
        return None
    try:
        data = text[head_end:].encode("ascii")
    except UnicodeEncodeError:
        return None
    numbers = bvh_numbers.read_lines(data)
    if numbers is None:
        return None
    n_frames, n_cols = header.n_frames, header.skeleton.num_channels
    filled = np.flatnonzero(numbers.counts)
    values = numbers.values
    if len(filled) != n_frames or np.any(numbers.counts[filled] != n_cols) or not np.all(
            np.abs(values) <= MAX_ABS_VALUE):  # NaN and infinity too
        return None
    motion = values.reshape(n_frames, n_cols)

    def line(k: int) -> str:
        index = filled[k]
        return data[numbers.starts[index]:numbers.stops[index]].decode("ascii")

    if n_frames > 1:
        crlf = int(np.count_nonzero(numbers.crlf[filled[:-1]]))
        newline = "\r\n" if crlf > n_frames - 1 - crlf else "\n"
    else:
        newline = ends[header.i_time] or "\n"
    probe = line(min(1, n_frames - 1))
    line_suffix = probe[len(probe.rstrip()) :]
    final_newline = bool(filled[-1] < len(numbers.counts) - 1)
    number_format, column_formats = _detect_number_format(
        [line(r).split() for r in _format_sample_rows(n_frames)])
    return _clip(header, motion, newline, line_suffix, number_format, column_formats,
                 final_newline, source)


def _format_sample_rows(n_frames: int) -> list[int]:
    """Frame lines sampled for the number style: frame 0 is often special (a T-pose
    written in whole degrees), so eight after it and 40 spread over the clip."""
    lo = 1 if n_frames > 2 else 0
    rows = {*range(lo, lo + 8), *np.linspace(lo, n_frames - 1, 40).astype(int).tolist()}
    return sorted(row for row in rows if row < n_frames)


def _snippet(text: str, limit: int = 40) -> str:
    """repr of stripped text, shortened to about ``limit`` characters."""
    t = text.strip()
    return repr(t if len(t) <= limit else t[:limit] + "...")


def _next_nonblank(lines: list[str], start: int) -> int | None:
    for i in range(start, len(lines)):
        if lines[i].strip():
            return i
    return None


def _last_nonblank_line(lines: list[str]) -> int:
    for i in range(len(lines) - 1, -1, -1):
        if lines[i].strip():
            return i + 1
    return 1


def _first_bad_number(flat: list[str]) -> int:
    for k, tok in enumerate(flat):
        try:
            if not np.isfinite(float(tok)):
                return k
        except ValueError:
            return k
    return 0


def _parse_float(tok: str) -> float | None:
    try:
        v = float(tok)
    except ValueError:
        return None
    return v if np.isfinite(v) else None


def _parse_hierarchy(
    tokens: list[tuple[str, int]], source: str, motion_line: int | None, last_line: int
) -> BvhSkeleton:
    """Token stream (token, line) between HIERARCHY and MOTION -> BvhSkeleton."""
    names: list[str] = []
    parents: list[int] = []
    offsets: list[np.ndarray | None] = []
    channels: list[tuple[str, ...] | None] = []
    decl_line: list[int] = []
    end_sites: dict[int, np.ndarray] = {}
    # stack entries: ("joint", index, line) or ("end", parent joint, line, [offset])
    stack: list[list] = []
    n_tok = len(tokens)
    i = 0

    def err(msg: str, line: int) -> BvhError:
        return BvhError(msg, source, line)

    def expect_open(pos: int, what: str, line: int) -> int:
        if pos >= n_tok or tokens[pos][0] != "{":
            found = repr(tokens[pos][0]) if pos < n_tok else "end of HIERARCHY"
            at = tokens[pos][1] if pos < n_tok else line
            raise err(f"expected '{{' after {what}, found {found}", at)
        return pos + 1

    while i < n_tok:
        tok, line = tokens[i]
        key = tok.upper()
        if key in ("ROOT", "JOINT"):
            if key == "ROOT" and stack:
                raise err("ROOT inside another joint (missing '}'?)", line)
            if key == "JOINT" and not stack:
                raise err("JOINT outside any ROOT (unbalanced braces?)", line)
            if stack and stack[-1][0] == "end":
                raise err("JOINT inside an End Site", line)
            j = i + 1
            name_parts = []
            while j < n_tok and tokens[j][1] == line and tokens[j][0] != "{":
                name_parts.append(tokens[j][0])
                j += 1
            if not name_parts:
                raise err(f"{tok} without a joint name", line)
            name = " ".join(name_parts)
            if name in names:
                first_line = decl_line[names.index(name)]
                raise err(f"joint name {name!r} is used twice (first at line {first_line}): "
                          "every joint needs its own name", line)
            idx = len(names)
            names.append(name)
            parents.append(stack[-1][1] if stack else -1)
            offsets.append(None)
            channels.append(None)
            decl_line.append(line)
            i = expect_open(j, f"{tok} {names[-1]}", line)
            stack.append(["joint", idx, line])
            continue
        if key == "END":
            if not stack or stack[-1][0] != "joint":
                raise err("End Site outside a joint", line)
            if i + 1 >= n_tok or tokens[i + 1][0].upper() != "SITE":
                raise err("expected 'End Site'", line)
            i = expect_open(i + 2, "End Site", line)
            stack.append(["end", stack[-1][1], line, None])
            continue
        if tok == "{":
            raise err("unexpected '{' (unbalanced braces)", line)
        if tok == "}":
            if not stack:
                raise err("unbalanced braces: '}' without a matching '{'", line)
            top = stack.pop()
            if top[0] == "end":
                if top[3] is None:
                    raise err("End Site has no OFFSET", top[2])
                end_sites[top[1]] = top[3]
            else:
                jdx = top[1]
                if offsets[jdx] is None:
                    raise err(f"joint {names[jdx]!r} has no OFFSET", top[2])
                if channels[jdx] is None:
                    channels[jdx] = ()
            i += 1
            continue
        if key == "OFFSET":
            if not stack:
                raise err("OFFSET outside a joint", line)
            vals = [_parse_float(t) for t, _ in tokens[i + 1 : i + 4]]
            if len(vals) < 3 or any(v is None for v in vals):
                got = " ".join(t for t, _ in tokens[i + 1 : i + 4])
                raise err(f"OFFSET needs 3 numbers, got {got!r}", line)
            if any(abs(v) > MAX_ABS_VALUE for v in vals):
                got = " ".join(t for t, _ in tokens[i + 1 : i + 4])
                raise err(f"OFFSET {got} is out of range (expected numbers at most "
                          f"{MAX_ABS_VALUE:g} in size)", line)
            off = np.array(vals, dtype=np.float64)
            top = stack[-1]
            if top[0] == "end":
                if top[3] is not None:
                    raise err("End Site has two OFFSETs", line)
                top[3] = off
            else:
                if offsets[top[1]] is not None:
                    raise err(f"joint {names[top[1]]!r} has two OFFSETs", line)
                offsets[top[1]] = off
            i += 4
            continue
        if key == "CHANNELS":
            if not stack or stack[-1][0] != "joint":
                raise err("CHANNELS outside a joint", line)
            jdx = stack[-1][1]
            if channels[jdx] is not None:
                raise err(f"joint {names[jdx]!r} has two CHANNELS lines", line)
            if i + 1 >= n_tok or not _INT_RE.match(tokens[i + 1][0]):
                got = tokens[i + 1][0] if i + 1 < n_tok else ""
                raise err(f"CHANNELS needs a channel count, got {got!r}", line)
            count = int(tokens[i + 1][0])
            listed = tokens[i + 2 : i + 2 + count]
            chans = []
            for t, ln in listed:
                canon = _CANONICAL_CHANNEL.get(t.lower())
                if canon is None:
                    if t.upper() in _KEYWORDS or ln != line:
                        n_listed = len(chans)
                        raise err(f"CHANNELS says {count} channels but lists {n_listed}", line)
                    raise err(
                        f"unknown channel name {t!r} (expected one of "
                        f"{', '.join(POSITION_CHANNELS + ROTATION_CHANNELS)})",
                        ln,
                    )
                if canon in chans:
                    raise err(f"channel {canon} listed twice", ln)
                chans.append(canon)
            if len(chans) < count:
                raise err(f"CHANNELS says {count} channels but lists {len(chans)}", line)
            channels[jdx] = tuple(chans)
            i += 2 + count
            continue
        raise err(f"unexpected {tok!r} in HIERARCHY", line)

    if stack:
        top = stack[-1]
        what = "End Site" if top[0] == "end" else f"joint {names[top[1]]!r}"
        if motion_line is None:
            raise BvhError(
                f"no MOTION section (file ends inside {what} opened at line {top[2]})",
                source,
                last_line,
            )
        raise err(
            f"unbalanced braces: {what} opened at line {top[2]} is not closed before MOTION",
            motion_line + 1,
        )
    if not names:
        raise err("HIERARCHY has no ROOT joint", motion_line + 1 if motion_line else last_line)
    return BvhSkeleton(
        names=names,
        parents=np.array(parents, dtype=np.int64),
        offsets=np.array(offsets, dtype=np.float64),
        channels=[c if c is not None else () for c in channels],
        end_sites=end_sites,
    )


def _apply_format(fmt: str, v: float) -> str:
    """printf ``fmt`` applied to v; a trailing "~" trims trailing zeros (keeps one decimal)."""
    return bvh_numbers.apply_format(fmt, v)


def _format_candidates(toks: list[str]) -> list[str]:
    decimals = max(len(t) - t.index(".") - 1 if "." in t else 0 for t in toks)
    return [f"%.{decimals}f", f"%.{decimals}f~", "%g"]


def _best_format(toks: list[str], candidates: list[str]) -> tuple[str, int]:
    """Candidate reproducing most tokens exactly (ties: earlier candidate)."""
    vals = [float(t) for t in toks]
    best, best_score = candidates[0], -1
    for fmt in candidates:
        score = sum(_apply_format(fmt, v) == t for v, t in zip(vals, toks))
        if score > best_score:
            best, best_score = fmt, score
    return best, best_score


def _detect_number_format(sample: list[list[str]]) -> tuple[str, tuple[str, ...] | None]:
    """Number style of the file from sample frame lines (tokens).

    Returns (format for all columns, per-column formats or None).  Formats are printf
    strings ("%.4f", "%g"), "~" marking trimmed trailing zeros ("%.4f~": 7.229, 0.0).
    """
    toks = [t for row in sample for t in row]
    if not toks:
        return _FALLBACK_FORMAT, None
    candidates = _format_candidates(toks)
    fmt, score = _best_format(toks, candidates)
    if score == len(toks):
        return fmt, None
    columns = list(zip(*sample))
    per_col = []
    for col in columns:
        own, own_score = _best_format(list(col), _format_candidates(list(col)))
        global_score = _best_format(list(col), [fmt])[1]
        # override only on clear evidence (a lone odd line, e.g. a T-pose frame, is not)
        per_col.append(own if own_score > global_score else fmt)
    if all(f == fmt for f in per_col):
        return fmt, None
    return fmt, tuple(per_col)


def _format_frame_time(frame_time: float) -> str:
    return f"{frame_time:.7f}"


# --------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------


def format_hierarchy(skeleton: BvhSkeleton, newline: str = "\n") -> str:
    """Standard tab-indented HIERARCHY text for a skeleton (joints must be depth-first)."""
    order: list[int] = []
    out: list[str] = ["HIERARCHY"]

    def num(v: float) -> str:
        return f"{v:.6f}"

    def emit(j: int, depth: int) -> None:
        order.append(j)
        ind = "\t" * depth
        kind = "ROOT" if skeleton.parents[j] < 0 else "JOINT"
        out.append(f"{ind}{kind} {skeleton.names[j]}")
        out.append(f"{ind}{{")
        out.append(f"{ind}\tOFFSET {' '.join(num(v) for v in skeleton.offsets[j])}")
        chans = skeleton.channels[j]
        out.append(f"{ind}\tCHANNELS {len(chans)}" + "".join(f" {c}" for c in chans))
        for c in skeleton.children(j):
            emit(c, depth + 1)
        if j in skeleton.end_sites:
            out.append(f"{ind}\tEnd Site")
            out.append(f"{ind}\t{{")
            out.append(f"{ind}\t\tOFFSET {' '.join(num(v) for v in skeleton.end_sites[j])}")
            out.append(f"{ind}\t}}")
        out.append(f"{ind}}}")

    for r in np.flatnonzero(skeleton.parents < 0):
        emit(int(r), 0)
    if order != list(range(skeleton.num_joints)):
        raise ValueError("skeleton joints are not in depth-first order; cannot write BVH")
    return newline.join(out) + newline


def make_clip(
    skeleton: BvhSkeleton, motion: np.ndarray, frame_time: float, number_format: str = "%.6f"
) -> BvhClip:
    """New clip with a generated standard hierarchy text.  motion: (N, C)."""
    return BvhClip(
        skeleton=skeleton,
        frame_time=frame_time,
        frame_time_text=_format_frame_time(frame_time),
        motion=np.array(motion, dtype=np.float64),
        hierarchy_text=format_hierarchy(skeleton),
        number_format=number_format,
    )


def format_bvh(clip: BvhClip) -> str:
    """Whole file text: verbatim hierarchy, MOTION header, formatted motion lines."""
    n, c = clip.motion.shape
    nl = clip.newline
    hier = clip.hierarchy_text or format_hierarchy(clip.skeleton, nl)
    ftt = clip.frame_time_text or _format_frame_time(clip.frame_time)
    if clip.motion_header_text:
        header = _FRAMES_SUB.sub(lambda m: m.group(1) + str(n), clip.motion_header_text, count=1)
        header = _FRAME_TIME_SUB.sub(lambda m: m.group(1) + ftt, header, count=1)
    else:
        header = f"MOTION{nl}Frames: {n}{nl}Frame Time: {ftt}{nl}"
    if n == 0 or c == 0:
        return hier + header + (nl * n)
    formats = clip.column_formats
    if formats is None or len(formats) != c:
        formats = [clip.number_format] * c
    body = bvh_numbers.format_rows(clip.motion, formats, clip.line_suffix, nl,
                                   clip.final_newline).decode("utf-8")
    return hier + header + body


def write_bvh(path: str | os.PathLike, clip: BvhClip) -> None:
    """Write a clip atomically (temporary file in the same folder, then os.replace).

    The hierarchy is written verbatim and the MOTION header keeps the source layout,
    so an unmodified clip diffs against its source only where a number's formatting
    differs.
    """
    target = os.fspath(path)
    data = format_bvh(clip).encode(clip.encoding, errors="replace")
    folder = os.path.dirname(os.path.abspath(target))
    prefix = "." + os.path.basename(target) + "."
    fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        try:
            mode = os.stat(target).st_mode & 0o7777
        except OSError:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


# --------------------------------------------------------------------------------------
# Rotations and forward kinematics
# --------------------------------------------------------------------------------------


def axis_rotation_matrices(axis: int | str, angles_rad: np.ndarray) -> np.ndarray:
    """(..., 3, 3) right-handed rotations about one axis (0/"X", 1/"Y", 2/"Z")."""
    a = _AXIS[axis.upper()] if isinstance(axis, str) else int(axis)
    ang = np.asarray(angles_rad, dtype=np.float64)
    c, s = np.cos(ang), np.sin(ang)
    m = np.zeros(ang.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][a]
    m[..., a, a] = 1.0
    m[..., i, i] = c
    m[..., j, j] = c
    m[..., i, j] = -s
    m[..., j, i] = s
    return m


def joint_rotation_matrices(clip: BvhClip, joint: int | str) -> np.ndarray:
    """(N, 3, 3) local rotation of a joint: product of its rotation channels as listed."""
    skel = clip.skeleton
    cols = skel.rotation_columns(joint)
    n = clip.num_frames
    r = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    for axis, col in cols:
        r = r @ axis_rotation_matrices(axis, np.radians(clip.motion[:, col]))
    return r


def _local_translations(clip: BvhClip, joint: int) -> np.ndarray:
    """(N, 3) local translation: OFFSET, components replaced by position channels."""
    t = np.broadcast_to(clip.skeleton.offsets[joint], (clip.num_frames, 3)).copy()
    for axis, col in clip.skeleton.position_columns(joint):
        t[:, axis] = clip.motion[:, col]
    return t


def joint_local_matrices(clip: BvhClip) -> np.ndarray:
    """(N, J, 4, 4) local transforms T(offset or position channels) @ R(rotation channels)."""
    n, nj = clip.num_frames, clip.skeleton.num_joints
    local = np.zeros((n, nj, 4, 4))
    local[..., 3, 3] = 1.0
    for j in range(nj):
        local[:, j, :3, :3] = joint_rotation_matrices(clip, j)
        local[:, j, :3, 3] = _local_translations(clip, j)
    return local


def forward_kinematics(clip: BvhClip, local: np.ndarray | None = None) -> np.ndarray:
    """(N, J, 4, 4) world transforms of every joint, in BVH space (file units)."""
    if local is None:
        local = joint_local_matrices(clip)
    world = np.empty_like(local)
    for j, p in enumerate(clip.skeleton.parents):
        world[:, j] = local[:, j] if p < 0 else world[:, p] @ local[:, j]
    return world


def joint_positions(clip: BvhClip, world: np.ndarray | None = None) -> np.ndarray:
    """(N, J, 3) world joint positions."""
    if world is None:
        world = forward_kinematics(clip)
    return world[..., :3, 3].copy()


def end_site_positions(clip: BvhClip, world: np.ndarray | None = None) -> dict[int, np.ndarray]:
    """Joint index -> (N, 3) world position of that joint's End Site."""
    if world is None:
        world = forward_kinematics(clip)
    return {
        j: world[:, j, :3, :3] @ off + world[:, j, :3, 3]
        for j, off in clip.skeleton.end_sites.items()
    }


def skeleton_extent(skeleton: BvhSkeleton) -> float:
    """Diagonal of the rest pose's bounding box (joints and End Sites), file units."""
    pos = skeleton.rest_positions()
    pts = [pos] + [(pos[j] + off)[None] for j, off in skeleton.end_sites.items()]
    allp = np.concatenate(pts, axis=0)
    return float(np.linalg.norm(allp.max(axis=0) - allp.min(axis=0)))


# --------------------------------------------------------------------------------------
# Editing channels
# --------------------------------------------------------------------------------------


def with_motion(clip: BvhClip, motion: np.ndarray) -> BvhClip:
    """Copy of the clip with a new (N', C) motion table (the skeleton object is shared)."""
    return replace(clip, motion=np.array(motion, dtype=np.float64))


def set_joint_rotations(
    clip: BvhClip, joint: int | str, matrices: np.ndarray, nearest_existing: bool = False,
    frames: np.ndarray | None = None,
) -> BvhClip:
    """New clip with a joint's rotation channels set from (N, 3, 3) local rotations.

    The matrices are converted to the joint's own channel order.  By default the angles
    are continuous from frame to frame (no 360-degree or Euler-branch jumps) and frame 0
    is nearest the joint's existing values.  With ``nearest_existing=True`` every frame
    instead takes, of the equivalent angle triples, the one nearest that frame's
    existing values (so unmodified rotations give back the file's own numbers, wraps at
    +-180 degrees included).  The joint must have all three rotation channels.
    ``frames`` (K,) frame indices: ``matrices`` (K, 3, 3) are those frames' rotations
    and the other frames keep their values (continuity then runs over those frames).
    """
    rows = np.arange(clip.num_frames) if frames is None else np.asarray(frames, dtype=np.intp)
    columns, values = rotation_channel_values(clip, joint, matrices, nearest_existing, rows)
    motion = clip.motion.copy()
    motion[np.ix_(rows, columns)] = values
    return replace(clip, motion=motion)


def rotation_channel_values(
    clip: BvhClip, joint: int | str, matrices: np.ndarray, nearest_existing: bool,
    rows: np.ndarray,
) -> tuple[list[int], np.ndarray]:
    """The motion columns of a joint's rotation channels and their values (K, 3),
    degrees, for rotations ``matrices`` (K, 3, 3) on frames ``rows`` (see
    ``set_joint_rotations``)."""

    skel = clip.skeleton
    j = skel.index(joint)
    rc = skel.rotation_columns(j)
    axes = [a for a, _ in rc]
    if sorted(axes) != [0, 1, 2]:
        raise ValueError(
            f"joint {skel.names[j]!r} has rotation channels {skel.rotation_order(j)!r}; "
            "need all three axes to set an arbitrary rotation"
        )
    m = np.asarray(matrices, dtype=np.float64)
    if m.shape != (len(rows), 3, 3):
        raise ValueError(f"matrices must have shape ({len(rows)}, 3, 3), got {m.shape}")
    cols = [c for _, c in rc]
    if not len(rows):
        return cols, np.zeros((0, 3))
    old = clip.motion[rows][:, cols]
    ref = np.zeros(3)
    ref[axes] = np.radians(old[0])
    eul = np.asarray(matrix_to_euler(m, skel.blender_rotation_order(j), ref))
    if nearest_existing:
        eul = _nearest_equivalent_euler(eul, np.radians(old), axes)
    return cols, np.degrees(eul[:, axes])


def _nearest_equivalent_euler(
    eul: np.ndarray, old_listed: np.ndarray, axes: list[int]
) -> np.ndarray:
    """Per frame, the Euler triple equal to ``eul`` (N, 3; x, y, z radians) nearest to
    ``old_listed`` (N, 3; radians in listed channel order).  Candidates: both branches
    (a + pi, pi - b, c + pi for the applied-first, middle and last axes), whole turns."""
    old = np.empty_like(eul)
    old[:, axes] = old_listed
    first, middle, last = axes[2], axes[1], axes[0]  # listed order is applied last-first
    alt = eul.copy()
    alt[:, first] += np.pi
    alt[:, middle] = np.pi - eul[:, middle]
    alt[:, last] += np.pi
    two_pi = 2.0 * np.pi
    cands = [c + two_pi * np.round((old - c) / two_pi) for c in (eul, alt)]
    dist = [np.abs(c - old).sum(axis=1) for c in cands]
    return np.where((dist[1] < dist[0])[:, None], cands[1], cands[0])


def set_joint_positions(clip: BvhClip, joint: int | str, positions: np.ndarray,
                        frames: np.ndarray | None = None) -> BvhClip:
    """New clip with a joint's position channels set from (N, 3) local positions.

    Only the axes that have a position channel are written; the joint must have one.
    ``frames`` (K,) frame indices: ``positions`` (K, 3) are those frames' and the other
    frames keep their values.
    """
    skel = clip.skeleton
    j = skel.index(joint)
    pc = skel.position_columns(j)
    if not pc:
        raise ValueError(f"joint {skel.names[j]!r} has no position channels")
    rows = np.arange(clip.num_frames) if frames is None else np.asarray(frames, dtype=np.intp)
    p = np.asarray(positions, dtype=np.float64)
    if p.shape != (len(rows), 3):
        raise ValueError(f"positions must have shape ({len(rows)}, 3), got {p.shape}")
    motion = clip.motion.copy()
    for axis, col in pc:
        motion[rows, col] = p[:, axis]
    return replace(clip, motion=motion)


# --------------------------------------------------------------------------------------
# Clip analysis
# --------------------------------------------------------------------------------------


def motion_joint(clip: BvhClip, rel_threshold: float = 1e-3) -> int:
    """Topmost joint whose position channels move by more than ``rel_threshold`` times
    the skeleton's rest extent (Bandai: ``Hips``, not the static ROOT ``joint_Root``).

    Falls back to the topmost joint with position channels, then to joint 0.
    """
    skel = clip.skeleton
    depths = skel.depths
    threshold = rel_threshold * max(skeleton_extent(skel), 1e-9)
    with_pos = [j for j in range(skel.num_joints) if skel.has_position(j)]
    if not with_pos:
        return 0
    moving = []
    for j in with_pos:
        cols = [c for _, c in skel.position_columns(j)]
        vals = clip.motion[:, cols]
        if vals.size and float(np.max(np.ptp(vals, axis=0))) > threshold:
            moving.append(j)
    pool = moving or with_pos
    return min(pool, key=lambda j: (depths[j], j))


def leading_tpose_frames(clip: BvhClip) -> int:
    """Number of leading T-pose frames (CMU conversions put one at frame 0).

    Leading frames with every rotation channel exactly zero count.  So do those of the
    cgspeed form -- the motion joint and its ancestors unrotated and every rotation a
    whole number of degrees (e.g. -21 on the upper legs) -- when the clip's other
    frames are not whole-degree data.
    """
    skel = clip.skeleton
    n = clip.num_frames
    rot_cols = [c for j in range(skel.num_joints) for _, c in skel.rotation_columns(j)]
    if not rot_cols or n == 0:
        return 0
    chain = skel.ancestors(motion_joint(clip))
    chain_cols = [c for j in chain for _, c in skel.rotation_columns(j)]
    rot = clip.motion[:, rot_cols]
    whole = np.all(rot == np.round(rot), axis=1)
    if chain_cols:
        whole &= np.all(clip.motion[:, chain_cols] == 0.0, axis=1)
    n_whole = _leading_true(whole)
    if n_whole < n and whole[n_whole:].mean() < 0.5:
        return n_whole
    return _leading_true(np.all(rot == 0.0, axis=1))


def _leading_true(flags: np.ndarray) -> int:
    return len(flags) if flags.all() else int(np.argmin(flags))


# --------------------------------------------------------------------------------------
# Into the pose-space skeleton (core.skeleton) and Blender's Z-up world
# --------------------------------------------------------------------------------------

# BVH files are +Y up; Blender imports them as (x, y, z)_blender = (x, -z, y)_bvh.
BVH_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def bvh_object_matrix(scale: float = 1.0) -> np.ndarray:
    """Object matrix (4, 4) that puts a +Y-up BVH skeleton into Blender's +Z-up world."""
    matrix = np.eye(4)
    matrix[:3, :3] = scale * BVH_TO_Z_UP
    return matrix


def from_bvh(clip) -> tuple[Skeleton, np.ndarray]:
    """Skeleton and basis (N, J, 4, 4) of a ``BvhClip`` in BVH space.

    ``rest_local = T(offset)``; the basis is ``T(local position - offset) R`` (zero
    translation for joints without position channels; position channels replace the
    offset, as in the Bandai files). World = ``object_matrix @ FK``: use
    ``bvh_object_matrix(scale)`` for Blender's Z-up world.
    """
    bvh_skeleton = clip.skeleton
    offsets = np.asarray(bvh_skeleton.offsets, dtype=float)
    count = len(offsets)
    rest = np.broadcast_to(np.eye(4), (count, 4, 4)).copy()
    rest[:, :3, 3] = offsets
    basis = joint_local_matrices(clip)
    basis[..., :3, 3] -= offsets
    return Skeleton(tuple(bvh_skeleton.names), np.asarray(bvh_skeleton.parents), rest), basis
