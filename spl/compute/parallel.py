"""Per-scan work mapped in order over a local process pool or Dask distributed, with a progress bar.

Tasks are plain picklable functions of one item. `imap` yields fn(item) for every item in
item order, streaming, whatever the backend (`parallel.backend` in the configuration):

- `local` (default): `workers` processes on this machine (in-process when workers == 1);
- `dask`: a `distributed` cluster (spl/compute/dask_backend.py). Items are submitted in chunks with at
  most `parallel.max_in_flight` chunks in flight, and results are yielded as the oldest chunk
  completes, so no stage ever holds a whole session's results in the client. A worker that
  dies mid-run has its tasks rerun elsewhere (up to `parallel.allowed_failures` times).

The local backend never imports Dask. Its workers run with one BLAS/OpenMP thread each
(`one_thread_per_worker`): the pool is the parallelism, and OpenBLAS's own threads, one set per
worker, spin between calls and starve the other workers of the cores (measured on 2 cores:
two twin workers cast 10 scans/s each with them, 25 without). Dask's nanny does the same for
its workers (`distributed.nanny.pre-spawn-environ`).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import TYPE_CHECKING, TypeVar

from tqdm.auto import tqdm

if TYPE_CHECKING:
    from spl.config import ParallelConfig

T = TypeVar("T")
R = TypeVar("R")


def progress_enabled(progress: bool | None = None) -> bool:
    """Progress bars on unless asked otherwise or SPL_PROGRESS=0 (CI logs stay readable)."""
    if progress is not None:
        return progress
    return os.environ.get("SPL_PROGRESS", "1") != "0"


def one_thread_per_worker() -> None:
    """Pool initializer: this process's BLAS and OpenMP thread pools limited to one thread.

    One BLAS thread is also what a stage's own process computes with (`fixed_threads`): OpenBLAS
    sums a product in an order that depends on its thread count (`spl doctor`: dgemm, sgemm and
    zgemm give other bytes at 1, 2, 3 and 4 threads), so an item gives the same bytes in a worker,
    in the stage's process and on a machine with more cores."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


@contextlib.contextmanager
def fixed_threads(torch_threads: int) -> Iterator[None]:
    """While a stage computes: BLAS at one thread and torch (where loaded) at `torch_threads`,
    whatever the machine's core count or the caller's settings; both restored after.

    Results depend on both counts (see `one_thread_per_worker`; torch's convolution backward sums
    its weight gradient over per-thread partials), so fixing them makes a stage's bytes independent
    of where and beside what it runs."""
    import scipy.linalg  # noqa: F401  SciPy's own OpenBLAS, loaded now so that the limit covers it too
    from threadpoolctl import threadpool_limits

    # torch only where the stage's modules loaded it (05 and 07 do at import): importing it into
    # every stage would add ~200 MB to each process of the pool
    torch = sys.modules.get("torch")
    before = torch.get_num_threads() if torch else None
    try:
        with threadpool_limits(1, user_api="blas"):
            if torch:
                torch.set_num_threads(torch_threads or os.cpu_count() or 1)
            yield
    finally:  # after the BLAS limit's own restore, which resets torch's count too
        if torch:
            torch.set_num_threads(before)


def imap(
    fn: Callable[[T], R],
    items: Iterable[T],
    *,
    workers: int = 1,
    total: int | None = None,
    desc: str = "",
    chunksize: int = 16,
    progress: bool | None = None,
    backend: ParallelConfig | None = None,
    initializer: Callable[..., None] | None = None,
    initargs: tuple = (),
) -> Iterator[R]:
    """Yield fn(item) for every item, in order, on `workers` processes (or the Dask cluster).

    `initializer(*initargs)` sets up each local worker once (and this process, with one worker):
    forked, the workers inherit `initargs` without pickling them; on Dask they are sent to every
    worker once, and the items go one task each. It must not raise: `multiprocessing.Pool`
    replaces a worker whose initializer failed, over and over."""
    bar = tqdm(total=total, desc=desc, disable=not progress_enabled(progress), unit="scan")
    try:
        if backend is not None and backend.backend == "dask":
            from spl.compute import dask_backend

            if initializer is not None:
                results = dask_backend.imap_set_up(
                    fn, items, backend, workers, _start_dask_worker, (initializer, initargs)
                )
            else:
                results = dask_backend.imap(fn, items, backend, workers, chunksize)
            for result in results:
                yield result
                bar.update()
            return
        if workers <= 1:
            if initializer is not None:
                initializer(*initargs)
            for item in items:
                yield fn(item)
                bar.update()
            return
        # fork where the platform has it: workers start in milliseconds and a plain script
        # needs no `if __name__ == "__main__"` guard (spawn re-imports the caller's module).
        # Per-scan stages (and 08's tasks) run numpy/Open3D only, which are fork-safe; elsewhere, spawn.
        method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
        ctx = multiprocessing.get_context(method)
        with ctx.Pool(workers, _start_worker, (initializer, initargs)) as pool:
            for result in pool.imap(fn, items, chunksize=chunksize):
                yield result
                bar.update()
    finally:
        bar.close()


def _start_worker(initializer: Callable[..., None] | None, initargs: tuple) -> None:
    # SIGTERM kills a pool worker (`Pool.terminate`), whatever handler the forked parent installed
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    one_thread_per_worker()
    if initializer is not None:
        initializer(*initargs)


def _start_dask_worker(initializer: Callable[..., None], initargs: tuple) -> None:
    one_thread_per_worker()  # the nanny's environment did this at start; the limit is per process
    initializer(*initargs)


def check_reachable(backend: ParallelConfig | None, workers: int, folders: Sequence[str | os.PathLike]) -> None:
    """With Dask, fail at the start (naming the folder and the worker) when a worker cannot list
    one of `folders`: workers read scans by path, so they need the same paths as the client."""
    if backend is None or backend.backend != "dask" or not folders:
        return
    from spl.compute import dask_backend

    dask_backend.check_reachable(backend, workers, [str(f) for f in folders])


#: Set in a training worker's environment before it starts (OpenMP reads it once, at load): two
#: workers of two torch threads each share 2 cores, and OpenMP's default of spinning between
#: parallel regions would have each worker's idle threads take the other's core.
PASSIVE_OPENMP = {"OMP_WAIT_POLICY": "PASSIVE"}


def fixed_worker_threads(torch_threads: int) -> None:
    """Pool initializer of a torch worker: the thread counts `fixed_threads` gives a stage's own
    process (BLAS 1, torch `torch_threads`), so a job gives the same bytes in a worker and in-process."""
    import torch
    from threadpoolctl import threadpool_limits

    threadpool_limits(1, user_api="blas")
    torch.set_num_threads(torch_threads or os.cpu_count() or 1)


def _start_spawned_worker(initializer: Callable[..., None], initargs: tuple, keep_freed_memory: bool) -> None:
    if keep_freed_memory:
        from spl.compute import heap

        heap.keep_freed_memory()
    initializer(*initargs)


def imap_spawned(
    fn: Callable[[T], R],
    items: Sequence[T],
    *,
    workers: int,
    initializer: Callable[..., None],
    initargs: tuple = (),
    env: dict[str, str] | None = None,
    keep_freed_memory: bool = False,
    backend: ParallelConfig | None = None,
    resources: dict[str, float] | None = None,
) -> Iterator[R]:
    """Yield fn(item) for every item, in order, from `workers` fresh (spawned) processes, each
    set up once by `initializer(*initargs)` (load a scene, fix thread counts); streaming.

    For work that holds state a fork must not copy: torch after its OpenMP pool has run (a fork
    can deadlock), an Open3D scene with its own threads. `env` is set while the workers start
    (they inherit it) and restored after. `keep_freed_memory`: the workers keep freed blocks for
    the next arrays of their size (spl/compute/heap.py; `fn` gives them back with `heap.release_freed_memory`
    where a worker must not hold them between items). One worker or one item runs in this process,
    whose heap is left as it is: it goes on to other work.

    With `backend` Dask, one task per item on the cluster, each worker set up once per map
    (`dask_backend.imap_set_up`; `resources`: what a task needs of a worker, e.g. {"GPU": 1}). `env`
    is then the workers' own (the nanny's, set when they started) and freed memory is left to them."""
    if backend is not None and backend.backend == "dask":
        from spl.compute import dask_backend

        yield from dask_backend.imap_set_up(fn, items, backend, workers, initializer, initargs, resources)
        return
    if workers <= 1 or len(items) <= 1:
        initializer(*initargs)
        for item in items:
            yield fn(item)
        return
    from concurrent.futures import ProcessPoolExecutor

    # not multiprocessing.Pool: a worker whose initializer fails is replaced there, over and over;
    # here the pool breaks and the error reaches the stage
    pool = ProcessPoolExecutor(
        min(workers, len(items)),
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_start_spawned_worker,
        initargs=(initializer, initargs, keep_freed_memory),
    )
    saved = {name: os.environ.get(name) for name in env or {}}
    os.environ.update(env or {})
    try:
        futures = [pool.submit(fn, item) for item in items]  # the workers start here, with `env`
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
    try:
        for future in futures:
            yield future.result()
    finally:  # after a failure (or an early stop) the tasks not yet started are dropped
        pool.shutdown(wait=True, cancel_futures=True)
