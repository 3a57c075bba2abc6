"""What every stage notebook does first: find the project, resolve the config, open the run."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from spl.artifacts import Run
from spl.config import Config, config_from_dict, load_config


def find_project_root(start: Path | None = None) -> Path:
    """The folder holding the project's pyproject.toml, from here or above (JupyterLab opens
    notebooks with notebooks/ as the working directory; runs/ live one level up)."""
    here = (start or Path.cwd()).resolve()
    for folder in (here, *here.parents):
        if (folder / "pyproject.toml").exists() and (folder / "spl").is_dir():
            return folder
    return here


def setup(profile: str | None = "quick", config_file: str = "", overrides: dict[str, Any] | None = None,
          run_id: str = "", from_run: str = "runs/latest") -> tuple[Config, Run]:
    """chdir to the project root; config from a profile (+file, overrides) or from a run folder.

    With an empty `profile`, the configuration saved in `from_run` (default `runs/latest`)
    is reused, so a later stage's notebook runs on the last study without editing.
    """
    os.chdir(find_project_root())
    if not profile and not (Path(from_run) / "config.yaml").exists():
        raise FileNotFoundError(
            f"no run to continue: {from_run}/config.yaml does not exist; run the earlier stages "
            "first (e.g. `spl reproduce --profile quick`) or set the notebook's `profile` parameter"
        )
    overrides = dict(overrides or {})
    if run_id:
        overrides["run_id"] = run_id
    if not profile:
        import yaml

        saved = yaml.safe_load((Path(from_run) / "config.yaml").read_text())
        cfg = config_from_dict(saved)
        if overrides:
            cfg = load_config(cfg.profile, None, {**_flatten(cfg.to_dict()), **overrides})
    else:
        cfg = load_config(profile or None, config_file or None, overrides)
    return cfg, Run(cfg)


def _flatten(values: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in values.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out
