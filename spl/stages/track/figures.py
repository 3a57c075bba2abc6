"""Figures of 03_track (written by the stage, shown by its notebook and the report)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.colors import LogNorm

from spl.poles.observations import sensor_positions
from spl.runs import catalog
from spl.runs.pipeline import StageContext
from spl.stages.figures import SESSION_COLOURS, placeholder, save_figure

RANGE_BINS = (0.0, 5.0, 10.0, np.inf)
RANGE_LABELS = ("≤5 m", "(5,10] m", ">10 m")


def write(ctx: StageContext) -> None:
    config, run = ctx.config, ctx.run
    sessions, spl_max = config.data.sessions, config.track.spl_max_points
    obs, tracks, landmarks = catalog.observations(run), catalog.tracks(run), catalog.landmarks(run)
    matches, scans = catalog.landmark_matches(run), catalog.scans(run)
    save_figure(observations_per_landmark(obs, sessions), ctx.figure("observations_per_landmark.png"))
    save_figure(points_against_range(obs, spl_max, sessions), ctx.figure("points_against_range.png"))
    save_figure(spl_by_range(spl_counts_by_range(obs, sessions), sessions), ctx.figure("spl_by_range.png"))
    save_figure(landmark_map(landmarks, matches, tracks, scans, sessions), ctx.figure("landmark_map.png"))
    if len(landmarks):
        landmark = most_sparsely_seen(obs, landmarks, config.train_session)
        track_of = _tracks_of_landmark(landmark, matches, config.train_session)
        fig = landmark_track(landmark, track_of, tracks, obs, scans, catalog.track_detections(run), spl_max)
    else:
        fig = placeholder("no landmark: no training track matched in a test session")
    save_figure(fig, ctx.figure("landmark_track.png"))


def _tracks_of_landmark(landmark: pd.Series, matches: pd.DataFrame, train_session: str) -> dict[str, int]:
    """session -> the landmark's track there: the training session first, then each test session
    that matched it."""
    mine = matches[matches["landmark_id"] == int(landmark["landmark_id"])]
    return {train_session: int(landmark["train_track_id"]), **dict(zip(mine["session"], mine["test_track_id"]))}


def most_sparsely_seen(obs: pd.DataFrame, landmarks: pd.DataFrame, session: str) -> pd.Series:
    """The landmark with the most SPL observations in `session` (else the first one)."""
    spl = obs[(obs.session == session) & obs.is_spl & (obs.landmark_id >= 0)].groupby("landmark_id").size()
    chosen = spl.idxmax() if len(spl) else landmarks["landmark_id"].iloc[0]
    landmark = landmarks.set_index("landmark_id").loc[chosen].rename(chosen)
    landmark["landmark_id"] = chosen
    return landmark


def range_bin(r: np.ndarray) -> pd.Categorical:
    """The paper's observation range bins: ≤5, (5,10], >10 m."""
    return pd.cut(np.asarray(r), RANGE_BINS, labels=RANGE_LABELS, include_lowest=True)


def spl_counts_by_range(obs: pd.DataFrame, sessions: list[str]) -> pd.DataFrame:
    """Observations and SPL observations per session and range bin."""
    frame = obs.assign(range_bin=range_bin(obs["range"]), session=pd.Categorical(obs["session"], sessions))
    table = frame.groupby(["session", "range_bin"], observed=False).agg(
        observations=("obs_id", "size"),
        spl=("is_spl", "sum"),
        of_landmarks=("landmark_id", lambda s: int((s >= 0).sum())),
    )
    table["spl_share"] = table["spl"] / table["observations"].where(table["observations"] > 0)
    return table.reset_index()


def observations_per_landmark(obs: pd.DataFrame, sessions: list[str]) -> plt.Figure:
    """Histogram of each common landmark's observation count, per session."""
    fig, ax = plt.subplots(figsize=(7, 4))
    common = obs[obs["landmark_id"] >= 0]
    per = common.groupby(["session", "landmark_id"]).size()
    top = max(per.max() if len(per) else 1, 1)
    bins = np.linspace(0, top + 1, min(40, top + 1) + 1)
    for colour, date in zip(SESSION_COLOURS, sessions):
        counts = per.loc[date] if date in per.index.get_level_values(0) else pd.Series(dtype=int)
        ax.hist(
            counts,
            bins=bins,
            alpha=0.6,
            color=colour,
            label=f"{date}: {len(counts)} landmarks, median {counts.median() if len(counts) else 0:.0f}",
        )
    ax.set(
        xlabel="observations of one landmark (scans that see it)",
        ylabel="landmarks",
        title="Observations per common landmark",
    )
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def points_against_range(
    obs: pd.DataFrame, spl_max_points: int, sessions: list[str], max_points: int = 40000, seed: int = 0
) -> plt.Figure:
    """n_points of every observation against its range (log scale), the SPL threshold drawn."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    rng = np.random.default_rng(seed)
    for colour, date in zip(SESSION_COLOURS, sessions):
        part = obs[obs["session"] == date]
        if len(part) > max_points:  # a readable cloud; the counts come from every row
            part = part.iloc[np.sort(rng.choice(len(part), max_points, replace=False))]
        ax.scatter(part["range"], part["n_points"], s=2, alpha=0.25, color=colour, label=date, rasterized=True)
    ax.axhline(spl_max_points, color="k", ls="--", lw=1, label=f"SPL: n_points < {spl_max_points}")
    ax.set_yscale("log")
    ax.set(
        xlabel="range from the sensor (m)", ylabel="points on the pole", title="Points per observation against range"
    )
    ax.legend(fontsize=8, markerscale=5)
    ax.grid(alpha=0.3, which="both")
    return fig


def spl_by_range(table: pd.DataFrame, sessions: list[str]) -> plt.Figure:
    """Bars: SPL observations per range bin for each session (from `spl_counts_by_range`)."""
    fig, ax = plt.subplots(figsize=(6.5, 4))
    width = 0.8 / max(len(sessions), 1)
    x = np.arange(len(RANGE_LABELS))
    for k, (colour, date) in enumerate(zip(SESSION_COLOURS, sessions)):
        part = table[table["session"] == date].set_index("range_bin").reindex(RANGE_LABELS)
        bars = ax.bar(x + (k - (len(sessions) - 1) / 2) * width, part["spl"].fillna(0), width, color=colour, label=date)
        ax.bar_label(bars, fontsize=8)
    ax.set_xticks(x, RANGE_LABELS)
    ax.set(xlabel="observation range", ylabel="SPL observations", title="SPL observations by range")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    return fig


def landmark_map(
    landmarks: pd.DataFrame, matches: pd.DataFrame, tracks: pd.DataFrame, scans: pd.DataFrame, sessions: list[str]
) -> plt.Figure:
    """Routes, every session's tracks and the landmarks (training tracks matched in a test session), in W."""
    fig, ax = plt.subplots(figsize=(8, 7))
    for colour, date in zip(SESSION_COLOURS, sessions):
        route = scans[scans["session"] == date]
        ax.plot(route["x"], route["y"], "-", lw=0.6, color=colour, alpha=0.6, label=f"{date} route")
    common = set(landmarks["train_track_id"]) | set(matches["test_track_id"])
    only = tracks[~tracks["track_id"].isin(common)]
    for marker, colour, date in zip(("^", "v", "<", ">"), SESSION_COLOURS, sessions):
        part = only[only["session"] == date]
        ax.plot(
            part["x"], part["y"], marker, ms=4, mfc="none", color=colour, label=f"track of {date} only ({len(part)})"
        )
    ax.plot(landmarks["x"], landmarks["y"], "o", ms=3.5, color="k", label=f"landmark ({len(landmarks)})")
    title = "Landmarks common to both sessions" if len(sessions) == 2 else "Landmarks (matched in a test session)"
    ax.set(xlabel="x in W (m)", ylabel="y in W (m)", title=title)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return fig


def landmark_track(
    landmark: pd.Series,
    track_of: dict[str, int],
    tracks: pd.DataFrame,
    obs: pd.DataFrame,
    scans: pd.DataFrame,
    assigned: pd.DataFrame,
    spl_max_points: int,
) -> plt.Figure:
    """One landmark in every session with a track of it (`track_of`: session -> track): where each
    observation was made from (coloured by n_points, triangles: SPL) and the scans whose local map
    detected it."""
    n = len(track_of)
    fig, axes = plt.subplots(1, n, figsize=(6 * n, 5.5), sharex=True, sharey=True, squeeze=False)
    axes = axes[0]
    norm = LogNorm(1, max(int(obs.loc[obs["landmark_id"] == landmark["landmark_id"], "n_points"].max()), 10))
    tracks = tracks.set_index("track_id")
    for ax, (date, tid) in zip(axes, track_of.items()):
        pole = tracks.loc[tid]
        route = scans[scans["session"] == date].reset_index(drop=True)
        seen = obs[obs["track_id"] == tid]
        at = route.set_index("utime").loc[seen["utime"]].reset_index()
        sensor_xy = sensor_positions(at)[:, :2]
        ax.plot(route["x"], route["y"], "-", color="0.7", lw=0.8, label="route")
        spl = seen["is_spl"].to_numpy()
        for mask, marker, text in (
            (~spl, "o", f"observation ({int((~spl).sum())})"),
            (spl, "v", f"SPL observation, < {spl_max_points} points ({int(spl.sum())})"),
        ):
            sc = ax.scatter(
                sensor_xy[mask, 0],
                sensor_xy[mask, 1],
                c=seen["n_points"].to_numpy()[mask],
                norm=norm,
                cmap="viridis",
                s=16,
                marker=marker,
                zorder=3,
                label=text,
            )
        det = assigned[(assigned["track_id"] == tid)]
        det_xy = sensor_positions(route.set_index("utime").loc[det["utime"]].reset_index())[:, :2]
        ax.plot(det_xy[:, 0], det_xy[:, 1], "k+", ms=6, zorder=5, label=f"detected from ({len(det)})")
        ax.plot(pole["x"], pole["y"], "r*", ms=14, zorder=6, label=f"track {tid}")
        ax.set(title=f"{date}: track {tid}", xlabel="x in W (m)")
        ax.set_aspect("equal", adjustable="box")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    reach = 35.0
    axes[0].set(
        xlim=(landmark["x"] - reach, landmark["x"] + reach),
        ylim=(landmark["y"] - reach, landmark["y"] + reach),
        ylabel="y in W (m)",
    )
    bar = fig.colorbar(sc, ax=axes, label="points on the pole (observation)", shrink=0.8)
    bar.ax.axhline(spl_max_points, color="r", lw=1.5)  # the SPL threshold
    fig.suptitle(f"Landmark {int(landmark['landmark_id'])}: sensor positions of its observations")
    return fig
