"""The code part of a run key: the content of the modules that compute a run, nothing else.

Each test works on a copy of the source packages (mps, reference, comparisons) and checks one
claim of mps.provenance's docstring: edits outside a solver's import closure keep its key,
edits inside change it (and only the keys of the solvers whose closure holds the file), and
the key depends on file contents, not on their names or paths.
"""

import importlib.util
import io
import os
import shutil
import subprocess
import sys
import tokenize
from pathlib import Path

import pytest

from comparisons import store
from mps import provenance
from mps.provenance import CodeClosureError, closure_digests, code_hash, module_closure

MPS = provenance.SOLVER_ENTRY_MODULES["mps"]
PROJECTION = provenance.SOLVER_ENTRY_MODULES["projection"]


@pytest.fixture
def tree(tmp_path) -> Path:
    """A copy of the project's source packages, as Python would import them now."""
    root = tmp_path / "src"
    for package in provenance.PROJECT_PACKAGES:
        source = Path(importlib.util.find_spec(package).submodule_search_locations[0])
        shutil.copytree(source, root / package, ignore=shutil.ignore_patterns("__pycache__"))
    return root


def keys(root: Path) -> dict[str, str]:
    return {"mps": code_hash(MPS, root=root), "projection": code_hash(PROJECTION, root=root)}


def source_of(root: Path, module: str) -> Path:
    path = root.joinpath(*module.split("."))
    return path / "__init__.py" if path.is_dir() else path.with_suffix(".py")


def change_one_character(path: Path) -> None:
    """Change the last digit of the first number in the code (a real one-character edit)."""
    text = path.read_text()
    for token in tokenize.generate_tokens(io.StringIO(text).readline):
        if token.type == tokenize.NUMBER and token.string[-1].isdigit():
            row, col = token.end
            offset = sum(len(line) for line in text.splitlines(keepends=True)[: row - 1]) + col
            digit = str((int(text[offset - 1]) + 1) % 10)
            path.write_text(text[: offset - 1] + digit + text[offset:])
            return
    raise AssertionError(f"{path}: no number to change")


def cli_module(root: Path) -> str:
    """The command line's module, wherever it lives in this tree."""
    for module in ("comparisons.cli", "mps.cli"):
        if source_of(root, module).is_file():
            return module
    raise AssertionError("no command-line module found")


def test_closures_on_the_current_tree():
    mps_closure = module_closure(MPS)
    for module in (
        "mps.run",
        "mps.stepper",
        "mps.pressure",
        "mps.kernels",
        "mps.kernels.operators",
        "mps.kernels.consistent",
        "mps.kernels.neighbours",
        "mps.kernels.shifting",
        "mps.scene",
        "mps.io",
        "mps.relaxed",  # imported only inside a function of mps.arrangements
    ):
        assert module in mps_closure
    for module in ("mps.progress", "mps.timing", "mps.provenance", "mps.bench", "mps.cli"):
        assert module not in mps_closure
    assert all(m.split(".")[0] == "mps" for m in mps_closure)

    projection_closure = module_closure(PROJECTION)
    assert {"reference.projection", "reference.grid", "mps.scene", "mps.io"} <= set(
        projection_closure
    )
    assert not any(
        m.startswith(("mps.kernels", "mps.run", "comparisons")) for m in projection_closure
    )
    # Data is not code: a relaxed arrangement is in the keys of the runs that start from it.
    assert all("/" not in name for name in closure_digests(MPS))
    # A preset reaches a number only through the option values it resolves to.
    assert "mps.presets" not in mps_closure
    assert not any("/" in name for name in closure_digests(PROJECTION))


def test_copied_tree_gives_the_installed_keys(tree):
    assert module_closure(MPS, root=tree) == module_closure(MPS)
    assert keys(tree) == {"mps": code_hash(MPS), "projection": code_hash(PROJECTION)}


def test_hashing_imports_none_of_the_hashed_modules():
    script = (
        "import sys\n"
        "from mps import provenance\n"
        "for solver in provenance.SOLVER_ENTRY_MODULES:\n"
        "    provenance.solver_code_hash(solver)\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in provenance.PROJECT_PACKAGES))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=os.environ, check=True
    )
    assert out.stdout.strip() == "['mps', 'mps.provenance']"


def test_edits_outside_the_closures_keep_the_keys(tree):
    before = keys(tree)
    cli = cli_module(tree)
    outside = (cli, "mps.progress", "mps.timing", "comparisons.bench_mps")
    outside += ("comparisons.bench_reference",)
    outside += ("comparisons.studies.arrangement", "comparisons.store", "comparisons.executor")
    closures = module_closure(MPS, root=tree) + module_closure(PROJECTION, root=tree)
    assert not set(outside) & set(closures)
    cli_path = source_of(tree, cli)
    text = cli_path.read_text()
    assert 'help="' in text
    cli_path.write_text(text.replace('help="', 'help="(edited) ', 1))
    for module in outside[1:]:
        change_one_character(source_of(tree, module))
    assert keys(tree) == before


def test_moving_a_file_nothing_in_the_closures_imports_keeps_the_keys(tree):
    before = keys(tree)
    cli = source_of(tree, cli_module(tree))
    other_package = "comparisons" if cli.parent.name == "mps" else "mps"
    cli.rename(tree / other_package / "cli.py")
    (tree / "comparisons" / "bench_mps.py").rename(tree / "reference" / "mps_bench.py")
    assert keys(tree) == before


@pytest.mark.parametrize(
    "edited, changed, kept",
    [
        ("mps/kernels/operators.py", "mps", "projection"),
        ("reference/projection/mac_kernels.py", "projection", "mps"),
    ],
)
def test_a_solver_kernel_edit_changes_that_solvers_key_only(tree, edited, changed, kept):
    before = keys(tree)
    change_one_character(tree / edited)
    after = keys(tree)
    assert after[changed] != before[changed]
    assert after[kept] == before[kept]


def test_a_shared_module_edit_changes_both_keys(tree):
    before = keys(tree)
    change_one_character(tree / "mps" / "scene.py")
    after = keys(tree)
    assert after["mps"] != before["mps"] and after["projection"] != before["projection"]


def test_a_preset_edit_keeps_the_keys(tree):
    before = keys(tree)
    change_one_character(tree / "mps" / "presets.py")
    assert keys(tree) == before


def _spec(arrangement: str, **options) -> store.RunSpec:
    from mps.scene import load_scene

    scene = load_scene("hot_blob")
    return store.RunSpec("mps", scene, {"particles": 16, "arrangement": arrangement, **options})


def test_a_relaxed_arrangement_is_in_the_keys_of_the_runs_that_start_from_it(tmp_path, monkeypatch):
    monkeypatch.setenv("MPSBENCH_CACHE", str(tmp_path))
    relaxed, lattice = _spec("relaxed"), _spec("lattice")
    missing = store.run_key(relaxed), store.run_key(lattice)
    arrangement = tmp_path / "arrangements" / "relaxed_1x1_N16.nc"
    arrangement.parent.mkdir()
    arrangement.write_bytes(b"positions")
    made = store.run_key(relaxed), store.run_key(lattice)
    arrangement.write_bytes(b"other positions")
    remade = store.run_key(relaxed), store.run_key(lattice)
    # A missing arrangement is not the file it becomes, and a regenerated one is another run.
    assert len({missing[0], made[0], remade[0]}) == 3
    # A lattice start depends on no arrangement file.
    assert missing[1] == made[1] == remade[1]


def test_a_given_arrangement_file_is_keyed_by_its_content_not_its_path(tmp_path):
    from mps.relaxed import PACKAGE_DATA
    from mps.scene import load_scene

    shipped = PACKAGE_DATA / "relaxed_1x1_N625.nc"
    here, there = tmp_path / "a" / "x.nc", tmp_path / "b" / "y.nc"
    for path in (here, there):
        path.parent.mkdir()
        path.write_bytes(shipped.read_bytes())
    scene = load_scene("hot_blob")

    def key(path):
        return store.run_key(
            store.RunSpec("mps", scene, {"particles": 625, "arrangement": str(path)})
        )

    assert key(here) == key(there)
    there.write_bytes(shipped.read_bytes() + b"\0")
    assert key(here) != key(there)


def test_a_preset_and_its_values_are_one_run():
    from mps.presets import PRESETS

    assert store.run_key(_spec("lattice", method="best")) == store.run_key(
        _spec("lattice", **PRESETS["best"])
    )
    assert store.run_key(_spec("lattice", method="seed")) == store.run_key(_spec("lattice"))
    assert store.run_key(_spec("lattice", method="best", shifting="none")) != store.run_key(
        _spec("lattice", method="best")
    )


def test_a_moved_entry_module_with_unchanged_content_keeps_its_key(tree):
    # Names and paths are not hashed: the entry module's importers (the solver registry and
    # the executor) are outside the closure, so moving it changes no content in the closure.
    before = keys(tree)
    (tree / "mps" / "run.py").rename(tree / "mps" / "run_particles.py")
    assert code_hash(("mps.run_particles",), root=tree) == before["mps"]


def test_a_moved_imported_module_changes_the_key_through_its_importers_only(tree):
    # reference/grid.py -> reference/grid_problem.py, importers' import lines fixed: the moved
    # module's digest is unchanged; the key changes because the importer's text changed.
    before = closure_digests(PROJECTION, root=tree)
    before_keys = keys(tree)
    (tree / "reference" / "grid.py").rename(tree / "reference" / "grid_problem.py")
    importers = [p for p in tree.rglob("*.py") if "from reference.grid import" in p.read_text()]
    assert tree / "reference" / "projection" / "run.py" in importers
    for path in importers:
        path.write_text(
            path.read_text().replace(
                "from reference.grid import", "from reference.grid_problem import"
            )
        )
    after = closure_digests(PROJECTION, root=tree)
    assert after["reference.grid_problem"] == before["reference.grid"]
    changed = set(before.values()) ^ set(after.values())
    importer_modules = [".".join(p.relative_to(tree).with_suffix("").parts) for p in importers]
    in_closure = [m for m in importer_modules if m in before]
    assert in_closure
    assert changed == {before[m] for m in in_closure} | {after[m] for m in in_closure}
    assert keys(tree)["projection"] != before_keys["projection"]
    assert keys(tree)["mps"] == before_keys["mps"]


def test_closure_follows_relative_lazy_and_submodule_imports(tmp_path):
    files = {
        "mps/__init__.py": "",
        "mps/entry.py": (
            "from . import sibling\n"
            "from mps.pkg import NAME, sub\n"
            "def later():\n"
            "    import mps.deep.leaf\n"
            "    from .lazy import thing\n"
            "    from mps import progress\n"
            "try:\n"
            "    from mps import optional\n"
            "except ImportError:\n"
            "    pass\n"
            "class Holder:\n"
            "    def method(self):\n"
            "        with open(__file__):\n"
            "            from mps import in_method\n"
        ),
        "mps/optional.py": "",
        "mps/in_method.py": "",
        "mps/sibling.py": "",
        "mps/pkg/__init__.py": "NAME = 1\n",
        "mps/pkg/sub.py": "from ..pkg import other\n",
        "mps/pkg/other.py": "",
        "mps/deep/__init__.py": "",
        "mps/deep/leaf.py": "import numpy\n",
        "mps/lazy.py": "thing = 2\n",
        "mps/progress.py": "import mps.never\n",  # excluded: not hashed, not followed
        "mps/never.py": "",
        "mps/unused.py": "",
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    assert module_closure(("mps.entry",), root=tmp_path) == (
        "mps",
        "mps.deep",
        "mps.deep.leaf",
        "mps.entry",
        "mps.in_method",
        "mps.lazy",
        "mps.optional",
        "mps.pkg",
        "mps.pkg.other",
        "mps.pkg.sub",
        "mps.sibling",
    )


def test_store_keys_use_the_solvers_entry_modules():
    assert store.entry_modules("mps") == MPS
    assert store.code_hash_of("mps") == code_hash(MPS) == provenance.solver_code_hash("mps")
    assert store.code_hash_of("projection") == code_hash(PROJECTION)
    # A solver registered at run time (a test's fake) may use any built-in solver's code.
    everything = tuple(sorted(m for e in provenance.SOLVER_ENTRY_MODULES.values() for m in e))
    assert store.code_hash_of("fake") == code_hash(everything)


@pytest.mark.parametrize(
    ("entries", "message"),
    [
        ("mps.run", "must be a sequence of module names"),
        (("numpy",), "entry module 'numpy': no such module in the project packages"),
        (("mps.no_such_module",), "entry module 'mps.no_such_module'"),
    ],
)
def test_bad_entry_modules_are_named(entries, message):
    with pytest.raises(CodeClosureError, match=message):
        code_hash(entries)


def test_the_registry_and_the_run_files_name_the_same_entry_modules():
    # Run files record mps.provenance's hash (mps cannot read the registry above it); the
    # store keys on the registry's entry modules. Both must name the same code.
    from comparisons.solvers import code_entry_modules, solver_names

    assert set(solver_names()) == set(provenance.SOLVER_ENTRY_MODULES)
    for name in solver_names():
        assert code_entry_modules(name) == provenance.SOLVER_ENTRY_MODULES[name]
        assert store.code_hash_of(name) == provenance.solver_code_hash(name)
