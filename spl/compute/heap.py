"""glibc's malloc told to keep freed memory for the next block of its size, where that pays.

By default glibc hands every block above a threshold (128 kB, raised as such blocks are freed,
to at most 32 MB) straight from the kernel and gives it back when it is freed, so each large
NumPy array a loop makes again is fresh memory that faults in and zeroes page by page. A stage
makes such arrays over and over (07's ranking: a chunk's float64 descriptors, every draw's
similarities, ringkey's products), and on the 2-core virtual machine that runs the paper study a
fault is dear: 07's ranking of 8,192 sweep queries spent 17–24 of its ~120 CPU seconds in the
kernel, 4 with freed blocks kept (`benchmarks/bench_heap.py`).

`keep_freed_memory` raises the threshold to `MMAP_THRESHOLD` (blocks below it come from the heap
and go back to it) and lets the heap's free top grow to `TRIM_THRESHOLD` before it is returned.
The price is memory: a freed block stays resident until a block of its size is made again (at
the heap's top up to `TRIM_THRESHOLD`, below a live block for as long as that lives). Set in
every process, it cost the paper study's 07 2 GB of peak memory (5.44 GB against 3.40), so it is
set only where it was measured to pay and where the memory is bounded, in the spawned workers
that ask for it (`parallel.imap_spawned(..., keep_freed_memory=True)`): 05's training workers (a
step's tensors, made again every step; ×1.11 on two jobs) and 07's ranking workers, which give
back every free page after each job or task (`release_freed_memory`, glibc's `malloc_trim`). The
pipeline also gives back what a stage freed before and after it computes, so a stage's peak
memory counts its own blocks.

Speed only: no value depends on where an array lives (the quick study's pinned digests and the
paper run's outputs are the same bytes). `SPL_MALLOC=default` leaves glibc's settings (to
compare). It needs glibc 2.35 or later (older ones refuse a threshold above 32 MB: then nothing
is changed) and does nothing on another C library.
"""

from __future__ import annotations

import ctypes
import functools
import os

MMAP_THRESHOLD = 512 * 2**20
TRIM_THRESHOLD = 512 * 2**20
TOP_PAD = 64 * 2**20  # grown by at least this much at a time: fewer calls to the kernel
OLDEST_GLIBC = (2, 35)  # before it, mallopt refuses an mmap threshold above 32 MB
# mallopt's parameter numbers (glibc's malloc.h)
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3


def glibc_version() -> tuple[int, int] | None:
    """(major, minor) of the glibc this process runs on; None for another C library."""
    try:
        text = os.confstr("CS_GNU_LIBC_VERSION") or ""  # "glibc 2.36"
    except (ValueError, OSError):
        return None
    name, _, version = text.partition(" ")
    parts = version.split(".")
    if name != "glibc" or len(parts) < 2 or not all(p.isdigit() for p in parts[:2]):
        return None
    return int(parts[0]), int(parts[1])


@functools.cache  # looked up once: each ranking task and each stage gives memory back through it
def _libc() -> ctypes.CDLL | None:
    version = glibc_version()
    if version is None or version < OLDEST_GLIBC:
        return None
    return ctypes.CDLL(None)  # the process's own symbols: glibc's mallopt and malloc_trim


def keep_freed_memory() -> bool:
    """Set the thresholds above in this process (a forked child keeps them); True if they were set."""
    if os.environ.get("SPL_MALLOC", "") == "default":
        return False
    libc = _libc()
    if libc is None:
        return False
    # the threshold first: a refused one must not leave the others (each fixes the threshold where it is)
    if not libc.mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD):
        return False
    return bool(libc.mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD) and libc.mallopt(_M_TOP_PAD, TOP_PAD))


def release_freed_memory() -> None:
    """Give every free page of the heap back to the kernel (whatever the thresholds)."""
    libc = _libc()
    if libc is not None:
        libc.malloc_trim(ctypes.c_size_t(0))
