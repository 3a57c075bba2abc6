"""What the dataset keeps at 10 Hz: one row per `track.view_spacing_m`, written from runs.

    .venv/bin/python scripts/fullrate_table.py RUN_DIR [RUN_DIR ...] [--write]

Each RUN_DIR is a run of the `fullrate` profile (or of real 10 Hz sessions) with some
`track.view_spacing_m`, e.g. the base run and the variants of `spl ablate --profile fullrate --vary
track.view_spacing_m=2.4,1.2,0.6`. A row says what 03 cut the dataset from (dataset scans of all
scans, observations, SPL observations of the test session), what it cost (04's images on disk,
seconds and peak memory of 03-06, 05's seconds summed over its trained encoders' jobs; a stage a variant
linked from its base run is the base's) and what it gave: SL and CL Recall@1 of the test
session's SPL queries against every landmark, and CL - SL paired on the same queries with its
interval over training seeds, database draws and queries (06's tables), with the seeds behind
them. Prints the Markdown table and writes `docs/fullrate.csv`; `--write` also puts the table
into docs/performance.md between its `fullrate:spacing` markers.
"""

from __future__ import annotations

import argparse
from pathlib import Path

# isort: off
import spl  # noqa: F401  (first: SPL_PORTABLE=1 caps NumPy as it loads)
import pandas as pd
from results import RunResults  # scripts/results.py, beside this file

# isort: on

ROOT = Path(__file__).resolve().parents[1]
CSV = ROOT / "docs" / "fullrate.csv"
PERFORMANCE = ROOT / "docs" / "performance.md"
BEGIN, END = "<!-- fullrate:spacing (scripts/fullrate_table.py --write) -->", "<!-- /fullrate:spacing -->"
COSTED = ("03_track", "04_pole_image", "05_train", "06_range_analysis")


def run_row(run_dir: Path) -> dict:
    """One run's row (see the module doc)."""
    from spl.stages.evaluate import summary

    results = RunResults(run_dir)  # the test session's 06 tables, as docs/results.md reads them
    config, done = results.config, results.manifest["stages"]
    track = done["03_track"]["counts"]
    test = config.test_sessions[0]
    row = {
        "view_spacing_m": float(config.track.view_spacing_m),
        "dataset_scans": sum(track[s]["dataset_scans"] for s in config.data.sessions),
        "scans": sum(track[s]["scans"] for s in config.data.sessions),
        "observations": sum(track[s]["observations"] for s in config.data.sessions),
        "spl_observations_test": track[test]["spl_observations"],
        "images_GB": (run_dir / "04_pole_image" / "images.npy").stat().st_size / 1e9,
    }
    for stage in COSTED:
        record = done.get(stage, {})
        row[f"{stage[:2]}_s"] = record.get("seconds")
        row[f"{stage[:2]}_peak_GB"] = record.get("peak_rss_bytes", 0) / 1e9 if record else None
    counts = done.get("05_train", {}).get("counts", {})
    row["train_job_s"] = sum(v for k, v in counts.items() if k.endswith("_seconds") and not k.startswith("random"))
    mine = summary.headline(results.tables["recall_overall"], results.size).set_index("method")
    pair = results.cl_sl()
    row.update(
        landmarks=int(mine.loc["sl", "database_entries"]),
        spl_queries_per_draw=float(mine.loc["sl", "n_query"]),
        train_seeds=int(mine.loc["sl", "train_seeds"]),
        sl_R1=mine.loc["sl", "R@1"],
        sl_R1_ci=(mine.loc["sl", "R@1_ci_low"], mine.loc["sl", "R@1_ci_high"]),
        cl_R1=mine.loc["cl", "R@1"],
        cl_R1_ci=(mine.loc["cl", "R@1_ci_low"], mine.loc["cl", "R@1_ci_high"]),
        cl_minus_sl=pair["diff_R@1"],
        cl_minus_sl_ci=(pair["diff_R@1_ci_low"], pair["diff_R@1_ci_high"]),
        run=run_dir.name,
    )
    return row


def _interval(value: float, ci: tuple[float, float], signed: bool = False) -> str:
    f = "{:+.1f}" if signed else "{:.1f}"
    return f"{f.format(value)} [{f.format(ci[0])}, {f.format(ci[1])}]"


def markdown(rows: list[dict]) -> str:
    head = (
        "| view spacing | dataset scans / all | observations | SPL queries per draw (test) | images on disk | "
        "03 + 04 s | 05 s (training jobs, summed) | 06 s | peak, 03-06 | seeds | SL R@1 | CL R@1 | CL − SL R@1 |"
    )
    lines = [head, "|" + "---|" * head.count(" | ") + "---|"]
    for r in sorted(
        rows, key=lambda r: -r["view_spacing_m"] if r["view_spacing_m"] else float("inf")
    ):  # every scan last
        spacing = f"{r['view_spacing_m']:g} m" if r["view_spacing_m"] else "every scan"
        peak = max(r[f"{s[:2]}_peak_GB"] or 0 for s in COSTED)
        lines.append(
            f"| {spacing} | {r['dataset_scans']:,} / {r['scans']:,} | {r['observations']:,} | "
            f"{r['spl_queries_per_draw']:,.0f} | {r['images_GB']:.2f} GB | {r['03_s'] + r['04_s']:.0f} | "
            f"{r['05_s']:.0f} ({r['train_job_s']:.0f}) | {r['06_s']:.0f} | {peak:.2f} GB | {r['train_seeds']} | "
            f"{_interval(r['sl_R1'], r['sl_R1_ci'])} | {_interval(r['cl_R1'], r['cl_R1_ci'])} | "
            f"{_interval(r['cl_minus_sl'], r['cl_minus_sl_ci'], signed=True)} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--write", action="store_true", help="also write the table into docs/performance.md")
    args = parser.parse_args()
    rows = [run_row(r) for r in args.runs]
    frame = pd.DataFrame(rows)
    for column in [c for c in frame.columns if c.endswith("_ci")]:
        frame[[f"{column}_low", f"{column}_high"]] = pd.DataFrame(frame.pop(column).tolist(), index=frame.index)
    frame.to_csv(CSV, index=False, float_format="%.6g")
    table = markdown(rows)
    print(table)
    if args.write:
        text = PERFORMANCE.read_text()
        if BEGIN not in text or END not in text:
            raise SystemExit(f"{PERFORMANCE}: no {BEGIN} ... {END} markers to write between")
        before, rest = text.split(BEGIN, 1)
        PERFORMANCE.write_text(before + BEGIN + "\n" + table + END + rest.split(END, 1)[1])


if __name__ == "__main__":
    main()
