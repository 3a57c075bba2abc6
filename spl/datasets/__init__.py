"""Dataset registry: each loader is a session class with `__len__`/`__getitem__`."""

from spl.datasets.nclt import NCLTSession, Scan, ScanPoints, read_groundtruth, read_scan

#: Layout name -> session class. The twin writes the NCLT layout, so it needs no entry.
DATASETS = {"nclt": NCLTSession}

__all__ = ["DATASETS", "NCLTSession", "Scan", "ScanPoints", "read_groundtruth", "read_scan"]
