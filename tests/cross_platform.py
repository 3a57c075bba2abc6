"""What must hold on every platform: a quick run against the portable pin's, with tolerances.

Bytes are pinned for the portable mode (tests/quick_digests.json), the same on every x86-64-v3
machine. A native run on other kernels (spl/compute/machine.py: an AVX-512 machine's, or a CPU below v3)
has floats that differ in the last bits, and a near-tie can fall the other way; what it must still
agree on, and how closely, is `check` against the pin's `summary` (tests/quick_reference.json,
written with the pin):

- detections: the same number per session, matched one to one (same local map) within
  `DETECTION_M`;
- landmarks: the same number, matched one to one within `DETECTION_M`;
- observations: per session, all and SPL ones, counts within `OBSERVATION_SHARE`;
- recall: every Recall@1/5/10 of 06's overall table (database 0) and of 07's table by distance
  within the reference's own bootstrap interval of that value, and the same number of queries
  within `OBSERVATION_SHARE`.

The tolerances are measured, not chosen: `spl doctor --stages` with every library forced to
other kernels on one machine (NumPy without its AVX2 loops, OpenBLAS's Sandybridge kernels,
torch's default ATen kernels, MKL's compatible path, oneDNN at SSE4.1) moved ... (docs/reproducibility.md
gives the measurement these bounds rest on).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment

from spl import stages

REFERENCE = Path(__file__).with_name("quick_reference.json")

DETECTION_M = 0.01  # a detection or landmark may move this far between platforms
OBSERVATION_SHARE = 0.01  # observation and query counts may differ by this share
RECALL_KEYS = ("R@1", "R@5", "R@10")
RECALL_TABLES = {  # the tables compared and the columns that name a row
    "recall_overall": ("session", "method", "landmarks"),
    "recall_by_distance": ("method", "variant", "distance"),
}


def summary(run_dir: str | Path) -> dict[str, Any]:
    """What `check` compares, read from a quick run folder (JSON-ready)."""
    run_dir = Path(run_dir)
    det = pd.read_parquet(run_dir / stages.DETECT.name / "detections.parquet")
    landmarks = pd.read_parquet(run_dir / stages.TRACK.name / "landmarks.parquet")
    obs = pd.read_parquet(run_dir / stages.TRACK.name / "observations.parquet")
    overall = pd.read_csv(run_dir / stages.EVALUATE.name / "recall_overall.csv")
    overall = overall[(overall["database"] == 0) & (overall["range_bin"] == "all")]
    sweep = pd.read_csv(run_dir / stages.RANGE_SWEEP.name / "recall_by_distance.csv")

    def recall_rows(frame: pd.DataFrame, keys: list[str]) -> list[dict[str, Any]]:
        columns = ["n_query"] + [f"{k}{s}" for k in RECALL_KEYS for s in ("", "_ci_low", "_ci_high")]
        rows = frame[keys + columns].replace({np.nan: None})
        return [{c: (v.item() if hasattr(v, "item") else v) for c, v in row.items()} for row in rows.to_dict("records")]

    return {
        "detections": {
            s: {
                "utime": g["utime"].astype(int).tolist(),
                "x": g["x"].round(5).tolist(),
                "y": g["y"].round(5).tolist(),
            }
            for s, g in det.groupby("session")
        },
        "landmarks": {"x": landmarks["x"].round(5).tolist(), "y": landmarks["y"].round(5).tolist()},
        "observations": {s: {"all": int(len(g)), "spl": int(g["is_spl"].sum())} for s, g in obs.groupby("session")},
        "recall_overall": recall_rows(overall, ["session", "method", "landmarks"]),
        "recall_by_distance": recall_rows(sweep, ["method", "variant", "distance"]),
    }


def _match(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances of the one-to-one assignment of points a to points b (minimum total distance)."""
    cost = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    rows, cols = linear_sum_assignment(cost)
    return cost[rows, cols]


def _points(block: dict[str, list]) -> np.ndarray:
    return np.column_stack([block["x"], block["y"]]).astype(float) if block["x"] else np.zeros((0, 2))


def check(here: dict[str, Any], reference: dict[str, Any]) -> list[str]:
    """Every way `here` departs from `reference` beyond the tolerances (empty: agrees)."""
    failures: list[str] = []
    worst = 0.0
    for session, ref in reference["detections"].items():
        got = here["detections"].get(session) or {"utime": [], "x": [], "y": []}
        ref_maps, got_maps = pd.DataFrame(ref).groupby("utime"), dict(list(pd.DataFrame(got).groupby("utime")))
        if len(got["x"]) != len(ref["x"]):
            failures.append(f"detections {session}: {len(got['x'])} against {len(ref['x'])}")
        for utime, r in ref_maps:
            g = got_maps.get(utime, r.iloc[:0])
            if len(g) != len(r):
                failures.append(f"detections {session} local map {utime}: {len(g)} against {len(r)}")
            elif len(r):
                worst = max(worst, float(_match(g[["x", "y"]].to_numpy(), r[["x", "y"]].to_numpy()).max()))
    if worst > DETECTION_M:
        failures.append(f"detections: one moved {worst:.4f} m (tolerance {DETECTION_M} m)")
    ref_lm, got_lm = _points(reference["landmarks"]), _points(here["landmarks"])
    if len(ref_lm) != len(got_lm):
        failures.append(f"landmarks: {len(got_lm)} against {len(ref_lm)}")
    elif len(ref_lm) and (moved := float(_match(got_lm, ref_lm).max())) > DETECTION_M:
        failures.append(f"landmarks: one moved {moved:.4f} m (tolerance {DETECTION_M} m)")
    for session, ref in reference["observations"].items():
        got = here["observations"].get(session, {"all": 0, "spl": 0})
        for kind in ("all", "spl"):
            if abs(got[kind] - ref[kind]) > OBSERVATION_SHARE * ref[kind]:
                failures.append(f"observations {session} {kind}: {got[kind]} against {ref[kind]}")
    for table, keys in RECALL_TABLES.items():
        got_rows = {tuple(r[k] for k in keys): r for r in here[table]}
        for ref in reference[table]:
            name = f"{table} {' '.join(str(ref[k]) for k in keys)}"
            got = got_rows.get(tuple(ref[k] for k in keys))
            if got is None:
                failures.append(f"{name}: missing")
                continue
            if abs(got["n_query"] - ref["n_query"]) > OBSERVATION_SHARE * ref["n_query"]:
                failures.append(f"{name}: {got['n_query']} queries against {ref['n_query']}")
            for k in RECALL_KEYS:
                low, high = ref[f"{k}_ci_low"], ref[f"{k}_ci_high"]
                if got[k] is None or ref[k] is None or low is None:
                    if (got[k] is None) != (ref[k] is None):
                        failures.append(f"{name} {k}: {got[k]} against {ref[k]}")
                    continue
                if not low - 1e-9 <= got[k] <= high + 1e-9:
                    failures.append(f"{name} {k}: {got[k]:.2f} outside the reference's [{low:.2f}, {high:.2f}]")
    return failures


def load_reference() -> dict[str, Any]:
    return json.loads(REFERENCE.read_text())
