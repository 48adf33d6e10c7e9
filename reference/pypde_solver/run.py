"""run_pypde: a scene run on py-pde, with its fixed time step and event times.

The diffusion-limited step on the lattice of the output and diagnostics times, the
trackers that record the fields and diagnostics there, and the grid run dataset.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from fractions import Fraction
from typing import Any

import numpy as np
import xarray as xr

from mps.io import grid_dataset
from mps.progress import advance_to, run_bar
from mps.scene_model import Scene
from reference.grid import GridProblem, grid_diagnostics, grid_problem, require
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


def _event_times(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Diagnostic times (every diagnostics_interval, and the end) and output times."""
    n = int(math.floor(scene.end_time / scene.diagnostics_interval + 1e-9))
    t_diag = [k * scene.diagnostics_interval for k in range(n + 1)]
    if scene.end_time - t_diag[-1] > 1e-9 * scene.end_time:
        t_diag.append(scene.end_time)
    outputs = list(scene.output_times) or [0.0, scene.end_time]
    return np.array(t_diag), np.array(outputs, dtype=np.float64)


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


def run_pypde(
    scene: Scene,
    grid: str | int | tuple[int, int],
    *,
    progress: bool = True,
    options: Mapping[str, Any] | None = None,
) -> xr.Dataset:
    """Run `scene` on py-pde at `grid`; a grid run (mps.io.grid_dataset) with solver "pypde"."""
    t_build = time.perf_counter()
    require(scene, SOLVER_NAME, composition=False)
    opts = check_options(options)
    problem = grid_problem(scene, grid)
    if problem.nx < 4 or problem.ny < 4:
        raise PypdeOptionError(f"grid = {grid!r}: pypde needs at least 4 cells on each axis")

    import pde

    pde_class = make_pde_class()
    equation = pde_class(problem, first_order_walls=opts["wall_vorticity"] == "thom-first-order")
    cartesian = pde.CartesianGrid(
        [[0.0, scene.Lx], [0.0, scene.Ly]], [problem.nx, problem.ny], periodic=False
    )
    omega0 = pde.ScalarField(cartesian, 0.0, label="vorticity")
    T0 = pde.ScalarField(cartesian, problem.initial_T().T.copy(), label="temperature")
    state = pde.FieldCollection([omega0, T0])

    dt_limit = (
        opts["dt"]
        if opts["dt"] is not None
        else _stable_dt(problem, opts["scheme"], opts["dt_safety"])
    )
    dt = _lattice_dt(scene, dt_limit)
    t_diag, t_out = _event_times(scene)

    diag_rows: list[dict[str, float]] = []
    snapshots: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def nearest(times: np.ndarray, t: float) -> int | None:
        """Index of the event within half a step of t (the stepper lands on the lattice)."""
        k = int(np.argmin(np.abs(times - t)))
        return k if abs(times[k] - t) <= 0.5 * dt else None

    def record(field, t: float) -> None:
        data = field.data
        try:
            with np.errstate(over="raise", invalid="raise"):
                if not np.all(np.isfinite(data)):
                    raise FloatingPointError("non-finite state")
                u, v = equation.velocity(np.ascontiguousarray(data[0]))
                T = data[1]
                row = grid_diagnostics(problem, u.T, v.T, T.T)
        except FloatingPointError:
            raise FloatingPointError(
                f"pypde: the run blew up by t = {t:.6g} (dt = {dt:.3g}); "
                f"try a smaller option dt_safety (now {opts['dt_safety']}) or option dt"
            ) from None
        if nearest(t_diag, t) is not None:
            row["dt"] = dt
            diag_rows.append(row)
        k = nearest(t_out, t)
        if k is not None:
            snapshots[k] = (u.T.copy(), v.T.copy(), T.T.copy())

    events = np.unique(np.concatenate([t_diag, t_out]))

    # Our run bar, not py-pde's ProgressTracker (which knows no pool worker's line),
    # moved at the event times where the solver stops anyway: no extra interrupts.
    def record_and_show(field, t: float) -> None:
        record(field, t)
        advance_to(bar, t)

    trackers: list[Any] = [pde.trackers.CallbackTracker(record_and_show, interrupts=events)]
    backend = opts["backend"]
    # Load (or compile, on a cold cache) the Numba kernels now, so "solve" times the loop only.
    equation._rate_data(state.data)
    build_seconds = time.perf_counter() - t_build

    bar = run_bar(scene.end_time, f"pypde {scene.name} {problem.nx}x{problem.ny}", enabled=progress)
    t_solve = time.perf_counter()
    with bar:
        _, info = equation.solve(
            state,
            t_range=scene.end_time,
            dt=dt,
            tracker=trackers,
            solver=opts["scheme"],
            backend=backend,
            ret_info=True,
        )
    solve_total = time.perf_counter() - t_solve
    compile_seconds = float(info["controller"]["profiler"].get("compilation", 0.0))

    if len(snapshots) != len(t_out) or len(diag_rows) != len(t_diag):
        raise RuntimeError(
            f"pypde: collected {len(snapshots)}/{len(t_out)} snapshots and "
            f"{len(diag_rows)}/{len(t_diag)} diagnostics; the step dt = {dt} missed an event time"
        )
    shape = (len(t_out), problem.ny, problem.nx)
    fields = {name: np.empty(shape) for name in ("u", "v", "T")}
    for k in range(len(t_out)):
        fields["u"][k], fields["v"][k], fields["T"][k] = snapshots[k]
    fields["p"] = np.full(shape, np.nan)
    names = sorted({name for row in diag_rows for name in row})
    diagnostics = {name: np.array([row.get(name, np.nan) for row in diag_rows]) for name in names}

    recorded_options = dict(opts)
    recorded_options["dt"] = dt
    return grid_dataset(
        scene=scene,
        solver=SOLVER_NAME,
        options=recorded_options,
        times=t_out,
        x=problem.x,
        y=problem.y,
        fields=fields,
        t_diag=t_diag,
        diagnostics=diagnostics,
        timings={
            "build": build_seconds + compile_seconds,
            "solve": solve_total - compile_seconds,
        },
        extra_attrs={
            "pressure": PRESSURE_NOTE,
            "formulation": "vorticity-streamfunction, cell-centred, py-pde CartesianGrid",
            "time_step": dt,
            "steps": int(info.get("solver", {}).get("steps", 0)),
            "pypde_backend": backend,
        },
    )
