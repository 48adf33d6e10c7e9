"""run_projection: a scene run with the projection solver, and its time plan.

The output and diagnostics times, the loop that steps to each and records the
fields and diagnostics there, and the grid run dataset (mps.io.grid_dataset).
"""

from __future__ import annotations

import math
import time as wallclock
from collections.abc import Mapping
from typing import Any

import numpy as np
import xarray as xr

from mps.io import grid_dataset
from mps.progress import advance_to, run_bar
from mps.scene_model import Scene
from reference.grid import grid_problem
from reference.projection.options import SOLVER_NAME
from reference.projection.solver import ProjectionSolver


def _event_times(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Output times and diagnostics times (multiples of the interval, plus the end)."""
    end = scene.end_time
    interval = scene.diagnostics_interval
    count = int(math.floor(end / interval + 1e-9))
    t_diag = interval * np.arange(count + 1)
    if end - t_diag[-1] > 1e-9 * end:
        t_diag = np.append(t_diag, end)
    outputs = np.asarray(scene.output_times, dtype=np.float64)
    if outputs.size == 0:
        outputs = np.array([0.0, end])
    # A diagnostics time within round-off of an output time becomes that time, so no
    # step of round-off size is ever taken between them.
    nearest = np.abs(t_diag[:, None] - outputs[None, :])
    close = nearest.min(axis=1) <= 1e-9 * end
    t_diag[close] = outputs[nearest.argmin(axis=1)[close]]
    return outputs, t_diag


def run_projection(
    scene: Scene,
    grid: str | int | tuple[int, int],
    *,
    progress: bool = True,
    options: Mapping[str, Any] | None = None,
) -> xr.Dataset:
    """Run `scene` on `grid` with the MAC projection method; return a grid run dataset."""
    problem = grid_problem(scene, grid)
    start = wallclock.perf_counter()
    solver = ProjectionSolver(problem, options)
    build = wallclock.perf_counter() - start

    outputs, t_diag = _event_times(scene)
    events = np.unique(np.concatenate([outputs, t_diag]))
    out_set = {float(t) for t in outputs}
    diag_set = {float(t) for t in t_diag}
    fields: dict[str, list[np.ndarray]] = {"u": [], "v": [], "p": [], "T": []}
    diagnostics: dict[str, list[float]] = {}
    last_dt = math.nan

    def record(t: float) -> None:
        if t in out_set:
            u, v = solver.cell_velocity()
            fields["u"].append(u)
            fields["v"].append(v)
            fields["p"].append(solver.P.copy())
            fields["T"].append(solver.T.copy())
        if t in diag_set:
            values = solver.diagnostics()
            values["dt"] = last_dt
            for name, value in values.items():
                diagnostics.setdefault(name, []).append(value)

    start = wallclock.perf_counter()
    bar = run_bar(
        scene.end_time, f"projection {scene.name} {problem.nx}x{problem.ny}", enabled=progress
    )
    with bar:

        def on_step(dt: float) -> None:
            advance_to(bar, solver.t)  # solver.t is set before on_step is called

        for t_event in events:
            t_event = float(t_event)
            if t_event > solver.t:
                solver.advance_to(t_event, on_step)
                last_dt = float(solver.dt_previous)
            record(t_event)
    solve = wallclock.perf_counter() - start
    if diagnostics and solver.first_dt is not None:
        diagnostics["dt"][0] = solver.first_dt  # t = 0: the step about to be taken

    return grid_dataset(
        scene=scene,
        solver=SOLVER_NAME,
        options=solver.options,
        times=outputs,
        x=problem.x,
        y=problem.y,
        fields={name: np.stack(values) for name, values in fields.items()},
        t_diag=t_diag,
        diagnostics={name: np.asarray(v, dtype=np.float64) for name, v in diagnostics.items()},
        timings={"build": build, "solve": solve},
        extra_attrs={
            "nx": problem.nx,
            "ny": problem.ny,
            "steps": solver.steps,
            "method": "MAC grid; Adams-Bashforth advection (centred, conservative), "
            "Crank-Nicolson diffusion and buoyancy, incremental projection with rotational "
            "pressure update; DST/DCT (+ tridiagonal) solves",
            "dt_note": "dt: the last step ending at t_diag (at t = 0: the first step)",
            "pressure_time": "p is p^{n-1/2}, half a step behind u, v, T",
        },
    )
