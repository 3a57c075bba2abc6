"""A stage's code, found from its imports: the module, the packages importing it executes, and every
module under `spl/` they import, transitively (static `ast` analysis, relative imports and imports inside
functions included), less figures modules and the stage registry; and its fingerprint (paths relative to
`spl/` and bytes, so any checkout location gives the same). `tests/test_structure.py` reads the import
graph with the same functions."""

from __future__ import annotations

import ast
import hashlib
from collections.abc import Iterable
from pathlib import Path

import spl

SPL_ROOT = Path(spl.__file__).resolve().parent
#: Modules that are not a stage's code though every stage imports them: the registry declares
#: stages (the fields that shape a stage's outputs enter its cache key themselves), so a caption,
#: a figure or a new stage recomputes nothing.
NOT_CODE = ("stages/__init__.py",)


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
