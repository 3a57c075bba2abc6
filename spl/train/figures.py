"""Figures of 05_train: training curves and a t-SNE of test-session embeddings."""

from __future__ import annotations

import matplotlib.pyplot as plt
import pandas as pd

from spl import catalog
from spl.figures import placeholder, save_figure
from spl.pipeline import StageContext

TRAINED = ("sl", "cl")


def write(ctx: StageContext) -> None:
    config, run = ctx.config, ctx.run
    trained = [m for m in TRAINED if m in config.train.methods]
    save_figure(training_curves({m: catalog.history(run, m) for m in trained}), ctx.figure("training_curves.png"))
    with_embeddings = [m for m in (*trained, "random") if catalog.has_embeddings(run, m)]
    save_figure(
        tsne(catalog.observations(run), run, with_embeddings, config.test_session, config.seed), ctx.figure("tsne.png")
    )


def training_curves(histories: dict[str, pd.DataFrame]) -> plt.Figure:
    """Loss and training accuracy per epoch (SL: class top-1; CL: partner top-1 in the batch)."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for method, h in histories.items():
        axes[0].plot(h.epoch, h.loss, "-o", ms=3, label=method.upper())
        axes[1].plot(h.epoch, h.accuracy, "-o", ms=3, label=method.upper())
    axes[0].set(xlabel="epoch", ylabel="training loss", title="loss")
    axes[1].set(xlabel="epoch", ylabel="training accuracy", title="accuracy (in-batch for CL)", ylim=(0, 1))
    for ax in axes:
        ax.grid(alpha=0.3)
        if histories:
            ax.legend()
    return fig


def tsne(obs: pd.DataFrame, run, methods: list[str], session: str, seed: int, n_landmarks: int = 8) -> plt.Figure:
    """Each colour one landmark, marker size growing with range: tight, separate clusters mean
    the encoder maps different views and ranges of one pole together."""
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
