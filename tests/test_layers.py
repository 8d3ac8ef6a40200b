"""The floors of the house, checked on the import graph of the library.

The graph is built with ``ast`` from every module of ``bpa``, ``averaging``, ``triangulation``
and ``hardware`` (module-level and function-local imports alike), and the test fails on:

* any import cycle between our modules;
* any import that goes up a floor: the Ball-Pivoting core (``bpa`` less ``bpa.app``) imports
  nothing of ours; ``triangulation`` and ``averaging`` stand on the core only; ``hardware`` on
  the core and ``triangulation``; only the front door (``bpa.app``, ``bpa.__main__``) imports
  every floor;
* any import of another package's private names (a module or a name starting with ``_``);
* any function-local import of our own packages outside the CLI module, which keeps its
  sub-commands lazy so that ``bpa --help`` stays instant.
"""
from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("bpa", "averaging", "triangulation", "hardware")
# The only module allowed to import our own packages inside functions: the CLI dispatcher,
# which imports a sub-command's module when that sub-command runs.
LAZY_IMPORTERS = {"bpa.app.cli"}
# Which packages each package may import, besides itself.
MAY_IMPORT = {
    "core": set(),
    "triangulation": {"core"},
    "averaging": {"core"},
    "hardware": {"core", "triangulation"},
    "app": {"core", "triangulation", "averaging", "hardware"},
}


@dataclass(frozen=True)
class Edge:
    importer: str
    imported: str           # the module imported
    names: tuple[str, ...]  # the names taken from it (empty for ``import x``)
    line: int
    local: bool             # inside a function


def package_of(module: str) -> str:
    """The floor a module belongs to: 'core', 'app', or a top-level package name."""
    if module.startswith("bpa."):
        rest = module.split(".")[1]
        return "app" if rest in ("app", "__main__") else "core"
    if module == "bpa":
        return "core"
    return module.split(".")[0]


def module_files(root: Path = ROOT) -> dict[str, Path]:
    files = {}
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            files[".".join(parts)] = path
    return files


def _resolve(importer: str, is_package: bool, module: str | None, level: int) -> str:
    if level == 0:
        return module or ""
    base = importer.split(".")
    if not is_package:
        base = base[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([module] if module else []))


def import_edges(module: str, path: Path, known: set[str]) -> list[Edge]:
    """Every import of one of our modules in ``path``, with whether it sits in a function."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_package = path.name == "__init__.py"
    local_lines = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            for inner in ast.walk(node):
                if isinstance(inner, (ast.Import, ast.ImportFrom)):
                    local_lines.add(id(inner))
    edges = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] in PACKAGES:
                    edges.append(Edge(module, alias.name, (), node.lineno, id(node) in local_lines))
        elif isinstance(node, ast.ImportFrom):
            target = _resolve(module, is_package, node.module, node.level)
            if target.split(".")[0] not in PACKAGES:
                continue
            plain = []
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                if sub in known:  # ``from pkg import submodule``: an import of that module
                    edges.append(Edge(module, sub, (), node.lineno, id(node) in local_lines))
                else:
                    plain.append(alias.name)
            if plain or not node.names:
                edges.append(Edge(module, target, tuple(plain), node.lineno,
                                  id(node) in local_lines))
    return edges


def build_graph(root: Path = ROOT) -> list[Edge]:
    files = module_files(root)
    known = set(files)
    edges = []
    for module, path in files.items():
        edges.extend(import_edges(module, path, known))
    return edges


def find_cycles(edges: list[Edge]) -> list[list[str]]:
    """Strongly connected components with more than one module (or a self-loop)."""
    graph: dict[str, set[str]] = {}
    for e in edges:
        if e.imported != e.importer:
            graph.setdefault(e.importer, set()).add(e.imported)
        graph.setdefault(e.imported, set())
    index, low, stack, on_stack, out = {}, {}, [], set(), []
    counter = [0]

    def strongconnect(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                strongconnect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            strongconnect(v)
    return out


def _is_dunder(name: str) -> bool:
    """``__version__`` and the like: public by Python's convention, not private."""
    return name.startswith("__") and name.endswith("__") and len(name) > 4


def _is_private_module(module: str) -> bool:
    return any(part.startswith("_") and part != "__main__" for part in module.split(".")[1:])


def layer_violations(edges: list[Edge]) -> list[str]:
    out = []
    for e in edges:
        src, dst = package_of(e.importer), package_of(e.imported)
        where = f"{e.importer}:{e.line} imports {e.imported}"
        if src != dst and dst not in MAY_IMPORT[src]:
            out.append(f"{where}: {src} may not import {dst}")
        if src != dst:
            if _is_private_module(e.imported):
                out.append(f"{where}: a private module of {dst}")
            private = [n for n in e.names if n.startswith("_") and not _is_dunder(n)]
            if private:
                out.append(f"{where}: private names {private} of {dst}")
        if e.local and e.importer not in LAZY_IMPORTERS:
            out.append(f"{where}: inside a function (import at the top of the module)")
    return out


def test_graph_sees_the_library():
    edges = build_graph()
    importers = {e.importer for e in edges}
    # A guard against a walker that silently finds nothing.
    assert {"bpa.pivoting", "averaging.merge", "hardware.scan_loop"} <= importers


def test_no_import_cycles():
    cycles = find_cycles(build_graph())
    assert cycles == [], "import cycles:\n" + "\n".join(" <-> ".join(c) for c in cycles)


def test_floors_and_private_names():
    violations = layer_violations(build_graph())
    assert violations == [], "\n".join(violations)


@pytest.mark.parametrize(
    "importer, source, expected",
    [
        ("bpa.pivoting", "from averaging import average_clouds\n", "core may not import averaging"),
        ("averaging.merge", "from triangulation import triangulate\n",
         "averaging may not import triangulation"),
        ("hardware.scan_loop", "from bpa._grid import build_grid\n", "a private module of core"),
        ("triangulation.camera", "from bpa.io import _read_ply\n", "private names"),
        ("hardware.scan_loop", "from bpa import __version__, _grid\n", "private names ['_grid']"),
        ("bpa.io", "def f():\n    import bpa.pivoting\n", "inside a function"),
    ],
)
def test_a_bad_import_is_caught(tmp_path, importer, source, expected):
    """Each rule fails on a deliberately bad import, in a copy of the library."""
    parts = importer.split(".")
    path = tmp_path.joinpath(*parts).with_suffix(".py")
    path.parent.mkdir(parents=True, exist_ok=True)
    for parent in path.parents:
        if parent == tmp_path:
            break
        (parent / "__init__.py").touch()
    path.write_text(source)
    violations = layer_violations(build_graph(tmp_path))
    assert any(expected in v for v in violations), violations


def test_a_cycle_is_caught(tmp_path):
    (tmp_path / "bpa").mkdir()
    (tmp_path / "bpa" / "__init__.py").touch()
    (tmp_path / "bpa" / "a.py").write_text("from bpa import b\n")
    (tmp_path / "bpa" / "b.py").write_text("from bpa.a import x\n")
    assert find_cycles(build_graph(tmp_path)) == [["bpa.a", "bpa.b"]]
