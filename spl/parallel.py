"""A local process pool for per-scan work, with a progress bar; in-process when workers == 1.

Tasks are plain picklable functions of one item, so the same work can be handed to a
distributed engine (Dask, Ray, Spark: any `map`) when one machine is not enough.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

from tqdm.auto import tqdm

T = TypeVar("T")
R = TypeVar("R")


def progress_enabled(progress: bool | None = None) -> bool:
    """Progress bars on unless asked otherwise or SPL_PROGRESS=0 (CI logs stay readable)."""
    if progress is not None:
        return progress
    return os.environ.get("SPL_PROGRESS", "1") != "0"


def imap(
    fn: Callable[[T], R],
    items: Iterable[T],
    *,
    workers: int = 1,
    total: int | None = None,
    desc: str = "",
    chunksize: int = 16,
    progress: bool | None = None,
) -> Iterator[R]:
    """Yield fn(item) for every item, in order, on `workers` processes."""
    bar = tqdm(total=total, desc=desc, disable=not progress_enabled(progress), unit="scan")
    try:
        if workers <= 1:
            for item in items:
                yield fn(item)
                bar.update()
            return
        # fork where the platform has it: workers start in milliseconds and a plain script
        # needs no `if __name__ == "__main__"` guard (spawn re-imports the caller's module).
        # Per-scan stages run numpy/Open3D only, which are fork-safe; elsewhere, spawn.
        method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
        ctx = multiprocessing.get_context(method)
        with ctx.Pool(workers) as pool:
            for result in pool.imap(fn, items, chunksize=chunksize):
                yield result
                bar.update()
    finally:
        bar.close()
