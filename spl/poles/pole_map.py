"""Pole maps: a reference map read from its file, two maps matched 1:1, detections merged.

The twin's `poles_gt.csv` or the public NCLT map (`.npz`) is read by `load_pole_map`; `match` pairs
two sets of pole centres optimally 1:1 within a radius (`scipy.optimize.linear_sum_assignment`,
minimum total distance); `single_linkage` clusters centres closer than a radius, transitively.
02_detect scores with them, 03_track reads the reference map, the canopy filter clusters.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from spl.errors import InputFormatError


def load_pole_map(path: str | Path, session: str | None = None) -> pd.DataFrame:
    """Reference poles: pole_id, x, y, radius, type (and presence per session on the twin).

    `poles_gt.csv` (twin) keeps the poles present in `session` when given; an `.npz` with a
    `poleparams` array (the public NCLT map) has no radius or type ("unknown").
    """
    path = Path(path)
    if path.suffix == ".npz":
        with np.load(path) as data:
            if "poleparams" not in data.files:
                raise InputFormatError(f"{path}: no 'poleparams' array (found: {', '.join(data.files)})")
            params = data["poleparams"]
        return pd.DataFrame(
            {
                "pole_id": np.arange(len(params)),
                "x": params[:, 0],
                "y": params[:, 1],
                "radius": np.nan,
                "type": "unknown",
            }
        )
    poles = pd.read_csv(path)
    missing = {"pole_id", "x", "y"} - set(poles.columns)
    if missing:
        raise InputFormatError(f"{path}: missing columns {sorted(missing)}")
    if session is not None and f"in_{session}" in poles.columns:
        poles = poles[poles[f"in_{session}"].astype(bool)]
    if "type" not in poles.columns:
        poles["type"] = "unknown"
    if "radius" not in poles.columns:
        poles["radius"] = np.nan
    return poles.reset_index(drop=True)


def match(det_xy: np.ndarray, ref_xy: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Optimal 1:1 pairs (det index, ref index) with distance <= radius (min total distance)."""
    if len(det_xy) == 0 or len(ref_xy) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    pairs = cKDTree(det_xy).sparse_distance_matrix(cKDTree(ref_xy), radius, output_type="coo_matrix")
    if pairs.nnz == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    rows, inv_r = np.unique(pairs.row, return_inverse=True)
    cols, inv_c = np.unique(pairs.col, return_inverse=True)
    big = radius * 10 + 1.0
    cost = np.full((len(rows), len(cols)), big)
    cost[inv_r, inv_c] = pairs.data
    r, c = linear_sum_assignment(cost)
    ok = cost[r, c] <= radius
    return rows[r[ok]], cols[c[ok]]


def single_linkage(xy: np.ndarray, radius: float) -> np.ndarray:
    """Cluster label of each point: points closer than `radius` share a cluster, transitively."""
    pairs = cKDTree(xy).query_pairs(radius, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(xy), len(xy)))
    return connected_components(graph, directed=False)[1]
