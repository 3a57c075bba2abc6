"""Stage 02_detect (the computation): poles in local maps of each session -> `02_detect/detections.parquet`.

A local map is the run of consecutive scans over `detect.window_m` of travel (at most
`detect.max_window_scans`). Each map is one task on the process pool; its detections carry
the utime and sensor position of the map's middle scan (`range` is measured from there).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from spl import DATA_DIR
from spl.config import Config, DetectConfig
from spl.extractors.canopy import reject_canopied
from spl.extractors.extractor import DETECTION_COLUMNS
from spl.extractors.methods import extract
from spl.geometry import frames
from spl.geometry.extent import Extent
from spl.geometry.local_maps import load_local_map, local_maps, reference_scan
from spl.poles.pole_map import load_pole_map
from spl.runs import catalog
from spl.runs.atomic import write_csv, write_parquet
from spl.runs.pipeline import StageContext, StageOutput
from spl.stages.detect import real_polex, scoring

COLUMNS = ["session", "utime", "det_id", "x", "y", "z_min", "z_max", "radius", "n_points", "range", "score"]


@dataclass(frozen=True)
class LocalMapTask:
    """One local map's scan rows and the parameters to detect with (one pool task)."""

    rows: pd.DataFrame
    params: DetectConfig
    min_return_range: float


def detect_local_map(task: LocalMapTask) -> tuple[pd.DataFrame, int]:
    """Detections of one local map (COLUMNS less session and det_id) and its unreadable scans.

    The map's reference is its middle scan: detections carry its utime, their range is from its
    sensor, and the extent (a disc, or a square turned with the robot's heading) is about it."""
    points, origins, bad = load_local_map(task.rows, task.min_return_range)
    ref = reference_scan(task.rows)
    ref_sensor = frames.sensor_positions([ref.x, ref.y, ref.z], [ref.roll, ref.pitch, ref.yaw])[0, :2]
    poles = extract(points, origins, ref_sensor, ref.z, ref.yaw, task.params)
    found = pd.DataFrame(poles, columns=DETECTION_COLUMNS)
    found.insert(0, "utime", np.int64(ref.utime))
    found["range"] = np.hypot(found["x"] - ref_sensor[0], found["y"] - ref_sensor[1])
    return found, bad


def empty_detections() -> pd.DataFrame:
    frame = pd.DataFrame({c: pd.Series(dtype="float64") for c in COLUMNS})
    return frame.astype({"session": "object", "utime": "int64", "det_id": "int64", "n_points": "int64"})


def compute(ctx: StageContext) -> StageOutput:
    """Detect poles in every configured session's local maps; score them where a reference exists."""
    config, scans = ctx.config, catalog.scans(ctx.run)
    tables, counts, skipped, held = [], {}, {}, []
    for date in config.data.sessions:
        session = scans[scans["session"] == date].reset_index(drop=True)
        maps = local_maps(session, config.detect.window_m, config.detect.max_window_scans)
        tasks = (LocalMapTask(session.iloc[idx], config.detect, config.robot.min_return_range) for idx in maps)
        results = list(ctx.map(detect_local_map, tasks, total=len(maps), desc=f"detect {date}", chunksize=4))
        found = [f for f, _ in results if len(f)]
        frame = (
            pd.concat(found, ignore_index=True)
            if found
            else empty_detections().drop(columns=["session", "det_id"]).assign(canopied=pd.Series(dtype=bool))
        )
        frame, n_trees = reject_canopied(frame, config.detect.map_merge_radius, config.detect.max_canopied_share)
        if date in real_polex.SESSIONS:
            held.append(held_against_real(config, date, frame, session, len(maps)))
        frame.insert(0, "session", date)
        frame.insert(2, "det_id", np.arange(len(frame), dtype=np.int64))
        tables.append(frame[COLUMNS])
        empty_maps = sum(1 for f, _ in results if not len(f))
        counts[date] = {
            "local_maps": len(maps),
            "detections": len(frame),
            "maps_without_poles": empty_maps,
            "canopied_poles_rejected": n_trees,
        }
        bad = sum(b for _, b in results)
        skipped[date] = {"unreadable scan file": bad} if bad else {}
    detections = pd.concat(tables, ignore_index=True)
    detections = detections.astype({"utime": "int64", "det_id": "int64", "n_points": "int64"})
    write_parquet(ctx.output("detections.parquet"), detections)
    outputs = []
    if held:
        write_csv(ctx.output("polex_vs_real.csv"), pd.concat(held, ignore_index=True))
        outputs.append("polex_vs_real.csv")
    reference = reference_map(config)
    if reference is not None:
        for name, table in score_sessions(config, detections, scans, reference).items():
            write_parquet(ctx.output(f"score_{name}.parquet"), table)
            outputs.append(f"score_{name}.parquet")
    return StageOutput(counts=counts, skipped={"counts": skipped}, outputs=outputs)


def held_against_real(
    config: Config, date: str, found: pd.DataFrame, session: pd.DataFrame, n_maps: int
) -> pd.DataFrame:
    """This run's detections of `date` against the real Polex output on it (spl/stages/detect/real_polex.py):
    per local map (every map counted) and as a session map built as Polex builds its own."""
    p = config.detect
    per_map = real_polex.poles_per_map(found, n_maps)
    local = real_polex.local_map_statistics(per_map, found["range"].to_numpy())
    merged = scoring.merge_detections(found, p.map_merge_radius, real_polex.MIN_SUPPORT, 0.0)
    route = session[["x", "y"]].to_numpy(np.float64)
    session_map = real_polex.session_map_statistics(merged[["x", "y"]].to_numpy(), route, real_polex.NEAR_ROUTE)
    table = real_polex.comparison(local, session_map, date)
    table.insert(0, "session", date)
    table.insert(1, "method", p.method)
    table.insert(2, "extent", f"{p.extent} {Extent.of(p).size:g} m")
    return table


def input_fingerprint(config: Config) -> dict:
    """The reference pole map's contents (the scores depend on it)."""
    from spl.runs.fingerprints import file_sha256

    reference = reference_map(config)
    return {"reference_map": file_sha256(reference) if reference is not None and reference.exists() else None}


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


def score_sessions(
    config: Config, detections: pd.DataFrame, scans: pd.DataFrame, reference: Path
) -> dict[str, pd.DataFrame]:
    """Merged-map and per-local-map scores of every session against `reference`."""
    p, extent = config.detect, Extent.of(config.detect)
    tables: dict[str, list[pd.DataFrame]] = {}
    for date in config.data.sessions:
        poles = load_pole_map(reference, date)
        det = detections[detections["session"] == date]
        route = scans.loc[scans["session"] == date, ["x", "y"]].to_numpy()
        merged = scoring.score_merged(
            det, poles, route, extent.inscribed, p.map_merge_radius, p.map_min_support, p.map_min_score
        )
        session = scans[scans["session"] == date].reset_index(drop=True)
        middles = [m[len(m) // 2] for m in local_maps(session, p.window_m, p.max_window_scans)]
        ref_scans = session.iloc[middles]  # every local map's reference scan, with or without detections
        merged["local_maps"] = scoring.score_local_maps(det, poles, ref_scans, extent)
        for name, table in merged.items():
            tables.setdefault(name, []).append(table.assign(session=date))
    return {name: pd.concat(parts, ignore_index=True) for name, parts in tables.items()}
