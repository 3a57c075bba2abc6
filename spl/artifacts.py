"""Run folders, atomic writes, the manifest and stage records.

A run is `runs/<run_id>/` with `config.yaml` (the resolved configuration, paths absolute),
`manifest.json` and one folder per stage. Every file is written under a temporary name and
renamed when complete. A stage records its cache key and outputs in `<stage>/_stage.json`;
`spl.pipeline` decides from it whether a stage is reused.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.metadata
import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

import spl
from spl import machine
from spl.config import Config, dump_config, read_config
from spl.errors import MissingInputError
from spl.stages import Stage

MANIFEST = "manifest.json"
STAGE_RECORD = "_stage.json"
TRACKED_PACKAGES = (
    "numpy",
    "pandas",
    "pyarrow",
    "scipy",
    "open3d-cpu",
    "open3d",
    "torch",
    "matplotlib",
    "papermill",
    "scikit-learn",
)


# --------------------------------------------------------------------------- atomic writes


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` only if the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


class NpyRowWriter:
    """An .npy file of a known shape written row block by row block through the file.

    Not a memory map: the rows written go to the page cache, not into this process's resident
    set (a memmap of the paper profile's 2.8 GB of images kept 3.4 GB resident in 04_pole_image,
    and writing through its page faults was a third of the stage). The file has its full size
    from the start, so rows never written read as zeros. The header is numpy's own (format 1.0,
    as `np.lib.format.open_memmap` writes it): the bytes are those of a memmap filled the same way.
    """

    def __init__(self, path: str | os.PathLike, shape: tuple[int, ...], dtype) -> None:
        self.shape, self.dtype = tuple(int(k) for k in shape), np.dtype(dtype)
        self.row_bytes = int(np.prod(self.shape[1:], dtype=np.int64)) * self.dtype.itemsize
        header = {"descr": np.lib.format.dtype_to_descr(self.dtype), "fortran_order": False, "shape": self.shape}
        self._file = open(path, "wb")  # noqa: SIM115 (closed by close() / the context manager)
        np.lib.format.write_array_header_1_0(self._file, header)
        self.offset = self._file.tell()
        self._file.truncate(self.offset + self.shape[0] * self.row_bytes)

    def write(self, rows: np.ndarray, block: np.ndarray) -> None:
        """Write block[j] into row rows[j] (rows increasing); each consecutive run is one write."""
        rows = np.asarray(rows, dtype=np.int64)
        block = np.ascontiguousarray(block, dtype=self.dtype)
        if block.shape != (len(rows), *self.shape[1:]):
            raise ValueError(f"block of shape {block.shape} for {len(rows)} rows of {self.shape[1:]}")
        breaks = np.flatnonzero(np.diff(rows) != 1) + 1
        for run in np.split(np.arange(len(rows)), breaks):
            if len(run):
                self._file.seek(self.offset + int(rows[run[0]]) * self.row_bytes)
                self._file.write(memoryview(block[run[0] : run[-1] + 1]).cast("B"))

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> NpyRowWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_text(path: str | os.PathLike, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json(path: str | os.PathLike, obj: Any) -> None:
    write_text(path, json.dumps(obj, indent=2, sort_keys=False, default=_json_default) + "\n")


def write_parquet(path: str | os.PathLike, frame: pd.DataFrame) -> None:
    with atomic_path(path) as tmp:
        frame.to_parquet(tmp, index=False)


def write_csv(path: str | os.PathLike, frame: pd.DataFrame) -> None:
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (Path,)):
        return str(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def fingerprint(obj: Any) -> str:
    """Stable sha256 of a JSON-able object (dict keys sorted)."""
    blob = json.dumps(obj, sort_keys=True, default=_json_default).encode()
    return hashlib.sha256(blob).hexdigest()


def file_sha256(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def folder_fingerprint(folder: str | os.PathLike, suffix: str = "") -> dict[str, Any]:
    """Names, sizes and modification times of a folder's files (no contents read)."""
    entries = []
    with os.scandir(folder) as it:
        for entry in it:
            if entry.is_file() and entry.name.endswith(suffix) and not entry.name.startswith("."):
                st = entry.stat()
                entries.append((entry.name, st.st_size, st.st_mtime_ns))
    entries.sort()
    return {"n_files": len(entries), "sha256": fingerprint(entries)}


def code_fingerprint(paths: tuple[str, ...], exclude: tuple[str, ...] = ("figures.py",)) -> str:
    """sha256 of the source files under `paths` (relative to spl/), less those named in `exclude`.

    Figures are excluded from a stage's computation: redrawing a plot never recomputes data.
    """
    root = Path(spl.__file__).resolve().parent
    files = []
    for part in paths:
        path = root / part
        if not path.exists():
            raise FileNotFoundError(f"stage code {path} does not exist (spl/stages.py names it)")
        files += sorted(path.rglob("*.py")) if path.is_dir() else [path]
    digest = hashlib.sha256()
    for f in files:
        if f.name in exclude:
            continue
        digest.update(f.relative_to(root).as_posix().encode())
        digest.update(f.read_bytes())
    return digest.hexdigest()


# --------------------------------------------------------------------------- provenance


def git_commit() -> dict[str, Any]:
    root = Path(spl.__file__).resolve().parent.parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    return {"commit": commit or None, "dirty": bool(dirty) if commit else None}


def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version(), "spl": spl.__version__}
    for name in TRACKED_PACKAGES:
        with contextlib.suppress(importlib.metadata.PackageNotFoundError):
            versions[name] = importlib.metadata.version(name)
    return versions


# --------------------------------------------------------------------------- runs


@dataclass
class StageResult:
    """What a stage reports to the manifest."""

    outputs: list[str]  # paths relative to the stage folder
    counts: dict[str, Any] = field(default_factory=dict)  # inputs read, rows written ...
    skipped: dict[str, Any] = field(default_factory=dict)  # reason -> count (or per session)
    cache_key: str = ""
    reused: bool = False
    seconds: float = 0.0
    figures: list[str] = field(default_factory=list)  # paths relative to the stage folder
    figure_seconds: float = 0.0
    peak_rss_bytes: int = 0  # peak resident memory of the process tree while computing (spl/memory.py)
    platform_key: str = ""  # the numerical platform that computed it (spl/machine.py)


class Run:
    """One run folder: `config.yaml`, `manifest.json`, stage folders.

    `Run.create(config)` starts (or continues) a run and points `runs/latest` at it: what the
    CLI and `spl reproduce` do. `Run.open(run_dir)` opens an existing run read-mostly, with the
    configuration saved in it: what notebooks do (they never re-resolve the configuration).
    """

    def __init__(self, config: Config, run_dir: Path):
        self.config = config
        self.dir = Path(run_dir)

    @classmethod
    def create(cls, config: Config) -> Run:
        config = config.with_absolute_paths()
        run = cls(config, config.run_dir)
        run.dir.mkdir(parents=True, exist_ok=True)
        write_text(run.dir / "config.yaml", dump_config(config))
        manifest = run.manifest()
        manifest.update(
            run_id=config.resolved_run_id,
            profile=config.profile,
            seed=config.seed,
            updated=datetime.now(UTC).isoformat(timespec="seconds"),
            git=git_commit(),
            versions=package_versions(),
            command=" ".join(sys.argv),
        )
        manifest.setdefault("stages", {})
        write_json(run.dir / MANIFEST, manifest)
        run._link_latest()
        return run

    @classmethod
    def open(cls, run_dir: str | os.PathLike) -> Run:
        run_dir = Path(run_dir)
        path = run_dir / "config.yaml"
        if not path.exists():
            raise MissingInputError(
                f"{path} does not exist: {run_dir} is not a run folder "
                "(start one with `spl reproduce` or a stage command, e.g. `spl decode`)"
            )
        return cls(read_config(path), run_dir)

    def _link_latest(self) -> None:
        latest = self.dir.parent / "latest"
        tmp = self.dir.parent / f".latest.tmp-{os.getpid()}"
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        tmp.symlink_to(self.dir.name, target_is_directory=True)
        os.replace(tmp, latest)

    # ------------------------------------------------------------------ artifacts

    def stage_dir(self, stage: Stage) -> Path:
        path = self.dir / stage.name
        path.mkdir(parents=True, exist_ok=True)
        return path

    def path(self, stage: Stage, name: str) -> Path:
        """Where `stage` keeps `name` (declared in spl/stages.py; nothing is created)."""
        if name not in stage.writes and name not in stage.extra and not _per_method_output(stage, name):
            raise KeyError(
                f"{stage.name} does not write '{name}' (spl/stages.py declares: "
                f"{', '.join(stage.writes + tuple(stage.extra))})"
            )
        return self.dir / stage.name / name

    def input(self, stage: Stage, name: str) -> Path:
        """An upstream file that must exist; a missing one names the command that writes it."""
        path = self.path(stage, name)
        if not path.exists():
            raise MissingInputError(f"{path} does not exist: run `spl {stage.verb}` (stage {stage.name}) first")
        return path

    def figure(self, stage: Stage, name: str) -> Path:
        return self.dir / stage.name / "figures" / name

    # ------------------------------------------------------------------ records

    def manifest(self) -> dict[str, Any]:
        path = self.dir / MANIFEST
        if path.exists():
            return json.loads(path.read_text())
        return {}

    def recorded(self, stage: Stage) -> dict[str, Any] | None:
        """The stage's record (`<stage>/_stage.json`), None if it has none or it is unreadable."""
        path = self.dir / stage.name / STAGE_RECORD
        try:
            return json.loads(path.read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return None

    def cached(self, stage: Stage, cache_key: str) -> StageResult | None:
        """The recorded result of `stage` if its key matches and its outputs all exist."""
        record = self.recorded(stage)
        if record is None or record.get("cache_key") != cache_key:
            return None
        if not all((self.dir / stage.name / out).exists() for out in record.get("outputs", [])):
            return None
        return StageResult(
            outputs=record["outputs"],
            counts=record.get("counts", {}),
            skipped=record.get("skipped", {}),
            cache_key=cache_key,
            reused=True,
            seconds=record.get("seconds", 0.0),
            figures=record.get("figures", []),
            figure_seconds=record.get("figure_seconds", 0.0),
            peak_rss_bytes=record.get("peak_rss_bytes", 0),
            platform_key=record.get("platform_key", ""),
        )

    def record(self, stage: Stage, result: StageResult) -> None:
        """Write the stage record (after its outputs, so a crash mid-stage leaves no valid record)."""
        entry = {
            "cache_key": result.cache_key,
            "outputs": result.outputs,
            "figures": result.figures,
            "counts": result.counts,
            "skipped": result.skipped,
            "seconds": round(result.seconds, 3),
            "figure_seconds": round(result.figure_seconds, 3),
            "peak_rss_bytes": int(result.peak_rss_bytes),
            "finished": datetime.now(UTC).isoformat(timespec="seconds"),
            "platform_key": result.platform_key,
        }
        if not result.reused:
            write_json(self.dir / stage.name / STAGE_RECORD, entry)
        manifest = self.manifest()
        manifest.setdefault("stages", {})[stage.name] = {**entry, "reused": result.reused}
        if not result.reused:  # taken after a stage computed: loading torch and Open3D before would weigh on its pool
            manifest["platform"] = machine.current()
        write_json(self.dir / MANIFEST, manifest)

    def invalidate(self, stage: Stage) -> None:
        with contextlib.suppress(FileNotFoundError):
            (self.dir / stage.name / STAGE_RECORD).unlink()


def _per_method_output(stage: Stage, name: str) -> bool:
    """`<method>/<file>` or `<method>/seed<k>/<file>` of a stage that writes per method (05_train)."""
    parts = name.split("/")
    return len(parts) in (2, 3) and all(parts[:-1]) and parts[-1] in stage.method_files


@contextlib.contextmanager
def timed() -> Iterator[dict[str, float]]:
    box = {"seconds": 0.0}
    start = time.perf_counter()
    try:
        yield box
    finally:
        box["seconds"] = time.perf_counter() - start
