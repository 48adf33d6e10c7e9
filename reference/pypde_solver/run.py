"""run_pypde: a scene run on py-pde on the run driver (mps.driver), with its fixed step.

`PypdeRun` is the solver as the driver runs it: the driver owns the event times, the
record, the progress bar and the stop; the adapter advances py-pde's own stepper (the
one `PDEBase.solve` builds) to each event time with the diffusion-limited step on the
lattice of the output and diagnostics times (`_lattice_dt`), samples the state there,
and builds the grid run dataset (mps.io.grid_dataset).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from fractions import Fraction
from typing import Any

import numpy as np
import xarray as xr

from mps import driver
from mps.scene_model import Scene
from mps.timing import Timer
from reference.grid import GridProblem, grid_diagnostics, grid_problem, recorded_grid_run, require
from reference.pypde_solver.equation import make_pde_class
from reference.pypde_solver.options import SOLVER_NAME, PypdeOptionError, check_options

PRESSURE_NOTE = "not computed (vorticity-streamfunction)"

# Largest stable step as a fraction of h^2 / max(Pr, 1): the explicit limit of
# 5-point diffusion (forward Euler 2/8, classical RK4 2.785/8). Measured on
# hot_blob (2026-12-14): Euler stable at 0.26, blows up at 0.3 (64 cells) and
# 0.28 (128); RK4 stable at 0.34, blows up at 0.37 (64): the wall coupling does
# not lower the interior limit. The run uses dt_safety times this.
# Euler is the default: at this dt (proportional to h^2) its O(dt) error is
# far below the O(h^2) space error. Against the projection solver at 400 on
# hot_blob (t = 0.005) Euler and RK4 gave 5.23e-3 / 5.13e-3 (50),
# 1.273e-3 / 1.284e-3 (100), 3.074e-4 / 3.087e-4 (200), at a third of the cost.
_STABILITY_LIMIT = {"euler": 0.25, "runge-kutta": 0.348}


def _as_fraction(value: float) -> Fraction:
    return Fraction(value).limit_denominator(10**12)


def _stable_dt(problem: GridProblem, scheme: str, safety: float) -> float:
    """Explicit diffusion limit: fraction of h^2/max(Pr, 1) (vorticity diffuses at Pr, T at 1)."""
    h2 = min(problem.dx, problem.dy) ** 2
    return safety * _STABILITY_LIMIT[scheme] * h2 / max(problem.scene.Pr, 1.0)


def _lattice_dt(scene: Scene, dt_max: float) -> float:
    """The largest dt <= dt_max that lands exactly on every diagnostic and output time."""
    times = [scene.diagnostics_interval, scene.end_time, *scene.output_times]
    base = Fraction(0)
    for t in times:
        f = _as_fraction(t)
        base = (
            Fraction(
                math.gcd(base.numerator * f.denominator, f.numerator * base.denominator),
                base.denominator * f.denominator,
            )
            if base
            else f
        )
    base_float = float(base)
    if base_float < 1e-6 * scene.end_time:
        raise PypdeOptionError(
            f"time.outputs = {list(scene.output_times)}, time.diagnostics_interval = "
            f"{scene.diagnostics_interval}: no common step divides them (pypde steps with a "
            "fixed dt that must land on every one); use round numbers"
        )
    steps = max(1, math.ceil(base_float / dt_max - 1e-9))
    return base_float / steps


class PypdeRun:
    """py-pde's stepper as mps.driver runs it (see the driver's Solver protocol)."""

    title = SOLVER_NAME
    exact_diagnostics = True
    input_error = PypdeOptionError
    run_control = ()  # it steps from event to event: no step budget, no checkpoints
    last_good_fields = False

    def __init__(self, problem: GridProblem, opts: dict[str, Any]) -> None:
        start = time.perf_counter()
        import pde
        from pde.solvers.base import SolverBase

        scene = problem.scene
        self.problem = problem
        self.opts = opts
        self.timer = Timer()
        self.label = f"pypde {scene.name} {problem.nx}x{problem.ny}"
        self.equation = make_pde_class()(
            problem, first_order_walls=opts["wall_vorticity"] == "thom-first-order"
        )
        cartesian = pde.CartesianGrid(
            [[0.0, scene.Lx], [0.0, scene.Ly]], [problem.nx, problem.ny], periodic=False
        )
        omega0 = pde.ScalarField(cartesian, 0.0, label="vorticity")
        T0 = pde.ScalarField(cartesian, problem.initial_T().T.copy(), label="temperature")
        self.state = pde.FieldCollection([omega0, T0])
        dt_limit = (
            opts["dt"]
            if opts["dt"] is not None
            else _stable_dt(problem, opts["scheme"], opts["dt_safety"])
        )
        self.dt = _lattice_dt(scene, dt_limit)
        # Load (or compile, on a cold cache) the Numba kernels now, so "solve" times the
        # steps only; then the fixed-step stepper py-pde's solve() would make (with the
        # numba backend, py-pde compiles it here).
        self.equation._rate_data(self.state.data)
        self.stepping = SolverBase.from_name(
            opts["scheme"], pde=self.equation, backend=opts["backend"], adaptive=False
        )
        self._stepper = self.stepping.make_stepper(state=self.state, dt=self.dt)
        self.build_seconds = time.perf_counter() - start
        self._t = 0.0
        self._sampled: tuple[int, np.ndarray, np.ndarray, dict[str, float]] | None = None
        self._stopped_at: tuple[float, int] | None = None  # the last event before a stop

    @property
    def t(self) -> float:
        return self._t if self._stopped_at is None else self._stopped_at[0]

    @property
    def step(self) -> int:
        steps = int(self.stepping.info.get("steps", 0))
        return steps if self._stopped_at is None else self._stopped_at[1]

    def advance(self, until: float, *, hard_stop: float, max_steps: int | None) -> None:
        """Steps of dt to hard_stop, a multiple of dt (py-pde counts them itself; max_steps
        is None: the driver refuses it, run_control being empty)."""
        event = (self._t, self.step)
        reached = self._stepper(self.state, self._t, hard_stop)
        if abs(reached - hard_stop) > 1e-6 * self.dt:
            raise RuntimeError(
                f"pypde: stepped to t = {reached!r}, not the event time {hard_stop!r}; "
                f"the step dt = {self.dt} missed it"
            )
        self._t = float(hard_stop)
        try:
            self._sample()  # every event is checked: the run goes on from good states only
        except driver.NumericalBlowup:
            self._stopped_at = event
            raise

    def _sample(self) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
        """The cell velocity and diagnostics of the current state (once per state)."""
        step = self.step
        if self._sampled is None or self._sampled[0] != step:
            data = self.state.data
            try:
                with np.errstate(over="raise", invalid="raise"):
                    if not np.all(np.isfinite(data)):
                        raise FloatingPointError("non-finite state")
                    u, v = self.equation.velocity(np.ascontiguousarray(data[0]))
                    row = grid_diagnostics(self.problem, u.T, v.T, data[1].T)
            except FloatingPointError:
                raise driver.NumericalBlowup(
                    reason="non_finite",
                    step=step,
                    time=self._t,
                    detail=(
                        f"the state is not finite (dt = {self.dt:.3g}); try a smaller option "
                        f"dt_safety (now {self.opts['dt_safety']}) or option dt"
                    ),
                    solver=SOLVER_NAME,
                    scene=self.problem.scene.name,
                ) from None
            row["dt"] = self.dt
            self._sampled = (step, u, v, row)
        return self._sampled[1:]

    def diagnostics(self) -> dict[str, float]:
        return dict(self._sample()[2])

    def fields(self) -> dict[str, np.ndarray]:
        u, v, _ = self._sample()
        T = self.state.data[1]
        return {"u": u.T.copy(), "v": v.T.copy(), "p": np.full(T.T.shape, np.nan), "T": T.T.copy()}

    def recorded_options(self) -> dict[str, Any]:
        return dict(self.opts)

    def dataset(
        self, record: driver.Record, stop_reason: str, timings: Mapping[str, float]
    ) -> xr.Dataset:
        problem = self.problem
        names = sorted(record.diagnostics)
        recorded_options = dict(self.opts)
        recorded_options["dt"] = self.dt
        return recorded_grid_run(
            problem,
            SOLVER_NAME,
            recorded_options,
            record,
            ("u", "v", "T", "p"),
            {name: np.asarray(record.diagnostics[name]) for name in names},
            # build: the equation, its Numba kernels and py-pde's stepper; solve: the run.
            {"build": self.build_seconds, "solve": timings["total"]},
            {
                "pressure": PRESSURE_NOTE,
                "formulation": "vorticity-streamfunction, cell-centred, py-pde CartesianGrid",
                "time_step": self.dt,
                "steps": self.step,
                "stop_reason": stop_reason,
                "pypde_backend": self.opts["backend"],
            },
        )


def run_pypde(
    scene: Scene,
    grid: str | int | tuple[int, int],
    *,
    progress: bool = True,
    options: Mapping[str, Any] | None = None,
) -> xr.Dataset:
    """Run `scene` on py-pde at `grid`; a grid run (mps.io.grid_dataset) with solver "pypde"."""
    require(scene, SOLVER_NAME, composition=False)
    opts = check_options(options)
    problem = grid_problem(scene, grid)
    if problem.nx < 4 or problem.ny < 4:
        raise PypdeOptionError(f"grid = {grid!r}: pypde needs at least 4 cells on each axis")
    return driver.run(PypdeRun(problem, opts), scene, progress=progress)
