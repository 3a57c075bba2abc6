"""Run folders, atomic writes, the manifest and stage records.

A run is `runs/<run_id>/` with `config.yaml` (the resolved configuration, paths absolute),
`manifest.json` and one folder per stage. Every file is written under a temporary name and
renamed when complete. A stage records its cache key, its outputs and their digests (size,
sha256, modification time, taken once when they are written) in `<stage>/_stage.json`;
`spl.pipeline` decides from it whether a stage is reused, and a later stage's cache key takes
the digests of the outputs it reads from it. Before a recorded output is reused or read it is
checked against its record (`Run.changed`): its size always, its sha256 where it is small
(`VERIFY_SHA256_BYTES`) or its modification time moved.

A stage's code is found from its imports (`module_sources`): the module and every module
under `spl/` it imports, transitively, less figures modules and the stage registry.
"""

from __future__ import annotations

import ast
import contextlib
import contextvars
import errno
import hashlib
import importlib.metadata
import json
import os
import platform
import subprocess
import sys
import time
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

import spl
from spl import machine, stages
from spl.config import Config, dump_config, read_config
from spl.errors import ChangedInputError, MissingInputError, UndeclaredInputError
from spl.stages import Stage

MANIFEST = "manifest.json"
STAGE_RECORD = "_stage.json"
SPL_ROOT = Path(spl.__file__).resolve().parent
#: Recorded outputs up to this size are hashed again before they are reused or read; larger ones
#: (04's images.npy: 2.8 GB on the paper profile, 2-4 s to hash) are checked by size, and hashed
#: again only where their modification time is not the recorded one.
VERIFY_SHA256_BYTES = 64 << 20
#: Modules that are not a stage's code though every stage imports them: the registry declares
#: stages (the fields that shape a stage's outputs enter its cache key themselves), so a caption,
#: a figure or a new stage recomputes nothing.
NOT_CODE = ("stages.py",)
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
    except OSError as exc:
        if exc.filename is None and exc.errno in (errno.ENOSPC, errno.EDQUOT):  # a write's error names no file
            raise OSError(exc.errno, exc.strerror, str(tmp)) from exc
        raise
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
        self.path = Path(path)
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
        try:
            for run in np.split(np.arange(len(rows)), breaks):
                if len(run):
                    self._file.seek(self.offset + int(rows[run[0]]) * self.row_bytes)
                    self._file.write(memoryview(block[run[0] : run[-1] + 1]).cast("B"))
        except OSError as exc:  # a full disk: name the file (a write's error names none)
            raise OSError(exc.errno, exc.strerror, str(self.path)) from exc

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


def output_digests(folder: str | os.PathLike, outputs: Iterable[str]) -> dict[str, dict[str, Any]]:
    """Size, sha256 and modification time of each output (relative to `folder`)."""
    folder, digests = Path(folder), {}
    for name in outputs:
        st = (folder / name).stat()
        digests[name] = {"size": st.st_size, "sha256": file_sha256(folder / name), "mtime_ns": st.st_mtime_ns}
    return digests


def changed_outputs(
    folder: str | os.PathLike, digests: dict[str, dict[str, Any]], verify_bytes: int | None = None
) -> list[str]:
    """How each recorded output differs from its record ([]: none does), one line per file.

    Every file's size is compared; its sha256 where it is at most `verify_bytes`
    (`VERIFY_SHA256_BYTES`) or its modification time is not the recorded one.
    """
    verify_bytes = VERIFY_SHA256_BYTES if verify_bytes is None else verify_bytes
    changed = []
    for name, recorded in digests.items():
        path = Path(folder) / name
        was = f"{recorded['size']:,} bytes, sha256 {recorded['sha256'][:12]}"
        try:
            st = path.stat()
        except FileNotFoundError:
            changed.append(f"{path}: recorded {was}, found no file")
            continue
        if st.st_size != recorded["size"]:
            changed.append(f"{path}: recorded {was}, found {st.st_size:,} bytes")
        elif st.st_size <= verify_bytes or st.st_mtime_ns != recorded.get("mtime_ns"):
            sha256 = file_sha256(path)
            if sha256 != recorded["sha256"]:
                changed.append(f"{path}: recorded {was}, found {st.st_size:,} bytes, sha256 {sha256[:12]}")
    return changed


# --------------------------------------------------------------------------- code


def module_file(name: str, root: Path | None = None) -> Path | None:
    """The source of module `spl.a.b` (spl/a/b.py or spl/a/b/__init__.py under `root`), None if
    it is not a module of the package (another package, or an attribute)."""
    parts = name.split(".")
    if parts[0] != "spl":
        return None
    base = (root or SPL_ROOT).joinpath(*parts[1:])
    for path in (base / "__init__.py", base.with_suffix(".py")):
        if path.is_file():
            return path
    return None


def imported_modules(name: str, path: Path, root: Path | None = None) -> set[str]:
    """The `spl` modules a module's source imports anywhere (inside functions too), relative
    imports resolved, with the packages each import executes (`import spl.a.b`: spl, spl.a)."""
    st = path.stat()
    memo = (name, str(path), str(root), st.st_mtime_ns, st.st_size)
    if memo not in _IMPORTS:
        _IMPORTS[memo] = _imported_modules(name, path, root)
    return set(_IMPORTS[memo])


_IMPORTS: dict[tuple, frozenset[str]] = {}  # parsed once per file version: a stage's key is taken often


def _imported_modules(name: str, path: Path, root: Path | None) -> frozenset[str]:
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    named = set()
    for node in ast.walk(ast.parse(path.read_bytes(), filename=str(path))):
        if isinstance(node, ast.Import):
            named.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = parts[: len(parts) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            named.add(module)
            named.update(f"{module}.{alias.name}" for alias in node.names)  # a submodule, or an attribute
    found = set()
    for module in named:
        parts = module.split(".")
        found.update(p for p in (".".join(parts[: i + 1]) for i in range(len(parts))) if module_file(p, root))
    return frozenset(found)


def is_figures(source: str) -> bool:
    """A figures module (`figures.py`, `detect/figures.py` ...): redrawing a plot never recomputes data."""
    return Path(source).name == "figures.py"


def module_sources(module: str, figures: bool = False, root: Path | None = None) -> tuple[str, ...]:
    """The sources (relative to spl/, sorted) of `module`, the packages importing it executes,
    and every `spl` module they import, transitively, less the registry (`NOT_CODE`) and, unless
    `figures`, figures modules (whose imports are not followed either)."""
    root = root or SPL_ROOT
    seen: dict[str, str] = {}
    parts = module.split(".")
    todo = [".".join(parts[: i + 1]) for i in range(len(parts))]
    while todo:
        name = todo.pop()
        path = module_file(name, root)
        if name in seen or path is None:
            continue
        source = path.relative_to(root).as_posix()
        if source in NOT_CODE or (is_figures(source) and not figures):
            continue
        seen[name] = source
        todo.extend(imported_modules(name, path, root))
    return tuple(sorted(seen.values()))


def code_fingerprint(sources: Iterable[str], root: Path | None = None) -> str:
    """sha256 of the named sources (relative to spl/): their paths and bytes, in sorted order, so
    neither the checkout's location nor the order of files on disk enters it."""
    root = root or SPL_ROOT
    digest = hashlib.sha256()
    for source in sorted(set(sources)):
        data = (root / source).read_bytes()
        digest.update(f"{source}\n{len(data)}\n".encode())
        digest.update(data)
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


class ChangedOutputWarning(UserWarning):
    """A stage's recorded output is not what was recorded: the stage is computed again."""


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
    output_digests: dict[str, dict[str, Any]] = field(default_factory=dict)  # output -> size, sha256, mtime_ns
    digest_seconds: float = 0.0  # taking the output digests
    input_fingerprint: str | None = None  # of its inputs outside the run (`input_fingerprint(config)`)


#: The stage whose `compute` runs in this context (`computing`): `Run.path` refuses it another
#: stage's file unless spl/stages.py lists that stage in its `reads`.
_COMPUTING: contextvars.ContextVar[Stage | None] = contextvars.ContextVar("spl_computing", default=None)


@contextlib.contextmanager
def computing(stage: Stage) -> Iterator[None]:
    token = _COMPUTING.set(stage)
    try:
        yield
    finally:
        _COMPUTING.reset(token)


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
        """Where `stage` keeps `name` (declared in spl/stages.py; nothing is created). While a
        stage computes, another stage's file is refused unless that stage is in its `reads`."""
        if name not in stage.writes and name not in stage.extra and not _per_method_output(stage, name):
            raise KeyError(
                f"{stage.name} does not write '{name}' (spl/stages.py declares: "
                f"{', '.join(stage.writes + tuple(stage.extra))})"
            )
        current = _COMPUTING.get()
        if current is not None and stage.name != current.name and stage.name not in current.reads:
            raise UndeclaredInputError(
                f"{current.name} reads {stage.name}/{name}, but spl/stages.py does not list {stage.name} in "
                f"{current.name}'s reads (the digests of what it reads are part of its cache key)"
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

    def changed(self, stage: Stage, record: dict[str, Any] | None = None) -> list[str] | None:
        """How the stage's recorded outputs differ from their record, one line per file ([]: they
        do not); None where there is no record or it has no digests (a folder written by hand, or
        a record of an earlier version): nothing to check against."""
        record = self.recorded(stage) if record is None else record
        digests = (record or {}).get("output_digests")
        if not isinstance(digests, dict):
            return None
        unrecorded = [o for o in record.get("outputs", []) if o not in digests]
        changed = changed_outputs(self.dir / stage.name, digests)
        return changed + [f"{self.dir / stage.name / o}: no digest recorded" for o in unrecorded]

    def cached(self, stage: Stage, cache_key: str) -> StageResult | None:
        """The recorded result of `stage` if its key matches and every output it records is
        there as recorded (`changed`); a record without digests (an earlier version's) is not
        reused. An output that changed is named in a warning: the stage is computed again."""
        record = self.recorded(stage)
        if record is None or record.get("cache_key") != cache_key:
            return None
        changed = self.changed(stage, record)
        if changed is None:
            return None
        if changed:
            warnings.warn(
                f"{stage.name}: its outputs changed since they were recorded, computing it again: "
                + "; ".join(changed),
                ChangedOutputWarning,
                stacklevel=2,
            )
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
            output_digests=record["output_digests"],
            digest_seconds=record.get("digest_seconds", 0.0),
            input_fingerprint=record.get("input_fingerprint"),
        )

    def check_inputs(self, stage: Stage) -> None:
        """Refuse to run `stage` on top of an upstream output that is not what its stage recorded:
        a `ChangedInputError` names each such file, what was recorded and what was found, and the
        command that rewrites it. An upstream folder without digests has nothing to check."""
        for name in stage.reads:
            upstream = stages.get(name)
            changed = self.changed(upstream)
            if changed:
                raise ChangedInputError(
                    f"{stage.name} reads {upstream.name}, whose outputs changed since {upstream.name} recorded "
                    f"them: {'; '.join(changed)}. Run `spl {upstream.verb}` (stage {upstream.name}) to rewrite them"
                )

    def upstream_fingerprint(self, stage: Stage) -> dict[str, Any] | None:
        """What a later stage's cache key takes from `stage`: the sha256 of every output its record
        lists and the fingerprint of its inputs outside the run (files a later stage may open
        through its outputs, as 01's scans.parquet names the scans); never of its `diagnostics`. For a
        folder without digests (written by hand, or by an earlier version): its files' names, sizes and
        times; None if absent."""
        record = self.recorded(stage)
        if record is not None and isinstance(record.get("output_digests"), dict):
            digests = record["output_digests"]
            return {
                "outputs": {name: d["sha256"] for name, d in sorted(digests.items()) if name not in stage.diagnostics},
                "inputs": record.get("input_fingerprint"),
            }
        folder = self.dir / stage.name
        return folder_fingerprint(folder) if folder.is_dir() else None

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
            "input_fingerprint": result.input_fingerprint,
            "digest_seconds": round(result.digest_seconds, 3),
            "output_digests": result.output_digests,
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
