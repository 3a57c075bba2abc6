"""Run any stage the same way: cache key, reuse, timing, outputs check, figures, manifest.

    run = Run.create(load_config("quick"))
    result = run_stage(stages.DETECT, run)

A stage's cache key is the fingerprint of its name, the sessions, its configuration sections
(and the seed where it is seeded), what it declares it writes, its inputs outside the run
(`input_fingerprint`), its code and, for each stage it reads, the digests of that stage's
recorded outputs (and of its inputs outside the run): contents, not keys, so a change that
leaves an upstream stage's outputs byte for byte the same recomputes that stage only. (An
upstream folder without digests, written by hand or by an earlier version, enters by its
files' names, sizes and times.)

A stage's code is its module and every module under `spl/` it imports, transitively
(`spl.runs.code.module_sources`: found from the `import` statements, those inside functions
too), less figures modules and the registry: a change of a shared module (frames.py,
config/ ...) recomputes exactly the stages that import it.

Outputs are digested (size, sha256) once, when the stage has written them, into its record.
`run_stage` then refuses to run a stage on top of an upstream output that is no longer what
was recorded (`ChangedInputError`: the file, what was recorded and found, the command that
rewrites it), and reuses a stage only if its key matches and its own outputs are as recorded;
one that is not is computed again. While a stage computes, it may read only the stages it
declares (`Stage.reads`): their digests are in its key. Figures are written after the outputs
are recorded, with their own key (the stage's key and the figures module's code, found the
same way, figures included), so redrawing a plot never recomputes data.
"""

from __future__ import annotations

import importlib
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from spl import stages
from spl.compute import disk, heap, machine
from spl.compute.memory import PeakMemory
from spl.config import Config
from spl.errors import SplError
from spl.runs.artifacts import Run, StageResult, computing, timed
from spl.runs.atomic import write_json
from spl.runs.code import code_fingerprint, module_sources
from spl.runs.fingerprints import fingerprint, output_digests
from spl.stages import Figure, Stage

FIGURE_RECORD = "_figures.json"


class MissingFigureError(SplError):
    """A stage's figures module did not write a figure spl/stages/__init__.py declares."""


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
    _reachable: bool = field(default=False, init=False, repr=False)

    @property
    def config(self) -> Config:
        return self.run.config

    def map(self, fn, items, *, total: int | None = None, desc: str = "", chunksize: int = 16):
        """fn(item) for every item, in order, on the study's pool (`workers` local processes, or the
        Dask cluster of `parallel`), with the stage's progress bar; the session folders are first
        checked to be reachable from every Dask worker (once per stage). Every per-scan map of a
        stage goes through here."""
        from spl.compute import parallel

        config = self.config
        if not self._reachable:
            parallel.check_reachable(config.parallel, config.workers, config.session_folders)
            self._reachable = True
        return parallel.imap(
            fn,
            items,
            workers=config.workers,
            backend=config.parallel,
            total=total,
            desc=desc,
            chunksize=chunksize,
            progress=self.progress,
        )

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


def stage_sources(stage: Stage) -> tuple[str, ...]:
    """The sources (relative to spl/) whose change recomputes `stage`: its module's imports,
    transitively, less figures modules and the registry (`spl.runs.code.module_sources`)."""
    return module_sources(stage.module)


def stage_code(stage: Stage) -> str:
    """The fingerprint of `stage`'s code (`stage_sources`)."""
    return code_fingerprint(stage_sources(stage))


def cache_key(stage: Stage, run: Run, module: Any) -> str:
    return fingerprint(_key_parts(stage, run, module))


def _key_parts(stage: Stage, run: Run, module: Any) -> dict[str, Any]:
    config = run.config
    inputs = module.input_fingerprint(config) if hasattr(module, "input_fingerprint") else None
    roles = {}
    if config.train_session != config.data.sessions[0]:  # the default roles keep the keys runs already have
        roles = {"train_session": config.train_session}
    if config.unseen_session:
        roles["encoder_session"] = config.encoder_session
    return {
        "stage": stage.name,
        "sessions": config.data.sessions,
        **roles,
        "sections": {name: config.section(name) for name in stage.sections},
        "seed": config.seed if stage.seeded else None,
        "declares": {"writes": stage.writes, "extra": sorted(stage.extra), "method_files": stage.method_files},
        "upstream": {name: run.upstream_fingerprint(stages.get(name)) for name in stage.reads},
        "inputs": inputs,
        "code": stage_code(stage),
    }


def compute(ctx: StageContext, module=None) -> StageOutput:
    """The stage's `compute(ctx)` at fixed thread counts (`parallel.fixed_threads`): its outputs
    do not depend on the machine's cores, the caller's thread settings or `workers`."""
    from spl.compute.parallel import fixed_threads

    module = module or importlib.import_module(ctx.stage.module)
    with fixed_threads(ctx.config.train.threads), computing(ctx.stage):
        return module.compute(ctx)


def run_stage(
    stage: Stage | str, run: Run, force: bool = False, progress: bool | None = None, figures: bool = True
) -> StageResult:
    """Compute `stage` in `run` (or reuse it), record it, write its figures (`figures`: False leaves
    them to a later call that asks for them, e.g. the notebook; what only digests or compares outputs,
    `spl doctor` and `spl ablate`'s variants, needs none).

    First every upstream output it reads must be what its stage recorded (`Run.check_inputs`
    raises a `ChangedInputError` naming the file and the command that rewrites it), whether the
    stage is then reused or computed: nothing here reads a truncated or edited input.
    """
    stage = stages.get(stage)
    module = importlib.import_module(stage.module)
    parts = _key_parts(stage, run, module)
    key = fingerprint(parts)
    run.check_inputs(stage)
    ctx = StageContext(stage, run, force=force, progress=progress)
    result = None if force else run.cached(stage, key)
    if result is not None:
        for text in result.counts.get("warnings", []):
            warnings.warn(text, StageWarning, stacklevel=2)
    folder = run.dir / stage.name
    with disk.writing(stage.name, folder):
        if result is None:
            disk.require(stage.name, folder, estimate_bytes(ctx, module))
            heap.release_freed_memory()  # the peak counts this stage's blocks, not those an earlier one freed
            try:
                with timed() as clock, PeakMemory() as peak:
                    output = compute(ctx, module)
            finally:
                heap.release_freed_memory()  # nor does the process (a notebook's kernel) keep them after
            result = _result(stage, run, output, key, clock["seconds"])
            result.peak_rss_bytes = peak.bytes
            result.platform_key = machine.current_key()
            result.input_fingerprint = fingerprint(parts["inputs"])
        run.record(stage, result)
        if figures:
            _write_figures(ctx, result)
            run.record(stage, result)
    return result


def estimate_bytes(ctx: StageContext, module) -> int:
    """What the stage is about to write: its module's `estimate_bytes(ctx)` where it has one (the
    stages whose outputs grow with the data), else room for tables and figures (`disk.MIN_FREE`)."""
    own = getattr(module, "estimate_bytes", None)
    return max(int(own(ctx)), disk.MIN_FREE) if own is not None else disk.MIN_FREE


def _result(stage: Stage, run: Run, output: StageOutput, key: str, seconds: float) -> StageResult:
    outputs = list(stage.writes) + [o for o in output.outputs if o not in stage.writes]
    missing = [o for o in outputs if not (run.dir / stage.name / o).exists()]
    if missing:
        raise SplError(f"{stage.name} did not write {', '.join(missing)} (a bug: spl/stages/__init__.py declares them)")
    counts = dict(output.counts)
    if output.warnings:
        counts["warnings"] = output.warnings
    with timed() as clock:
        digests = output_digests(run.dir / stage.name, outputs)
    return StageResult(
        outputs=outputs,
        counts=counts,
        skipped=output.skipped,
        cache_key=key,
        seconds=seconds,
        output_digests=digests,
        digest_seconds=clock["seconds"],
    )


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
    raise ValueError(f"unknown figure condition '{requires}' (spl/stages/__init__.py)")


def _write_figures(ctx: StageContext, result: StageResult) -> None:
    """Write the stage's figures unless those of this key and figure code exist; check every one."""
    stage, run = ctx.stage, ctx.run
    wanted = required_figures(stage, run, result)
    folder = run.dir / stage.name / "figures"
    module = importlib.import_module(stage.figures_module)
    key = fingerprint([result.cache_key, code_fingerprint(module_sources(stage.figures_module, figures=True))])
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


def _read_json(path: Path) -> dict:
    import json

    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return {}


def run_all(run: Run, force: bool = False, progress: bool | None = None) -> dict[str, StageResult]:
    """Every stage in order (the CLI-only way to run the study)."""
    return {s.name: run_stage(s, run, force=force, progress=progress) for s in stages.STAGES}
