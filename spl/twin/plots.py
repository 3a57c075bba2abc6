"""Figures of the twin: the map (poles, buildings, routes) and a real-vs-twin scan comparison."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from spl.datasets.nclt import NCLTSession, read_groundtruth, read_scan
from spl.geometry import frames, sensor
from spl.twin.calibration import REAL_SCAN, comparable_scan, scan_stats

POLE_STYLE = {
    "utility": ("#8c564b", "o"),
    "lamp": ("#ff7f0e", "^"),
    "sign": ("#d62728", "s"),
    "column": ("#7f7f7f", "D"),
}
ROUTE_COLORS = ("#1f77b4", "#2ca02c", "#9467bd", "#17becf")


def _routes(out: Path) -> dict[str, np.ndarray]:
    sessions = json.loads((out / "twin.json").read_text())["sessions"]
    routes = {}
    for date in sessions:
        path = out / "ground_truth" / f"groundtruth_{date}.csv"
        if path.is_file():
            gt = read_groundtruth(path)
            routes[date] = frames.nclt_to_world_pose(gt.xyz, gt.rpy)[0]
    return routes


def plot_twin_map(ax, out):
    """Draw poles by type, building footprints, trees and every session's route; returns ax."""
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Polygon

    out = Path(out)
    poles = pd.read_csv(out / "poles_gt.csv")
    objects = pd.read_csv(out / "objects.csv")
    routes = _routes(out)
    allxy = np.vstack([r[:, :2] for r in routes.values()])
    lo, hi = allxy.min(0) - 40, allxy.max(0) + 40
    b = objects[objects["class"] == "building"]
    polys = []
    for row in b.itertuples():
        c, s = np.cos(row.yaw), np.sin(row.yaw)
        u = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [row.length / 2, row.width / 2]
        polys.append(Polygon(np.column_stack([row.x + u[:, 0] * c - u[:, 1] * s, row.y + u[:, 0] * s + u[:, 1] * c])))
    ax.add_collection(
        PatchCollection(polys, facecolor="#c7c7c7", edgecolor="#7f7f7f", linewidth=0.5, label="buildings")
    )
    trees = objects[objects["class"] == "tree"]
    ax.scatter(trees.x, trees.y, s=4, c="#98df8a", label=f"trees ({len(trees)})", zorder=2)
    for k, (date, xyz) in enumerate(routes.items()):
        ax.plot(
            xyz[:, 0], xyz[:, 1], lw=1.2, color=ROUTE_COLORS[k % len(ROUTE_COLORS)], label=f"route {date}", zorder=3
        )
    inside = poles.x.between(lo[0], hi[0]) & poles.y.between(lo[1], hi[1])
    for kind, (color, marker) in POLE_STYLE.items():
        p = poles[inside & (poles["type"] == kind)]
        ax.scatter(p.x, p.y, s=10, c=color, marker=marker, label=f"{kind} poles ({len(p)})", zorder=4)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x in W (m)")
    ax.set_ylabel("y in W (m)")
    ax.set_title("NCLT twin: real NCLT poles (PRBonn, MIT) and path, procedural surroundings")
    ax.legend(loc="best", fontsize=7, markerscale=1.5)
    return ax


def _birdseye(ax, points, title: str, extent: float) -> None:
    height = -points.xyz[:, 2]  # body z is down; the body origin is on the ground
    order = np.argsort(height)
    # Robot heading up the page: horizontal axis = body y (right), vertical = body x (forward).
    sc = ax.scatter(
        points.xyz[order, 1],
        points.xyz[order, 0],
        c=height[order],
        s=0.3,
        cmap="viridis",
        vmin=-0.5,
        vmax=6.0,
        rasterized=True,
    )
    ax.set_xlim(-extent, extent)
    ax.set_ylim(-extent, extent)
    ax.set_aspect("equal")
    ax.set_xlabel("body y, right (m)")
    ax.set_ylabel("body x, forward (m)")
    ax.set_title(title, fontsize=9)
    return sc


def compare_with_real(
    out, session: str | None = None, utime: int | None = None, real_path=REAL_SCAN, extent: float = 40.0
):
    """Figure: real NCLT scan vs a twin scan: bird's-eye views, range and per-laser histograms."""
    import matplotlib.pyplot as plt

    out = Path(out)
    if session is None:
        session = json.loads((out / "twin.json").read_text())["sessions"][0]
    if utime is None:
        scan, twin_stats = comparable_scan(out, session)
    else:
        ses = NCLTSession(out, session)
        scan = ses[int(np.searchsorted(ses.utimes, utime))]
        twin_stats = scan_stats(scan.read())
    real = read_scan(real_path)
    twin = scan.read()
    real_stats = scan_stats(real)
    fig, axes = plt.subplots(2, 2, figsize=(12, 11))
    _birdseye(
        axes[0, 0],
        real,
        f"real NCLT 2012-01-15 ({real_stats['n_points']} points)\nCarlevaris-Bianco et al., CC BY-NC-SA 4.0",
        extent,
    )
    sc = _birdseye(axes[0, 1], twin, f"twin {session} utime {scan.utime} ({twin_stats['n_points']} points)", extent)
    fig.colorbar(sc, ax=axes[0, :], shrink=0.6, label="height above ground (m)")
    bins = np.linspace(0, 80, 81)
    for pts, label in ((real, "real"), (twin, "twin")):
        r = np.linalg.norm(pts.xyz.astype(np.float64) - sensor.SENSOR_ORIGIN_BODY, axis=1)
        axes[1, 0].hist(r, bins, histtype="step", density=True, lw=1.5, label=f"{label} (median {np.median(r):.1f} m)")
    axes[1, 0].set_xlabel("range from the sensor (m)")
    axes[1, 0].set_ylabel("density")
    axes[1, 0].legend()
    axes[1, 0].set_title("range histogram")
    el = sensor.LASER_ELEVATION_DEG
    order = np.argsort(el)
    axes[1, 1].plot(
        el[order], real_stats["per_laser"][order], "o-", ms=3, label=f"real (upward {real_stats['upward_share']:.0%})"
    )
    axes[1, 1].plot(
        el[order], twin_stats["per_laser"][order], "s-", ms=3, label=f"twin (upward {twin_stats['upward_share']:.0%})"
    )
    axes[1, 1].set_xlabel("laser elevation (deg, upside-down mount)")
    axes[1, 1].set_ylabel("returns per scan")
    axes[1, 1].set_yscale("log")
    axes[1, 1].legend()
    axes[1, 1].set_title("returns per laser")
    return fig


def sessions_against_real(out, sessions: list[str] | None = None, n_scans: int = 40):
    """Figure: each twin session's points per scan, upward-laser share and range percentiles
    (median and quartiles over evenly spaced scans) against the real NCLT scan (dashed line)."""
    import matplotlib.pyplot as plt

    from spl.twin.calibration import REAL_DATE, session_stats

    out = Path(out)
    sessions = sessions or json.loads((out / "twin.json").read_text())["sessions"]
    table = pd.DataFrame([session_stats(out, d, n_scans) for d in sessions])
    real = scan_stats(read_scan(REAL_SCAN))
    panels = (
        ("n_points", "points per scan"),
        ("upward_share", "share of returns from upward lasers"),
        ("range_p5", "range p5 (m)"),
        ("range_p50", "range p50 (m)"),
        ("range_p95", "range p95 (m)"),
    )
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 3.8))
    x = np.arange(len(sessions))
    for ax, (name, label) in zip(axes, panels):
        mid = table[name].to_numpy(float)
        err = [mid - table[f"{name}_q25"].to_numpy(float), table[f"{name}_q75"].to_numpy(float) - mid]
        colours = ["tab:blue" if d == REAL_DATE else "0.55" for d in sessions]
        ax.bar(x, mid, yerr=err, color=colours, capsize=3)
        value = f"{real[name]:,.0f}" if name == "n_points" else f"{real[name]:.3g}"
        ax.axhline(real[name], color="k", ls="--", lw=1.2, label=f"real {REAL_DATE}: {value}")
        ax.set_xticks(x, sessions, rotation=35, ha="right", fontsize=8)
        ax.set_title(label, fontsize=9)
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle(
        f"Twin sessions against the real NCLT scan of {REAL_DATE} (median and quartiles over {n_scans} scans each; "
        "the twin session on the real scan's date in blue)",
        fontsize=9,
    )
    fig.tight_layout()
    return fig, table


def laser_shares_against_real(lasers: pd.DataFrame):
    """Figure: returns per firing of every laser (by elevation) in the comparable azimuths, each
    twin session's median scan against the real NCLT scan (spl/datasets/fidelity.py)."""
    import matplotlib.pyplot as plt

    from spl.datasets.fidelity import EXCLUDED_AZIMUTH_DEG, REAL_SOURCE

    fig, (ax, ratio_ax) = plt.subplots(1, 2, figsize=(12, 4.5))
    first = lasers[lasers["session"] == lasers["session"].iloc[0]].sort_values("elevation_deg")
    ax.plot(first["elevation_deg"], first["real"], "k--o", ms=3, lw=1.2, label="real scan")
    for session, rows in lasers.groupby("session", sort=False):
        rows = rows.sort_values("elevation_deg")
        ax.plot(rows["elevation_deg"], rows["twin"], "-s", ms=3, lw=1, label=f"twin {session}")
        ratio_ax.plot(rows["elevation_deg"], rows["twin"] / rows["real"], "-s", ms=3, lw=1, label=f"twin {session}")
    low, high = EXCLUDED_AZIMUTH_DEG
    ax.set(
        xlabel="laser elevation (deg, upside-down mount)",
        ylabel="returns per firing",
        ylim=(0, 1.02),
        title=f"Return share per laser, azimuth outside {low:g}..{high:g} deg",
    )
    ratio_ax.axhline(1, color="k", lw=1)
    ratio_ax.set(xlabel="laser elevation (deg)", ylabel="twin / real", yscale="log", title="Twin over real, per laser")
    for a in (ax, ratio_ax):
        a.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.suptitle(f"Against {REAL_SOURCE}", fontsize=9)
    return fig
