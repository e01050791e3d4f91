"""Imports run one way: no cycle among the `pipeline/` modules, function-local imports included.

The graph is read from the source with `ast`: every `import` and `from ... import` of a `pipeline`
module at any depth (module level, functions, methods, try blocks) is an edge; a package is its
`__init__.py`; imports under `if TYPE_CHECKING:` are left out. A lower layer that needs a higher
one to fill it in takes a registration (`@ENCODERS.register`) instead of importing it.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from itertools import pairwise
from pathlib import Path

from tests.conftest import REPO

Graph = dict[str, dict[str, int]]
"""module -> {module it imports: line of the first such import}."""


def module_files(root: Path, package: str = "pipeline") -> dict[str, Path]:
    """Dotted module name -> source file, for every module under `root / package`."""
    files = {}
    for path in sorted((root / package).rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        files[".".join(parts)] = path
    return files


def _type_checking(node: ast.AST) -> bool:
    """Whether `node` is `if TYPE_CHECKING:` (or `if typing.TYPE_CHECKING:`)."""
    if not isinstance(node, ast.If):
        return False
    test = node.test
    name = test.id if isinstance(test, ast.Name) else getattr(test, "attr", None)
    return name == "TYPE_CHECKING"


def import_nodes(node: ast.AST) -> Iterator[ast.Import | ast.ImportFrom]:
    """Every import statement below `node`, except those in the body of `if TYPE_CHECKING:`."""
    for child in ast.iter_child_nodes(node):
        if isinstance(child, ast.Import | ast.ImportFrom):
            yield child
        elif _type_checking(child):
            yield from import_nodes(ast.Module(body=child.orelse, type_ignores=[]))
        else:
            yield from import_nodes(child)


def imported_names(module: str, is_package: bool, node: ast.Import | ast.ImportFrom) -> list[str]:
    """Absolute dotted names an import statement of `module` reaches (a name may be an object)."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    base = node.module or ""
    if node.level:
        package = module.split(".") if is_package else module.split(".")[:-1]
        package = package[: len(package) - node.level + 1]
        base = ".".join([*package, *([node.module] if node.module else [])])
    return [f"{base}.{alias.name}" for alias in node.names]


def resolve(name: str, modules: dict[str, Path]) -> str | None:
    """The longest prefix of `name` that is a module of the tree, or None (not ours)."""
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def build_graph(root: Path, package: str = "pipeline") -> Graph:
    """The import graph of the modules under `root / package`, self-imports left out."""
    modules = module_files(root, package)
    graph: Graph = {}
    for module, path in modules.items():
        edges = graph.setdefault(module, {})
        is_package = path.name == "__init__.py"
        for node in import_nodes(ast.parse(path.read_text(), str(path))):
            for name in imported_names(module, is_package, node):
                target = resolve(name, modules)
                if target is not None and target != module:
                    edges.setdefault(target, node.lineno)
    return graph


def strongly_connected(graph: Graph) -> list[list[str]]:
    """Tarjan's strongly connected components with more than one module, each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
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
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def shortest_cycle(graph: Graph, component: list[str]) -> list[str]:
    """A shortest cycle through the first module of `component`, inside it: [a, b, ..., a]."""
    start, inside = component[0], set(component)
    paths = {start: [start]}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph[v]):
                if w == start:
                    return [*paths[v], start]
                if w in inside and w not in paths:
                    paths[w] = [*paths[v], w]
                    nxt.append(w)
        frontier = nxt
    raise AssertionError(f"{component} is not strongly connected")


def describe_cycle(graph: Graph, cycle: list[str], files: dict[str, Path], root: Path) -> str:
    """`a (file:line where a imports b) -> b (...) -> ... -> a`."""
    steps = [f"{a} ({files[a].relative_to(root)}:{graph[a][b]})" for a, b in pairwise(cycle)]
    return " -> ".join([*steps, cycle[-1]])


def cycle_report(root: Path, package: str = "pipeline") -> list[str]:
    """One entry per tangle (strongly connected set of modules) under `root / package`: a shortest
    cycle in it, with the other modules of the tangle when there are more."""
    graph, files = build_graph(root, package), module_files(root, package)
    report = []
    for component in strongly_connected(graph):
        cycle = shortest_cycle(graph, component)
        line = describe_cycle(graph, cycle, files, root)
        others = [m for m in component if m not in cycle]
        report.append(line + (f"\n  also tangled in it: {', '.join(others)}" if others else ""))
    return report


def test_pipeline_imports_have_no_cycle():
    cycles = cycle_report(REPO)
    assert not cycles, "import cycles (lower layers must not import higher ones):\n" + "\n".join(
        cycles
    )


def test_graph_sees_function_local_imports():
    graph = build_graph(REPO)
    assert len(graph) > 50
    assert "pipeline.config" in graph["pipeline.cli"]  # imported inside the commands only


def test_a_cycle_through_a_local_relative_import_is_named(tmp_path):
    files = {
        "__init__.py": "",
        "a.py": "from pipeline.b import f\nfrom pipeline import c\n",
        "b.py": "def f():\n    from . import a\n",
        "c.py": "import typing\nif typing.TYPE_CHECKING:\n    from pipeline.a import f\n",
    }
    (tmp_path / "pipeline").mkdir()
    for name, text in files.items():
        (tmp_path / "pipeline" / name).write_text(text)
    assert cycle_report(tmp_path) == [
        f"pipeline.a ({Path('pipeline/a.py')}:1) -> pipeline.b ({Path('pipeline/b.py')}:2) "
        "-> pipeline.a"
    ]
