"""Figures of 04_pole_image: galleries, session pairs, mean images and empty rates by range."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from spl.runs import catalog
from spl.runs.pipeline import StageContext
from spl.stages.figures import draw_pole_image, placeholder, save_figure

RANGE_BINS = (0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0)  # m; the paper reports <= 5 m and (5, 10] m


def write(ctx: StageContext) -> None:
    config, run = ctx.config, ctx.run
    obs, images, stats = catalog.observations(run).reset_index(drop=True), catalog.images(run), catalog.image_stats(run)
    if (obs["landmark_id"] >= 0).any():
        landmark = pick_landmark(obs, config.data.sessions)
        fig = gallery(images, obs, stats, landmark, config.train_session, n=10, radius=config.image.radius)
        save_figure(fig, ctx.figure("gallery.png"))
        fig = sessions_side_by_side(images, obs, landmark, config.data.sessions, ranges=(4.0, 10.0, 20.0))
        save_figure(fig, ctx.figure("landmark_two_sessions.png"))
    else:
        for name in ("gallery.png", "landmark_two_sessions.png"):
            save_figure(placeholder("no landmark: no training track matched in a test session"), ctx.figure(name))
    if len(obs) == 0:
        for name in ("mean_image_by_range.png", "empty_rate_by_range.png"):
            save_figure(placeholder("no observations: no Pole-Images"), ctx.figure(name))
        return
    means, counts = mean_images_by_range(images, obs["range"].to_numpy())
    save_figure(mean_by_range_figure(means, counts), ctx.figure("mean_image_by_range.png"))
    _, fig = empty_rate_by_range(obs, stats)
    save_figure(fig, ctx.figure("empty_rate_by_range.png"))


def range_bin_labels(bins=RANGE_BINS) -> list[str]:
    return [f"({lo:.0f}, {hi:.0f}] m" for lo, hi in zip(bins[:-1], bins[1:])]


def pick_landmark(obs: pd.DataFrame, sessions: list[str]) -> int:
    """The landmark seen most often in its less-seen session (ties: the wider range span)."""
    common = obs[obs["landmark_id"] >= 0]
    if common.empty:
        raise ValueError("no landmark (landmark_id >= 0) in the observations table")
    per = (
        common.groupby(["landmark_id", "session"]).size().unstack(fill_value=0).reindex(columns=sessions, fill_value=0)
    )
    span = common.groupby("landmark_id")["range"].agg(lambda r: r.max() - r.min())
    score = pd.DataFrame({"seen": per.min(axis=1), "span": span}).sort_values(["seen", "span"], ascending=False)
    return int(score.index[0])


def _show(
    ax: plt.Axes,
    image: np.ndarray,
    title: str,
    vmax: float = 255,
    vmin: float = 0.5,
    spread: int = 1,
    radius: float = 3.0,
) -> None:
    draw_pole_image(ax, image, title, radius, vmax, vmin, spread)


def gallery(
    images: np.ndarray,
    obs: pd.DataFrame,
    stats: pd.DataFrame,
    landmark_id: int,
    session: str,
    n: int = 10,
    radius: float = 3.0,
) -> plt.Figure:
    """`n` images of one landmark in one session from close to far, n_points and range under each."""
    mine = obs.index[(obs["landmark_id"] == landmark_id) & (obs["session"] == session)]
    order = mine[np.argsort(obs.loc[mine, "range"].to_numpy(), kind="stable")]
    pick = order[np.unique(np.linspace(0, len(order) - 1, min(n, len(order))).round().astype(int))]
    cols = min(5, len(pick))
    nrows = int(np.ceil(len(pick) / cols))
    fig, axes = plt.subplots(nrows, cols, figsize=(3.2 * cols, 2.2 * nrows), squeeze=False)
    for ax, i in zip(axes.flat, pick):
        _show(
            ax,
            images[i],
            f"range {obs.at[i, 'range']:.1f} m, n_points {obs.at[i, 'n_points']}\n"
            f"points used {stats.at[i, 'points_used']}, cells {stats.at[i, 'occupied_cells']}",
        )
    for ax in axes.flat[len(pick) :]:
        ax.axis("off")
    fig.supxlabel(f"theta (deg); rows: r = 0 (top) .. {radius:g} m (bottom)", fontsize=8)
    fig.suptitle(f"Landmark {landmark_id}, session {session}: {len(mine)} observations, close to far", fontsize=10)
    fig.tight_layout()
    return fig


def sessions_side_by_side(
    images: np.ndarray, obs: pd.DataFrame, landmark_id: int, sessions: list[str], ranges=(4.0, 10.0, 20.0)
) -> plt.Figure:
    """The same landmark in every session: for each target range, each session's nearest observation."""
    fig, axes = plt.subplots(
        len(ranges), len(sessions), figsize=(4.2 * len(sessions), 2.3 * len(ranges)), squeeze=False
    )
    for r_i, target in enumerate(ranges):
        for s_i, session in enumerate(sessions):
            mine = obs[(obs["landmark_id"] == landmark_id) & (obs["session"] == session)]
            ax = axes[r_i, s_i]
            if mine.empty:
                ax.axis("off")
                continue
            i = (mine["range"] - target).abs().idxmin()
            _show(ax, images[i], f"{session}: range {obs.at[i, 'range']:.1f} m, n_points {obs.at[i, 'n_points']}")
    fig.suptitle(f"Landmark {landmark_id} in every session (theta from +x of W: columns aligned)", fontsize=10)
    fig.tight_layout()
    return fig


def mean_images_by_range(
    images: np.ndarray, ranges: np.ndarray, bins=RANGE_BINS, chunk: int = 2048
) -> tuple[np.ndarray, np.ndarray]:
    """(bins-1, rows, cols) mean image per range bin and the counts, streamed over the memmap in chunks.

    Integer sums per bin (exact, whatever the order), not `np.add.at` (half the stage's time
    on the paper profile)."""
    which = np.digitize(ranges, bins[1:-1], right=True)
    inside = (ranges > bins[0]) & (ranges <= bins[-1])
    sums = np.zeros((len(bins) - 1, *images.shape[1:]), dtype=np.int64)
    for start in range(0, len(images), chunk):
        block = np.asarray(images[start : start + chunk])
        w, keep = which[start : start + chunk], inside[start : start + chunk]
        for b in np.unique(w[keep]):
            sums[b] += block[keep & (w == b)].sum(axis=0, dtype=np.int64)
    counts = np.bincount(which[inside], minlength=len(bins) - 1)
    return sums / np.maximum(counts, 1)[:, None, None], counts


def mean_by_range_figure(means: np.ndarray, counts: np.ndarray, bins=RANGE_BINS) -> plt.Figure:
    """One panel per range bin: the mean image of all observations in it."""
    cols = 3
    nrows = int(np.ceil(len(means) / cols))
    fig, axes = plt.subplots(nrows, cols, figsize=(4.2 * cols, 2.4 * nrows), squeeze=False)
    vmax = max(float(means.max()), 1.0)
    for ax, mean, n, label in zip(axes.flat, means, counts, range_bin_labels(bins)):
        _show(ax, mean, f"range {label}: {n} images", vmax=vmax, vmin=1e-3, spread=0)
    for ax in axes.flat[len(means) :]:
        ax.axis("off")
    fig.suptitle("Mean Pole-Image per range bin (shared colour scale; white: never occupied)", fontsize=10)
    fig.tight_layout()
    return fig


def empty_rate_by_range(obs: pd.DataFrame, stats: pd.DataFrame, bins=RANGE_BINS) -> tuple[pd.DataFrame, plt.Figure]:
    """Share of empty images (no occupied cell) and occupied cells per range bin and session."""
    frame = pd.DataFrame(
        {
            "session": obs["session"].to_numpy(),
            "occupied": stats["occupied_cells"].to_numpy(),
            "range_bin": pd.cut(obs["range"], list(bins), labels=range_bin_labels(bins)),
        }
    )
    frame["empty"] = frame["occupied"] == 0
    grouped = frame.groupby(["range_bin", "session"], observed=False)
    table = grouped.agg(
        images=("empty", "size"),
        empty=("empty", "sum"),
        occupied_p25=("occupied", lambda c: c.quantile(0.25)),
        occupied_p50=("occupied", "median"),
        occupied_p75=("occupied", lambda c: c.quantile(0.75)),
    ).reset_index()
    table["empty_rate"] = table["empty"] / table["images"].where(table["images"] > 0)
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 3.6))
    labels = range_bin_labels(bins)
    x = np.arange(len(labels))
    sessions = list(dict.fromkeys(obs["session"]))
    width = 0.8 / max(len(sessions), 1)
    for k, session in enumerate(sessions):
        part = table[table["session"] == session].set_index("range_bin").reindex(labels)
        ax.bar(x + k * width, 100 * part["empty_rate"].fillna(0), width, label=session)
        ax2.errorbar(
            x + k * width,
            part["occupied_p50"],
            fmt="o-",
            capsize=3,
            label=session,
            yerr=[part["occupied_p50"] - part["occupied_p25"], part["occupied_p75"] - part["occupied_p50"]],
        )
    top = float(100 * table["empty_rate"].max()) if table["empty_rate"].notna().any() else 0.0
    ax.set_ylim(0, max(1.0, 1.2 * top))
    for a in (ax, ax2):
        a.set_xticks(x + width * (len(sessions) - 1) / 2, labels, fontsize=8)
        a.grid(axis="y", alpha=0.3)
        a.legend(fontsize=8)
        a.set_xlabel("observation range")
    ax.set(ylabel="empty images (%)", title="Empty Pole-Images by range")
    ax2.set(ylabel="occupied cells per image", yscale="log", title="Occupied cells (median, quartiles)")
    fig.tight_layout()
    return table, fig
