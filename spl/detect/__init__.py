"""Stage 02_detect: poles in local maps of each session -> `02_detect/detections.parquet`.

A local map is the run of consecutive scans over `detect.window_m` of travel (at most
`detect.max_window_scans`). Each map is one task on the process pool; its detections carry
the utime and sensor position of the map's middle scan (`range` is measured from there).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from spl import DATA_DIR, parallel, sensor
from spl.artifacts import Run, StageResult, fingerprint, timed, write_parquet
from spl.config import Config, DetectConfig
from spl.datasets.nclt import read_scan
from spl.decode import STAGE as DECODE_STAGE
from spl.decode import load_scans
from spl.detect.extractor import DETECTION_COLUMNS, extract_poles
from spl.detect import scoring
from spl.errors import ScanFormatError
from spl.frames import body_to_world_matrix

STAGE = "02_detect"
COLUMNS = ["session", "utime", "det_id", "x", "y", "z_min", "z_max", "radius", "n_points", "range", "score"]


def local_maps(scans: pd.DataFrame, window_m: float, max_scans: int) -> list[np.ndarray]:
    """Split one session's scans (in time order) into runs of `window_m` travel: row indices."""
    step = np.hypot(np.diff(scans["x"].to_numpy()), np.diff(scans["y"].to_numpy()))
    travelled = np.concatenate([[0.0], np.cumsum(step)])
    maps, start = [], 0
    for i in range(1, len(scans) + 1):
        if i == len(scans) or travelled[i] - travelled[start] >= window_m or i - start >= max_scans:
            maps.append(np.arange(start, i))
            start = i
    return maps


def load_local_map(rows: pd.DataFrame, min_return_range: float) -> tuple[np.ndarray, np.ndarray, int]:
    """(points in W, horizontal sensor position per point, unreadable scans) of one local map."""
    points, sensors, bad = [], [], 0
    for row in rows.itertuples(index=False):
        try:
            scan = read_scan(row.path)
        except (ScanFormatError, OSError):
            bad += 1
            continue
        m = body_to_world_matrix(np.array([row.x, row.y, row.z]), np.array([row.roll, row.pitch, row.yaw]))
        body = scan.xyz.astype(np.float64)
        keep = np.linalg.norm(body - sensor.SENSOR_ORIGIN_BODY, axis=1) >= min_return_range
        world = body[keep] @ m[:3, :3].T + m[:3, 3]
        origin = m[:3, :3] @ sensor.SENSOR_ORIGIN_BODY + m[:3, 3]
        points.append(world)
        sensors.append(np.broadcast_to(origin[:2], (len(world), 2)))
    if not points:
        return np.zeros((0, 3)), np.zeros((0, 2)), bad
    return np.concatenate(points), np.concatenate(sensors), bad


def detect_local_map(task: tuple[pd.DataFrame, DetectConfig]) -> tuple[pd.DataFrame, int]:
    """Detections of one local map (DESIGN schema minus det_id) and its unreadable scans."""
    rows, params = task
    points, sensors, bad = load_local_map(rows, params.min_return_range)
    ref = rows.iloc[len(rows) // 2]
    m = body_to_world_matrix(np.array([ref.x, ref.y, ref.z]), np.array([ref.roll, ref.pitch, ref.yaw]))
    ref_sensor = (m[:3, :3] @ sensor.SENSOR_ORIGIN_BODY + m[:3, 3])[:2]
    found = pd.DataFrame(extract_poles(points, sensors, ref_sensor, params), columns=DETECTION_COLUMNS)
    found.insert(0, "utime", np.int64(ref.utime))
    found["range"] = np.hypot(found["x"] - ref_sensor[0], found["y"] - ref_sensor[1])
    return found, bad


def reject_canopied(found: pd.DataFrame, merge_radius: float, max_share: float) -> tuple[pd.DataFrame, int]:
    """Drop the canopied detections, and every detection of a pole (detections within
    `merge_radius`, single linkage) whose share of canopied local maps exceeds `max_share`:
    a tree seen from many places. Returns the kept rows and the number of trees removed."""
    if found.empty:
        return found, 0
    cluster = scoring.single_linkage(found[["x", "y"]].to_numpy(), merge_radius)
    share = pd.Series(found["canopied"].to_numpy(float)).groupby(cluster).transform("mean").to_numpy()
    trees = share > max_share
    keep = ~trees & ~found["canopied"].to_numpy(bool)
    return found[keep].reset_index(drop=True), int(len(np.unique(cluster[trees])))


def empty_detections() -> pd.DataFrame:
    frame = pd.DataFrame({c: pd.Series(dtype="float64") for c in COLUMNS})
    return frame.astype({"session": "object", "utime": "int64", "det_id": "int64", "n_points": "int64"})


def run(config: Config, run: Run, force: bool = False, progress: bool | None = None) -> StageResult:
    """Detect poles in every configured session's local maps."""
    scans = load_scans(run)
    upstream = run.manifest().get("stages", {}).get(DECODE_STAGE, {}).get("cache_key", "")
    key = fingerprint({"stage": STAGE, "params": config.section("detect"), "decode": upstream})
    if not force and (cached := run.cached(STAGE, key)):
        run.record(STAGE, cached)
        return cached

    frames, counts, skipped = [], {}, {}
    with timed() as clock:
        for date in config.data.sessions:
            session = scans[scans["session"] == date].reset_index(drop=True)
            maps = local_maps(session, config.detect.window_m, config.detect.max_window_scans)
            tasks = ((session.iloc[idx], config.detect) for idx in maps)
            results = list(parallel.imap(detect_local_map, tasks, workers=config.workers, total=len(maps),
                                         desc=f"detect {date}", chunksize=4, progress=progress))
            found = [f for f, _ in results if len(f)]
            frame = (pd.concat(found, ignore_index=True) if found else
                     empty_detections().drop(columns=["session", "det_id"]).assign(canopied=pd.Series(dtype=bool)))
            frame, n_trees = reject_canopied(frame, config.detect.map_merge_radius, config.detect.max_canopied_share)
            frame.insert(0, "session", date)
            frame.insert(2, "det_id", np.arange(len(frame), dtype=np.int64))
            frames.append(frame[COLUMNS])
            empty_maps = sum(1 for f, _ in results if not len(f))
            counts[date] = {"local_maps": len(maps), "detections": len(frame), "maps_without_poles": empty_maps,
                            "canopied_poles_rejected": n_trees}
            bad = sum(b for _, b in results)
            skipped[date] = {"unreadable scan file": bad} if bad else {}
        detections = pd.concat(frames, ignore_index=True)
        detections = detections.astype({"utime": "int64", "det_id": "int64", "n_points": "int64"})
        write_parquet(run.stage_dir(STAGE) / "detections.parquet", detections)
        outputs = ["detections.parquet"]
        reference = reference_map(config)
        if reference is not None:
            for name, table in evaluate(config, detections, scans, reference).items():
                write_parquet(run.stage_dir(STAGE) / f"score_{name}.parquet", table)
                outputs.append(f"score_{name}.parquet")
    result = StageResult(outputs=outputs, counts=counts,
                         skipped={"counts": skipped}, cache_key=key, seconds=clock["seconds"])
    run.record(STAGE, result)
    return result


def reference_map(config: Config):
    """The pole map detections are scored against: `detect.reference_map`, else the twin's
    `poles_gt.csv`, else (real NCLT) the public NCLT ground-truth pole map; None if absent."""
    if config.detect.reference_map:
        return Path(config.detect.reference_map)
    twin_gt = config.data_root / "poles_gt.csv"
    if twin_gt.exists():
        return twin_gt
    if config.data.source == "nclt":
        return DATA_DIR / "nclt_polemap" / "globalmap_gt_cluster.npz"
    return None


def evaluate(config: Config, detections: pd.DataFrame, scans: pd.DataFrame, reference: Path) -> dict[str, pd.DataFrame]:
    """Merged-map and per-local-map scores of every session against `reference`."""
    p = config.detect
    tables: dict[str, list[pd.DataFrame]] = {}
    for date in config.data.sessions:
        poles = scoring.load_pole_map(reference, date)
        det = detections[detections["session"] == date]
        route = scans.loc[scans["session"] == date, ["x", "y"]].to_numpy()
        merged = scoring.score_merged(det, poles, route, p.max_range, p.map_merge_radius, p.map_min_support,
                                      p.map_min_score)
        session = scans[scans["session"] == date].reset_index(drop=True)
        middles = [m[len(m) // 2] for m in local_maps(session, p.window_m, p.max_window_scans)]
        ref_scans = session.iloc[middles]  # every local map, with or without detections
        merged["local_maps"] = scoring.score_local_maps(det, poles, ref_scans, p.max_range)
        for name, table in merged.items():
            tables.setdefault(name, []).append(table.assign(session=date))
    return {name: pd.concat(parts, ignore_index=True) for name, parts in tables.items()}


def load_scores(run: Run) -> dict[str, pd.DataFrame]:
    """The score tables the stage wrote (empty dict when there was no reference map)."""
    folder = run.dir / STAGE
    return {p.stem.removeprefix("score_"): pd.read_parquet(p) for p in sorted(folder.glob("score_*.parquet"))}


def load_detections(run: Run) -> pd.DataFrame:
    return pd.read_parquet(run.dir / STAGE / "detections.parquet")
