"""Figures of 01_decode (written by the stage, shown by its notebook and the report)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from spl.datasets.nclt import read_scan
from spl.geometry.frames import body_to_world
from spl.runs import catalog
from spl.runs.pipeline import StageContext
from spl.stages.figures import SESSION_COLOURS, save_figure


def write(ctx: StageContext) -> None:
    """Trajectories, one scan from above and, on the twin, its map and the real-vs-twin comparison."""
    config, scans = ctx.config, catalog.scans(ctx.run)
    save_figure(trajectories(scans), ctx.figure("trajectories.png"))
    train = scans[scans.session == config.train_session]
    save_figure(scan_birdseye(train.iloc[len(train) // 2]), ctx.figure("scan_birdseye.png"))
    if config.data.source == "twin":
        from spl.twin.calibration import REAL_DATE
        from spl.twin.plots import compare_with_real, plot_twin_map, sessions_against_real

        fig, ax = plt.subplots(figsize=(9, 8))
        plot_twin_map(ax, config.data_root)
        save_figure(fig, ctx.figure("twin_map.png"))
        # The twin session on the real scan's date (winter, in the seasons profile) is the like-for-like
        # comparison; without one, the training session.
        session = REAL_DATE if REAL_DATE in config.data.sessions else config.train_session
        save_figure(compare_with_real(config.data_root, session), ctx.figure("real_vs_twin.png"))
        save_figure(
            sessions_against_real(config.data_root, config.data.sessions)[0], ctx.figure("real_vs_sessions.png")
        )
    held = catalog.fidelity(ctx.run)
    if held is not None:
        from spl.twin.plots import laser_shares_against_real

        save_figure(laser_shares_against_real(held[1]), ctx.figure("fidelity_per_laser.png"))


def trajectories(scans: pd.DataFrame, ax: plt.Axes | None = None) -> plt.Figure:
    """The sessions' scan positions overlaid in W, start marked."""
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(7, 6))
    for colour, (date, group) in zip(SESSION_COLOURS, scans.groupby("session", sort=False)):
        ax.plot(group["x"], group["y"], "-", lw=1.2, color=colour, label=f"{date} ({len(group)} scans)")
        ax.plot(group["x"].iloc[0], group["y"].iloc[0], "o", color=colour, ms=6)
    ax.set(xlabel="x in W (m)", ylabel="y in W (m)", title="Trajectories (dot = first scan)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return fig


def scan_birdseye(row: pd.Series, max_range: float = 40.0, ax: plt.Axes | None = None) -> plt.Figure:
    """One scan in W seen from above, coloured by height; the sensor marked."""
    fig, ax = (ax.figure, ax) if ax is not None else plt.subplots(figsize=(7, 6))
    pts = read_scan(row["path"])
    pose_xyz = row[["x", "y", "z"]].to_numpy(float)
    pose_rpy = row[["roll", "pitch", "yaw"]].to_numpy(float)
    world = body_to_world(pts.xyz, pose_xyz, pose_rpy)
    near = np.hypot(world[:, 0] - pose_xyz[0], world[:, 1] - pose_xyz[1]) <= max_range
    order = np.argsort(world[near, 2])  # draw high points last so poles stay visible
    w = world[near][order]
    sc = ax.scatter(
        w[:, 0],
        w[:, 1],
        c=w[:, 2],
        s=0.6,
        cmap="viridis",
        vmin=np.percentile(w[:, 2], 2),
        vmax=np.percentile(w[:, 2], 98),
    )
    ax.plot(*pose_xyz[:2], "r^", ms=8, label="sensor")
    heading = np.array([np.cos(pose_rpy[2]), np.sin(pose_rpy[2])]) * 4
    ax.annotate("", xy=pose_xyz[:2] + heading, xytext=pose_xyz[:2], arrowprops={"arrowstyle": "->", "color": "r"})
    fig.colorbar(sc, ax=ax, label="z in W (m)", shrink=0.8)
    ax.set(
        xlabel="x in W (m)",
        ylabel="y in W (m)",
        title=f"{row['session']} utime {row['utime']}: {len(pts)} points (within {max_range:.0f} m shown)",
    )
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=8)
    return fig
