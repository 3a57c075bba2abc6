"""Peak memory of a stage: the resident set of this process and its worker processes, together.

A stage's per-scan work runs in pool workers (children) whose memory the parent's own peak
does not show, so a background thread samples the resident set size of the whole process tree
(this process plus every descendant, via psutil) every `interval` seconds while the stage
computes; the peak of those sums is what the manifest records (`peak_rss_bytes`). This
process's own peak is exact on Linux (VmHWM, reset at the start through /proc/self/clear_refs)
and is taken when it is larger than every sample. Dask workers of another machine are not in
the tree and are not counted.
"""

from __future__ import annotations

import threading
from pathlib import Path

import psutil

CLEAR_REFS = Path("/proc/self/clear_refs")
STATUS = Path("/proc/self/status")


def _tree_rss(process: psutil.Process) -> int:
    total = 0
    for p in [process, *process.children(recursive=True)]:
        try:
            total += p.memory_info().rss
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue  # a worker that ended between listing and reading
    return total


def _own_peak() -> int:
    """VmHWM of this process in bytes (0 where /proc does not say)."""
    try:
        for line in STATUS.read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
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
            self.bytes = max(self.bytes, _tree_rss(self._process))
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
        self.bytes = max(self.bytes, _tree_rss(self._process), _own_peak())
