"""The solvers the project runs, by name: the one registry of the command line, the
executor and the benchmarks.

Each solver is named by its run function ("module:function") and the input-error types
it can raise ("module:Name"), all as text: nothing here imports a solver. A solver
module is imported only when that solver is used, so `mpsbench --help` lists the
solvers without loading any, and FiPy, which parses sys.argv on import, is never
imported while the command line's own arguments are in sys.argv (see
reference/fipy_solver/fipy_import.py, which also hides them while it imports FiPy).

Two calling conventions, by the layout of the run the solver returns:
- PARTICLES (mps): run(scene, MPSOptions, out=path, progress=..., resume=...), which
  writes `out` itself;
- GRID (the references): run(scene, (nx, ny), progress=..., options=...) -> Dataset.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

PARTICLES, GRID = "particles", "grid"

# Bad input every solver can meet: the scene itself, or a run file it reads.
COMMON_INPUT_ERRORS = ("mps.scene:SceneError", "mps.io:RunFileError")
GRID_INPUT_ERRORS = ("reference.grid:GridSpecError", "reference.grid:UnsupportedScene")


class UnknownSolverError(ValueError):
    """A solver name that is not in the registry."""


class SolverUnavailableError(ValueError):
    """A registered solver whose module cannot be imported in this installation."""

    def __init__(self, solver: str, reason: str) -> None:
        super().__init__(f"solver {solver}: {reason}")
        self.solver = solver
        self.reason = reason


@dataclass(frozen=True)
class Solver:
    """One registered solver: where its run function is and what bad input it reports."""

    name: str
    entry: str  # "module:function" of the run function
    layout: str  # PARTICLES or GRID: the calling convention (module docstring)
    input_errors: tuple[str, ...]  # "module:Name" of each ValueError meaning bad input
    # An executor worker compiles (or loads) this solver's Numba kernels before its first
    # run (comparisons.executor.warm_up_numba), so that no run's recorded times include it.
    warm_up: bool

    @property
    def module(self) -> str:
        return self.entry.partition(":")[0]

    @property
    def function_name(self) -> str:
        return self.entry.partition(":")[2]

    def run_function(self) -> Callable[..., Any]:
        """The run function, imported now; SolverUnavailableError if it cannot be."""
        try:
            return getattr(importlib.import_module(self.module), self.function_name)
        except (ImportError, AttributeError) as exc:
            raise SolverUnavailableError(
                self.name, f"not available in this installation ({type(exc).__name__}: {exc})"
            ) from None


SOLVERS: dict[str, Solver] = {
    solver.name: solver
    for solver in (
        Solver(
            "mps",
            "mps.run:run_mps",
            PARTICLES,
            (*COMMON_INPUT_ERRORS, "mps.options:OptionsError"),
            warm_up=True,
        ),
        Solver(
            "projection",
            "reference.projection:run_projection",
            GRID,
            (
                *COMMON_INPUT_ERRORS,
                *GRID_INPUT_ERRORS,
                "reference.projection:ProjectionOptionError",
            ),
            warm_up=True,
        ),
        Solver(
            "fipy",
            "reference.fipy_solver:run_fipy",
            GRID,
            (*COMMON_INPUT_ERRORS, *GRID_INPUT_ERRORS, "reference.fipy_solver:FipyOptionError"),
            warm_up=False,
        ),
        Solver(
            "pypde",
            "reference.pypde_solver:run_pypde",
            GRID,
            (*COMMON_INPUT_ERRORS, *GRID_INPUT_ERRORS, "reference.pypde_solver:PypdeOptionError"),
            warm_up=False,
        ),
    )
}


def solver_names() -> tuple[str, ...]:
    return tuple(SOLVERS)


def grid_solver_names() -> tuple[str, ...]:
    return tuple(name for name, solver in SOLVERS.items() if solver.layout == GRID)


def get_solver(name: str) -> Solver:
    try:
        return SOLVERS[name]
    except (KeyError, TypeError):
        raise UnknownSolverError(
            f"solver = {name!r}: not a solver; allowed: {', '.join(SOLVERS)}"
        ) from None


def run_function(name: str) -> Callable[..., Any]:
    """The named solver's run function, imported now (the first use of its module)."""
    return get_solver(name).run_function()


def code_entry_modules(name: str) -> tuple[str, ...]:
    """The modules a run of this solver starts from: the roots of the code that decides
    its numbers (their import closure)."""
    return (get_solver(name).module,)


def loaded_input_errors(names: Iterable[str] | None = None) -> tuple[type[BaseException], ...]:
    """The input-error types of the named solvers (default: all) whose modules are loaded.

    Only a loaded module can have raised, and looking in sys.modules imports nothing (so
    FiPy is not loaded by asking).
    """
    found: list[type[BaseException]] = []
    for name in SOLVERS if names is None else names:
        for reference in get_solver(name).input_errors:
            module_name, _, error_name = reference.partition(":")
            error = getattr(sys.modules.get(module_name), error_name, None)
            if error is not None and error not in found:
                found.append(error)
    return tuple(found)
