"""Digests of a quick study's key outputs: what a refactor must not change.

Tables are digested by content (column names, dtypes and every value, row order included),
not by file bytes, so a library that writes the same table with other metadata does not
count as a change; arrays by their dtype, shape and bytes.

When a change is *meant* to alter results, regenerate the pinned file and say why in the
commit message:

    SPL_UPDATE_DIGESTS=1 .venv/bin/python -m pytest tests/test_e2e.py -k digests
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pandas as pd

PINNED = Path(__file__).with_name("quick_digests.json")

#: (stage folder, file) of the outputs pinned; embeddings of the trained methods and the baseline.
KEY_OUTPUTS = (
    ("02_detect", "detections.parquet"),
    ("03_track", "tracks.parquet"),
    ("03_track", "landmarks.parquet"),
    ("03_track", "observations.parquet"),
    ("04_pole_image", "images.npy"),
    ("04_pole_image", "image_stats.parquet"),
    ("05_train", "sl/seed0/embeddings.npy"),
    ("05_train", "cl/seed0/embeddings.npy"),
    ("05_train", "random/seed0/embeddings.npy"),
    ("06_range_analysis", "ranks.parquet"),
    ("06_range_analysis", "recall_overall.csv"),
    ("06_range_analysis", "recall_by_range.csv"),
    ("06_range_analysis", "recall_paired.csv"),
    ("07_range_sweep", "observations.parquet"),
    ("07_range_sweep", "images.npy"),
    ("07_range_sweep", "ranks.parquet"),
    ("07_range_sweep", "recall_by_distance.csv"),
)


def table_digest(frame: pd.DataFrame) -> str:
    h = hashlib.sha256()
    h.update(json.dumps([[str(c), str(t)] for c, t in frame.dtypes.items()]).encode())
    h.update(pd.util.hash_pandas_object(frame, index=False).to_numpy().tobytes())
    return h.hexdigest()


def array_digest(array: np.ndarray) -> str:
    h = hashlib.sha256()
    h.update(f"{array.dtype.str}{array.shape}".encode())
    h.update(np.ascontiguousarray(array).tobytes())
    return h.hexdigest()


def digest(path: Path) -> str:
    if path.suffix == ".npy":
        return array_digest(np.load(path, mmap_mode="r"))
    frame = pd.read_parquet(path) if path.suffix == ".parquet" else pd.read_csv(path)
    return table_digest(frame)


def run_digests(run_dir: Path) -> dict[str, str]:
    return {f"{stage}/{name}": digest(Path(run_dir) / stage / name) for stage, name in KEY_OUTPUTS}
