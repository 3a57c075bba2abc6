"""spl: pole-centric LiDAR descriptors under sparse, long-range observations (the SPL study)."""

__version__ = "0.1.0"

from pathlib import Path as _Path

from spl.compute import machine as _machine

_machine.apply_portable()  # SPL_PORTABLE=1: before NumPy loads (spl/compute/machine.py)

#: The public data files shipped with the package (see spl/data/README.md).
DATA_DIR = _Path(__file__).resolve().parent / "data"
