"""Stage 03_track: tracks of each session's poles -> landmarks -> per-scan observations.

Reads `01_decode/scans.parquet` and `02_detect/detections.parquet`; writes to `03_track/`:

- `tracks.parquet`: track_id, session, x, y, radius, z_min, z_max, n_detections, first_utime,
  last_utime (+ gt_pole_id, purity on the twin); track ids are unique over the sessions.
- `landmarks.parquet`: landmark_id, x, y, train_track_id, test_sessions (how many test sessions
  matched it) (+ gt_pole_id on the twin): the training-session tracks matched in any test session.
- `landmark_matches.parquet`: landmark_id, session, test_track_id, distance: one row per
  (landmark, test session that matched it).
- `observations.parquet`: obs_id, session, utime, track_id, landmark_id (-1: not common), x, y,
  range, bearing, n_points, is_spl; sorted by (session in config order, utime, track_id). Tracks
  are made from every scan; observations are cut from the dataset scans only (`track.view_spacing_m`,
  `spl.poles.observations.dataset_scans`): every scan by default.
- `track_detections.parquet`: session, det_id, utime, track_id (-1: in no track) (+ gt_pole_id).
- `scores.csv` (twin only): purity, completeness, identity switches, fragmentation per session.

Tracking: `spl/stages/track/tracker.py`; observations: `observations.py`; landmarks: `landmarks.py`;
scores: `scoring.py`. Empty inputs (a session without detections, sessions without a common
landmark) give a warning and empty, schema-correct tables, so later stages see no rows
rather than a crash.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from spl.config import Config
from spl.errors import InputFormatError
from spl.geometry.extent import Extent
from spl.geometry.local_maps import local_maps
from spl.poles.landmarks import landmark_of_track, match_landmarks
from spl.poles.observations import (
    OBS_COLUMNS,
    dataset_scans,
    empty_observations,
    extract_observations,
    sensor_positions,
)
from spl.poles.pole_map import load_pole_map
from spl.runs.atomic import write_csv, write_parquet
from spl.runs.fingerprints import file_sha256
from spl.runs.pipeline import StageContext, StageOutput
from spl.stages import DECODE, DETECT
from spl.stages.track.scoring import score_tracks, true_pole_of
from spl.stages.track.tracker import summarise_tracks, track_detections

DETECTION_INPUT_COLUMNS = ("session", "utime", "det_id", "x", "y", "z_min", "z_max", "radius", "n_points", "range")
SCAN_INPUT_COLUMNS = ("session", "utime", "path", "x", "y", "z", "roll", "pitch", "yaw")


def _read_input(path: Path, columns: tuple[str, ...]) -> pd.DataFrame:
    frame = pd.read_parquet(path)
    missing = sorted(set(columns) - set(frame.columns))
    if missing:
        raise InputFormatError(f"{path}: missing columns {missing} (expected {', '.join(columns)})")
    return frame


def session_windows(
    scans: pd.DataFrame, detections: pd.DataFrame, window_m: float, max_scans: int, source: str
) -> pd.DataFrame:
    """utime, sensor_x, sensor_y of each local map's middle scan (02_detect's windows), in time order."""
    maps = local_maps(scans, window_m, max_scans)
    rows = np.array([m[len(m) // 2] for m in maps], dtype=np.int64)
    # A detection from a window these parameters would not make (edited detections): its own scan.
    extra = np.setdiff1d(detections["utime"].to_numpy(np.int64), scans["utime"].to_numpy(np.int64)[rows])
    if len(extra):
        at = np.searchsorted(scans["utime"].to_numpy(np.int64), extra)
        bad = (at >= len(scans)) | (scans["utime"].to_numpy(np.int64)[np.minimum(at, len(scans) - 1)] != extra)
        if bad.any():
            raise InputFormatError(
                f"{source}: detection utime {extra[bad][0]} is not a scan of {DECODE.name}/scans.parquet"
            )
        rows = np.union1d(rows, at)
    sensor_xy = sensor_positions(scans.iloc[rows])[:, :2]
    return pd.DataFrame(
        {"utime": scans["utime"].to_numpy(np.int64)[rows], "sensor_x": sensor_xy[:, 0], "sensor_y": sensor_xy[:, 1]}
    )


def ground_truth_path(config: Config) -> Path | None:
    """The twin's poles_gt.csv, None on real data (no true poles known)."""
    path = config.data_root / "poles_gt.csv"
    return path if config.data.source == "twin" and path.exists() else None


def input_fingerprint(config: Config) -> dict:
    gt_path = ground_truth_path(config)
    return {"ground_truth": file_sha256(gt_path) if gt_path is not None else None}


def compute(ctx: StageContext) -> StageOutput:
    """Track poles, match landmarks across the sessions and extract every scan's observations."""
    config, out = ctx.config, StageOutput()
    scans = _read_input(ctx.input(DECODE, "scans.parquet"), SCAN_INPUT_COLUMNS)
    detections_path = ctx.input(DETECT, "detections.parquet")
    detections = _read_input(detections_path, DETECTION_INPUT_COLUMNS)
    gt_path = ground_truth_path(config)
    per_session, next_id = [], 0  # track ids are unique over the sessions
    for date in config.data.sessions:
        per_session.append(_track_session(ctx, out, date, scans, detections, detections_path, gt_path, next_id))
        next_id += len(per_session[-1]["tracks"])
    filled = [s["tracks"] for s in per_session if len(s["tracks"])]
    tracks = pd.concat(filled, ignore_index=True) if filled else per_session[0]["tracks"]
    landmarks, matches = _landmarks(ctx, out, tracks)
    counts = {date: s["counts"] for date, s in zip(config.data.sessions, per_session)}
    observations, skipped = _observations(ctx, tracks, landmark_of_track(landmarks, matches), per_session, counts)
    counts["landmarks"] = len(landmarks)
    for date in config.test_sessions:
        counts[date]["landmarks_matched"] = int((matches["session"] == date).sum())
    counts["observations_of_landmarks"] = int((observations["landmark_id"] >= 0).sum())
    write_parquet(ctx.output("tracks.parquet"), tracks)
    write_parquet(ctx.output("landmarks.parquet"), landmarks)
    write_parquet(ctx.output("landmark_matches.parquet"), matches)
    write_parquet(ctx.output("observations.parquet"), observations)
    assigned = pd.concat([s["assigned"] for s in per_session], ignore_index=True)
    write_parquet(ctx.output("track_detections.parquet"), assigned)
    if gt_path is not None:
        scores = [s["score"] for s in per_session]
        write_csv(ctx.output("scores.csv"), pd.DataFrame(scores))
        out.outputs.append("scores.csv")
        counts.update(_landmark_scores(landmarks, tracks, config))
        for row in scores:
            counts[row["session"]].update(purity=round(row["purity"], 4), completeness=round(row["completeness"], 4))
    out.counts, out.skipped = counts, {"counts": skipped}
    return out


def _track_session(
    ctx: StageContext,
    out: StageOutput,
    date: str,
    scans: pd.DataFrame,
    detections: pd.DataFrame,
    detections_path: Path,
    gt_path: Path | None,
    first_id: int,
) -> dict:
    """One session's tracks (ids from `first_id`), detection assignment, scans, counts, score."""
    config, params = ctx.config, ctx.config.track
    s_scans = scans[scans["session"] == date].sort_values("utime", kind="stable").reset_index(drop=True)
    s_det = detections[detections["session"] == date].sort_values(["utime", "det_id"]).reset_index(drop=True)
    if len(s_scans) == 0:
        ctx.warn(out, f"session {date} has no scans in {DECODE.name}/scans.parquet: no tracks, no observations")
    elif len(s_det) == 0:
        ctx.warn(
            out, f"session {date} has no detections in {DETECT.name}/detections.parquet: no tracks, no observations"
        )
    windows = (
        session_windows(s_scans, s_det, config.detect.window_m, config.detect.max_window_scans, str(detections_path))
        if len(s_scans)
        else None
    )
    extent = Extent.of(config.detect)
    local = (
        track_detections(s_det, windows, params, extent.inscribed, extent.reach)
        if len(s_det)
        else np.zeros(0, np.int64)
    )
    track_id = np.where(local >= 0, local + first_id, -1)
    tracks = summarise_tracks(s_det, track_id, params.weight_min_range)
    assigned = s_det[["session", "det_id", "utime"]].assign(track_id=track_id)
    session = {
        "scans": s_scans,
        "tracks": tracks,
        "assigned": assigned,
        "score": None,
        "counts": {"detections": len(s_det), "tracks": len(tracks), "detections_in_tracks": int((track_id >= 0).sum())},
    }
    if gt_path is not None:
        labels = true_pole_of(s_det[["x", "y"]].to_numpy(np.float64), load_pole_map(gt_path, date), params.gt_radius)
        assigned["gt_pole_id"] = labels
        session["tracks"] = _label_tracks(tracks, labels, track_id)
        session["score"] = {"session": date, **score_tracks(labels, track_id, s_det["utime"].to_numpy())}
    return session


def _landmarks(ctx: StageContext, out: StageOutput, tracks: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    config, params = ctx.config, ctx.config.track
    train = tracks[tracks["session"] == config.train_session]
    tests = {date: tracks[tracks["session"] == date] for date in config.test_sessions}
    landmarks, matches = match_landmarks(train, tests, params.match_radius)
    if len(landmarks) == 0:
        sizes = ", ".join(f"{date} ({len(t)} tracks)" for date, t in tests.items())
        ctx.warn(
            out,
            f"no common landmark: no track of {config.train_session} ({len(train)} tracks) has a "
            f"mutual nearest track of a test session ({sizes}) within "
            f"track.match_radius = {params.match_radius} m; every observation gets landmark_id -1",
        )
    return landmarks, matches


def _observations(
    ctx: StageContext, tracks: pd.DataFrame, landmark: dict[int, int], per_session: list[dict], counts: dict
) -> tuple[pd.DataFrame, dict]:
    """Every session's observations (streamed over its scans), numbered; and unreadable scans."""
    config, params = ctx.config, ctx.config.track
    frames, skipped = [], {}
    for date, session in zip(config.data.sessions, per_session):
        cut_from = session["scans"][dataset_scans(session["scans"], params.view_spacing_m)].reset_index(drop=True)
        obs, bad = extract_observations(
            cut_from,
            tracks[tracks["session"] == date],
            params.max_range,
            params.cut_margin,
            config.robot.min_return_range,
            mapper=ctx.map,
            desc=f"observe {date}",
            extent=Extent.of(config.detect),
        )
        frames.append(obs)
        skipped[date] = {"unreadable scan file": bad} if bad else {}
        counts[date].update(
            observations=len(obs),
            spl_observations=int((obs["n_points"] < params.spl_max_points).sum()),
            scans=len(session["scans"]),
            dataset_scans=len(cut_from),
        )
    observations = _finish_observations(frames, landmark, config.data.sessions, params.spl_max_points)
    return observations, skipped


def _label_tracks(tracks: pd.DataFrame, labels: np.ndarray, track_id: np.ndarray) -> pd.DataFrame:
    """Twin: each track's dominant true pole (-1: none) and its purity."""
    frame = pd.DataFrame({"track_id": track_id, "label": labels})[track_id >= 0]
    counts = frame.groupby(["track_id", "label"]).size().rename("n").reset_index()
    top = counts.sort_values(["track_id", "n", "label"], ascending=[True, False, True]).drop_duplicates("track_id")
    top = top.set_index("track_id")
    ids = tracks["track_id"].to_numpy()
    gt = top["label"].reindex(ids).fillna(-1).to_numpy(np.int64)
    purity = (
        (top["n"].reindex(ids) / tracks.set_index("track_id")["n_detections"]).to_numpy(np.float64)
        if len(ids)
        else np.zeros(0)
    )
    return tracks.assign(gt_pole_id=gt, purity=purity)


def _landmark_scores(landmarks: pd.DataFrame, tracks: pd.DataFrame, config: Config) -> dict:
    """Twin: landmarks whose tracks are all one true pole, against the true poles tracked in the
    training session and in at least one test session."""
    tracked = {
        date: set(tracks.loc[(tracks["session"] == date) & (tracks["gt_pole_id"] >= 0), "gt_pole_id"])
        for date in config.data.sessions
    }
    possible = len(tracked[config.train_session] & set().union(*(tracked[d] for d in config.test_sessions)))
    correct = int((landmarks["gt_pole_id"] >= 0).sum()) if "gt_pole_id" in landmarks else 0
    return {"landmarks_correct": correct, "landmarks_possible": possible}


def _finish_observations(
    frames: list[pd.DataFrame], landmark: dict[int, int], sessions: list[str], spl_max_points: int
) -> pd.DataFrame:
    """Concatenate, add landmark_id and is_spl, sort by (session order, utime, track_id), number."""
    frames = [f for f in frames if len(f)]
    if not frames:
        return empty_observations()
    obs = pd.concat(frames, ignore_index=True)
    obs["landmark_id"] = pd.Series(obs["track_id"]).map(landmark).fillna(-1).astype(np.int64).to_numpy()
    obs["is_spl"] = obs["n_points"] < spl_max_points
    order = np.lexsort(
        (obs["track_id"].to_numpy(), obs["utime"].to_numpy(), pd.Categorical(obs["session"], categories=sessions).codes)
    )
    obs = obs.iloc[order].reset_index(drop=True)
    obs.insert(0, "obs_id", np.arange(len(obs), dtype=np.int64))
    return obs[OBS_COLUMNS]
