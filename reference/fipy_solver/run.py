"""run_fipy: a scene run with the FiPy reference, and its time plan.

The diagnostics and stopping times, the step-count rule between them, the loop that
steps and records the fields and diagnostics, and the grid run dataset.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from reference.fipy_solver.options import SOLVER_NAME, resolve_options
from reference.fipy_solver.solver import FipyBoussinesq
from reference.grid import grid_diagnostics, grid_problem, require

if TYPE_CHECKING:
    import xarray as xr

SCHEME_DESCRIPTION = (
    "collocated FV on fipy.Grid2D; Crank-Nicolson diffusion + AB2 central advection; "
    "incremental pressure-correction projection with Rhie-Chow face velocities; "
    "composition: TVD flux form + SSP-RK2, no diffusion"
)
# Composition diagnostics: the mixed area counts cells with C strictly in this band.
SPREAD_BAND = (0.05, 0.95)
# A step whose Courant number exceeds this has blown up (the step rule aims at cfl <= 1).
UNSTABLE_COURANT = 2.0


def _event_times(scene) -> tuple[np.ndarray, np.ndarray]:
    """Diagnostics times (every diagnostics_interval, plus the end) and all stopping times."""
    end, interval = scene.end_time, scene.diagnostics_interval
    count = int(math.floor(end / interval + 1e-9))
    t_diag = interval * np.arange(count + 1)
    if end - t_diag[-1] > 1e-9 * interval:
        t_diag = np.append(t_diag, end)
    else:
        t_diag[-1] = end
    outputs = np.asarray(scene.output_times, dtype=np.float64)
    events = np.union1d(t_diag, outputs)
    # Merge times closer than round-off so no step is vanishingly short.
    keep = np.concatenate([[True], np.diff(events) > 1e-9 * interval])
    return t_diag, events[keep]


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


def run_fipy(
    scene,
    grid,
    *,
    progress: bool = True,
    options: Mapping[str, Any] | None = None,
) -> xr.Dataset:
    """Run `scene` with the FiPy finite-volume reference on `grid` (see `grid_problem`)."""
    from mps.io import grid_dataset  # xarray is loaded only when a run is made
    from mps.progress import advance_to, run_bar

    opts = resolve_options(options)
    require(scene, SOLVER_NAME)  # every wall type and composition are supported
    problem = grid_problem(scene, grid)
    build_start = time.perf_counter()
    solver = FipyBoussinesq(problem, opts)
    build_seconds = time.perf_counter() - build_start

    solve_start = time.perf_counter()
    t_diag, events = _event_times(scene)
    output_times = np.asarray(scene.output_times, dtype=np.float64)
    names = ["u", "v", "p", "T"] + (["C"] if solver.with_composition else [])
    snapshots: dict[str, list[np.ndarray]] = {name: [] for name in names}
    diag_rows: list[dict[str, float]] = []
    dt_used: list[float] = []
    spacing = 1e-9 * scene.diagnostics_interval

    def record(t: float, last_dt: float) -> None:
        if np.any(np.abs(t_diag - t) <= spacing):
            row = grid_diagnostics(problem, solver.u, solver.v, solver.T)
            if solver.with_composition:
                C = solver.C
                mixed = (C > SPREAD_BAND[0]) & (C < SPREAD_BAND[1])
                row["composition_spread_area"] = float(np.count_nonzero(mixed)) * (
                    problem.dx * problem.dy
                )
                row["composition_max"] = float(np.max(C))
            diag_rows.append(row)
            dt_used.append(last_dt)
        if np.any(np.abs(output_times - t) <= spacing):
            state = {"u": solver.u, "v": solver.v, "p": solver.p - solver.p.mean(), "T": solver.T}
            if solver.with_composition:
                state["C"] = solver.C
            for name in names:
                snapshots[name].append(np.array(state[name], dtype=np.float64))

    t = 0.0
    steps_per_interval: int | None = None
    steps_total = 0
    max_courant = 0.0
    record(0.0, math.nan)
    bar = run_bar(scene.end_time, f"fipy {scene.name} {problem.nx}x{problem.ny}", enabled=progress)
    # Limited composition fluxes of nearly pure cells underflow harmlessly to zero.
    with np.errstate(under="ignore"), bar:
        rate_before = solver.advective_rate()
        growth = solver.initial_rate_growth()
        previous_interval = math.inf
        for target in events[1:]:
            interval = float(target - t)
            rate = solver.advective_rate()
            if t > 0.0:
                growth = max(0.0, (rate - rate_before) / previous_interval)
            steps_per_interval = _choose_steps(interval, rate, growth, opts, steps_per_interval)
            rate_before, previous_interval = rate, interval
            dt = interval / steps_per_interval
            for k in range(steps_per_interval):
                solver.step(dt)
                rate = solver.advective_rate()
                max_courant = max(max_courant, rate * dt)
                if not np.isfinite(rate) or rate * dt > UNSTABLE_COURANT:
                    raise FloatingPointError(
                        f"fipy run of {scene.name} unstable at t = {t + (k + 1) * dt:.6g}: "
                        f"Courant number {rate * dt:.3g} (cfl option {opts['cfl']}; try less)"
                    )
            steps_total += steps_per_interval
            t = float(target)
            advance_to(bar, t)
            record(t, dt)
    if len(dt_used) > 1:
        dt_used[0] = dt_used[1]  # t = 0 gets the first step's dt, not NaN
    # Factorisations (once per distinct dt, mostly at the first step) count as building.
    factor_seconds = solver.factorisation_seconds()
    build_seconds += factor_seconds - solver.pressure_seconds
    solve_seconds = time.perf_counter() - solve_start - (factor_seconds - solver.pressure_seconds)

    diagnostics = {key: np.array([row[key] for row in diag_rows]) for key in diag_rows[0]}
    diagnostics["dt"] = np.array(dt_used)
    fields = {name: np.stack(snapshots[name]) for name in names}
    recorded_options = dict(opts)
    recorded_options.update(
        {
            "nx": problem.nx,
            "ny": problem.ny,
            "scheme": SCHEME_DESCRIPTION,
            "dt_rule": (
                "dt = event interval / k, k from 1, 2, 3, 4, 6, 8, 12, ..., the smallest with "
                "(rate + growth dt) dt <= cfl, rate = max(|u|/dx + |v|/dy), growth its rate of "
                "change over the last interval (from rest: Pr Ra range(T - B C) (1/dx + 1/dy))"
            ),
            "pressure_time": "p is the incremental-projection pressure at t - dt/2, mean zero",
        }
    )
    return grid_dataset(
        scene=scene,
        solver=SOLVER_NAME,
        options=recorded_options,
        times=output_times,
        x=problem.x,
        y=problem.y,
        fields=fields,
        t_diag=t_diag,
        diagnostics=diagnostics,
        timings={"build": build_seconds, "solve": solve_seconds},
        extra_attrs={
            "steps": steps_total,
            "factorisations": solver.factorisations(),
            "factorisation_seconds": factor_seconds,
            "max_courant": max_courant,
            "final_divergence_max": solver.divergence_max() if solver.with_flow else 0.0,
        },
    )
