"""The range sweep's tables as a reader wants them: distances down, methods across."""

from __future__ import annotations

import numpy as np
import pandas as pd


def _interval(value: float, low: float, high: float, signed: bool = False) -> str:
    fmt = "{:+.1f}" if signed else "{:.1f}"
    return f"{fmt.format(value)} [{fmt.format(low)}, {fmt.format(high)}]"


def distance_style(
    recall: pd.DataFrame, variant: str = "true", ks=(1, 5), paired: pd.DataFrame | None = None
) -> pd.DataFrame:
    """Recall@K per distance (rows) and method (columns) as 'mean [95% CI]', queries per draw beside
    them, 'too few' where a distance has fewer than `evaluate.min_queries`; CL - SL when given."""
    mine = recall[recall["variant"] == variant]
    rows = []
    for distance, g in mine.groupby("distance", sort=True):
        row = {
            "distance (m)": f"{distance:g}",
            "#query": f"{g['n_query'].iloc[0]:.0f}",
            "landmarks": int(g["n_landmarks"].iloc[0]),
        }
        for _, r in g.iterrows():
            for k in ks:
                row[f"{r['method'].upper()} R@{k}"] = (
                    f"too few ({r['n_query']:.0f})"
                    if r["too_few"]
                    else _interval(r[f"R@{k}"], r[f"R@{k}_ci_low"], r[f"R@{k}_ci_high"])
                )
        if paired is not None and len(paired):
            p = paired[(paired["variant"] == variant) & (paired["distance"] == distance)]
            if len(p):
                p = p.iloc[0]
                row["CL - SL R@1"] = (
                    "too few"
                    if g["too_few"].any()
                    else _interval(p["diff_R@1"], p["diff_R@1_ci_low"], p["diff_R@1_ci_high"], True)
                )
        rows.append(row)
    return pd.DataFrame(rows)


def _range(value: float, low: float, high: float, last: float) -> str:
    def one(x: float) -> str:
        return f"> {last:g}" if np.isinf(x) else ("-" if np.isnan(x) else f"{x:.1f}")

    return f"{one(value)} m [{one(low)}, {one(high)}]"


def effective_style(effective: pd.DataFrame, distances: list[float]) -> pd.DataFrame:
    """The effective range per method and variant: from the nearest distance's Recall@1 (the
    definition) and from the curve's peak, with their intervals ('> 30 m': never fell that low)."""
    last = max(distances)
    rows = []
    for _, r in effective.iterrows():
        rows.append(
            {
                "method": r["method"].upper(),
                "centre": r["variant"],
                f"R@1 at {min(distances):g} m": f"{r['R@1_nearest']:.1f}",
                "effective range (half the nearest R@1)": _range(
                    r["effective_m"], r["effective_m_ci_low"], r["effective_m_ci_high"], last
                ),
                "peak R@1 (at)": f"{r['R@1_peak']:.1f} ({r['peak_m']:g} m)",
                "range to half the peak": _range(
                    r["effective_from_peak_m"],
                    r["effective_from_peak_m_ci_low"],
                    r["effective_from_peak_m_ci_high"],
                    last,
                ),
            }
        )
    return pd.DataFrame(rows)


def points_style(points: pd.DataFrame) -> pd.DataFrame:
    """Points per observation and the shares per variant and distance, rounded for reading."""
    return pd.DataFrame(
        {
            "centre": points["variant"],
            "distance (m)": points["distance"].map("{:g}".format),
            "positions": points["positions"],
            "observations": points["observations"],
            "points: median [quartiles]": [
                f"{m:g} [{a:g}, {b:g}]"
                for m, a, b in zip(points["points_median"], points["points_q1"], points["points_q3"])
            ],
            "SPL %": (100 * points["spl_share"]).round(1),
            "detected %": (100 * points["detected_share"]).round(1),
            "clear sight %": (100 * points["clear_share"]).round(1),
        }
    )


def points_grid_style(
    paired: pd.DataFrame, variant: str = "true", scale: str = "range bin", k: int = 1
) -> pd.DataFrame:
    """CL - SL Recall@K per range bin (or sweep distance) down and points on the pole across:
    'diff [95% CI] (queries per draw)', 'too few (n)' below `evaluate.min_queries`."""
    mine = paired[(paired["variant"] == variant) & (paired["scale"] == scale)]
    where = "range_bin" if scale == "range bin" else "distance"
    rows = []
    for place, g in mine.groupby(where, sort=False):
        row = {"range (m)" if scale == "range bin" else "distance (m)": place if scale == "range bin" else f"{place:g}"}
        for _, r in g.iterrows():  # not itertuples: "diff_R@1" is no attribute name
            diff = _interval(r[f"diff_R@{k}"], r[f"diff_R@{k}_ci_low"], r[f"diff_R@{k}_ci_high"], signed=True)
            row[f"{r['band']} pts"] = (
                f"too few ({r['n_query']:.0f})" if r["too_few"] else f"{diff} ({r['n_query']:.0f})"
            )
        rows.append(row)
    return pd.DataFrame(rows)


def placement_style(placement: pd.DataFrame) -> pd.DataFrame:
    """The occluders' placement: per asked share (rows) and distance (columns), the median share
    kept with its quartiles."""
    rows = []
    for share, g in placement.groupby("kept_share_asked", sort=True):
        row = {"asked": f"{share:g}", "copies": int(g["copies"].sum())}
        for r in g.itertuples(index=False):
            row[f"{r.distance:g} m"] = (
                f"{r.kept_share_median:.3f} [{r.kept_share_q1:.3f}, {r.kept_share_q3:.3f}], {r.points_median:.0f} pts"
            )
        rows.append(row)
    return pd.DataFrame(rows)
