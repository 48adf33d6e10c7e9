"""run_fipy: a scene run with the FiPy reference on the run driver (mps.driver).

`FipyRun` is the solver as the driver runs it: the driver owns the event times, the
record, the progress bar and the stop; the adapter crosses each event interval in equal
steps whose count comes from the step ladder (`_choose_steps`), samples the state at
the event, and builds the grid run dataset (mps.io.grid_dataset).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from mps.timing import Timer
from reference.fipy_solver.composition import composition_method
from reference.fipy_solver.options import SOLVER_NAME, FipyOptionError, resolve_options
from reference.fipy_solver.solver import FipyBoussinesq
from reference.grid import (
    GridProblem,
    composition_diagnostics,
    grid_diagnostics,
    grid_problem,
    recorded_grid_run,
    require,
)

if TYPE_CHECKING:
    import xarray as xr

    from mps.driver import Record

SCHEME_DESCRIPTION = (
    "collocated FV on fipy.Grid2D; Crank-Nicolson diffusion + AB2 central advection; "
    "incremental pressure-correction projection (rotational) with balanced-force "
    "Rhie-Chow face velocities"
)
# A step whose Courant number exceeds this has blown up (the step rule aims at cfl <= 1).
UNSTABLE_COURANT = 2.0


def _step_ladder(needed: int) -> int:
    """The smallest of 1, 2, 3, 4, 6, 8, 12, 16, ... that is >= needed.

    Step counts from this ladder (ratios 4/3 and 3/2) change rarely while the flow
    speeds up, so each matrix is refactorised a few times per run, not at every
    diagnostics interval.
    """
    power = 1
    while True:
        for k in (power, 3 * power // 2) if power >= 2 else (1,):
            if k >= needed:
                return k
        power *= 2


def _courant_step(rate: float, growth: float, cfl: float) -> float:
    """Largest dt with (rate + growth dt) dt <= cfl: the Courant number at the step's end."""
    if growth <= 0.0:
        return math.inf if rate <= 0.0 else cfl / rate
    return 2.0 * cfl / (rate + math.sqrt(rate * rate + 4.0 * growth * cfl))


def _choose_steps(
    interval: float, rate: float, growth: float, opts: dict[str, Any], current: int | None
) -> int:
    """Number of equal steps across `interval`; keeps the last count while it is safe.

    `rate` is max(|u|/dx + |v|/dy) now and `growth` its expected rate of increase,
    so a flow that starts from rest and accelerates does not outrun the step.
    """
    limit = interval if opts["dt_max"] is None else min(interval, opts["dt_max"])
    limit = min(limit, _courant_step(rate, growth, opts["cfl"]))
    needed = max(1, math.ceil(interval / limit - 1e-9))
    k = _step_ladder(needed)
    if current is None or k >= current:
        return k
    # Fewer steps only when clearly safe, so the matrices are not refactorised back and forth.
    relaxed_limit = min(limit, _courant_step(rate, growth, 0.7 * opts["cfl"]))
    relaxed = _step_ladder(max(1, math.ceil(interval / relaxed_limit - 1e-9)))
    return relaxed if relaxed < current else current


class FipyRun:
    """The FiPy reference as mps.driver runs it (see the driver's Solver protocol).

    mps.driver and mps.io (and with them xarray) are imported only when a run is made.
    """

    title = SOLVER_NAME
    exact_diagnostics = True
    input_error = FipyOptionError
    run_control = ()  # it steps from event to event: no step budget, no checkpoints
    last_good_fields = False

    def __init__(self, problem: GridProblem, opts: dict[str, Any]) -> None:
        start = time.perf_counter()
        self.solver = FipyBoussinesq(problem, opts)
        self.build_seconds = time.perf_counter() - start
        self.problem = problem
        self.opts = opts
        self.timer = Timer()
        self.label = f"fipy {problem.scene.name} {problem.nx}x{problem.ny}"
        self.names = ("u", "v", "p", "T") + (("C",) if self.solver.with_composition else ())
        self._t = 0.0
        self._steps = 0
        self.max_courant = 0.0
        self._dt = math.nan  # of the last event interval
        # The step ladder's memory: the last count and how fast the flow sped up.
        self._steps_per_interval: int | None = None
        self._rate_before = self.solver.advective_rate()
        self._growth = self.solver.initial_rate_growth()
        self._previous_interval = math.inf
        self._stopped_at: tuple[float, int] | None = None  # the last event before a stop

    @property
    def t(self) -> float:
        return self._t if self._stopped_at is None else self._stopped_at[0]

    @property
    def step(self) -> int:
        return self._steps if self._stopped_at is None else self._stopped_at[1]

    def advance(self, until: float, *, hard_stop: float, max_steps: int | None) -> None:
        """Cross the interval to hard_stop in the ladder's count of equal steps (max_steps
        is None: the driver refuses it, run_control being empty)."""
        solver = self.solver
        interval = float(hard_stop - self._t)
        # In FiPy's composition solve the fluxes and residual squares of nearly pure
        # cells (C down to 1e-300) underflow harmlessly to zero.
        with np.errstate(under="ignore"):
            rate = solver.advective_rate()
            if self._t > 0.0:
                self._growth = max(0.0, (rate - self._rate_before) / self._previous_interval)
            steps = _choose_steps(interval, rate, self._growth, self.opts, self._steps_per_interval)
            self._steps_per_interval = steps
            self._rate_before, self._previous_interval = rate, interval
            dt = interval / steps
            for k in range(steps):
                solver.step(dt)
                rate = solver.advective_rate()
                self.max_courant = max(self.max_courant, rate * dt)
                if not np.isfinite(rate) or rate * dt > UNSTABLE_COURANT:
                    raise self._stop(rate * dt, self._steps + k + 1, self._t + (k + 1) * dt)
        self._steps += steps
        self._t = float(hard_stop)
        self._dt = dt

    def _stop(self, courant: float, step: int, t: float) -> Exception:
        """The stop of a step that ran away; the last good state is the event before it."""
        from mps.driver import NumericalBlowup

        self._stopped_at = (self._t, self._steps)
        if math.isfinite(courant):
            reason = "unstable"
            detail = f"unstable: Courant number {courant:.3g} > {UNSTABLE_COURANT:g}"
        else:
            reason, detail = "non_finite", "non-finite velocity"
        return NumericalBlowup(
            reason=reason,
            step=step,
            time=t,
            detail=f"{detail} (cfl option {self.opts['cfl']}; try less)",
            solver=SOLVER_NAME,
            scene=self.problem.scene.name,
            details={"courant": courant},
        )

    def diagnostics(self) -> dict[str, float]:
        solver, problem = self.solver, self.problem
        row = grid_diagnostics(problem, solver.u, solver.v, solver.T)
        if solver.with_composition:
            row.update(composition_diagnostics(problem, solver.C))
        row["dt"] = self._dt
        return row

    def fields(self) -> dict[str, np.ndarray]:
        solver = self.solver
        state = {"u": solver.u, "v": solver.v, "p": solver.p - solver.p.mean(), "T": solver.T}
        if solver.with_composition:
            state["C"] = solver.C
        return {name: np.array(state[name], dtype=np.float64) for name in self.names}

    def recorded_options(self) -> dict[str, Any]:
        return dict(self.opts)

    def dataset(self, record: Record, stop_reason: str, timings: Mapping[str, float]) -> xr.Dataset:

        problem, solver = self.problem, self.solver
        diagnostics = {
            name: np.asarray(values, dtype=np.float64)
            for name, values in record.diagnostics.items()
        }
        dt = diagnostics.get("dt")
        if dt is not None and dt.size > 1:
            dt[0] = dt[1]  # t = 0 gets the first step's dt, not NaN
        # Factorisations (once per distinct dt, mostly at the first step) count as building.
        factor_seconds = solver.factorisation_seconds()
        moved = factor_seconds - solver.pressure_seconds
        recorded_options = dict(self.opts)
        recorded_options.update(
            {
                "nx": problem.nx,
                "ny": problem.ny,
                "scheme": SCHEME_DESCRIPTION,
                "dt_rule": (
                    "dt = event interval / k, k from 1, 2, 3, 4, 6, 8, 12, ..., the smallest "
                    "with (rate + growth dt) dt <= cfl, rate = max(|u|/dx + |v|/dy), growth "
                    "its rate of change over the last interval (from rest: Pr Ra range(T - B C) "
                    "(1/dx + 1/dy))"
                ),
                "pressure_time": "p is the incremental-projection pressure at t - dt/2, mean zero",
            }
        )
        extra_attrs = {
            "steps": self.step,
            "stop_reason": stop_reason,
            "factorisations": solver.factorisations(),
            "factorisation_seconds": factor_seconds,
            "max_courant": self.max_courant,
            "final_divergence_max": solver.divergence_max() if solver.with_flow else 0.0,
        }
        # Only what a scene needs is named, so the attributes of the other runs are unchanged.
        if solver.with_composition:
            extra_attrs["composition_method"] = composition_method(self.opts["composition_limiter"])
            extra_attrs["composition_seconds"] = solver.composition_seconds
        return recorded_grid_run(
            problem,
            SOLVER_NAME,
            recorded_options,
            record,
            self.names,
            diagnostics,
            {"build": self.build_seconds + moved, "solve": timings["total"] - moved},
            extra_attrs,
        )


def run_fipy(
    scene,
    grid,
    *,
    progress: bool = True,
    options: Mapping[str, Any] | None = None,
) -> xr.Dataset:
    """Run `scene` with the FiPy finite-volume reference on `grid` (see `grid_problem`)."""
    from mps import driver  # xarray is loaded only when a run is made

    opts = resolve_options(options)
    require(scene, SOLVER_NAME)  # every wall type and composition are supported
    problem = grid_problem(scene, grid)
    return driver.run(FipyRun(problem, opts), scene, progress=progress)
