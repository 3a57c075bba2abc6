"""Polex (Schaefer et al., ECMR 2019), written here from its paper and its NCLT configuration.

The paper's SPL dataset is built with Polex, so `detect.method: polex` rebuilds it the way the
paper did. One local map (the scans of `detect.window_m` of travel) becomes poles in five steps:

1. The map: a grid of `polex_voxel` voxels, `map_side` square and `polex_height` high, centred
   (x, y) on the robot at the window's middle scan, aligned with its heading, its floor
   `polex_floor` below the robot's (ground-level) origin.
2. Hits and misses: every return's ray from its sensor origin is traversed through the grid
   (3-D voxel traversal, `trace_rays`): the voxel holding the return counts a hit, every voxel
   the ray passes before it a miss. Occupancy is the posterior probability that a voxel's
   reflectivity exceeds `polex_occupied` under a beta prior fitted by the method of moments
   to the reflectivities (hits / (hits + misses)) of the observed voxels (`occupancy`).
3. Poleness per layer (`layer_scores`): for every pole width a = 1..`polex_max_width` voxels,
   the mean occupancy of an a x a core minus the largest occupancy in the square ring of
   f voxels around it (f = `polex_free_length` in voxels, rounded half to even as numpy does:
   0.5 m / 0.2 m -> 2), mapped to [0, 1]; each cell takes the best window that contains it.
4. Poles (`detect`): a column's longest vertical run of layers scoring >= `polex_min_score`
   must reach `polex_min_height`; its mean score is the column's poleness. Local maxima of the
   poleness (within f cells) are pole seeds, refined by a mean shift weighted by poleness times
   a Gaussian of `polex_shift_sigma`; width and score are the run's averages over a (weighted
   by each width's score). Weaker poles closer than `polex_free_length` (edge to edge) to a
   stronger one are dropped.
5. The session map (scoring) keeps clusters seen in >= 3 local maps (`map_min_support`).

Where this differs from the published code (acschaefer/polex, poles.py and mapping.py):

- the mean shift iterates until a step is below 1 mm, as described; the published loop stops
  after one step (its "last centroid" is a view of the centroid it updates), so its centres
  can lie up to a few cm from these;
- the top of a run is interpolated on the falling edge (the original passes a decreasing
  sequence to `np.interp`, whose result is then undefined: it returns the run's top layer);
- a prior whose moments admit no beta distribution (no spread, or variance >= mean * (1 - mean))
  falls back to the uniform prior instead of NaN;
- the map's floor follows the robot's ground-level origin (Polex's is fixed at -0.5 m in its
  odometry frame's z) and its centre is the sensor's apex, not the body's origin (a few cm);
- core means come from a summed-area table, the published code's from a convolution: they
  agree to ~1e-13, so cells of exactly equal score (synthetic grids) may break ties the other way.

The traversal walks exactly the voxels whose interior a ray passes through, also from a
voxel's face, edge or corner (the map's centre lies on one: 15 m / 0.2 m = 75). Everything is
vectorised over rays, voxels and cells with numpy/scipy; sums, maxima and stable sorts give the
same result on every CPU (the study's digests are per platform, its results must not be).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage, special

from spl.config import DetectConfig

#: Rays traced per block: bounds the crossing arrays (~100 crossings per ray in a 30 m map) to ~200 MB.
RAY_BLOCK = 32768
#: A crossing's coordinate this close to a plane (in voxels) is taken as on it (float rounding).
SNAP = 1e-9


def trace_rays(starts: np.ndarray, ends: np.ndarray, shape: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Hits and misses (int64 grids of `shape`) of rays from `starts` to `ends`, (N, 3) in voxel
    units (voxel (i, j, k) spans [i, i+1) x [j, j+1) x [k, k+1)).

    A ray is clipped to the grid; the voxel holding its end (if inside) counts a hit, every other
    voxel it traverses a miss. No sort: each plane a ray crosses enters exactly one voxel, found
    from the crossing's position, so a ray's voxels are its start voxel plus one per crossing.
    """
    shape = tuple(int(s) for s in shape)
    n_cells = shape[0] * shape[1] * shape[2]
    hits = np.zeros(n_cells, dtype=np.int64)
    misses = np.zeros(n_cells, dtype=np.int64)
    starts, ends = np.asarray(starts, np.float64), np.asarray(ends, np.float64)
    for lo in range(0, len(starts), RAY_BLOCK):
        h, m = _trace_block(starts[lo : lo + RAY_BLOCK], ends[lo : lo + RAY_BLOCK], shape)
        hits += h
        misses += m
    return hits.reshape(shape), misses.reshape(shape)


def _trace_block(s: np.ndarray, e: np.ndarray, shape: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    n_cells = shape[0] * shape[1] * shape[2]
    dims = np.array(shape, dtype=np.float64)
    d = e - s
    end_inside = np.all((e >= 0) & (e < dims), axis=1)
    end_flat = np.where(end_inside, _flat(np.floor(e).astype(np.int64), shape), -1)
    hits = np.bincount(end_flat[end_inside], minlength=n_cells)
    # Slab clipping to [0, shape]: the parameter interval [t0, t1] of the segment inside the grid.
    with np.errstate(divide="ignore", invalid="ignore"):
        ta = np.where(d != 0, (0.0 - s) / d, -np.inf)
        tb = np.where(d != 0, (dims - s) / d, np.inf)
    inside_axis = (d != 0) | ((s >= 0) & (s < dims))  # a ray parallel to a slab must lie in it
    t0 = np.maximum(np.max(np.minimum(ta, tb), axis=1), 0.0)
    t1 = np.minimum(np.min(np.maximum(ta, tb), axis=1), 1.0)
    zero_length = np.all(d == 0, axis=1)
    ok = inside_axis.all(axis=1) & ((t0 < t1) | zero_length)  # touching an edge or a corner: no voxel
    s, d, t0, t1, end_flat = s[ok], d[ok], t0[ok], t1[ok], end_flat[ok]
    cs, ce = s + t0[:, None] * d, s + t1[:, None] * d
    # A coordinate on a plane belongs to the voxel the ray is about to enter (its start) or has
    # just left (its end): a ray from a voxel's face, edge or corner (the map's centre lies on
    # one) walks only the voxels whose interior it passes through.
    top = np.array(shape) - 1
    first = np.clip(_voxel_after(cs, d), 0, top)
    last = np.clip(np.where(d > 0, np.ceil(ce) - 1, np.floor(ce)).astype(np.int64), 0, top)
    low, high = np.minimum(first, last), np.maximum(first, last)
    start_flat = _flat(first, shape)
    traversed = [start_flat[start_flat != end_flat]]
    strides = (shape[1] * shape[2], shape[2], 1)
    for axis in range(3):
        count = np.abs(last[:, axis] - first[:, axis])
        total = int(count.sum())
        if total == 0:
            continue
        # Repeating per-ray values (sequential) is far cheaper than gathering by ray index.
        forward = d[:, axis] > 0
        step = np.arange(total) - np.repeat(np.cumsum(count) - count, count)
        sign = np.where(forward, 1, -1)
        plane = np.repeat(np.where(forward, first[:, axis] + 1, first[:, axis]), count) + np.repeat(sign, count) * step
        flat = (plane - np.repeat(~forward, count)) * strides[axis]
        t = (plane - np.repeat(s[:, axis], count)) / np.repeat(d[:, axis], count)
        tied = np.zeros(total, dtype=bool)
        for other in range(3):
            if other == axis:
                continue
            d_other = np.repeat(d[:, other], count)
            position = np.repeat(s[:, other], count) + t * d_other
            # Within rounding of a plane is on it: two planes crossed at once stay one crossing.
            snapped = np.round(position)
            position = np.where(np.abs(position - snapped) < SNAP, snapped, position)
            voxel = np.where(d_other < 0, np.ceil(position) - 1, np.floor(position)).astype(np.int64)
            voxel = np.clip(voxel, np.repeat(low[:, other], count), np.repeat(high[:, other], count))
            flat += voxel * strides[other]
            if other < axis:  # both planes crossed at once: the lower axis's crossing enters the voxel
                tied |= (d_other != 0) & (position == np.round(position))
        keep = ~tied & (flat != np.repeat(end_flat, count))
        traversed.append(flat[keep])
    misses = np.bincount(np.concatenate(traversed), minlength=n_cells)
    return hits, misses


def _voxel_after(p: np.ndarray, d: np.ndarray) -> np.ndarray:
    """The voxel index a ray at p moving along d occupies just after p (per axis)."""
    return np.where(d < 0, np.ceil(p) - 1, np.floor(p)).astype(np.int64)


def _flat(voxel: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    return (voxel[:, 0] * shape[1] + voxel[:, 1]) * shape[2] + voxel[:, 2]


def beta_prior(hits: np.ndarray, misses: np.ndarray) -> tuple[float, float]:
    """(alpha, beta) fitted by the method of moments to the observed voxels' reflectivities;
    the uniform prior (1, 1) where they admit no beta distribution (none, or no spread)."""
    seen = (hits + misses) > 0
    if not seen.any():
        return 1.0, 1.0  # unused: occupancy() reports an unobserved map as empty
    reflectivity = hits[seen] / (hits[seen] + misses[seen])
    mean, var = float(reflectivity.mean()), float(reflectivity.var())
    if var <= 0 or var >= mean * (1 - mean):
        return 1.0, 1.0
    common = mean * (1 - mean) / var - 1
    return mean * common, (1 - mean) * common


def occupancy(hits: np.ndarray, misses: np.ndarray, threshold: float) -> np.ndarray:
    """P(reflectivity > threshold) per voxel under the fitted beta prior (unobserved: the prior's)."""
    hits, misses = np.asarray(hits, np.int64), np.asarray(misses, np.int64)
    if not ((hits + misses) > 0).any():
        return np.zeros(hits.shape)  # nothing observed: nothing occupied (as Polex)
    alpha, beta = beta_prior(hits, misses)
    # Most voxels share a (hits, misses) pair (most are never observed): one betainc per pair.
    base = int(misses.max(initial=0)) + 1
    pairs, inverse = np.unique((hits * base + misses).ravel(), return_inverse=True)
    pair_hits, pair_misses = np.divmod(pairs, base)
    values = 1.0 - special.betainc(pair_hits + alpha, pair_misses + beta, threshold)
    return values[inverse.ravel()].reshape(hits.shape)


def layer_scores(occ: np.ndarray, max_width: int, free: int) -> np.ndarray:
    """(A, Z, X - 2f, Y - 2f) score in [0, 1] of every cell of every layer for widths a = 1..A.

    occ: (Z, X, Y) occupancy by layer. The outer `free` cells of the map cannot be a core (their
    ring would leave the map), so the result covers the map less that border. Maxima over windows
    are separable (1-D maximum filters); core means come from one summed-area table.
    """
    f = free
    z, nx, ny = occ.shape
    out = np.zeros((max_width, z, nx - 2 * f, ny - 2 * f))
    strip_x = _window_max_1d(occ, f, axis=2)  # f columns wide
    strip_y = _window_max_1d(occ, f, axis=1)  # f rows high
    table = np.zeros((z, nx - 2 * f + 1, ny - 2 * f + 1))
    np.cumsum(np.cumsum(occ[:, f : nx - f, f : ny - f], axis=1), axis=2, out=table[:, 1:, 1:])
    for ia, a in enumerate(range(1, max_width + 1)):
        side = a + 2 * f
        if side > min(nx, ny):
            continue
        n0, n1 = nx - side + 1, ny - side + 1  # windows (their top-left corner) inside the map
        left_right = _window_max_1d(strip_x, side, axis=1)
        top_bottom = _window_max_1d(strip_y, side, axis=2)
        ring = np.maximum(
            np.maximum(left_right[:, :n0, :n1], left_right[:, :n0, a + f : a + f + n1]),
            np.maximum(top_bottom[:, :n0, :n1], top_bottom[:, a + f : a + f + n0, :n1]),
        )
        core = (table[:, a:, a:] - table[:, :-a, a:] - table[:, a:, :-a] + table[:, :-a, :-a]) / a**2
        score = core - ring
        # Each cell takes the best window whose core holds it.
        padded = np.pad(score, ((0, 0), (a - 1, a - 1), (a - 1, a - 1)), constant_values=-1.0)
        best = _window_max_1d(_window_max_1d(padded, a, axis=1), a, axis=2)
        out[ia] = best / 2.0 + 0.5
    return out


def _window_max_1d(x: np.ndarray, size: int, axis: int) -> np.ndarray:
    """out[..., i, ...] = max x[..., i:i+size, ...] along `axis` (valid windows only).

    By doubling: the maxima of windows of 1, 2, 4, ... p <= size, then two overlapping windows of
    p cover one of `size` (a few elementwise maxima; far cheaper than a running-max filter here)."""
    n = x.shape[axis] - size + 1

    def part(a: np.ndarray, lo: int, length: int) -> np.ndarray:
        return a[(slice(None),) * axis + (slice(lo, lo + length),)]

    span, cur = 1, x
    while 2 * span <= size:
        cur = np.maximum(part(cur, 0, cur.shape[axis] - span), part(cur, span, cur.shape[axis] - span))
        span *= 2
    return np.maximum(part(cur, 0, n), part(cur, size - span, n))


def longest_runs(best: np.ndarray, min_score: float) -> tuple[np.ndarray, np.ndarray]:
    """Per column of `best` (Z, X, Y): the length and first layer of its longest run of layers
    scoring >= min_score (the lowest such run on a tie)."""
    run = np.zeros(best.shape[1:], dtype=np.int64)
    start = np.zeros_like(run)
    longest = np.zeros_like(run)
    longest_start = np.zeros_like(run)
    for layer, score in enumerate(best):
        pole = score >= min_score
        run = np.where(pole, run + 1, 0)
        better = run > longest
        longest = np.where(better, run, longest)
        longest_start = np.where(better, start, longest_start)
        start = np.where(pole, start, layer + 1)
    return longest, longest_start


def _run_mean(values: np.ndarray, start: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Mean of values[..., z, c] over z in [start[c], start[c] + length[c]) per column c (0 where
    the length is 0): values (..., Z, C), start and length (C,)."""
    table = np.concatenate([np.zeros(values.shape[:-2] + (1, values.shape[-1])), np.cumsum(values, axis=-2)], -2)
    c = np.arange(values.shape[-1])
    total = table[..., start + length, c] - table[..., start, c]
    return np.where(length > 0, total / np.maximum(length, 1), 0.0)


def detect(
    occ: np.ndarray,
    voxel: float,
    max_width: int,
    free_length: float,
    min_score: float,
    min_height: float,
    shift_sigma: float,
) -> np.ndarray:
    """Poles of an occupancy map occ (X, Y, Z) of cubic voxels: (k, 6) rows of x, y (m, map frame,
    origin at the map's corner), z_start, z_end (m above the map's floor), width (m) and score,
    strongest first."""
    f = int(np.round(free_length / voxel))
    f = max(f, 1)
    scores = layer_scores(np.moveaxis(occ, 2, 0), max_width, f)  # (A, Z, X', Y')
    best = scores.max(axis=0)
    length, start = longest_runs(best, min_score)
    tall = length >= min_height / voxel
    flat_mean = _run_mean(best.reshape(best.shape[0], -1), start.ravel(), length.ravel())
    poleness = np.where(tall, flat_mean.reshape(tall.shape), 0.0)
    if not tall.any():
        return np.zeros((0, 6))
    peak = (poleness == ndimage.maximum_filter(poleness, size=2 * f + 1, mode="constant")) & (poleness > 0)
    labels, n = ndimage.label(peak, structure=np.ones((3, 3), dtype=bool))
    seeds = np.array(ndimage.center_of_mass(peak, labels, np.arange(1, n + 1))).reshape(-1, 2) + 0.5
    centres = _mean_shift(seeds, poleness, shift_sigma / voxel, 1.0e-3 / voxel)
    ix, iy = np.floor(centres).astype(np.int64).T
    ix, iy = np.clip(ix, 0, poleness.shape[0] - 1), np.clip(iy, 0, poleness.shape[1] - 1)
    fallback = ~tall[ix, iy]  # the shift left the pole's columns: keep the seed
    centres[fallback] = seeds[fallback]
    ix[fallback], iy[fallback] = np.floor(seeds[fallback]).astype(np.int64).T
    h, z = length[ix, iy], start[ix, iy]

    n_layers = best.shape[0]
    column = best[:, ix, iy]  # (Z, k)
    k = np.arange(len(ix))
    below = column[np.maximum(z - 1, 0), k]
    rise = (min_score - below) / np.maximum(column[z, k] - below, 1e-12)
    z_start = np.where(z > 0, voxel * (z - 1 + np.clip(rise, 0, 1) + 0.5), 0.0)
    top, above = column[z + h - 1, k], column[np.minimum(z + h, n_layers - 1), k]
    fall = (top - min_score) / np.maximum(top - above, 1e-12)
    z_end = np.where(z + h < n_layers, voxel * (z + h - 1 + np.clip(fall, 0, 1) + 0.5), n_layers * voxel)

    widths = np.arange(1, max_width + 1, dtype=np.float64)
    per_width = _run_mean(scores[:, :, ix, iy], z, h)  # (A, k): each width's mean score over the run
    weight = np.maximum(per_width, 1e-12)
    width = (weight * widths[:, None]).sum(axis=0) / weight.sum(axis=0) * voxel
    score = (weight * per_width).sum(axis=0) / weight.sum(axis=0)
    x, y = (centres + f).T * voxel
    poles = np.column_stack([x, y, z_start, z_end, width, score])
    # Strongest first; among equal scores the later seed first, as the published flip(argsort).
    return _suppress(poles[np.argsort(poles[:, 5], kind="stable")[::-1]], free_length)


def _mean_shift(seeds: np.ndarray, weight: np.ndarray, sigma: float, tolerance: float) -> np.ndarray:
    """Gaussian mean shift of every seed (cells) over `weight` (X, Y) until it moves < tolerance."""
    cx = np.arange(weight.shape[0]) + 0.5
    cy = np.arange(weight.shape[1]) + 0.5
    centres = seeds.astype(np.float64).copy()
    moving = np.ones(len(centres), dtype=bool)
    for _ in range(200):
        if not moving.any():
            break
        c = centres[moving]
        gx = np.exp(-0.5 * ((cx[None, :] - c[:, 0, None]) / sigma) ** 2)  # separable Gaussian
        gy = np.exp(-0.5 * ((cy[None, :] - c[:, 1, None]) / sigma) ** 2)
        w = np.einsum("ki,ij,kj->kij", gx, weight, gy)
        total = w.sum(axis=(1, 2))
        new = np.column_stack([(w.sum(axis=2) * cx).sum(axis=1), (w.sum(axis=1) * cy).sum(axis=1)])
        new = np.where(total[:, None] > 0, new / np.maximum(total, 1e-300)[:, None], c)
        step = np.hypot(*(new - c).T)
        centres[moving] = new
        moving[np.flatnonzero(moving)[step <= tolerance]] = False
    return centres


def _suppress(poles: np.ndarray, free_length: float) -> np.ndarray:
    """Drop every pole whose edge lies within free_length of a stronger kept pole's (strongest first)."""
    keep = np.ones(len(poles), dtype=bool)
    for i in range(len(poles)):  # over detections (tens), not points
        if not keep[i]:
            continue
        later = np.arange(i + 1, len(poles))
        gap = np.hypot(*(poles[later, :2] - poles[i, :2]).T) - 0.5 * (poles[later, 4] + poles[i, 4])
        keep[later[gap < free_length]] = False
    return poles[keep]


def extract_poles(
    points: np.ndarray,
    origins: np.ndarray,
    centre: np.ndarray,
    ground_z: float,
    heading: float,
    side: float,
    p: DetectConfig,
) -> dict[str, np.ndarray]:
    """Poles of one local map with DETECTION_COLUMNS (as `spl.extractors.extractor.extract_poles`).

    points: (N, 3) returns in W; origins: (N, 3) each return's sensor origin in W; centre: (2,)
    the map's centre in W; ground_z: the robot's ground-level z there; heading: the robot's yaw
    (the map's x axis); side: the map's side (m). `radius` is half the pole's width, `canopied`
    always False (Polex has no canopy test).
    """
    voxel = p.polex_voxel
    n_xy, n_z = int(round(side / voxel)), int(round(p.polex_height / voxel))
    c, s = np.cos(heading), np.sin(heading)
    floor = ground_z + p.polex_floor

    def to_map(xyz: np.ndarray) -> np.ndarray:  # metres, origin at the map's lower corner
        dx, dy = xyz[:, 0] - centre[0], xyz[:, 1] - centre[1]
        return np.column_stack([c * dx + s * dy + side / 2, -s * dx + c * dy + side / 2, xyz[:, 2] - floor])

    local = to_map(np.asarray(points, np.float64))
    hits, misses = trace_rays(to_map(np.asarray(origins, np.float64)) / voxel, local / voxel, (n_xy, n_xy, n_z))
    occ = occupancy(hits, misses, p.polex_occupied)
    poles = detect(
        occ,
        voxel,
        p.polex_max_width,
        p.polex_free_length,
        p.polex_min_score,
        p.polex_min_height,
        p.polex_shift_sigma,
    )
    u, v, width = poles[:, 0] - side / 2, poles[:, 1] - side / 2, poles[:, 4]
    inside = (
        (np.abs(local[:, None, 0] - poles[None, :, 0]) <= width / 2)
        & (np.abs(local[:, None, 1] - poles[None, :, 1]) <= width / 2)
        & (local[:, None, 2] >= poles[None, :, 2])
        & (local[:, None, 2] <= poles[None, :, 3])
    )
    return {
        "x": centre[0] + c * u - s * v,
        "y": centre[1] + s * u + c * v,
        "z_min": floor + poles[:, 2],
        "z_max": floor + poles[:, 3],
        "radius": width / 2,
        "n_points": inside.sum(axis=0).astype(np.int64),
        "score": poles[:, 5],
        "canopied": np.zeros(len(poles), dtype=bool),
    }
