"""Stage 08_localize: global localization (the kidnapped robot) from the poles in view.

For every test session, places along its route (spl/stages/localize/places.py); at each, every observed
pole's top `localize.top_k` database landmarks by each method's similarity (06_range_analysis's
database draws at the headline size, every training seed; the same descriptors 06 ranks), then a
2-D pose by RANSAC over the candidate pairs (spl/stages/localize/pose.py). The geometry-only baseline
(`localize.geometry`) reads no descriptor: every landmark is a candidate, hypotheses come from
landmark pairs at the observed separations and consensus from the whole map
(spl/stages/localize/constellation.py). Landmarks sit where 03_track put their training-session tracks.
Writes `places.parquet` (one row per method, training seed, draw and place: the poles observed,
how many the method retrieved, the fix and its errors), `localize_summary.csv`,
`localize_breakdown.csv`, `localize_paired.csv`, the confidence trade-off, the distance to a first
fix and `localize_versus_geometry.csv` (each method against geometry where geometry is ambiguous;
spl/stages/localize/summary.py).
"""

from __future__ import annotations

import itertools
import multiprocessing
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from spl.compute import parallel
from spl.config import HEADLINE_PAIR, Config
from spl.descriptors import registry
from spl.descriptors.methods import RowDescriptors, available_methods, descriptor, point_methods, training_seeds
from spl.descriptors.points import PointDescriptors
from spl.poles.observations import session_dataset_scans
from spl.retrieval import protocol
from spl.runs import catalog
from spl.runs.atomic import write_csv, write_parquet
from spl.runs.pipeline import StageContext, StageOutput
from spl.stages.localize import constellation, summary
from spl.stages.localize.places import Odometry, observed_poles, places, view_of
from spl.stages.localize.pose import map_verified, ransac, top_pair_fix, wrap

RANSAC_STREAM = 11  # a place's hypothesis subset: default_rng([seed, RANSAC_STREAM, draw, place index])


def input_fingerprint(config) -> dict:
    """The user's descriptors' code (`evaluate.extra_descriptors` outside this package)."""
    return registry.fingerprint(config)


def compute(ctx: StageContext) -> StageOutput:
    config, lc = ctx.config, ctx.config.localize
    # Places and their windows lie on the scans 03 cut observations from: another scan has none.
    scans = session_dataset_scans(catalog.scans(ctx.run), config.track.view_spacing_m)
    observations = catalog.observations(ctx.run)
    landmarks = catalog.landmarks(ctx.run).set_index("landmark_id")
    database, _ = catalog.draws(ctx.run)
    database = database[database["database"] == config.evaluate.database_size]
    draws = np.unique(database["seed"].to_numpy())
    draws = draws[: lc.draws] if lc.draws else draws
    where = pd.concat([places(scans, s, lc.stride_m) for s in config.test_sessions], ignore_index=True)
    odometry = Odometry(lc.odometry_translation, lc.odometry_yaw_deg_per_m, config.seed)
    seen = pd.concat(
        [
            observed_poles(
                where, scans, view_of(observations, _in_view(observations, view)), lc.window, lc.window_m, odometry
            ).assign(view=view)
            for view in lc.views
        ],
        ignore_index=True,
    )
    methods = available_methods(config, ctx.run)
    rows = np.concatenate([seen["row"].to_numpy(np.int64), database["row"].to_numpy(np.int64)])
    by_points = [descriptor(ctx.run, m) for m in point_methods(config, methods)]
    points = PointDescriptors(ctx.run, by_points, observations=observations, mapper=ctx.map)
    if by_points:
        points.start(rows)
    describer = RowDescriptors(ctx.run, rows, points)
    seconds = {}
    for method in methods:  # described here, once: a pool's worker could not start fpfh's own pool
        start = time.perf_counter()
        for _, k in training_seeds(config, method):
            describer.get(method, describer.rows, k)
        seconds[method] = time.perf_counter() - start
    tasks = [
        (method, train_seed, k, int(draw))
        for method in methods
        for train_seed, k in training_seeds(config, method)
        for draw in draws
    ]
    verified = [summary.map_verified(m) for m in methods] if lc.map_verified and len(seen) else []
    verified += [summary.two_pole(m) for m in methods] if lc.map_verified and lc.two_pole and len(seen) else []
    if lc.geometry and len(seen):
        tasks.insert(0, (summary.GEOMETRY, -1, 0, -1))  # the longest task first: the workers finish together
        methods = [*methods, *verified, summary.GEOMETRY]
    else:
        methods = [*methods, *verified]
    inputs = LocalizeInputs(Places(config, _place_groups(seen), seen, where), landmarks, database, draws, describer)
    workers = config.workers if "fork" in multiprocessing.get_all_start_methods() else 1
    try:
        results = parallel.imap(
            _localize_task,
            tasks,
            workers=workers,
            chunksize=1,
            progress=False,
            initializer=_share,
            initargs=(inputs,),
            backend=config.parallel,
        )
        done = list(results)
    finally:
        _SHARED.clear()
    outcomes = []
    for i in sorted(range(len(tasks)), key=lambda i: tasks[i][0] == summary.GEOMETRY):  # geometry's last
        frames, spent = done[i]
        outcomes += frames
        for method, part in spent.items():
            seconds[method] = seconds.get(method, 0.0) + part  # work, summed over the workers
    result = summary.outcome_columns(pd.concat(outcomes, ignore_index=True), list(lc.success_m))
    write_parquet(ctx.output("places.parquet"), result)
    ev = config.evaluate
    stats = dict(n_resamples=ev.bootstrap, level=ev.ci, seed=config.seed)
    table = summary.summary_table(result, methods, list(lc.success_m), **stats)
    localized = result.groupby("method").size()  # every row is one place localized once
    table["places_per_s"] = [localized[m] / max(seconds[m], 1e-9) for m in table["method"]]
    write_csv(ctx.output("localize_summary.csv"), table)
    middle = sorted(lc.success_m)[len(lc.success_m) // 2]
    breakdown = summary.breakdown_table(result, methods, middle, min_places=ev.min_queries, **stats)
    write_csv(ctx.output("localize_breakdown.csv"), breakdown)
    write_csv(
        ctx.output("localize_paired.csv"), summary.paired_table(result, _pairs(methods), list(lc.success_m), **stats)
    )
    write_csv(ctx.output("localize_first_fix.csv"), summary.first_fix_table(result, where, methods, middle))
    versus = summary.versus_geometry_table(result, methods, middle, min_places=ev.min_queries, **stats)
    write_csv(ctx.output("localize_versus_geometry.csv"), versus)
    curve, budgets = summary.tradeoff_table(result, methods, middle)
    write_csv(ctx.output("localize_confidence.csv"), curve)
    write_csv(ctx.output("localize_wrong_fix.csv"), budgets)
    out = StageOutput()
    out.counts = {
        "places": {s: int((where["session"] == s).sum()) for s in config.test_sessions},
        "poles_in_view_per_place": {
            view: round(float((seen["view"] == view).sum()) / max(len(where), 1), 2) for view in lc.views
        },
        "methods": methods,
        "draws": len(draws),
        "seconds_by_method": {m: round(s, 3) for m, s in seconds.items()},
    }
    if where.empty:
        ctx.warn(out, "no test-session place to localize")
    return out


@dataclass
class Places:
    """The places to localize under a run's configuration: `where` (one row per place on a test
    route, with its true pose), `seen` (the poles in view, one row per place and view) and `groups`
    (each (session, view, place)'s row indices into `seen`)."""

    config: Config
    groups: list[tuple[tuple[str, str, int], np.ndarray]]
    seen: pd.DataFrame
    where: pd.DataFrame


@dataclass(frozen=True)
class Candidates:
    """One method's retrieval against one database draw: the draw's entries (`db`, by landmark) and
    their positions, each seen pole's `top` candidates (indices into `db`) and `correct`, the rank of
    its own landmark (-1: not in the draw)."""

    db: pd.DataFrame
    positions: np.ndarray
    top: np.ndarray
    correct: np.ndarray


@dataclass
class LocalizeInputs:
    """What every localization task reads: the places, the map and draws, and every method's
    descriptors (made before the workers fork, which inherit them unpickled)."""

    places: Places
    landmarks: pd.DataFrame
    database: pd.DataFrame
    draws: np.ndarray
    describer: RowDescriptors


#: The localization tasks' inputs in this process (`_share`: each worker's initializer).
_SHARED: dict[str, LocalizeInputs] = {}


def _share(inputs: LocalizeInputs) -> None:
    _SHARED["inputs"] = inputs


def _localize_task(task: tuple[str, int, int, int]) -> tuple[list[pd.DataFrame], dict[str, float]]:
    """(the places of one method, training seed and draw, with its candidates only and, with
    `localize.map_verified`, verified against the whole map; or of the geometry baseline over every
    draw; the seconds each took)."""
    method, train_seed, k, draw = task
    inputs, start = _SHARED["inputs"], time.perf_counter()
    places = inputs.places
    if method == summary.GEOMETRY:
        frames = _geometry(places, inputs.landmarks, inputs.database, inputs.draws)
        return frames, {method: time.perf_counter() - start}
    db = inputs.database[inputs.database["seed"] == draw].sort_values("landmark_id", kind="stable")
    top, correct = _retrieve(inputs.describer, method, k, places.seen, db, places.config.localize.top_k)
    positions = inputs.landmarks.loc[db["landmark_id"], ["x", "y"]].to_numpy(np.float64)
    candidates = Candidates(db, positions, top, correct)
    retrieved = time.perf_counter()
    lc = places.config.localize
    label = (train_seed, draw)

    def outcomes(fixes, name):
        return _labelled(_outcomes(places, fixes, correct, db), name, *label)

    fixes = _fixes(places, candidates, draw)
    frames = [outcomes(fixes, method)]
    fixed = time.perf_counter()
    spent = {method: fixed - start}  # each: the retrieval and its own RANSAC
    if lc.map_verified:
        stars = _stars(positions, db, places.seen, lc.inlier_m)
        with_map = _fixes(places, candidates, draw, stars)
        frames.append(outcomes(with_map, summary.map_verified(method)))
        spent[summary.map_verified(method)] = (retrieved - start) + (time.perf_counter() - fixed)
        if lc.two_pole:
            paired = time.perf_counter()
            xy = places.seen[["rx", "ry"]].to_numpy(np.float64)
            two = {
                key: fix if fix.found else top_pair_fix(xy[index], positions[top[index]], stars, lc.inlier_m)
                for (key, index), fix in zip(places.groups, with_map.values(), strict=True)
            }
            frames.append(outcomes(two, summary.two_pole(method)))
            spent[summary.two_pole(method)] = spent[summary.map_verified(method)] + time.perf_counter() - paired
    return frames, spent


#: Each worker's maps (a Constellation per database draw), built once.
_MAPS: dict[tuple, constellation.Constellation] = {}


def _stars(positions: np.ndarray, db: pd.DataFrame, seen: pd.DataFrame, inlier_m: float):
    """The draw's landmark map as the geometry baseline verifies against it (kept per worker)."""
    key = tuple(db["landmark_id"])
    if key not in _MAPS:
        _MAPS.clear()  # one draw at a time is enough; a worker's tasks come draw by draw
        reach = 2 * float(seen["range"].max()) + 2 * inlier_m  # two poles in view are at most this apart
        _MAPS[key] = constellation.Constellation(positions, max_separation_m=reach)
    return _MAPS[key]


def _pairs(methods: list[str]) -> list[tuple[str, str]]:
    """CL against SL (the study's question; also verified against the map), then every method against
    the geometry baseline."""
    both = [HEADLINE_PAIR, tuple(summary.map_verified(m) for m in HEADLINE_PAIR)]
    pairs = [(a, b) for a, b in both if {a, b} <= set(methods)]
    return pairs + [(m, summary.GEOMETRY) for m in methods if m != summary.GEOMETRY and summary.GEOMETRY in methods]


def _geometry(places: Places, landmarks: pd.DataFrame, database: pd.DataFrame, draws) -> list[pd.DataFrame]:
    """The geometry-only baseline's places for every draw: computed once per distinct database (at
    the headline size 0 every draw holds every landmark, so one map serves them all)."""
    lc, seen = places.config.localize, places.seen
    xy = seen[["rx", "ry"]].to_numpy(np.float64)
    # two poles in view are at most twice the farthest observation apart
    reach = 2 * float(seen["range"].max()) + 2 * lc.inlier_m
    done: dict[tuple, pd.DataFrame] = {}
    out = []
    for draw in draws:
        db = database[database["seed"] == draw].sort_values("landmark_id", kind="stable")
        key = tuple(db["landmark_id"])
        if key not in done:
            positions = landmarks.loc[db["landmark_id"], ["x", "y"]].to_numpy(np.float64)
            stars = constellation.Constellation(positions, max_separation_m=reach)
            fixes = {
                place: constellation.localize(xy[index], stars, lc.inlier_m, lc.min_inliers, lc.max_hypotheses)
                for place, index in places.groups
            }
            done[key] = _outcomes(places, fixes, np.full(len(seen), -1), db)
        out.append(_labelled(done[key], summary.GEOMETRY, -1, draw))
    return out


def _in_view(observations: pd.DataFrame, view: str) -> np.ndarray:
    """Which observations a view keeps: every one (`all`) or the SPL ones (`spl`: few points, far)."""
    if view == "spl":
        return observations["is_spl"].to_numpy(bool)
    return np.ones(len(observations), bool)


def _place_groups(seen: pd.DataFrame) -> list[tuple[tuple[str, str, int], np.ndarray]]:
    """((session, view, place), row indices into `seen`) of every place that observed a pole."""
    keys = zip(seen["session"].astype(str), seen["view"].astype(str), seen["place"].astype(int))
    out: dict[tuple[str, str, int], list[int]] = {}
    for i, key in enumerate(keys):
        out.setdefault(key, []).append(i)
    return [(key, np.asarray(index, np.int64)) for key, index in out.items()]


def _retrieve(describer: RowDescriptors, method: str, k: int, seen: pd.DataFrame, db: pd.DataFrame, top_k: int):
    """(top (n, K) database indices by similarity, stable: ties keep the database's landmark order;
    correct (n,) the 0-based rank of each pole's own landmark, ties against it, -1 if unmapped)."""
    # an observation in view at several places (or in both views) is ranked once
    rows, back = np.unique(seen["row"].to_numpy(np.int64), return_inverse=True)
    query = describer.get(method, rows, k)
    entries = describer.get(method, db["row"].to_numpy(np.int64), k)
    sim = protocol.similarities(query, entries, describer.similarity(method, k))
    kk = min(top_k, sim.shape[1])
    top = np.argsort(-sim, axis=1, kind="stable")[:, :kk]
    column = {int(lm): j for j, lm in enumerate(db["landmark_id"])}
    landmark_of_row = np.zeros(len(rows), np.int64)
    landmark_of_row[back] = seen["landmark_id"].to_numpy(np.int64)
    own = np.array([column.get(int(lm), -1) for lm in landmark_of_row], np.int64)
    mapped = own >= 0
    correct = np.full(len(rows), -1, np.int64)
    if mapped.any():
        correct_sim = sim[np.flatnonzero(mapped), own[mapped]]
        correct[mapped] = (sim[mapped] >= correct_sim[:, None]).sum(axis=1) - 1
    return top[back], correct[back]


def _localize(places: Places, candidates: Candidates, method: str, train_seed: int, draw: int) -> pd.DataFrame:
    """One row per place of one method's candidates-only RANSAC: what it observed, how much of it the
    method retrieved, and the fix."""
    fixes = _fixes(places, candidates, draw)
    return _labelled(_outcomes(places, fixes, candidates.correct, candidates.db), method, train_seed, draw)


def _fixes(places: Places, candidates: Candidates, draw: int, stars=None) -> dict:
    """Each place's fix from the method's candidates: their hypotheses' consensus over the
    candidates, or over the whole map `stars` where given; keyed (session, view, place) in `groups`' order."""
    config, lc = places.config, places.config.localize
    xy = places.seen[["rx", "ry"]].to_numpy(np.float64)
    positions, top = candidates.positions, candidates.top
    fixes = {}
    for (session, view, place), index in places.groups:
        stream = [config.seed, RANSAC_STREAM, int(draw), int(place), _session_index(config, session)]
        args = (lc.inlier_m, lc.min_inliers, lc.max_hypotheses, np.random.default_rng(stream))
        if stars is None:
            fixes[session, view, place] = ransac(xy[index], positions[top[index]], *args)
        else:
            fixes[session, view, place] = map_verified(xy[index], positions[top[index]], stars, *args)
    return fixes


def _outcomes(places: Places, fixes: dict, correct: np.ndarray, db: pd.DataFrame) -> pd.DataFrame:
    """One row per (session, view, place) of `where`: the poles in view, those the method retrieved
    (`correct`: each pole's rank of its own landmark, -1 unmapped), the fix and its errors."""
    lc, seen, where, groups = places.config.localize, places.seen, places.where, places.groups
    truth = where.set_index(["session", "place"])
    in_db = np.isin(seen["landmark_id"].to_numpy(np.int64), db["landmark_id"].to_numpy())
    spl = seen["is_spl"].to_numpy(bool)
    ranges = seen["range"].to_numpy(np.float64)
    xy = seen[["rx", "ry"]].to_numpy(np.float64)
    rows = []
    for key, index in groups:
        session, view, place = key
        fix, t = fixes[key], truth.loc[(session, place)]
        rows.append(
            {
                "session": session,
                "view": view,
                "place": place,
                "n_poles": len(index),
                "n_mapped": int(in_db[index].sum()),
                "spl_share": float(spl[index].mean()),
                "median_range": float(np.median(ranges[index])),
                "regularity": summary.regularity(xy[index]),
                "correct_top1": int(((correct[index] >= 0) & (correct[index] < 1)).sum()),
                "correct_top_k": int(((correct[index] >= 0) & (correct[index] < lc.top_k)).sum()),
                "found": fix.found,
                "inliers": fix.inliers,
                "runner_up": fix.runner_up,
                "margin": fix.margin,
                "hypotheses": fix.hypotheses,
                "x": fix.x,
                "y": fix.y,
                "yaw": fix.yaw,
                "error_m": float(np.hypot(fix.x - t["x"], fix.y - t["y"])) if fix.found else np.nan,
                "yaw_error_deg": float(abs(np.degrees(wrap(fix.yaw - t["yaw"])))) if fix.found else np.nan,
            }
        )
    empty = {"n_poles": 0, "n_mapped": 0, "spl_share": np.nan, "median_range": np.nan, "regularity": np.nan}
    empty["correct_top1"] = 0
    empty.update(correct_top_k=0, found=False, inliers=0, runner_up=0, margin=0, hypotheses=0)
    empty.update(x=np.nan, y=np.nan, yaw=np.nan)
    empty.update(error_m=np.nan, yaw_error_deg=np.nan)
    for view, (session, place) in itertools.product(lc.views, zip(where["session"], where["place"])):
        if (session, view, int(place)) not in fixes:  # no pole in view there: no fix
            rows.append({"session": session, "view": view, "place": int(place), **empty})
    return pd.DataFrame(rows).sort_values(["session", "view", "place"], kind="stable").reset_index(drop=True)


def _labelled(frame: pd.DataFrame, method: str, train_seed: int, draw: int) -> pd.DataFrame:
    frame = frame.copy()
    frame.insert(0, "seed", int(draw))
    frame.insert(0, "train_seed", int(train_seed))
    frame.insert(0, "method", method)
    if method == summary.GEOMETRY:
        frame[["correct_top1", "correct_top_k"]] = -1  # it retrieves nothing
    return frame


def _session_index(config, session: str) -> int:
    return config.test_sessions.index(session)
