"""Figures the notebooks show and the report embeds; each returns a matplotlib Figure."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from spl.artifacts import atomic_path
from spl.datasets.nclt import read_scan
from spl.frames import body_to_world

SESSION_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red")


def save_figure(fig: plt.Figure, path: str | Path, dpi: int = 110) -> Path:
    """Write a PNG atomically (the report embeds these files)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight", format="png")
    return path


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
    sc = ax.scatter(w[:, 0], w[:, 1], c=w[:, 2], s=0.6, cmap="viridis",
                    vmin=np.percentile(w[:, 2], 2), vmax=np.percentile(w[:, 2], 98))
    ax.plot(*pose_xyz[:2], "r^", ms=8, label="sensor")
    heading = np.array([np.cos(pose_rpy[2]), np.sin(pose_rpy[2])]) * 4
    ax.annotate("", xy=pose_xyz[:2] + heading, xytext=pose_xyz[:2], arrowprops={"arrowstyle": "->", "color": "r"})
    fig.colorbar(sc, ax=ax, label="z in W (m)", shrink=0.8)
    ax.set(xlabel="x in W (m)", ylabel="y in W (m)",
           title=f"{row['session']} utime {row['utime']}: {len(pts)} points (within {max_range:.0f} m shown)")
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=8)
    return fig
