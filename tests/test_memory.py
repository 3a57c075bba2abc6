"""spl/memory.py: the peak resident memory of a stage's process tree."""

from __future__ import annotations

import multiprocessing

import numpy as np

from spl.memory import PeakMemory


def _hold(megabytes: int) -> int:
    block = np.ones(megabytes * 1024 * 1024 // 8)  # touched, so resident
    return int(block.size)


def test_the_peak_sees_an_allocation_that_is_gone_by_the_end():
    with PeakMemory(interval=0.01) as before:
        pass
    with PeakMemory(interval=0.01) as peak:
        _hold(300)
    assert peak.bytes > before.bytes + 250 * 1024 * 1024


def test_the_peak_counts_worker_processes():
    with PeakMemory(interval=0.01) as alone:
        pass
    ctx = multiprocessing.get_context("fork")
    with PeakMemory(interval=0.01) as peak, ctx.Pool(1) as pool:
        pool.map(_hold_long, [400])
    assert peak.bytes > alone.bytes + 300 * 1024 * 1024


def _hold_long(megabytes: int) -> int:
    import time

    block = np.ones(megabytes * 1024 * 1024 // 8)
    time.sleep(0.3)  # long enough for a sample of the worker
    return int(block.size)
