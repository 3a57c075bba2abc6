"""A robot's 2-D pose (x, y, yaw) from pole correspondences: closed-form least squares and RANSAC.

The robot observes poles at positions `observed` (n, 2) in its own frame; each observed pole has
candidate landmarks (their map positions, `candidates` (n, K, 2), NaN where a pole has fewer than
K). A hypothesis is the rigid transform of two correspondences (pole i -> candidate a, pole j ->
candidate b) whose separations agree within twice `inlier_m` (each end may be off by `inlier_m`);
its consensus is the number of observed poles that land within `inlier_m` of one of their own
candidates. Every such pair is a hypothesis, up to `max_hypotheses` (a seeded uniform subset
beyond), so the answer does not depend on luck where the candidates are few. The pose with the
most inliers (ties: the smaller summed residual, then the first) is refined by least squares on
its inliers; below `min_inliers` there is no fix.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Two poles closer than this (m) fix the yaw too loosely to form a hypothesis (a 1 m baseline
#: with 0.2 m of centre error each is already ~16 degrees).
MIN_BASELINE_M = 1.0

#: Hypotheses whose robot positions lie within this (m) and whose yaws within DISTINCT_DEG of the
#: best one's describe the same fix (the loosest success threshold, 2 m, and the 5 degrees of a
#: success); the best of the others is the runner-up a fix's margin is counted against.
DISTINCT_M = 2.0
DISTINCT_DEG = 5.0


@dataclass(frozen=True)
class Fix:
    """RANSAC's answer: the pose (robot frame -> map frame), its inliers and the correspondences."""

    found: bool  # at least `min_inliers` inliers
    x: float
    y: float
    yaw: float  # radians, in (-pi, pi]
    inliers: int
    hypotheses: int  # how many were scored
    matches: np.ndarray  # (n,) candidate index of each observed pole under the pose, -1 if none
    runner_up: int = 0  # inliers of the best hypothesis that is another pose (DISTINCT_M, DISTINCT_DEG)

    @property
    def margin(self) -> int:
        """The fix's confidence: its inliers less the runner-up's (0 where another pose ties it)."""
        return self.inliers - self.runner_up


NO_FIX = Fix(False, np.nan, np.nan, np.nan, 0, 0, np.zeros(0, np.int64))


def fit_rigid(source: np.ndarray, target: np.ndarray) -> tuple[float, np.ndarray]:
    """(yaw, t) minimising sum |R(yaw) source_i + t - target_i|^2 (closed form, 2-D Kabsch)."""
    source, target = np.asarray(source, np.float64), np.asarray(target, np.float64)
    if source.shape != target.shape or source.ndim != 2 or source.shape[1] != 2 or len(source) < 2:
        raise ValueError(f"expected two (n >= 2, 2) arrays of the same shape, got {source.shape} and {target.shape}")
    s0, t0 = source.mean(axis=0), target.mean(axis=0)
    s, d = source - s0, target - t0
    yaw = float(
        np.arctan2(np.sum(s[:, 0] * d[:, 1] - s[:, 1] * d[:, 0]), np.sum(s[:, 0] * d[:, 0] + s[:, 1] * d[:, 1]))
    )
    return yaw, t0 - rotation(yaw) @ s0


def rotation(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def transform(points: np.ndarray, yaw: float, t: np.ndarray) -> np.ndarray:
    """Points of the robot frame in the map frame under pose (yaw, t)."""
    return np.asarray(points, np.float64) @ rotation(yaw).T + np.asarray(t, np.float64)


def wrap(angle):
    """Angles in (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(angle, np.float64), 2 * np.pi)


def pair_hypotheses(observed: np.ndarray, candidates: np.ndarray, inlier_m: float) -> np.ndarray:
    """(H, 4) int (i, a, j, b) of every pair of correspondences i -> a, j -> b (i < j) whose
    separations agree within 2 inlier_m, with poles i, j at least MIN_BASELINE_M apart."""
    n, k = candidates.shape[:2]
    i, j = np.triu_indices(n, 1)
    baseline = np.linalg.norm(observed[j] - observed[i], axis=1)
    keep = baseline >= MIN_BASELINE_M
    i, j, baseline = i[keep], j[keep], baseline[keep]
    # (pairs, K, K) separation of candidate a of pole i and candidate b of pole j
    sep = np.linalg.norm(candidates[j][:, None, :, :] - candidates[i][:, :, None, :], axis=-1)
    with np.errstate(invalid="ignore"):
        agree = np.abs(sep - baseline[:, None, None]) <= 2 * inlier_m  # NaN (no candidate) never agrees
    p, a, b = np.nonzero(agree)
    return np.stack([i[p], a, j[p], b], axis=1).astype(np.int64)


def sampled_hypotheses(observed, candidates, inlier_m: float, max_hypotheses: int, rng) -> np.ndarray:
    """`pair_hypotheses`, and at most `max_hypotheses` of them drawn without replacement from `rng`
    (kept in their order) where there are more."""
    pairs = pair_hypotheses(observed, candidates, inlier_m)
    if len(pairs) > max_hypotheses:
        pairs = pairs[np.sort(rng.choice(len(pairs), max_hypotheses, replace=False))]
    return pairs


def hypothesis_poses(observed: np.ndarray, candidates: np.ndarray, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(yaw (H,), t (H, 2)) of the transforms mapping poles i, j onto candidates a, b: the yaw of
    the segment, the translation through the midpoints (the least-squares fit of the two)."""
    i, a, j, b = pairs.T
    return segment_poses(observed[i], observed[j], candidates[i, a], candidates[j, b])


def segment_poses(oi: np.ndarray, oj: np.ndarray, ca: np.ndarray, cb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(yaw (H,), t (H, 2)) mapping each segment oi -> oj onto ca -> cb (midpoint onto midpoint)."""
    v, w = oj - oi, cb - ca
    yaw = wrap(np.arctan2(w[:, 1], w[:, 0]) - np.arctan2(v[:, 1], v[:, 0]))
    c, s = np.cos(yaw), np.sin(yaw)
    mid_o, mid_c = (oi + oj) / 2, (ca + cb) / 2
    t = mid_c - np.stack([c * mid_o[:, 0] - s * mid_o[:, 1], s * mid_o[:, 0] + c * mid_o[:, 1]], axis=1)
    return yaw, t


def consensus(
    observed: np.ndarray, candidates: np.ndarray, yaw: np.ndarray, t: np.ndarray, inlier_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(inliers (H,), residual sum (H,), matches (H, n)) of each pose: an observed pole is an inlier
    when one of its candidates lies within inlier_m of where the pose puts it (the nearest one)."""
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    px = c * observed[None, :, 0] - s * observed[None, :, 1] + t[:, 0:1]  # (H, n)
    py = s * observed[None, :, 0] + c * observed[None, :, 1] + t[:, 1:2]
    dist = np.hypot(px[:, :, None] - candidates[None, :, :, 0], py[:, :, None] - candidates[None, :, :, 1])
    dist = np.where(np.isnan(dist), np.inf, dist)  # (H, n, K)
    nearest = dist.argmin(axis=2)
    best = np.take_along_axis(dist, nearest[:, :, None], axis=2)[:, :, 0]
    inlier = best <= inlier_m
    matches = np.where(inlier, nearest, -1)
    return inlier.sum(axis=1), np.where(inlier, best, 0.0).sum(axis=1), matches


#: Hypotheses scored at once: (H, n, K) float64 distances of 4096 x 40 x 10 are 13 MB.
HYPOTHESIS_BLOCK = 4096


def ransac(
    observed: np.ndarray,
    candidates: np.ndarray,
    inlier_m: float,
    min_inliers: int,
    max_hypotheses: int,
    rng: np.random.Generator,
) -> Fix:
    """The best pose from every pair hypothesis (at most `max_hypotheses`, a uniform subset drawn
    from `rng` beyond), refined by least squares on its inliers (see the module doc)."""
    observed, candidates = np.asarray(observed, np.float64), np.asarray(candidates, np.float64)
    shape_ok = observed.ndim == 2 and observed.shape[1] == 2 and candidates.ndim == 3
    if not shape_ok or candidates.shape[0] != len(observed) or candidates.shape[2] != 2:
        raise ValueError(f"expected observed (n, 2) and candidates (n, K, 2), got {observed.shape}, {candidates.shape}")
    if len(observed) < 2:
        return NO_FIX
    pairs = sampled_hypotheses(observed, candidates, inlier_m, max_hypotheses, rng)
    return best_fix(
        observed,
        pairs,
        lambda block: hypothesis_poses(observed, candidates, block),
        lambda yaw, t: consensus(observed, candidates, yaw, t, inlier_m),
        lambda held, matches: candidates[held, matches[held]],
        min_inliers,
    )


def best_fix(observed: np.ndarray, pairs: np.ndarray, poses, score, targets, min_inliers: int) -> Fix:
    """The pose of the hypothesis with most inliers (then the smallest residual, then the first),
    refined by least squares on its inliers. `poses(pairs) -> (yaw, t)`, `score(yaw, t) -> (inliers,
    residual, matches)` and `targets(held, matches)`: the map positions the held poles matched."""
    if not len(pairs):
        return NO_FIX
    best = (-1, np.inf, None, None)  # inliers, residual, yaw, t
    scored = []  # every hypothesis's (inliers, yaw, t): the runner-up is among them
    for start in range(0, len(pairs), HYPOTHESIS_BLOCK):
        yaw, t = poses(pairs[start : start + HYPOTHESIS_BLOCK])
        inliers, residual, _ = score(yaw, t)
        scored.append((inliers, yaw, t))
        # most inliers, then the smallest residual, then the first: lexsort's last key is primary
        h = np.lexsort((np.arange(len(yaw)), residual, -inliers))[0]
        if (inliers[h], -residual[h]) > (best[0], -best[1]):
            best = (int(inliers[h]), float(residual[h]), yaw[h : h + 1], t[h : h + 1])
    inliers, _, yaw, t = best
    runner_up = _runner_up(scored, float(yaw[0]), t[0])
    matches = score(yaw, t)[2][0]
    if inliers < max(min_inliers, 2):
        return Fix(False, np.nan, np.nan, np.nan, inliers, len(pairs), matches, runner_up)
    held = np.flatnonzero(matches >= 0)
    yaw_ls, t_ls = fit_rigid(observed[held], targets(held, matches))
    return Fix(True, float(t_ls[0]), float(t_ls[1]), float(wrap(yaw_ls)), inliers, len(pairs), matches, runner_up)


def _runner_up(scored: list, yaw: float, t: np.ndarray) -> int:
    """Most inliers of a hypothesis that is another pose than (yaw, t): its robot position (t) more
    than DISTINCT_M away, or its yaw more than DISTINCT_DEG."""
    inliers = np.concatenate([s[0] for s in scored])
    yaws = np.concatenate([s[1] for s in scored])
    ts = np.concatenate([s[2] for s in scored])
    other = (np.hypot(ts[:, 0] - t[0], ts[:, 1] - t[1]) > DISTINCT_M) | (
        np.abs(wrap(yaws - yaw)) > np.radians(DISTINCT_DEG)
    )
    return int(inliers[other].max()) if other.any() else 0


def map_verified(
    observed: np.ndarray,
    candidates: np.ndarray,
    stars,
    inlier_m: float,
    min_inliers: int,
    max_hypotheses: int,
    rng: np.random.Generator,
) -> Fix:
    """A descriptor's hypotheses verified against the whole map: the pairs of `ransac` (each pole's
    top candidates, `candidates` (n, K, 2)), each pose's consensus counted as the geometry baseline
    counts it, over every landmark of `stars` (a `constellation.Constellation` of the same map).
    `matches` index the map's landmarks."""
    observed, candidates = np.asarray(observed, np.float64), np.asarray(candidates, np.float64)
    if len(observed) < 2:
        return NO_FIX
    pairs = sampled_hypotheses(observed, candidates, inlier_m, max_hypotheses, rng)
    return best_fix(
        observed,
        pairs,
        lambda block: hypothesis_poses(observed, candidates, block),
        lambda yaw, t: stars.consensus(observed, yaw, t, inlier_m),
        lambda held, matches: stars.positions[matches[held]],
        min_inliers,
    )


def top_pair_fix(observed: np.ndarray, candidates: np.ndarray, stars, inlier_m: float) -> Fix:
    """A fix from two poles where the descriptor agrees with itself: of the pairs of observed poles
    at least MIN_BASELINE_M apart whose first candidates lie at their separation (within 2
    inlier_m), the longest; its pose counted against the whole map (`stars`), refined by least
    squares on the inliers. Two correspondences fix a 2-D pose; what verifies it is that both are
    the descriptor's first choice and agree in separation, and that no third pole is needed: the map
    consensus is reported (at least 2), the margin is 0 (nothing was weighed against it)."""
    observed, candidates = np.asarray(observed, np.float64), np.asarray(candidates, np.float64)
    if len(observed) < 2:
        return NO_FIX
    first = candidates[:, 0]
    i, j = np.triu_indices(len(observed), 1)
    baseline = np.linalg.norm(observed[j] - observed[i], axis=1)
    with np.errstate(invalid="ignore"):
        agree = (baseline >= MIN_BASELINE_M) & (
            np.abs(np.linalg.norm(first[j] - first[i], axis=1) - baseline) <= 2 * inlier_m
        )
    if not agree.any():
        return NO_FIX
    h = np.flatnonzero(agree)[np.argmax(baseline[agree])]  # the first of the longest
    a, b = i[h : h + 1], j[h : h + 1]
    yaw, t = segment_poses(observed[a], observed[b], first[a], first[b])
    inliers, _, matches = stars.consensus(observed, yaw, t, inlier_m)
    matches = matches[0]
    held = np.flatnonzero(matches >= 0)
    if len(held) < 2:  # the pair's own poles always land on their landmarks; a map without them cannot
        return Fix(False, np.nan, np.nan, np.nan, int(inliers[0]), 1, matches)
    yaw_ls, t_ls = fit_rigid(observed[held], stars.positions[matches[held]])
    return Fix(True, float(t_ls[0]), float(t_ls[1]), float(wrap(yaw_ls)), int(inliers[0]), 1, matches)
