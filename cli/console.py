"""What a batch run shows: one line per clip on stdout, Blender's chatter hidden, and on a
terminal a progress counter with an estimate of the time left on stderr.

Blender's importer and exporters print to the process's stdout and stderr from Python and
from C (``zero length bone found``, bare timings, temporary file names); ``quiet()``
points both file descriptors at a temporary file for the duration, so none of it reaches
the terminal unless ``--verbose``.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import time


@contextlib.contextmanager
def quiet(enabled: bool = True):
    """Inside: whatever this process writes to stdout and stderr (Python's streams, or C
    on file descriptors 1 and 2) is kept out of the terminal. Yields a function that
    returns what was written."""
    if not enabled:
        yield lambda: ""
        return
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile() as sink:
        text = open(sink.fileno(), "w", encoding="utf-8", errors="replace", closefd=False)
        os.dup2(sink.fileno(), 1)
        os.dup2(sink.fileno(), 2)

        def captured() -> str:
            text.flush()
            sink.seek(0)
            return sink.read().decode("utf-8", errors="replace")

        try:
            with contextlib.redirect_stdout(text), contextlib.redirect_stderr(text):
                yield captured
        finally:
            text.flush()
            text.close()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for descriptor in saved:
                os.close(descriptor)


def duration(seconds: float) -> str:
    """``m:ss`` (or ``h:mm:ss``) of a number of seconds."""
    seconds = max(0, int(round(seconds)))
    hours, rest = divmod(seconds, 3600)
    minutes, seconds = divmod(rest, 60)
    return f"{hours}:{minutes:02d}:{seconds:02d}" if hours else f"{minutes}:{seconds:02d}"


class Progress:
    """``[done/total] elapsed, about ETA left`` on ``stream`` (stderr), redrawn in place,
    shown only when the stream is a terminal. ``clear()`` before printing a clip's line,
    ``show()`` after it."""

    def __init__(self, total: int, stream=None, enabled: bool | None = None) -> None:
        self.total = total
        self.done = 0
        self.stream = stream or sys.stderr
        self.started = time.monotonic()
        isatty = getattr(self.stream, "isatty", lambda: False)
        self.enabled = isatty() if enabled is None else enabled
        self.shown = False

    def text(self) -> str:
        elapsed = time.monotonic() - self.started
        line = f"[{self.done}/{self.total}] {duration(elapsed)} elapsed"
        if 0 < self.done < self.total:
            left = elapsed / self.done * (self.total - self.done)
            line += f", about {duration(left)} left"
        return line

    def clear(self) -> None:
        if self.enabled and self.shown:
            self.stream.write("\r\033[K")
            self.stream.flush()
            self.shown = False

    def show(self) -> None:
        if self.enabled:
            self.stream.write("\r\033[K" + self.text())
            self.stream.flush()
            self.shown = True

    def step(self, line: str) -> None:
        """One clip done: its ``line`` on stdout, the counter redrawn below it."""
        self.done += 1
        self.clear()
        print(line, flush=True)
        if self.done < self.total:
            self.show()
