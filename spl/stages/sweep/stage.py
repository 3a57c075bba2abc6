"""Stage 07_range_sweep: the twin's landmarks observed again from chosen distances, then retrieved.

Real sessions observe each landmark from whatever distances the route passed at, mixed with
occlusion, season and pose error. The twin can hold all of that fixed: this stage rebuilds the
world the twin on disk was cast from (`spl.twin.writer.world_and_routes`, checked against its
`twin.json`), takes every landmark matched in the first test session
(`config.test_sessions[0]`, "the test session" below) whose track there is a true pole
standing in it (`sweep.max_landmarks` > 0: a seeded subset), places virtual sensors on
free ground of the test-session world at each of `sweep.distances_m` and `sweep.bearings`
bearings (spl/stages/sweep/positions.py), casts one scan per position with the sessions' sensor model
and observes the pole exactly as 03_track and 04_pole_image do, with the true and with the
detected centre (spl/stages/sweep/render.py). Every method's encoders then rank these observations
against 06_range_analysis's database draws (spl/stages/sweep/retrieval.py), and spl/stages/sweep/summary.py
turns the ranks into recall against distance and an effective range.

Poses are exact (no ground-truth error) and the scene is the test session's (its foliage, cars
and pedestrians): what changes along a curve is the distance alone.

Outputs (row i of observations.parquet is image i):

- `observations.parquet`: obs_id, landmark_id, pole_id, variant, distance, distance_index,
  bearing_index, bearing (sensor -> pole, rad), sensor_x, sensor_y, yaw, centre_x, centre_y,
  n_points, is_spl, occluded_share, detected, centre_error, ground_z, occupied_cells, rays;
- `images.npy`: uint8 (M, rows, cols); `ranks.parquet` (spl/stages/sweep/retrieval.py);
- `recall_by_distance.csv`, `points_by_distance.csv`, `effective_range.csv` and, with CL and
  SL, `paired_by_distance.csv` (CL - SL per distance).
"""

from __future__ import annotations

import contextlib
import os
import time

import numpy as np
import pandas as pd

from spl.compute import parallel
from spl.compute.parallel import progress_enabled
from spl.config import HEADLINE_PAIR, Config
from spl.descriptors import registry
from spl.descriptors.methods import descriptor_classes, point_methods
from spl.poles.landmarks import track_in_session
from spl.runs import catalog
from spl.runs.atomic import NpyRowWriter, atomic_path, write_csv, write_parquet
from spl.runs.pipeline import StageContext, StageOutput
from spl.stages.sweep import casting, points_grid, summary
from spl.stages.sweep.casting import OBS_COLUMNS, OCCLUDED_COLUMNS
from spl.stages.sweep.positions import SWEEP_STREAM, Probe, Surroundings, place_sensors
from spl.stages.sweep.render import VARIANTS
from spl.stages.sweep.retrieval import RANK_COLUMNS, sweep_ranks


def compute(ctx: StageContext) -> StageOutput:
    """Place, cast, observe, image and rank; tabulate recall against distance."""
    config, out = ctx.config, StageOutput()
    if config.data.source != "twin":
        ctx.warn(out, "the range sweep needs the twin's world (data.source is not 'twin'): nothing swept")
        _write_nothing_swept(ctx)
        return out
    t0 = time.perf_counter()
    from spl.twin.sensor_model import Caster

    world, routes, scene = _test_world(config)
    caster = Caster(scene, config.twin)
    targets, eligible = sweep_targets(ctx, world.poles)
    env = _surroundings(config, world, routes[_session_index(config)], caster)
    positions, unplaced = place_sensors(env, targets, config.sweep, config.seed)
    rays_per_scan = caster.pattern.laser.size
    del world, routes, env  # the workers cast from the scene alone
    t1 = time.perf_counter()
    observations, copies = _observe_all(ctx, caster, scene, positions, targets)
    del caster, scene
    t2 = time.perf_counter()
    ranks = sweep_ranks(ctx.run, config, observations, ctx.output("images.npy"))
    copy_ranks = sweep_ranks(ctx.run, config, copies, ctx.output("occluded_images.npy"))
    _tabulate(ctx, observations, ranks, out)
    _tabulate_points(ctx, observations, ranks, copies, copy_ranks, out)
    out.counts = {
        "eligible_landmarks": eligible,
        "landmarks": int(len(targets)),
        "positions": int(len(positions)),
        "unplaced_positions": int(unplaced),
        "observations": int(len(observations)),
        "occluded_copies": int(len(copies)),
        "detected_share": float(observations["detected"].mean()) if len(observations) else 0.0,
        "rays_cast_share": float(observations["rays"].sum() / max(len(observations), 1) / rays_per_scan),
        "seconds_world_and_placement": round(t1 - t0, 1),
        "seconds_scans": round(t2 - t1, 1),
        "seconds_retrieval": round(time.perf_counter() - t2, 1),
        # the sweep keeps each observation's image, not its points: no point-based baseline here
        "baselines_not_swept": point_methods(config, list(descriptor_classes(config))),
    }
    if unplaced:
        out.skipped = {"counts": {"positions without free ground (fewer bearings at that distance)": int(unplaced)}}
    return out


def input_fingerprint(config: Config) -> dict:
    """The twin the world is rebuilt from (its manifest), when the sessions are the twin's; the
    user's descriptors' code."""
    if config.data.source != "twin":
        return registry.fingerprint(config)
    path = config.data_root / "twin.json"
    return {"twin.json": path.read_text() if path.is_file() else None, **registry.fingerprint(config)}


# --------------------------------------------------------------------------- the world and targets


def _test_world(config: Config):
    """(world, routes, the test session's scene arrays), rebuilt as the twin on disk was cast."""
    from spl.twin.writer import check_written_by, world_and_routes

    check_written_by(config.data_root, config.twin, config.data.sessions, config.seed)
    world, routes = world_and_routes(config.twin, config.data.sessions, config.seed)
    return world, routes, world.scene(_session_index(config))


def sweep_session(config: Config) -> str:
    """The session whose world the sweep re-observes: the first test session."""
    return config.test_sessions[0]


def _session_index(config: Config) -> int:
    return config.data.sessions.index(sweep_session(config))


def _surroundings(config: Config, world, route, caster) -> Surroundings:
    from scipy.spatial import cKDTree

    from spl.twin.meshes import CLASS_ID

    poles = world.poles[world.poles[f"in_{sweep_session(config)}"].astype(bool)]
    trees = world.objects[world.objects["class"] == "tree"]
    uprights = np.vstack([poles[["x", "y"]].to_numpy(), trees[["x", "y"]].to_numpy()])
    return Surroundings(
        Probe(caster),
        world.terrain,
        CLASS_ID["ground"],
        cKDTree(uprights),
        route.xyz_w[:, :2],
        route.rpy_w[:, 2],
        (CLASS_ID["tree_crown"], CLASS_ID["tree_branch"], CLASS_ID["pole_attachment"]),
    )


def sweep_targets(ctx: StageContext, poles: pd.DataFrame) -> tuple[pd.DataFrame, int]:
    """(one row per swept landmark: its true pole and its test track's cut and ground; how many were eligible)."""
    config = ctx.config
    landmarks = catalog.landmarks(ctx.run)
    if "gt_pole_id" not in landmarks.columns or landmarks.empty:
        return pd.DataFrame(columns=["landmark_id", "pole_id"]), 0
    standing = poles[poles[f"in_{sweep_session(config)}"].astype(bool)]
    test_track = track_in_session(catalog.landmark_matches(ctx.run), sweep_session(config))
    landmarks = landmarks[landmarks["landmark_id"].isin(test_track.index)]
    landmarks = landmarks.assign(test_track_id=test_track.reindex(landmarks["landmark_id"]).to_numpy(np.int64))
    frame = landmarks[landmarks["gt_pole_id"] >= 0].merge(
        standing[["pole_id", "x", "y", "z_base", "height"]].rename(columns={"x": "pole_x", "y": "pole_y"}),
        left_on="gt_pole_id",
        right_on="pole_id",
    )
    tracks = catalog.tracks(ctx.run).set_index("track_id")
    test = tracks.loc[frame["test_track_id"].to_numpy()]
    frame = frame.assign(
        cut_radius=test["radius"].to_numpy() + config.track.cut_margin,
        z_min=test["z_min"].to_numpy(),
        z_max=test["z_max"].to_numpy(),
        ground_z=_track_ground(ctx, frame["test_track_id"].to_numpy()),
    )
    eligible = int(len(frame))
    if config.sweep.max_landmarks and eligible > config.sweep.max_landmarks:
        rng = np.random.default_rng([config.seed, SWEEP_STREAM])
        frame = frame.iloc[np.sort(rng.choice(eligible, config.sweep.max_landmarks, replace=False))]
    frame = frame.drop(columns=["x", "y"]).rename(columns={"pole_x": "x", "pole_y": "y"})
    return frame.sort_values("landmark_id").reset_index(drop=True), eligible


def _track_ground(ctx: StageContext, track_ids: np.ndarray) -> np.ndarray:
    """Each test track's ground level as 04_pole_image used it (the median over its images)."""
    obs = catalog.observations(ctx.run)
    stats = catalog.image_stats(ctx.run)
    mine = (obs["session"] == sweep_session(ctx.config)).to_numpy()
    level = pd.Series(stats["ground_z"].to_numpy()[mine]).groupby(obs["track_id"].to_numpy()[mine]).median()
    return level.reindex(track_ids).to_numpy(np.float64)


# --------------------------------------------------------------------------- scans and observations


def _observe_all(
    ctx: StageContext, caster, scene: dict, positions: pd.DataFrame, targets: pd.DataFrame
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Cast and observe every position (both variants) and its occluded copies, images streamed
    into images.npy and occluded_images.npy in order; (observations, occluded copies).

    With `workers` > 1 and enough positions to pay for the workers' start (casting.POOL_MIN_POSITIONS),
    spawned workers cast (spl/stages/sweep/casting.py), each loading the scene once from a temporary file
    in the stage folder; every position draws from its own random stream, so the bytes do not
    depend on which process cast it or on the chunking."""
    from tqdm.auto import tqdm

    config = ctx.config
    again = casting.occluded_positions(positions, config)
    chunks = casting.chunks(positions, targets, occluded=again)
    rows, occluded_rows = [], []
    image_shape = (config.image.rows, config.image.cols)
    n_copies = int(again.sum()) * len(config.sweep.occluder_kept_shares) * len(VARIANTS)
    bar = tqdm(total=len(positions), desc="sweep", unit="scan", disable=not progress_enabled(ctx.progress))
    workers = config.workers if len(positions) >= casting.POOL_MIN_POSITIONS else 1
    with contextlib.ExitStack() as stack:
        for stale in ctx.out_dir.glob(".scene-*.npz"):  # of a run killed while casting
            stale.unlink(missing_ok=True)
        if workers > 1:
            scene_path = ctx.out_dir / f".scene-{os.getpid()}.npz"
            stack.callback(scene_path.unlink, missing_ok=True)
            with open(scene_path, "wb") as fh:  # a file object: np.savez would append ".npz"
                np.savez(fh, **scene)
            setup, setup_args = casting.start_worker, (str(scene_path), config)
        else:
            setup, setup_args = casting.use_caster, (caster, config)
        tmp = stack.enter_context(atomic_path(ctx.output("images.npy")))
        images = stack.enter_context(NpyRowWriter(tmp, (len(positions) * len(VARIANTS), *image_shape), np.uint8))
        tmp = stack.enter_context(atomic_path(ctx.output("occluded_images.npy")))
        occluded = stack.enter_context(NpyRowWriter(tmp, (n_copies, *image_shape), np.uint8))
        done = parallel.imap_spawned(
            casting.observe_chunk,
            chunks,
            workers=workers,
            initializer=setup,
            initargs=setup_args,
            backend=config.parallel if workers > 1 else None,  # on Dask the workers read the scene by path
        )
        for part in done:
            images.write(np.arange(2 * part.first, 2 * part.first + len(part.images)), part.images)
            first = 2 * part.first_occluded
            occluded.write(np.arange(first, first + len(part.occluded_images)), part.occluded_images)
            rows += part.rows
            occluded_rows += part.occluded_rows
            bar.update(len(part.rows) // len(VARIANTS))
    bar.close()
    observations = pd.DataFrame(rows, columns=OBS_COLUMNS) if rows else _empty_observations()
    copies = pd.DataFrame(occluded_rows, columns=OCCLUDED_COLUMNS) if occluded_rows else _empty_occluded()
    return observations, copies


def _empty_observations() -> pd.DataFrame:
    frame = pd.DataFrame({c: pd.Series(dtype="float64") for c in OBS_COLUMNS})
    ints = ("obs_id", "landmark_id", "pole_id", "distance_index", "bearing_index", "n_points", "occupied_cells", "rays")
    return frame.astype({**{c: "int64" for c in ints}, "variant": "object", "is_spl": "bool", "detected": "bool"})


def _empty_occluded() -> pd.DataFrame:
    extra = {"kept_share_asked": "float64", "clear_points": "int64", "kept_share": "float64"}
    return _empty_observations().assign(**{c: pd.Series(dtype=t) for c, t in extra.items()})


# --------------------------------------------------------------------------- tables


def _write_nothing_swept(ctx: StageContext) -> None:
    """Every declared output, empty (real data: no world to sweep)."""
    image = ctx.config.image
    write_parquet(ctx.output("observations.parquet"), _empty_observations())
    with atomic_path(ctx.output("images.npy")) as tmp, open(tmp, "wb") as fh:
        np.save(fh, np.zeros((0, image.rows, image.cols), np.uint8))  # a file object: np.save would append ".npy"
    write_parquet(ctx.output("ranks.parquet"), pd.DataFrame({c: pd.Series(dtype="float64") for c in RANK_COLUMNS}))
    with atomic_path(ctx.output("occluded_images.npy")) as tmp, open(tmp, "wb") as fh:
        np.save(fh, np.zeros((0, image.rows, image.cols), np.uint8))
    write_parquet(ctx.output("occluded.parquet"), _empty_occluded())
    write_parquet(
        ctx.output("occluded_ranks.parquet"), pd.DataFrame({c: pd.Series(dtype="float64") for c in RANK_COLUMNS})
    )
    names = ("recall_by_distance.csv", "points_by_distance.csv", "effective_range.csv")
    for name in (*names, "occluded_placement.csv", "recall_by_points.csv"):
        write_csv(ctx.output(name), pd.DataFrame())


def _tabulate(ctx: StageContext, observations: pd.DataFrame, ranks: pd.DataFrame, out: StageOutput) -> None:
    config, ev, sw = ctx.config, ctx.config.evaluate, ctx.config.sweep
    write_parquet(ctx.output("observations.parquet"), observations)
    write_parquet(ctx.output("ranks.parquet"), ranks)
    stats = dict(n_resamples=ev.bootstrap, level=ev.ci, seed=config.seed)
    write_csv(
        ctx.output("recall_by_distance.csv"),
        summary.recall_by_distance(ranks, sw.distances_m, list(ev.ks), min_queries=ev.min_queries, **stats),
    )
    write_csv(ctx.output("points_by_distance.csv"), points_by_distance(observations, config.track.spl_max_points))
    write_csv(
        ctx.output("effective_range.csv"), summary.effective_ranges(ranks, sw.distances_m, sw.effective_share, **stats)
    )
    if set(HEADLINE_PAIR) <= set(ranks["method"]):
        paired = summary.paired_by_distance(ranks, *HEADLINE_PAIR, sw.distances_m, [1, 5], **stats)
        write_csv(ctx.output("paired_by_distance.csv"), paired)
        out.outputs.append("paired_by_distance.csv")


def _tabulate_points(
    ctx: StageContext, observations, ranks, copies: pd.DataFrame, copy_ranks: pd.DataFrame, out: StageOutput
) -> None:
    """occluded.parquet, occluded_ranks.parquet, occluded_placement.csv and the distance x points
    tables over the clear observations and the occluded copies together (spl/stages/sweep/points_grid.py)."""
    config, ev, sw = ctx.config, ctx.config.evaluate, ctx.config.sweep
    write_parquet(ctx.output("occluded.parquet"), copies)
    write_parquet(ctx.output("occluded_ranks.parquet"), copy_ranks)
    write_csv(ctx.output("occluded_placement.csv"), points_grid.placement(copies))
    both = pd.concat(
        [
            points_grid.cells(ranks, observations, sw.distances_m, ev.range_edges, sw.point_edges),
            points_grid.cells(copy_ranks, copies, sw.distances_m, ev.range_edges, sw.point_edges),
        ],
        ignore_index=True,
    )
    grid = (sw.distances_m, ev.range_edges, sw.point_edges)
    stats = dict(n_resamples=ev.bootstrap, level=ev.ci, seed=config.seed, min_queries=ev.min_queries)
    write_csv(ctx.output("recall_by_points.csv"), points_grid.recall_by_points(both, *grid, [1, 5], **stats))
    if set(HEADLINE_PAIR) <= set(both["method"]):
        paired = points_grid.paired_by_points(both, *HEADLINE_PAIR, *grid, [1, 5], **stats)
        write_csv(ctx.output("paired_by_points.csv"), paired)
        out.outputs.append("paired_by_points.csv")


def points_by_distance(observations: pd.DataFrame, spl_max_points: int) -> pd.DataFrame:
    """Per variant and distance: positions, points per observation (quartiles) and the SPL share of
    the observations made (for `detected`: the positions where the detector found the pole), the
    detected and occluded shares of all positions."""
    rows = []
    for (variant, distance), g in observations.groupby(["variant", "distance"], sort=True):
        made = g[g["detected"]] if variant == "detected" else g
        q1, median, q3 = np.percentile(made["n_points"], [25, 50, 75]) if len(made) else (np.nan,) * 3
        rows.append(
            {
                "variant": variant,
                "distance": distance,
                "positions": len(g),
                "landmarks": g["landmark_id"].nunique(),
                "observations": len(made),
                "points_q1": q1,
                "points_median": median,
                "points_q3": q3,
                "spl_share": float(made["is_spl"].mean()) if len(made) else np.nan,
                "spl_max_points": spl_max_points,
                "detected_share": float(g["detected"].mean()),
                "occluded_share_mean": float(g["occluded_share"].mean()),
                "clear_share": float((g["occluded_share"] == 0).mean()),
            }
        )
    return pd.DataFrame(rows)
