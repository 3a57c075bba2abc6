"""Peak memory of a stage: the resident memory of this process and its worker processes, together.

A stage's per-scan work runs in pool workers (children) whose memory the parent's own peak
does not show, so a background thread samples the whole process tree (this process plus every
descendant, via psutil) every `interval` seconds while the stage computes; the peak of those
sums is what the manifest records (`peak_rss_bytes`). Each process counts its proportional set
size (PSS: a page shared by n processes counts 1/n in each), where /proc gives it: a forked
worker maps its parent's pages without copying them, and summing resident set sizes counted
them once per process (08's three processes read 8.2 GB so, the same pages thrice). This
process's own peak (VmHWM, reset at the start through /proc/self/clear_refs; exact on Linux,
less the pages it shares with other processes at the end) is taken when it is larger than every
sample: the tree holds at least its pages. Dask workers
of another machine are not in the tree and are not counted.
"""

from __future__ import annotations

import threading
from pathlib import Path

import psutil

CLEAR_REFS = Path("/proc/self/clear_refs")
STATUS = Path("/proc/self/status")


def _tree_resident(process: psutil.Process) -> int:
    """Bytes resident for the process tree, each shared page counted once (PSS; RSS without it)."""
    total = 0
    for p in [process, *process.children(recursive=True)]:
        try:
            total += _resident(p)
        except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
            continue  # a worker that ended between listing and reading
    return total


def _resident(process: psutil.Process) -> int:
    try:
        return process.memory_full_info().pss  # /proc/<pid>/smaps_rollup
    except (AttributeError, psutil.AccessDenied):  # no PSS on this platform, or smaps not readable
        return process.memory_info().rss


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

    def __init__(self, interval: float = 0.2):
        self.interval = interval
        self.bytes = 0
        self._stop = threading.Event()
        self._process = psutil.Process()
        self._thread = threading.Thread(target=self._sample, name="spl-peak-memory", daemon=True)

    def _sample(self) -> None:
        while True:
            self.bytes = max(self.bytes, _tree_resident(self._process))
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
