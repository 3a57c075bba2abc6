"""The recall tables as the paper prints them: our rows beside the source paper's (labelled)."""

from __future__ import annotations

import pandas as pd

#: The source paper's Tables I and II (NCLT, train 2012-05-26, test 2012-08-04, 359 landmarks).
PAPER = pd.DataFrame(
    [
        ("cl", "all", 359, 22.01, 47.91, 61.00),
        ("sl", "all", 359, 17.55, 44.85, 59.61),
        ("cl", "<= 5 m", 40, 37.50, 75.00, 85.00),
        ("sl", "<= 5 m", 40, 20.00, 60.00, 75.00),
        ("cl", "(5, 10] m", 153, 20.92, 46.41, 62.09),
        ("sl", "(5, 10] m", 153, 15.03, 40.52, 56.86),
    ],
    columns=["method", "range_bin", "n_query", "R@1", "R@5", "R@10"],
)


def paper_style(table: pd.DataFrame, ks=(1, 5, 10), with_paper: bool = True, min_queries: int = 20) -> pd.DataFrame:
    """Our recalls as 'mean [95% CI]' strings with the spread over training seeds and draws and the
    chance level, next to the paper's numbers (NCLT) for the range bins both have."""
    rows = []
    for _, r in table.iterrows():
        row = {
            "data": "ours",
            "method": r["method"].upper(),
            "range": r["range_bin"],
            "#query": f"{r['n_query']:.1f}",
            "database": f"{int(r['database_entries'])}",
            "seeds x draws": f"{r['train_seeds']} x {r['draws']}",
        }
        for k in ks:
            row[f"R@{k}"] = recall_cell(r, k) if r["n_query"] >= min_queries else f"too few ({r['n_query']:.1f})"
        row["R@1 sd seeds / draws"] = (
            "" if r["n_query"] < min_queries else f"{_num(r['R@1_seed_std'])} / {_num(r['R@1_draw_std'])}"
        )
        row["chance R@1"] = f"{r['chance_R@1']:.2f}"
        rows.append(row)
    if with_paper:
        for _, r in PAPER[PAPER["range_bin"].isin(table["range_bin"].unique())].iterrows():
            row = {
                "data": "paper (NCLT)",
                "method": r["method"].upper(),
                "range": r["range_bin"],
                "#query": str(r["n_query"]),
                "database": "359",
                "seeds x draws": "1 x 1",
            }
            for k in ks:
                row[f"R@{k}"] = f"{r[f'R@{k}']:.2f}"
            row["R@1 sd seeds / draws"] = ""
            row["chance R@1"] = f"{100 / 359:.2f}"
            rows.append(row)
    return pd.DataFrame(rows)


def paired_style(table: pd.DataFrame, ks=(1, 5, 10), min_queries: int = 20) -> pd.DataFrame:
    """A - B paired differences as 'diff [95% CI]' (percentage points) with McNemar's test on hit@1."""
    rows = []
    for _, r in table.iterrows():
        row = {
            "A - B": f"{r['method_a'].upper()} - {r['method_b'].upper()}",
            "landmarks": r["landmarks"],
            "range": r["range_bin"],
            "#query": f"{r['n_query']:.1f}",
        }
        few = r["n_query"] < min_queries
        for k in ks:
            row[f"R@{k} diff"] = (
                f"too few ({r['n_query']:.1f})"
                if few
                else f"{r[f'diff_R@{k}']:+.2f} [{r[f'diff_R@{k}_ci_low']:+.1f}, {r[f'diff_R@{k}_ci_high']:+.1f}]"
            )
        row["McNemar b / c"] = "" if few else f"{r['mcnemar_b']} / {r['mcnemar_c']}"
        row["McNemar p (median, max)"] = (
            "" if few else f"{_num(r['mcnemar_p_median'], 3)}, {_num(r['mcnemar_p_max'], 3)}"
        )
        rows.append(row)
    return pd.DataFrame(rows)


def versus_style(
    by_range: pd.DataFrame, paired: pd.DataFrame, reference: str = "cl", ks=(1, 5, 10), min_queries: int = 20
) -> pd.DataFrame:
    """One row per method (headline rows of recall_by_range and recall_paired): R@K overall, R@1 in
    every range bin, and `reference` - method on the same queries (R@1, percentage points)."""
    bins = [b for b in by_range["range_bin"].unique() if b != "all"]
    rows = []
    for method, g in by_range.groupby("method", sort=False):
        cells = g.set_index("range_bin")
        overall = cells.loc["all"]
        row = {"method": method.upper(), "#query": f"{overall['n_query']:.1f}"}
        for k in ks:
            row[f"R@{k}"] = recall_cell(overall, k) if overall["n_query"] >= min_queries else "too few"
        for b in bins:
            r = cells.loc[b]
            row[f"R@1 {b}"] = (
                f"{recall_cell(r, 1)} ({r['n_query']:.1f})"
                if r["n_query"] >= min_queries
                else (f"too few ({r['n_query']:.1f})")
            )
        row[f"{reference.upper()} - method, R@1"] = _versus(paired, reference, method)
        rows.append(row)
    return pd.DataFrame(rows)


def _versus(paired: pd.DataFrame, reference: str, method: str) -> str:
    """reference - method on hit@1 over all queries, from whichever order recall_paired holds the pair in."""
    if method == reference:
        return ""
    whole = paired[paired["range_bin"] == "all"]
    for a, b, sign in ((reference, method, 1.0), (method, reference, -1.0)):
        pair = whole[(whole["method_a"] == a) & (whole["method_b"] == b)]
        if len(pair):
            r = pair.iloc[0]
            low, high = sorted((sign * r["diff_R@1_ci_low"], sign * r["diff_R@1_ci_high"]))
            return f"{sign * r['diff_R@1']:+.2f} [{low:+.1f}, {high:+.1f}]"
    return "not paired"


def recall_cell(r: pd.Series, k: int) -> str:
    """Recall@k as 'mean [95% CI]' (the form of every recall cell in the tables)."""
    if pd.isna(r[f"R@{k}"]):
        return "no query"
    return f"{r[f'R@{k}']:.2f} [{_num(r[f'R@{k}_ci_low'], 1)}, {_num(r[f'R@{k}_ci_high'], 1)}]"


def _num(value, digits: int = 2) -> str:
    return "-" if pd.isna(value) else f"{value:.{digits}f}"


def sets_style(table: pd.DataFrame, min_queries: int = 20) -> pd.DataFrame:
    """Recall@1 and @5 of every query set, methods as columns ('mean [95% CI] (queries)')."""
    rows = []
    for query_set, g in table.groupby("query_set", sort=False):
        row = {"query set": query_set, "#query": f"{g['n_query'].iloc[0]:.1f}"}
        for _, r in g.iterrows():
            for k in (1, 5):
                row[f"{r['method'].upper()} R@{k}"] = (
                    recall_cell(r, k) if r["n_query"] >= min_queries else f"too few ({r['n_query']:.1f})"
                )
        rows.append(row)
    return pd.DataFrame(rows)


def matrix_style(matrix: pd.DataFrame, ks=(1, 5), min_queries: int = 20) -> pd.DataFrame:
    """The season matrix (recall_sessions.csv) as one row per method and, per test session, one
    column per K ('mean [95% CI]'); a last row holds CL - SL paired on each session's queries,
    and a first one the queries per draw."""
    sessions = list(dict.fromkeys(matrix["session"]))
    by = matrix.set_index(["session", "method"])
    n_query = matrix.groupby("session", sort=False)["n_query"].max()
    rows = [{"method": "#query (per draw)", **{f"{s} R@{k}": f"{n_query[s]:.1f}" for s in sessions for k in ks}}]
    for method in dict.fromkeys(matrix["method"]):
        row = {"method": method.upper()}
        for s in sessions:
            r = by.loc[(s, method)] if (s, method) in by.index else None
            for k in ks:
                few = r is None or r["n_query"] < min_queries
                row[f"{s} R@{k}"] = "too few" if few else recall_cell(r, k)
        rows.append(row)
    if "cl_minus_sl_R@1" in matrix.columns and matrix["cl_minus_sl_R@1"].notna().any():
        first = matrix.drop_duplicates("session").set_index("session")
        row = {"method": "CL - SL, paired"}
        for s in sessions:
            for k in ks:
                d, low, high = (first.at[s, f"cl_minus_sl_R@{k}{end}"] for end in ("", "_ci_low", "_ci_high"))
                row[f"{s} R@{k}"] = "too few" if n_query[s] < min_queries else f"{d:+.2f} [{low:+.1f}, {high:+.1f}]"
        rows.append(row)
    return pd.DataFrame(rows)
