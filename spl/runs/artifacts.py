"""Run folders, the manifest and stage records.

A run is `runs/<run_id>/` with `config.yaml` (the resolved configuration, paths absolute),
`manifest.json` and one folder per stage, every file written atomically (`spl.runs.atomic`). A
stage records its cache key, its outputs and their digests (size, sha256, modification time, taken
once when they are written: `spl.runs.fingerprints`) in `<stage>/_stage.json`; `spl.runs.pipeline`
decides from it whether a stage is reused, and a later stage's cache key takes the digests of the
outputs it reads from it. Before a recorded output is reused or read it is checked against its
record (`Run.changed`): its size always, its sha256 where it is small (`VERIFY_SHA256_BYTES`) or its
modification time moved. A stage's code is found from its imports (`spl.runs.code`); the commit and
package versions in the manifest come from `spl.runs.provenance`.
"""

from __future__ import annotations

import contextlib
import contextvars
import json
import os
import sys
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from spl import stages
from spl.compute import machine
from spl.config import Config, dump_config, read_config
from spl.errors import ChangedInputError, MissingInputError, UndeclaredInputError
from spl.runs.atomic import write_json, write_text
from spl.runs.fingerprints import changed_outputs, folder_fingerprint
from spl.runs.provenance import git_commit, package_versions
from spl.stages import Stage

MANIFEST = "manifest.json"
STAGE_RECORD = "_stage.json"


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
    peak_rss_bytes: int = 0  # peak resident memory of the process tree while computing (spl/compute/memory.py)
    platform_key: str = ""  # the numerical platform that computed it (spl/compute/machine.py)
    output_digests: dict[str, dict[str, Any]] = field(default_factory=dict)  # output -> size, sha256, mtime_ns
    digest_seconds: float = 0.0  # taking the output digests
    input_fingerprint: str | None = None  # of its inputs outside the run (`input_fingerprint(config)`)


#: The stage whose `compute` runs in this context (`computing`): `Run.path` refuses it another
#: stage's file unless spl/stages/__init__.py lists that stage in its `reads`.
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
        """Where `stage` keeps `name` (declared in spl/stages/__init__.py; nothing is created). While a
        stage computes, another stage's file is refused unless that stage is in its `reads`."""
        if name not in stage.writes and name not in stage.extra and not _per_method_output(stage, name):
            raise KeyError(
                f"{stage.name} does not write '{name}' (spl/stages/__init__.py declares: "
                f"{', '.join(stage.writes + tuple(stage.extra))})"
            )
        current = _COMPUTING.get()
        if current is not None and stage.name != current.name and stage.name not in current.reads:
            raise UndeclaredInputError(
                f"{current.name} reads {stage.name}/{name}, but spl/stages/__init__.py does not list {stage.name} in "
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
