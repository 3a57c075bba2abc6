"""Pole extraction from a local map (a few consecutive scans in W), in the spirit of Polex.

Polex (Schaefer et al., ECMR 2019) marks a voxel column as a pole where an occupied core is
surrounded by a free ring over a vertical run. This extractor keeps that idea and changes
what made Polex slow, biased or blind to thin, distant poles:

1. Ground: the lowest return per `ground_cell` cell gives the terrain height, so heights are
   above the local ground, not above the sensor.
2. Cores: returns between `band_low` and `band_high` above the ground are rasterised on a
   2-D grid (`voxel`); 8-connected components of occupied cells no wider than
   `max_core_width` are pole candidates. Collapsing the band makes a sparse, distant pole
   (one return per laser ring, rings 0.7 m apart at 30 m) as visible as a dense, close one.
3. Free ring: no (or almost no) occupied cell in the square ring `free_ring` wide around
   the core's bounding box, in the same band (summed-area table: O(1) per candidate).
   Walls, building corners, bushes and cars fail here.
4. Vertical evidence: the core must span at least `min_run` within the band, reach
   `min_height` above the ground (pedestrians do not), and must not sit under a canopy:
   cells whose lowest return is `canopy_low` or more above the ground overhang open ground;
   a core with more than `max_crown_cells` of them in the annulus `canopy_inner`..
   `canopy_ring`, or in more than `max_canopy_sectors` of `canopy_sectors` azimuth sectors,
   is `canopied` (a crown surrounds its trunk; a lamp arm, lamp head or cross-arm is a thin
   line on one side). One sparse, distant view of a crown is ambiguous, so the stage
   decides over all local maps of a session: a pole whose maps are mostly canopied is a
   tree (`spl.stages.detect.reject_canopied`).
5. Centre and radius without Polex's width bias, from the returns below `fit_high` (sign
   plates and boxes hang higher and would widen the section): each return is on the visible
   surface of the pole. With u the horizontal unit ray from the return's own sensor position and l its
   lateral offset from the sensor-centre line, a return at lateral offset l lies
   sqrt(r^2 - l^2) in front of the centre; returns of a circle seen from afar have lateral
   offsets uniform on [-r, r], so r = sqrt(3) * std(l). Two fixed-point iterations of both,
   batched over all candidates with `np.bincount`.

Everything is vectorised over points and candidates; nothing loops over points in Python.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy import ndimage

from spl.config import DetectConfig

DETECTION_COLUMNS = ["x", "y", "z_min", "z_max", "radius", "n_points", "score", "canopied"]


def heights_above_ground(points: np.ndarray, origin: np.ndarray, shape: tuple[int, int], cell: float) -> np.ndarray:
    """(N,) each return's height above the lowest return of its ground cell (the terrain's height there).

    Every return's own cell holds a return, so no empty cell is ever read: none is filled."""
    ij = np.floor((points[:, :2] - origin) / cell).astype(np.int64)
    flat = ij[:, 0] * shape[1] + ij[:, 1]
    low = np.full(shape[0] * shape[1], np.inf)
    np.minimum.at(low, flat, points[:, 2])
    return points[:, 2] - low[flat]


def grid_cells(
    points: np.ndarray, used: np.ndarray, origin: np.ndarray, n: int, p: DetectConfig, whole: bool = False
) -> tuple[np.ndarray, tuple[int, int]]:
    """(each point's cell of the core grid, the grid's shape): the map's n x n `voxel` grid from
    `origin`, cut to the cells about the `used` points' cells.

    A scan cut to a sector (07's sweep) fills a few per cent of a local map's grid. Every test
    below reads the used points' cells, the boxes and free rings about their components (empty
    beyond them) and the canopy annulus about a core; the margin holds that annulus, so where the
    grid is cut it gives the same result as the whole grid (where the whole grid ends, it ends too);
    `whole`: the whole grid (tests)."""
    cell = np.floor((points[:, :2] - origin) / p.voxel).astype(np.int64)
    margin = (
        int(np.ceil(p.canopy_ring / p.voxel)) + int(round(p.ring_gap / p.voxel)) + int(round(p.free_ring / p.voxel)) + 2
    )
    low = np.zeros(2, np.int64) if whole else np.maximum(cell[used].min(axis=0) - margin, 0)
    low -= low % 2  # even: a core's centre, a half cell at times, rounds half to even as on the whole grid
    high = np.full(2, n) if whole else np.minimum(cell[used].max(axis=0) + margin + 1, n)
    return cell - low, (int(high[0] - low[0]), int(high[1] - low[1]))


def _box_sums(table: np.ndarray, r0: np.ndarray, c0: np.ndarray, r1: np.ndarray, c1: np.ndarray) -> np.ndarray:
    """Sum of grid[r0:r1, c0:c1] from a summed-area table padded with a zero row/column."""
    h, w = table.shape[0] - 1, table.shape[1] - 1
    r0, r1 = np.clip(r0, 0, h), np.clip(r1, 0, h)
    c0, c1 = np.clip(c0, 0, w), np.clip(c1, 0, w)
    return table[r1, c1] - table[r0, c1] - table[r1, c0] + table[r0, c0]


def _summed_area(grid: np.ndarray) -> np.ndarray:
    """Summed-area table of a boolean grid, padded with a zero row and column.

    int32 (a 661 x 661 grid holds at most 436,921) and cumulated in place: half the time of
    int64 temporaries, and the grid is rebuilt for every local map."""
    table = np.zeros((grid.shape[0] + 1, grid.shape[1] + 1), dtype=np.int32)
    np.cumsum(grid, axis=0, dtype=np.int32, out=table[1:, 1:])
    np.cumsum(table[1:, 1:], axis=1, out=table[1:, 1:])
    return table


class _Cores(NamedTuple):
    """Step 2: the band's 8-connected components on the core grid, with their bounding boxes."""

    vij: np.ndarray  # (N, 2) each return's cell
    rows: int
    cols: int
    labels: np.ndarray  # (rows, cols) component of each cell, 0: none
    overhang: np.ndarray  # (rows, cols) cells whose lowest return above the band's floor is canopy_low up
    r0: np.ndarray
    r1: np.ndarray
    c0: np.ndarray
    c1: np.ndarray
    band: np.ndarray  # (rows, cols) cells with a return in the band


class _Isolation(NamedTuple):
    """Steps 3-4 per component: kept (narrow, free ring), its ring's occupied cells, its canopy."""

    keep: np.ndarray
    ring_cells: np.ndarray
    sectors: np.ndarray
    crown_cells: np.ndarray
    canopied: np.ndarray
    canopy: np.ndarray


class _CoreReturns(NamedTuple):
    """The returns on each kept core (inside its footprint, band to canopy_high) and their spans."""

    cand: np.ndarray  # each such return's kept core, 0..m-1
    pts: np.ndarray
    sens: np.ndarray
    h: np.ndarray
    banded: np.ndarray
    n_band: np.ndarray
    run: np.ndarray  # height span of the band's returns per core
    top: np.ndarray
    z_lo: np.ndarray
    z_hi: np.ndarray


def extract_poles(
    points: np.ndarray, sensors: np.ndarray, centre: np.ndarray, p: DetectConfig
) -> dict[str, np.ndarray]:
    """Poles in one local map.

    points: (N, 3) returns in W; sensors: (N, 2) horizontal sensor position of each return's
    scan; centre: (2,) the map's reference sensor position (returns beyond `max_range` of it
    are ignored). Returns a dict of equal-length arrays, one entry per pole, with
    DETECTION_COLUMNS (z in W; radius in m; score in [0, 1]). The steps are the module's 1-5.
    """
    dtypes = {"n_points": np.int64, "canopied": bool}
    empty = {k: np.zeros(0, dtype=dtypes.get(k, np.float64)) for k in DETECTION_COLUMNS}
    if len(points) == 0:
        return empty
    near = np.hypot(points[:, 0] - centre[0], points[:, 1] - centre[1]) <= p.max_range + p.canopy_ring
    points, sensors = points[near], sensors[near]
    if len(points) == 0:
        return empty
    extent = p.max_range + p.canopy_ring + p.ground_cell
    origin = np.asarray(centre, dtype=np.float64) - extent
    n_ground = int(np.ceil(2 * extent / p.ground_cell)) + 1
    height = heights_above_ground(points, origin, (n_ground, n_ground), p.ground_cell)
    cores = _band_cores(points, height, origin, extent, p)
    if cores is None:
        return empty
    isolation = _isolation(cores, p)
    if not isolation.keep.any():
        return empty
    on_core = _core_returns(cores, isolation.keep, points, sensors, height, p)
    ok = (on_core.n_band >= p.min_points) & (on_core.run >= p.min_run) & (on_core.top >= p.min_height)
    if not ok.any():
        return empty
    return _fitted_and_scored(on_core, isolation, ok, centre, p)


def _band_cores(points: np.ndarray, height: np.ndarray, origin: np.ndarray, extent: float, p: DetectConfig):
    """Step 2: the band rasterised on the core grid, its components and the overhanging cells
    (None: no return in the band or above it, or no component)."""
    in_band = (height >= p.band_low) & (height <= p.band_high)
    above = (height >= p.band_low) & (height <= p.canopy_high)
    if not (in_band | above).any():
        return None
    n = int(np.ceil(2 * extent / p.voxel)) + 1
    vij, (rows, cols) = grid_cells(points, in_band | above, origin, n, p)
    flat = vij[:, 0] * cols + vij[:, 1]
    band = np.bincount(flat[in_band], minlength=rows * cols).reshape(rows, cols) > 0
    # Lowest return above the band's floor per cell: a cell whose lowest return is at least
    # canopy_low up overhangs open ground (a crown, an arm), unlike a wall, car or bush.
    lowest = np.full(rows * cols, np.inf)
    np.minimum.at(lowest, flat[above], height[above])
    overhang = (lowest >= p.canopy_low).reshape(rows, cols) & np.isfinite(lowest).reshape(rows, cols)

    labels, n_components = ndimage.label(band, structure=np.ones((3, 3), dtype=bool))
    if n_components == 0:
        return None
    boxes = ndimage.find_objects(labels)
    r0 = np.array([b[0].start for b in boxes])
    r1 = np.array([b[0].stop for b in boxes])
    c0 = np.array([b[1].start for b in boxes])
    c1 = np.array([b[1].stop for b in boxes])
    return _Cores(vij, rows, cols, labels, overhang, r0, r1, c0, c1, band)


def _isolation(cores: _Cores, p: DetectConfig) -> _Isolation:
    """Steps 3-4: narrow cores with a free ring about their box, and each one's canopy evidence."""
    r0, r1, c0, c1 = cores.r0, cores.r1, cores.c0, cores.c1
    n_components = len(r0)
    width = np.maximum(r1 - r0, c1 - c0) * p.voxel
    # Free ring around the core's bounding box (summed-area table: O(1) per candidate).
    band_sat = _summed_area(cores.band)
    gap, ring = int(round(p.ring_gap / p.voxel)), int(round(p.free_ring / p.voxel))
    inner = _box_sums(band_sat, r0 - gap, c0 - gap, r1 + gap, c1 + gap)
    outer = _box_sums(band_sat, r0 - gap - ring, c0 - gap - ring, r1 + gap + ring, c1 + gap + ring)
    ring_cells = outer - inner
    keep = (width <= p.max_core_width) & (ring_cells <= p.max_ring_cells)
    # Canopy: overhanging cells in an annulus about the core, counted by azimuth sector. A
    # tree crown surrounds its trunk; a lamp arm or a cross-arm occupies a few sectors.
    sectors = np.zeros(n_components, dtype=np.int64)
    crown_cells = np.zeros(n_components, dtype=np.int64)
    sectors[keep], crown_cells[keep] = canopy_sectors(
        cores.overhang,
        (r0[keep] + r1[keep] - 1) / 2,
        (c0[keep] + c1[keep] - 1) / 2,
        p.canopy_inner / p.voxel,
        p.canopy_ring / p.voxel,
        p.canopy_sectors,
    )
    # Canopy evidence is kept, not acted on: one sparse view of a crown is ambiguous, so the
    # stage decides per pole over all its local maps (see spl.stages.detect.reject_canopied).
    canopied = (sectors > p.max_canopy_sectors) | (crown_cells > p.max_crown_cells)
    canopy = np.minimum(
        np.maximum(sectors / max(p.max_canopy_sectors, 1), crown_cells / max(p.max_crown_cells, 1)), 1.0
    )
    return _Isolation(keep, ring_cells, sectors, crown_cells, canopied, canopy)


def _core_returns(
    cores: _Cores, keep: np.ndarray, points: np.ndarray, sensors: np.ndarray, height: np.ndarray, p: DetectConfig
) -> _CoreReturns:
    """Returns on each kept core: inside its footprint, from the band up to canopy_high; their
    counts and height spans per core."""
    vij, rows, cols = cores.vij, cores.rows, cores.cols
    n_components = len(cores.r0)
    comp_id = np.arange(1, n_components + 1)
    on_grid = (vij[:, 0] >= 0) & (vij[:, 0] < rows) & (vij[:, 1] >= 0) & (vij[:, 1] < cols)
    point_label = np.where(on_grid, cores.labels[np.clip(vij[:, 0], 0, rows - 1), np.clip(vij[:, 1], 0, cols - 1)], 0)
    remap = np.zeros(n_components + 1, dtype=np.int64)
    remap[comp_id[keep]] = np.arange(1, keep.sum() + 1)
    cand = remap[point_label]
    on_core = (cand > 0) & (height >= p.band_low) & (height <= p.canopy_high)
    cand, pts, sens, h = cand[on_core] - 1, points[on_core], sensors[on_core], height[on_core]
    banded = h <= p.band_high
    m = int(keep.sum())
    n_band = np.bincount(cand[banded], minlength=m)
    h_lo = np.full(m, np.inf)
    h_hi = np.full(m, -np.inf)
    np.minimum.at(h_lo, cand[banded], h[banded])
    np.maximum.at(h_hi, cand[banded], h[banded])
    top = np.full(m, -np.inf)
    np.maximum.at(top, cand, h)
    z_lo = np.full(m, np.inf)
    z_hi = np.full(m, -np.inf)
    np.minimum.at(z_lo, cand, pts[:, 2])
    np.maximum.at(z_hi, cand, pts[:, 2])
    return _CoreReturns(cand, pts, sens, h, banded, n_band, h_hi - h_lo, top, z_lo, z_hi)


def _fitted_and_scored(
    on_core: _CoreReturns, isolation: _Isolation, ok: np.ndarray, centre: np.ndarray, p: DetectConfig
) -> dict[str, np.ndarray]:
    """Step 5 for the cores that passed (`ok`), each one's score, and those inside `max_range`
    that score at least `score_threshold`."""
    cand, pts, sens, h, banded = on_core.cand, on_core.pts, on_core.sens, on_core.h, on_core.banded
    keep = isolation.keep
    m = len(on_core.n_band)
    # Centre and radius from the lower band: attachments (sign plates, boxes) hang higher and
    # would widen the cross-section. A core with too few low returns uses its whole band.
    low = h <= p.fit_high
    low_count = np.bincount(cand[low & banded], minlength=m)
    use_low = low_count >= 2
    sel = ok[cand] & banded & (low | ~use_low[cand])
    idx = np.cumsum(ok) - 1
    k = idx[cand[sel]]
    cx, cy, radius = fit_centre_radius(pts[sel, :2], sens[sel], k, int(ok.sum()), p.radius_min, p.radius_max)
    inside = np.hypot(cx - centre[0], cy - centre[1]) <= p.max_range
    run_ok, ring_ok = on_core.run[ok], isolation.ring_cells[keep][ok]
    canopy_ok = isolation.canopy[keep][ok]
    # Score in [0, 1]: a tall run of returns with a clean ring and no canopy scores 1.
    score = (
        np.clip(run_ok / (p.band_high - p.band_low), 0, 1)
        * np.clip(on_core.n_band[ok] / 10.0, 0.3, 1.0)
        * (1.0 - 0.5 * ring_ok / max(p.max_ring_cells, 1))
        * (1.0 - 0.5 * canopy_ok)
    )
    out = {
        "x": cx,
        "y": cy,
        "z_min": on_core.z_lo[ok],
        "z_max": on_core.z_hi[ok],
        "radius": radius,
        "n_points": np.bincount(cand[ok[cand]], minlength=m)[ok].astype(np.int64),
        "score": score,
        # Diagnostics (not part of detections.parquet): the evidence behind each pole.
        "canopied": isolation.canopied[keep][ok],
        "run": run_ok,
        "top": on_core.top[ok],
        "ring_cells": ring_ok,
        "canopy_sectors": isolation.sectors[keep][ok],
        "crown_cells": isolation.crown_cells[keep][ok],
    }
    final = inside & (score >= p.score_threshold)
    return {key: value[final] for key, value in out.items()}


def canopy_sectors(
    grid: np.ndarray, rows: np.ndarray, cols: np.ndarray, r_in: float, r_out: float, n_sectors: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per centre: azimuth sectors (of n_sectors) holding an occupied cell r_in..r_out cells
    away, and the number of such cells."""
    span = int(np.ceil(r_out))
    dr, dc = np.mgrid[-span : span + 1, -span : span + 1]
    dist = np.hypot(dr, dc)
    ring = (dist >= r_in) & (dist <= r_out)
    dr, dc = dr[ring], dc[ring]
    sector = ((np.arctan2(dc, dr) + np.pi) / (2 * np.pi) * n_sectors).astype(np.int64) % n_sectors
    rr = np.clip(np.rint(rows).astype(np.int64)[:, None] + dr, 0, grid.shape[0] - 1)
    cc = np.clip(np.rint(cols).astype(np.int64)[:, None] + dc, 0, grid.shape[1] - 1)
    hit = grid[rr, cc]  # (n_candidates, n_offsets)
    occupied = np.zeros((len(rows), n_sectors), dtype=bool)
    cand, off = np.nonzero(hit)
    occupied[cand, sector[off]] = True
    return occupied.sum(axis=1), hit.sum(axis=1)


def fit_centre_radius(
    xy: np.ndarray,
    sensors: np.ndarray,
    group: np.ndarray,
    n_groups: int,
    r_min: float,
    r_max: float,
    iterations: int = 3,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Batched centre and radius of `n_groups` pole cross-sections from surface returns.

    xy: (M, 2) returns; sensors: (M, 2) their sensor positions; group: (M,) 0..n_groups-1.
    """
    count = np.maximum(np.bincount(group, minlength=n_groups), 1)
    cx = np.bincount(group, xy[:, 0], n_groups) / count
    cy = np.bincount(group, xy[:, 1], n_groups) / count
    radius = np.full(n_groups, r_min)
    for _ in range(iterations):
        # Sensor-to-centre direction of each return, and its lateral offset from that line.
        dx, dy = cx[group] - sensors[:, 0], cy[group] - sensors[:, 1]
        norm = np.maximum(np.hypot(dx, dy), 1e-9)
        ux, uy = dx / norm, dy / norm
        rx, ry = xy[:, 0] - cx[group], xy[:, 1] - cy[group]
        lateral = rx * -uy + ry * ux
        mean_l = np.bincount(group, lateral, n_groups) / count
        var_l = np.bincount(group, lateral**2, n_groups) / count - mean_l**2
        radius = np.clip(np.sqrt(3.0 * np.maximum(var_l, 0.0)), r_min, r_max)
        depth = np.sqrt(np.maximum(radius[group] ** 2 - lateral**2, 0.0))
        cx = np.bincount(group, xy[:, 0] + ux * depth, n_groups) / count
        cy = np.bincount(group, xy[:, 1] + uy * depth, n_groups) / count
    return cx, cy, radius
