"""Figures of 05_train: validation learning curves, training curves, a t-SNE of test embeddings."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from spl.runs import catalog
from spl.runs.pipeline import StageContext
from spl.stages.figures import method_style, placeholder, save_figure
from spl.stages.train.objectives import TRAINED


def write(ctx: StageContext) -> None:
    config, run = ctx.config, ctx.run
    trained = [m for m in TRAINED if m in config.train.methods]
    seeds = range(config.train.seeds)
    histories = {(m, k): catalog.history(run, m, k) for m in trained for k in seeds}
    baselines = _baselines(ctx)
    save_figure(learning_curves(histories, baselines), ctx.figure("learning_curves.png"))
    save_figure(training_curves(histories), ctx.figure("training_curves.png"))
    with_embeddings = [m for m in (*trained, "random") if catalog.has_embeddings(run, m)]
    obs, session = catalog.observations(run), config.test_sessions[0]
    save_figure(tsne(obs, run, with_embeddings, session, config.seed), ctx.figure("tsne.png"))


def _baselines(ctx: StageContext) -> dict[str, float]:
    """Validation Recall@1 of the untrained baselines (mean over seeds for random)."""
    out = {}
    if "random" in ctx.config.train.methods:
        values = [catalog.history(ctx.run, "random", k)["val_r1"].iloc[0] for k in range(ctx.config.train.seeds)]
        if np.isfinite(values).all():
            out["random"] = float(np.mean(values))
    if "raw" in ctx.config.train.methods and "validation" in catalog.raw_record(ctx.run):
        out["raw"] = catalog.raw_record(ctx.run)["validation"]["val_r1"]
    return out


def learning_curves(histories: dict[tuple[str, int], pd.DataFrame], baselines: dict[str, float]) -> plt.Figure:
    """Validation Recall@1 against epochs, one line per method and seed; a star marks the epoch
    whose weights were kept; dashed lines are the untrained baselines."""
    fig, ax = plt.subplots(figsize=(8, 4.5))
    scored = False
    for (method, k), h in histories.items():
        v = h[h["val_r1"].notna()]
        if v.empty:
            continue
        scored = True
        n_seeds = sum(1 for m, _ in histories if m == method)
        ax.plot(
            v["epoch"],
            v["val_r1"],
            "-",
            lw=1.2,
            alpha=0.85,
            color=method_style(method)[0],
            label=f"{method.upper()} ({n_seeds} seed{'s' if n_seeds > 1 else ''})" if k == 0 else None,
        )
        chosen = h[h["chosen"].astype(bool)]
        ax.plot(chosen["epoch"], chosen["val_r1"], "*", ms=11, color=method_style(method)[0], mec="k")
    for method, value in baselines.items():
        ax.axhline(value, ls="--", lw=1, color=method_style(method)[0], label=f"{method} (untrained)")
    if not scored:
        plt.close(fig)
        return placeholder("no validation tracks (train.validation_share = 0): no learning curves")
    ax.set(
        xlabel="epoch",
        ylabel="validation Recall@1 (%)",
        ylim=(0, None),
        title="Validation Recall@1 (held-out training-session tracks); * = chosen epoch",
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def training_curves(histories: dict[tuple[str, int], pd.DataFrame]) -> plt.Figure:
    """Loss and training accuracy per epoch (SL: class top-1; CL: partner top-1 in the batch)."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for (method, k), h in histories.items():
        label = method.upper() if k == 0 else None
        axes[0].plot(h.epoch, h.loss, "-", lw=1, color=method_style(method)[0], label=label)
        axes[1].plot(h.epoch, h.accuracy, "-", lw=1, color=method_style(method)[0], label=label)
    axes[0].set(xlabel="epoch", ylabel="training loss", title="loss")
    axes[1].set(xlabel="epoch", ylabel="training accuracy", title="accuracy (in-batch for CL)", ylim=(0, 1))
    for ax in axes:
        ax.grid(alpha=0.3)
        if histories:
            ax.legend()
    return fig


def tsne(obs: pd.DataFrame, run, methods: list[str], session: str, seed: int, n_landmarks: int = 8) -> plt.Figure:
    """Each colour one landmark, marker size growing with range: tight, separate clusters mean
    the encoder maps different views and ranges of one pole together (training seed 0)."""
    from sklearn.manifold import TSNE

    if "landmark_id" not in obs.columns:
        return placeholder("observations without landmark ids: no t-SNE of landmarks")
    test = obs[(obs.session == session) & (obs.landmark_id >= 0)]
    top = test.landmark_id.value_counts().index[:n_landmarks]
    sel = test[test.landmark_id.isin(top)]
    if len(sel) < 10 or not methods:
        return placeholder("too few test-session observations of common landmarks for a t-SNE")
    fig, axes = plt.subplots(1, len(methods), figsize=(5 * len(methods), 4.5), squeeze=False)
    for ax, method in zip(axes[0], methods):
        z = catalog.embeddings(run, method)[sel.index.to_numpy()]
        xy = TSNE(
            n_components=2, perplexity=min(30, max(5, len(sel) // 4)), random_state=seed, init="pca"
        ).fit_transform(z)
        codes = pd.Categorical(sel.landmark_id).codes
        ax.scatter(xy[:, 0], xy[:, 1], c=codes, cmap="tab10", s=8 + sel["range"].to_numpy() * 2, alpha=0.8)
        ax.set(title=f"{method.upper()} ({len(sel)} observations of {len(top)} landmarks)", xticks=[], yticks=[])
    return fig
