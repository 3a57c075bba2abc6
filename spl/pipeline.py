"""Run any stage the same way: cache key, reuse, timing, outputs check, figures, manifest.

    run = Run.create(load_config("quick"))
    result = run_stage(stages.DETECT, run)

A stage's cache key is the fingerprint of its name, the sessions, its configuration sections
(and the seed where it is seeded), the cache keys of the stages it reads (or, for an
upstream folder written by hand, its files' sizes and times), its inputs outside the run
(`input_fingerprint`) and its code. An unchanged key with every output present reuses the
stage. Figures are written after the outputs are recorded, with their own key (the stage's
key and the figure code), so redrawing a plot never recomputes data.
"""

from __future__ import annotations

import importlib
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from spl import machine, stages
from spl.artifacts import Run, StageResult, code_fingerprint, fingerprint, folder_fingerprint, timed, write_json
from spl.config import Config
from spl.errors import SplError
from spl.memory import PeakMemory
from spl.stages import Figure, Stage

FIGURE_RECORD = "_figures.json"


class MissingFigureError(SplError):
    """A stage's figures module did not write a figure spl/stages.py declares."""


class StageWarning(UserWarning):
    """Something a stage wants its user to see (empty inputs ...); repeated when it is reused."""


@dataclass
class StageOutput:
    """What a stage's `compute` returns besides its files."""

    counts: dict[str, Any] = field(default_factory=dict)
    skipped: dict[str, Any] = field(default_factory=dict)
    outputs: list[str] = field(default_factory=list)  # written beyond `Stage.writes` (optional files)
    warnings: list[str] = field(default_factory=list)


@dataclass
class StageContext:
    """Everything a stage's code may use: the run, its configuration, where to write."""

    stage: Stage
    run: Run
    force: bool = False
    progress: bool | None = None

    @property
    def config(self) -> Config:
        return self.run.config

    @property
    def out_dir(self) -> Path:
        return self.run.stage_dir(self.stage)

    def output(self, name: str) -> Path:
        self.run.stage_dir(self.stage)  # creates the folder
        return self.run.path(self.stage, name)

    def input(self, stage: Stage, name: str) -> Path:
        return self.run.input(stage, name)

    def figure(self, name: str) -> Path:
        path = self.run.figure(self.stage, name)
        path.parent.mkdir(parents=True, exist_ok=True)
        return path

    def warn(self, output: StageOutput, text: str) -> None:
        output.warnings.append(text)
        warnings.warn(text, StageWarning, stacklevel=3)


def cache_key(stage: Stage, run: Run, module: Any) -> str:
    config = run.config
    upstream = {}
    for name in stage.reads:
        record = run.recorded(stages.get(name))
        folder = run.dir / name
        upstream[name] = record["cache_key"] if record else (folder_fingerprint(folder) if folder.is_dir() else None)
    inputs = module.input_fingerprint(config) if hasattr(module, "input_fingerprint") else None
    roles = {}
    if config.train_session != config.data.sessions[0]:  # the default roles keep the keys runs already have
        roles = {"train_session": config.train_session}
    return fingerprint(
        {
            "stage": stage.name,
            "sessions": config.data.sessions,
            **roles,
            "sections": {name: config.section(name) for name in stage.sections},
            "seed": config.seed if stage.seeded else None,
            "upstream": upstream,
            "inputs": inputs,
            "code": code_fingerprint(stage.code),
        }
    )


def compute(ctx: StageContext, module=None) -> StageOutput:
    """The stage's `compute(ctx)` at fixed thread counts (`parallel.fixed_threads`): its outputs
    do not depend on the machine's cores, the caller's thread settings or `workers`."""
    from spl.parallel import fixed_threads

    module = module or importlib.import_module(ctx.stage.module)
    with fixed_threads(ctx.config.train.threads):
        return module.compute(ctx)


def run_stage(stage: Stage | str, run: Run, force: bool = False, progress: bool | None = None) -> StageResult:
    """Compute `stage` in `run` (or reuse it), record it, write its figures."""
    stage = stages.get(stage)
    module = importlib.import_module(stage.module)
    key = cache_key(stage, run, module)
    ctx = StageContext(stage, run, force=force, progress=progress)
    result = None if force else run.cached(stage, key)
    if result is not None:
        for text in result.counts.get("warnings", []):
            warnings.warn(text, StageWarning, stacklevel=2)
    else:
        with timed() as clock, PeakMemory() as peak:
            output = compute(ctx, module)
        result = _result(stage, run, output, key, clock["seconds"])
        result.peak_rss_bytes = peak.bytes
        result.platform_key = machine.current_key()
    run.record(stage, result)
    _write_figures(ctx, result)
    run.record(stage, result)
    return result


def _result(stage: Stage, run: Run, output: StageOutput, key: str, seconds: float) -> StageResult:
    outputs = list(stage.writes) + [o for o in output.outputs if o not in stage.writes]
    missing = [o for o in outputs if not (run.dir / stage.name / o).exists()]
    if missing:
        raise SplError(f"{stage.name} did not write {', '.join(missing)} (a bug: spl/stages.py declares them)")
    counts = dict(output.counts)
    if output.warnings:
        counts["warnings"] = output.warnings
    return StageResult(outputs=outputs, counts=counts, skipped=output.skipped, cache_key=key, seconds=seconds)


def required_figures(stage: Stage, run: Run, result: StageResult) -> list[Figure]:
    """The declared figures whose condition holds for this run."""
    return [f for f in stage.figures if _holds(f.requires, run, result)]


def _holds(requires: str, run: Run, result: StageResult) -> bool:
    kind, _, what = requires.partition(":")
    if not requires:
        return True
    if kind == "twin":
        return run.config.data.source == "twin"
    if kind == "file":
        return what in result.outputs
    if kind == "method":
        return what in result.counts.get("methods", [])
    raise ValueError(f"unknown figure condition '{requires}' (spl/stages.py)")


def _write_figures(ctx: StageContext, result: StageResult) -> None:
    """Write the stage's figures unless those of this key and figure code exist; check every one."""
    stage, run = ctx.stage, ctx.run
    wanted = required_figures(stage, run, result)
    folder = run.dir / stage.name / "figures"
    module = importlib.import_module(stage.figures_module)
    key = fingerprint(
        [result.cache_key, code_fingerprint((_module_path(stage.figures_module), "figures.py"), exclude=())]
    )
    record = _read_json(folder / FIGURE_RECORD)
    present = all((folder / f.file).exists() for f in wanted)
    if not (record.get("key") == key and present):
        import matplotlib.pyplot as plt

        with timed() as clock:
            module.write(ctx)
        plt.close("all")
        missing = [f.file for f in wanted if not (folder / f.file).exists()]
        if missing:
            raise MissingFigureError(
                f"{stage.name}: {stage.figures_module}.write did not write "
                f"{', '.join(str(folder / m) for m in missing)}"
            )
        write_json(folder / FIGURE_RECORD, {"key": key, "figures": [f.file for f in wanted]})
        result.figure_seconds = clock["seconds"]
    result.figures = [f"figures/{f.file}" for f in wanted]


def _module_path(name: str) -> str:
    """`spl.detect.figures` -> `detect/figures.py` (relative to spl/)."""
    return "/".join(name.split(".")[1:]) + ".py"


def _read_json(path: Path) -> dict:
    import json

    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return {}


def run_all(run: Run, force: bool = False, progress: bool | None = None) -> dict[str, StageResult]:
    """Every stage in order (the CLI-only way to run the study)."""
    return {s.name: run_stage(s, run, force=force, progress=progress) for s in stages.STAGES}
