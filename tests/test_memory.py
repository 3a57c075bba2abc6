"""spl/compute/memory.py: the peak resident memory of a stage's process tree."""

from __future__ import annotations

import multiprocessing

import numpy as np
import psutil

from spl.compute.memory import PeakMemory


def _own_pss() -> int:
    """This process's own proportional set size: the baseline of the tests below. A baseline of the
    whole tree would count children of this test process (another test's pool winding down) that
    may be gone by the time the sample under test is taken."""
    return psutil.Process().memory_full_info().pss


def _hold(megabytes: int) -> int:
    block = np.ones(megabytes * 1024 * 1024 // 8)  # touched, so resident
    return int(block.size)


def test_the_peak_sees_an_allocation_that_is_gone_by_the_end():
    before = _own_pss()
    with PeakMemory(interval=0.01) as peak:
        _hold(600)  # above spl.compute.heap.MMAP_THRESHOLD: never a freed block this process kept
    assert peak.bytes > before + 550 * 1024 * 1024


def test_the_peak_counts_worker_processes():
    alone = _own_pss()
    ctx = multiprocessing.get_context("fork")
    with PeakMemory(interval=0.01) as peak, ctx.Pool(1) as pool:
        pool.map(_hold_long, [400])
    assert peak.bytes > alone + 300 * 1024 * 1024


def _hold_long(megabytes: int) -> int:
    import time

    block = np.ones(megabytes * 1024 * 1024 // 8)
    time.sleep(0.3)  # long enough for a sample of the worker
    return int(block.size)


_INHERITED: list[np.ndarray] = []


def _read_inherited(_: int) -> float:
    import time

    total = float(_INHERITED[0].sum())  # every page read, none written: still the parent's pages
    time.sleep(0.3)
    return total


def test_pages_forked_workers_only_read_count_once():
    """Two forked workers reading a 400 MB array of their parent: resident set sizes summed would
    count it three times (1,200 MB), proportional set sizes once."""
    _INHERITED.append(np.ones(400 * 1024 * 1024 // 8))
    try:
        with PeakMemory(interval=0.01) as holding:
            pass
        ctx = multiprocessing.get_context("fork")
        with PeakMemory(interval=0.01) as peak, ctx.Pool(2) as pool:
            assert pool.map(_read_inherited, [0, 1], chunksize=1) == [_INHERITED[0].size] * 2
    finally:
        _INHERITED.clear()
    assert holding.bytes > 400 * 1024 * 1024
    assert peak.bytes < holding.bytes + 250 * 1024 * 1024


def test_a_tree_that_does_not_grow_is_not_read_again_until_the_refresh():
    # reading the PSS walks a process's page tables (~12 ms for a training worker): a steady tree is
    # read once, then every `refresh` seconds, while its resident sets are sampled every tick
    import time

    with PeakMemory(interval=0.01, refresh=60.0) as steady:
        time.sleep(0.5)
    assert steady.ticks >= 20 and steady.reads <= 3  # 1, unless a child of this process came or went
    with PeakMemory(interval=0.01, refresh=0.1) as refreshed:
        time.sleep(0.5)
    assert 3 <= refreshed.reads < refreshed.ticks


def test_growth_beyond_the_margin_is_read_at_the_next_tick():
    import time

    baseline = _own_pss()
    with PeakMemory(interval=0.01, refresh=60.0) as peak:
        time.sleep(0.05)
        block = np.ones(200 * 1024 * 1024 // 8)  # 200 MB, touched
        # The next tick is due in 0.01 s; on a loaded machine the sampler's thread may run later
        # (a CI run beside a study read once in 0.1 s), so wait for it, up to a bound, not a fixed time.
        deadline = time.monotonic() + 10.0
        while peak.reads < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        reads_while_held, held = peak.reads, peak.bytes
        del block
        time.sleep(0.05)
    assert reads_while_held >= 2
    assert held > baseline + 100 * 1024 * 1024  # a sample saw it while it was held
