"""`spl reproduce`: the twin if needed, then the stage notebooks in order through papermill.

The run folder is created once, here, with the resolved configuration; each notebook
receives the run folder (`run_dir`) and reads that configuration, so every notebook of a
run sees the same one. Executed notebooks land in `runs/<run_id>/notebooks/`, each with its
parameters recorded by papermill. A failing notebook stops the run; it is kept, and the
failing cell is named.
"""

from __future__ import annotations

import logging
from pathlib import Path

import spl
from spl.config import Config
from spl.runs.artifacts import Run
from spl.stages import STAGES


def notebooks_dir() -> Path:
    return Path(spl.__file__).resolve().parent.parent / "notebooks"


def missing_notebooks() -> list[str]:
    """Stages of the registry without a notebook (a packaging error, listed by `reproduce`)."""
    return [s.notebook for s in STAGES if not (notebooks_dir() / s.notebook).exists()]


def ensure_twin(config: Config, progress: bool | None = None) -> None:
    """Generate the twin when the configured sessions are the twin's and it is incomplete."""
    if config.data.source != "twin":
        return
    from spl import twin

    if not twin.is_complete(config.data_root, config.twin, config.data.sessions, config.seed):
        print(f"generating the NCLT twin ({config.profile}) in {config.data_root}")
        twin.synth(
            config.twin,
            config.data_root,
            config.data.sessions,
            seed=config.seed,
            workers=config.workers,
            progress=progress,
            parallel=config.parallel,
        )


def kernel_manager_logging_to(log):
    """A kernel manager whose kernels write their own stderr (ipykernel's start-up warnings, the
    messages its forked pool workers try to send) into `log`, not into `spl reproduce`'s output:
    a cell's errors and outputs are in the executed notebook either way."""
    from jupyter_client.manager import AsyncKernelManager

    class LoggingKernelManager(AsyncKernelManager):
        async def start_kernel(self, **kw):
            kw.setdefault("stderr", log)
            return await super().start_kernel(**kw)

    return LoggingKernelManager


def reproduce(config: Config, force: bool = False, report_root: str | Path = "reports") -> int:
    """Every stage's notebook in order, then the report; 0 on success, 1 if a notebook failed."""
    import papermill
    from papermill.exceptions import PapermillExecutionError

    missing = missing_notebooks()
    if missing:
        print(f"cannot reproduce: notebooks/{', notebooks/'.join(missing)} missing")
        return 1
    ensure_twin(config)
    run = Run.create(config)
    out_dir = run.dir / "notebooks"
    out_dir.mkdir(parents=True, exist_ok=True)
    # papermill's own warnings (an unused comm target of an installed widget library, ...) are
    # noise in the log; a failing cell still raises, and is reported below.
    logging.getLogger("papermill").setLevel(logging.ERROR)
    for stage in STAGES:
        target = out_dir / stage.notebook
        kernel_log = target.with_suffix(".kernel.log")
        print(f"[{stage.name}] executing notebooks/{stage.notebook} -> {target}")
        try:
            with open(kernel_log, "w") as log:
                papermill.execute_notebook(
                    str(notebooks_dir() / stage.notebook),
                    str(target),
                    parameters={"run_dir": str(run.dir.resolve()), "force": force},
                    cwd=str(notebooks_dir()),
                    progress_bar=False,
                    kernel_name="python3",
                    log_output=False,
                    stderr_file=None,
                    kernel_manager_class=kernel_manager_logging_to(log),
                )
        except PapermillExecutionError as exc:
            print(
                f"[{stage.name}] FAILED in cell {exc.exec_count} ({exc.ename}: {exc.evalue}); "
                f"the executed notebook is kept at {target}, the kernel's own log at {kernel_log}"
            )
            return 1
    from spl.app.report import build_report

    print(f"run folder: {run.dir}")
    print(f"report: {build_report(run.dir, report_root)}")
    return 0
