"""Throughput of the twin: Open3D's raw ray casting against the whole scan model, same scene, same poses.

    python benchmarks/bench_synth.py [--profile quick|paper] [--scans 200] [--stride N] [--write]

Builds the profile's world (session 0), takes `--scans` consecutive written scans from the
middle of the route (`--stride 1`: a 10 Hz stretch; default: the profile's `twin.scan_stride`)
and times, in this process with one thread as one `spl synth` worker runs (Open3D and BLAS
limited to one thread; `spl synth` runs `workers` of them): the raw casts of the scan pattern at those poses,
the scan model (`Caster.scan`: casts, foliage, noise, dropout, intensity, labels) and, with
`--write`, the encoding and atomic writing of the scan and label files as `spl synth` does.
The ratio scan model / raw cast is what the numpy post-processing costs on top of Open3D's
RaycastingScene; the world's build time is printed apart (it is paid once per twin).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import open3d as o3d
from _profile import print_shares, step_shares

from spl.compute.parallel import one_thread_per_worker
from spl.config import twin_profile
from spl.geometry import sensor
from spl.twin.route import build_route, select_path, session_pieces
from spl.twin.sensor_model import Caster
from spl.twin.world import build_world, load_path, load_poles
from spl.twin.writer import _scan_rng, _write_scan_files

SESSION = "2012-05-26"
#: The steps of one written scan, as (label, function name in the profile).
STEPS = [
    ("scan model (Caster.scan), all of it", "scan"),
    ("  Open3D casts (first hits and leaf gaps)", "_cast"),
    ("  leaf gaps: recasts through crowns", "_through_foliage"),
    ("encode + write scan and label files", "_write_scan_files"),
    ("  encode_scan", "encode_scan"),
]


def middle_stretch(written: np.ndarray, n: int) -> np.ndarray:
    """`n` consecutive entries from the middle of `written` (all of it if shorter)."""
    start = max(0, (len(written) - n) // 2)
    return written[start : start + n]


def raw_rays(caster: Caster, xyz: np.ndarray, rpy: np.ndarray) -> np.ndarray:
    """The scan pattern's rays at one body pose, as `Caster.scan` builds them."""
    from spl.geometry import frames

    m = frames.body_to_world_matrix(xyz, rpy)
    rays = np.empty((len(caster.pattern.dirs_body), 6), np.float32)
    rays[:, :3] = m[:3, :3] @ sensor.SENSOR_ORIGIN_BODY + m[:3, 3]
    rays[:, 3:] = caster.pattern.dirs_body @ m[:3, :3].T
    return rays


def main(profile: str = "quick", n_scans: int = 200, stride: int = 0, write: bool = False) -> dict:
    cfg = twin_profile(profile)
    if stride:
        cfg = type(cfg)(**{**cfg.to_dict(), "scan_stride": stride, "max_scans": 0})
    t0 = time.perf_counter()
    path = select_path(load_path(), cfg)
    pieces = [session_pieces(path, cfg, 0)]
    world = build_world(cfg, [SESSION], 0, [np.vstack(pieces[0])], load_poles(), path[0])
    route = build_route(pieces[0], world.terrain, cfg, SESSION, 0, 0)
    t_world = time.perf_counter() - t0
    t0 = time.perf_counter()
    arrays = world.scene(0)
    caster = Caster(arrays, cfg, nthreads=1)
    t_scene = time.perf_counter() - t0
    idx = middle_stretch(route.written, n_scans)
    n_scans = len(idx)
    rays = [raw_rays(caster, route.xyz_w[i], route.rpy_w[i]) for i in idx]
    t0 = time.perf_counter()
    for r in rays:
        caster.scene.cast_rays(o3d.core.Tensor(r), nthreads=1)
    t_cast = time.perf_counter() - t0
    n_rays = sum(len(r) for r in rays)

    def cast_all(folder: Path) -> int:
        n_points = 0
        for i in idx:
            out = caster.scan(route.xyz_w[i], route.rpy_w[i], _scan_rng(0, 0, int(i)))
            n_points += len(out["xyz"])
            if write:
                _write_scan_files(folder / f"{i}.bin", folder / f"{i}.npy", out)
        return n_points

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        n_points = cast_all(Path(tmp))
        t_scan = time.perf_counter() - t0
        shares = step_shares(lambda: cast_all(Path(tmp)), STEPS)
    result = {
        "profile": profile,
        "scan_stride": cfg.scan_stride,
        "triangles": int(len(arrays["triangles"])),
        "world_s": round(t_world, 2),
        "scene_and_bvh_s": round(t_scene, 2),
        "scans": n_scans,
        "raw_cast_scans_per_s": round(n_scans / t_cast, 1),
        "scans_per_s" + ("_written" if write else ""): round(n_scans / t_scan, 1),
        "points_per_scan": n_points // n_scans,
        "rays_per_scan": n_rays // n_scans,
        "scan_model_over_raw_cast_time": round(t_scan / t_cast, 2),
        "load_average": round(os.getloadavg()[0], 1),
    }
    print(result)
    print_shares(shares, "share of the scan-model time (profiled, the same scans again):")
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="quick", choices=["quick", "paper"], help="twin profile (default quick)")
    parser.add_argument("--scans", type=int, default=200, help="consecutive scans from the route's middle (200)")
    parser.add_argument("--stride", type=int, default=0, help="twin.scan_stride (default: the profile's)")
    parser.add_argument("--write", action="store_true", help="also encode and write the files, as spl synth")
    args = parser.parse_args()
    one_thread_per_worker()
    main(args.profile, args.scans, args.stride, args.write)
