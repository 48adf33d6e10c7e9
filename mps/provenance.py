"""Where a result came from: code version, solver-code hash, library versions, machine.

The code hash decides whether a stored run is still valid (comparisons.store puts it in
every run key). It covers the code that can execute in a run: the static import closure of
the solver's entry modules within the project packages (`module_closure`, less the modules
in EXCLUDED_MODULES that cannot change a number), hashed by CONTENT (`code_hash`). Data a run
loads is not code: a relaxed arrangement decides only the runs that start from it, so its
digest is in those runs' keys (mps.arrangements.arrangement_sha256, read by the run store)
and not in the hash of every run. What follows from that:

- Editing a module outside the closure (the command line, a benchmark, a study, the
  progress bar) never changes the hash.
- Editing any module in the closure changes the hash. Shipping or regenerating a relaxed
  arrangement does not: it changes the keys of the runs that start from it only.
- Module names and paths are not hashed, only the multiset of module contents. Moving or
  renaming a file changes nothing as long as no content in the closure changes: a file
  outside the closure, or an entry module itself (its importers, the solver registry and
  the executor, are outside the closure). Moving a module that the closure imports changes
  the hash through its importers' edited import lines: their text changed, so the runs
  they compute are rightly treated as new. (Two modules exchanging their whole contents
  would go unnoticed; no real edit does that.)

The closure is found by reading source with `ast`; this module imports none of the
modules it hashes (it sits at the bottom of mps and imports nothing from the project).
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib.metadata
import importlib.util
import platform
import subprocess
from collections.abc import Iterator, Sequence
from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parent.parent
LIBRARIES = ("numpy", "scipy", "numba", "fipy", "py-pde", "xarray", "netCDF4", "pyamg")

# The packages whose modules can be in a code closure; imports of anything else (numpy,
# scipy, ...) are libraries, recorded by version (`library_versions`), not hashed.
PROJECT_PACKAGES = ("mps", "reference", "comparisons")

# Modules left out of every closure (and not followed further) because their content
# cannot change a run's numbers:
# - mps.progress draws the tqdm bar of simulated time; solvers only call run_bar and
#   advance_to on it, and nothing reads a value back from the bar.
# - mps.timing accumulates wall and CPU seconds per phase of a step (perf_counter and
#   process_time around a block); the seconds are written as wall_time_* attributes,
#   which measure the machine, and never feed back into a computed field.
# - mps.provenance (this module) records where a run came from (versions, machine) and
#   computes the key itself; a change of how the key is computed changes keys anyway.
# - mps.presets maps a method name to option values; MPSOptions.from_dict resolves the name
#   before the options exist, and the resolved values are what the run and its key hold, so
#   a preset's content reaches a number only through keyed options (it also names the
#   preset in the run file's mps_method attribute, which no computation reads).
EXCLUDED_MODULES = frozenset({"mps.progress", "mps.timing", "mps.provenance", "mps.presets"})

# The entry modules of each built-in solver: the modules whose import closure computes its
# runs. The solver registry (comparisons.solvers) is the authority and passes its own entry
# modules to the run store; this copy exists because mps cannot import comparisons, and
# serves the solver_code_hash attribute that mps.io writes into every run file.
SOLVER_ENTRY_MODULES = {
    "mps": ("mps.run",),
    "projection": ("reference.projection",),
    "fipy": ("reference.fipy_solver",),
    "pypde": ("reference.pypde_solver",),
}


class CodeClosureError(ValueError):
    """An entry module of a code hash is not a module of the project packages."""


# The paths whose uncommitted changes make a checkout's code "-dirty": the code and its
# build, not the reports and run files that `make compare` itself rewrites.
CODE_PATHS = ("mps", "reference", "comparisons", "pyproject.toml")


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", *args], cwd=PACKAGE_ROOT, capture_output=True, text=True, timeout=10
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


@functools.cache
def code_version() -> str:
    """The git commit of the checkout (with -dirty when its code has uncommitted changes),
    or the installed package version."""
    commit = _git("rev-parse", "--short=12", "HEAD")
    if commit:
        changed = _git("status", "--porcelain", "--untracked-files=no", "--", *CODE_PATHS)
        return f"git:{commit}" + ("-dirty" if changed else "")
    try:
        return "mpsbench " + importlib.metadata.version("mpsbench")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


@functools.cache
def library_versions() -> dict[str, str]:
    versions = {}
    for lib in LIBRARIES:
        try:
            versions[lib] = importlib.metadata.version(lib)
        except importlib.metadata.PackageNotFoundError:
            versions[lib] = "not installed"
    return versions


# --------------------------------------------------------------------------- code closure


class _SourceTree:
    """Where the project's modules' source files are, without importing any of them.

    With `root`, the packages are root/mps, root/reference, root/comparisons (a copy of
    the tree in a test). Without, each package is where Python would import it from
    (its spec's search locations; finding a top-level spec does not import it).
    """

    def __init__(self, root: str | Path | None) -> None:
        self.root = None if root is None else Path(root)

    @functools.cached_property
    def package_dirs(self) -> dict[str, tuple[Path, ...]]:
        dirs = {}
        for package in PROJECT_PACKAGES:
            if self.root is not None:
                dirs[package] = (self.root / package,)
                continue
            spec = importlib.util.find_spec(package)
            locations = spec.submodule_search_locations if spec is not None else None
            dirs[package] = tuple(Path(p) for p in locations or ())
        return dirs

    def source(self, module: str) -> Path | None:
        """The source file of `module` (a .py file or a package's __init__.py), or None."""
        top, *rest = module.split(".")
        for base in self.package_dirs.get(top, ()):
            path = base.joinpath(*rest)
            for candidate in (path / "__init__.py", path.with_suffix(".py")):
                if candidate.is_file():
                    return candidate
        return None

    def is_package(self, module: str) -> bool:
        path = self.source(module)
        return path is not None and path.name == "__init__.py"


def _is_project_module(name: str) -> bool:
    return name.split(".")[0] in PROJECT_PACKAGES


def _with_parents(module: str) -> list[str]:
    """`module` and the packages Python imports before it: a.b.c -> a, a.b, a.b.c."""
    parts = module.split(".")
    return [".".join(parts[: i + 1]) for i in range(len(parts))]


def _import_statements(statements: list[ast.stmt]) -> Iterator[ast.Import | ast.ImportFrom]:
    """The import statements among `statements` and in every block nested in them (function
    and class bodies, branches, loops, with and try blocks, match cases). An import is a
    statement, so expressions need not be searched."""
    for node in statements:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
            continue
        for block in ("body", "orelse", "finalbody", "handlers", "cases"):
            nested = getattr(node, block, None)
            if isinstance(nested, list):
                yield from _import_statements(nested)


def _imported_modules(module: str, tree: _SourceTree) -> set[str]:
    """The project modules that `module`'s source imports, anywhere in it (lazy imports in
    functions count: they run during a run). Parent packages are included, since Python
    runs them first; `from a import b` counts a.b when it is a submodule, else only a."""
    path = tree.source(module)
    syntax = ast.parse(path.read_bytes(), filename=str(path))
    package = module if tree.is_package(module) else module.rpartition(".")[0]
    found: set[str] = set()
    for node in _import_statements(syntax.body):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        else:
            if node.level:
                parts = package.split(".")
                base_parts = parts[: len(parts) - (node.level - 1)]
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            names = [base]
            names += [f"{base}.{alias.name}" for alias in node.names if alias.name != "*"]
        for name in names:
            if _is_project_module(name) and tree.source(name) is not None:
                found.update(_with_parents(name))
    return found


def _check_entries(entries: Sequence[str], tree: _SourceTree) -> tuple[str, ...]:
    if isinstance(entries, str) or not all(isinstance(e, str) for e in entries):
        raise CodeClosureError(
            f"entries = {entries!r}: must be a sequence of module names, e.g. ('mps.run',)"
        )
    for entry in entries:
        if not _is_project_module(entry) or tree.source(entry) is None:
            where = ", ".join(str(d) for dirs in tree.package_dirs.values() for d in dirs)
            raise CodeClosureError(
                f"entry module {entry!r}: no such module in the project packages "
                f"({', '.join(PROJECT_PACKAGES)}; searched {where or 'nothing found'})"
            )
    return tuple(entries)


def _closure(entries: Sequence[str], tree: _SourceTree) -> tuple[str, ...]:
    todo = [m for entry in _check_entries(entries, tree) for m in _with_parents(entry)]
    seen: set[str] = set()
    while todo:
        module = todo.pop()
        if module in seen or module in EXCLUDED_MODULES:
            continue
        seen.add(module)
        todo.extend(_imported_modules(module, tree) - seen)
    return tuple(sorted(seen))


def module_closure(entries: Sequence[str], *, root: str | Path | None = None) -> tuple[str, ...]:
    """The project modules (sorted) that importing and running `entries` can execute.

    The static import closure within mps, reference and comparisons: `import a.b`,
    `from a import b` (b a submodule or a name), relative imports and imports inside
    functions are followed, with the packages each import runs first. EXCLUDED_MODULES
    are left out and not followed. Imports made from a computed name (importlib) are not
    seen, which is why a solver is named by its entry modules. `root` is a directory
    holding copies of the packages (default: where Python imports them from).
    """
    return _closure(entries, _SourceTree(root))


def closure_digests(entries: Sequence[str], *, root: str | Path | None = None) -> dict[str, str]:
    """SHA-256 of the content of each module in the closure of `entries`, keyed by module
    name. A module's name is not hashed: its importers' text names it."""
    tree = _SourceTree(root)
    return {
        m: hashlib.sha256(tree.source(m).read_bytes()).hexdigest() for m in _closure(entries, tree)
    }


def code_hash(entries: Sequence[str], *, root: str | Path | None = None) -> str:
    """The hash of the code that computes runs from `entries` (16 hex digits).

    SHA-256 over the sorted per-file content digests of `closure_digests`: names and paths
    are not hashed, so only content decides it (see the module docstring for what that
    makes invariant). Cached per entries for the installed tree (no `root`).
    """
    if root is None:
        return _installed_code_hash(_check_entries(entries, _SourceTree(None)))
    return _hash_of_digests(closure_digests(entries, root=root))


@functools.cache
def _installed_code_hash(entries: tuple[str, ...]) -> str:
    return _hash_of_digests(closure_digests(entries))


def _hash_of_digests(digests: dict[str, str]) -> str:
    return hashlib.sha256("\n".join(sorted(digests.values())).encode()).hexdigest()[:16]


def solver_entry_modules(solver: str) -> tuple[str, ...]:
    """The entry modules of a built-in solver; for any other name (a solver registered at
    run time, e.g. a test's fake) all built-in entry modules, since it may use any of them."""
    if solver in SOLVER_ENTRY_MODULES:
        return SOLVER_ENTRY_MODULES[solver]
    return tuple(sorted({m for entries in SOLVER_ENTRY_MODULES.values() for m in entries}))


def solver_code_hash(solver: str) -> str:
    """The code hash of a solver's entry modules (see `code_hash`)."""
    return code_hash(solver_entry_modules(solver))


def blas_cores() -> str:
    """The BLAS libraries loaded in this process and the kernel each uses (threadpoolctl),
    e.g. "openblas 0.3.30 Haswell": the kernel sets the round-off of every dot product, so
    two machines agree to the bit only with the same one (the Makefile pins it)."""
    # numpy and scipy load their BLAS on import; scipy.sparse.linalg brings scipy's.
    import numpy  # noqa: F401
    import scipy.sparse.linalg  # noqa: F401
    from threadpoolctl import threadpool_info

    found = sorted(
        {
            f"{lib.get('internal_api')} {lib.get('version')} {lib.get('architecture', '?')}"
            for lib in threadpool_info()
            if lib.get("user_api") == "blas"
        }
    )
    return "; ".join(found) or "none found"


def machine() -> str:
    import os

    cores = os.cpu_count()
    python = platform.python_version()
    return (
        f"{platform.machine()} {platform.system()}, {cores} cores, Python {python}, "
        f"BLAS {blas_cores()}"
    )


def provenance_attrs(solver: str) -> dict[str, str]:
    attrs = {
        "code_version": code_version(),
        "solver_code_hash": solver_code_hash(solver),
        "machine": machine(),
    }
    for lib, version in library_versions().items():
        attrs[f"version_{lib.replace('-', '_')}"] = version
    return attrs
