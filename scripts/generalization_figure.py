"""The generalization figure and tables: CL - SL Recall@1, paired, for every landmark subset of several runs
(seen and unseen tracks, a held-out area, an unseen session), each run's 06 tables as they are.

    .venv/bin/python scripts/generalization_figure.py OUT.png RUN_DIR[:LABEL] ...

Every test session of a run has its own rows. Beside the paper's SPL queries, the rows with any
observation as the query (06's `all` query set, where a run has it), for subsets whose SPL queries
are too few. Prints the paired rows (queries per draw, McNemar's median p) and every method's and
baseline's absolute Recall@K per subset as Markdown tables.
"""

from __future__ import annotations

import sys

import matplotlib

matplotlib.use("Agg")
import pandas as pd  # noqa: E402

from spl.app.notebook import open_run  # noqa: E402
from spl.runs import catalog  # noqa: E402
from spl.stages.evaluate import summary  # noqa: E402
from spl.stages.evaluate.figures import paired_by_setting  # noqa: E402
from spl.stages.figures import save_figure  # noqa: E402

PAIRED = ["run", "setting", "n_query", "diff_R@1", "diff_R@1_ci_low", "diff_R@1_ci_high", "mcnemar_p_median"]


def run_tables(spec: str):
    """(label, [(session, query set, paired table, recall table)]) of one RUN_DIR[:LABEL]."""
    run_dir, _, label = spec.partition(":")
    config, run = open_run(run_dir)
    label = label or run.dir.name
    tables = []
    for session in config.test_sessions:
        spl = catalog.recall_tables(run, session)
        tables.append((session, "SPL queries", spl["recall_paired"], spl["recall_overall"]))
        held = catalog.all_query_tables(run, session)
        if held is not None:
            tables.append((session, "any observation", held["recall_all_queries_paired"], held["recall_all_queries"]))
    return label, config, tables


def main(out: str, specs: list[str]) -> pd.DataFrame:
    frames, recalls, few = [], [], 0
    for spec in specs:
        label, config, tables = run_tables(spec)
        few = max(few, config.evaluate.min_queries)
        several = len(config.test_sessions) > 1
        for session, queries, paired, overall in tables:
            name = f"{label}, {queries}" + (f", queries {session}" if several else "")
            if len(paired):
                rows = summary.settings_rows(paired, config.evaluate.database_size, name)
                if config.unseen_session:  # every landmark is unseen_session: its row is the `all` row
                    rows = rows[rows["landmarks"] != summary.ALL]
                frames.append(rows)
            cells = overall[(overall["database"] == config.evaluate.database_size) & (overall["range_bin"] == "all")]
            recalls.append((name, cells[cells["landmarks"] != "all"]))
    if not frames:
        raise SystemExit("no run has CL and SL paired rows (06's recall_paired.csv): nothing to compare")
    rows = pd.concat(frames, ignore_index=True)
    save_figure(paired_by_setting(rows, min_queries=few), out)
    _print_markdown(rows[PAIRED], few)
    for name, cells in recalls:  # every method's and baseline's absolute recall in each subset
        shown = ["landmarks", "method", "n_query"] + [
            c for c in cells.columns if c.startswith("R@") and not c.endswith(("_seed_std", "_draw_std"))
        ]
        print(f"\n{name}")
        _print_markdown(cells[shown], few)
    return rows


def _print_markdown(frame: pd.DataFrame, min_queries: int) -> None:
    """A row with fewer than `min_queries` queries per draw shows its count and "too few", no number."""
    columns = list(frame.columns)
    print("| " + " | ".join(columns) + " |\n|" + "---|" * len(columns))
    for _, row in frame.iterrows():
        few = row["n_query"] < min_queries
        cells = [
            str(v) if not isinstance(v, float) else f"{v:.2f}" if name == "n_query" or not few else "too few"
            for name, v in row.items()
        ]
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
