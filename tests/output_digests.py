"""The quick study's pinned digests: what a refactor must not change, on every x86-64-v3 machine.

`tests/quick_digests.json` holds the digests of the quick study's key outputs (spl/runs/digests.py)
under the portable mode (`reference`: spl/compute/machine.py caps every library at x86-64-v3, which the
suite runs in, tests/conftest.py): an AVX2 machine's native kernels and an AVX-512 machine's
capped ones make these bytes. A native platform may add a pin of its own beside it; a native run
without one is checked against the portable pin's values with measured tolerances
(tests/cross_platform.py).

When a change is *meant* to alter results, regenerate the pin (and drop the others, which it
makes stale) and say why in the commit message:

    SPL_PORTABLE=1 SPL_UPDATE_DIGESTS=1 .venv/bin/python -m pytest tests/test_e2e.py -k pinned

To add a pin for a native platform without changing results, run the same with SPL_PORTABLE=0
SPL_UPDATE_DIGESTS=add on it.
"""

from __future__ import annotations

from pathlib import Path

PINNED = Path(__file__).with_name("quick_digests.json")
