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


def paper_style(table: pd.DataFrame, ks=(1, 5, 10)) -> pd.DataFrame:
    """Our recalls as 'mean ± std [CI]' strings, next to the paper's numbers (NCLT)."""
    rows = []
    for _, r in table.iterrows():
        row = {
            "data": "ours",
            "method": r["method"].upper(),
            "range": r["range_bin"],
            "#query": f"{r['n_query']:.1f}",
            "draws": f"{r['seeds']}",
        }
        for k in ks:
            std = f" ± {r[f'R@{k}_std']:.2f}" if pd.notna(r[f"R@{k}_std"]) else ""
            row[f"R@{k}"] = f"{r[f'R@{k}']:.2f}{std} [{r[f'R@{k}_ci_low']:.1f}, {r[f'R@{k}_ci_high']:.1f}]"
        rows.append(row)
    for _, r in PAPER[PAPER["range_bin"].isin(table["range_bin"].unique())].iterrows():
        row = {
            "data": "paper (NCLT)",
            "method": r["method"].upper(),
            "range": r["range_bin"],
            "#query": str(r["n_query"]),
            "draws": "1",
        }
        for k in ks:
            row[f"R@{k}"] = f"{r[f'R@{k}']:.2f}"
        rows.append(row)
    return pd.DataFrame(rows)
