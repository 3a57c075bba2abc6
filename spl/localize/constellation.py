"""The geometry-only baseline: candidates from pole constellations, no descriptor at all.

Every database landmark is a candidate for every observed pole; a landmark a earns one vote from
observed pole i for each other observed pole j such that some other landmark b lies at the
separation of i and j from a (within 2 `inlier_m`, as RANSAC's pair test). The `top_k` landmarks
with most votes (ties: the smaller landmark index) are pole i's candidates, and the same RANSAC
as every descriptor's follows. Only positions enter: the function is given no image, embedding
or landmark identity of an observed pole.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

#: Separation keys: landmark index * SPAN + separation (m), one sorted array for every landmark.
SPAN = 1.0e4


class Constellation:
    """The landmark map's pairwise separations, sorted per landmark, for any place's vote."""

    def __init__(self, positions: np.ndarray, max_separation_m: float):
        self.positions = np.asarray(positions, np.float64)
        if max_separation_m >= SPAN:
            raise ValueError(f"max_separation_m must be below {SPAN:g} m, got {max_separation_m}")
        tree = cKDTree(self.positions)
        pairs = tree.query_pairs(max_separation_m, output_type="ndarray")
        a = np.concatenate([pairs[:, 0], pairs[:, 1]])
        b = np.concatenate([pairs[:, 1], pairs[:, 0]])
        sep = np.linalg.norm(self.positions[a] - self.positions[b], axis=1)
        self.keys = np.sort(a * SPAN + sep)
        self.max_separation_m = max_separation_m

    def votes(self, observed: np.ndarray, tolerance_m: float) -> np.ndarray:
        """(n, D) votes of each landmark as the match of each observed pole."""
        observed = np.asarray(observed, np.float64)
        n, d = len(observed), len(self.positions)
        sep = np.linalg.norm(observed[:, None, :] - observed[None, :, :], axis=-1)  # (n, n)
        usable = (sep <= self.max_separation_m) & ~np.eye(n, dtype=bool)
        votes = np.zeros((n, d), np.int64)
        base = np.arange(d, dtype=np.float64)[:, None] * SPAN  # (D, 1)
        for i in range(n):  # one row of pairs at a time: (D, n) keys, not (D, n, n)
            targets = sep[i][usable[i]]
            if not len(targets):
                continue
            lo = np.searchsorted(self.keys, base + (targets - tolerance_m)[None, :], side="left")
            hi = np.searchsorted(self.keys, base + (targets + tolerance_m)[None, :], side="right")
            votes[i] = (hi > lo).sum(axis=1)
        return votes

    def candidates(self, observed: np.ndarray, top_k: int, tolerance_m: float) -> np.ndarray:
        """(n, K) landmark indices with most votes for each observed pole (ties: smaller index)."""
        votes = self.votes(observed, tolerance_m)
        k = min(top_k, votes.shape[1])
        order = np.argsort(-votes, axis=1, kind="stable")  # stable: equal votes keep index order
        return order[:, :k]
