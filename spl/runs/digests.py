"""Content digests of a study's outputs: what a refactor must not change, and what tells two
machines apart stage by stage (`spl doctor`, tests/quick_digests.json).

Tables are digested by content (column names, dtypes and every value, row order included),
not by file bytes, so a library that writes the same table with other metadata does not
count as a change; arrays by their dtype, shape and bytes; a twin's session folder by the
bytes of its files.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pandas as pd

from spl import stages

#: (stage folder, file) of a quick run's key outputs; embeddings of the trained methods and the baseline.
KEY_OUTPUTS = (
    (stages.DETECT.name, "detections.parquet"),
    (stages.TRACK.name, "tracks.parquet"),
    (stages.TRACK.name, "landmarks.parquet"),
    (stages.TRACK.name, "observations.parquet"),
    (stages.POLE_IMAGE.name, "images.npy"),
    (stages.POLE_IMAGE.name, "image_stats.parquet"),
    (stages.TRAIN.name, "sl/seed0/embeddings.npy"),
    (stages.TRAIN.name, "cl/seed0/embeddings.npy"),
    (stages.TRAIN.name, "random/seed0/embeddings.npy"),
    (stages.EVALUATE.name, "ranks.parquet"),
    (stages.EVALUATE.name, "recall_overall.csv"),
    (stages.EVALUATE.name, "recall_by_range.csv"),
    (stages.EVALUATE.name, "recall_paired.csv"),
    (stages.RANGE_SWEEP.name, "observations.parquet"),
    (stages.RANGE_SWEEP.name, "images.npy"),
    (stages.RANGE_SWEEP.name, "ranks.parquet"),
    (stages.RANGE_SWEEP.name, "recall_by_distance.csv"),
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
    path = Path(path)
    if path.suffix == ".npy":
        return array_digest(np.load(path, mmap_mode="r"))
    frame = pd.read_parquet(path) if path.suffix == ".parquet" else pd.read_csv(path)
    return table_digest(frame)


def run_digests(run_dir: str | Path) -> dict[str, str]:
    """`stage/file` -> digest of every key output of a quick run."""
    return {f"{stage}/{name}": digest(Path(run_dir) / stage / name) for stage, name in KEY_OUTPUTS}


def folder_digest(folder: str | Path, base: str | Path | None = None, exclude: tuple[str, ...] = ()) -> str:
    """sha256 over the lines "<path>:<sha256 of the file>\\n" of every file under `folder`,
    sorted by path relative to `base` (default `folder`)."""
    folder = Path(folder)
    base = Path(base) if base is not None else folder
    h = hashlib.sha256()
    for path in sorted(p for p in folder.rglob("*") if p.is_file() and p.name not in exclude):
        h.update(f"{path.relative_to(base).as_posix()}:{hashlib.sha256(path.read_bytes()).hexdigest()}\n".encode())
    return h.hexdigest()


def twin_digests(root: str | Path, sessions) -> dict[str, str]:
    """`twin/<session>` -> that session's folder digest (paths relative to the twin's root, as in
    the reference values), and the twin's ground truth files."""
    root = Path(root)
    out = {f"twin/{s}": folder_digest(root / s, base=root) for s in sessions}
    if (root / "ground_truth").is_dir():
        out["twin/ground_truth"] = folder_digest(root / "ground_truth", base=root)
    for name in ("poles_gt.csv", "objects.csv"):
        if (root / name).exists():
            out[f"twin/{name}"] = hashlib.sha256((root / name).read_bytes()).hexdigest()
    return out
