"""The Dask distributed backend of `spl.compute.parallel.imap` (imported only when `parallel.backend: dask`).

One client per process and scheduler address: with `parallel.scheduler` empty, a
`distributed.LocalCluster` of `workers` single-threaded worker processes is started on first
use (its dashboard address printed) and closed when the process exits; otherwise the client
connects to the scheduler of a cluster the user started (`dask scheduler`, `dask worker
tcp://...`) and a scheduler that does not answer within `parallel.connect_timeout_s` is an
error naming the address.
"""

from __future__ import annotations

import atexit
import os
import socket
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from itertools import islice

from spl.config import ParallelConfig
from spl.errors import SplError


class DaskBackendError(SplError):
    """The Dask cluster cannot be used (unreachable scheduler, a worker that cannot see the data)."""


_CLIENTS: dict[tuple[str, int], object] = {}


def client(backend: ParallelConfig, workers: int):
    """The process's client for this scheduler (a LocalCluster of `workers` when it is empty)."""
    key = (backend.scheduler, workers if not backend.scheduler else 0)
    if key in _CLIENTS:
        return _CLIENTS[key]
    import dask
    from distributed import Client, LocalCluster

    dask.config.set(
        {
            "distributed.scheduler.allowed-failures": backend.allowed_failures,
            # The workers' statistical profiler samples every thread every 10 ms and the GIL
            # monitor every 1 ms: measurable on a 2-core machine, and nothing here reads them.
            "distributed.worker.profile.enabled": False,
            "distributed.admin.system-monitor.gil.enabled": False,
        }
    )
    if backend.scheduler:
        try:
            made = Client(backend.scheduler, timeout=f"{backend.connect_timeout_s}s")
        except (OSError, TimeoutError) as exc:
            raise DaskBackendError(
                f"parallel.scheduler: no Dask scheduler answered at {backend.scheduler} within "
                f"{backend.connect_timeout_s:g} s ({type(exc).__name__}: {exc}); start one with `dask scheduler` "
                "and workers with `dask worker <address>`, or leave parallel.scheduler empty for a local cluster"
            ) from exc
    else:
        cluster = LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=40
        )
        made = Client(cluster)
        print(f"dask: LocalCluster of {workers} workers, dashboard {made.dashboard_link}", flush=True)
        atexit.register(_close, made, cluster)
    _CLIENTS[key] = made
    return made


def _close(made, cluster) -> None:
    try:
        made.close()
        cluster.close()
    except Exception:  # noqa: BLE001 - interpreter shutdown: nothing left to report to
        pass


def _run_chunk(fn: Callable, chunk: list) -> list:
    return [fn(item) for item in chunk]


def imap(fn: Callable, items: Iterable, backend: ParallelConfig, workers: int, chunksize: int) -> Iterator:
    """fn(item) in item order, at most `max_in_flight` chunks of `chunksize` items in flight."""
    made = client(backend, workers)
    iterator = iter(items)
    chunks = iter(lambda: list(islice(iterator, max(chunksize, 1))), [])
    for results in _in_order(
        (made.submit(_run_chunk, fn, chunk, pure=False) for chunk in chunks), _limit(made, backend)
    ):
        yield from results


def _limit(made, backend: ParallelConfig) -> int:
    """Futures in flight at once: `max_in_flight`, or 4 per worker of the cluster."""
    return backend.max_in_flight or 4 * max(len(made.scheduler_info().get("workers", {})), 1)


def _in_order(futures: Iterator, limit: int) -> Iterator:
    """The results of `futures` (each submitted as the iterator is advanced) in their order, with at
    most `limit` submitted and not yet yielded; those left when the caller stops are cancelled."""
    pending: deque = deque()
    try:
        for future in futures:
            pending.append(future)
            if len(pending) >= limit:
                oldest = pending.popleft()
                yield oldest.result()
                oldest.release()
        while pending:
            oldest = pending.popleft()
            yield oldest.result()
            oldest.release()
    finally:
        for future in pending:  # after a failure or an early stop: the rest are not wanted
            future.cancel()


def _can_list(folder: str) -> tuple[str, bool]:
    return socket.gethostname(), os.path.isdir(folder) and os.access(folder, os.R_OK | os.X_OK)


def check_reachable(backend: ParallelConfig, workers: int, folders: list[str]) -> None:
    """Every worker must see every folder under the same path (a shared filesystem)."""
    made = client(backend, workers)
    for folder in folders:
        answers = made.run(_can_list, folder)
        missing = [f"{address} ({host})" for address, (host, ok) in answers.items() if not ok]
        if missing:
            raise DaskBackendError(
                f"Dask worker {missing[0]} cannot read {folder}: workers read scans by path, so every worker "
                "needs the session folders under the same path (a shared filesystem or identical copies)"
                + (f"; {len(missing) - 1} more workers too" if len(missing) > 1 else "")
            )


#: The set-ups a worker process has run (`_set_up_and_run`), by the key of the map that asked for them.
_SET_UP: set[str] = set()


def _set_up_and_run(fn: Callable, item, key: str, initializer: Callable, initargs: tuple):
    """fn(item) on a worker, after `initializer(*initargs)` once per worker and map (`key`): what a
    local pool's initializer does once per process."""
    if key not in _SET_UP:
        initializer(*initargs)
        _SET_UP.add(key)
    return fn(item)


def imap_set_up(
    fn: Callable,
    items: Iterable,
    backend: ParallelConfig,
    workers: int,
    initializer: Callable,
    initargs: tuple,
    resources: dict[str, float] | None = None,
) -> Iterator:
    """fn(item) in item order, one task per item, each worker set up by `initializer(*initargs)`
    before its first task of this map: the arguments are sent to every worker once (scattered),
    not with every task. At most `max_in_flight` tasks in flight (0: 4 per worker); `resources`
    (e.g. {"GPU": 1}) are what each task needs of a worker (`dask worker --resources GPU=1`). A
    task whose worker dies is rerun elsewhere (`allowed_failures`): set-up and task run there again."""
    import uuid

    made = client(backend, workers)
    key = uuid.uuid4().hex
    [shared] = made.scatter([initargs], broadcast=True, hash=False)
    tasks = (
        made.submit(_set_up_and_run, fn, item, key, initializer, shared, pure=False, resources=resources or None)
        for item in items
    )
    try:
        yield from _in_order(tasks, _limit(made, backend))
    finally:
        shared.release()
