"""Figures of 07_range_sweep: recall against distance, points against distance, one landmark's images."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from spl.config import HEADLINE_PAIR
from spl.runs.pipeline import StageContext
from spl.stages.figures import draw_pole_image, method_style, placeholder, save_figure

VARIANT_STYLE = {"true": ("-", "true centre"), "detected": ("--", "detected centre")}


def write(ctx: StageContext) -> None:
    run_dir = ctx.out_dir
    observations = pd.read_parquet(run_dir / "observations.parquet")
    if observations.empty:
        for name in ("recall_by_distance.png", "points_by_distance.png", "sweep_gallery.png"):
            save_figure(placeholder("no sweep observations (see the stage's warnings)"), ctx.figure(name))
        return
    recall = pd.read_csv(run_dir / "recall_by_distance.csv")
    effective = pd.read_csv(run_dir / "effective_range.csv")
    save_figure(recall_by_distance(recall, effective), ctx.figure("recall_by_distance.png"))
    points = pd.read_csv(run_dir / "points_by_distance.csv")
    save_figure(points_by_distance(points), ctx.figure("points_by_distance.png"))
    images = np.load(run_dir / "images.npy", mmap_mode="r")
    save_figure(gallery(observations, images, ctx.config.image.radius), ctx.figure("sweep_gallery.png"))
    if (run_dir / "paired_by_points.csv").is_file():
        paired = pd.read_csv(run_dir / "paired_by_points.csv")
        save_figure(paired_by_points(paired), ctx.figure("paired_by_points.png"))


def recall_by_distance(recall: pd.DataFrame, effective: pd.DataFrame, ks=(1, 5)) -> plt.Figure:
    """Recall@K against distance per method: true centre solid with its interval, detected dashed;
    the effective range of CL and SL (true centre) marked; too-few points left out."""
    fig, axes = plt.subplots(1, len(ks), figsize=(5.2 * len(ks), 3.8), sharex=True)
    for ax, k in zip(np.atleast_1d(axes), ks):
        for (method, variant), g in recall.groupby(["method", "variant"], sort=False):
            colour, label = method_style(method)
            line, name = VARIANT_STYLE[variant]
            g = g[~g["too_few"].astype(bool)].sort_values("distance")
            ax.plot(g["distance"], g[f"R@{k}"], line, marker="o", ms=3, color=colour, label=f"{label}, {name}")
            if variant == "true" and method in HEADLINE_PAIR:  # the comparison's intervals; four would blur
                ax.fill_between(g["distance"], g[f"R@{k}_ci_low"], g[f"R@{k}_ci_high"], color=colour, alpha=0.15)
        if k == 1:
            for row in effective[
                (effective["variant"] == "true") & effective["method"].isin(HEADLINE_PAIR)
            ].itertuples():
                if np.isfinite(row.effective_m):
                    ax.axvline(row.effective_m, color=method_style(row.method)[0], ls=":", lw=1)
        ax.set_xlabel("distance from the sensor to the pole (m)")
        ax.set_ylabel(f"Recall@{k} (%)")
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
    n = int(recall["n_landmarks"].max()) if len(recall) else 0
    fig.suptitle(
        f"The same {n} landmarks observed from each distance "
        "(shaded: 95 % interval of CL and SL, true centre; dotted: effective range, where within the sweep)",
        fontsize=9,
    )
    handles, labels = np.atleast_1d(axes)[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=7, loc="lower center", ncol=4, bbox_to_anchor=(0.5, 0.0))
    rows = -(-len(labels) // 4)
    fig.tight_layout(rect=(0, 0.055 * rows, 1, 1))  # the legend's rows below the axes' labels
    return fig


def points_by_distance(points: pd.DataFrame) -> plt.Figure:
    """Points per observation (median, quartiles) against distance beside the SPL threshold, and the
    detected and clear-sight shares."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 3.6))
    for variant, g in points.groupby("variant", sort=False):
        line, name = VARIANT_STYLE[variant]
        g = g.sort_values("distance")
        label = name if variant == "true" else f"{name} (where found)"
        ax.plot(g["distance"], g["points_median"].clip(lower=0.5), line, marker="o", ms=3, color="k", label=label)
        if variant == "true":
            ax.fill_between(
                g["distance"], g["points_q1"].clip(lower=0.5), g["points_q3"].clip(lower=0.5), color="k", alpha=0.1
            )
    threshold = int(points["spl_max_points"].iloc[0])
    ax.axhline(threshold, color="tab:red", lw=1, label=f"SPL: fewer than {threshold} points")
    ax.set_yscale("log")
    ax.set_xlabel("distance (m)")
    ax.set_ylabel("points on the pole (median, quartiles shaded)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, which="both")
    true = points[points["variant"] == "true"].sort_values("distance")
    bx.plot(true["distance"], 100 * true["detected_share"], marker="o", ms=3, label="detected in that scan")
    bx.plot(true["distance"], 100 * true["clear_share"], marker="s", ms=3, label="clear line of sight")
    bx.plot(true["distance"], 100 * true["spl_share"], marker="^", ms=3, label="SPL (true centre)")
    bx.set_ylim(0, 102)
    bx.set_xlabel("distance (m)")
    bx.set_ylabel("share of positions (%)")
    bx.legend(fontsize=7)
    bx.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def gallery(observations: pd.DataFrame, images: np.ndarray, radius: float) -> plt.Figure:
    """One landmark (the one with most positions, then the lowest id) from every distance and bearing,
    true centre, with its points per observation."""
    true = observations[observations["variant"] == "true"]
    counts = true.groupby("landmark_id").size()
    landmark = int(counts[counts == counts.max()].index.min())
    mine = true[true["landmark_id"] == landmark]
    distances = sorted(mine["distance"].unique())
    bearings = int(mine["bearing_index"].max()) + 1
    fig, axes = plt.subplots(
        len(distances), bearings, figsize=(2.6 * bearings, 1.35 * len(distances)), squeeze=False, sharex=True
    )
    for ax in axes.ravel():
        ax.axis("off")
    for i, d in enumerate(distances):
        for row in mine[mine["distance"] == d].itertuples():
            ax = axes[i, int(row.bearing_index)]
            ax.axis("on")
            draw_pole_image(
                ax, images[int(row.obs_id)], f"{d:g} m, bearing {row.bearing_index}: {row.n_points} pts", radius
            )
    fig.suptitle(
        f"Landmark {landmark} from every distance of the sweep (true centre; theta across, r down)", fontsize=9
    )
    fig.tight_layout()
    return fig


def paired_by_points(paired: pd.DataFrame, k: int = 1) -> plt.Figure:
    """CL - SL Recall@K per sweep distance (rows) and points on the pole (columns), one panel per
    variant: each cell its difference, interval and queries per draw; too few cells left grey."""
    frame = paired[paired["scale"] == "distance"]
    variants = [v for v in ("true", "detected") if v in set(frame["variant"])]
    bands = list(dict.fromkeys(frame["band"]))
    distances = sorted(set(frame["distance"]))
    fig, axes = plt.subplots(1, len(variants), figsize=(5.6 * len(variants), 0.55 * len(distances) + 1.8))
    limit = 30.0
    for ax, variant in zip(np.atleast_1d(axes), variants):
        mine = frame[frame["variant"] == variant].set_index(["distance", "band"])
        grid = np.full((len(distances), len(bands)), np.nan)
        for i, d in enumerate(distances):
            for j, b in enumerate(bands):
                row = mine.loc[(d, b)] if (d, b) in mine.index else None
                if row is None or bool(row["too_few"]):
                    label = "too few" if row is not None and row["n_query"] > 0 else ""
                    ax.text(j, i, label, ha="center", va="center", fontsize=6, color="0.45")
                    continue
                grid[i, j] = row[f"diff_R@{k}"]
                text = (
                    f"{row[f'diff_R@{k}']:+.1f}\n[{row[f'diff_R@{k}_ci_low']:+.0f}, {row[f'diff_R@{k}_ci_high']:+.0f}]"
                    f"\n{row['n_query']:.0f} q"
                )
                ax.text(j, i, text, ha="center", va="center", fontsize=5.5)
        ax.imshow(np.ma.masked_invalid(grid), cmap="RdBu", vmin=-limit, vmax=limit, aspect="auto")
        ax.set_facecolor("0.92")
        ax.set_xticks(range(len(bands)), [f"{b} pts" for b in bands], fontsize=7)
        ax.set_yticks(range(len(distances)), [f"{d:g} m" for d in distances], fontsize=7)
        ax.set_xlabel("points on the pole (the cast's, clear or behind occluders)")
        ax.set_title(f"{VARIANT_STYLE[variant][1]}", fontsize=9)
    a, b = paired["method_a"].iloc[0], paired["method_b"].iloc[0]
    fig.suptitle(
        f"{a.upper()} - {b.upper()} Recall@{k} (percentage points; blue: {a.upper()} better), "
        "95 % interval, queries per draw",
        fontsize=9,
    )
    fig.tight_layout()
    return fig
