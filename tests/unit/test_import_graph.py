"""Dependencies run one way, comparisons -> reference -> mps, and no project module imports
itself through others.

The graph is read statically: every module's source is parsed with `ast`, and every import
counts, also one inside a function (a lazy import is still a dependency: it runs whenever that
function does); an import under `if TYPE_CHECKING:` never runs and does not count.
`from pkg import name` is an edge to the module pkg.name when that is a module, else to pkg;
importing pkg.sub also imports every package above it (their __init__ runs first), except the
importer's own packages, which are loaded before the importer can run.
"""

from __future__ import annotations

import ast
import importlib.util
import textwrap
from collections.abc import Iterable
from pathlib import Path

import pytest

# Bottom to top: a module may import its own floor or any floor below, never one above.
FLOORS = ("mps", "reference", "comparisons")


def package_modules(packages: Iterable[str], roots: dict[str, Path] | None = None):
    """Module name -> (source path, is a package) for every module of the installed packages."""
    modules: dict[str, tuple[Path, bool]] = {}
    for package in packages:
        if roots is not None:
            root = roots[package]
        else:
            spec = importlib.util.find_spec(package)
            assert spec is not None and spec.submodule_search_locations, package
            root = Path(next(iter(spec.submodule_search_locations)))
        for path in sorted(root.rglob("*.py")):
            parts = (package, *path.relative_to(root).with_suffix("").parts)
            is_package = parts[-1] == "__init__"
            name = ".".join(parts[:-1] if is_package else parts)
            modules[name] = (path, is_package)
    return modules


def _ancestors(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def _type_checking_only(tree: ast.AST) -> set[int]:
    """ids of the import nodes under `if TYPE_CHECKING:`: read by type checkers only, never
    executed, so they load nothing and can close no cycle."""
    guarded: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If):
            test = node.test
            name = test.id if isinstance(test, ast.Name) else getattr(test, "attr", None)
            if name == "TYPE_CHECKING":
                for stmt in node.body:
                    guarded.update(id(sub) for sub in ast.walk(stmt))
    return guarded


def _imported_names(module: str, is_package: bool, tree: ast.AST, known: set[str]):
    """(imported module, line) for every executed import statement anywhere in a module's
    tree (inside functions too; not those under `if TYPE_CHECKING:`)."""
    package = module if is_package else module.rpartition(".")[0]
    skipped = _type_checking_only(tree)
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = package.split(".")
                keep = len(base_parts) - (node.level - 1)
                assert keep > 0, f"{module}:{node.lineno}: relative import above the top package"
                base = ".".join(base_parts[:keep] + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            yield base, node.lineno
            for alias in node.names:
                if f"{base}.{alias.name}" in known:
                    yield f"{base}.{alias.name}", node.lineno


def import_graph(modules: dict[str, tuple[Path, bool]]) -> dict[str, dict[str, int]]:
    """Module -> {imported project module: first line}, over project modules only."""
    known = set(modules)
    floors = {name.split(".")[0] for name in known}
    graph: dict[str, dict[str, int]] = {}
    for module, (path, is_package) in modules.items():
        edges: dict[str, int] = {}
        own = set(_ancestors(module))
        tree = ast.parse(path.read_text(), filename=str(path))
        for target, line in _imported_names(module, is_package, tree, known):
            if target.split(".")[0] not in floors:
                continue  # a third-party or standard-library module
            for name in (*_ancestors(target), target):
                if name != module and name not in own:
                    edges.setdefault(name, line)
        graph[module] = edges
    return graph


def upward_edges(graph: dict[str, dict[str, int]], floors: tuple[str, ...] = FLOORS) -> list[str]:
    """Each import of a module on a higher floor (the deepest module imported, not the
    packages above it that come with it)."""
    rank = {floor: i for i, floor in enumerate(floors)}
    found = []
    for module, edges in sorted(graph.items()):
        for target, line in sorted(edges.items()):
            if any(other.startswith(target + ".") for other in edges):
                continue  # a package above a module imported: reported with that module
            if rank[target.split(".")[0]] > rank[module.split(".")[0]]:
                found.append(f"{module} (line {line}) imports {target}")
    return found


def import_cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """One cycle path (first module repeated at the end) per strongly connected component."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def connect(node: str) -> None:  # Tarjan's algorithm
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in graph.get(node, {}):
            if nxt not in graph:
                continue
            if nxt not in index:
                connect(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                components.append(component)

    for node in sorted(graph):
        if node not in index:
            connect(node)
    return [_cycle_through(sorted(c)[0], set(c), graph) for c in components]


def _cycle_through(start: str, members: set[str], graph: dict[str, dict[str, int]]) -> list[str]:
    """The shortest path from `start` back to itself inside one component (breadth first)."""
    previous: dict[str, str] = {}
    frontier = [start]
    while frontier:
        following = []
        for node in frontier:
            for nxt in sorted(graph[node]):
                if nxt not in members:
                    continue
                if nxt == start:
                    path = [node]
                    while path[-1] != start:
                        path.append(previous[path[-1]])
                    return [*reversed(path), start]
                if nxt not in previous:
                    previous[nxt] = node
                    following.append(nxt)
        frontier = following
    raise AssertionError(f"{start}: no cycle in its component")  # Tarjan found one


def _describe(cycle: list[str], graph: dict[str, dict[str, int]]) -> str:
    steps = [f"{a} (line {graph[a][b]})" for a, b in zip(cycle, cycle[1:])]
    return " -> ".join([*steps, cycle[-1]])


@pytest.fixture(scope="module")
def project_graph():
    return import_graph(package_modules(FLOORS))


def test_no_module_imports_a_floor_above_its_own(project_graph):
    found = upward_edges(project_graph)
    assert not found, "upward imports (allowed: comparisons -> reference -> mps):\n" + "\n".join(
        found
    )


def test_no_import_cycles_among_project_modules(project_graph):
    cycles = import_cycles(project_graph)
    assert not cycles, "import cycles:\n" + "\n".join(_describe(c, project_graph) for c in cycles)


def test_the_walker_sees_every_import_form(tmp_path):
    """Lazy, relative and `from pkg import submodule` imports are edges; packages above the
    imported module are too; a cycle is reported with its path, an upward import by name."""
    files = {
        "low/__init__.py": "",
        "low/a.py": "def f():\n    from . import b\n",
        "low/b.py": "from .sub import c\n",
        "low/sub/__init__.py": "",
        "low/sub/c.py": "import low.a\nimport numpy\n",
        "low/d.py": "from low import sub\ndef g():\n    import high.e\n",
        "high/__init__.py": "from .e import h\n",
        "high/e.py": "from low.sub import c\nh = c\n",
    }
    for name, text in files.items():
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))
    graph = import_graph(
        package_modules(("low", "high"), roots={"low": tmp_path / "low", "high": tmp_path / "high"})
    )
    assert graph["low.a"] == {"low.b": 2}
    assert graph["low.b"] == {"low.sub": 1, "low.sub.c": 1}
    assert graph["low.sub.c"] == {"low.a": 1}  # its own packages and numpy are no edges
    assert graph["low.d"] == {"low.sub": 1, "high": 3, "high.e": 3}
    assert graph["high"] == {"high.e": 1}  # in a package, "." is the package itself
    assert graph["high.e"] == {"low": 1, "low.sub": 1, "low.sub.c": 1}
    assert upward_edges(graph, floors=("low", "high")) == ["low.d (line 3) imports high.e"]
    assert import_cycles(graph) == [["low.a", "low.b", "low.sub.c", "low.a"]]
    assert _describe(import_cycles(graph)[0], graph) == (
        "low.a (line 2) -> low.b (line 1) -> low.sub.c (line 1) -> low.a"
    )
