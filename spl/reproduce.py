"""`spl reproduce`: the twin if needed, then the stage notebooks in order through papermill.

Executed notebooks land in `runs/<run_id>/notebooks/`, each with its parameters recorded by
papermill. A failing notebook stops the run; it is kept, and the failing cell is named.
Stages whose notebook does not exist yet are listed as not built, never faked.
"""

from __future__ import annotations

from pathlib import Path

import spl
from spl.config import Config

#: The study's stages in order, each viewed by one notebook of the same name.
STAGES = ("01_decode", "02_detect", "03_track", "04_pole_image", "05_train", "06_range_analysis")


def notebooks_dir() -> Path:
    return Path(spl.__file__).resolve().parent.parent / "notebooks"


def built_stages() -> tuple[list[str], list[str]]:
    """(stages with a notebook, stages not built yet)."""
    built = [s for s in STAGES if (notebooks_dir() / f"{s}.ipynb").exists()]
    return built, [s for s in STAGES if s not in built]


def ensure_twin(config: Config) -> None:
    """Generate the twin when the configured sessions are the twin's and it is incomplete."""
    if config.data.source != "twin":
        return
    from spl import twin

    if not twin.is_complete(config.data_root, config.twin, config.data.sessions, config.seed):
        print(f"generating the NCLT twin ({config.profile}) in {config.data_root}")
        twin.synth(config.twin, config.data_root, config.data.sessions, seed=config.seed, workers=config.workers)


def reproduce(config: Config, force: bool = False, config_file: str | None = None,
              sets: list[str] | None = None, root: str | None = None, report_root: str | Path = "reports") -> int:
    import papermill
    from papermill.exceptions import PapermillExecutionError

    from spl.config import parse_set_flags

    ensure_twin(config)
    built, missing = built_stages()
    out_dir = config.run_dir / "notebooks"
    out_dir.mkdir(parents=True, exist_ok=True)
    overrides = parse_set_flags(sets or [])
    if root is not None:
        overrides["data.root"] = root
    overrides["seed"] = config.seed
    parameters = {
        "profile": config.profile,
        "config_file": str(Path(config_file).resolve()) if config_file else "",
        "overrides": overrides,
        "run_id": config.resolved_run_id,
        "force": force,
    }
    for stage in built:
        target = out_dir / f"{stage}.ipynb"
        print(f"[{stage}] executing notebooks/{stage}.ipynb -> {target}")
        try:
            papermill.execute_notebook(
                str(notebooks_dir() / f"{stage}.ipynb"), str(target), parameters=parameters,
                cwd=str(Path.cwd()), progress_bar=False, kernel_name="python3",
            )
        except PapermillExecutionError as exc:
            print(f"[{stage}] FAILED in cell {exc.exec_count} ({exc.ename}: {exc.evalue}); "
                  f"the executed notebook is kept at {target}")
            return 1
    from spl.report import build_report

    print(f"run folder: {config.run_dir}")
    print(f"report: {build_report(config.run_dir, report_root)}")
    if missing:
        print("not built yet (no notebook, so not run): " + ", ".join(missing))
    return 0
