"""spl's heap settings (spl/compute/heap.py): freed large blocks are reused, never faulted in again."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from spl.compute import heap

#: Make a 64 MB array, free it, make and fill it again: the page faults of the second filling.
_REFILL = """
import json, resource
import numpy as np
from spl.compute import heap
heap.keep_freed_memory()
a = np.ones(8 * 2**20); del a
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
a = np.ones(8 * 2**20)
print(json.dumps(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before))
"""


def _clean_env() -> dict[str, str]:
    """The environment without anything that tunes or replaces malloc."""
    return {
        k: v
        for k, v in os.environ.items()
        if not k.startswith(("SPL_MALLOC", "MALLOC_", "GLIBC_TUNABLES", "LD_PRELOAD"))
    }


def _refill_faults(malloc: str | None) -> int:
    env = _clean_env()
    if malloc:
        env["SPL_MALLOC"] = malloc
    out = subprocess.run([sys.executable, "-c", _REFILL], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif((heap.glibc_version() or (0, 0)) < heap.OLDEST_GLIBC, reason="glibc 2.35 or later")
def test_a_freed_large_array_is_made_again_without_page_faults():
    huge_pages = 8 * 2**20 * 8 // 2**21  # NumPy asks for 2 MB pages for large arrays; 4 kB ones fault more
    assert _refill_faults(None) <= 2  # the freed block reused: its pages are still there
    assert _refill_faults("default") >= huge_pages // 2  # glibc's own: unmapped when freed, faulted in again


def test_the_default_is_left_alone_when_asked(monkeypatch):
    monkeypatch.setenv("SPL_MALLOC", "default")
    assert heap.keep_freed_memory() is False


def test_the_glibc_version_is_read_as_numbers():
    version = heap.glibc_version()
    if sys.platform.startswith("linux") and version is not None:
        assert version >= (2, 17) and all(isinstance(part, int) for part in version)


@pytest.mark.skipif(
    (heap.glibc_version() or (0, 0)) < heap.OLDEST_GLIBC, reason="glibc 2.35 or later keeps freed blocks"
)
def test_a_stage_gives_back_what_it_freed(tmp_path):
    """After a stage, the process holds none of the blocks the stage freed (a notebook's kernel)."""
    out = subprocess.run(
        [sys.executable, "-c", _RELEASE], env=_clean_env(), capture_output=True, text=True, check=True, cwd=tmp_path
    )
    kept, released = json.loads(out.stdout.strip().splitlines()[-1])
    assert kept > 200 and released < kept - 200  # MB of freed heap resident before and after the trim


_RELEASE = """
import json, os
import numpy as np
from spl.compute import heap
heap.keep_freed_memory()
PAGE = os.sysconf("SC_PAGE_SIZE")
def resident():
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * PAGE / 2**20
base = resident()
blocks = [np.ones(32 * 2**20 // 8) for _ in range(8)]  # 256 MB in blocks of 32 MB, below the threshold
del blocks
kept = resident() - base
heap.release_freed_memory()
print(json.dumps([kept, resident() - base]))
"""
