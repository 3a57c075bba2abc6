"""08_localize: the pose from correspondences, RANSAC, pole constellations, places, the tables."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spl.config import LocalizeConfig, load_config
from spl.errors import ConfigError
from spl.poles.observations import session_dataset_scans
from spl.stages.localize import constellation, summary
from spl.stages.localize.constellation import Constellation
from spl.stages.localize.places import Odometry, observed_poles, odometry_poses, places, view_of
from spl.stages.localize.pose import (
    DISTINCT_DEG,
    DISTINCT_M,
    MIN_BASELINE_M,
    consensus,
    fit_rigid,
    hypothesis_poses,
    map_verified,
    pair_hypotheses,
    ransac,
    rotation,
    top_pair_fix,
    transform,
    wrap,
)

poses = st.tuples(
    st.floats(-100, 100), st.floats(-100, 100), st.floats(-np.pi + 1e-6, np.pi)
)  # x, y, yaw of the robot in the map


def to_robot(points: np.ndarray, x: float, y: float, yaw: float) -> np.ndarray:
    """Map points in the frame of a robot at (x, y, yaw): the inverse of `transform`."""
    return (np.asarray(points) - [x, y]) @ rotation(yaw)


@settings(max_examples=60, deadline=None)
@given(pose=poses, n=st.integers(2, 30), seed=st.integers(0, 2**31 - 1))
def test_fit_rigid_recovers_an_exact_transform(pose, n, seed):
    x, y, yaw = pose
    target = np.random.default_rng(seed).uniform(-40, 40, (n, 2))
    if np.ptp(target, axis=0).max() < 1.0:
        return  # all points in one spot: the yaw is not determined
    got_yaw, got_t = fit_rigid(to_robot(target, x, y, yaw), target)
    assert abs(wrap(got_yaw - yaw)) < 1e-9
    np.testing.assert_allclose(got_t, [x, y], atol=1e-7)


def test_fit_rigid_is_the_least_squares_optimum():
    rng = np.random.default_rng(3)
    source = rng.uniform(-20, 20, (12, 2))
    target = transform(source, 0.4, np.array([2.0, -1.0])) + rng.normal(0, 0.3, (12, 2))
    yaw, t = fit_rigid(source, target)
    best = np.sum((transform(source, yaw, t) - target) ** 2)
    for d_yaw, dx, dy in rng.normal(0, 0.01, (200, 3)):  # any nearby pose fits worse
        assert np.sum((transform(source, yaw + d_yaw, t + [dx, dy]) - target) ** 2) >= best - 1e-12


def test_fit_rigid_names_what_it_expected():
    with pytest.raises(ValueError, match=r"\(n >= 2, 2\)"):
        fit_rigid(np.zeros((1, 2)), np.zeros((1, 2)))


def test_pair_hypotheses_and_consensus_equal_explicit_loops():
    rng = np.random.default_rng(5)
    observed = rng.uniform(-15, 15, (7, 2))
    candidates = rng.uniform(-30, 30, (7, 3, 2))
    candidates[2, 1] = np.nan  # pole 2 has only two candidates
    inlier_m = 4.0  # loose, so that many pairs agree
    pairs = pair_hypotheses(observed, candidates, inlier_m)
    expected = []
    for i in range(7):
        for j in range(i + 1, 7):
            baseline = np.linalg.norm(observed[j] - observed[i])
            for a in range(3):
                for b in range(3):
                    sep = np.linalg.norm(candidates[j, b] - candidates[i, a])
                    if baseline >= MIN_BASELINE_M and np.isfinite(sep) and abs(sep - baseline) <= 2 * inlier_m:
                        expected.append((i, a, j, b))
    assert sorted(map(tuple, pairs)) == sorted(expected) and len(expected) > 10
    yaw, t = hypothesis_poses(observed, candidates, pairs)
    inliers, residual, matches = consensus(observed, candidates, yaw, t, inlier_m)
    for h in range(len(pairs)):
        placed = transform(observed, yaw[h], t[h])
        count, total = 0, 0.0
        for p in range(7):
            dist = [np.linalg.norm(placed[p] - c) if np.isfinite(c).all() else np.inf for c in candidates[p]]
            if min(dist) <= inlier_m:
                count += 1
                total += min(dist)
                assert matches[h, p] == int(np.argmin(dist))
            else:
                assert matches[h, p] == -1
        assert inliers[h] == count and residual[h] == pytest.approx(total)
    # each hypothesis maps its own two poles onto its two candidates (up to the separations' mismatch)
    i, a, j, b = pairs[0]
    placed = transform(observed[[i, j]], yaw[0], t[0])
    mid = (candidates[i, a] + candidates[j, b]) / 2
    np.testing.assert_allclose(placed.mean(axis=0), mid, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(
    pose=poses,
    n_true=st.integers(3, 12),
    n_false=st.integers(0, 10),
    k=st.integers(1, 6),
    seed=st.integers(0, 2**31 - 1),
)
def test_ransac_recovers_a_known_pose_among_outliers(pose, n_true, n_false, k, seed):
    rng = np.random.default_rng(seed)
    x, y, yaw = pose
    landmarks = rng.uniform(-60, 60, (n_true, 2)) + [x, y]
    if min(np.linalg.norm(landmarks[1:] - landmarks[0], axis=1)) < 2:  # keep a baseline
        landmarks[1:] += 3
    observed = np.vstack([to_robot(landmarks, x, y, yaw), rng.uniform(-30, 30, (n_false, 2))])
    observed[:n_true] += rng.normal(0, 0.05, (n_true, 2))  # centre errors
    candidates = rng.uniform(-300, 300, (len(observed), k, 2)) + [x, y]  # wrong candidates, far apart
    slot = rng.integers(0, k, n_true)
    candidates[np.arange(n_true), slot] = landmarks  # the true landmark somewhere in each top K
    fix = ransac(observed, candidates, 0.5, 3, 20000, np.random.default_rng(0))
    assert fix.found and fix.inliers >= n_true
    assert np.hypot(fix.x - x, fix.y - y) < 0.3
    assert abs(np.degrees(wrap(fix.yaw - yaw))) < 2.0
    # the refined pose is the closed-form least-squares fit on the inliers
    held = np.flatnonzero(fix.matches >= 0)
    yaw_ls, t_ls = fit_rigid(observed[held], candidates[held, fix.matches[held]])
    assert (fix.x, fix.y, fix.yaw) == (float(t_ls[0]), float(t_ls[1]), float(wrap(yaw_ls)))


def test_ransac_gives_no_fix_for_pure_noise():
    for seed in range(20):
        rng = np.random.default_rng(seed)
        observed = rng.uniform(-25, 25, (12, 2))
        candidates = rng.uniform(-2000, 2000, (12, 5, 2))  # no two candidates of a hypothesis agree by chance
        fix = ransac(observed, candidates, 0.5, 3, 20000, np.random.default_rng(seed))
        assert not fix.found and np.isnan(fix.x)


def test_ransac_gives_no_fix_below_min_inliers_and_from_one_pole():
    rng = np.random.default_rng(1)
    landmarks = rng.uniform(-20, 20, (2, 2)) * 3
    observed = to_robot(landmarks, 1.0, 2.0, 0.3)
    fix = ransac(observed, landmarks[:, None, :], 0.5, 3, 100, rng)
    assert not fix.found and fix.inliers == 2  # two poles always agree with some pose
    assert ransac(observed, landmarks[:, None, :], 0.5, 2, 100, rng).found
    assert not ransac(observed[:1], landmarks[:1, None, :], 0.5, 1, 100, rng).found


def test_ransac_caps_the_hypotheses_it_scores():
    rng = np.random.default_rng(2)
    observed = rng.uniform(-10, 10, (10, 2))
    candidates = np.repeat(transform(observed, 0.0, np.zeros(2))[:, None, :], 4, axis=1)  # every pair agrees
    fix = ransac(observed, candidates, 1.0, 3, 50, np.random.default_rng(0))
    assert fix.hypotheses == 50 and fix.found


def test_constellation_hypotheses_and_consensus_equal_explicit_loops():
    rng = np.random.default_rng(7)
    positions = rng.uniform(-40, 40, (60, 2))
    observed = rng.uniform(-20, 20, (6, 2))
    tol = 1.0
    stars = Constellation(positions, max_separation_m=50.0)
    made = stars.hypotheses(observed, tol, budget=10**6)
    expected = []
    pairs = [(i, j) for i in range(6) for j in range(i + 1, 6)]
    pairs.sort(key=lambda p: np.linalg.norm(observed[p[1]] - observed[p[0]]))  # nearest first
    for i, j in pairs:
        d = np.linalg.norm(observed[j] - observed[i])
        if d < MIN_BASELINE_M or d > 50.0 - tol:
            continue
        block = [
            (np.linalg.norm(positions[a] - positions[b]), a, b)
            for a in range(60)
            for b in range(60)
            if a != b
            and np.linalg.norm(positions[a] - positions[b]) <= 50.0
            and abs(np.linalg.norm(positions[a] - positions[b]) - d) <= tol
        ]
        expected += [(i, a, j, b) for _, a, b in sorted(block)]
    assert [tuple(h) for h in made] == expected and len(expected) > 20
    cut = stars.hypotheses(observed, tol, budget=17)
    assert [tuple(h) for h in cut] == expected[:17]
    yaw, t = rng.uniform(-np.pi, np.pi, 5), rng.uniform(-10, 10, (5, 2))
    inliers, residual, matches = stars.consensus(observed, yaw, t, 3.0)
    for h in range(5):
        placed = transform(observed, yaw[h], t[h])
        dist = np.linalg.norm(placed[:, None, :] - positions[None], axis=-1)
        near = dist.min(axis=1) <= 3.0
        assert inliers[h] == near.sum() and residual[h] == pytest.approx(dist.min(axis=1)[near].sum())
        assert (matches[h] == np.where(near, dist.argmin(axis=1), -1)).all()


@settings(max_examples=25, deadline=None)
@given(pose=poses, seed=st.integers(0, 2**31 - 1))
def test_geometry_alone_finds_a_pose_from_enough_mapped_poles(pose, seed):
    """Ten mapped poles in view among a map of 400 (a dense campus), two unmapped ones: the
    constellation alone gives the pose (no descriptor, no identity)."""
    rng = np.random.default_rng(seed)
    x, y, yaw = pose
    positions = rng.uniform(-150, 150, (400, 2)) + [x, y]
    near = np.flatnonzero(np.linalg.norm(positions - [x, y], axis=1) < 30)
    if len(near) < 10:
        return
    seen = rng.choice(near, 10, replace=False)
    observed = np.vstack([to_robot(positions[seen], x, y, yaw), rng.uniform(-25, 25, (2, 2))])
    observed[:10] += rng.normal(0, 0.05, (10, 2))
    stars = Constellation(positions, max_separation_m=62.0)
    fix = constellation.localize(observed, stars, 0.5, 3, 20000)
    assert fix.found and np.hypot(fix.x - x, fix.y - y) < 0.3 and abs(np.degrees(wrap(fix.yaw - yaw))) < 2
    assert set(fix.matches[:10]) == set(seen)


def test_places_are_a_stride_apart_along_the_route():
    n = 50
    scans = pd.DataFrame(
        {"session": "s", "utime": np.arange(n) * 10, "x": np.cumsum(np.full(n, 3.0)), "y": 0.0, "yaw": 0.0}
    )
    where = places(scans, "s", stride_m=10.0)
    assert list(where["utime"]) == [0, 40, 80, 120, 160, 200, 240, 280, 320, 360, 400, 440, 480]
    assert np.all(np.diff(where["route_m"]) >= 10.0) and where["place"].tolist() == list(range(len(where)))
    assert places(scans, "other", 10.0).empty


def test_places_on_the_dataset_scans_each_see_their_poles():
    # 10 Hz, 0.12 m per scan; the dataset is cut from one scan per 2.4 m, as 03 does with the key.
    n = 400
    scans = pd.DataFrame({"session": "s", "utime": np.arange(n), "x": np.arange(n) * 0.12, "y": 0.0, "yaw": 0.0})
    kept = session_dataset_scans(scans, 2.4)
    obs = pd.DataFrame(
        {
            "obs_id": np.arange(len(kept)),
            "session": "s",
            "utime": kept["utime"].to_numpy(),
            "track_id": 1,
            "landmark_id": 0,
            "x": 20.0,
            "y": 5.0,
            "range": 10.0,
            "is_spl": True,
        }
    )
    where = places(kept, "s", stride_m=5.0)
    assert where["utime"].tolist() == [0, 60, 120, 180, 240, 300, 360]  # every third kept scan, 7.2 m apart
    seen = observed_poles(where, kept, obs, window=1)
    assert seen["place"].tolist() == where["place"].tolist()  # one pole at every place
    # Places over every scan: most fall between the dataset's scans and would see nothing.
    everywhere = places(scans, "s", stride_m=5.0)
    assert observed_poles(everywhere, scans, obs, window=1)["place"].nunique() < len(everywhere) / 2


def test_observed_poles_are_in_the_robot_frame_one_per_track_over_the_window():
    scans = pd.DataFrame({"session": "s", "utime": [0, 1, 2], "x": [0.0, 1.0, 2.0], "y": 0.0, "yaw": np.pi / 2})
    obs = pd.DataFrame(
        {
            "obs_id": [0, 1, 2, 3],
            "session": "s",
            "utime": [0, 1, 2, 2],
            "track_id": [7, 7, 7, 8],
            "landmark_id": [3, 3, 3, -1],
            "x": [2.0, 2.0, 2.0, 5.0],
            "y": [10.0, 10.0, 10.0, 0.0],
            "range": [10.2, 10.05, 10.0, 3.0],
            "is_spl": [True, True, False, False],
        }
    )
    where = places(scans, "s", stride_m=100.0).iloc[:0]
    where = pd.DataFrame({"place": [0], "session": "s", "utime": [2], "x": [2.0], "y": [0.0], "yaw": [np.pi / 2]})
    one = observed_poles(where, scans, obs, window=1)
    assert one["obs_id"].tolist() == [2, 3]
    np.testing.assert_allclose(one[["rx", "ry"]].to_numpy(), [[10.0, 0.0], [0.0, -3.0]], atol=1e-12)
    three = observed_poles(where, scans, obs, window=3)
    assert three["obs_id"].tolist() == [2, 3]  # track 7's nearest observation of the window
    obs.loc[0, "range"] = 9.0
    assert observed_poles(where, scans, obs, window=3)["obs_id"].tolist() == [0, 3]
    assert observed_poles(where, scans, obs, window=2)["obs_id"].tolist() == [2, 3]  # scan 0 is outside


def test_summary_paired_and_breakdown_tables():
    rng = np.random.default_rng(0)
    rows = []
    for method, seeds, p_success in (("cl", [0, 1], 0.8), ("raw", [-1], 0.3), ("geometry", [-1], 0.1)):
        for s in seeds:
            for draw in (0, 1):
                for place in range(60):
                    hit = rng.random() < p_success
                    rows.append(
                        dict(
                            method=method,
                            train_seed=s,
                            seed=draw,
                            session="t",
                            view="all",
                            place=place,
                            n_poles=place % 12,
                            n_mapped=place % 12,
                            spl_share=0.5,
                            median_range=12.0,
                            regularity=(place % 4) / 4,
                            correct_top1=place % 5,
                            correct_top_k=place % 7,
                            found=hit or place % 3 == 0,
                            hypotheses=10 * place,
                            error_m=0.2 if hit else 30.0,
                            yaw_error_deg=1.0 if hit else 40.0,
                        )
                    )
    frame = summary.outcome_columns(pd.DataFrame(rows), [0.5, 1.0, 2.0])
    assert (frame["success_0.5m"] <= frame["success_1m"]).all() and (frame["success_1m"] <= frame["success_2m"]).all()
    assert not (frame["wrong_fix"] & frame["success_2m"]).any() and not (frame["no_fix"] & frame["found"]).any()
    stats = dict(n_resamples=200, level=0.95, seed=0)
    table = summary.summary_table(frame, ["cl", "raw", "geometry"], [0.5, 1.0, 2.0], **stats)
    cl = table.set_index("method").loc["cl"]
    expected = frame.loc[frame["method"] == "cl", "success_1m"].mean() * 100
    assert cl["success_1m"] == pytest.approx(expected) and cl["places"] == 60 and cl["train_seeds"] == 2
    assert cl["success_1m_ci_low"] <= cl["success_1m"] <= cl["success_1m_ci_high"]
    paired = summary.paired_table(frame, [("cl", "raw"), ("raw", "raw")], [0.5, 1.0, 2.0], **stats)
    same = paired[paired["method_b"] == paired["method_a"]].iloc[0]
    assert same["diff_success_1m"] == 0 and same["diff_success_1m_ci_low"] == 0 and same["mcnemar_p_max"] == 1.0
    diff = paired[paired["method_a"] == "cl"].iloc[0]
    mean_raw = frame.loc[frame["method"] == "raw", "success_1m"].mean() * 100
    assert diff["diff_success_1m"] == pytest.approx(expected - mean_raw)  # raw paired with every cl seed
    breakdown = summary.breakdown_table(frame, ["cl", "geometry"], 1.0, min_places=6, **stats)
    assert "correct_in_top_k" not in set(breakdown.loc[breakdown["method"] == "geometry", "by"])
    poles = breakdown[(breakdown["method"] == "cl") & (breakdown["by"] == "observed_poles")]
    assert poles["places_per_draw"].sum() == 60  # every place in exactly one bin
    few = poles[poles["places_per_draw"] < 6]
    assert few["too_few"].all() and few["success_1m"].isna().all()


def test_a_descriptor_against_geometry_per_bin_by_hand():
    # 40 places, 2 draws: places 0-19 have 4 poles (geometry fails every other one, the descriptor
    # never), places 20-39 have 12 (geometry always succeeds, the descriptor on places 20-29 only).
    rows = []
    for method, seeds in (("sl+map", [0, 1]), ("geometry", [-1])):
        for s, draw, place in itertools.product(seeds, (0, 1), range(40)):
            few = place < 20
            if method == "geometry":
                hit = place % 2 == 0 if few else True
            else:
                hit = few or place < 30
            rows.append(
                dict(
                    method=method, train_seed=s, seed=draw, session="t", view="all", place=place,
                    n_poles=4 if few else 12, spl_share=0.0, median_range=np.nan if place == 39 else 12.0,
                    regularity=0.1, found=True, error_m=0.1 if hit else 50.0, yaw_error_deg=0.0,
                )
            )  # fmt: skip
    frame = summary.outcome_columns(pd.DataFrame(rows), [1.0])
    table = summary.versus_geometry_table(frame, ["sl+map", "geometry"], 1.0, 400, 0.95, 0, min_places=15)
    assert set(table["method"]) == {"sl+map"} and set(table["by"]) == set(summary.AMBIGUITY)
    poles = table[table["by"] == "observed_poles"].set_index("bin_low")
    four, twelve = poles.loc[4.0], poles.loc[10.0]
    assert four["places_per_draw"] == 20 and twelve["places_per_draw"] == 20
    assert four["diff"] == pytest.approx(50.0) and four["method_success"] == 100 and four["geometry_success"] == 50
    assert twelve["diff"] == pytest.approx(-50.0) and twelve["geometry_success"] == 100
    # McNemar's discordant counts over 2 training seeds x 2 draws: 10 places each way
    assert (four["mcnemar_b"], four["mcnemar_c"]) == (40, 0) and (twelve["mcnemar_b"], twelve["mcnemar_c"]) == (0, 40)
    assert four["verdict"] == "sl+map ahead" and twelve["verdict"] == "geometry ahead"
    assert four["ci_low"] > 0 and twelve["ci_high"] < 0
    empty = poles.drop(index=[4.0, 10.0])
    assert (empty["places_per_draw"] == 0).all() and empty["too_few"].all() and empty["diff"].isna().all()
    assert (empty["verdict"] == "too few").all()
    ranges = table[table["by"] == "median_range_m"]
    assert ranges["places_per_draw"].sum() == 39  # a place without a range is in no bin
    same = summary.versus_geometry_table(frame.assign(method="geometry"), ["geometry"], 1.0, 400, 0.95, 0, 15)
    assert same.empty  # geometry is never compared with itself


def test_localize_configuration_is_checked():
    assert load_config("paper").localize == LocalizeConfig()
    for key, value in (("stride_m", 0.0), ("top_k", 0), ("success_m", [2.0, 1.0]), ("draws", -1), ("views", ["x"])):
        with pytest.raises(ConfigError, match=f"localize.{key}"):
            load_config("quick", overrides={f"localize.{key}": value})


def test_the_recall_a_reliable_fix_needs_is_the_first_bin_from_which_every_method_succeeds():
    rows = []
    for method, success in (("sl", [0, 10, 95, 99, 80, 100]), ("cl", [0, 5, 92, 100, 100, 100])):
        for low, value in zip([0, 1, 2, 3, 4, 6], success):
            rows.append(
                {"session": "t", "view": "all", "method": method, "by": "correct_in_top_k", "bin_low": low}
                | {"bin_high": low + 1, "places_per_draw": 30, "too_few": False, "success_1m": float(value)}
            )
    frame = pd.DataFrame(rows)
    assert summary.reliable_fix(frame, 1.0)["correct_needed"].tolist() == [6.0]  # sl's 80 at 4 breaks 2 and 3
    frame.loc[(frame["method"] == "sl") & (frame["bin_low"] == 4), "too_few"] = True  # a bin without a number
    assert summary.reliable_fix(frame, 1.0)["correct_needed"].tolist() == [2.0]
    frame["success_1m"] = 50.0
    assert np.isnan(summary.reliable_fix(frame, 1.0)["correct_needed"].iloc[0])


def _map_verified_loop(observed, candidates, positions, inlier_m, min_inliers):
    """map_verified by hand: every candidate pair that agrees, its pose, its inliers over the whole
    map (nearest landmark within inlier_m), the most inliers then the smallest residual then the first;
    the runner-up the most inliers of a pose more than DISTINCT_M / DISTINCT_DEG from the best."""
    n, k = candidates.shape[:2]
    scored = []
    for i in range(n):
        for j in range(i + 1, n):
            if np.linalg.norm(observed[j] - observed[i]) < MIN_BASELINE_M:
                continue
            for a in range(k):
                for b in range(k):
                    sep = np.linalg.norm(candidates[j, b] - candidates[i, a])
                    if abs(sep - np.linalg.norm(observed[j] - observed[i])) > 2 * inlier_m:
                        continue
                    v, w = observed[j] - observed[i], candidates[j, b] - candidates[i, a]
                    yaw = float(wrap(np.arctan2(w[1], w[0]) - np.arctan2(v[1], v[0])))
                    t = (candidates[i, a] + candidates[j, b]) / 2 - rotation(yaw) @ ((observed[i] + observed[j]) / 2)
                    inliers, residual = 0, 0.0
                    for p in observed:
                        d = np.min(np.linalg.norm(positions - (rotation(yaw) @ p + t), axis=1))
                        if d <= inlier_m:
                            inliers, residual = inliers + 1, residual + d
                    scored.append((inliers, residual, yaw, t))
    best = max(range(len(scored)), key=lambda h: (scored[h][0], -scored[h][1], -h))
    inliers, _, yaw, t = scored[best]
    others = [
        s[0] for s in scored if np.hypot(*(s[3] - t)) > DISTINCT_M or abs(np.degrees(wrap(s[2] - yaw))) > DISTINCT_DEG
    ]
    return inliers, max(others, default=0), inliers >= min_inliers


@settings(max_examples=25, deadline=None)
@given(poses, st.integers(3, 6), st.integers(2, 3), st.integers(0, 2**31 - 1))
def test_map_verified_ransac_equals_an_explicit_loop_on_a_small_map(pose, n_true, k, seed):
    rng = np.random.default_rng(seed)
    x, y, yaw = pose
    positions = rng.uniform(-40, 40, (25, 2)) + [x, y]  # a small map
    seen = rng.choice(25, n_true, replace=False)
    observed = to_robot(positions[seen], x, y, yaw) + rng.normal(0, 0.05, (n_true, 2))
    candidates = positions[rng.integers(0, 25, (n_true, k))]  # each pole's top K by some descriptor
    candidates[np.arange(n_true), rng.integers(0, k, n_true)] = positions[seen]
    stars = Constellation(positions, max_separation_m=200.0)
    fix = map_verified(observed, candidates, stars, 0.5, 3, 20000, np.random.default_rng(0))
    inliers, runner_up, found = _map_verified_loop(observed, candidates, positions, 0.5, 3)
    assert (fix.inliers, fix.runner_up, fix.found) == (inliers, runner_up, found)
    if found:
        held = np.flatnonzero(fix.matches >= 0)
        yaw_ls, t_ls = fit_rigid(observed[held], positions[fix.matches[held]])
        assert (fix.x, fix.y, fix.yaw) == (float(t_ls[0]), float(t_ls[1]), float(wrap(yaw_ls)))


def test_verification_against_the_map_counts_the_poles_a_descriptor_missed():
    """Five poles in view; the descriptor has the right landmark in the top K of three only. Counted
    against the candidates the best pose has 3 inliers; against the whole map all 5."""
    rng = np.random.default_rng(3)
    positions = rng.uniform(-50, 50, (60, 2))
    seen = np.array([1, 7, 12, 30, 44])
    observed = to_robot(positions[seen], 5.0, -3.0, 0.7)
    candidates = positions[rng.integers(0, 60, (5, 3))]
    candidates[:3, 0] = positions[seen[:3]]
    candidates[3:] = positions[[50, 51, 52]]  # wrong ones for the last two
    stars = Constellation(positions, max_separation_m=200.0)
    alone = ransac(observed, candidates, 0.5, 3, 20000, np.random.default_rng(0))
    verified = map_verified(observed, candidates, stars, 0.5, 3, 20000, np.random.default_rng(0))
    assert alone.inliers == 3 and verified.inliers == 5
    assert list(verified.matches) == list(seen)
    assert verified.hypotheses == alone.hypotheses  # the same hypotheses, verified otherwise


def test_a_fix_with_more_inliers_ranks_higher_and_its_margin_is_over_the_other_pose():
    """Two constellations fit the poles: the true one (4 inliers) and a shifted copy holding 3 of
    them. The fix is the true pose; its margin is 4 - 3; with the copy gone the margin is 4."""
    true = np.array([[0.0, 0.0], [6.0, 0.0], [0.0, 8.0], [7.0, 9.0]])
    copy = true[:3] + [40.0, 0.0]
    observed = to_robot(true, 2.0, 1.0, 0.3)
    candidates = np.stack(
        [np.stack([t, c]) for t, c in zip(true[:3], copy, strict=True)] + [np.stack([true[3], true[3]])]
    )
    with_copy = Constellation(np.vstack([true, copy]), max_separation_m=100.0)
    fix = map_verified(observed, candidates, with_copy, 0.5, 3, 20000, np.random.default_rng(0))
    assert fix.found and np.hypot(fix.x - 2.0, fix.y - 1.0) < 1e-9 and (fix.inliers, fix.runner_up) == (4, 3)
    assert fix.margin == 1
    alone = map_verified(observed, candidates, Constellation(true, 100.0), 0.5, 3, 20000, np.random.default_rng(0))
    assert (alone.inliers, alone.margin) == (4, 4)


def test_the_wrong_fix_tradeoff_by_hand():
    """Six places: margins 5, 4, 3, 2, 1 of fixes (the 2 and the 4 wrong), one without a fix."""
    frame = pd.DataFrame(
        {
            "session": "t",
            "view": "all",
            "method": "cl",
            "train_seed": 0,
            "seed": 0,
            "place": range(6),
            "found": [True, True, True, True, True, False],
            "margin": [5, 4, 3, 2, 1, 0],
            "success_1m": [True, False, True, False, True, False],
            "wrong_fix": [False, True, False, True, False, False],
        }
    )
    curve, budgets = summary.tradeoff_table(frame, ["cl"], 1.0)
    by = curve.set_index("min_margin")
    assert list(by.index) == [1, 2, 3, 4, 5]
    assert by.loc[1, ["accepted", "success", "wrong_fix"]].tolist() == pytest.approx([500 / 6, 300 / 6, 200 / 6])
    assert by.loc[5, ["accepted", "success", "wrong_fix"]].tolist() == pytest.approx([100 / 6, 100 / 6, 0.0])
    row = budgets.iloc[0]
    assert row["success_at_wrong_1pct"] == pytest.approx(100 / 6) and row["min_margin_at_wrong_1pct"] == 5


@settings(max_examples=40, deadline=None)
@given(poses, st.integers(0, 2**31 - 1))
def test_a_planted_pose_is_recovered_from_two_correspondences(pose, seed):
    """Two poles in view whose first candidates are their landmarks: the pose exactly (no noise),
    with nothing else needed; a wrong first candidate at another separation gives no fix."""
    rng = np.random.default_rng(seed)
    x, y, yaw = pose
    positions = rng.uniform(-60, 60, (30, 2)) + [x, y]
    a, b = 3, 17
    if np.linalg.norm(positions[a] - positions[b]) < 2 * MIN_BASELINE_M:
        return
    observed = to_robot(positions[[a, b]], x, y, yaw)
    candidates = positions[rng.integers(0, 30, (2, 4))]
    candidates[:, 0] = positions[[a, b]]
    stars = Constellation(positions, max_separation_m=300.0)
    fix = top_pair_fix(observed, candidates, stars, 0.5)
    assert fix.found and fix.inliers >= 2 and list(fix.matches) == [a, b]
    assert np.hypot(fix.x - x, fix.y - y) < 1e-6 and abs(wrap(fix.yaw - yaw)) < 1e-9
    wrong = candidates.copy()
    far = np.argmax(
        np.abs(np.linalg.norm(positions - positions[a], axis=1) - np.linalg.norm(observed[1] - observed[0]))
    )
    wrong[1, 0] = positions[far]
    assert not top_pair_fix(observed, wrong, stars, 0.5).found
    assert not top_pair_fix(observed[:1], candidates[:1], stars, 0.5).found


def test_regularity_is_one_for_a_row_at_one_spacing_and_lower_for_a_scatter():
    row = np.stack([np.arange(6) * 12.0, np.zeros(6)], axis=1)
    assert summary.regularity(row) == pytest.approx(1.0)
    uneven = np.array([[0.0, 0.0], [1.0, 0.0], [20.0, 0.0], [21.0, 3.0], [50.0, 40.0]])
    d = [1.0, 1.0, np.hypot(1, 3), np.hypot(1, 3), np.hypot(29, 37)]  # each pole's nearest neighbour
    assert summary.regularity(uneven) == pytest.approx(max(0.0, 1 - np.std(d) / np.mean(d)))
    assert np.isnan(summary.regularity(row[:2]))


def _turning_route():
    """Five scans 2 m apart along a quarter circle's chords, heading changing by 0.2 rad per scan."""
    yaw = np.arange(5) * 0.2
    xy = np.cumsum(np.stack([2 * np.cos(yaw), 2 * np.sin(yaw)], axis=1), axis=0)
    return pd.DataFrame({"session": "s", "utime": np.arange(5), "x": xy[:, 0], "y": xy[:, 1], "yaw": yaw})


def test_a_views_poles_keep_their_rows_in_the_whole_observation_table():
    # A view keeps some observations; their `row` must still index the whole table (its images and
    # embeddings), not the view's own positions, or every pole is described by another's image.
    scans = pd.DataFrame({"session": "s", "utime": [0, 1], "x": [0.0, 1.0], "y": 0.0, "yaw": 0.0})
    obs = pd.DataFrame(
        {
            "obs_id": [10, 11, 12, 13, 14],
            "session": "s",
            "utime": [0, 1, 1, 1, 1],
            "track_id": [1, 2, 3, 4, 5],
            "landmark_id": -1,
            "x": [5.0, 6.0, 7.0, 8.0, 9.0],
            "y": 1.0,
            "range": 5.0,
            "is_spl": [False, False, True, False, True],
        }
    )
    where = pd.DataFrame({"place": [0], "session": "s", "utime": [1], "x": [1.0], "y": [0.0], "yaw": [0.0]})
    spl = observed_poles(where, scans, view_of(obs, obs["is_spl"].to_numpy()), window=1)
    assert spl["obs_id"].tolist() == [12, 14] and spl["row"].tolist() == [2, 4]
    np.testing.assert_array_equal(obs["obs_id"].to_numpy()[spl["row"]], spl["obs_id"])
    every = observed_poles(where, scans, obs, window=1)
    assert every["row"].tolist() == [1, 2, 3, 4]


def test_a_window_in_metres_holds_the_scans_of_that_travel_and_perfect_odometry_is_the_true_frame():
    scans = _turning_route()
    pole = np.array([[10.0, 12.0]])
    obs = pd.DataFrame(
        {
            "obs_id": np.arange(5),
            "session": "s",
            "utime": np.arange(5),
            "track_id": np.arange(5),  # one track per scan: every scan's pole is kept
            "landmark_id": -1,
            "x": pole[0, 0] + np.arange(5),
            "y": pole[0, 1],
            "range": 10.0,
            "is_spl": False,
        }
    )
    last = scans.iloc[-1]
    where = pd.DataFrame({"place": [0], "session": "s", "utime": [4], "x": [last.x], "y": [last.y], "yaw": [last.yaw]})
    held = observed_poles(where, scans, obs, window=1, window_m=4.5)  # 4 m back: scans 2, 3 and 4
    assert held["obs_id"].tolist() == [2, 3, 4]
    c, s = np.cos(last.yaw), np.sin(last.yaw)  # by hand: world -> the place's frame
    dx, dy = obs["x"].to_numpy()[2:] - last.x, obs["y"].to_numpy()[2:] - last.y
    np.testing.assert_allclose(
        held[["rx", "ry"]].to_numpy(), np.stack([c * dx + s * dy, -s * dx + c * dy], 1), atol=1e-9
    )
    noisy = observed_poles(where, scans, obs, 1, 4.5, Odometry(0.05, 1.0, seed=3))
    again = observed_poles(where, scans, obs, 1, 4.5, Odometry(0.05, 1.0, seed=3))
    np.testing.assert_array_equal(noisy[["rx", "ry"]].to_numpy(), again[["rx", "ry"]].to_numpy())  # seeded
    np.testing.assert_allclose(noisy[["rx", "ry"]].to_numpy()[-1], held[["rx", "ry"]].to_numpy()[-1], atol=1e-12)
    drift = np.hypot(*(noisy[["rx", "ry"]].to_numpy() - held[["rx", "ry"]].to_numpy()).T)
    assert drift[0] > drift[1] > 0  # the earliest scan's pole has travelled through the most noisy steps


@settings(max_examples=30, deadline=None)
@given(st.floats(-3, 3), st.integers(0, 2**31 - 1))
def test_noiseless_odometry_poses_are_the_true_relative_poses(turn, seed):
    rng = np.random.default_rng(seed)
    yaw = np.cumsum(rng.uniform(-0.3, 0.3, 6)) + turn
    xy = np.cumsum(rng.uniform(0.5, 3.0, (6, 1)) * np.stack([np.cos(yaw), np.sin(yaw)], axis=1), axis=0)
    poses = np.column_stack([xy, yaw])
    relative = odometry_poses(poses, Odometry(), np.random.default_rng(0))
    c, s = np.cos(yaw[-1]), np.sin(yaw[-1])
    d = xy - xy[-1]
    expected = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], wrap(yaw - yaw[-1])])
    np.testing.assert_allclose(relative, expected, atol=1e-9)


def test_the_distance_to_a_first_fix_by_hand():
    """Places 20 m apart, successes at the third and the fifth: from place 0 the robot drives 40 m,
    from 1 20 m, from 2 0, from 3 20, from 4 0; from 5 it is never fixed."""
    where = pd.DataFrame({"session": "t", "place": range(6), "route_m": np.arange(6) * 20.0})
    frame = pd.DataFrame(
        {
            "session": "t",
            "view": "all",
            "method": "cl",
            "train_seed": 0,
            "seed": 0,
            "place": range(6),
            "success_1m": [False, False, True, False, True, False],
        }
    )
    row = summary.first_fix_table(frame, where, ["cl"], 1.0).iloc[0]
    assert row["starts"] == 6 and row["median_m_to_first_fix"] == 20.0
    assert row["p90_m_to_first_fix"] == pytest.approx(np.quantile([40, 20, 0, 20, 0], 0.9))
    assert row["never_fixed"] == pytest.approx(100 / 6)
