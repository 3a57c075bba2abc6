"""spl.compute.parallel's local pool and the twin's spawned casters: one BLAS thread per worker process.

OpenBLAS's own threads, one set per worker, spin between calls and starve the other workers
(measured: two twin workers 10 scans/s each with them, 25 without), so every pool worker runs
with one; the results do not depend on it (the pinned digests in test_e2e).
"""

from __future__ import annotations

import multiprocessing
import os

import numpy as np
import pytest
from threadpoolctl import threadpool_info

from spl.compute import heap, parallel
from spl.config import twin_profile
from spl.twin import writer


def _blas_threads(_item=None) -> list[int]:
    return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]


def test_local_pool_workers_run_one_blas_thread():
    counts = list(parallel.imap(_blas_threads, range(4), workers=2, chunksize=1, progress=False))
    assert len(counts) == 4 and all(c and set(c) == {1} for c in counts), counts


def test_imap_keeps_item_order_on_the_pool():
    assert list(parallel.imap(abs, [-3, 1, -2, 5, -4], workers=2, chunksize=2, progress=False)) == [3, 1, 2, 5, 4]


_HELD: dict = {}


def _hold(value) -> None:
    _HELD["value"] = value


def _held_plus(item: int):
    return _HELD["value"](item), _blas_threads()


def test_imap_sets_the_workers_up_and_forked_workers_inherit_what_cannot_be_pickled():
    offset = 10
    unpicklable = lambda item: item + offset  # noqa: E731  a lambda: pickling it fails
    for workers in (1, 2):
        _HELD.clear()
        out = list(
            parallel.imap(
                _held_plus,
                range(5),
                workers=workers,
                chunksize=1,
                progress=False,
                initializer=_hold,
                initargs=(unpicklable,),
            )
        )
        assert [value for value, _ in out] == [10, 11, 12, 13, 14]
        if workers == 1:  # in-process: set up here
            assert _HELD["value"] is unpicklable
        else:  # in the workers only; they still run one BLAS thread
            assert not _HELD and all(threads and set(threads) == {1} for _, threads in out)


def test_the_twins_spawned_casters_run_one_blas_thread(tmp_path):
    scene = tmp_path / "scene.npz"
    np.savez(
        scene,
        vertices=np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32),
        triangles=np.array([[0, 1, 2]], np.uint32),
        tri_object=np.zeros(1, np.uint32),
        tri_class=np.zeros(1, np.uint8),
        tri_material=np.zeros(1, np.uint8),
    )
    ctx = multiprocessing.get_context("spawn")
    init = (str(scene), twin_profile("quick").to_dict(), 1)
    with ctx.Pool(1, writer._worker_init, init) as pool:
        counts = pool.apply(_blas_threads)
    assert counts and set(counts) == {1}, counts


def test_the_main_process_keeps_its_blas_threads():
    """Only workers are limited: a lone process (workers=1) keeps what the machine gives it."""
    before = _blas_threads()
    assert before
    list(parallel.imap(abs, [-1, -2], workers=2, progress=False))
    assert _blas_threads() == before


def _refill_faults(_item) -> int:
    """Page faults of filling a 64 MB array again after one was made and freed (spl/compute/heap.py)."""
    import resource

    block = np.ones(8 * 2**20)
    del block
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    block = np.ones(8 * 2**20)
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before + int(block[0] - 1)


def _no_setup() -> None:
    pass


@pytest.mark.skipif((heap.glibc_version() or (0, 0)) < heap.OLDEST_GLIBC, reason="glibc 2.35 or later")
def test_only_spawned_workers_that_ask_keep_freed_memory(monkeypatch):
    # what only a process of its own may change: the items of a one-worker call run in the calling
    # process, which goes on to other work, and its heap is left as it is
    for name in [k for k in os.environ if k.startswith(("SPL_MALLOC", "MALLOC_", "GLIBC_TUNABLES", "LD_PRELOAD"))]:
        monkeypatch.delenv(name)  # another allocator or tunable threshold would keep or free otherwise
    huge_pages = 8 * 2**20 * 8 // 2**21  # NumPy asks for 2 MB pages for large arrays; 4 kB ones fault more
    kept = parallel.imap_spawned(_refill_faults, [0, 1], workers=2, initializer=_no_setup, keep_freed_memory=True)
    assert max(kept) <= 2
    default = parallel.imap_spawned(_refill_faults, [0, 1], workers=2, initializer=_no_setup)
    assert min(default) >= huge_pages // 2
    here = parallel.imap_spawned(_refill_faults, [0], workers=1, initializer=_no_setup, keep_freed_memory=True)
    assert min(here) >= huge_pages // 2
