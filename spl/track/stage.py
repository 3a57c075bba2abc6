"""Stage 03_track (implementation; `spl.track` exposes it): tracks of each session's poles -> common landmarks -> per-scan observations.

Reads `01_decode/scans.parquet` and `02_detect/detections.parquet`; writes to `03_track/`:

- `tracks.parquet`: track_id, session, x, y, radius, z_min, z_max, n_detections, first_utime,
  last_utime (+ gt_pole_id, purity on the twin); track ids are unique over both sessions.
- `landmarks.parquet`: landmark_id, x, y, train_track_id, test_track_id (+ gt_pole_id on the twin).
- `observations.parquet`: obs_id, session, utime, track_id, landmark_id (-1: not common), x, y,
  range, bearing, n_points, is_spl; sorted by (session in config order, utime, track_id).
- `track_detections.parquet`: session, det_id, utime, track_id (-1: in no track) (+ gt_pole_id).
- `scores.csv` (twin only): purity, completeness, identity switches, fragmentation per session.

Tracking: `spl/track/tracker.py`; observations: `observations.py`; landmarks: `landmarks.py`;
scores: `scoring.py`. Empty inputs (a session without detections, sessions without a common
landmark) give a warning and empty, schema-correct tables, so later stages see no rows
rather than a crash.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd

from spl.artifacts import Run, StageResult, file_sha256, fingerprint, timed, write_csv, write_parquet
from spl.config import Config
from spl.decode import STAGE as DECODE_STAGE
from spl.detect import STAGE as DETECT_STAGE
from spl.detect import local_maps
from spl.detect.scoring import load_pole_map
from spl.errors import InputFormatError, MissingInputError
from spl.track.landmarks import landmark_of_track, match_landmarks
from spl.track.observations import OBS_COLUMNS, empty_observations, extract_observations, sensor_positions
from spl.track.scoring import score_tracks, true_pole_of
from spl.track.tracker import summarise_tracks, track_detections

from spl.track import STAGE

#: Bump when the stage's outputs change for the same inputs and parameters (invalidates old caches).
OUTPUT_VERSION = 2
DETECTION_INPUT_COLUMNS = ("session", "utime", "det_id", "x", "y", "z_min", "z_max", "radius", "n_points", "range")
SCAN_INPUT_COLUMNS = ("session", "utime", "path", "x", "y", "z", "roll", "pitch", "yaw")


class TrackWarning(UserWarning):
    """Input that gives empty 03_track tables (no detections, no common landmark)."""


def _read_input(run: Run, stage: str, name: str, columns: tuple[str, ...], command: str) -> pd.DataFrame:
    path = run.dir / stage / name
    if not path.exists():
        raise MissingInputError(f"{path} does not exist: run `spl {command}` (stage {stage}) first")
    frame = pd.read_parquet(path)
    missing = sorted(set(columns) - set(frame.columns))
    if missing:
        raise InputFormatError(f"{path}: missing columns {missing} (expected {', '.join(columns)})")
    return frame


def session_windows(scans: pd.DataFrame, detections: pd.DataFrame, window_m: float, max_scans: int,
                    source: str) -> pd.DataFrame:
    """utime, sensor_x, sensor_y of each local map's middle scan (02_detect's windows), in time order."""
    maps = local_maps(scans, window_m, max_scans)
    rows = np.array([m[len(m) // 2] for m in maps], dtype=np.int64)
    # A detection from a window these parameters would not make (edited detections): its own scan.
    extra = np.setdiff1d(detections["utime"].to_numpy(np.int64), scans["utime"].to_numpy(np.int64)[rows])
    if len(extra):
        at = np.searchsorted(scans["utime"].to_numpy(np.int64), extra)
        bad = (at >= len(scans)) | (scans["utime"].to_numpy(np.int64)[np.minimum(at, len(scans) - 1)] != extra)
        if bad.any():
            raise InputFormatError(f"{source}: detection utime {extra[bad][0]} is not a scan of 01_decode/scans.parquet")
        rows = np.union1d(rows, at)
    sensor_xy = sensor_positions(scans.iloc[rows])[:, :2]
    return pd.DataFrame({"utime": scans["utime"].to_numpy(np.int64)[rows],
                         "sensor_x": sensor_xy[:, 0], "sensor_y": sensor_xy[:, 1]})


def _warn(messages: list[str], text: str) -> None:
    messages.append(text)
    warnings.warn(text, TrackWarning, stacklevel=4)  # the caller of spl.track.run


def run(config: Config, run: Run, force: bool = False, progress: bool | None = None) -> StageResult:
    """Track poles, match landmarks across the sessions and extract every scan's observations."""
    scans = _read_input(run, DECODE_STAGE, "scans.parquet", SCAN_INPUT_COLUMNS, "decode")
    detections = _read_input(run, DETECT_STAGE, "detections.parquet", DETECTION_INPUT_COLUMNS, "detect")
    stages = run.manifest().get("stages", {})
    gt_path = config.data_root / "poles_gt.csv"
    on_twin = config.data.source == "twin" and gt_path.exists()
    key = fingerprint({
        "stage": STAGE, "version": OUTPUT_VERSION, "params": config.section("track"), "sessions": config.data.sessions,
        "decode": stages.get(DECODE_STAGE, {}).get("cache_key", ""),
        "detect": stages.get(DETECT_STAGE, {}).get("cache_key", ""),
        "ground_truth": file_sha256(gt_path) if on_twin else None,
    })
    if not force and (cached := run.cached(STAGE, key)):
        for text in cached.counts.get("warnings", []):
            warnings.warn(text, TrackWarning, stacklevel=3)
        run.record(STAGE, cached)
        return cached

    params, messages = config.track, []
    out_dir = run.stage_dir(STAGE)
    track_frames, assignment_frames, obs_frames, counts, skipped, scores = [], [], [], {}, {}, []
    with timed() as clock:
        next_id = 0
        session_scans = {}
        for date in config.data.sessions:
            s_scans = scans[scans["session"] == date].sort_values("utime", kind="stable").reset_index(drop=True)
            s_det = detections[detections["session"] == date].sort_values(["utime", "det_id"]).reset_index(drop=True)
            session_scans[date] = s_scans
            if len(s_scans) == 0:
                _warn(messages, f"session {date} has no scans in 01_decode/scans.parquet: no tracks, no observations")
            elif len(s_det) == 0:
                _warn(messages, f"session {date} has no detections in 02_detect/detections.parquet: "
                                "no tracks, no observations")
            windows = session_windows(s_scans, s_det, config.detect.window_m, config.detect.max_window_scans,
                                      str(run.dir / DETECT_STAGE / "detections.parquet")) if len(s_scans) else None
            local = track_detections(s_det, windows, params, config.detect.max_range) if len(s_det) else \
                np.zeros(0, np.int64)
            track_id = np.where(local >= 0, local + next_id, -1)
            tracks = summarise_tracks(s_det, track_id, params.weight_min_range)
            next_id += len(tracks)
            assigned = s_det[["session", "det_id", "utime"]].assign(track_id=track_id)
            if on_twin:
                poles = load_pole_map(gt_path, date)
                labels = true_pole_of(s_det[["x", "y"]].to_numpy(np.float64), poles, params.gt_radius)
                assigned["gt_pole_id"] = labels
                tracks = _label_tracks(tracks, labels, track_id)
                scores.append({"session": date, **score_tracks(labels, track_id, s_det["utime"].to_numpy())})
            track_frames.append(tracks)
            assignment_frames.append(assigned)
            counts[date] = {"detections": len(s_det), "tracks": len(tracks),
                            "detections_in_tracks": int((track_id >= 0).sum())}

        filled = [t for t in track_frames if len(t)]
        tracks = pd.concat(filled, ignore_index=True) if filled else track_frames[0]
        train = tracks[tracks["session"] == config.train_session]
        test = tracks[tracks["session"] == config.test_session]
        landmarks = match_landmarks(train, test, params.match_radius)
        if len(landmarks) == 0:
            _warn(messages, f"no common landmark: no track of {config.train_session} ({len(train)} tracks) has a "
                            f"mutual nearest track of {config.test_session} ({len(test)} tracks) within "
                            f"track.match_radius = {params.match_radius} m; every observation gets landmark_id -1")
        landmark = landmark_of_track(landmarks)

        for date in config.data.sessions:
            s_tracks = tracks[tracks["session"] == date]
            obs, bad = extract_observations(session_scans[date], s_tracks, params.max_range, params.cut_margin,
                                            config.detect.min_return_range, workers=config.workers,
                                            progress=progress, desc=f"observe {date}")
            obs_frames.append(obs)
            skipped[date] = {"unreadable scan file": bad} if bad else {}
            counts[date].update(observations=len(obs), spl_observations=int((obs["n_points"] < params.spl_max_points).sum()))
        observations = _finish_observations(obs_frames, landmark, config.data.sessions, params.spl_max_points)
        counts["landmarks"] = len(landmarks)
        counts["observations_of_landmarks"] = int((observations["landmark_id"] >= 0).sum())
        if messages:
            counts["warnings"] = messages

        write_parquet(out_dir / "tracks.parquet", tracks)
        write_parquet(out_dir / "landmarks.parquet", landmarks)
        write_parquet(out_dir / "observations.parquet", observations)
        write_parquet(out_dir / "track_detections.parquet", pd.concat(assignment_frames, ignore_index=True))
        outputs = ["tracks.parquet", "landmarks.parquet", "observations.parquet", "track_detections.parquet"]
        if on_twin:
            write_csv(out_dir / "scores.csv", pd.DataFrame(scores))
            outputs.append("scores.csv")
            counts.update(_landmark_scores(landmarks, tracks, config))
            for row in scores:
                counts[row["session"]].update(purity=round(row["purity"], 4), completeness=round(row["completeness"], 4))
    result = StageResult(outputs=outputs, counts=counts, skipped={"counts": skipped}, cache_key=key,
                         seconds=clock["seconds"])
    run.record(STAGE, result)
    return result


def _label_tracks(tracks: pd.DataFrame, labels: np.ndarray, track_id: np.ndarray) -> pd.DataFrame:
    """Twin: each track's dominant true pole (-1: none) and its purity."""
    frame = pd.DataFrame({"track_id": track_id, "label": labels})[track_id >= 0]
    counts = frame.groupby(["track_id", "label"]).size().rename("n").reset_index()
    top = counts.sort_values(["track_id", "n", "label"], ascending=[True, False, True]).drop_duplicates("track_id")
    top = top.set_index("track_id")
    ids = tracks["track_id"].to_numpy()
    gt = top["label"].reindex(ids).fillna(-1).to_numpy(np.int64)
    purity = (top["n"].reindex(ids) / tracks.set_index("track_id")["n_detections"]).to_numpy(np.float64) \
        if len(ids) else np.zeros(0)
    return tracks.assign(gt_pole_id=gt, purity=purity)


def _landmark_scores(landmarks: pd.DataFrame, tracks: pd.DataFrame, config: Config) -> dict:
    """Twin: landmarks whose two tracks are one true pole, against the true poles tracked in both sessions."""
    tracked = {date: set(tracks.loc[(tracks["session"] == date) & (tracks["gt_pole_id"] >= 0), "gt_pole_id"])
               for date in config.data.sessions}
    possible = len(tracked[config.train_session] & tracked[config.test_session])
    correct = int((landmarks["gt_pole_id"] >= 0).sum()) if "gt_pole_id" in landmarks else 0
    return {"landmarks_correct": correct, "landmarks_possible": possible}


def _finish_observations(frames: list[pd.DataFrame], landmark: dict[int, int], sessions: list[str],
                         spl_max_points: int) -> pd.DataFrame:
    """Concatenate, add landmark_id and is_spl, sort by (session order, utime, track_id), number."""
    frames = [f for f in frames if len(f)]
    if not frames:
        return empty_observations()
    obs = pd.concat(frames, ignore_index=True)
    obs["landmark_id"] = pd.Series(obs["track_id"]).map(landmark).fillna(-1).astype(np.int64).to_numpy()
    obs["is_spl"] = obs["n_points"] < spl_max_points
    order = np.lexsort((obs["track_id"].to_numpy(), obs["utime"].to_numpy(),
                        pd.Categorical(obs["session"], categories=sessions).codes))
    obs = obs.iloc[order].reset_index(drop=True)
    obs.insert(0, "obs_id", np.arange(len(obs), dtype=np.int64))
    return obs[OBS_COLUMNS]


def load_tracks(run: Run) -> pd.DataFrame:
    """03_track/tracks.parquet of a run."""
    return pd.read_parquet(run.dir / STAGE / "tracks.parquet")


def load_landmarks(run: Run) -> pd.DataFrame:
    """03_track/landmarks.parquet of a run."""
    return pd.read_parquet(run.dir / STAGE / "landmarks.parquet")


def load_observations(run: Run) -> pd.DataFrame:
    """03_track/observations.parquet of a run."""
    return pd.read_parquet(run.dir / STAGE / "observations.parquet")


def load_track_detections(run: Run) -> pd.DataFrame:
    """03_track/track_detections.parquet: each detection's track (-1: none)."""
    return pd.read_parquet(run.dir / STAGE / "track_detections.parquet")


def load_scores(run: Run) -> pd.DataFrame | None:
    """03_track/scores.csv (twin only), None where the run has none."""
    path = run.dir / STAGE / "scores.csv"
    return pd.read_csv(path) if path.exists() else None

