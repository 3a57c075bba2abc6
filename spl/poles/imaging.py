"""Pole-Images of many poles from one point cloud: pure, vectorised functions.

A Pole-Image (Xie & Tanaka, arXiv 2510.17237) expresses the points around a pole's centre in
pole-centric cylindrical coordinates (r, theta, z) and projects them onto a rows x cols grey
image in the layout of LiDAR Iris (Wang et al., IROS 2020): row = radial bin (row 0 at the
pole's axis), column = azimuth bin. What a pixel holds is the `encoding`:

- `max_height`: the highest point of the cell, h = z - ground in [0, z_max] -> 1 + round(254 h / z_max)
  (so 1..255; higher points saturate at 255); 0 = no point in the cell.
- `iris`: LiDAR Iris's 8-bit code: bit k set when some point lies in height slice k, the
  slices being [k, k+1) * z_max / 8 above the ground (1 m slices for z_max = 8 m; points
  above z_max go to slice 7, as LiDAR Iris clamps). 0 = empty.
- `count`: 1 + round(254 log(n) / log(count_max)) for n points in the cell, clipped to 255.

Choices the source leaves open, and the ones taken here:

- Geometry: row = floor(r / radius * rows) for r < radius (strictly; 3.75 cm rows for 3 m /
  80), column = floor(theta / 360 deg * cols) mod cols, theta counter-clockwise about W's z
  axis from the reference direction (column c covers [c, c+1) degrees; LiDAR Iris centres its
  columns on whole degrees instead, a half-column shift of no consequence).
- theta reference (`theta_ref`): `world` (from +x of W) keeps two sessions' images of one pole
  aligned when poses are good; `sensor` (theta = 0 towards the sensor, i.e. from the direction
  `bearing + pi`) makes images independent of the heading, for data without good poses.
- The pole's own points are included: they fill the first rows (a 0.1 m pole is rows 0-2) and
  carry its height and radius, which the source calls part of the pole's signature.
- Ground level: an input here (one value per pole); the stage estimates it (see `spl.stages.pole_image`).
  Points more than `below_ground` under it are ignored (noise, multipath, a wrong estimate's
  far side); points between it and `below_ground` under it count as height 0, so the ground
  ring around the pole is not halved by range noise.
- Points are in one frame with z up (W); all scans' points are used as they are, without
  accumulating several scans (an observation is one scan, which is what makes it sparse).

Everything is vectorised over all points and all poles of a cloud: a cell-sorted neighbour
search, then one `np.maximum.at` / `np.bitwise_or.at` / `np.bincount` over flat pixel indices.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from spl.config import PoleImageConfig

IRIS_SLICES = 8  # LiDAR Iris: one bit per height slice of a uint8
SPLIT = 2  # neighbour search: cells of radius / SPLIT
TWO_PI = 2.0 * np.pi


class PoleImageBatch(NamedTuple):
    """Images of K poles and what went into them."""

    images: np.ndarray  # (K, rows, cols) uint8
    points_used: np.ndarray  # (K,) int64: points that landed in the image
    occupied_cells: np.ndarray  # (K,) int64: non-zero pixels


def _checked(name: str, values, shape: tuple[int | None, ...]) -> np.ndarray:
    """`values` as float64 of `shape` (None = any length), finite, else a ValueError saying where."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        want = " x ".join("N" if s is None else str(s) for s in shape)
        raise ValueError(f"{name} must have shape ({want}), got {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        row = int(np.argwhere(bad)[0][0])
        raise ValueError(f"{name} contains NaN or inf (first at row {row}: {arr[row]}); expected finite coordinates")
    return arr


def neighbours(xy: np.ndarray, centres: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """(centre index, point index) of every point strictly within `radius` of each centre."""
    empty = np.zeros(0, np.int64)
    if len(xy) == 0 or len(centres) == 0:
        return empty, empty
    # Cells of a bit more than radius / SPLIT: a disc then spans at most 2 SPLIT + 1 cells a side
    # even after rounding, and its (2 SPLIT + 1)^2 window holds 30 % fewer candidates than the
    # 3 x 3 window of radius-sized cells (cells are at least 1/1024 of the centres' extent, so
    # a tiny radius cannot ask for a huge grid).
    cell, reach = radius * (1.0 + 1e-6) / SPLIT, SPLIT
    if (capped := float(np.ptp(centres, axis=0).max()) / 1024) > cell:
        cell, reach = capped, int(np.ceil(radius * (1.0 + 1e-6) / capped))
    lo = centres.min(axis=0) - reach * cell
    nrow = int((centres[:, 0].max() + reach * cell - lo[0]) // cell) + 2 * reach + 1  # centre cells are
    ncol = int((centres[:, 1].max() + reach * cell - lo[1]) // cell) + 2 * reach + 1  # reach..n-reach-2
    qi = np.floor((xy[:, 0] - lo[0]) * (1.0 / cell))
    qj = np.floor((xy[:, 1] - lo[1]) * (1.0 / cell))
    inside = np.flatnonzero((qi >= 0) & (qi < nrow) & (qj >= 0) & (qj < ncol))
    key = qi[inside].astype(np.int64) * ncol + qj[inside].astype(np.int64)
    cij = ((centres - lo) // cell).astype(np.int64)
    d = np.arange(-reach, reach + 1)
    window = len(d) ** 2
    near = ((cij[:, 0, None, None] + d[:, None]) * ncol + (cij[:, 1, None, None] + d[None, :])).reshape(
        len(centres), window
    )
    # Only points in a cell next to some centre are sorted (poles are sparse in a scan); the
    # small key range lets a stable sort on 16-bit keys run as a radix sort.
    marked = np.zeros(nrow * ncol, dtype=bool)
    marked[near.ravel()] = True
    hit = marked[key]
    inside, key = inside[hit], key[hit].astype(np.uint16 if nrow * ncol <= 1 << 16 else np.int64)
    order = np.argsort(key, kind="stable")
    keys = key[order]
    start = np.searchsorted(keys, near, "left").ravel()
    lens = np.searchsorted(keys, near, "right").ravel() - start
    total = int(lens.sum())
    if total == 0:
        return empty, empty
    # Expand each (centre, cell) range of the sorted points: offsets 0..len-1 from its start.
    first = np.repeat(np.cumsum(lens) - lens, lens)
    pos = np.arange(total) - first + np.repeat(start, lens)
    cand_c = np.repeat(np.repeat(np.arange(len(centres)), window), lens)
    cand_p = inside[order[pos]]
    d2 = (xy[cand_p, 0] - centres[cand_c, 0]) ** 2 + (xy[cand_p, 1] - centres[cand_c, 1]) ** 2
    keep = d2 < radius * radius
    return cand_c[keep], cand_p[keep]


def lowest_points(points: np.ndarray, centres: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """(lowest z, number of points) within `radius` of each centre; NaN where there is none."""
    points = _checked("points", points, (None, 3))
    centres = _checked("centres", centres, (None, 2))
    obs, idx = neighbours(points[:, :2], centres, radius)
    low = np.full(len(centres), np.inf)
    np.minimum.at(low, obs, points[idx, 2])
    low[~np.isfinite(low)] = np.nan
    return low, np.bincount(obs, minlength=len(centres)).astype(np.int64)


def encode(flat: np.ndarray, height: np.ndarray, n_pixels: int, params: PoleImageConfig) -> np.ndarray:
    """(n_pixels,) uint8 pixel values from each point's flat pixel index and height above ground."""
    out = np.zeros(n_pixels, dtype=np.uint8)
    if params.encoding == "max_height":
        value = 1 + np.rint(np.minimum(height, params.z_max) * (254.0 / params.z_max)).astype(np.uint8)
        np.maximum.at(out, flat, value)
    elif params.encoding == "iris":
        slice_ = np.minimum((height * (IRIS_SLICES / params.z_max)).astype(np.int64), IRIS_SLICES - 1)
        np.bitwise_or.at(out, flat, np.left_shift(1, slice_).astype(np.uint8))
    elif params.encoding == "count":
        n = np.bincount(flat, minlength=n_pixels)
        hit = n > 0
        level = 1.0 + np.rint(254.0 * np.log(n[hit]) / np.log(params.count_max))
        out[hit] = np.minimum(level, 255).astype(np.uint8)
    else:
        raise ValueError(f"unknown encoding '{params.encoding}' (known: max_height, iris, count)")
    return out


def pole_images(points, centres, ground, theta0=None, params: PoleImageConfig | None = None) -> PoleImageBatch:
    """Pole-Images of K poles (centres (K, 2), ground levels (K,)) from one cloud of (N, 3) points in W.

    `theta0` (K,) is each image's reference direction (rad, counter-clockwise from +x of W);
    zero (the default) is `theta_ref: world`.
    """
    params = params or PoleImageConfig()
    points = _checked("points", points, (None, 3))
    centres = _checked("centres", centres, (None, 2))
    k = len(centres)
    ground = _checked("ground", ground, (k,))
    theta0 = np.zeros(k) if theta0 is None else _checked("theta0", theta0, (k,))
    rows, cols = params.rows, params.cols

    obs, idx = neighbours(points[:, :2], centres, params.radius)
    height = points[idx, 2] - ground[obs]
    keep = height >= -params.below_ground
    obs, idx, height = obs[keep], idx[keep], np.maximum(height[keep], 0.0)
    dx = points[idx, 0] - centres[obs, 0]
    dy = points[idx, 1] - centres[obs, 1]
    row = np.minimum((np.hypot(dx, dy) * (rows / params.radius)).astype(np.int64), rows - 1)
    col = np.floor((np.arctan2(dy, dx) - theta0[obs]) * (cols / TWO_PI)).astype(np.int64) % cols
    flat = (obs * rows + row) * cols + col

    images = encode(flat, height, k * rows * cols, params).reshape(k, rows, cols)
    return PoleImageBatch(
        images=images,
        points_used=np.bincount(obs, minlength=k).astype(np.int64),
        occupied_cells=np.count_nonzero(images.reshape(k, rows * cols), axis=1).astype(np.int64),
    )
