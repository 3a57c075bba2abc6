"""The fidelity scorecard: every statistic of a scan the project can compare with real NCLT data,
for each twin session against the real scan shipped in spl/data/nclt_sample.

A twin session enters by `n_scans` evenly spaced scans (its median and quartiles over them); the
real side is the one real scan, so a ratio says how far the twin's typical scan is from that scan,
not from a real session's spread. Return shares are counted per laser in the azimuths where the
real scan's surroundings are comparable with any scene: outside `EXCLUDED_AZIMUTH_DEG`, the rear
sector the robot blocks (173..193 deg) and its rear fixture (166..175 deg), with margin. The
Polex detection statistics (real Polex output on the same NCLT session) are 02's
`polex_vs_real.csv`; the report shows both. It reads scans only, never the twin's code: 01 scores
every twin run with it, and 01's code (its cache key) must not take in the twin's modules.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from spl.datasets.nclt import NCLTSession, ScanPoints, read_scan
from spl.geometry import sensor

REAL_DATE = "2012-01-15"  # the session of the shipped real scan (its folder name)
REAL_SCAN = Path(
    str(resources.files("spl") / "data" / "nclt_sample" / REAL_DATE / "velodyne_sync" / "1326652795280148.bin")
)

#: Azimuths (deg, atan2(y_right, x_forward) in the body frame, 0..360) left out of return shares.
EXCLUDED_AZIMUTH_DEG = (160.0, 200.0)
#: Firings per laser and turn: the real scan's median azimuth spacing between a laser's returns.
AZIMUTH_STEP_DEG = 0.122
GROUND_HEIGHT_M = 0.3  # a return below this height in the body frame (origin on the ground) is ground
HIGH_ELEVATION_DEG = 15.0  # where the real scan's bare trees return and the winter twin's do not
#: Lost ground: the lowest lasers' returns per firing in stretches of azimuth. The real scan loses
#: whole stretches (wet, dark or specular ground), where a smooth return probability thins every one.
GROUND_LASERS = 5
STRETCH_DEG = 10.0
FULL_SHARE, EMPTY_SHARE = 0.9, 0.1  # a stretch returning on >= 90 % of firings is full, <= 10 % empty

#: statistic -> what it is (the scorecard's rows, in order).
STATISTICS = {
    "points per scan": "returns in one revolution",
    "upward-laser share": "share of the returns from lasers above the horizon",
    "returns above 15 deg per scan": "returns of the lasers above 15 deg elevation (tree crowns, branches)",
    "return share, all lasers": "returns per firing in the comparable azimuths, all lasers",
    "return share, two lowest lasers": "returns per firing in the comparable azimuths, the two most downward lasers",
    "return share, upward lasers": "returns per firing in the comparable azimuths, lasers above the horizon",
    "full ground stretches": f"share of the {GROUND_LASERS} lowest lasers' {STRETCH_DEG:g}-deg azimuth stretches "
    f"returning on >= {FULL_SHARE:.0%} of their firings",
    "empty ground stretches": f"share of those stretches returning on <= {EMPTY_SHARE:.0%} of their firings",
    "partial ground stretches": "share of those stretches in between",
    "range p5 (m)": "5th percentile of the range from the sensor",
    "range p50 (m)": "median range from the sensor",
    "range p95 (m)": "95th percentile of the range from the sensor",
    "ground-return share": f"share of the returns below {GROUND_HEIGHT_M} m in the body frame",
    "intensity median": "median intensity (0..255)",
    "intensity p5": "5th percentile of the intensity",
    "intensity share at 255": "share of saturated returns",
}


def azimuth_deg(points: ScanPoints) -> np.ndarray:
    """(N,) body-frame azimuth of each return, atan2(y_right, x_forward), in 0..360 deg."""
    return np.degrees(np.arctan2(points.xyz[:, 1], points.xyz[:, 0])) % 360.0


def comparable(points: ScanPoints) -> np.ndarray:
    """(N,) bool: the return lies in an azimuth where the real scan's scene is comparable."""
    az = azimuth_deg(points)
    low, high = EXCLUDED_AZIMUTH_DEG
    return (az < low) | (az > high)


def firings_per_laser() -> float:
    """Firings of one laser in one revolution within the comparable azimuths."""
    low, high = EXCLUDED_AZIMUTH_DEG
    return round(360.0 / AZIMUTH_STEP_DEG) * (1.0 - (high - low) / 360.0)


def laser_shares(points: ScanPoints) -> np.ndarray:
    """(32,) returns per firing of each laser in the comparable azimuths."""
    counts = np.bincount(points.laser[comparable(points)], minlength=sensor.N_LASERS)
    return counts / firings_per_laser()


def ground_stretches(points: ScanPoints) -> np.ndarray:
    """(GROUND_LASERS * stretches,) returns per firing of each of the lowest lasers in each
    STRETCH_DEG stretch of azimuth that lies wholly in the comparable azimuths."""
    az = azimuth_deg(points)
    starts = np.arange(0.0, 360.0, STRETCH_DEG)
    low, high = EXCLUDED_AZIMUTH_DEG
    kept = (starts + STRETCH_DEG <= low) | (starts >= high)
    rank = np.full(sensor.N_LASERS, -1)
    rank[np.argsort(sensor.LASER_ELEVATION_DEG)[:GROUND_LASERS]] = np.arange(GROUND_LASERS)
    lasers = rank[points.laser]
    ground = lasers >= 0
    cell = lasers[ground] * len(starts) + np.minimum((az[ground] // STRETCH_DEG).astype(int), len(starts) - 1)
    counts = np.bincount(cell, minlength=GROUND_LASERS * len(starts)).reshape(GROUND_LASERS, len(starts))
    return (counts[:, kept] / (STRETCH_DEG / AZIMUTH_STEP_DEG)).ravel()


def scan_statistics(points: ScanPoints) -> dict[str, float]:
    """Every scorecard statistic of one scan (`STATISTICS`)."""
    rel = points.xyz.astype(np.float64) - sensor.SENSOR_ORIGIN_BODY
    rng = np.linalg.norm(rel, axis=1)
    elevation = sensor.LASER_ELEVATION_DEG[points.laser]
    shares = laser_shares(points)
    upward = sensor.LASER_ELEVATION_DEG > 0
    lowest = np.argsort(sensor.LASER_ELEVATION_DEG)[:2]
    p5, p50, p95 = np.percentile(rng, [5, 50, 95]) if len(rng) else (np.nan,) * 3
    intensity = points.intensity.astype(np.float64)
    stretches = ground_stretches(points)
    return {
        "points per scan": float(len(points)),
        "upward-laser share": float((elevation > 0).mean()) if len(points) else np.nan,
        "returns above 15 deg per scan": float((elevation > HIGH_ELEVATION_DEG).sum()),
        "return share, all lasers": float(shares.mean()),
        "return share, two lowest lasers": float(shares[lowest].mean()),
        "return share, upward lasers": float(shares[upward].mean()),
        "full ground stretches": float((stretches >= FULL_SHARE).mean()),
        "empty ground stretches": float((stretches <= EMPTY_SHARE).mean()),
        "partial ground stretches": float(((stretches > EMPTY_SHARE) & (stretches < FULL_SHARE)).mean()),
        "range p5 (m)": float(p5),
        "range p50 (m)": float(p50),
        "range p95 (m)": float(p95),
        "ground-return share": float((-points.xyz[:, 2] < GROUND_HEIGHT_M).mean()) if len(points) else np.nan,
        "intensity median": float(np.median(intensity)) if len(points) else np.nan,
        "intensity p5": float(np.percentile(intensity, 5)) if len(points) else np.nan,
        "intensity share at 255": float((points.intensity == 255).mean()) if len(points) else np.nan,
    }


def session_scans(out: str | Path, date: str, n_scans: int) -> list[ScanPoints]:
    """`n_scans` evenly spaced scans of one session (all of a shorter one)."""
    session = NCLTSession(out, date)
    picks = np.unique(np.linspace(0, len(session) - 1, min(n_scans, len(session))).astype(int))
    return [session[int(i)].read() for i in picks]


def scorecard(out: str | Path, sessions: list[str], n_scans: int = 40) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(scorecard, per-laser shares) of each session of the twin at `out` against the real scan.

    scorecard: session, statistic, twin (median over the scans), twin_q25, twin_q75, real, ratio
    (twin / real), scans; per laser: session, laser, elevation_deg, twin (median share), real.
    """
    real_points = read_scan(REAL_SCAN)
    real, real_lasers = scan_statistics(real_points), laser_shares(real_points)
    rows, lasers = [], []
    for date in sessions:
        scans = session_scans(out, date, n_scans)
        values = pd.DataFrame([scan_statistics(p) for p in scans])
        for name in STATISTICS:
            column = values[name].to_numpy(np.float64)
            median = float(np.median(column))
            rows.append(
                {
                    "session": date,
                    "statistic": name,
                    "twin": median,
                    "twin_q25": float(np.percentile(column, 25)),
                    "twin_q75": float(np.percentile(column, 75)),
                    "real": real[name],
                    "ratio": median / real[name] if real[name] else np.nan,
                    "scans": len(scans),
                }
            )
        shares = np.median(np.stack([laser_shares(p) for p in scans]), axis=0)
        lasers.append(
            pd.DataFrame(
                {
                    "session": date,
                    "laser": np.arange(sensor.N_LASERS),
                    "elevation_deg": sensor.LASER_ELEVATION_DEG,
                    "twin": shares,
                    "real": real_lasers,
                }
            )
        )
    return pd.DataFrame(rows), pd.concat(lasers, ignore_index=True)


REAL_SOURCE = f"the real NCLT scan of {REAL_DATE} (spl/data/nclt_sample)"


def wide(card: pd.DataFrame) -> pd.DataFrame:
    """The scorecard one row per statistic: the real value, then each session's twin median and
    twin / real (what the report and docs/twin.md show)."""
    out = card.drop_duplicates("statistic").set_index("statistic")[["real"]]
    for session, rows in card.groupby("session", sort=False):
        rows = rows.set_index("statistic")
        out[f"twin {session}"] = rows["twin"]
        out[f"ratio {session}"] = rows["ratio"]
    return out.reindex([s for s in STATISTICS if s in out.index]).reset_index()
