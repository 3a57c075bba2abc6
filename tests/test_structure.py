"""The structure's promises: a configuration that imports nothing heavy, one stage registry."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import spl
from spl import stages
from spl.runs import code
from spl.runs.code import module_sources
from spl.runs.pipeline import stage_sources

SPL = Path(spl.__file__).resolve().parent
HEAVY = ("torch", "open3d", "matplotlib", "sklearn", "papermill")
#: every stage's package, from the registry (a new stage is covered without an edit here), and the twin
STAGE_PACKAGES = (*dict.fromkeys(s.module.rsplit(".", 1)[0] for s in stages.STAGES), "spl.twin")


def _imported_after(code: str) -> set[str]:
    out = subprocess.run(
        [sys.executable, "-c", f"{code}\nimport sys\nprint('\\n'.join(sys.modules))"],
        capture_output=True,
        text=True,
        check=True,
    )
    return set(out.stdout.split())


@pytest.mark.parametrize(
    "code",
    [
        "import spl.config",
        "from spl.app.cli import main\nimport contextlib, io\nwith contextlib.redirect_stdout(io.StringIO()):\n"
        "    main(['config', '--profile', 'quick'])",
    ],
)
def test_configuration_loads_no_stage_and_no_heavy_library(code):
    modules = _imported_after(code)
    heavy = sorted(m for m in modules if m.split(".")[0] in HEAVY)
    assert not heavy, f"{code!r} imported {heavy[:5]}"
    packages = sorted(m for m in modules if m.startswith(STAGE_PACKAGES))
    assert not packages, f"{code!r} imported stage packages {packages}"


def _string_literals(path: Path):
    """Every string constant of a module except docstrings."""
    tree = ast.parse(path.read_text())
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                docstrings.add(id(first.value))
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
            yield node.lineno, node.value


def test_stage_names_are_string_literals_only_in_the_registry():
    names = [s.name for s in stages.STAGES]
    offending = []
    for path in sorted(SPL.rglob("*.py")):
        if path == SPL / "stages" / "__init__.py":
            continue
        for line, value in _string_literals(path):
            if any(name in value for name in names):
                offending.append(f"{path.relative_to(SPL)}:{line}: {value!r}")
    assert not offending, "\n".join(offending)


def test_the_literal_scan_finds_a_stage_name(tmp_path):
    """The scan above can fail: a module that names a stage in a string is found."""
    bad = tmp_path / "bad.py"
    bad.write_text('"""Docstrings may mention 03_track."""\nPATH = f"{root}/03_track/x"\n')
    assert [v for _, v in _string_literals(bad)] == ["/03_track/x"]


def test_registry_names_existing_modules_code_and_notebooks():
    root = SPL.parent
    for stage in stages.STAGES:
        for module in (stage.module, stage.figures_module):
            assert (SPL.parent / (module.replace(".", "/") + ".py")).exists(), module
        assert _source(stage.module) in stage_sources(stage)  # its code: found from its imports
        assert (root / "notebooks" / stage.notebook).exists()
        assert set(stage.reads) <= {s.name for s in stages.STAGES[: stages.STAGES.index(stage)]}
        assert stages.get(stage.verb) is stage and stages.get(stage.name) is stage
    assert len({s.verb for s in stages.STAGES}) == len(stages.STAGES)


def _source(module: str) -> str:
    """`spl.stages.detect.stage` -> `detect/stage.py` (relative to spl/)."""
    return "/".join(module.split(".")[1:]) + ".py"


def test_figure_code_is_not_part_of_a_stage_key():
    """Redrawing a plot must not recompute data: no figures module is a stage's code, though
    each is its figures' code (tests/test_cache.py checks each stage's code set)."""
    for stage in stages.STAGES:
        assert not [s for s in stage_sources(stage) if s.endswith("figures.py")], stage.name
        figure_code = module_sources(stage.figures_module, figures=True)
        assert {_source(stage.figures_module), "stages/figures.py"} <= set(figure_code), stage.name


# --------------------------------------------------------------------------- the import graph

#: The packages of the stages 01-08 (the twin is a data source the sweep also renders, not a stage).
STAGE_ONLY = tuple(dict.fromkeys(s.module.rsplit(".", 1)[0] for s in stages.STAGES))
#: What runs the stages or reads several (the CLI, the report, reproduce, ablate, doctor, export, score):
#: the one layer that may import any stage, and that nothing else imports.
APPLICATION = "spl.app"


def _package_of(module: str) -> str | None:
    return next((p for p in STAGE_ONLY if module == p or module.startswith(p + ".")), None)


def _in_application(module: str) -> bool:
    return module in (APPLICATION, "spl.__main__") or module.startswith(APPLICATION + ".")


def import_violations(root: Path) -> list[str]:
    """'a -> b' for every module of a stage package importing another stage's package, every library
    module (neither a stage's nor the application's) importing any stage's package, and every module
    outside the application importing it. Imports are read as the cache keys read them
    (`code.imported_modules`: anywhere in a file, relative ones resolved)."""
    found = []
    for path in sorted(root.rglob("*.py")):
        module = ".".join(("spl", *path.relative_to(root).with_suffix("").parts)).removesuffix(".__init__")
        if _in_application(module):
            continue
        mine = _package_of(module)
        for imported in sorted(code.imported_modules(module, path, root)):
            theirs = _package_of(imported)
            if (theirs is not None and theirs != mine) or _in_application(imported):
                found.append(f"{module} -> {imported}")
    return found


def test_no_stage_package_imports_another_and_no_library_module_imports_a_stage():
    assert len(STAGE_ONLY) == len(stages.STAGES) == 8
    assert import_violations(SPL) == []


def test_the_import_graph_check_finds_a_sibling_import_even_inside_a_function(tmp_path):
    for package in ("stages/track", "stages/detect", "stages/evaluate", "stages/localize", "app", "geometry"):
        (tmp_path / package).mkdir(parents=True)
        (tmp_path / package / "__init__.py").write_text("")
    (tmp_path / "__init__.py").write_text("")
    (tmp_path / "stages" / "__init__.py").write_text("")
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "catalog.py").write_text("")
    (tmp_path / "geometry" / "frames.py").write_text("")
    (tmp_path / "stages" / "track" / "stage.py").write_text("")
    (tmp_path / "stages" / "localize" / "stage.py").write_text("")
    (tmp_path / "stages" / "sweep").mkdir()
    (tmp_path / "stages" / "sweep" / "late.py").write_text("def f():\n    from spl.stages.track.stage import compute\n")
    (tmp_path / "stages" / "sweep" / "early.py").write_text("from ..track import stage\n")  # relative, resolved
    (tmp_path / "helpers.py").write_text("from spl.runs import catalog\nfrom spl.stages.detect import scoring\n")
    (tmp_path / "app" / "report.py").write_text("from spl.stages.evaluate import tables\n")  # the application may
    (tmp_path / "more.py").write_text("import spl.stages.localize.stage\nfrom spl.stages import evaluate\n")
    (tmp_path / "geometry" / "up.py").write_text("from spl.app import report\n")  # nothing below may
    assert import_violations(tmp_path) == [
        "spl.geometry.up -> spl.app",
        "spl.geometry.up -> spl.app.report",
        "spl.helpers -> spl.stages.detect",
        "spl.more -> spl.stages.evaluate",
        "spl.more -> spl.stages.localize",
        "spl.more -> spl.stages.localize.stage",
        "spl.stages.sweep.early -> spl.stages.track",
        "spl.stages.sweep.early -> spl.stages.track.stage",
        "spl.stages.sweep.late -> spl.stages.track",
        "spl.stages.sweep.late -> spl.stages.track.stage",
    ]


#: The layers from the top: a module imports only modules of its own layer or of a layer below it.
LAYERS = (
    ("spl.app", "spl.__main__"),
    ("spl.stages.",),  # the stage packages and what their figures share
    ("spl.twin", "spl.extractors", "spl.encoders", "spl.descriptors"),
    ("spl.geometry", "spl.datasets", "spl.poles", "spl.retrieval"),
    ("spl.runs", "spl.compute", "spl.config", "spl.errors", "spl.stages"),  # spl.stages: the registry's declarations
)
#: The twin's defaults are the sensor's measured constants (spl/geometry/sensor.py imports nothing).
LAYER_EXCEPTIONS = {("spl.config.twin", "spl.geometry.sensor"), ("spl.config.twin", "spl.geometry")}


def layer_of(module: str) -> int | None:
    """The layer's index (0 = the top), None for the package root (`spl/__init__.py`, which sets the
    portable mode before NumPy loads)."""
    if module == "spl":
        return None
    for index, prefixes in enumerate(LAYERS):
        for prefix in prefixes:
            if prefix.endswith(".") and module.startswith(prefix):
                return index
            if not prefix.endswith(".") and (module == prefix or module.startswith(prefix + ".")):
                return index
    raise AssertionError(f"{module} is in no layer: add its package to LAYERS and docs/architecture.md")


def layer_violations(root: Path) -> list[str]:
    found = []
    for path in sorted(root.rglob("*.py")):
        if "data" in path.relative_to(root).parts:
            continue
        module = ".".join(("spl", *path.relative_to(root).with_suffix("").parts)).removesuffix(".__init__")
        mine = layer_of(module)
        for imported in sorted(code.imported_modules(module, path, root)):
            theirs = layer_of(imported)
            if mine is not None and theirs is not None and theirs < mine and (module, imported) not in LAYER_EXCEPTIONS:
                found.append(f"{module} -> {imported}")
    return found


def test_each_layer_imports_only_its_own_and_the_layers_below():
    assert layer_violations(SPL) == []


def test_every_folder_of_the_package_is_in_a_layer():
    folders = sorted(p.name for p in SPL.iterdir() if p.is_dir() and p.name not in ("data", "__pycache__"))
    modules = sorted(p.stem for p in SPL.glob("*.py"))
    assert modules == ["__init__", "__main__", "errors"]  # the rest of spl/ is folders, one per concept
    for name in folders:
        layer_of(f"spl.{name}.x")  # raises for a folder no layer names


def test_the_layer_check_finds_an_import_that_runs_up(tmp_path):
    for package in ("geometry", "poles", "descriptors", "stages/track", "runs"):
        (tmp_path / package).mkdir(parents=True)
        (tmp_path / package / "__init__.py").write_text("")
    (tmp_path / "__init__.py").write_text("")
    (tmp_path / "stages" / "__init__.py").write_text("")
    (tmp_path / "descriptors" / "raw.py").write_text("from spl.geometry import frames\n")  # down: fine
    (tmp_path / "geometry" / "frames.py").write_text("def f():\n    from spl.descriptors import raw\n")  # up
    (tmp_path / "poles" / "cut.py").write_text("from spl.geometry import frames\n")  # same layer: fine
    (tmp_path / "runs" / "catalog.py").write_text("from spl import stages\nfrom spl.stages.track import stage\n")
    (tmp_path / "stages" / "track" / "stage.py").write_text("from spl.runs import catalog\n")
    assert layer_violations(tmp_path) == [
        "spl.geometry.frames -> spl.descriptors",
        "spl.geometry.frames -> spl.descriptors.raw",
        "spl.runs.catalog -> spl.stages.track",
        "spl.runs.catalog -> spl.stages.track.stage",
    ]
