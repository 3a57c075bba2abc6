"""`spl export RUN_DIR OUT`: a run's SPL benchmark as a self-describing folder, readable without
this package's internals (parquet, `.npy`, JSON and a datasheet).

What goes in (every file in `schema.json`, with its columns):

- `observations.parquet`: every observation (row i is image i and points block i), its session,
  track, landmark (-1: in no other session), pole centre, range, point count, SPL flag, the
  points its Pole-Image used and the landmark's group (seen, unseen, validation, too_few_views);
- `images.npy`: the Pole-Images (hard-linked from the run where the file system allows);
- `points.npy`, `points_offsets.npy`, `points_robot.npy`: each observation's points in its pole
  frame (the cut its Pole-Image was made from: x, y about the centre in W's axes, z above its
  ground level), row i's being points[offsets[i]:offsets[i + 1]], and where the sensor was;
- `landmarks.parquet`, `split.parquet`: the landmarks and 05_train's split of the training
  session's tracks (train / validation / unseen);
- `database.parquet`, `queries.parquet`: every database and query draw 06 evaluated (draw seed,
  database size, test session, query set);
- `reference_ranks.parquet`: 06's ranks of the study's own methods, to pair a new one against;
- `config.yaml`, `protocol.json`: the run's configuration and the protocol's parameters;
- `README.md`: the datasheet (how it was built, every count, what it derives from and its
  licence, the configuration and the commit).

The folder is written under a temporary name and renamed when complete: a failed export leaves
nothing half-written. `spl score` (spl/app/score.py) scores a ranking made elsewhere against it.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd

from spl import stages
from spl.compute import parallel
from spl.config import dump_config
from spl.descriptors.points import PointTask, point_tasks, pole_frame_clouds
from spl.errors import InputFormatError, ScanFormatError, SplError
from spl.poles.scan_images import scan_points_world
from spl.retrieval import protocol
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.runs.atomic import NpyRowWriter, write_json, write_parquet, write_text
from spl.stages.evaluate.stage import query_sets

FORMAT = "spl-benchmark/1"
OBSERVATION_COLUMNS = {
    "obs_id": f"observation id ({stages.TRACK.name})",
    "row": "row of images.npy and of the points blocks",
    "session": "NCLT session (date)",
    "utime": "scan time stamp (microseconds)",
    "track_id": "the pole's track in its session",
    "landmark_id": "the landmark it belongs to; -1: a track matched in no other session",
    "x": "pole centre x in W (m)",
    "y": "pole centre y in W (m)",
    "range": "horizontal distance from the sensor (m)",
    "bearing": "direction from the sensor to the pole in W (rad)",
    "n_points": "points on the pole in its scan",
    "is_spl": "a sparse pole-like observation (n_points <= track.spl_max_points)",
    "points_used": "points the Pole-Image was made from (its cut)",
    "ground_z": "the pole's ground level in W (m), the images' height reference",
    "group": "seen | unseen | validation | too_few_views | new_area | buffer (its landmark's training track), "
    "unseen_session (the encoders trained on another session), none: no landmark",
}


def export(run_dir: str | os.PathLike, out: str | os.PathLike, points: bool = True, force: bool = False) -> Path:
    """Write the benchmark folder `out` from the run in `run_dir`; return `out`."""
    run, out = Run.open(run_dir), Path(out)
    if out.exists() and any(out.iterdir()) and not force:
        raise SplError(f"{out} exists and is not empty (pass --force to replace it)")
    missing = [
        f"{stage.name}/{name}"
        for stage, name in (
            (stages.TRACK, "observations.parquet"),
            (stages.POLE_IMAGE, "images.npy"),
            (stages.TRAIN, "split.parquet"),
            (stages.EVALUATE, "ranks.parquet"),
        )
        if not run.path(stage, name).exists()
    ]
    if missing:
        raise InputFormatError(f"{run.dir}: no {', '.join(missing)}; run the study through 06 first (spl evaluate)")
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        counts = _write(run, tmp, points)
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    print(f"benchmark written to {out}: {counts['observations']} observations, {counts['landmarks']} landmarks")
    return out


def _write(run: Run, out: Path, with_points: bool) -> dict:
    config = run.config
    observations = catalog.observations(run)
    landmarks, split = catalog.landmarks(run), catalog.split(run)
    groups = protocol.landmark_groups(landmarks, split, config.unseen_session)
    stats = (
        catalog.image_stats(run)
        if run.path(stages.POLE_IMAGE, "image_stats.parquet").exists()
        else pd.DataFrame({"points_used": np.full(len(observations), -1), "ground_z": np.nan})
    )
    table = observations.assign(
        row=np.arange(len(observations)),
        points_used=stats["points_used"].to_numpy(),
        ground_z=stats["ground_z"].to_numpy(),
        group=observations["landmark_id"].map(groups).fillna("none").to_numpy(),
    )
    table = table[[c for c in OBSERVATION_COLUMNS if c in table.columns]]
    write_parquet(out / "observations.parquet", table)
    _link_or_copy(run.path(stages.POLE_IMAGE, "images.npy"), out / "images.npy")
    landmarks = landmarks.assign(group=landmarks["landmark_id"].map(groups))
    write_parquet(out / "landmarks.parquet", landmarks)
    write_parquet(out / "split.parquet", split)
    database, queries = catalog.draws(run)
    write_parquet(out / "database.parquet", database)
    write_parquet(out / "queries.parquet", queries)
    ranks = catalog.ranks(run)
    write_parquet(out / "reference_ranks.parquet", ranks)
    write_text(out / "config.yaml", dump_config(config))
    points_note = _write_points(run, out, table, stats) if with_points else "not exported (--no-points)"
    ev = config.evaluate
    protocol_record = {
        "format": FORMAT,
        "train_session": config.train_session,
        "encoder_session": config.encoder_session,
        "test_sessions": list(config.test_sessions),
        "database_sizes": [ev.database_size, *ev.extra_database_sizes],
        "draws": ev.n_seeds,
        "query_sets": query_sets(config),
        "ks": list(ev.ks),
        "range_edges": list(ev.range_edges),
        "bootstrap": ev.bootstrap,
        "ci": ev.ci,
        "seed": config.seed,
        "similarity_decimals": protocol.SIMILARITY_DECIMALS,
        "ties": "an entry as similar as the query's own landmark ranks before it",
        "reference_methods": list(dict.fromkeys(ranks["method"])),
    }
    write_json(out / "protocol.json", protocol_record)
    counts = _counts(
        table, landmarks.assign(group=landmarks["landmark_id"].map(groups)), split, database, queries, config
    )
    write_json(out / "schema.json", _schema(points_note))
    write_text(out / "README.md", _datasheet(run, counts, protocol_record, points_note))
    return counts


def _link_or_copy(source: Path, target: Path) -> None:
    try:
        os.link(source, target)
    except OSError:
        shutil.copyfile(source, target)


def _write_points(run: Run, out: Path, table: pd.DataFrame, stats: pd.DataFrame) -> str:
    """points.npy (P, 3) float32, points_offsets.npy (N + 1,), points_robot.npy (N, 3): each
    observation's cut as 04 imaged it, read once per scan on the process pool."""
    config = run.config
    used = stats["points_used"].to_numpy(np.int64)
    if (used < 0).any():
        return f"not exported: {stages.POLE_IMAGE.name} recorded no points_used"
    if not run.path(stages.DECODE, "scans.parquet").exists():
        return f"not exported: the run has no {stages.DECODE.name} scans"
    offsets = np.concatenate([[0], np.cumsum(used)])
    robots = np.full((len(table), 3), np.nan, np.float32)
    rows = np.arange(len(table))
    groups, tasks = point_tasks(run, table, stats["ground_z"].to_numpy(np.float64))
    unreadable = 0
    with NpyRowWriter(out / "points.npy", (int(offsets[-1]), 3), np.float32) as writer:
        results = parallel.imap(
            _cut_scan,
            tasks,
            workers=config.workers,
            backend=config.parallel,
            total=len(groups),
            desc="export: points",
            chunksize=4,
        )
        for idx, (clouds, robot) in zip(groups, results):
            if clouds is None:
                unreadable += 1
                continue
            for row, cloud in zip(rows[idx], clouds):
                if len(cloud) != used[row]:
                    raise InputFormatError(
                        f"observation row {row}: {len(cloud)} points in its scan's cut, {stages.POLE_IMAGE.name} "
                        f"recorded {used[row]}; the run's scans changed since then (re-run spl image)"
                    )
                writer.write(np.arange(offsets[row], offsets[row + 1]), cloud)
            robots[rows[idx]] = robot
    np.save(out / "points_offsets.npy", offsets)
    np.save(out / "points_robot.npy", robots)
    note = f"{int(offsets[-1]):,} points of {len(table):,} observations"
    return note + (f"; {unreadable} unreadable scans left their observations' blocks zero" if unreadable else "")


def _cut_scan(task: PointTask) -> tuple[list[np.ndarray] | None, np.ndarray | None]:
    try:
        points = scan_points_world(task.path, task.pose, task.min_return_range)
    except (ScanFormatError, OSError):
        return None, None
    clouds, robots = pole_frame_clouds(points, task)
    return [c.astype(np.float32) for c in clouds], robots.astype(np.float32)


def _counts(table, landmarks, split, database, queries, config) -> dict:
    spl = queries[(queries["query_set"] == "spl") & (queries["seed"] == config.seed)]
    spl = spl[spl["database"] == config.evaluate.database_size]
    return {
        "observations": int(len(table)),
        "observations_by_session": table["session"].value_counts().sort_index().to_dict(),
        "spl_observations": int(table["is_spl"].sum()),
        "landmarks": int(len(landmarks)),
        "landmarks_by_group": landmarks["group"].value_counts().to_dict(),
        "tracks_by_role": split["role"].value_counts().to_dict(),
        "spl_queries_first_draw": int(len(spl)),
        "database_entries_first_draw": int(
            ((database["seed"] == config.seed) & (database["database"] == config.evaluate.database_size)).sum()
        ),
    }


def _schema(points_note: str) -> dict:
    frame = lambda cols: {"columns": cols}  # noqa: E731
    return {
        "format": FORMAT,
        "files": {
            "observations.parquet": frame(OBSERVATION_COLUMNS),
            "images.npy": {"dtype": "uint8", "shape": "(N, image.rows, image.cols)", "meaning": "Pole-Image of row i"},
            "points.npy": {
                "dtype": "float32",
                "shape": "(P, 3)",
                "meaning": f"observations' cuts in their pole frames ({points_note})",
            },
            "points_offsets.npy": {
                "dtype": "int64",
                "shape": "(N + 1,)",
                "meaning": "row i's points: points[offsets[i]:offsets[i+1]]",
            },
            "points_robot.npy": {
                "dtype": "float32",
                "shape": "(N, 3)",
                "meaning": "the sensor's position in row i's pole frame",
            },
            "landmarks.parquet": frame(
                {
                    "landmark_id": "id",
                    "x": "m",
                    "y": "m",
                    "train_track_id": "its training-session track",
                    "group": "seen | unseen | validation | too_few_views | new_area | buffer | unseen_session",
                }
            ),
            "split.parquet": frame(
                {
                    "track_id": "a track of the session the encoders trained on (encoder_session)",
                    "role": "train | validation | unseen | too_few_views | new_area | buffer",
                }
            ),
            "database.parquet": frame(
                {
                    "obs_id": "entry",
                    "row": "its row",
                    "landmark_id": "its landmark",
                    "seed": "draw",
                    "database": "database size (0: every landmark)",
                }
            ),
            "queries.parquet": frame(
                {
                    "obs_id": "query",
                    "row": "its row",
                    "landmark_id": "its landmark",
                    "seed": "draw",
                    "database": "size",
                    "query_set": "spl | all | a point band",
                    "session": "test session",
                }
            ),
            "reference_ranks.parquet": frame(
                {
                    "method": "the study's method",
                    "train_seed": "-1: untrained",
                    "rank": "0-based rank of the query's landmark, ties against it",
                }
            ),
            "protocol.json": {"meaning": "the protocol's parameters"},
            "config.yaml": {"meaning": "the run's whole configuration"},
        },
        "predictions": {
            "meaning": "what `spl score OUT predictions.parquet` reads: one row per (draw, query, database entry)",
            "columns": {
                "seed": "draw (database.parquet seed)",
                "database": "database size",
                "session": "test session",
                "query_set": "query set",
                "query_obs_id": "the query",
                "entry_obs_id": "a database entry of that draw",
                "similarity": "higher is more alike (float)",
                "method": "optional: the method's name (default: the file's stem)",
                "train_seed": "optional: -1 (default) or the training seed",
            },
        },
    }


def _datasheet(run: Run, counts: dict, record: dict, points_note: str) -> str:
    config, manifest = run.config, run.manifest()
    git = manifest.get("git") or {}
    source = (
        "the NCLT twin (a simulation of NCLT-layout sessions written by `spl synth`; not real data)"
        if config.data.source == "twin"
        else f"NCLT sessions read from {config.data.root} (University of Michigan North Campus Long-Term "
        "dataset, Carlevaris-Bianco, Ushani, Eustice, IJRR 2016; CC BY-NC-SA 4.0: non-commercial use)"
    )
    lines = [
        f"# SPL benchmark: run `{config.resolved_run_id}` (profile {config.profile})",
        "",
        "Sparse pole-like (SPL) observations and their Pole-Images, exported by `spl export` from a",
        "run of the `spl` study (a reproduction of Xie & Tanaka's SPL dataset and Pole-at-Distance",
        "protocol, arXiv 2510.17237).",
        "",
        "## How it was built",
        "",
        f"- Source: {source}.",
        f"- Sessions: training (database) {config.train_session}; test (queries) {', '.join(config.test_sessions)};",
        f"  encoders trained on {config.encoder_session}.",
        f"- Poles: {stages.DETECT.name} with `{config.detect.method}` in a `{config.detect.extent}` extent; tracks and",
        f"  landmarks by {stages.TRACK.name} (observations within {config.track.max_range} m; SPL: at most",
        f"  {config.track.spl_max_points} points).",
        f"- Pole-Images: {config.image.rows} x {config.image.cols}, radius {config.image.radius} m,",
        f"  `{config.image.encoding}`.",
        f"- Split: {stages.TRAIN.name}'s split of {config.encoder_session}'s tracks (train / validation / unseen,",
        "  and with `train.split: region` a held-out new area and its buffer).",
        f"- Protocol: {record['draws']} draws per database size {record['database_sizes']} (0: every landmark), query",
        f"  sets {record['query_sets']}; similarities rounded to {record['similarity_decimals']} decimals, ties",
        "  against the query; intervals: hierarchical bootstrap over training seeds, draws and queries.",
        f"- Points: {points_note}.",
        "",
        "## Counts",
        "",
        *[f"- {key}: {value}" for key, value in counts.items()],
        "",
        "## Provenance",
        "",
        f"- Code: commit {git.get('commit')}{' (with uncommitted changes)' if git.get('dirty') else ''};",
        "  configuration: `config.yaml`.",
        "- Licences: derived from NCLT (CC BY-NC-SA 4.0; the twin is calibrated against one real NCLT scan",
        "  and inherits its non-commercial restriction) and the PRBonn NCLT pole map (MIT).",
        "",
        "## Scoring a method",
        "",
        "Write one similarity per (draw, query, database entry) as `schema.json`'s `predictions` says and run",
        "`spl score THIS_FOLDER predictions.parquet`: Recall@K with its interval, by range, and paired",
        f"against the study's methods (`reference_ranks.parquet`), as {stages.EVALUATE.name} computes them.",
        "",
    ]
    return "\n".join(lines)


def read_protocol(folder: Path) -> dict:
    path = Path(folder) / "protocol.json"
    if not path.is_file():
        raise InputFormatError(f"{path} does not exist: {folder} is not an `spl export` folder")
    record = json.loads(path.read_text())
    if record.get("format") != FORMAT:
        raise InputFormatError(f"{path}: format {record.get('format')!r}, expected {FORMAT!r}")
    return record
