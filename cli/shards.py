"""Farm shards: ``--shard K/N`` picks the K-th of N disjoint parts of a run's clips.

A clip's shard is a hash of its file name (CRC-32, the same on every machine and Python),
so the parts never overlap, together hold every clip, and do not change when clips are
added to or removed from the library: each clip stays in its shard. Shards are balanced
on average, not exactly (a part of a small folder may be empty).
"""

from __future__ import annotations

import re
import zlib
from pathlib import Path

_SHARD = re.compile(r"\s*(\d+)\s*/\s*(\d+)\s*")


def parse_shard(text: str) -> tuple[int, int]:
    """``"K/N"`` as ``(K, N)`` with 1 <= K <= N; ValueError otherwise."""
    match = _SHARD.fullmatch(text)
    if not match:
        raise ValueError(f"--shard {text!r}: use K/N, e.g. 3/8 (the third of eight parts)")
    index, count = int(match.group(1)), int(match.group(2))
    if not 1 <= index <= count:
        raise ValueError(f"--shard {text}: K must be 1 to N ({count})")
    return index, count


def shard_of(path: Path, count: int) -> int:
    """The shard (1..count) a clip belongs to, from its file name."""
    return zlib.crc32(Path(path).name.encode("utf-8")) % count + 1


def in_shard(paths, index: int, count: int) -> list:
    """The paths of shard ``index`` of ``count``, in their given order."""
    return [path for path in paths if shard_of(path, count) == index]
