"""The geometry-only baseline: a pose from pole constellations, no descriptor at all.

Every database landmark is a candidate for every observed pole. A hypothesis maps two observed
poles i, j onto two landmarks a, b whose separation agrees with theirs within 2 `inlier_m` (the
pairwise-distance consistency RANSAC's pair test uses too); its consensus counts the observed poles
that land within `inlier_m` of any landmark of the map. Observed pairs are taken nearest first (a
short separation is matched by few landmark pairs, so the true one is among few), every landmark
pair of each, until `max_hypotheses`: deterministic, no sample. The best pose (most inliers, then
the smallest residual, then the first) is refined by least squares on its inliers, as
spl/stages/localize/pose.py does for a descriptor's candidates. Only positions enter: the function is
given no image, embedding or identity of an observed pole.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from spl.stages.localize.pose import MIN_BASELINE_M, NO_FIX, Fix, best_fix, segment_poses


class Constellation:
    """The landmark map: its positions and every ordered pair of landmarks within `max_separation_m`,
    sorted by separation, for any place's hypotheses."""

    def __init__(self, positions: np.ndarray, max_separation_m: float):
        self.positions = np.asarray(positions, np.float64)
        self.tree = cKDTree(self.positions)
        pairs = self.tree.query_pairs(max_separation_m, output_type="ndarray").astype(np.int64)
        a = np.concatenate([pairs[:, 0], pairs[:, 1]])
        b = np.concatenate([pairs[:, 1], pairs[:, 0]])
        sep = np.linalg.norm(self.positions[a] - self.positions[b], axis=1)
        order = np.lexsort((b, a, sep))
        self.a, self.b, self.separation = a[order], b[order], sep[order]
        self.max_separation_m = max_separation_m

    def hypotheses(self, observed: np.ndarray, tolerance_m: float, budget: int) -> np.ndarray:
        """(H, 4) int (i, a, j, b): observed pairs nearest first, each with every landmark pair whose
        separation is within `tolerance_m` of theirs, until `budget` (a pair that does not fit whole
        is cut at it)."""
        i, j = np.triu_indices(len(observed), 1)
        sep = np.linalg.norm(observed[j] - observed[i], axis=1)
        keep = (sep >= MIN_BASELINE_M) & (sep <= self.max_separation_m - tolerance_m)
        i, j, sep = i[keep], j[keep], sep[keep]
        order = np.argsort(sep, kind="stable")
        i, j, sep = i[order], j[order], sep[order]
        lo = np.searchsorted(self.separation, sep - tolerance_m, side="left")
        hi = np.searchsorted(self.separation, sep + tolerance_m, side="right")
        counts = np.minimum(hi - lo, budget)
        total = np.cumsum(counts)
        whole = np.searchsorted(total, budget, side="right")  # observed pairs that fit entirely
        counts = counts[: whole + 1].copy()
        if whole < len(counts):
            counts[whole] = budget - (total[whole - 1] if whole else 0)
        counts = np.maximum(counts, 0)
        pair = np.repeat(np.arange(len(counts)), counts)
        offset = np.arange(len(pair)) - np.repeat(np.cumsum(counts) - counts, counts)
        k = lo[: len(counts)][pair] + offset
        return np.stack([i[pair], self.a[k], j[pair], self.b[k]], axis=1)

    def consensus(self, observed: np.ndarray, yaw: np.ndarray, t: np.ndarray, inlier_m: float):
        """(inliers (H,), residual sum (H,), matches (H, n) nearest landmark within inlier_m or -1)."""
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        px = c * observed[None, :, 0] - s * observed[None, :, 1] + t[:, 0:1]
        py = s * observed[None, :, 0] + c * observed[None, :, 1] + t[:, 1:2]
        dist, nearest = self.tree.query(np.stack([px.ravel(), py.ravel()], axis=1), distance_upper_bound=inlier_m)
        dist, nearest = dist.reshape(px.shape), nearest.reshape(px.shape)
        inlier = np.isfinite(dist)
        return inlier.sum(axis=1), np.where(inlier, dist, 0.0).sum(axis=1), np.where(inlier, nearest, -1)


def localize(observed: np.ndarray, stars: Constellation, inlier_m: float, min_inliers: int, budget: int) -> Fix:
    """The geometry-only fix of one place (module doc); `matches` index the map's landmarks."""
    observed = np.asarray(observed, np.float64)
    if len(observed) < 2:
        return NO_FIX
    at = stars.positions
    return best_fix(
        observed,
        stars.hypotheses(observed, 2 * inlier_m, budget),
        lambda block: segment_poses(observed[block[:, 0]], observed[block[:, 2]], at[block[:, 1]], at[block[:, 3]]),
        lambda yaw, t: stars.consensus(observed, yaw, t, inlier_m),
        lambda held, matches: at[matches[held]],
        min_inliers,
    )
