"""08_localize's tables as a reader sees them (notebook, report, docs/results.md), and the sentence on recall."""

from __future__ import annotations

import numpy as np
import pandas as pd

from spl.stages.localize import summary

VIEW_NAMES = {"all": "every pole in view", "spl": "only the SPL poles in view"}


def _cell(row: pd.Series, column: str) -> str:
    value = row.get(column, np.nan)
    if not np.isfinite(value):
        return "too few"
    return f"{value:.1f} [{row[f'{column}_ci_low']:.1f}, {row[f'{column}_ci_high']:.1f}]"


def summary_style(table: pd.DataFrame, thresholds: list[float], session: str | None = None) -> pd.DataFrame:
    """One row per view and method: places, success at every threshold, no fix, wrong fix (all % with
    the 95 % interval), median error of the fixes, places per second."""
    if table.empty:
        return table
    session = session or table["session"].iloc[0]
    rows = []
    for _, row in table[table["session"] == session].iterrows():
        out = {"view": row["view"], "method": row["method"], "places": int(row["places"])}
        out["seeds x draws"] = _runs(row)
        out["poles in view (mean)"] = f"{row['mean_observed_poles']:.1f}"
        for d in thresholds:
            out[f"success {d:g} m, %"] = _cell(row, summary.success_column(d))
        out["no fix, %"] = _cell(row, "no_fix")
        out["wrong fix, %"] = _cell(row, "wrong_fix")
        out["median error of fixes (m, deg)"] = (
            f"{row['median_error_m']:.2f}, {row['median_yaw_error_deg']:.1f}" if row["fixes"] else "no fix"
        )
        if "median_hypotheses" in row:  # runs made before it was recorded have none
            out["hypotheses per place (median)"] = f"{row['median_hypotheses']:.0f}"
        out["places/s"] = f"{row['places_per_s']:.0f}"
        rows.append(out)
    return pd.DataFrame(rows)


def _runs(row: pd.Series) -> str:
    return f"{int(row['train_seeds'])} x {int(row['draws'])}"


def paired_style(paired: pd.DataFrame, thresholds: list[float], session: str | None = None) -> pd.DataFrame:
    """A - B of success per pair on the same places (% points, interval) and McNemar's p."""
    if paired.empty:
        return paired
    session = session or paired["session"].iloc[0]
    rows = []
    for _, row in paired[paired["session"] == session].iterrows():
        out = {"view": row["view"], "A - B": f"{row['method_a']} - {row['method_b']}", "places": int(row["places"])}
        for d in thresholds:
            c = f"diff_{summary.success_column(d)}"
            out[f"{d:g} m"] = f"{row[c]:+.1f} [{row[f'{c}_ci_low']:+.1f}, {row[f'{c}_ci_high']:+.1f}]"
        middle = sorted(thresholds)[len(thresholds) // 2]
        out[f"McNemar p median, max ({middle:g} m)"] = (
            f"{row['mcnemar_p_median']:.3g}, {row['mcnemar_p_max']:.3g} (b={row['mcnemar_b']}, c={row['mcnemar_c']})"
        )
        rows.append(out)
    return pd.DataFrame(rows)


def recall_needed(breakdown: pd.DataFrame, table: pd.DataFrame, threshold: float, top_k: int) -> list[str]:
    """One sentence per test session and view: how many poles a method must retrieve within its top K for
    a reliable fix (90 % success at `threshold`), and the recall@K that takes at the mean number of
    mapped poles in view; or that no bin reaches it."""
    sentences = []
    needed = summary.reliable_fix(breakdown, threshold)
    for _, row in needed.iterrows():
        session, view, m = row["session"], row["view"], row["correct_needed"]
        mine = table[(table["session"] == session) & (table["view"] == view)]
        where = f"{session}, {VIEW_NAMES.get(view, view)}"
        poles = float(mine["mean_mapped_poles"].iloc[0]) if len(mine) else np.nan
        if not np.isfinite(m):
            sentences.append(
                f"{where}: no number of poles retrieved within the top {top_k} gave every method 90 % "
                f"success within {threshold:g} m (with enough places to say)."
            )
            continue
        sentences.append(
            f"{where}: with at least {m:g} of the poles in view retrieved within its top {top_k}, every "
            f"method fixes the robot within {threshold:g} m and 5 deg at least 90 % of the time; with "
            f"{poles:.1f} mapped poles in view on average that is a Recall@{top_k} of about {100 * m / poles:.0f} % "
            "per place."
        )
    return sentences


def wrong_fix_style(budgets: pd.DataFrame, session: str | None = None) -> pd.DataFrame:
    """Per view and method: the success a robot keeps when it accepts a fix only from the confidence
    margin that holds wrong fixes to each budget (localize_wrong_fix.csv)."""
    if budgets.empty:
        return budgets
    session = session or budgets["session"].iloc[0]
    rows = []
    for _, row in budgets[budgets["session"] == session].iterrows():
        out = {"view": row["view"], "method": row["method"], "places x seeds x draws": int(row["outcomes"])}
        for budget in summary.WRONG_FIX_BUDGETS:
            value, margin = row[f"success_at_wrong_{budget:g}pct"], row[f"min_margin_at_wrong_{budget:g}pct"]
            out[f"success at wrong fixes <= {budget:g} %"] = (
                "never that low" if not np.isfinite(value) else f"{value:.1f} (margin >= {margin:.0f})"
            )
        rows.append(out)
    return pd.DataFrame(rows)


#: The descriptors a reader sees against geometry: SL and CL verified against the map, as geometry is.
VERSUS_SHOWN = ("sl+map", "cl+map")

BY_NAMES = {
    "observed_poles": "poles in view",
    "regularity": "regularity",
    "spl_share": "SPL share",
    "median_range_m": "median range (m)",
}


def bin_label(by: str, low: float, high: float) -> str:
    """A breakdown bin [low, high) as a reader reads it: poles are counts, the rest intervals."""
    if by == "observed_poles":
        if not np.isfinite(high):
            return f">= {low:g}"
        return f"{low:g}" if high - low == 1 else f"{low:g}-{high - 1:g}"
    if not np.isfinite(high):
        return f">= {low:g}"
    return f"[{low:g}, {min(high, 1.0) if by in ('spl_share', 'regularity') else high:g})"


def versus_geometry_style(versus: pd.DataFrame, session: str | None = None, methods=VERSUS_SHOWN) -> pd.DataFrame:
    """Per view, shown method, ambiguity breakdown and bin with enough places: the places per draw,
    both successes and the descriptor's lead over geometry (% points, 95 % interval) with McNemar's
    discordant counts and the verdict."""
    if versus.empty:
        return versus
    session = session or versus["session"].iloc[0]
    mine = versus[(versus["session"] == session) & versus["method"].isin(methods) & ~versus["too_few"].astype(bool)]
    rows = []
    for _, row in mine.iterrows():
        rows.append(
            {
                "view": row["view"],
                "method": row["method"],
                "by": BY_NAMES.get(row["by"], row["by"]),
                "bin": bin_label(row["by"], row["bin_low"], row["bin_high"]),
                "places per draw": int(row["places_per_draw"]),
                "method, %": f"{row['method_success']:.1f}",
                "geometry, %": f"{row['geometry_success']:.1f}",
                "method - geometry": f"{row['diff']:+.1f} [{row['ci_low']:+.1f}, {row['ci_high']:+.1f}]",
                "McNemar b / c": f"{int(row['mcnemar_b'])} / {int(row['mcnemar_c'])}",
                "verdict": row["verdict"],
            }
        )
    return pd.DataFrame(rows)


def where_descriptors_help(versus: pd.DataFrame, methods=VERSUS_SHOWN) -> list[str]:
    """One sentence per test session and view: the bins where a shown descriptor, verified against
    the map, fixes the robot more often than geometry alone (the interval above 0), those where
    geometry is ahead, or that neither is shown anywhere."""
    sentences = []
    if versus.empty:
        return sentences
    shown = versus[versus["method"].isin(methods) & ~versus["too_few"].astype(bool)]
    for (session, view), g in shown.groupby(["session", "view"], sort=False):
        where = f"{session}, {VIEW_NAMES.get(view, view)}"

        def cells(rows):
            return "; ".join(
                f"{r['method']} at {BY_NAMES.get(r['by'], r['by'])} {bin_label(r['by'], r['bin_low'], r['bin_high'])} "
                f"{r['diff']:+.1f} [{r['ci_low']:+.1f}, {r['ci_high']:+.1f}]"
                for _, r in rows.iterrows()
            )

        ahead = g[g["ci_low"] > 0]
        behind = g[g["ci_high"] < 0]
        told = f"{len(g)} cells of {', '.join(dict.fromkeys(BY_NAMES.get(b, b) for b in g['by']))}"
        if len(ahead):
            text = f"{where}: a descriptor beats geometry in {len(ahead)} of {told}: {cells(ahead)}"
        else:
            text = f"{where}: a descriptor beats geometry in none of {told}"
        text += f"; geometry is ahead in {len(behind)}"
        if len(behind):
            more = ", …" if len(behind) > 3 else ""
            text += f" ({cells(behind.head(3))}{more})"
        sentences.append(text + ".")
    return sentences
