"""Run folders, atomic writes, the manifest and stage caching.

A run is `runs/<run_id>/` with `config.yaml`, `manifest.json` and one folder per stage.
Every file is written under a temporary name and renamed when complete. A stage records a
cache key (hash of its parameters and its inputs' fingerprints) in `<stage>/_stage.json`
together with its outputs; when the key and the outputs are unchanged the stage is reused.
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
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

import spl

if TYPE_CHECKING:  # spl.config imports the stage packages, which import this module
    from spl.config import Config

MANIFEST = "manifest.json"
STAGE_RECORD = "_stage.json"
TRACKED_PACKAGES = (
    "numpy", "pandas", "pyarrow", "scipy", "open3d-cpu", "open3d", "torch",
    "matplotlib", "papermill", "scikit-learn",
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


#: The source of each stage: a change to it invalidates the stage's cached outputs (and,
#: through the chained cache keys, every later stage's).
STAGE_CODE = {
    "01_decode": ("decode.py", "datasets", "frames.py", "sensor.py"),
    "02_detect": ("detect",),
    "03_track": ("track",),
    "04_pole_image": ("pole_image",),
    "05_train": ("train",),
    "06_range_analysis": ("evaluate",),
}


def code_fingerprint(stage: str) -> str:
    """sha256 of the source files a stage is computed by ('' for an unknown stage)."""
    root = Path(spl.__file__).resolve().parent
    files = []
    for part in STAGE_CODE.get(stage, ()):
        path = root / part
        files += sorted(path.rglob("*.py")) if path.is_dir() else [path]
    digest = hashlib.sha256()
    for f in files:
        digest.update(f.relative_to(root).as_posix().encode())
        digest.update(f.read_bytes())
    return digest.hexdigest() if files else ""


# --------------------------------------------------------------------------- provenance


def git_commit() -> dict[str, Any]:
    root = Path(spl.__file__).resolve().parent.parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root, capture_output=True, text=True, timeout=10,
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


class Run:
    """One run folder: `config.yaml`, `manifest.json`, stage folders, `runs/latest`."""

    def __init__(self, config: Config):
        from spl.config import dump_config

        self.config = config
        self.dir = config.run_dir
        self.dir.mkdir(parents=True, exist_ok=True)
        write_text(self.dir / "config.yaml", dump_config(config))
        manifest = self.manifest()
        manifest.update(
            run_id=config.resolved_run_id,
            profile=config.profile,
            seed=config.seed,
            updated=datetime.now(timezone.utc).isoformat(timespec="seconds"),
            git=git_commit(),
            versions=package_versions(),
            command=" ".join(sys.argv),
        )
        manifest.setdefault("stages", {})
        write_json(self.dir / MANIFEST, manifest)
        self._link_latest()

    def _link_latest(self) -> None:
        latest = self.dir.parent / "latest"
        tmp = self.dir.parent / f".latest.tmp-{os.getpid()}"
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        tmp.symlink_to(self.dir.name, target_is_directory=True)
        os.replace(tmp, latest)

    def stage_dir(self, stage: str) -> Path:
        path = self.dir / stage
        path.mkdir(parents=True, exist_ok=True)
        return path

    def manifest(self) -> dict[str, Any]:
        path = self.dir / MANIFEST
        if path.exists():
            return json.loads(path.read_text())
        return {}

    @staticmethod
    def stage_key(stage: str, cache_key: str) -> str:
        """A stage's parameters-and-inputs key combined with the fingerprint of its code."""
        return fingerprint([cache_key, code_fingerprint(stage)])

    def cached(self, stage: str, cache_key: str) -> StageResult | None:
        """The recorded result of `stage` if its key (and code) match and its outputs all exist."""
        cache_key = self.stage_key(stage, cache_key)
        record_path = self.dir / stage / STAGE_RECORD
        if not record_path.exists():
            return None
        try:
            record = json.loads(record_path.read_text())
        except json.JSONDecodeError:
            return None
        if record.get("cache_key") != cache_key:
            return None
        if not all((self.dir / stage / out).exists() for out in record.get("outputs", [])):
            return None
        return StageResult(
            outputs=record["outputs"], counts=record.get("counts", {}),
            skipped=record.get("skipped", {}), cache_key=cache_key, reused=True,
            seconds=record.get("seconds", 0.0),
        )

    def record(self, stage: str, result: StageResult) -> None:
        """Write the stage record (last, so a crash mid-stage leaves no valid record)."""
        if not result.reused:
            result.cache_key = self.stage_key(stage, result.cache_key)
        entry = {
            "cache_key": result.cache_key,
            "outputs": result.outputs,
            "counts": result.counts,
            "skipped": result.skipped,
            "seconds": round(result.seconds, 3),
            "finished": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        }
        if not result.reused:
            write_json(self.dir / stage / STAGE_RECORD, entry)
        manifest = self.manifest()
        manifest.setdefault("stages", {})[stage] = {**entry, "reused": result.reused}
        write_json(self.dir / MANIFEST, manifest)

    def invalidate(self, stage: str) -> None:
        with contextlib.suppress(FileNotFoundError):
            (self.dir / stage / STAGE_RECORD).unlink()


@contextlib.contextmanager
def timed() -> Iterator[dict[str, float]]:
    box = {"seconds": 0.0}
    start = time.perf_counter()
    try:
        yield box
    finally:
        box["seconds"] = time.perf_counter() - start
