"""The batch CLI's Blender-free parts: farm shards, the progress counter, quiet output."""

from __future__ import annotations

import io
import os
import sys

import pytest
from hypothesis import given
from hypothesis import strategies as st

from cli import console, shards

names = st.lists(st.text("abcdefghij_0123456789", min_size=1, max_size=12).map(
    lambda stem: f"{stem}.bvh"), unique=True, max_size=60)


@given(names, st.integers(1, 9))
def test_every_clip_is_in_exactly_one_shard(clips, count):
    parts = [shards.in_shard(clips, index, count) for index in range(1, count + 1)]
    assert sorted(sum(parts, [])) == sorted(clips)
    for index, part in enumerate(parts, start=1):
        assert all(shards.shard_of(clip, count) == index for clip in part)


@given(names, names, st.integers(1, 9))
def test_a_clip_keeps_its_shard_when_the_library_grows(clips, more, count):
    before = {clip: shards.shard_of(clip, count) for clip in clips}
    library = clips + [clip for clip in more if clip not in before]
    for index in range(1, count + 1):
        part = shards.in_shard(library, index, count)
        assert all(before.get(clip, index) == index for clip in part)


def test_shard_of_depends_on_the_file_name_alone():
    assert shards.shard_of("/farm/a/walk_01.bvh", 7) == shards.shard_of("walk_01.bvh", 7)
    assert shards.shard_of("walk_01.bvh", 1) == 1


@pytest.mark.parametrize("text", ["0/4", "5/4", "3", "a/b", "1/0", "-1/3", "2/3/4"])
def test_bad_shards_are_refused(text):
    with pytest.raises(ValueError, match="--shard"):
        shards.parse_shard(text)


def test_shard_parses():
    assert shards.parse_shard("3/8") == (3, 8)
    assert shards.parse_shard(" 1 / 1 ") == (1, 1)


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_counts_with_an_estimate_on_a_terminal(capsys):
    stream = Terminal()
    progress = console.Progress(3, stream)
    progress.show()
    progress.step("ok   a.bvh")
    shown = stream.getvalue()
    assert "[1/3]" in shown and "left" in shown
    progress.step("ok   b.bvh")
    progress.step("ok   c.bvh")
    assert stream.getvalue().endswith("\r\033[K")  # the counter is cleared at the end
    assert capsys.readouterr().out.splitlines() == ["ok   a.bvh", "ok   b.bvh", "ok   c.bvh"]


def test_progress_is_silent_off_a_terminal(capsys):
    stream = io.StringIO()
    progress = console.Progress(2, stream)
    progress.show()
    progress.step("ok   a.bvh")
    progress.step("ok   b.bvh")
    assert stream.getvalue() == ""
    assert capsys.readouterr().out.splitlines() == ["ok   a.bvh", "ok   b.bvh"]


@pytest.mark.parametrize(("seconds", "text"), [(0, "0:00"), (59.6, "1:00"), (3725, "1:02:05")])
def test_duration(seconds, text):
    assert console.duration(seconds) == text


def test_quiet_keeps_c_level_output_off_the_terminal(capfd):
    with console.quiet() as captured:
        os.write(1, b"zero length bone found: Hips\n")
        os.write(2, b"Done in 0.1174\n")
        print("parsing bvh 'walk.bvh'...")
        sys.stdout.flush()
        held = captured()
    print("ok   walk.bvh")
    out, err = capfd.readouterr()
    assert out == "ok   walk.bvh\n" and err == ""
    assert "zero length bone found" in held and "Done in" in held and "parsing bvh" in held


def test_quiet_off_lets_everything_through(capfd):
    with console.quiet(False):
        os.write(1, b"chatter\n")
    assert capfd.readouterr().out == "chatter\n"
