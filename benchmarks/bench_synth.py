"""Throughput of the twin's ray caster: rays/s of Open3D alone and scans/s of the whole scan model.

Run: python benchmarks/bench_synth.py [n_scans]. Uses the quick profile's world (session 0).
The ratio scan model / raw cast shows what the numpy post-processing (noise, dropout,
intensity, labels) costs on top of Open3D's RaycastingScene.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import open3d as o3d

from spl.config import twin_profile
from spl.twin.route import build_route, select_path, session_pieces
from spl.twin.sensor_model import Caster
from spl.twin.world import build_world, load_path, load_poles


def main(n_scans: int = 50) -> dict:
    cfg = twin_profile("quick")
    t0 = time.perf_counter()
    path = select_path(load_path(), cfg)
    pieces = [session_pieces(path, cfg, 0)]
    world = build_world(cfg, ["2012-05-26"], 0, [np.vstack(pieces[0])], load_poles(), path[0])
    route = build_route(pieces[0], world.terrain, cfg, "2012-05-26", 0, 0)
    arrays = world.scene(0)
    caster = Caster(arrays, cfg)
    t_world = time.perf_counter() - t0
    idx = route.written[np.linspace(0, len(route.written) - 1, n_scans).astype(int)]
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    n_rays = n_points = 0
    for i in idx:
        out = caster.scan(route.xyz_w[i], route.rpy_w[i], rng)
        n_rays += out["n_rays"]
        n_points += len(out["xyz"])
    t_scan = time.perf_counter() - t0
    rays = np.zeros((n_rays // n_scans, 6), np.float32)
    rays[:, 3:] = caster.pattern.dirs_body
    rays[:, :3] = route.xyz_w[idx[0]] + [0, 0, 1.03]
    t0 = time.perf_counter()
    for _ in range(n_scans):
        caster.scene.cast_rays(o3d.core.Tensor(rays))
    t_cast = time.perf_counter() - t0
    result = {
        "triangles": int(len(arrays["triangles"])),
        "world_s": round(t_world, 2),
        "raw_cast_rays_per_s": round(n_rays / t_cast),
        "scan_model_rays_per_s": round(n_rays / t_scan),
        "scans_per_s": round(n_scans / t_scan, 2),
        "points_per_scan": n_points // n_scans,
        "scan_model_over_raw_cast_time": round(t_scan / t_cast, 2),
    }
    print(result)
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("n_scans", type=int, nargs="?", default=50, help="scans to cast (default 50)")
    main(parser.parse_args().n_scans)
