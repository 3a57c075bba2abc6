"""Stage 01_decode: list every configured session's scans with their interpolated world pose.

Writes `01_decode/scans.parquet` (session, utime, path, n_points, x, y, z, roll, pitch, yaw;
the pose convention is in spl/geometry/frames.py and docs/architecture.md) and `01_decode/sessions.csv`
(one summary row per session); on the twin also `fidelity.csv` and `fidelity_per_laser.csv`, every
twin session against the real NCLT scan (spl/datasets/fidelity.py). Every scan is decoded once here,
on the process pool, so a corrupt file is found and counted now rather than crashing a later stage.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from spl.config import Config
from spl.datasets.nclt import NCLTSession, read_scan
from spl.errors import InputFormatError, ScanFormatError
from spl.runs.atomic import write_csv, write_parquet
from spl.runs.fingerprints import file_sha256, folder_fingerprint
from spl.runs.pipeline import StageContext, StageOutput

SCAN_COLUMNS = ["session", "utime", "path", "n_points", "x", "y", "z", "roll", "pitch", "yaw"]


def open_sessions(config: Config) -> dict[str, NCLTSession]:
    """The configured sessions, opened (scan lists and poses only; no points read)."""
    return {date: NCLTSession(config.data_root, date) for date in config.data.sessions}


def _decode_one(path: str) -> tuple[int, str]:
    """(n_points, "") for a readable scan, (0, reason) for one that is not."""
    try:
        return len(read_scan(path)), ""
    except ScanFormatError as exc:
        return 0, str(exc)


def input_fingerprint(config: Config) -> dict:
    """The sessions' scan folders (names, sizes, times) and ground-truth files (contents)."""
    return {
        date: {
            "scans": folder_fingerprint(s.scan_dir, ".bin"),
            "groundtruth": file_sha256(s.groundtruth_path),
        }
        for date, s in open_sessions(config).items()
    }


def select_scans(session: NCLTSession, scan_stride: int, max_scans: int) -> np.ndarray:
    """Indices of the scans the configuration keeps: every n-th, then at most max_scans."""
    index = np.arange(0, len(session), scan_stride)
    return index[:max_scans] if max_scans else index


def summarise(scans: pd.DataFrame, skipped: dict[str, dict[str, int]]) -> pd.DataFrame:
    """One row per session: scans, time span, path length, points per scan, skips."""
    rows = []
    for date, group in scans.groupby("session", sort=False):
        step = np.hypot(np.diff(group["x"]), np.diff(group["y"]))
        pts = group["n_points"].to_numpy()
        rows.append(
            {
                "session": date,
                "scans": len(group),
                "start_utime": int(group["utime"].min()),
                "duration_s": (group["utime"].max() - group["utime"].min()) * 1e-6,
                "path_length_m": float(step.sum()),
                "points_p5": float(np.percentile(pts, 5)),
                "points_p50": float(np.percentile(pts, 50)),
                "points_p95": float(np.percentile(pts, 95)),
                "skipped": int(sum(skipped.get(date, {}).values())),
            }
        )
    return pd.DataFrame(rows)


def compute(ctx: StageContext) -> StageOutput:
    """Decode every configured session into `scans.parquet` and `sessions.csv`."""
    config = ctx.config
    frames, skipped, examples = [], {}, {}
    sessions = open_sessions(config)
    for date, session in sessions.items():
        skipped[date] = dict(session.skipped)
        examples[date] = {k: v[:5] for k, v in session.skipped_examples.items()}
        poses = session.poses().iloc[select_scans(session, config.decode.scan_stride, config.decode.max_scans)]
        results = list(
            ctx.map(_decode_one, poses["path"].tolist(), total=len(poses), desc=f"decode {date}", chunksize=32)
        )
        n_points = np.array([n for n, _ in results], dtype=np.int64)
        errors = [(p, e) for p, (_, e) in zip(poses["path"], results) if e]
        if errors and config.decode.on_bad_scan == "raise":
            raise InputFormatError(f"{len(errors)} unreadable scan(s) in session {date}; first: {errors[0][1]}")
        if errors:
            skipped[date]["unreadable scan file"] = len(errors)
            examples[date]["unreadable scan file"] = [e for _, e in errors[:5]]
        good = n_points > 0
        frame = poses[good].copy()
        frame.insert(0, "session", date)
        frame.insert(3, "n_points", n_points[good])
        frames.append(frame[SCAN_COLUMNS])
    scans = pd.concat(frames, ignore_index=True)
    scans["utime"] = scans["utime"].astype(np.int64)
    write_parquet(ctx.output("scans.parquet"), scans)
    write_csv(ctx.output("sessions.csv"), summarise(scans, skipped))
    outputs = []
    if config.data.source == "twin":  # real sessions have no twin to score
        from spl.datasets import fidelity

        card, lasers = fidelity.scorecard(config.data_root, config.data.sessions)
        write_csv(ctx.output("fidelity.csv"), card)
        write_csv(ctx.output("fidelity_per_laser.csv"), lasers)
        outputs = ["fidelity.csv", "fidelity_per_laser.csv"]
    return StageOutput(
        counts={date: int((scans["session"] == date).sum()) for date in sessions},
        skipped={"counts": skipped, "examples": examples},
        outputs=outputs,
    )
