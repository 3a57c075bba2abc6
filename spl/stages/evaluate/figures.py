"""Figures of 06_range_analysis: Recall@K curves, recall by range, retrieval examples."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from spl.config import HEADLINE_PAIR
from spl.descriptors.methods import RowDescriptors
from spl.retrieval import protocol
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.runs.pipeline import StageContext
from spl.stages import EVALUATE
from spl.stages.evaluate import grid, summary
from spl.stages.evaluate.tables import PAPER
from spl.stages.figures import SESSION_COLOURS, draw_pole_image, method_style, placeholder, save_figure


def write(ctx: StageContext) -> None:
    config, run = ctx.config, ctx.run
    size = config.evaluate.database_size
    tables = catalog.recall_tables(run)
    database, _ = catalog.draws(run)
    main = database[database["database"] == size]
    n_db = int(main.groupby("seed").size().iloc[0]) if len(main) else None
    save_figure(recall_curves(tables["recall_curve"], n_db), ctx.figure("recall_curves.png"))
    by_range = summary.headline(tables["recall_by_range"], size) if len(tables["recall_by_range"]) else None
    save_figure(
        recall_by_range(by_range, k=1, min_queries=config.evaluate.min_queries)
        if by_range is not None and len(by_range)
        else placeholder("no queries: no recall by range"),
        ctx.figure("recall_by_range.png"),
    )
    methods = ctx.run.recorded(EVALUATE)["counts"]["methods"] if ctx.run.recorded(EVALUATE) else []
    if "cl" in methods:
        paired = tables["recall_paired"]
        pair = (
            paired[(paired["method_a"] == HEADLINE_PAIR[0]) & (paired["method_b"] == HEADLINE_PAIR[1])]
            if len(paired)
            else paired
        )
        save_figure(
            paired_difference(pair, min_queries=config.evaluate.min_queries)
            if len(pair)
            else placeholder("CL - SL: no SL to pair with"),
            ctx.figure("recall_paired.png"),
        )
    if tables["recall_grid"].empty:  # evaluate.query_sets without point bands
        for name in ("recall_grid.png", "recall_breakdown_curves.png"):
            save_figure(placeholder("no point-band query sets (evaluate.query_sets): no grid"), ctx.figure(name))
    else:
        save_figure(
            grid_heatmaps(tables["recall_grid"], catalog.recall_grid_paired(run)), ctx.figure("recall_grid.png")
        )
        save_figure(breakdown_curves(tables["recall_grid"]), ctx.figure("recall_breakdown_curves.png"))
    save_figure(season_matrix(catalog.session_matrix(run)), ctx.figure("season_matrix.png"))
    _, queries = catalog.draws(run)
    spl = queries[(queries["query_set"] == grid.SPL) & (queries["database"] == size)] if len(queries) else queries
    save_figure(
        query_ranges(spl, config.evaluate.range_edges) if len(spl) else placeholder("no SPL queries"),
        ctx.figure("query_ranges.png"),
    )
    for method in HEADLINE_PAIR:
        if method in methods:
            fig = retrieval_examples(
                run, method, config.evaluate.examples, database_size=size, radius=config.image.radius
            )
            save_figure(fig, ctx.figure(f"retrieval_examples_{method}.png"))


def query_ranges(queries: pd.DataFrame, edges) -> plt.Figure:
    """Where the SPL queries lie: their range (every draw, per test session) in 1 m bins, and the
    shares in the protocol's range bins beside the paper's 359 queries (40 within 5 m, 153 in
    (5, 10] m; beyond 10 m, the rest), with the queries per draw above each bar."""
    paper = PAPER[PAPER["method"] == "cl"].set_index("range_bin")["n_query"]
    labels = protocol.range_bin_labels(edges)
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 3.8), gridspec_kw={"width_ratios": [3, 2]})
    sessions = list(dict.fromkeys(queries["session"]))
    bins = np.arange(0, np.ceil(queries["range"].max()) + 1)
    width = 0.8 / (len(sessions) + 1)
    for i, session in enumerate(sessions):
        mine = queries[queries["session"] == session]
        draws = mine["seed"].nunique()
        colour = SESSION_COLOURS[i % len(SESSION_COLOURS)]
        left.hist(
            mine["range"],
            bins=bins,
            histtype="step",
            lw=1.5,
            color=colour,
            label=f"{session} ({len(mine) / draws:.0f} per draw)",
        )
        share = (
            pd.Series(protocol.range_bins(mine["range"].to_numpy(), edges)).value_counts().reindex(labels, fill_value=0)
        )
        x = np.arange(len(labels)) + i * width
        right.bar(x, 100 * share / share.sum(), width, color=colour, label=f"ours, {session}")
        for xi, c in zip(x, share):
            right.annotate(f"{c / draws:.0f}", (xi, 100 * c / share.sum()), ha="center", va="bottom", fontsize=7)
    known = [paper.get(label, np.nan) for label in labels]
    rest = paper["all"] - np.nansum(known)
    counts = np.array([rest if np.isnan(k) else k for k in known], float)
    x = np.arange(len(labels)) + len(sessions) * width
    right.bar(
        x, 100 * counts / paper["all"], width, color="k", alpha=0.6, label=f"paper (NCLT, {paper['all']} queries)"
    )
    for xi, c in zip(x, counts):
        right.annotate(f"{c:.0f}", (xi, 100 * c / paper["all"]), ha="center", va="bottom", fontsize=7)
    for edge in edges:
        left.axvline(edge, color="grey", ls=":", lw=1)
    left.set(xlabel="range from the sensor (m)", ylabel="SPL queries (all draws)", title="Where the SPL queries lie")
    left.legend(fontsize=7)
    right.set_xticks(np.arange(len(labels)) + len(sessions) * width / 2, labels)
    right.set(ylabel="share of the queries (%)", title="By range bin, beside the paper's")
    right.legend(fontsize=7)
    fig.tight_layout()
    return fig


def paired_difference(pair: pd.DataFrame, k: int = 1, min_queries: int = 20) -> plt.Figure:
    """CL - SL Recall@k, paired over the same queries, with its hierarchical bootstrap interval:
    overall and per range bin (x), for all, seen and unseen landmarks, at every database size."""
    groups = list(pair.groupby(["database", "landmarks"], sort=False))
    bins = list(dict.fromkeys(pair["range_bin"]))
    fig, ax = plt.subplots(figsize=(9, 4.5))
    width = 0.8 / max(len(groups), 1)
    for i, ((database, landmarks), g) in enumerate(groups):
        g = g.set_index("range_bin").reindex(bins)
        too_few = g["n_query"].to_numpy() < min_queries
        g.loc[too_few, [f"diff_R@{k}", f"diff_R@{k}_ci_low", f"diff_R@{k}_ci_high"]] = np.nan
        x = np.arange(len(bins)) + (i - (len(groups) - 1) / 2) * width
        y = g[f"diff_R@{k}"].to_numpy()
        err = np.vstack([y - g[f"diff_R@{k}_ci_low"].to_numpy(), g[f"diff_R@{k}_ci_high"].to_numpy() - y])
        label = f"{landmarks} landmarks, database {'all' if database == 0 else database}"
        ax.errorbar(x, y, yerr=err, fmt="o", capsize=3, label=label)
    counts = pair.drop_duplicates("range_bin").set_index("range_bin").reindex(bins)["n_query"]
    ax.set_xticks(np.arange(len(bins)), [f"{b}\n({n:.1f} queries, all)" for b, n in zip(bins, counts)])
    ax.axhline(0, color="k", lw=1)
    ax.set(
        xlabel=f"query range (no point: fewer than {min_queries} queries per draw)",
        ylabel=f"CL - SL Recall@{k} (percentage points)",
        title=f"Paired difference CL - SL, Recall@{k} (95% interval over training seeds, draws and queries)",
    )
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def season_matrix(matrix: pd.DataFrame, k: int = 1) -> plt.Figure:
    """Left: Recall@K per test session (rows) and method (columns), each cell its value and interval;
    right: CL - SL per test session with its paired interval."""
    if matrix.empty:
        return placeholder("no queries in any test session: no season matrix")
    sessions = list(dict.fromkeys(matrix["session"]))
    methods = list(dict.fromkeys(matrix["method"]))
    value, low, high = (
        matrix.pivot(index="session", columns="method", values=f"R@{k}{end}").reindex(index=sessions, columns=methods)
        for end in ("", "_ci_low", "_ci_high")
    )
    n_query = matrix.groupby("session", sort=False)["n_query"].max().reindex(sessions)
    diff = f"cl_minus_sl_R@{k}"
    paired = diff in matrix.columns and matrix[diff].notna().any()
    fig, axes = plt.subplots(
        1,
        2 if paired else 1,
        figsize=(1.25 * len(methods) + (4.5 if paired else 1.5), 1.0 * len(sessions) + 2.0),
        gridspec_kw={"width_ratios": [len(methods), 2.5]} if paired else None,
        squeeze=False,
    )
    ax = axes[0, 0]
    image = ax.imshow(value.to_numpy(float), cmap="viridis", vmin=0, aspect="auto")
    for (i, j), v in np.ndenumerate(value.to_numpy(float)):
        text = "–" if not np.isfinite(v) else f"{v:.1f}\n[{low.iat[i, j]:.1f}, {high.iat[i, j]:.1f}]"
        colour = "white" if np.isfinite(v) and v < 0.6 * np.nanmax(value.to_numpy(float)) else "black"
        ax.text(j, i, text, ha="center", va="center", fontsize=7, color=colour)
    ax.set_xticks(range(len(methods)), methods)
    ax.set_yticks(range(len(sessions)), [f"{s}\n({n_query[s]:.0f} queries)" for s in sessions], fontsize=8)
    ax.set_title(f"Recall@{k} (%) per test session, database from the training session")
    fig.colorbar(image, ax=ax, shrink=0.8, label=f"Recall@{k} (%)")
    if paired:
        rows = matrix.drop_duplicates("session").set_index("session").reindex(sessions)
        ax2, y = axes[0, 1], np.arange(len(sessions))
        d, lo, hi = (
            rows[diff].to_numpy(float),
            rows[diff + "_ci_low"].to_numpy(float),
            rows[diff + "_ci_high"].to_numpy(float),
        )
        ax2.errorbar(d, y, xerr=[d - lo, hi - d], fmt="o", color="k", capsize=4)
        ax2.axvline(0, color="0.5", lw=1)
        ax2.set_yticks(y, sessions, fontsize=8)
        ax2.set_ylim(len(sessions) - 0.5, -0.5)
        ax2.set(xlabel=f"CL - SL, Recall@{k} (points, paired)", title="CL - SL per test session")
        ax2.grid(alpha=0.3, axis="x")
    fig.tight_layout()
    return fig


def recall_curves(curve: pd.DataFrame, n_db: int | None = None) -> plt.Figure:
    """Recall@K for K = 1..25, one line per method (all seeds' queries pooled)."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for method, g in curve.groupby("method", sort=False):
        colour, label = method_style(method)
        ax.plot(g["k"], g["recall"], "-o", ms=3, color=colour, label=label)
    if n_db:
        k = np.arange(1, curve["k"].max() + 1)
        ax.plot(k, 100 * k / n_db, ":", color="k", lw=1, label=f"chance ({n_db} entries)")
    ax.set(xlabel="K", ylabel="Recall@K (%)", title="Recall@K of SPL queries against the database", ylim=(0, 100))
    ax.grid(alpha=0.3)
    ax.legend()
    return fig


def recall_by_range(by_range: pd.DataFrame, k: int = 1, min_queries: int = 20) -> plt.Figure:
    """Recall@k per range bin with bootstrap intervals, methods side by side; a bin with fewer
    than `min_queries` queries per draw gets no bar (the tables say "too few" there too)."""
    fig, ax = plt.subplots(figsize=(8.5, 4.5))
    bins = list(dict.fromkeys(by_range["range_bin"]))
    methods = list(dict.fromkeys(by_range["method"]))
    width = 0.8 / max(len(methods), 1)
    for i, method in enumerate(methods):
        g = by_range[by_range["method"] == method].set_index("range_bin").reindex(bins)
        g.loc[g["n_query"] < min_queries, [f"R@{k}", f"R@{k}_ci_low", f"R@{k}_ci_high"]] = np.nan
        x = np.arange(len(bins)) + (i - (len(methods) - 1) / 2) * width
        y = g[f"R@{k}"].to_numpy()
        err = np.vstack([y - g[f"R@{k}_ci_low"].to_numpy(), g[f"R@{k}_ci_high"].to_numpy() - y])
        colour, label = method_style(method)
        ax.bar(x, y, width, color=colour, alpha=0.8, label=label)
        ax.errorbar(x, y, yerr=err, fmt="none", ecolor="k", capsize=3, lw=1)
    counts = by_range.drop_duplicates("range_bin").set_index("range_bin").reindex(bins)["n_query"]
    ax.set_xticks(np.arange(len(bins)), [f"{b}\n({n:.1f} queries)" for b, n in zip(bins, counts)])
    ax.set(
        xlabel=f"query range (no bar: fewer than {min_queries} queries per draw)",
        ylabel=f"Recall@{k} (%)",
        title=f"Recall@{k} by query range (bars: mean; whiskers: 95% interval over seeds, draws, queries)",
    )
    ax.grid(axis="y", alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9)  # beside the bars, never over them
    fig.tight_layout()
    return fig


def retrieval_examples(
    run: Run,
    method: str,
    n_examples: int = 6,
    seed: int | None = None,
    database_size: int = 0,
    radius: float = 3.0,
) -> plt.Figure:
    """Queries (left) with their top-5 database entries; green frame = the right landmark.

    Half the rows are successes (R@5 hits), half failures, when both exist (training seed 0).
    """
    database, queries = catalog.draws(run)
    database = database[database["database"] == database_size]
    queries = catalog.of_session(queries, run)  # the first test session's queries
    queries = queries[(queries["database"] == database_size) & (queries["query_set"] == grid.SPL)]
    seed = int(queries["seed"].min()) if seed is None else seed
    q, d = (
        queries[queries["seed"] == seed].reset_index(drop=True),
        database[database["seed"] == seed].reset_index(drop=True),
    )
    images = catalog.images(run)
    described = RowDescriptors(run, np.concatenate([q["row"].to_numpy(), d["row"].to_numpy()]))
    qe, de = described.get(method, q["row"].to_numpy()), described.get(method, d["row"].to_numpy())
    top = np.argsort(-protocol.similarities(qe, de, described.similarity(method)), axis=1, kind="stable")[:, :5]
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
        draw_pole_image(
            axes[row, 0], images[q["row"][qi]], f"query: {q['n_points'][qi]} pts, {q['range'][qi]:.1f} m", radius
        )
        for col, di in enumerate(top[qi], start=1):
            ax = axes[row, col]
            draw_pole_image(ax, images[d["row"][di]], "", radius)
            right = d["landmark_id"][di] == q["landmark_id"][qi]
            for spine in ax.spines.values():
                spine.set(color="tab:green" if right else "tab:red", linewidth=3 if right else 1)
            ax.set_title(f"#{col}" + (" (correct)" if right else ""), fontsize=8)
    for ax in axes[:, 1:].ravel():
        ax.set_yticklabels([])
    for ax in axes[:-1].ravel():
        ax.set_xticklabels([])
    axes[-1, 0].set(xlabel="theta (deg)", ylabel="r (m)")
    fig.suptitle(
        f"{method.upper()}: SPL queries and their top-5 retrievals (draw {seed}, training seed 0); "
        "theta across, r down, height as colour (returns drawn 3 cells wide)"
    )
    fig.tight_layout()
    return fig


def grid_heatmaps(grid_rows: pd.DataFrame, paired_rows: pd.DataFrame | None, k: int = 1) -> plt.Figure:
    """Recall@k per (range bin, point band) cell for every method, and the paired CL - SL difference;
    a hatched cell has too few queries to give a number."""
    methods = list(dict.fromkeys(grid_rows["method"]))
    bins = list(dict.fromkeys(grid_rows["range_bin"]))
    bands = list(dict.fromkeys(grid_rows["point_band"]))
    panels = [(m, grid_rows[grid_rows["method"] == m], f"R@{k}") for m in methods]
    if paired_rows is not None and len(paired_rows):
        panels.append(("CL - SL (paired)", paired_rows, f"diff_R@{k}"))
    cols = min(3, len(panels))
    rows = int(np.ceil(len(panels) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.6 * rows), squeeze=False)
    for ax, (title, frame, column) in zip(axes.ravel(), panels):
        table = frame.set_index(["point_band", "range_bin"])
        values = np.array([[table.loc[(b, r), column] for r in bins] for b in bands], dtype=float)
        few = np.array([[bool(table.loc[(b, r), "too_few"]) for r in bins] for b in bands])
        diff = column.startswith("diff")
        shown = np.where(few, np.nan, values)
        cmap = plt.get_cmap("RdBu" if diff else "viridis").with_extremes(bad="#eeeeee")
        # every cell too few: any symmetric range will do (there is nothing to colour)
        span = np.nanmax(np.abs(shown)) if diff and np.isfinite(shown).any() else 1.0
        image = ax.imshow(shown, cmap=cmap, aspect="auto", vmin=-span if diff else 0, vmax=span if diff else 100)
        for i, b in enumerate(bands):
            for j, r in enumerate(bins):
                n = table.loc[(b, r), "n_query"]
                if few[i, j]:
                    ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="///", color="#bbbbbb"))
                    text = f"too few\n({n:.0f})"
                elif diff:
                    low, high = table.loc[(b, r), f"{column}_ci_low"], table.loc[(b, r), f"{column}_ci_high"]
                    text = f"{values[i, j]:+.1f}\n[{low:+.0f}, {high:+.0f}]\n({n:.0f})"
                else:
                    text = f"{values[i, j]:.1f}\n({n:.0f})"
                dark = not few[i, j] and (
                    abs(values[i, j]) / span > 0.6 if diff and span else (not diff and values[i, j] < 35)
                )
                ax.text(j, i, text, ha="center", va="center", fontsize=7, color="white" if dark else "black")
        ax.set_xticks(range(len(bins)), bins, rotation=30, fontsize=8)
        ax.set_yticks(range(len(bands)), bands, fontsize=8)
        ax.set(xlabel="query range", ylabel="points on the pole", title=title.upper() if not diff else title)
        fig.colorbar(image, ax=ax, shrink=0.8, label=("difference, points" if diff else f"Recall@{k} (%)"))
    for ax in axes.ravel()[len(panels) :]:
        ax.axis("off")
    fig.suptitle(f"Recall@{k} by range and point count (cell: value, (queries per draw); diff: [95% interval])")
    fig.tight_layout()
    return fig


def breakdown_curves(grid_rows: pd.DataFrame, k: int = 1) -> plt.Figure:
    """Recall@k against range for the point band with the most usable cells, and against point
    count for the range bin with the most; per method, with 95% intervals (too few: no point)."""
    usable = grid_rows[~grid_rows["too_few"]]
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.2))
    if usable.empty:
        plt.close(fig)
        return placeholder("every cell of the grid has too few queries")
    band = usable.groupby("point_band").size().idxmax()
    rbin = usable.groupby("range_bin").size().idxmax()
    for ax, fixed, column, other in ((left, band, "point_band", "range_bin"), (right, rbin, "range_bin", "point_band")):
        order = list(dict.fromkeys(grid_rows[other]))
        for method, g in grid_rows[grid_rows[column] == fixed].groupby("method", sort=False):
            g = g.set_index(other).reindex(order)
            ok = ~g["too_few"].astype(bool).to_numpy()
            x = np.arange(len(order))[ok]
            y = g[f"R@{k}"].to_numpy()[ok]
            err = np.vstack([y - g[f"R@{k}_ci_low"].to_numpy()[ok], g[f"R@{k}_ci_high"].to_numpy()[ok] - y])
            colour, label = method_style(method)
            ax.errorbar(x, y, yerr=err, fmt="-o", ms=4, capsize=3, color=colour, label=label)
        ax.set_xticks(range(len(order)), order, rotation=20, fontsize=8)
        ax.set(
            ylabel=f"Recall@{k} (%)",
            ylim=(0, 100),
            xlabel="query range" if other == "range_bin" else "points on the pole",
        )
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    left.set_title(f"against range, points in {band}")
    right.set_title(f"against point count, range {rbin}")
    return fig


def paired_by_setting(rows: pd.DataFrame, k: int = 1, min_queries: int = 20) -> plt.Figure:
    """CL - SL Recall@k with its 95% interval for each (run, landmark subset) of
    `summary.settings_rows` (where the encoder has been: trained tracks, interleaved unseen
    tracks, a held-out area, another session), with the queries per draw and McNemar's median p;
    a subset with fewer than `min_queries` queries per draw has no point."""
    rows = rows.reset_index(drop=True)
    fig, ax = plt.subplots(figsize=(9, 0.55 * len(rows) + 1.6))
    y = np.arange(len(rows))[::-1]
    for yi, (_, row) in zip(y, rows.iterrows()):
        if row["n_query"] < min_queries:
            ax.text(0, yi, "too few queries", ha="center", va="center", fontsize=8, color="0.4")
            continue
        d, lo, hi = row[f"diff_R@{k}"], row[f"diff_R@{k}_ci_low"], row[f"diff_R@{k}_ci_high"]
        colour = "0.35" if lo <= 0 <= hi else ("tab:blue" if d > 0 else "tab:red")
        ax.errorbar(d, yi, xerr=[[d - lo], [hi - d]], fmt="o", color=colour, capsize=4)
        p = row.get("mcnemar_p_median", np.nan)
        ax.annotate(
            f"{d:+.1f} [{lo:+.1f}, {hi:+.1f}]  n={row['n_query']:.0f}/draw  p={p:.2g}",
            (hi, yi),
            xytext=(6, 0),
            textcoords="offset points",
            va="center",
            fontsize=8,
        )
    ax.set_yticks(y, [f"{r['run']}: {r['setting']}" for _, r in rows.iterrows()], fontsize=9)
    ax.axvline(0, color="k", lw=1)
    shown = rows[rows["n_query"] >= min_queries]  # too few queries: no point, so no say in the axis
    lows, highs = shown[f"diff_R@{k}_ci_low"].dropna(), shown[f"diff_R@{k}_ci_high"].dropna()
    span = max(abs(lows.min()), abs(highs.max()), 1.0) if len(lows) and len(highs) else 1.0
    ax.set_xlim(-1.25 * span, 2.1 * span)
    ax.set(
        xlabel=f"CL - SL Recall@{k}, paired on the same queries (percentage points; > 0: CL better)",
        title="Where the encoder has been: CL - SL with its 95% interval (training seeds, draws, queries)",
    )
    ax.grid(axis="x", alpha=0.3)
    return fig
