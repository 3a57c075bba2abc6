"""Real Polex output on NCLT, and the statistics a run's own detections are held against.

`spl/data/nclt_polex/<session>/` holds what Polex (Schaefer et al., acschaefer/polex) reported on
the real session (see spl/data/README.md): per local map (`localmaps_6_7.npz`; 30 x 30 m maps
turned with the robot, their corner at the origin, so the robot stands at (15, 15)) and the
session map (`globalmap_3_6_7.npz`: clusters seen in >= 3 local maps, and `mappos`, the real
route's local-map centres). The same statistics are computed from a run's 02 detections:

- poles per local map (every map counted, empty ones too), and their range from the robot:
  quantiles and the shares within 5, 5-10, 10-15 and beyond 15 m;
- the session map (clusters seen in >= MIN_SUPPORT local maps) against the PRBonn ground-truth
  pole map, one matcher for both (1:1 within 1 m, `spl.poles.pole_map.match`): the share of
  its poles on a ground-truth pole (precision, against the whole map) and the share of the
  ground-truth poles within NEAR_ROUTE of the route that it holds (coverage).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from spl import DATA_DIR
from spl.errors import InputFormatError
from spl.poles.pole_map import match
from spl.runs.fingerprints import file_sha256

REAL_DIR = DATA_DIR / "nclt_polex"
GROUND_TRUTH = DATA_DIR / "nclt_polemap" / "globalmap_gt_cluster.npz"
#: sha256 of the shipped files (unpickling the local maps is safe only for these exact bytes)
CHECKSUMS = {
    "2012-01-15/globalmap_3_6_7.npz": "b7ea8dbe7315d81255610eda9d2e5fbe431b319f0909a4c8a4af5ce4619cf10a",
    "2012-01-15/localmaps_6_7.npz": "b22c602ad6766b5ebe221b8057da4ead661cc4e331ab7f5b540f6d51e49f97b7",
}
SESSIONS = sorted({name.split("/")[0] for name in CHECKSUMS})
RANGE_EDGES = (0.0, 5.0, 10.0, 15.0, np.inf)
#: Polex's session map: clusters seen in this many local maps, whatever their score; a run's
#: detections are merged the same way for the comparison (whatever its detect.map_min_support)
MIN_SUPPORT = 3
#: coverage counts the ground-truth poles this close to the route (m), for the real and the run
#: alike: the largest disc inside Polex's 30 x 30 m local map, which every such pole enters
NEAR_ROUTE = 15.0
QUANTILES = (5, 25, 50, 75, 95)
MATCH_RADIUS = 1.0


def _checked(session: str, name: str):
    relative = f"{session}/{name}"
    path = REAL_DIR / relative
    if relative not in CHECKSUMS:
        raise InputFormatError(f"{path}: no real Polex output is shipped for session {session} (have: {SESSIONS})")
    digest = file_sha256(path)
    if digest != CHECKSUMS[relative]:
        raise InputFormatError(f"{path}: sha256 {digest}, expected {CHECKSUMS[relative]} (the shipped file)")
    return path


def real_local_maps(session: str) -> tuple[pd.DataFrame, int]:
    """The real local maps' poles (map, x, y in the map frame, z_start, z_end, width, score, range
    from the robot) and the number of local maps."""
    with np.load(_checked(session, "localmaps_6_7.npz"), allow_pickle=True) as data:
        maps = data["maps"]
    params = [np.asarray(m["poleparams"], dtype=np.float64).reshape(-1, 6) for m in maps]
    index = np.repeat(np.arange(len(params)), [len(p) for p in params])
    rows = np.concatenate(params) if params else np.zeros((0, 6))
    table = pd.DataFrame(rows, columns=["x", "y", "z_start", "z_end", "width", "score"])
    table.insert(0, "map", index)
    table["range"] = np.hypot(table["x"] - 15.0, table["y"] - 15.0)
    return table, len(params)


def real_session_map(session: str) -> tuple[np.ndarray, np.ndarray]:
    """(poles (N, 2) x, y in W, route (M, 2): the real local-map centres in W) of the session map."""
    with np.load(_checked(session, "globalmap_3_6_7.npz")) as data:
        return np.asarray(data["polemeans"][:, :2], np.float64), np.asarray(data["mappos"], np.float64)


def ground_truth_poles() -> np.ndarray:
    """The PRBonn ground-truth pole map of NCLT (x, y in W)."""
    with np.load(GROUND_TRUTH) as data:
        return np.asarray(data["poleparams"][:, :2], np.float64)


def poles_per_map(detections: pd.DataFrame, n_maps: int) -> np.ndarray:
    """Detections per local map (by the map's utime), the maps without any counted as 0."""
    found = detections.groupby("utime").size().to_numpy()
    return np.concatenate([found, np.zeros(n_maps - len(found), dtype=found.dtype)])


def local_map_statistics(per_map: np.ndarray, ranges: np.ndarray) -> dict[str, float]:
    """Poles per local map and their range from the robot."""
    per_map, ranges = np.asarray(per_map), np.asarray(ranges, np.float64)
    stats = {
        "local maps": float(len(per_map)),
        "poles per local map, mean": float(per_map.mean()) if len(per_map) else np.nan,
        "poles per local map, median": float(np.median(per_map)) if len(per_map) else np.nan,
    }
    for q in QUANTILES:
        stats[f"range p{q} (m)"] = float(np.percentile(ranges, q)) if len(ranges) else np.nan
    counts = np.histogram(ranges, bins=np.array(RANGE_EDGES))[0]
    labels = ["within 5 m", "5-10 m", "10-15 m", "beyond 15 m"]
    for label, count in zip(labels, counts):
        stats[f"share {label}"] = count / len(ranges) if len(ranges) else np.nan
    return stats


def session_map_statistics(poles_xy: np.ndarray, route_xy: np.ndarray, near: float) -> dict[str, float]:
    """A session map against the PRBonn poles within `near` of its route (1:1 within MATCH_RADIUS)."""
    truth = ground_truth_poles()
    poles_xy = np.asarray(poles_xy, np.float64).reshape(-1, 2)
    near_route = cKDTree(route_xy).query(truth)[0] <= near if len(route_xy) else np.zeros(len(truth), bool)
    on_truth, _ = match(poles_xy, truth, MATCH_RADIUS)
    covered, _ = match(poles_xy, truth[near_route], MATCH_RADIUS)
    n_near = int(near_route.sum())
    return {
        "session map poles": float(len(poles_xy)),
        "session map on a ground-truth pole": len(on_truth) / len(poles_xy) if len(poles_xy) else np.nan,
        "ground-truth poles near the route": float(n_near),
        "ground-truth poles covered": len(covered) / n_near if n_near else np.nan,
    }


def comparison(run_local: dict[str, float], run_map: dict[str, float], session: str) -> pd.DataFrame:
    """One table: statistic, this_run (a run's statistics), real_polex, ratio (this_run / real_polex)."""
    real, n_maps = real_local_maps(session)
    per_map = np.bincount(real["map"].to_numpy(), minlength=n_maps)
    real_stats = local_map_statistics(per_map, real["range"].to_numpy())
    poles, route = real_session_map(session)
    real_stats.update(session_map_statistics(poles, route, NEAR_ROUTE))
    run = {**run_local, **run_map}
    table = pd.DataFrame({"statistic": list(real_stats), "this_run": [run[k] for k in real_stats]})
    table["real_polex"] = list(real_stats.values())
    table["ratio"] = table["this_run"] / table["real_polex"].where(table["real_polex"] != 0)
    return table
