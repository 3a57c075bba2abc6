"""Figures of 02_detect: the scored map, centre errors and one pole up close."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from spl.config import DetectConfig
from spl.geometry.local_maps import load_local_map, local_maps
from spl.runs import catalog
from spl.runs.pipeline import StageContext
from spl.stages.detect import real_polex
from spl.stages.figures import placeholder, save_figure


def write(ctx: StageContext) -> None:
    """Where the run has a reference map: the training session's scored map, the centre errors
    and a thin pole at mid range up close."""
    held = catalog.polex_vs_real(ctx.run)
    if held is not None:
        date = held["session"].iloc[0]
        detections = catalog.detections(ctx.run)
        stats = held[held["session"] == date].set_index("statistic")
        fig = against_real_polex(
            detections[detections.session == date], int(stats.loc["local maps", "this_run"]), date, stats
        )
        save_figure(fig, ctx.figure("polex_vs_real.png"))
    scores = catalog.detection_scores(ctx.run)
    if not scores:
        return
    config, scans, detections = ctx.config, catalog.scans(ctx.run), catalog.detections(ctx.run)
    s = config.train_session
    route = scans.loc[scans.session == s, ["x", "y"]].to_numpy()
    fig = scored_map(
        scores["merged"][scores["merged"].session == s],
        scores["reference"][scores["reference"].session == s],
        route,
        title=f"{s}: merged map",
    )
    save_figure(fig, ctx.figure("scored_map.png"))
    save_figure(centre_errors(scores["matches"]), ctx.figure("centre_errors.png"))
    ref = scores["reference"][scores["reference"].session == s]
    found = ref[ref.state == "found"].sort_values("radius")
    d = detections[detections.session == s]
    if len(found):
        target = found.iloc[0]
        d = d.assign(dist=np.hypot(d.x - target.x, d.y - target.y))
        d = d[d.dist < 0.5].sort_values("range")
    if len(found) and len(d):
        pick = d.iloc[len(d) // 2]
        fig = pole_close_up(
            scans[scans.session == s].reset_index(drop=True),
            pick.utime,
            pick,
            config.detect,
            config.robot.min_return_range,
            target,
        )
    else:
        fig = placeholder(f"{s}: no reference pole was found, so there is none to show up close")
    save_figure(fig, ctx.figure("pole_close_up.png"))


def scored_map(
    merged: pd.DataFrame, reference: pd.DataFrame, route: np.ndarray, title: str = "", ax: plt.Axes | None = None
) -> plt.Figure:
    """Bird's-eye map: found and missed reference poles, false positives, the route."""
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(8, 7))
    ax.plot(route[:, 0], route[:, 1], "-", color="0.6", lw=1, label="route")
    found = reference[reference["state"] == "found"]
    missed = reference[reference["state"] == "missed"]
    fp = merged[merged["state"] == "false positive"]
    ax.scatter(found["x"], found["y"], s=18, c="tab:green", label=f"found ({len(found)})", zorder=3)
    ax.scatter(missed["x"], missed["y"], s=40, c="tab:red", marker="x", label=f"missed ({len(missed)})", zorder=4)
    ax.scatter(
        fp["x"],
        fp["y"],
        s=40,
        facecolors="none",
        edgecolors="tab:orange",
        lw=1.5,
        label=f"false positive ({len(fp)})",
        zorder=4,
    )
    ax.set(xlabel="x in W (m)", ylabel="y in W (m)", title=title)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return fig


def centre_errors(matches: pd.DataFrame, ax: plt.Axes | None = None) -> plt.Figure:
    """Histogram of merged-map centre errors (cm) by pole type, medians in the legend."""
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(7, 4))
    bins = np.linspace(0, 30, 31)
    for kind, group in matches.groupby("type"):
        err = group["centre_error"].to_numpy() * 100
        ax.hist(err, bins=bins, histtype="step", lw=1.5, label=f"{kind} (n={len(err)}, median {np.median(err):.1f} cm)")
    ax.set(xlabel="centre error (cm)", ylabel="poles", title="Merged-map centre error against the reference")
    if len(matches):
        ax.legend(fontsize=8)
    return fig


def pole_close_up(
    session_scans: pd.DataFrame,
    utime: int,
    det: pd.Series,
    params: DetectConfig,
    min_return_range: float,
    truth: pd.Series | None = None,
    half: float = 1.0,
) -> plt.Figure:
    """One detection's local map around the pole: returns from above and from the side."""
    maps = local_maps(session_scans, params.window_m, params.max_window_scans)
    rows = next(m for m in maps if session_scans["utime"].iloc[m[len(m) // 2]] == utime)
    points, _, _ = load_local_map(session_scans.iloc[rows], min_return_range)
    near = (np.abs(points[:, 0] - det["x"]) <= half) & (np.abs(points[:, 1] - det["y"]) <= half)
    p = points[near]
    fig, (top, side) = plt.subplots(1, 2, figsize=(11, 5))
    sc = top.scatter(p[:, 0], p[:, 1], c=p[:, 2], s=6, cmap="viridis")
    t = np.linspace(0, 2 * np.pi, 100)
    top.plot(
        det["x"] + det["radius"] * np.cos(t),
        det["y"] + det["radius"] * np.sin(t),
        "r-",
        label=f"fit r = {det['radius'] * 100:.1f} cm",
    )
    if truth is not None:
        top.plot(
            truth["x"] + truth["radius"] * np.cos(t),
            truth["y"] + truth["radius"] * np.sin(t),
            "k--",
            label=f"truth r = {truth['radius'] * 100:.1f} cm ({truth['type']})",
        )
    top.set(
        xlabel="x in W (m)", ylabel="y in W (m)", title=f"from above: {near.sum()} returns, range {det['range']:.1f} m"
    )
    top.set_aspect("equal")
    top.legend(fontsize=8, loc="upper right")
    fig.colorbar(sc, ax=top, label="z in W (m)", shrink=0.8)
    u = np.array(
        [np.cos(np.arctan2(det["y"], det["x"]) + np.pi / 2), np.sin(np.arctan2(det["y"], det["x"]) + np.pi / 2)]
    )
    lateral = (p[:, :2] - det[["x", "y"]].to_numpy(float)) @ u
    side.scatter(lateral, p[:, 2], s=6, c="tab:blue")
    side.axhspan(det["z_min"], det["z_max"], color="tab:red", alpha=0.1, label="detected z range")
    side.set(xlabel="lateral offset (m)", ylabel="z in W (m)", title="from the side")
    side.legend(fontsize=8)
    return fig


def against_real_polex(detections: pd.DataFrame, n_maps: int, session: str, stats: pd.DataFrame) -> plt.Figure:
    """This run's detections of `session` beside real Polex output on it: range from the robot and
    poles per local map (both as shares, every local map counted)."""
    real, real_maps = real_polex.real_local_maps(session)
    method, extent = stats["method"].iloc[0], stats["extent"].iloc[0]
    fig, (ax_range, ax_count) = plt.subplots(1, 2, figsize=(11, 4))
    bins = np.arange(0, 31, 1.0)
    for ranges, label, colour in (
        (detections["range"].to_numpy(), f"this run ({method}, {extent}): {len(detections)}", "tab:blue"),
        (real["range"].to_numpy(), f"real Polex, NCLT {session}: {len(real)}", "tab:orange"),
    ):
        weights = np.full(len(ranges), 1.0 / max(len(ranges), 1))
        ax_range.hist(ranges, bins=bins, weights=weights, histtype="step", lw=2, color=colour, label=label)
    ax_range.set(xlabel="range from the robot (m)", ylabel="share of detections", title="Where poles are reported")
    ax_range.legend(fontsize=8, loc="lower right")
    run_counts = real_polex.poles_per_map(detections, n_maps)
    real_counts = np.bincount(real["map"].to_numpy(), minlength=real_maps)
    edges = np.arange(0, 21) - 0.5
    for counts, label, colour in (
        (run_counts, f"this run: {n_maps} local maps", "tab:blue"),
        (real_counts, f"real Polex: {real_maps} local maps", "tab:orange"),
    ):
        weights = np.full(len(counts), 1.0 / max(len(counts), 1))
        ax_count.hist(
            np.minimum(counts, 19), bins=edges, weights=weights, histtype="step", lw=2, color=colour, label=label
        )
    ax_count.set(
        xlabel="poles per local map (19 = 19 or more)", ylabel="share of local maps", title="Poles per local map"
    )
    ax_count.legend(fontsize=8)
    fig.tight_layout()
    return fig
