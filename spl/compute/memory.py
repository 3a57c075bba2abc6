"""Peak memory of a stage: the resident memory of this process and its worker processes, together.

A stage's per-scan work runs in pool workers (children) whose memory the parent's own peak
does not show, so a background thread watches the whole process tree (this process plus every
descendant, via psutil) while the stage computes; the peak of the tree's sums is what the
manifest records (`peak_rss_bytes`). Each process counts its proportional set size (PSS: a page
shared by n processes counts 1/n in each), where /proc gives it: a forked worker maps its
parent's pages without copying them, and summing resident set sizes counted them once per
process (08's three processes read 8.2 GB so, the same pages thrice). This process's own peak
(VmHWM, reset at the start through /proc/self/clear_refs; exact on Linux, less the pages it
shares with other processes at the end) is taken when it is larger than every sample: the tree
holds at least its pages. Dask workers of another machine are not in the tree and are not counted.

Reading a process's PSS is dear: the kernel walks its page tables (/proc/<pid>/smaps_rollup,
11.7 ms of system time for a 650 MB training worker), and reading the tree's every 0.2 s cost
the paper study ~330 CPU seconds, 8 % of all it did (05: 206 s of system time). Its resident set
size is cheap (/proc/<pid>/statm, ~20 us). So every `interval` the sampler reads each process's
RSS, and reads the tree's PSS when it is likely to have grown: a process came or went, one's RSS
rose more than `margin` above what it was at the last PSS read (the pages it maps), or `refresh`
seconds passed. Between reads the tree can grow by `margin` per process unseen (8 MB each,
against peaks of 1-5 GB), and for up to `refresh` seconds by what no resident set shows: pages
that stop being shared (a forked worker writing its parent's pages, copy on write; another
process unmapping what it shared). The tree is listed every `LIST_EVERY` ticks, so a new worker
is first counted up to a second after it starts, and one that lives less is not; and any
sampling misses what comes and goes between two ticks.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import psutil

CLEAR_REFS = Path("/proc/self/clear_refs")
STATUS = Path("/proc/self/status")
MARGIN = 8 * 2**20  # RSS growth of one process that makes the tree's PSS worth reading again
REFRESH = 5.0  # seconds: the PSS is read at least this often
LIST_EVERY = 5  # ticks between two listings of the tree (psutil walks every process of the machine)

_GONE = (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess)


def _tree(process: psutil.Process) -> list[psutil.Process]:
    try:
        return [process, *process.children(recursive=True)]
    except _GONE:
        return [process]


def _tree_resident(process: psutil.Process) -> int:
    """Bytes resident for the process tree, each shared page counted once (PSS; RSS without it)."""
    return _sum_resident(_tree(process))


def _sum_resident(processes: list[psutil.Process]) -> int:
    total = 0
    for p in processes:
        try:
            total += _resident(p)
        except _GONE:
            continue  # a worker that ended between listing and reading
    return total


def _resident(process: psutil.Process) -> int:
    try:
        return process.memory_full_info().pss  # /proc/<pid>/smaps_rollup
    except (AttributeError, psutil.AccessDenied):  # no PSS on this platform, or smaps not readable
        return process.memory_info().rss


def _resident_sets(processes: list[psutil.Process]) -> dict[int, int]:
    """pid -> RSS of each process still there (/proc/<pid>/statm)."""
    sizes = {}
    for p in processes:
        try:
            sizes[p.pid] = p.memory_info().rss
        except _GONE:
            continue
    return sizes


def _own_peak(process: psutil.Process) -> int:
    """VmHWM of this process in bytes (0 where /proc does not say), less what its resident set now
    counts beyond its proportional share: the high-water mark counts pages shared with other
    processes (libraries other Python processes map too) in full, the samples do not."""
    try:
        for line in STATUS.read_text().splitlines():
            if line.startswith("VmHWM:"):
                return max(0, int(line.split()[1]) * 1024 - (process.memory_info().rss - _resident(process)))
    except OSError:
        pass
    return 0


class PeakMemory:
    """`with PeakMemory() as peak: ...` then `peak.bytes`: the sampled peak of the process tree."""

    def __init__(self, interval: float = 0.2, margin: int = MARGIN, refresh: float = REFRESH):
        self.interval, self.margin, self.refresh = interval, margin, refresh
        self.bytes = 0
        self.ticks = 0  # samples of the tree's resident sets
        self.reads = 0  # of those, the ones that read its PSS (what the sampler costs)
        self._stop = threading.Event()
        self._process = psutil.Process()
        self._thread = threading.Thread(target=self._sample, name="spl-peak-memory", daemon=True)

    def _needs_reading(self, sizes: dict[int, int], at_read: dict[int, int], since: float) -> bool:
        return (
            sizes.keys() != at_read.keys()
            or since >= self.refresh
            or any(size > at_read[pid] + self.margin for pid, size in sizes.items())
        )

    def _sample(self) -> None:
        tree: list[psutil.Process] = []
        at_read: dict[int, int] = {}  # pid -> RSS when the PSS was last read
        read_at = -float("inf")
        while True:
            if self.ticks % LIST_EVERY == 0:
                tree = _tree(self._process)
            sizes = _resident_sets(tree)
            self.ticks += 1
            if self._needs_reading(sizes, at_read, time.monotonic() - read_at):
                self.bytes = max(self.bytes, _sum_resident(tree))
                self.reads += 1
                at_read, read_at = sizes, time.monotonic()
            if self._stop.wait(self.interval):
                return

    def __enter__(self) -> PeakMemory:
        try:
            CLEAR_REFS.write_text("5")  # reset VmHWM to the current resident set (Linux >= 4.0)
        except OSError:
            pass
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self.bytes = max(self.bytes, _tree_resident(self._process), _own_peak(self._process))
