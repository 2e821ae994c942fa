"""bench.batch_route.run_child reports the child's own peak memory, not the bench's."""

import sys
import tempfile
from pathlib import Path

import numpy as np

from bench.batch_route import run_child

BIG = 800_000_000  # bytes the bench process holds while the child runs


def test_a_small_child_of_a_big_process_reads_small():
    held = np.ones(BIG // 8)  # touched: resident in this (the parent) process
    with tempfile.TemporaryDirectory() as folder:
        _seconds, peak, stdout = run_child([sys.executable, "-c", "print('ran')"],
                                           Path(folder))
    assert held[-1] == 1.0
    assert stdout.strip() == "ran"
    assert 1e6 < peak < BIG / 4


def test_a_child_that_grows_reads_its_own_growth():
    code = "import numpy as np; a = np.ones(50_000_000); print(a[-1])"  # 400 MB
    with tempfile.TemporaryDirectory() as folder:
        _seconds, peak, _stdout = run_child([sys.executable, "-c", code], Path(folder))
    assert 4e8 < peak < 8e8
