"""Fit the twin's lost ground (`twin.ground_loss_share`, `twin.ground_loss_patch_m`) to the real scan.

    .venv/bin/python scripts/fit_ground_loss.py OUT.csv [--profile seasons] [--scans 24]

The real NCLT scan of 2012-01-15 (spl/data/nclt_sample) loses whole stretches of ground in its
lowest lasers; a smooth return probability cannot. For every (share, patch size) of a
grid, the profile's twin session of that date is meshed with that lost ground and `--scans` evenly
spaced scans of its route are cast exactly as `spl synth` casts them (same caster, same random
streams); the fit is the grid point whose median scan is nearest the real scan in the lowest
lasers' stretches of azimuth (full, empty and partial shares, and their mean return share; L1).
Only the real scan's statistics enter: never a recall. Writes every grid point's statistics to
OUT.csv and prints the table and the fit.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import time

import numpy as np
import pandas as pd

from spl.config import load_config
from spl.datasets import fidelity
from spl.datasets.fidelity import REAL_DATE, REAL_SCAN
from spl.datasets.nclt import ScanPoints, read_scan
from spl.twin.sensor_model import Caster
from spl.twin.writer import _scan_rng, world_and_routes

SHARES = (0.0, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4)
PATCHES_M = (0.5, 1.0, 2.0, 4.0)
FITTED = ("full ground stretches", "empty ground stretches", "partial ground stretches", "mean stretch share")
SHOWN = FITTED + tuple(s for s in fidelity.STATISTICS if s not in FITTED)  # the whole scorecard beside the fit


def statistics(points: ScanPoints) -> dict[str, float]:
    return {**fidelity.scan_statistics(points), "mean stretch share": float(fidelity.ground_stretches(points).mean())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out")
    parser.add_argument("--profile", default="seasons")
    parser.add_argument("--scans", type=int, default=24)
    args = parser.parse_args()
    config = load_config(args.profile)
    if REAL_DATE not in config.data.sessions:
        raise SystemExit(f"profile {args.profile} has no {REAL_DATE} session, the real scan's")
    k = config.data.sessions.index(REAL_DATE)
    t0 = time.perf_counter()
    world, routes = world_and_routes(config.twin, config.data.sessions, config.seed)
    route = routes[k]
    picks = route.written[np.unique(np.linspace(0, len(route.written) - 1, args.scans).astype(int))]
    print(f"world {time.perf_counter() - t0:.0f} s; {len(picks)} scans of {REAL_DATE}", flush=True)
    real = statistics(read_scan(REAL_SCAN))
    rows = [{"share": np.nan, "patch_m": np.nan, "scans": 1, **{s: real[s] for s in SHOWN}, "cost": 0.0}]
    grid = [(0.0, PATCHES_M[0])] + list(itertools.product([s for s in SHARES if s > 0], PATCHES_M))
    for share, patch in grid:
        world.cfg = dataclasses.replace(config.twin, ground_loss_share=[share], ground_loss_patch_m=patch)
        caster = Caster(world.scene(k), world.cfg)
        scans = []
        for i in picks:
            cast = caster.scan(route.xyz_w[i], route.rpy_w[i], _scan_rng(config.seed, k, int(i)))
            scans.append(statistics(ScanPoints(cast["xyz"].astype(np.float32), cast["intensity"], cast["laser"])))
        median = {s: float(np.median([scan[s] for scan in scans])) for s in SHOWN}
        cost = sum(abs(median[s] - real[s]) for s in FITTED)
        rows.append({"share": share, "patch_m": patch, "scans": len(scans), **median, "cost": cost})
        print(f"share {share:.2f} patch {patch:.1f} m: cost {cost:.3f} ({time.perf_counter() - t0:.0f} s)", flush=True)
    table = pd.DataFrame(rows)
    table.to_csv(args.out, index=False)
    print(table[["share", "patch_m", *FITTED, "cost"]].round(3).to_string(index=False))
    best = table.iloc[1:].sort_values("cost").iloc[0]
    share, patch = best["share"], best["patch_m"]
    print(f"fit: twin.ground_loss_share {share:g}, twin.ground_loss_patch_m {patch:g} (cost {best['cost']:.3f})")


if __name__ == "__main__":
    main()
