"""run_projection: a scene run with the projection solver on the run driver (mps.driver).

`ProjectionRun` is the solver as the driver runs it: the driver owns the event times,
the record, the progress bar and the stop; the adapter advances the solver to each
event time in its own equal steps (`ProjectionSolver.advance_to`), samples it there, and
builds the grid run dataset (mps.io.grid_dataset).
"""

from __future__ import annotations

import math
import time as wallclock
from collections.abc import Mapping
from typing import Any

import numpy as np
import xarray as xr

from mps import driver
from mps.scene_model import Scene
from mps.timing import Timer
from reference.grid import GridProblem, grid_problem, recorded_grid_run
from reference.projection.composition import COMPOSITION_METHOD
from reference.projection.options import SOLVER_NAME, ProjectionOptionError
from reference.projection.solver import ProjectionSolver

FIELDS = ("u", "v", "p", "T")
ENERGY_OFF = "off: temperature cannot change (uniform, insulated walls or walls at that value)"
METHOD = (
    "MAC grid; Adams-Bashforth advection (centred, conservative), Crank-Nicolson diffusion "
    "and buoyancy, incremental projection with rotational pressure update; DST/DCT "
    "(+ tridiagonal) solves"
)


class ProjectionRun:
    """The projection solver as mps.driver runs it (see the driver's Solver protocol)."""

    title = SOLVER_NAME
    exact_diagnostics = True
    input_error = ProjectionOptionError
    run_control = ()  # it steps from event to event: no step budget, no checkpoints
    last_good_fields = False

    def __init__(self, problem: GridProblem, options: Mapping[str, Any] | None = None) -> None:
        start = wallclock.perf_counter()
        self.solver = ProjectionSolver(problem, options)
        self.build_seconds = wallclock.perf_counter() - start
        self.problem = problem
        self.timer = Timer()
        self.label = f"projection {problem.scene.name} {problem.nx}x{problem.ny}"
        self.names = FIELDS + (("C",) if self.solver.with_composition else ())
        self._stopped_at: tuple[float, int] | None = None  # the last event before a stop

    @property
    def t(self) -> float:
        return self.solver.t if self._stopped_at is None else self._stopped_at[0]

    @property
    def step(self) -> int:
        return self.solver.steps if self._stopped_at is None else self._stopped_at[1]

    def advance(self, until: float, *, hard_stop: float, max_steps: int | None) -> None:
        """The solver's equal steps to hard_stop (max_steps is None: the driver refuses it,
        run_control being empty)."""
        solver = self.solver
        event = (solver.t, solver.steps)
        try:
            solver.advance_to(hard_stop)
            # The step rule checks the velocity before each step; checked here too, a
            # bad state is never an event the run goes on from.
            if not math.isfinite(solver.advective_rate()):
                raise FloatingPointError("non-finite velocity")
        except FloatingPointError:
            self._stopped_at = event
            last_dt = math.nan if solver.dt_previous is None else solver.dt_previous
            raise driver.NumericalBlowup(
                reason="non_finite",
                step=solver.steps,
                time=solver.t,
                detail=f"non-finite velocity (last dt = {last_dt:.3g}); lower the cfl option",
                solver=SOLVER_NAME,
                scene=self.problem.scene.name,
            ) from None

    def diagnostics(self) -> dict[str, float]:
        values = self.solver.diagnostics()
        previous = self.solver.dt_previous
        values["dt"] = math.nan if previous is None else float(previous)
        return values

    def fields(self) -> dict[str, np.ndarray]:
        solver = self.solver
        u, v = solver.cell_velocity()
        fields = {"u": u, "v": v, "p": solver.P.copy(), "T": solver.T.copy()}
        if solver.C is not None:
            fields["C"] = solver.C.copy()
        return fields

    def recorded_options(self) -> dict[str, Any]:
        return dict(self.solver.options)

    def dataset(
        self, record: driver.Record, stop_reason: str, timings: Mapping[str, float]
    ) -> xr.Dataset:
        problem, solver = self.problem, self.solver
        diagnostics = {
            name: np.asarray(values, dtype=np.float64)
            for name, values in record.diagnostics.items()
        }
        if "dt" in diagnostics and diagnostics["dt"].size and solver.first_dt is not None:
            diagnostics["dt"][0] = solver.first_dt  # t = 0: the step about to be taken
        extra_attrs: dict[str, Any] = {
            "nx": problem.nx,
            "ny": problem.ny,
            "steps": self.step,
            "stop_reason": stop_reason,
            "method": METHOD,
            "dt_note": "dt: the last step ending at t_diag (at t = 0: the first step)",
            "pressure_time": "p is p^{n-1/2}, half a step behind u, v, T",
        }
        # Only what a scene needs is named, so the attributes of the other runs are unchanged.
        if solver.with_composition:
            extra_attrs["composition_method"] = COMPOSITION_METHOD
        if not solver.with_temperature:
            extra_attrs["energy_equation"] = ENERGY_OFF
        return recorded_grid_run(
            problem,
            SOLVER_NAME,
            solver.options,
            record,
            self.names,
            diagnostics,
            # build: the solver's set-up; solve: the run on the driver after it.
            {"build": self.build_seconds, "solve": timings["total"]},
            extra_attrs,
        )


def run_projection(
    scene: Scene,
    grid: str | int | tuple[int, int],
    *,
    progress: bool = True,
    options: Mapping[str, Any] | None = None,
) -> xr.Dataset:
    """Run `scene` on `grid` with the MAC projection method; return a grid run dataset."""
    return driver.run(ProjectionRun(grid_problem(scene, grid), options), scene, progress=progress)
