"""Figures of 08_localize: success against the poles in view, breakdowns, paired differences, errors."""

from __future__ import annotations

import itertools

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from spl.runs.pipeline import StageContext
from spl.stages.figures import method_style, placeholder, save_figure
from spl.stages.localize import summary
from spl.stages.localize.tables import VERSUS_SHOWN, VIEW_NAMES


def _style(method: str) -> tuple[str, str]:
    if method == summary.GEOMETRY:
        return "black", "geometry only"
    base = summary.base_method(method)
    if base != method:  # a spare colour of its own, the base method's name
        how = "map-verified" if method == summary.map_verified(base) else "map-verified, 2-pole fixes"
        return method_style(method)[0], f"{method_style(base)[1]}, {how}"
    return method_style(method)


LABELS = {
    "observed_poles": "poles in view",
    "spl_share": "share of SPL observations among them",
    "median_range_m": "median range of the poles in view (m)",
    "correct_in_top_k": "poles whose landmark is in the method's top K",
    "regularity": "regularity of the poles in view (1: evenly spaced)",
}


def write(ctx: StageContext) -> None:
    run_dir, lc = ctx.out_dir, ctx.config.localize
    places = pd.read_parquet(run_dir / "places.parquet")
    names = (
        "success_by_poles.png",
        "success_breakdown.png",
        "localize_paired.png",
        "fix_errors.png",
        "localize_confidence.png",
        "localize_vs_geometry.png",
    )
    if places.empty:
        for name in names:
            save_figure(placeholder("no place to localize (see the stage's warnings)"), ctx.figure(name))
        return
    breakdown = _read(run_dir / "localize_breakdown.csv")
    paired = _read(run_dir / "localize_paired.csv")
    session = places["session"].iloc[0]
    middle = sorted(lc.success_m)[len(lc.success_m) // 2]
    column = summary.success_column(middle)
    mine = breakdown[breakdown["session"] == session] if len(breakdown) else breakdown
    views = list(lc.views)
    save_figure(by_bins(mine, ["observed_poles"], column, session, views), ctx.figure("success_by_poles.png"))
    others = ["spl_share", "median_range_m", "correct_in_top_k", "regularity"]
    save_figure(by_bins(mine, others, column, session, views), ctx.figure("success_breakdown.png"))
    save_figure(paired_intervals(paired, list(lc.success_m)), ctx.figure("localize_paired.png"))
    here = places[places["session"] == session]
    save_figure(fix_errors(here, lc.success_m, views), ctx.figure("fix_errors.png"))
    curve = _read(run_dir / "localize_confidence.csv")
    curve = curve[curve["session"] == session] if len(curve) else curve
    save_figure(confidence_curves(curve, views, middle), ctx.figure("localize_confidence.png"))
    versus = _read(run_dir / "localize_versus_geometry.csv")
    versus = versus[versus["session"] == session] if len(versus) else versus
    save_figure(versus_geometry(versus, views, middle), ctx.figure("localize_vs_geometry.png"))


def _read(path) -> pd.DataFrame:
    try:
        return pd.read_csv(path)
    except pd.errors.EmptyDataError:
        return pd.DataFrame()


def _bin_label(low: float, high: float, by: str) -> str:
    if by in ("spl_share", "regularity"):
        return f"{low:.2g}-{min(high, 1):.2g}"
    if np.isinf(high):
        return f">= {low:g}"
    if by != "median_range_m" and high - low == 1:
        return f"{low:g}"
    return f"{low:g}-{high:g}" if by == "median_range_m" else f"{low:g}-{high - 1:g}"


def by_bins(breakdown: pd.DataFrame, bys: list[str], column: str, session: str, views: list[str]) -> plt.Figure:
    """Success against each breakdown's bins per method (one row of panels per view), with
    intervals; too-few bins left out."""
    fig, axes = plt.subplots(len(views), len(bys), figsize=(5.4 * len(bys), 3.6 * len(views)), squeeze=False)
    for (v, view), (b, by) in itertools.product(enumerate(views), enumerate(bys)):
        ax = axes[v][b]
        rows = breakdown[(breakdown["by"] == by) & (breakdown["view"] == view)] if len(breakdown) else breakdown
        if by == "spl_share" and view == "spl":
            rows = rows.iloc[:0]  # every pole in this view is an SPL one: nothing to break down
        labels = [_bin_label(lo, hi, by) for lo, hi in zip(*breakdown_bins(by))]
        for method, g in rows.groupby("method", sort=False):
            colour, label = _style(method)
            x = np.arange(len(g))
            y = g[column].to_numpy(np.float64)
            err = np.vstack([y - g[f"{column}_ci_low"], g[f"{column}_ci_high"] - y])
            style = "--" if method == summary.GEOMETRY else "-"
            ax.errorbar(x, y, yerr=err, fmt="o" + style, ms=3, capsize=2, color=colour, label=label)
        if not np.isfinite(rows[column].to_numpy(np.float64)).any() if len(rows) else True:
            spl_only = by == "spl_share" and view == "spl"
            why = "every pole in this view is an SPL one" if spl_only else "too few places in every bin"
            ax.text(0.5, 0.5, why, transform=ax.transAxes, ha="center", color="gray")
        ax.set_xticks(np.arange(len(labels)), labels, rotation=30 if by == "spl_share" else 0)
        ax.set_xlabel(LABELS[by])
        ax.set_ylabel(f"success ({column.removeprefix('success_')}, 5 deg), %")
        ax.set_ylim(-2, 102)
        ax.grid(alpha=0.3)
        ax.set_title(VIEW_NAMES.get(view, view), fontsize=9)
    handles, names = axes[0][0].get_legend_handles_labels()
    if handles:  # above the panels: inside one it hides points
        fig.legend(handles, names, loc="upper center", ncol=len(handles), fontsize=8, bbox_to_anchor=(0.5, 0.965))
    fig.suptitle(f"Localization in {session}: bins with too few places are left out", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.93 if len(views) == 1 else 0.95))
    return fig


def breakdown_bins(by: str) -> tuple[list[float], list[float]]:
    """(lows, highs) of a breakdown's bins (summary.BREAKDOWNS)."""
    edges = summary.BREAKDOWNS[by][1]
    return edges[:-1], edges[1:]


def paired_intervals(paired: pd.DataFrame, thresholds: list[float]) -> plt.Figure:
    """A - B of success at every threshold with the paired bootstrap intervals: one panel per view,
    one row per pair (the first test session)."""
    if paired.empty:
        return placeholder("no pair of methods to compare")
    session = paired["session"].iloc[0]
    mine = paired[paired["session"] == session]
    views = list(dict.fromkeys(mine["view"]))
    n_pairs = mine.groupby("view").size().max()
    fig, axes = plt.subplots(1, len(views), figsize=(5.2 * len(views), 0.42 * n_pairs + 1.4), squeeze=False)
    offsets = np.linspace(-0.25, 0.25, len(thresholds)) if len(thresholds) > 1 else np.zeros(1)
    for ax, view in zip(axes[0], views):
        rows = mine[mine["view"] == view].reset_index(drop=True)
        for i, d in enumerate(thresholds):
            c = f"diff_{summary.success_column(d)}"
            x = rows[c].to_numpy(np.float64)
            err = np.vstack([x - rows[f"{c}_ci_low"], rows[f"{c}_ci_high"] - x])
            colour = plt.cm.viridis(i / max(len(thresholds) - 1, 1))
            ax.errorbar(x, np.arange(len(rows)) + offsets[i], xerr=err, fmt="o", ms=3, capsize=2, color=colour)
            ax.plot([], [], "o", color=colour, label=f"{d:g} m")
        names = [" - ".join(_style(m)[1] for m in (a, b)) for a, b in zip(rows["method_a"], rows["method_b"])]
        ax.set_yticks(np.arange(len(rows)), names, fontsize=8)
        ax.invert_yaxis()
        ax.axvline(0, color="k", lw=0.8)
        ax.grid(alpha=0.3, axis="x")
        ax.set_xlabel("difference of success, % points (same places)")
        ax.set_title(VIEW_NAMES.get(view, view), fontsize=9)
    axes[0][-1].legend(title="within", fontsize=8, loc="lower right")
    fig.suptitle(f"Localization in {session}: paired differences with 95 % intervals", fontsize=10)
    fig.tight_layout()
    return fig


def fix_errors(places: pd.DataFrame, thresholds, views: list[str]) -> plt.Figure:
    """Cumulative share of places with a fix within each position error, per method and view."""
    fig, axes = plt.subplots(1, len(views), figsize=(6.0 * len(views), 4.0), squeeze=False)
    grid = np.logspace(-2, 2, 200)
    for ax, view in zip(axes[0], views):
        for method, g in places[places["view"] == view].groupby("method", sort=False):
            colour, label = _style(method)
            errors = np.sort(g.loc[g["found"], "error_m"].to_numpy(np.float64))
            share = np.searchsorted(errors, grid, side="right") / max(len(g), 1) * 100.0
            ax.plot(grid, share, "--" if method == summary.GEOMETRY else "-", color=colour, label=label)
        for d in thresholds:
            ax.axvline(d, color="gray", lw=0.6, ls=":")
        ax.set_xscale("log")
        ax.set_xlabel("position error of the fix (m)")
        ax.set_ylabel("places with a fix within it, %")
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
        ax.set_title(f"{places['session'].iloc[0]}, {VIEW_NAMES.get(view, view)}", fontsize=9)
    axes[0][0].legend(fontsize=8)
    fig.suptitle("Fixes by position error (a place without a fix never counts)", fontsize=10)
    fig.tight_layout()
    return fig


def confidence_curves(curve: pd.DataFrame, views: list[str], threshold: float) -> plt.Figure:
    """Success against wrong-fix rate as the accepted margin (inliers over the runner-up's) rises,
    one panel per view, for SL and CL (dashed: verified against the map) and geometry alone: a robot
    wants the upper left."""
    fig, axes = plt.subplots(1, len(views), figsize=(5.2 * len(views), 4.0), squeeze=False)
    for ax, view in zip(axes[0], views, strict=True):
        mine = curve[curve["view"] == view] if len(curve) else curve
        shown = {"sl", "cl", summary.map_verified("sl"), summary.map_verified("cl"), summary.GEOMETRY}
        for method, g in mine.groupby("method", sort=False) if len(mine) else []:
            if method not in shown:  # the rest are in localize_wrong_fix.csv and the report's table
                continue
            base = summary.base_method(method)
            colour, label = _style(base)
            label = f"{label}, map-verified" if method != base else label
            g = g.sort_values("min_margin")
            line = "--" if method != base else "-"
            ax.plot(np.maximum(g["wrong_fix"], 0.01), g["success"], line, marker=".", color=colour, label=label)
        for budget in summary.WRONG_FIX_BUDGETS:
            ax.axvline(budget, color="grey", lw=0.6, ls=":")
        ax.set_xscale("log")
        ax.set_xlabel("wrong fixes, % of places (0 drawn at 0.01)")
        ax.set_ylabel(f"fixes within {threshold:g} m and 5 deg, % of places")
        ax.set_title(VIEW_NAMES.get(view, view))
        if len(mine):
            ax.legend(fontsize=7)
    fig.suptitle("Accepting a fix only above a confidence margin: success against wrong fixes")
    fig.tight_layout()
    return fig


def versus_geometry(versus: pd.DataFrame, views: list[str], threshold: float) -> plt.Figure:
    """Each shown descriptor's success less geometry's on the same places, per bin of what makes
    geometry ambiguous (summary.AMBIGUITY), one row of panels per view, with the paired intervals;
    bins with too few places are left out. Above 0: the descriptor helps there."""
    bys = list(summary.AMBIGUITY)
    fig, axes = plt.subplots(len(views), len(bys), figsize=(4.6 * len(bys), 3.4 * len(views)), squeeze=False)
    offsets = dict(zip(VERSUS_SHOWN, (-0.1, 0.1)))
    for (v, view), (b, by) in itertools.product(enumerate(views), enumerate(bys)):
        ax = axes[v][b]
        rows = versus[(versus["view"] == view) & (versus["by"] == by)] if len(versus) else versus
        labels = [_bin_label(lo, hi, by) for lo, hi in zip(*breakdown_bins(by))]
        drawn = False
        for method in VERSUS_SHOWN:
            g = rows[(rows["method"] == method) & ~rows["too_few"].astype(bool)] if len(rows) else rows
            if g.empty:
                continue
            x = np.searchsorted(breakdown_bins(by)[0], g["bin_low"].to_numpy(np.float64)) + offsets[method]
            y = g["diff"].to_numpy(np.float64)
            err = np.vstack([y - g["ci_low"], g["ci_high"] - y])
            colour, label = _style(method)
            ax.errorbar(x, y, yerr=err, fmt="o", ms=3, capsize=2, color=colour, label=label)
            drawn = True
        if not drawn:
            ax.text(0.5, 0.5, "too few places in every bin", transform=ax.transAxes, ha="center", color="gray")
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xticks(np.arange(len(labels)), labels, rotation=30 if by == "spl_share" else 0)
        ax.set_xlabel(LABELS[by])
        ax.set_ylabel("descriptor - geometry, % points")
        ax.grid(alpha=0.3)
        ax.set_title(VIEW_NAMES.get(view, view), fontsize=9)
    legend = {}  # a panel with too few places draws nothing: gather the entries from all of them
    for ax in axes.ravel():
        for handle, name in zip(*ax.get_legend_handles_labels(), strict=True):
            legend.setdefault(name, handle)
    if legend:
        fig.legend(
            legend.values(), legend, loc="upper center", ncol=len(legend), fontsize=8, bbox_to_anchor=(0.5, 0.965)
        )
    fig.suptitle(
        f"Where a descriptor beats pole geometry: success within {threshold:g} m, same places, 95 % intervals",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0, 1, 0.93 if len(views) == 1 else 0.95))
    return fig
