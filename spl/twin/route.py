"""Routes of the twin's sessions: the real path driven at Segway speed, timed at 10 Hz.

The first session drives the chosen stretch of the real path forward. Later sessions differ
as real NCLT days do: a lateral offset (the other side of the walkway) and a contiguous part
driven in reverse (after a 30 s pause, as when a log is restarted elsewhere). Poses follow
the terrain (the body origin is on the ground), with pitch/roll from the slope plus the
Segway's balancing oscillation. The ground truth written for a session carries a smooth
error of a few centimetres, like NCLT's RTK/SLAM ground truth; the scans use the true pose.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

import numpy as np

from spl.config.twin import TwinConfig
from spl.errors import ConfigError
from spl.geometry import libm, sensor

RESAMPLE_M = 0.25
PAUSE_S = 30.0


@dataclass
class Route:
    """One session's timeline: every 10 Hz instant, which are written, true and GT poses."""

    utime: np.ndarray  # (M,) int64 µs
    xyz_w: np.ndarray  # (M, 3) true body position in W
    rpy_w: np.ndarray  # (M, 3) true roll, pitch, yaw (body z-up twin in W)
    gt_xyz_w: np.ndarray  # (M, 3) ground truth as written (with its error)
    gt_rpy_w: np.ndarray
    written: np.ndarray  # (K,) indices of the instants whose scans are written
    pieces: list[np.ndarray]  # driven polylines (xy), for world placement


def select_path(path: np.ndarray, cfg: TwinConfig) -> np.ndarray:
    """The stretch of the real path that the twin drives."""
    if cfg.path_start >= len(path) - 1:
        raise ConfigError(f"twin.path_start must be < {len(path) - 1} (path positions), got {cfg.path_start}")
    end = len(path) if cfg.path_length == 0 else min(len(path), cfg.path_start + cfg.path_length)
    if end - cfg.path_start < 2:
        raise ConfigError(f"twin.path_length must be >= 2 or 0 (whole path), got {cfg.path_length}")
    return path[cfg.path_start : end]


def _resample(poly: np.ndarray, smooth_m: float) -> np.ndarray:
    """Polyline at RESAMPLE_M spacing, smoothed to remove the map positions' jitter."""
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))])
    keep = np.concatenate([[True], np.diff(s) > 1e-6])
    poly, s = poly[keep], s[keep]
    q = np.arange(0, s[-1], RESAMPLE_M)
    out = np.column_stack([np.interp(q, s, poly[:, 0]), np.interp(q, s, poly[:, 1])])
    sigma = smooth_m / RESAMPLE_M / 2
    return np.column_stack([libm.gaussian_filter1d(out[:, k], sigma, mode="nearest") for k in range(2)])


def _offset(poly: np.ndarray, left_m: float) -> np.ndarray:
    t = np.gradient(poly, axis=0)
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-9)
    return poly + left_m * np.column_stack([-t[:, 1], t[:, 0]])


def session_pieces(path: np.ndarray, cfg: TwinConfig, session_index: int) -> list[np.ndarray]:
    """The driven polylines of one session, in driving order: the path offset to the left by the
    session's `lateral_offset_m`, its last `reverse_fraction` driven backwards; or, where the
    session drives a recorded route (`session_route`), that route as recorded."""
    route = cfg.session_value("session_route", session_index)
    if route:
        from spl.twin.world import load_real_route  # the world's data files

        return [_resample(load_real_route(route), cfg.heading_smoothing_m)]
    base = _resample(path, cfg.heading_smoothing_m)
    offset = cfg.session_value("lateral_offset_m", session_index)
    reverse = cfg.session_value("reverse_fraction", session_index)
    if offset == 0 and reverse == 0:
        return [base]
    base = _offset(base, offset)
    split = int(round(len(base) * (1 - reverse)))
    pieces = [base[: split + 1], base[split:][::-1]]
    return [p for p in pieces if len(p) >= 2]


def session_start_utime(date: str, cfg: TwinConfig) -> int:
    """utime (µs) of the first instant of a session: the date at start_hour_utc."""
    try:
        day = dt.datetime.strptime(date, "%Y-%m-%d").replace(tzinfo=dt.UTC)
    except ValueError:
        raise ConfigError(f"session {date!r} is not a date YYYY-MM-DD (NCLT session names are dates)") from None
    return int((day + dt.timedelta(hours=cfg.start_hour_utc)).timestamp()) * 1_000_000


def build_route(pieces: list[np.ndarray], terrain, cfg: TwinConfig, date: str, seed: int, session_index: int) -> Route:
    """Time the pieces at a varying Segway speed; poses at 10 Hz instants."""
    rng = np.random.default_rng([seed, 3, session_index])
    dt_s = sensor.SCAN_INTERVAL_US * 1e-6
    t_all, xy_all, yaw_all = [], [], []
    t_start = 0.0
    for poly in pieces:
        seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
        s = np.concatenate([[0], np.cumsum(seg)])
        phase = rng.uniform(0, 2 * np.pi)
        wobble = libm.gaussian_filter1d(rng.normal(size=len(s)), 20) * 6
        v = cfg.speed_mps * (
            1 + cfg.speed_variation * np.clip(0.7 * libm.sin(2 * np.pi * s / 60.0 + phase) + 0.3 * wobble, -1, 1)
        )
        t = np.concatenate([[0], np.cumsum(seg / (0.5 * (v[1:] + v[:-1])))])
        # 10 Hz instants on the session's global clock.
        k0 = int(np.ceil(t_start / dt_s - 1e-9))
        tk = np.arange(k0, int(np.floor((t_start + t[-1]) / dt_s)) + 1) * dt_s
        sk = np.interp(tk - t_start, t, s)
        xy_all.append(np.column_stack([np.interp(sk, s, poly[:, 0]), np.interp(sk, s, poly[:, 1])]))
        tangent = np.gradient(poly, axis=0)
        heading = np.unwrap(libm.arctan2(tangent[:, 1], tangent[:, 0]))
        yaw_all.append(np.interp(sk, s, heading))
        t_all.append(tk)
        t_start += t[-1] + PAUSE_S
    tk, xy, yaw = np.concatenate(t_all), np.vstack(xy_all), np.concatenate(yaw_all)
    # Terrain-following pose: slope along and across the heading over a 1 m wheelbase/track.
    fwd = np.column_stack([libm.cos(yaw), libm.sin(yaw)])
    left = np.column_stack([-fwd[:, 1], fwd[:, 0]])
    z = terrain.height(xy)
    # Slopes from the smooth relief only: the wheels and tyres average the centimetre roughness.
    g_fwd = terrain.relief(xy + 0.5 * fwd) - terrain.relief(xy - 0.5 * fwd)
    g_left = terrain.relief(xy + 0.3 * left) - terrain.relief(xy - 0.3 * left)
    osc = 2 * np.pi * tk / cfg.osc_period_s
    pitch = -libm.arctan(g_fwd / 1.0) + np.radians(cfg.pitch_osc_deg) * libm.sin(osc + rng.uniform(0, 6.3))
    roll = libm.arctan(g_left / 0.6) + np.radians(cfg.roll_osc_deg) * libm.sin(0.77 * osc + rng.uniform(0, 6.3))
    yaw = libm.wrap_angle(yaw)
    xyz = np.column_stack([xy, z])
    rpy = np.column_stack([roll, pitch, yaw])

    # Ground-truth error: smooth (5 s correlation), a few centimetres.
    def smooth_noise(sigma: float, dims: int) -> np.ndarray:
        # reflect, not nearest: "nearest" would weight the end samples ~100x and make spikes
        raw = libm.gaussian_filter1d(rng.normal(size=(len(tk), dims)), 50, axis=0, mode="reflect")
        return raw / np.maximum(raw.std(axis=0), 1e-12) * sigma

    gt_xyz = xyz + smooth_noise(cfg.gt_noise_m, 3)
    gt_rpy = rpy + np.column_stack([np.zeros((len(tk), 2)), smooth_noise(np.radians(cfg.gt_noise_yaw_deg), 1)])
    utime = session_start_utime(date, cfg) + np.rint(tk * 1e6).astype(np.int64)
    written = np.arange(0, len(tk), cfg.scan_stride)
    if cfg.max_scans:
        written = written[: cfg.max_scans]
    return Route(utime, xyz, rpy, gt_xyz, gt_rpy, written, pieces)
