"""Localization against the window of travel the robot accumulates poles over (08, `localize.window_m`).

    .venv/bin/python scripts/window_table.py OUT.csv RUN_DIR [RUN_DIR ...]

Each RUN_DIR is one run with some `localize.window_m` (e.g. the variants of `spl ablate --profile
paper --vary localize.window_m=0,10,20,50 --through 08_localize`, whose 01-07 are the base run's);
runs of several constructions (detector and local map) are told apart by a `construction` column.
One row per construction, window, view and method (the map-verified descriptors, the
candidates-only ones and geometry alone): success within each of `localize.success_m`, no fix and
wrong fix with their intervals (08's localize_summary.csv, the test session), from
localize_first_fix.csv the median and 90th percentile of the route distance to the first correct fix,
and from localize_paired.csv each method's success less geometry's on the same places
(`vs_geometry_*`, the middle distance, with the paired interval).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

# isort: off
import spl  # noqa: F401  (first: SPL_PORTABLE=1 caps NumPy as it loads)
import pandas as pd

# isort: on

METHODS = ("sl+map", "cl+map", "geometry", "sl", "cl")


def window_rows(
    summary: pd.DataFrame,
    first_fix: pd.DataFrame | None,
    window: float,
    session: str,
    construction: str = "",
    paired: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """One window's rows: `summary` and `first_fix` are 08's tables, kept for `session` and METHODS."""
    mine = summary[(summary["session"] == session) & summary["method"].isin(METHODS)]
    keep = ["view", "method", "places"] + [
        c
        for c in mine.columns
        if c.startswith(("success_", "no_fix", "wrong_fix")) or c in ("fixes", "median_error_m", "median_hypotheses")
    ]
    out = mine[keep].assign(window_m=window)
    if first_fix is not None and len(first_fix):
        fix = first_fix[first_fix["session"] == session][
            ["view", "method", "median_m_to_first_fix", "p90_m_to_first_fix", "never_fixed"]
        ]
        out = out.merge(fix, on=["view", "method"], how="left")
    base = "diff_success_1m"  # the middle distance, as the summary's success_1m
    if paired is not None and base in paired.columns:
        versus = paired[(paired["session"] == session) & (paired["method_b"] == "geometry")].rename(
            columns={
                "method_a": "method",
                base: "vs_geometry",
                f"{base}_ci_low": "vs_geometry_ci_low",
                f"{base}_ci_high": "vs_geometry_ci_high",
            }
        )
        keep = ["view", "method", "vs_geometry", "vs_geometry_ci_low", "vs_geometry_ci_high"]
        out = out.merge(versus[keep], on=["view", "method"], how="left")
    out = out.assign(construction=construction)
    first = ["construction", "window_m"]
    return out[[*first, *[c for c in out.columns if c not in first]]]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("runs", nargs="+", type=Path)
    args = parser.parse_args()
    from spl.app.construction import construction_label
    from spl.runs.artifacts import Run
    from spl.runs.atomic import write_csv

    frames = []
    for run_dir in args.runs:
        run = Run.open(run_dir)
        folder = run_dir / "08_localize"
        if not (folder / "localize_summary.csv").exists():
            sys.exit(f"{run_dir}: no 08_localize/localize_summary.csv (run `spl localize` on it first)")
        first = folder / "localize_first_fix.csv"
        paired = folder / "localize_paired.csv"
        frames.append(
            window_rows(
                pd.read_csv(folder / "localize_summary.csv"),
                pd.read_csv(first) if first.exists() else None,
                run.config.localize.window_m,
                run.config.test_sessions[0],
                construction_label(run),
                pd.read_csv(paired) if paired.exists() else None,
            )
        )
    order = ["construction", "view", "window_m"]
    table = pd.concat(frames, ignore_index=True).sort_values(order, kind="stable")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_csv(args.out, table)
    print(table.round(1).to_string(index=False))


if __name__ == "__main__":
    main()
