"""Stage 01_decode: every session's scans with their interpolated world pose (`stage.py`), and
its figures (`figures.py`). The byte codec and the session reader are `spl.datasets.nclt`."""
