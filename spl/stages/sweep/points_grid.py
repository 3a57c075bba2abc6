"""Recall over distance x points on the pole, from the clear sweep and its occluded copies together.

Distance and sparsity are confounded along a route (a far pole is a sparse one); the sweep holds
distance fixed and the occluders (spl/stages/sweep/occluders.py) make a near pole sparse, so every
cell of distance x points fills. A row's points are those the cast left on the *pole* (the true
variant's cut of that position or copy), for both variants: a `detected` row whose pole the
detector missed counts as a miss in the band of the points it had. Cells are given at each sweep
distance and over 06's range bins (`evaluate.range_edges`: the paper's (5, 10] m among them); the
statistics are summary.py's, a cell standing where a distance stands there (landmarks resampled,
with training seeds and draws; a cell with fewer than `evaluate.min_queries` queries per draw is
too few).
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd

from spl.stages.sweep import summary

KEYS = ["scale", "range_bin", "distance", "band"]


def band_labels(edges: list[int]) -> list[str]:
    """'0', '1-5', '6-10', '11-30', '> 30' for edges [5, 10, 30] (upper bounds inclusive)."""
    lows = [1] + [e + 1 for e in edges[:-1]]
    return ["0"] + [f"{a}-{b}" for a, b in zip(lows, edges)] + [f"> {edges[-1]}"]


def band_index(points: np.ndarray, edges: list[int]) -> np.ndarray:
    """Each count's band (index into band_labels)."""
    points = np.asarray(points)
    return np.where(points == 0, 0, 1 + np.searchsorted(np.asarray(edges), points, side="left"))


def range_labels(edges: list[float]) -> list[str]:
    """'<= 5', '(5, 10]', '> 10' for edges [5, 10]."""
    inner = [f"({a:g}, {b:g}]" for a, b in zip(edges[:-1], edges[1:])]
    return [f"<= {edges[0]:g}", *inner, f"> {edges[-1]:g}"]


def range_index(distance: np.ndarray, edges: list[float]) -> np.ndarray:
    return np.searchsorted(np.asarray(edges, np.float64), np.asarray(distance, np.float64), side="left")


def pole_points(observations: pd.DataFrame) -> pd.Series:
    """obs_id -> the points its position (or copy) left on the pole: the true variant's count of
    the pair (2 k, 2 k + 1) it belongs to."""
    true = observations[observations["variant"] == "true"]
    by_pair = pd.Series(true["n_points"].to_numpy(), index=true["obs_id"].to_numpy() // 2)
    return pd.Series(by_pair.reindex(observations["obs_id"].to_numpy() // 2).to_numpy(), index=observations["obs_id"])


def cells(ranks: pd.DataFrame, observations: pd.DataFrame, distances, range_edges, point_edges) -> pd.DataFrame:
    """The ranks with their band, range bin and sweep distance index (one source: clear or occluded)."""
    points = pole_points(observations).reindex(ranks["obs_id"].to_numpy()).to_numpy()
    return ranks.assign(
        band=band_index(points, point_edges),
        range_bin=range_index(ranks["distance"].to_numpy(), range_edges),
        distance_index=np.searchsorted(np.asarray(distances, np.float64), ranks["distance"].to_numpy()),
    )


def _scales(frame: pd.DataFrame, distances, range_edges, point_edges):
    """(scale name, ranks with `distance` := cell code, the cell codes, code -> key columns) per scale."""
    n_bands = len(point_edges) + 2
    bins = range_labels(range_edges)
    distances = list(distances)
    for scale, index, count in (("range bin", "range_bin", len(bins)), ("distance", "distance_index", len(distances))):
        code = frame[index].to_numpy() * n_bands + frame["band"].to_numpy()
        keys = {}
        for c in range(count * n_bands):
            place, band = divmod(c, n_bands)
            if scale == "range bin":
                keys[c] = (scale, bins[place], np.nan, band_labels(point_edges)[band])
            else:
                where = bins[range_index(np.array([distances[place]]), range_edges)[0]]
                keys[c] = (scale, where, distances[place], band_labels(point_edges)[band])
        yield frame.assign(distance=code.astype(np.float64)), list(map(float, keys)), keys


def recall_by_points(
    frame: pd.DataFrame, distances, range_edges, point_edges, ks, min_queries, **stats
) -> pd.DataFrame:
    """Per method, variant and cell: queries per draw, landmarks, R@K with its interval, too_few."""
    tables = []
    for coded, codes, keys in _scales(frame, distances, range_edges, point_edges):
        with warnings.catch_warnings():  # most cells of a grid are empty somewhere: NaN, said as too few
            warnings.simplefilter("ignore", RuntimeWarning)
            table = summary.recall_by_distance(coded, codes, ks, min_queries=min_queries, **stats)
        tables.append(_keyed(table, keys))
    return pd.concat(tables, ignore_index=True) if tables else pd.DataFrame()


def paired_by_points(
    frame: pd.DataFrame, a: str, b: str, distances, range_edges, point_edges, ks, min_queries, **stats
) -> pd.DataFrame:
    """A - B per variant and cell (percentage points, paired), with the cell's queries per draw and too_few."""
    tables = []
    for coded, codes, keys in _scales(frame, distances, range_edges, point_edges):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            paired = summary.paired_by_distance(coded, a, b, codes, ks, **stats)
        mine = coded[coded["method"] == a]
        per_draw = mine.groupby(["variant", "distance"]).size() / (
            mine["train_seed"].nunique() * mine["seed"].nunique()
        )
        queries = per_draw.reindex(list(zip(paired["variant"], paired["distance"]))).fillna(0.0).to_numpy()
        paired = paired.assign(n_query=queries, too_few=queries < min_queries)
        tables.append(_keyed(paired, keys))
    return pd.concat(tables, ignore_index=True) if tables else pd.DataFrame()


def _keyed(table: pd.DataFrame, keys: dict) -> pd.DataFrame:
    """The cell code in `distance` replaced by the key columns, first."""
    if table.empty:
        return table
    key = pd.DataFrame([keys[int(c)] for c in table["distance"]], columns=KEYS, index=table.index)
    rest = table.drop(columns=["distance"])
    return pd.concat([key, rest], axis=1)


def placement(copies: pd.DataFrame) -> pd.DataFrame:
    """Per asked share and distance: copies, the share of the pole's returns kept (quartiles) and
    the points left (median): how near the occluders came to what was asked."""
    made = copies[(copies["variant"] == "true") & (copies["clear_points"] > 0)]
    rows = []
    for (share, distance), g in made.groupby(["kept_share_asked", "distance"], sort=True):
        q1, median, q3 = np.percentile(g["kept_share"], [25, 50, 75])
        rows.append(
            {
                "kept_share_asked": share,
                "distance": distance,
                "copies": len(g),
                "kept_share_q1": q1,
                "kept_share_median": median,
                "kept_share_q3": q3,
                "clear_points_median": float(g["clear_points"].median()),
                "points_median": float(g["n_points"].median()),
            }
        )
    return pd.DataFrame(rows)
