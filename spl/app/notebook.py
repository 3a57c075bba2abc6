"""What every stage notebook does first: open the run folder it was given, and show figures.

A notebook never resolves a configuration itself: it reads the one saved in the run folder
(`config.yaml`), so a run made from the CLI, by `spl reproduce` or by hand in JupyterLab has
one configuration for all of its stages. It neither changes directory nor re-points
`runs/latest`.
"""

from __future__ import annotations

from pathlib import Path

from spl.config import Config
from spl.errors import MissingInputError
from spl.runs.artifacts import Run
from spl.stages import Stage


def find_project_root(start: Path | None = None) -> Path:
    """The folder holding the project's pyproject.toml, from here or above (JupyterLab opens
    notebooks with notebooks/ as the working directory; runs/ live one level up)."""
    here = (start or Path.cwd()).resolve()
    for folder in (here, *here.parents):
        if (folder / "pyproject.toml").exists() and (folder / "spl").is_dir():
            return folder
    return here


def open_run(run_dir: str = "") -> tuple[Config, Run]:
    """(configuration, run) of `run_dir`; "" = the project's `runs/latest`."""
    path = Path(run_dir) if run_dir else find_project_root() / "runs" / "latest"
    if not (path / "config.yaml").exists():
        raise MissingInputError(
            f"no run folder at {path} ({path / 'config.yaml'} does not exist): start one first, e.g. "
            "`spl reproduce --profile quick` or `spl decode --profile quick`, or set the notebook's `run_dir`"
        )
    run = Run.open(path)
    return run.config, run


def show_figures(run: Run, stage: Stage, names: list[str] | None = None) -> None:
    """Display the stage's figures (all it declares and wrote, or the named ones)."""
    from IPython.display import Image, Markdown, display

    for figure in stage.figures:
        if names is not None and figure.file not in names:
            continue
        path = run.figure(stage, figure.file)
        if path.exists():
            display(Markdown(f"**{figure.caption}** (`{stage.name}/figures/{figure.file}`)"))
            display(Image(filename=str(path)))
