"""The convergence study's figure: validation Recall@1 against epochs of several training runs.

    .venv/bin/python scripts/convergence_figure.py OUT.png RUN_DIR[:METHOD[:LABEL]] ...

Each RUN_DIR is a run folder whose 05_train trained METHOD (default: every trained method) for
seed folder 0; the curves are read from its history.csv (or, while training, its last.pt).
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402


def history(run_dir: Path, method: str) -> pd.DataFrame:
    folder = run_dir / "05_train" / method / "seed0"
    if (folder / "history.csv").exists():
        return pd.read_csv(folder / "history.csv")
    import torch

    return pd.DataFrame(torch.load(folder / "last.pt", weights_only=False)["history"])


def main(out: str, specs: list[str]) -> None:
    fig, ax = plt.subplots(figsize=(9, 5))
    for spec in specs:
        run_dir, method, label = (spec.split(":") + ["", ""])[:3]
        h = history(Path(run_dir), method)
        v = h[h["val_r1"].notna()] if "val_r1" in h else h.iloc[:0]
        best = v.loc[v["val_r1"].idxmax()] if len(v) else None
        name = label or f"{Path(run_dir).name} {method}"
        ax.plot(
            v["epoch"], v["val_r1"], "-", lw=1.3, label=f"{name} (best {best['val_r1']:.1f} at {int(best['epoch'])})"
        )
    split = pd.read_parquet(Path(specs[0].split(":")[0]) / "05_train" / "split.parquet")
    n_val = int((split["role"] == "validation").sum())
    ax.set(
        xlabel="epoch (every training track once)",
        ylabel="validation Recall@1 (%)",
        ylim=(0, None),
        title=f"Convergence study, training seed 0: validation Recall@1 ({n_val} held-out tracks)",
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=9)
    fig.savefig(out, dpi=110, bbox_inches="tight")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
