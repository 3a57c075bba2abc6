"""Localization tables from per-place outcomes: success, no fix, wrong fix, errors, and paired.

`places.parquet` holds one row per (method, training seed, draw, view, place); every table has a block
per test session and view (`all` poles in view, or only the `spl` ones). For a group of rows the
outcomes form a cube over (training seeds, draws, places), resampled by spl/retrieval/paired.py's
hierarchical bootstrap (every source the study varies: the encoder, which observation is each
landmark's database entry, which places). A place is a success at threshold d when the method gave
a fix within d metres and `YAW_DEG` of the true pose; a wrong fix is a fix that is no success at
the loosest threshold. A cell with fewer than `min_places` places per (seed, draw) shows "too few"
(NaN and `too_few` true), not a number.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from spl.retrieval import paired

YAW_DEG = 5.0
GEOMETRY = "geometry"
#: A descriptor's hypotheses verified against the whole map, as geometry's are: "<method>+map".
MAP_VERIFIED = "+map"
#: The wrong-fix rates a robot may accept, for `tradeoff_table`'s success at each.
WRONG_FIX_BUDGETS = (1.0, 0.1)


#: ... and where that finds no 3-pole fix, two poles whose first candidates agree: "<method>+map2".
TWO_POLE = "+map2"


def map_verified(method: str) -> str:
    return method + MAP_VERIFIED


def two_pole(method: str) -> str:
    return method + TWO_POLE


def base_method(method: str) -> str:
    """The descriptor a localization method's name starts with ("sl+map2" -> "sl")."""
    for suffix in (TWO_POLE, MAP_VERIFIED):
        if method.endswith(suffix):
            return method.removesuffix(suffix)
    return method


#: Breakdowns of success at 1 m: by the poles observed at the place, the share of them that are SPL
#: observations, their median range, and how many of them the method retrieved within its top K.
#: Bins are [edge, next edge); a place without a pole has no SPL share or range and is in no bin of those.
BREAKDOWNS = {
    "observed_poles": ("n_poles", [0, 2, 3, 4, 6, 10, 15, 20, np.inf]),
    "spl_share": ("spl_share", [0.0, 0.25, 0.5, 0.75, 1.0 + 1e-9]),
    "median_range_m": ("median_range", [0.0, 10.0, 15.0, 20.0, 25.0, np.inf]),
    "correct_in_top_k": ("correct_top_k", [0, 1, 2, 3, 4, 6, 10, np.inf]),
    "regularity": ("regularity", [0.0, 0.25, 0.5, 0.75, 1.0 + 1e-9]),
}


def regularity(points: np.ndarray) -> float:
    """How evenly spaced the poles in view are: 1 - the coefficient of variation of each pole's
    distance to its nearest neighbour, clipped to [0, 1] (a row of lamp posts at one spacing is
    near 1, a scatter near 0; NaN with fewer than 3 poles). Where it is high, many stretches of the
    map look alike to pole geometry alone."""
    points = np.asarray(points, np.float64)
    if len(points) < 3:
        return np.nan
    d = np.hypot(points[:, None, 0] - points[None, :, 0], points[:, None, 1] - points[None, :, 1])
    np.fill_diagonal(d, np.inf)
    nearest = d.min(axis=1)
    return float(np.clip(1.0 - nearest.std() / nearest.mean(), 0.0, 1.0)) if nearest.mean() > 0 else np.nan


def outcome_columns(frame: pd.DataFrame, thresholds: list[float]) -> pd.DataFrame:
    """`frame` (per place: found, error_m, yaw_error_deg) with success_<d>m and wrong_fix added."""
    out = frame.copy()
    close_yaw = out["yaw_error_deg"].to_numpy() <= YAW_DEG
    for d in thresholds:
        out[success_column(d)] = out["found"].to_numpy() & (out["error_m"].to_numpy() <= d) & close_yaw
    out["wrong_fix"] = out["found"].to_numpy() & ~out[success_column(max(thresholds))].to_numpy()
    out["no_fix"] = ~out["found"].to_numpy()
    return out


def success_column(threshold: float) -> str:
    return f"success_{threshold:g}m"


def cube(frame: pd.DataFrame, column: str, seeds, draws, places) -> np.ndarray:
    """(seeds, draws, places) of a 0/1 column; NaN where a place has no row."""
    out = np.full((len(seeds), len(draws), len(places)), np.nan)
    keys = frame["session"].astype(str) + ":" + frame["place"].astype(str)
    out[
        np.searchsorted(seeds, frame["train_seed"].to_numpy()),
        np.searchsorted(draws, frame["seed"].to_numpy()),
        np.searchsorted(places, keys.to_numpy()),
    ] = frame[column].to_numpy(np.float64)
    return out


def _units(frame: pd.DataFrame):
    keys = (frame["session"].astype(str) + ":" + frame["place"].astype(str)).to_numpy()
    return np.unique(frame["train_seed"]), np.unique(frame["seed"]), np.unique(keys)


def rate(frame: pd.DataFrame, column: str, n_resamples: int, level: float, seed: int) -> tuple[float, float, float]:
    """(mean %, interval low, high) of a 0/1 column over the rows' cube."""
    if frame.empty:
        return np.nan, np.nan, np.nan
    c = cube(frame, column, *_units(frame))
    means = paired.cube_means(c, n_resamples, np.random.default_rng(seed))
    low, high = paired.interval(means, level)
    return float(np.nanmean(c)) * 100.0, low * 100.0, high * 100.0


def summary_table(
    places: pd.DataFrame, methods: list[str], thresholds: list[float], n_resamples: int, level: float, seed: int
) -> pd.DataFrame:
    """Per test session and method: places, success at each threshold, no-fix and wrong-fix rates
    (with intervals), the median position and yaw error of the fixes."""
    rows = []
    for (session, view, method), g in _by_session_method(places, methods):
        seeds, draws, units = _units(g)
        row = {"session": session, "view": view, "method": method, "places": len(units), "train_seeds": len(seeds)}
        row["draws"] = len(draws)
        for i, column in enumerate([*map(success_column, thresholds), "no_fix", "wrong_fix"]):
            row[column], row[f"{column}_ci_low"], row[f"{column}_ci_high"] = rate(
                g, column, n_resamples, level, seed + i
            )
        fixes = g[g["found"]]
        row["fixes"] = len(fixes)
        row["median_error_m"] = float(fixes["error_m"].median()) if len(fixes) else np.nan
        row["median_yaw_error_deg"] = float(fixes["yaw_error_deg"].median()) if len(fixes) else np.nan
        row["median_hypotheses"] = float(g["hypotheses"].median())
        row["mean_observed_poles"] = float(g["n_poles"].mean())
        row["mean_mapped_poles"] = float(g["n_mapped"].mean())  # of them, landmarks of the draw's database
        rows.append(row)
    return pd.DataFrame(rows)


def breakdown_table(
    places: pd.DataFrame,
    methods: list[str],
    threshold: float,
    n_resamples: int,
    level: float,
    seed: int,
    min_places: int,
) -> pd.DataFrame:
    """Success at `threshold` per session, method, breakdown (BREAKDOWNS) and bin, with the places
    per (seed, draw) in the bin; fewer than `min_places` shows too few."""
    rows, column = [], success_column(threshold)
    for (session, view, method), g in _by_session_method(places, methods):
        seeds, draws, _ = _units(g)
        for name, (field, edges) in BREAKDOWNS.items():
            if field == "correct_top_k" and method == GEOMETRY:
                continue  # the geometry baseline retrieves nothing
            if field not in g.columns:
                continue  # places of a run made before 08 recorded it
            bins = _bin_of(g[field], edges)
            for b in range(len(edges) - 1):
                low, high = edges[b], edges[b + 1]
                mine = g[bins == b]
                n = len(mine) / (len(seeds) * len(draws))
                row = {"session": session, "view": view, "method": method, "by": name, "bin_low": low}
                row["bin_high"] = high
                row.update(places_per_draw=n, too_few=bool(n < min_places))
                mean, lo, hi = rate(mine, column, n_resamples, level, seed) if n >= min_places else (np.nan,) * 3
                row.update({column: mean, f"{column}_ci_low": lo, f"{column}_ci_high": hi})
                rows.append(row)
    return pd.DataFrame(rows)


def paired_table(
    places: pd.DataFrame,
    pairs: list[tuple[str, str]],
    thresholds: list[float],
    n_resamples: int,
    level: float,
    seed: int,
) -> pd.DataFrame:
    """A - B of success at each threshold on the same places (a method with one training seed is
    paired with every seed of the other), with McNemar's exact test at the middle threshold on
    each (seed, draw)'s places: discordant counts summed, p median and max."""
    rows = []
    for (session, view), mine in places.groupby(["session", "view"], sort=False):
        for a, b in pairs:
            ga, gb = mine[mine["method"] == a], mine[mine["method"] == b]
            if ga.empty or gb.empty:
                continue
            row = {"session": session, "view": view, "method_a": a, "method_b": b}
            for i, d in enumerate(thresholds):
                ca, cb = _paired_cubes(ga, gb, success_column(d))
                stats = paired.paired_difference(ca, cb, n_resamples, level, seed=seed + i)
                row.update({f"diff_{success_column(d)}": stats["diff"]})
                row.update({f"diff_{success_column(d)}_ci_low": stats["ci_low"]})
                row.update({f"diff_{success_column(d)}_ci_high": stats["ci_high"]})
            ca, cb = _paired_cubes(ga, gb, success_column(thresholds[len(thresholds) // 2]))
            held = np.isfinite(ca) & np.isfinite(cb)
            row["places"] = int(held[0, 0].sum())
            row.update(paired.mcnemar_per_run(np.where(held, ca, np.nan), np.where(held, cb, np.nan)))
            rows.append(row)
    return pd.DataFrame(rows)


#: What makes a place ambiguous to pole geometry alone (BREAKDOWNS that are the place's own, the
#: same for every method): where `versus_geometry_table` compares a descriptor with geometry.
AMBIGUITY = ("observed_poles", "regularity", "spl_share", "median_range_m")


def versus_geometry_table(
    places: pd.DataFrame,
    methods: list[str],
    threshold: float,
    n_resamples: int,
    level: float,
    seed: int,
    min_places: int,
) -> pd.DataFrame:
    """Where a descriptor beats geometry: each method's success at `threshold` less the geometry
    baseline's on the same places, per session, view, AMBIGUITY breakdown and bin, with the paired
    bootstrap interval, both successes and McNemar's discordant counts summed over (seed, draw)s.
    A bin with fewer than `min_places` places shows too few; `verdict` says which is ahead where
    the interval excludes 0."""
    rows, column = [], success_column(threshold)
    for (session, view), mine in places.groupby(["session", "view"], sort=False):
        geometry = mine[mine["method"] == GEOMETRY]
        if geometry.empty:
            continue
        for method in methods:
            ours = mine[mine["method"] == method]
            if method == GEOMETRY or ours.empty:
                continue
            for name in AMBIGUITY:
                field, edges = BREAKDOWNS[name]
                if field not in mine.columns:
                    continue  # places of a run made before 08 recorded it
                bin_a, bin_b = (_bin_of(g[field], edges) for g in (ours, geometry))
                for b in range(len(edges) - 1):
                    row = {"session": session, "view": view, "method": method, "by": name}
                    row.update(bin_low=edges[b], bin_high=edges[b + 1])
                    sa, sb = ours[bin_a == b], geometry[bin_b == b]
                    ca, cb = _paired_cubes(sa, sb, column) if len(sa) and len(sb) else (np.zeros((0, 0, 0)),) * 2
                    held = np.isfinite(ca) & np.isfinite(cb)
                    n = int(held[0, 0].sum()) if held.size else 0
                    row.update(places_per_draw=n, too_few=bool(n < min_places))
                    stats = dict.fromkeys(("diff", "ci_low", "ci_high", "method_success", "geometry_success"))
                    verdict, b_count, c_count = "too few", 0, 0
                    if n >= min_places:
                        ca, cb = np.where(held, ca, np.nan), np.where(held, cb, np.nan)
                        stats.update(paired.paired_difference(ca, cb, n_resamples, level, seed=seed))
                        stats.update(
                            method_success=float(np.nanmean(ca)) * 100, geometry_success=float(np.nanmean(cb)) * 100
                        )
                        b_count = int(((ca == 1) & (cb == 0)).sum())
                        c_count = int(((ca == 0) & (cb == 1)).sum())
                        verdict = _ahead(stats["ci_low"], stats["ci_high"], method)
                    row.update(stats)
                    row.update(mcnemar_b=b_count, mcnemar_c=c_count, verdict=verdict)
                    rows.append(row)
    return pd.DataFrame(rows, columns=VERSUS_GEOMETRY_COLUMNS)


VERSUS_GEOMETRY_COLUMNS = [
    "session", "view", "method", "by", "bin_low", "bin_high", "places_per_draw", "too_few",
    "diff", "ci_low", "ci_high", "method_success", "geometry_success", "mcnemar_b", "mcnemar_c", "verdict",
]  # fmt: skip


def _bin_of(values: pd.Series, edges) -> np.ndarray:
    """Each row's bin [edge, next edge) of `edges`; -1 where the value is NaN (no pole, no range)."""
    v = values.to_numpy(np.float64)
    return np.where(np.isfinite(v), np.searchsorted(edges, v, side="right") - 1, -1)


def _ahead(low: float, high: float, method: str) -> str:
    if low > 0:
        return f"{method} ahead"
    if high < 0:
        return "geometry ahead"
    return "no difference shown"


def _paired_cubes(a: pd.DataFrame, b: pd.DataFrame, column: str) -> tuple[np.ndarray, np.ndarray]:
    draws = np.intersect1d(np.unique(a["seed"]), np.unique(b["seed"]))
    units = np.union1d(_units(a)[2], _units(b)[2])
    ca = cube(a[a["seed"].isin(draws)], column, np.unique(a["train_seed"]), draws, units)
    cb = cube(b[b["seed"].isin(draws)], column, np.unique(b["train_seed"]), draws, units)
    n = max(len(ca), len(cb))
    return np.repeat(ca, n // len(ca), axis=0), np.repeat(cb, n // len(cb), axis=0)


def _by_session_method(places: pd.DataFrame, methods: list[str]):
    """((session, view, method), rows) in the order sessions and views first appear, then `methods`."""
    for (session, view), mine in places.groupby(["session", "view"], sort=False):
        for method in methods:
            g = mine[mine["method"] == method]
            if len(g):
                yield (session, view, method), g


def reliable_fix(breakdown: pd.DataFrame, threshold: float, share: float = 90.0) -> pd.DataFrame:
    """Per session and view: the fewest poles retrieved within the top K at which every method's
    places succeed at `threshold` at least `share` % of the time, in that bin and every bin above
    it with enough places (NaN if none does)."""
    column = success_column(threshold)
    rows = []
    retrieved = breakdown[breakdown["by"] == "correct_in_top_k"]
    for (session, view), g in retrieved.groupby(["session", "view"], sort=False):
        worst = g[~g["too_few"]].groupby("bin_low")[column].min().sort_index()  # the weakest method per bin
        ok = (worst >= share)[::-1].cummin()[::-1]  # this bin and all above
        needed = float(ok[ok].index.min()) if ok.any() else np.nan
        rows.append({"session": session, "view": view, "correct_needed": needed})
    return pd.DataFrame(rows)


CURVE_COLUMNS = ["session", "view", "method", "min_margin", "accepted", "success", "wrong_fix"]


def tradeoff_table(places: pd.DataFrame, methods: list[str], threshold: float) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Success against wrong-fix rate as a fix is accepted only from a confidence (its margin: inliers
    less the runner-up's) up: (curve, one row per acceptance margin; budgets, the success at a
    wrong-fix rate of at most each of WRONG_FIX_BUDGETS %, NaN where no margin keeps it that low
    while fixing anything). Rates are % of every place (seeds, draws and places pooled)."""
    column = success_column(threshold)
    curves, budgets = [], []
    for (session, view, method), g in _by_session_method(places, methods):
        margin = np.where(g["found"].to_numpy(), g["margin"].to_numpy(np.float64), -np.inf)
        success, wrong = g[column].to_numpy(bool), g["wrong_fix"].to_numpy(bool)
        levels = np.unique(margin[np.isfinite(margin)])
        rows = []
        for level in levels:
            accepted = margin >= level
            rows.append(
                {
                    "session": session,
                    "view": view,
                    "method": method,
                    "min_margin": float(level),
                    "accepted": float(accepted.mean() * 100),
                    "success": float((accepted & success).mean() * 100),
                    "wrong_fix": float((accepted & wrong).mean() * 100),
                }
            )
        curve = pd.DataFrame(rows, columns=CURVE_COLUMNS)
        curves.append(curve)
        row = {"session": session, "view": view, "method": method, "outcomes": len(g)}  # places x seeds x draws
        for budget in WRONG_FIX_BUDGETS:
            kept = curve[curve["wrong_fix"] <= budget]
            best = kept.loc[kept["success"].idxmax()] if len(kept) and kept["success"].max() > 0 else None
            row[f"success_at_wrong_{budget:g}pct"] = float(best["success"]) if best is not None else np.nan
            row[f"min_margin_at_wrong_{budget:g}pct"] = float(best["min_margin"]) if best is not None else np.nan
        budgets.append(row)
    return pd.concat(curves, ignore_index=True) if curves else pd.DataFrame(), pd.DataFrame(budgets)


def first_fix_table(places: pd.DataFrame, where: pd.DataFrame, methods: list[str], threshold: float) -> pd.DataFrame:
    """The kidnapped robot keeps driving: from each place, the route distance to the first place at
    or after it with a success at `threshold` (places are `localize.stride_m` apart, so 0 means a
    fix at once). Per session, view and method over every start place, seed and draw: the median
    distance and its 90th percentile among the starts that are ever fixed, and the share never fixed
    before the route ends."""
    column = success_column(threshold)
    route = where.set_index(["session", "place"])["route_m"]
    rows = []
    for (session, view, method), g in _by_session_method(places, methods):
        distances, never = [], 0
        for _, run in g.groupby(["train_seed", "seed"], sort=False):
            run = run.assign(route_m=route.loc[list(zip(run["session"], run["place"], strict=True))].to_numpy())
            run = run.sort_values("route_m", kind="stable")
            at = run["route_m"].to_numpy(np.float64)
            ok = run[column].to_numpy(bool)
            # the next success at or after each place: a reversed running minimum of its route position
            next_at = np.minimum.accumulate(np.where(ok, at, np.inf)[::-1])[::-1]
            gap = next_at - at
            distances.append(gap[np.isfinite(gap)])
            never += int(np.isinf(gap).sum())
        found = np.concatenate(distances) if distances else np.zeros(0)
        total = len(found) + never
        rows.append(
            {
                "session": session,
                "view": view,
                "method": method,
                "starts": total,
                "median_m_to_first_fix": float(np.median(found)) if len(found) else np.nan,
                "p90_m_to_first_fix": float(np.quantile(found, 0.9)) if len(found) else np.nan,
                "never_fixed": 100.0 * never / total if total else np.nan,
            }
        )
    return pd.DataFrame(rows)
