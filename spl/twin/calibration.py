"""Statistics that compare twin scans with the real NCLT scan (the calibration target)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from spl.datasets.fidelity import REAL_DATE, REAL_SCAN
from spl.datasets.nclt import NCLTSession, Scan, ScanPoints, read_scan
from spl.geometry import sensor

__all__ = ["REAL_DATE", "REAL_SCAN", "comparable_scan", "real_stats", "scan_stats", "session_stats"]
PERCENTILES = (5, 25, 50, 75, 95)


def scan_stats(points: ScanPoints) -> dict:
    """Points, range percentiles (m, from the sensor apex), upward-laser share, intensity."""
    rel = points.xyz.astype(np.float64) - sensor.SENSOR_ORIGIN_BODY
    rng = np.linalg.norm(rel, axis=1)
    upward = sensor.LASER_ELEVATION_DEG[points.laser] > 0
    return {
        "n_points": int(len(points)),
        **{f"range_p{p}": float(v) for p, v in zip(PERCENTILES, np.percentile(rng, PERCENTILES))},
        "upward_share": float(upward.mean()),
        "intensity_median": float(np.median(points.intensity)),
        "per_laser": np.bincount(points.laser, minlength=sensor.N_LASERS),
    }


def real_stats() -> dict:
    """scan_stats of the real NCLT scan shipped in spl/data/nclt_sample."""
    return scan_stats(read_scan(REAL_SCAN))


def comparable_scan(out: str | Path, date: str, n_candidates: int = 40) -> tuple[Scan, dict]:
    """The twin scan (of evenly spaced candidates) most like the real one in size and median range.

    "Comparable open area": the real scan's surroundings are unknown, so the twin scan is
    chosen by what the scan itself shows (points and median range), never by study results.
    """
    session = NCLTSession(out, date)
    real = real_stats()
    best, best_cost = None, np.inf
    for i in np.unique(np.linspace(0, len(session) - 1, min(n_candidates, len(session))).astype(int)):
        scan = session[int(i)]
        stats = scan_stats(scan.read())
        cost = abs(np.log(stats["n_points"] / real["n_points"])) + abs(np.log(stats["range_p50"] / real["range_p50"]))
        if cost < best_cost:
            best, best_cost = (scan, stats), cost
    return best


SESSION_STATS = ("n_points", "upward_share", "range_p5", "range_p50", "range_p95")


def session_stats(out: str | Path, date: str, n_scans: int = 40) -> dict:
    """One twin session's scans against the real scan: the quartiles over `n_scans` evenly spaced
    scans of points per scan, upward-laser share and range percentiles."""
    session = NCLTSession(out, date)
    picks = np.unique(np.linspace(0, len(session) - 1, min(n_scans, len(session))).astype(int))
    rows = [scan_stats(session[int(i)].read()) for i in picks]
    stats = {"session": date, "scans": len(rows)}
    for name in SESSION_STATS:
        values = np.array([r[name] for r in rows], float)
        stats.update(
            {
                f"{name}_q25": np.percentile(values, 25),
                name: np.median(values),
                f"{name}_q75": np.percentile(values, 75),
            }
        )
    return stats
