"""Issue #28's figure and table: CL - SL Recall@1, paired, for every landmark subset of several runs
(seen and unseen tracks, a held-out area, an unseen session), each run's 06 tables as they are.

    .venv/bin/python scripts/generalization_figure.py OUT.png RUN_DIR[:LABEL] ...

Prints the rows (with the queries per draw and McNemar's median p) as a Markdown table.
"""

from __future__ import annotations

import sys

import matplotlib

matplotlib.use("Agg")
import pandas as pd  # noqa: E402

from spl import catalog  # noqa: E402
from spl.evaluate import summary  # noqa: E402
from spl.evaluate.figures import paired_by_setting  # noqa: E402
from spl.figures import save_figure  # noqa: E402
from spl.notebook import open_run  # noqa: E402


def main(out: str, specs: list[str]) -> pd.DataFrame:
    frames = []
    for spec in specs:
        run_dir, _, label = spec.partition(":")
        config, run = open_run(run_dir)
        paired = catalog.recall_tables(run)["recall_paired"]
        frames.append(summary.settings_rows(paired, config.evaluate.database_size, label or run.dir.name))
    rows = pd.concat(frames, ignore_index=True)
    save_figure(paired_by_setting(rows), out)
    columns = ["run", "setting", "n_query", "diff_R@1", "diff_R@1_ci_low", "diff_R@1_ci_high", "mcnemar_p_median"]
    _print_markdown(rows[columns])
    for spec in specs:  # every method's and baseline's absolute recall in each subset
        run_dir, _, label = spec.partition(":")
        config, run = open_run(run_dir)
        overall = catalog.recall_tables(run)["recall_overall"]
        cells = overall[(overall["database"] == config.evaluate.database_size) & (overall["range_bin"] == "all")]
        shown = ["session", "landmarks", "method", "n_query"] + [
            c for c in cells.columns if c.startswith("R@") and not c.endswith(("_seed_std", "_draw_std"))
        ]
        print(f"\n{label or run.dir.name}")
        _print_markdown(cells[cells["landmarks"] != "all"][shown])
    return rows


def _print_markdown(frame: pd.DataFrame) -> None:
    columns = list(frame.columns)
    print("| " + " | ".join(columns) + " |\n|" + "---|" * len(columns))
    for _, row in frame.iterrows():
        print("| " + " | ".join(f"{v:.2f}" if isinstance(v, float) else str(v) for v in row) + " |")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
