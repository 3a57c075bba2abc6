"""spl's heap settings (spl/heap.py): freed large blocks are reused, never faulted in again."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from spl import heap

#: Make a 64 MB array, free it, make and fill it again: the page faults of the second filling.
_REFILL = """
import json, resource
import numpy as np
import spl
a = np.ones(8 * 2**20); del a
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
a = np.ones(8 * 2**20)
print(json.dumps(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before))
"""


def _refill_faults(malloc: str | None) -> int:
    env = {k: v for k, v in os.environ.items() if k != "SPL_MALLOC"}
    if malloc:
        env["SPL_MALLOC"] = malloc
    out = subprocess.run([sys.executable, "-c", _REFILL], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_a_freed_large_array_is_made_again_without_page_faults():
    huge_pages = 8 * 2**20 * 8 // 2**21  # NumPy asks for 2 MB pages for large arrays; 4 kB ones fault more
    assert _refill_faults(None) <= 2  # the freed block reused: its pages are still there
    assert _refill_faults("default") >= huge_pages // 2  # glibc's own: unmapped when freed, faulted in again


def test_the_default_is_left_alone_when_asked(monkeypatch):
    monkeypatch.setenv("SPL_MALLOC", "default")
    assert heap.keep_freed_memory() is False
