"""`spl synth`: write the NCLT twin's sessions to disk in NCLT's layout, resumably.

Output folder::

    <out>/twin.json                         seed, sessions, every parameter, completion, summary
    <out>/poles_gt.csv                      pole_id, x, y, z_base, radius, height, type, in_<date>...
    <out>/objects.csv                       every other object (buildings, trees, cars...)
    <out>/ground_truth/groundtruth_<date>.csv   body poses in NCLT's frame (10 Hz)
    <out>/<date>/velodyne_sync/<utime>.bin  scans (NCLT quantisation)
    <out>/<date>/labels/<utime>.npy         LABEL_DTYPE per point, same order as the .bin
    <out>/.twin/scene_<date>.npz            cached scene triangles (workers load it)

Every file is written under a temporary name starting with "." and renamed, labels before
their scan, so a scan exists only with its labels; each scan's randomness is seeded by
(seed, session, scan index), so a resumed or parallel run writes the same bytes as a
single uninterrupted one.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree
from tqdm.auto import tqdm

from spl.compute import disk
from spl.compute.parallel import check_reachable, imap, imap_spawned, one_thread_per_worker, progress_enabled
from spl.config import ParallelConfig
from spl.config.twin import TwinConfig, with_session_lists
from spl.datasets.nclt import encode_scan, write_groundtruth
from spl.errors import ConfigError, SplError
from spl.geometry import frames
from spl.twin.meshes import CLASSES
from spl.twin.route import Route, build_route, select_path, session_pieces
from spl.twin.sensor_model import Caster
from spl.twin.world import World, build_world, load_path, load_poles

#: What one scan and its labels take on disk (the paper twin: 2.58 GB for 5,348 scans).
BYTES_PER_SCAN = 500_000

#: Per-point label record: object id (0 terrain, 1.. pole_id, 99999 the robot, >=100000
#: other objects; see objects.csv) and class code (index into CLASSES). 5 bytes per point.
LABEL_DTYPE = np.dtype([("object_id", "<u4"), ("class", "u1")])
FORMAT = "spl-nclt-twin"
#: Bump whenever the generator's output changes for the same parameters (part of the identity).
FORMAT_VERSION = 4
DEFAULT_SESSIONS = ("2012-05-26", "2012-08-04")


class TwinOutputError(SplError):
    """The output folder cannot take this twin (other data, or a twin with other parameters)."""


# --------------------------------------------------------------------------- identity


def _identity(twin: TwinConfig, sessions: Sequence[str], seed: int) -> dict:
    """What makes two twins the same: format, seed, sessions and every parameter (JSON-normalised)."""
    return json.loads(
        json.dumps(
            {
                "format": FORMAT,
                "version": FORMAT_VERSION,
                "seed": int(seed),
                "sessions": list(sessions),
                "twin": twin.to_dict(),
            }
        )
    )


def _read_manifest(out: Path) -> dict | None:
    path = out / "twin.json"
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise TwinOutputError(f"{path}: unreadable twin manifest ({exc}); use force=True to overwrite") from exc


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True))
    os.replace(tmp, path)


def _write_csv(path: Path, frame: pd.DataFrame) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    frame.to_csv(tmp, index=False, float_format="%.4f")
    os.replace(tmp, path)


def _same(manifest: dict, identity: dict) -> bool:
    manifest = {**manifest, "twin": with_session_lists(manifest.get("twin", {}))}
    return {k: manifest.get(k) for k in identity} == identity


def _differences(manifest: dict, identity: dict) -> str:
    """What differs between a manifest and an identity, as text ("twin.seed, sessions")."""
    written = with_session_lists(manifest.get("twin", {}))
    diff = sorted(k for k in identity["twin"] if written.get(k) != identity["twin"][k])
    what = ["twin." + k for k in diff] + [k for k in ("seed", "sessions", "version") if manifest.get(k) != identity[k]]
    return ", ".join(what[:8]) or "format"


def _count_files(folder: Path, suffix: str) -> int:
    if not folder.is_dir():
        return 0
    with os.scandir(folder) as entries:
        return sum(1 for e in entries if e.name.endswith(suffix) and not e.name.startswith("."))


def is_complete(
    out: str | os.PathLike, twin: TwinConfig, sessions: Sequence[str] = DEFAULT_SESSIONS, seed: int = 0
) -> bool:
    """True if `out` holds a finished twin of exactly these parameters, seed and sessions."""
    out = Path(out)
    try:
        manifest = _read_manifest(out)
    except TwinOutputError:
        return False
    if not manifest or not manifest.get("complete") or not _same(manifest, _identity(twin, sessions, seed)):
        return False
    expected = manifest.get("summary", {}).get("scans", {})
    for date in sessions:
        n = expected.get(date)
        if n is None or _count_files(out / date / "velodyne_sync", ".bin") != n:
            return False
        if _count_files(out / date / "labels", ".npy") != n:
            return False
        if not (out / "ground_truth" / f"groundtruth_{date}.csv").is_file():
            return False
    return (out / "poles_gt.csv").is_file()


def _clear_twin(out: Path, sessions: Sequence[str], manifest: dict | None) -> None:
    """Remove what a twin writes (only those paths), for these and the old manifest's sessions."""
    dates = set(sessions) | set((manifest or {}).get("sessions", []))
    for date in dates:
        for sub in ("velodyne_sync", "labels"):
            shutil.rmtree(out / date / sub, ignore_errors=True)
        (out / "ground_truth" / f"groundtruth_{date}.csv").unlink(missing_ok=True)
    for name in ("twin.json", "poles_gt.csv", "objects.csv"):
        (out / name).unlink(missing_ok=True)
    shutil.rmtree(out / ".twin", ignore_errors=True)


def _check_output(out: Path, identity: dict, sessions: Sequence[str], force: bool) -> str:
    """'fresh', 'resume' or 'complete'; raises TwinOutputError for a folder we may not use."""
    if out.exists() and not out.is_dir():
        raise TwinOutputError(f"output {out} exists and is not a folder")
    if not out.exists() or not any(out.iterdir()):
        return "fresh"
    if force:  # start over: remove what a twin writes (never anything else), then write anew
        try:
            manifest = _read_manifest(out)
        except TwinOutputError:
            manifest = None
        _clear_twin(out, sessions, manifest)
        return "fresh"
    manifest = _read_manifest(out)
    if manifest is None:
        raise TwinOutputError(
            f"output folder {out} holds other data (no twin.json); refusing to write a twin into it "
            f"(choose an empty folder, or force=True / --force to write anyway)"
        )
    if manifest.get("format") != FORMAT:
        raise TwinOutputError(f"{out / 'twin.json'} is not an NCLT twin manifest; use force=True to overwrite")
    if not _same(manifest, identity):
        raise TwinOutputError(
            f"output folder {out} holds a twin with other parameters ({_differences(manifest, identity)} differ); "
            f"use force=True / --force to replace it, or another folder"
        )
    return "complete" if manifest.get("complete") else "resume"


# --------------------------------------------------------------------------- scans


def _scan_paths(out: Path, date: str, utime: int) -> tuple[Path, Path]:
    return out / date / "velodyne_sync" / f"{utime}.bin", out / date / "labels" / f"{utime}.npy"


def _write_scan_files(bin_path: Path, label_path: Path, result: dict) -> int:
    """Labels, then scan, each atomically; returns the bytes written."""
    labels = np.empty(len(result["xyz"]), dtype=LABEL_DTYPE)
    labels["object_id"] = result["object_id"]
    labels["class"] = result["class"]
    tmp = label_path.with_name(f".{label_path.stem}.tmp-{os.getpid()}.npy")
    np.save(tmp, labels)
    os.replace(tmp, label_path)
    data = encode_scan(result["xyz"], result["intensity"], result["laser"])
    tmp = bin_path.with_name(f".{bin_path.name}.tmp-{os.getpid()}")
    tmp.write_bytes(data)
    os.replace(tmp, bin_path)
    return len(data) + label_path.stat().st_size


def _remove_stale_temporaries(folder: Path) -> int:
    """Delete half-written ".<name>.tmp-<pid>" files an interrupted run left behind."""
    n = 0
    with os.scandir(folder) as entries:
        for e in entries:
            if e.name.startswith(".") and ".tmp-" in e.name:
                os.unlink(e.path)
                n += 1
    return n


def _scan_rng(seed: int, session_index: int, scan_index: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), 4, session_index, int(scan_index)])


_WORKER: dict = {}


def _worker_init(scene_path: str, cfg_dict: dict, nthreads: int) -> None:
    """Spawned worker: load the cached scene once and build its ray caster (one BLAS thread, as
    every pool worker: `spl.compute.parallel.one_thread_per_worker`)."""
    one_thread_per_worker()
    with np.load(scene_path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    _WORKER["caster"] = Caster(arrays, TwinConfig(**cfg_dict), nthreads)


def _render_anywhere(task: tuple) -> tuple[int, int, int]:
    """`_worker_run` on any worker (the Dask backend): loads the task's scene once per worker."""
    scene_path, cfg_dict, nthreads, chunk = task
    if _WORKER.get("scene") != scene_path:
        _worker_init(scene_path, cfg_dict, nthreads)
        _WORKER["scene"] = scene_path
    return _worker_run(chunk)


def _worker_run(task: tuple) -> tuple[int, int, int]:
    """Generate a chunk of scans; returns (scans, bytes, rays)."""
    out, date, seed, session_index, rows = task
    caster = _WORKER["caster"]
    n_bytes = n_rays = 0
    for scan_index, utime, xyz, rpy in rows:
        result = caster.scan(np.asarray(xyz), np.asarray(rpy), _scan_rng(seed, session_index, scan_index))
        n_bytes += _write_scan_files(*_scan_paths(Path(out), date, utime), result)
        n_rays += result["n_rays"]
    return len(rows), n_bytes, n_rays


def world_and_routes(twin: TwinConfig, sessions: Sequence[str], seed: int) -> tuple[World, list[Route]]:
    """The twin's world and every session's route, exactly as `synth` builds them (one seed
    decides both, so the range sweep can rebuild the world a twin on disk was cast from)."""
    sessions = list(sessions)
    path = select_path(load_path(Path(twin.path_map) if twin.path_map else None), twin)
    poles_raw = load_poles(Path(twin.pole_map) if twin.pole_map else None)
    pieces = [session_pieces(path, twin, k) for k in range(len(sessions))]
    world = build_world(twin, sessions, seed, [np.vstack(p) for p in pieces], poles_raw, path[0])
    routes = [build_route(pieces[k], world.terrain, twin, date, seed, k) for k, date in enumerate(sessions)]
    return world, routes


def check_written_by(out: str | os.PathLike, twin: TwinConfig, sessions: Sequence[str], seed: int) -> dict:
    """The manifest of the twin in `out`, checked to be written with exactly these parameters,
    sessions and seed (else TwinOutputError naming what differs)."""
    out = Path(out)
    manifest = _read_manifest(out)
    identity = _identity(twin, sessions, seed)
    if manifest is None or manifest.get("format") != FORMAT:
        raise TwinOutputError(f"{out}: no NCLT twin here (no twin.json); run `spl synth` for this configuration")
    if not _same(manifest, identity):
        raise TwinOutputError(
            f"{out / 'twin.json'}: the twin there was written with other parameters than this run's "
            f"({_differences(manifest, identity)} differ), so its world cannot be rebuilt from this configuration"
        )
    return manifest


def _cast_elsewhere(out: Path, scene_path: Path, twin: TwinConfig, tasks: list, workers: int, nthreads: int, dask):
    """(scans, bytes, rays) of every chunk of scans, cast in spawned processes or on the Dask cluster."""
    if dask is not None:
        check_reachable(dask, workers, [out / ".twin"])
        shipped = ((str(scene_path), twin.to_dict(), nthreads, t) for t in tasks)
        yield from imap(_render_anywhere, shipped, workers=workers, chunksize=1, progress=False, backend=dask)
        return
    initargs = (str(scene_path), twin.to_dict(), nthreads)
    yield from imap_spawned(_worker_run, tasks, workers=workers, initializer=_worker_init, initargs=initargs)


# --------------------------------------------------------------------------- entry point


def _write_sessions(out, sessions, routes, world, twin, seed, workers, progress, parallel, summary) -> None:
    """Every session's ground truth and the scans not yet on disk (counted into `summary`)."""
    for k, date in enumerate(sessions):
        route = routes[k]
        xyz_o, rpy_o = frames.world_to_nclt_pose(route.gt_xyz_w, route.gt_rpy_w)
        write_groundtruth(out / "ground_truth" / f"groundtruth_{date}.csv", route.utime, xyz_o, rpy_o)
        for sub in ("velodyne_sync", "labels"):
            (out / date / sub).mkdir(parents=True, exist_ok=True)
            _remove_stale_temporaries(out / date / sub)
        rows = []
        for i in route.written:
            utime = int(route.utime[i])
            bin_path, label_path = _scan_paths(out, date, utime)
            if bin_path.is_file() and label_path.is_file():
                summary["resumed_scans_found"] += 1
                continue
            rows.append((int(i), utime, route.xyz_w[i].tolist(), route.rpy_w[i].tolist()))
        summary["scans"][date] = int(len(route.written))
        if not rows:
            continue
        arrays = world.scene(k)
        summary.setdefault("triangles", {})[date] = int(len(arrays["triangles"]))
        bar = tqdm(total=len(rows), desc=f"twin {date}", unit="scan", disable=not progress_enabled(progress))
        dask = parallel is not None and parallel.backend == "dask"
        if (workers == 1 or len(rows) == 1) and not dask:  # one scan: no worker to start
            caster = Caster(arrays, twin)
            for scan_index, utime, xyz, rpy in rows:
                result = caster.scan(np.asarray(xyz), np.asarray(rpy), _scan_rng(seed, k, scan_index))
                summary["bytes"] += _write_scan_files(*_scan_paths(out, date, utime), result)
                summary["rays"] += result["n_rays"]
                bar.update(1)
            del caster
        else:
            scene_path = out / ".twin" / f"scene_{date}.npz"
            tmp = scene_path.with_name(f".scene_{date}.tmp-{os.getpid()}.npz")
            np.savez(tmp, **arrays)
            os.replace(tmp, scene_path)
            chunk = max(1, min(25, len(rows) // (4 * workers) or 1))
            tasks = [(str(out), date, seed, k, rows[i : i + chunk]) for i in range(0, len(rows), chunk)]
            nthreads = max(1, (os.cpu_count() or 1) // workers)
            for n, b, r in _cast_elsewhere(out, scene_path, twin, tasks, workers, nthreads, parallel if dask else None):
                summary["bytes"] += b
                summary["rays"] += r
                bar.update(n)
            scene_path.unlink(missing_ok=True)
        bar.close()
        del arrays


def synth(
    twin: TwinConfig,
    out: str | os.PathLike,
    sessions: Sequence[str] = DEFAULT_SESSIONS,
    seed: int = 0,
    workers: int = 1,
    force: bool = False,
    progress: bool | None = None,
    parallel: ParallelConfig | None = None,
) -> dict:
    """Write (or resume, or reuse) the NCLT twin in `out`; returns a summary dict.

    An empty or missing `out` is written; a complete twin with the same parameters, seed and
    sessions is reused at once (summary["skipped"]); a partial one is resumed. A folder with
    other data, or a twin of other parameters, raises TwinOutputError unless `force`, which
    removes only what a twin writes (twin.json, poles_gt.csv, objects.csv, .twin/, the
    sessions' velodyne_sync/ and labels/ folders and ground-truth files) and starts over.
    `workers` > 1 casts scans in spawned processes; with `parallel.backend: dask` the scans are
    cast on the Dask cluster (each worker loads the scene from `<out>/.twin/`, so the workers need
    `out` under the same path). The bytes do not depend on either. Progress bars unless
    `progress` is False, or it is None and SPL_PROGRESS=0.
    """
    t0 = time.perf_counter()
    sessions = _checked_arguments(twin, sessions, workers)
    out = Path(out)
    identity = _identity(twin, sessions, seed)
    state = _check_output(out, identity, sessions, force)
    if state == "complete" and is_complete(out, twin, sessions, seed):
        summary = dict(_read_manifest(out)["summary"])
        summary.update(skipped=True, seconds=time.perf_counter() - t0)
        return summary
    out.mkdir(parents=True, exist_ok=True)
    _write_json(out / "twin.json", {**identity, "complete": False})

    world, routes = world_and_routes(twin, sessions, seed)
    disk.require("the twin (spl synth)", out, _missing_scans(out, sessions, routes) * BYTES_PER_SCAN)
    poles = _write_truth(out, world, routes, sessions)

    summary = {"scans": {}, "bytes": 0, "rays": 0, "poles": int(len(poles)), "skipped": False, "resumed_scans_found": 0}
    with disk.writing("the twin (spl synth)", out):
        _write_sessions(out, sessions, routes, world, twin, seed, workers, progress, parallel, summary)
    summary.update(_written(out, sessions, poles))
    summary["seconds"] = time.perf_counter() - t0
    _write_json(out / "twin.json", {**identity, "complete": True, "summary": summary})
    return summary


def _checked_arguments(twin: TwinConfig, sessions: Sequence[str], workers: int) -> list[str]:
    twin.validate()
    sessions = list(sessions)
    if not sessions:
        raise ConfigError("sessions must name at least one session date, got []")
    if len(set(sessions)) != len(sessions):
        raise ConfigError(f"sessions must be distinct, got {sessions}")
    if not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers must be an int >= 1, got {workers!r}")
    return sessions


def _missing_scans(out: Path, sessions: list[str], routes) -> int:
    """How many of the scans the routes write are not in `out` yet (what a resumed twin still writes)."""
    return sum(
        not _scan_paths(out, date, int(routes[k].utime[i]))[0].is_file()
        for k, date in enumerate(sessions)
        for i in routes[k].written
    )


def _write_truth(out: Path, world, routes, sessions: list[str]) -> pd.DataFrame:
    """poles_gt.csv (each pole with its distance to every session's route) and objects.csv; the
    folders the sessions' ground truth and the scene for the workers go in. Returns the poles."""
    poles = world.poles.copy()
    for k, date in enumerate(sessions):
        poles[f"dist_{date}"] = cKDTree(routes[k].xyz_w[:, :2]).query(poles[["x", "y"]].to_numpy())[0]
    _write_csv(out / "poles_gt.csv", poles)
    _write_csv(out / "objects.csv", world.objects)
    (out / "ground_truth").mkdir(exist_ok=True)
    (out / ".twin").mkdir(exist_ok=True)
    return poles


def _written(out: Path, sessions: list[str], poles: pd.DataFrame) -> dict:
    """What the summary says of a finished twin: its bytes on disk, the poles within 30 m of every
    session's route and of each, the scan labels' classes."""
    on_disk = sum(
        f.stat().st_size for d in sessions for sub in ("velodyne_sync", "labels") for f in (out / d / sub).iterdir()
    )
    both = np.ones(len(poles), bool)
    for date in sessions:
        both &= poles[f"in_{date}"].to_numpy() & (poles[f"dist_{date}"].to_numpy() < 30)
    return {
        "bytes_on_disk": int(on_disk),
        "poles_within_30m_all_sessions": int(both.sum()),
        "poles_within_30m": {d: int(((poles[f"dist_{d}"] < 30) & poles[f"in_{d}"]).sum()) for d in sessions},
        "classes": list(CLASSES),
    }
