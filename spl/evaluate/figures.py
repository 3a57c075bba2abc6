"""Figures of 06_range_analysis: Recall@K curves, recall by range, retrieval examples."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from spl import catalog
from spl.artifacts import Run
from spl.evaluate.methods import method_embeddings
from spl.figures import save_figure
from spl.pipeline import StageContext

METHOD_STYLE = {
    "cl": ("tab:blue", "CL"),
    "sl": ("tab:orange", "SL"),
    "raw": ("tab:gray", "raw"),
    "random": ("tab:green", "random"),
}


def write(ctx: StageContext) -> None:
    config, run = ctx.config, ctx.run
    tables = catalog.recall_tables(run)
    database, _ = catalog.draws(run)
    n_db = int(database.groupby("seed").size().iloc[0]) if len(database) else None
    save_figure(recall_curves(tables["recall_curve"], n_db), ctx.figure("recall_curves.png"))
    save_figure(recall_by_range(tables["recall_by_range"], k=1), ctx.figure("recall_by_range.png"))
    methods = set(tables["recall_overall"]["method"]) if len(tables["recall_overall"]) else set()
    for method in ("cl", "sl"):
        if catalog.has_embeddings(run, method) and method in methods:
            fig = retrieval_examples(run, method, config.evaluate.examples)
            save_figure(fig, ctx.figure(f"retrieval_examples_{method}.png"))


def recall_curves(curve: pd.DataFrame, n_db: int | None = None) -> plt.Figure:
    """Recall@K for K = 1..25, one line per method (all seeds' queries pooled)."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for method, g in curve.groupby("method", sort=False):
        colour, label = METHOD_STYLE.get(method, ("k", method))
        ax.plot(g["k"], g["recall"], "-o", ms=3, color=colour, label=label)
    if n_db:
        k = np.arange(1, curve["k"].max() + 1)
        ax.plot(k, 100 * k / n_db, ":", color="k", lw=1, label=f"chance ({n_db} entries)")
    ax.set(xlabel="K", ylabel="Recall@K (%)", title="Recall@K of SPL queries against the database", ylim=(0, 100))
    ax.grid(alpha=0.3)
    ax.legend()
    return fig


def recall_by_range(by_range: pd.DataFrame, k: int = 1) -> plt.Figure:
    """Recall@k per range bin with bootstrap intervals, methods side by side."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    bins = list(dict.fromkeys(by_range["range_bin"]))
    methods = list(dict.fromkeys(by_range["method"]))
    width = 0.8 / max(len(methods), 1)
    for i, method in enumerate(methods):
        g = by_range[by_range["method"] == method].set_index("range_bin").reindex(bins)
        x = np.arange(len(bins)) + (i - (len(methods) - 1) / 2) * width
        y = g[f"R@{k}"].to_numpy()
        err = np.vstack([y - g[f"R@{k}_ci_low"].to_numpy(), g[f"R@{k}_ci_high"].to_numpy() - y])
        colour, label = METHOD_STYLE.get(method, ("k", method))
        ax.bar(x, y, width, color=colour, alpha=0.8, label=label)
        ax.errorbar(x, y, yerr=err, fmt="none", ecolor="k", capsize=3, lw=1)
    counts = by_range.drop_duplicates("range_bin").set_index("range_bin").reindex(bins)["n_query"]
    ax.set_xticks(np.arange(len(bins)), [f"{b}\n({n:.0f} queries)" for b, n in zip(bins, counts)])
    ax.set(
        ylabel=f"Recall@{k} (%)", title=f"Recall@{k} by query range (bars: mean over seeds; whiskers: 95% bootstrap CI)"
    )
    ax.grid(axis="y", alpha=0.3)
    ax.legend()
    return fig


def retrieval_examples(run: Run, method: str, n_examples: int = 6, seed: int | None = None) -> plt.Figure:
    """Queries (left) with their top-5 database entries; green frame = the right landmark.

    Half the rows are successes (R@5 hits), half failures, when both exist.
    """
    database, queries = catalog.draws(run)
    seed = int(queries["seed"].min()) if seed is None else seed
    q, d = (
        queries[queries["seed"] == seed].reset_index(drop=True),
        database[database["seed"] == seed].reset_index(drop=True),
    )
    images = catalog.images(run)
    qe, de = method_embeddings(run, method, q["row"].to_numpy()), method_embeddings(run, method, d["row"].to_numpy())
    top = np.argsort(-(qe @ de.T), axis=1, kind="stable")[:, :5]
    hit = (d["landmark_id"].to_numpy()[top] == q["landmark_id"].to_numpy()[:, None]).any(axis=1)
    rng = np.random.default_rng(0)
    good, bad = np.flatnonzero(hit), np.flatnonzero(~hit)
    half = n_examples // 2
    chosen = list(rng.permutation(good)[: max(half, n_examples - len(bad))]) + list(
        rng.permutation(bad)[: n_examples - half]
    )
    chosen = chosen[:n_examples]
    fig, axes = plt.subplots(len(chosen), 6, figsize=(15, 1.9 * len(chosen)), squeeze=False)
    for row, qi in enumerate(chosen):
        axes[row, 0].imshow(images[q["row"][qi]], cmap="gray", aspect="auto", vmin=0, vmax=255)
        axes[row, 0].set_title(f"query: {q['n_points'][qi]} pts, {q['range'][qi]:.1f} m", fontsize=8)
        for col, di in enumerate(top[qi], start=1):
            ax = axes[row, col]
            ax.imshow(images[d["row"][di]], cmap="gray", aspect="auto", vmin=0, vmax=255)
            right = d["landmark_id"][di] == q["landmark_id"][qi]
            for spine in ax.spines.values():
                spine.set(color="tab:green" if right else "tab:red", linewidth=3 if right else 1)
            ax.set_title(f"#{col}" + (" (correct)" if right else ""), fontsize=8)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(
        f"{method.upper()}: SPL queries and their top-5 retrievals (seed {seed}); rows: r (radius), columns: theta"
    )
    fig.tight_layout()
    return fig
