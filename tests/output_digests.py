"""The quick study's pinned digests: what a refactor must not change, per numerical platform.

`tests/quick_digests.json` holds, per platform key (spl/machine.py: the library versions and the
kernels they select on this CPU), the digests of the quick study's key outputs (spl/digests.py)
computed on such a platform. A platform without a pin is checked against the reference
platform's values with measured tolerances instead (tests/cross_platform.py).

When a change is *meant* to alter results, regenerate this platform's pin (and drop the others,
which it makes stale) and say why in the commit message:

    SPL_UPDATE_DIGESTS=1 .venv/bin/python -m pytest tests/test_e2e.py -k pinned

To add a pin for another platform without changing results, run the same with
SPL_UPDATE_DIGESTS=add on it.
"""

from __future__ import annotations

from pathlib import Path

PINNED = Path(__file__).with_name("quick_digests.json")
