"""Run a Python script (or ``-c CODE``) and write its own peak resident memory at exit.

``python -m bench.peak_child SCRIPT ARGS...`` or ``python -m bench.peak_child -c CODE
ARGS...``: the target runs in this process as ``__main__``; at exit (normal, ``sys.exit``
or ``os._exit``) the process's peak resident set in bytes is written to the file named by
``MOCAP_PATH_PEAK_FILE``.

Why not the parent's ``wait4``/``RUSAGE_CHILDREN`` or ``/usr/bin/time``: on Linux a child's
``ru_maxrss`` starts at the memory of the process image it replaced at ``exec`` (the
kernel keeps the larger of the old image's high-water mark and the new one), and with
``vfork`` (Python's ``subprocess``) that old image is the parent itself, so a bench process
that once held 8 GB reports 8 GB for every child. ``VmHWM`` in ``/proc/self/status`` is the
high-water mark of this process image alone.
"""

from __future__ import annotations

import atexit
import os
import resource
import runpy
import sys
from pathlib import Path

PEAK_FILE = "MOCAP_PATH_PEAK_FILE"


def own_peak_bytes() -> float:
    """This process image's peak resident set (bytes): ``VmHWM``, else ``ru_maxrss``."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    return float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024.0


def _report() -> None:
    target = os.environ.get(PEAK_FILE)
    if target:
        Path(target).write_text(f"{own_peak_bytes():.0f}\n")


def main(argv: list[str]) -> None:
    if not argv:
        raise SystemExit("usage: python -m bench.peak_child (SCRIPT | -c CODE) [ARGS...]")
    atexit.register(_report)
    real_exit = os._exit

    def reporting_exit(code: int) -> None:  # batch.py ends a bpy process by os._exit
        _report()
        real_exit(code)

    os._exit = reporting_exit
    if argv[0] == "-c":
        sys.argv = ["-c", *argv[2:]]
        exec(compile(argv[1], "<string>", "exec"), {"__name__": "__main__"})  # noqa: S102
        return
    sys.argv = list(argv)
    sys.path[0] = str(Path(argv[0]).resolve().parent)
    runpy.run_path(argv[0], run_name="__main__")


if __name__ == "__main__":
    main(sys.argv[1:])
