"""The structure's promises: a configuration that imports nothing heavy, one stage registry."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import spl
from spl import stages
from spl.artifacts import module_sources
from spl.pipeline import stage_sources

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
        "from spl.cli import main\nimport contextlib, io\nwith contextlib.redirect_stdout(io.StringIO()):\n"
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
        if path == SPL / "stages.py":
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
    """`spl.detect.stage` -> `detect/stage.py` (relative to spl/)."""
    return "/".join(module.split(".")[1:]) + ".py"


def test_figure_code_is_not_part_of_a_stage_key():
    """Redrawing a plot must not recompute data: no figures module is a stage's code, though
    each is its figures' code (tests/test_cache.py checks each stage's code set)."""
    for stage in stages.STAGES:
        assert not [s for s in stage_sources(stage) if s.endswith("figures.py")], stage.name
        figure_code = module_sources(stage.figures_module, figures=True)
        assert {_source(stage.figures_module), "figures.py"} <= set(figure_code), stage.name


# --------------------------------------------------------------------------- the import graph

#: The packages of the stages 01-08 (the twin is a data source the sweep also renders, not a stage).
STAGE_ONLY = tuple(dict.fromkeys(s.module.rsplit(".", 1)[0] for s in stages.STAGES))
#: What runs the stages or reads several: the CLI, the report, reproduce, ablate, doctor, export, score.
APPLICATION = (
    "spl.cli",
    "spl.report",
    "spl.reproduce",
    "spl.ablate",
    "spl.sensitivity",
    "spl.construction",
    "spl.doctor",
    "spl.export",
    "spl.score",
)


def _package_of(module: str) -> str | None:
    return next((p for p in STAGE_ONLY if module == p or module.startswith(p + ".")), None)


def _spl_imports(path: Path) -> set[str]:
    """Every `spl` module a file imports, at its top or inside a function."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module == "spl":
            out |= {f"spl.{a.name}" for a in node.names}  # from spl import detect
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
    return {m for m in out if m == "spl" or m.startswith("spl.")}


def import_violations(root: Path) -> list[str]:
    """'a -> b' for every module of a stage package importing another stage's package, and every
    library module (neither a stage's nor the application's) importing any stage's package."""
    found = []
    for path in sorted(root.rglob("*.py")):
        module = ".".join(("spl", *path.relative_to(root).with_suffix("").parts)).removesuffix(".__init__")
        mine = _package_of(module)
        if mine is None and module.startswith(APPLICATION):
            continue
        for imported in sorted(_spl_imports(path)):
            theirs = _package_of(imported)
            if theirs is not None and theirs != mine:
                found.append(f"{module} -> {imported}")
    return found


def test_no_stage_package_imports_another_and_no_library_module_imports_a_stage():
    assert len(STAGE_ONLY) == len(stages.STAGES) == 8
    assert import_violations(SPL) == []


def test_the_import_graph_check_finds_a_sibling_import_even_inside_a_function(tmp_path):
    (tmp_path / "sweep").mkdir()
    (tmp_path / "sweep" / "late.py").write_text("def f():\n    from spl.track.stage import compute\n")
    (tmp_path / "helpers.py").write_text("from spl import catalog\nfrom spl.detect import scoring\n")
    (tmp_path / "report.py").write_text("from spl.evaluate import tables\n")  # the application may
    (tmp_path / "more.py").write_text("import spl.localize.stage\nfrom spl import evaluate, frames\n")
    assert import_violations(tmp_path) == [
        "spl.helpers -> spl.detect",
        "spl.more -> spl.evaluate",
        "spl.more -> spl.localize.stage",
        "spl.sweep.late -> spl.track.stage",
    ]
