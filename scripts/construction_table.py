"""What decides the verdict: the construction crossing's table, effects and figure (spl/app/construction.py).

    .venv/bin/python scripts/construction_table.py OUT_FOLDER RUN_DIR [RUN_DIR ...] [--previous FOLDER]

Writes OUT_FOLDER/construction_cells.csv (one row per run: detector x extent, what the encoders saw,
the queries, SL and CL recall, CL - SL paired), construction_replicates.csv (each run's bootstrap
replicates of its CL - SL, which the effects' intervals are made of), construction_effects.csv (each
factor's effect on CL - SL with its interval) and construction.png, and prints both tables as
Markdown. With `--previous FOLDER`, the cells and replicates that an earlier call wrote there are
kept for every run not given again (a cell computed in another session need not be run again to
enter the effects; each row names its commit). With OUT_FOLDER `reports/<run id>` the run's report
shows them; `docs/` is where docs/results.md reads them from.
"""

from __future__ import annotations

import sys
from pathlib import Path


def figure(cells, effects, path: Path) -> None:
    """CL - SL per cell (left) and each factor's effect (right), 95 % intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from spl.stages.figures import save_figure

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.2), gridspec_kw={"width_ratios": [1.2, 1]})
    y = range(len(cells))
    value = cells["cl_sl_all_diff_R@1"]
    left.errorbar(
        value,
        y,
        xerr=[value - cells["cl_sl_all_diff_R@1_ci_low"], cells["cl_sl_all_diff_R@1_ci_high"] - value],
        fmt="o",
        capsize=3,
    )
    left.set_yticks(list(y), cells["construction"])
    left.axvline(0, color="grey", lw=0.8)
    left.set_xlabel("CL − SL, Recall@1 (points)")
    left.set_title("each construction")
    labels = [f"{r.contrast} ({r.held})" for r in effects.itertuples()]
    y = range(len(effects))
    right.errorbar(
        effects["effect"],
        y,
        xerr=[effects["effect"] - effects["ci_low"], effects["ci_high"] - effects["effect"]],
        fmt="s",
        color="C1",
        capsize=3,
    )
    right.set_yticks(list(y), labels)
    right.axvline(0, color="grey", lw=0.8)
    right.set_xlabel("change of CL − SL (points)")
    right.set_title("each factor")
    fig.tight_layout()
    save_figure(fig, path)


def main(out: Path, run_dirs: list[Path], previous: Path | None = None) -> None:
    # isort: off
    from spl.app import construction  # spl before NumPy: SPL_PORTABLE=1 caps NumPy as it loads
    import numpy as np
    import pandas as pd

    # isort: on
    from spl.runs.artifacts import Run
    from spl.runs.atomic import write_csv

    runs = [Run.open(d) for d in run_dirs]
    cells = construction.cells(runs)
    cells.insert(1, "commit", [str((run.manifest().get("git") or {}).get("commit") or "")[:7] for run in runs])
    draws = construction.all_replicates(runs)
    if previous is not None:
        kept = pd.read_csv(previous / "construction_cells.csv")
        kept = kept[~kept["run"].isin(cells["run"])]
        replicated = pd.read_csv(previous / "construction_replicates.csv")
        for run_id in kept["run"]:
            draws[run_id] = replicated.loc[replicated["run"] == run_id, "cl_sl_R@1"].to_numpy()
            if not len(draws[run_id]):
                raise SystemExit(f"{previous / 'construction_replicates.csv'}: no replicates of run {run_id!r}")
        cells = pd.concat([kept, cells], ignore_index=True)
    effects = construction.effects_from(cells, draws)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "construction_cells.csv", cells)
    replicates = pd.DataFrame(
        [(run_id, i, v) for run_id, values in draws.items() for i, v in enumerate(np.asarray(values))],
        columns=["run", "replicate", "cl_sl_R@1"],
    )
    write_csv(out / "construction_replicates.csv", replicates)
    write_csv(out / "construction_effects.csv", effects)
    figure(cells, effects, out / "construction.png")
    for frame in (construction.formatted(cells), construction.effects_formatted(effects)):
        print("| " + " | ".join(frame.columns) + " |\n|" + "---|" * len(frame.columns))
        for _, row in frame.iterrows():
            print("| " + " | ".join(str(v) for v in row) + " |")
        print()


if __name__ == "__main__":
    args = sys.argv[1:]
    previous = None
    if "--previous" in args:
        at = args.index("--previous")
        if at + 1 >= len(args):
            raise SystemExit(__doc__)
        previous = Path(args[at + 1])
        del args[at : at + 2]
    if len(args) < 2:
        raise SystemExit(__doc__)
    main(Path(args[0]), [Path(p) for p in args[1:]], previous)
