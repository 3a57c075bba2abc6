"""glibc's malloc told to keep freed memory for the next block of its size, in every spl process.

By default glibc hands every block above a threshold (128 kB, raised as such blocks are freed,
to at most 32 MB) straight from the kernel and gives it back when it is freed, so each large
NumPy array a loop makes again is fresh memory that faults in and zeroes page by page. A stage
makes such arrays over and over (07's ranking: a chunk's float64 descriptors, every draw's
similarities, ringkey's products), and on the 2-core virtual machine that runs the paper study a
fault is dear: 07's ranking of 8,192 sweep queries spent 23.8 of its 120 CPU seconds in the
kernel, 4.2 with freed blocks kept (`benchmarks/bench_heap.py`).

`keep_freed_memory` raises the threshold to `MMAP_THRESHOLD` (blocks below it come from the heap
and go back to it) and lets the heap's free top grow to `TRIM_THRESHOLD` before it is returned:
a process holds at most that much freed memory beyond what it uses. Speed only: no value a
stage computes depends on where its arrays live. `import spl` calls it; `SPL_MALLOC=default`
leaves glibc's own settings (to compare), and it does nothing where the C library is not glibc.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

MMAP_THRESHOLD = 512 * 2**20
TRIM_THRESHOLD = 512 * 2**20
TOP_PAD = 64 * 2**20  # grown by at least this much at a time: fewer calls to the kernel
# mallopt's parameter numbers (glibc's malloc.h)
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3


def keep_freed_memory() -> bool:
    """Set the thresholds above in this process (a forked child keeps them); True if they were set."""
    if os.environ.get("SPL_MALLOC", "") == "default":
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return False
    if not hasattr(libc, "gnu_get_libc_version"):  # musl, macOS: a mallopt of other meaning or none
        return False
    done = [libc.mallopt(option, value) for option, value in _SETTINGS]
    return all(done)


_SETTINGS = ((_M_MMAP_THRESHOLD, MMAP_THRESHOLD), (_M_TRIM_THRESHOLD, TRIM_THRESHOLD), (_M_TOP_PAD, TOP_PAD))
