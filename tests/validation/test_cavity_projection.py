"""The projection solver on the differentially heated cavity against de Vahl Davis (1983).

G. de Vahl Davis, Int. J. Numer. Meth. Fluids 3 (1983) 249-264, Table V
(../shared/REFERENCE_VALUES.md section 1). Tolerances are the paper's own
error estimate: 0.2 % at Ra = 1e4, 0.3 % at Ra = 1e5, and +-0.005 for the
locations of the extrema. Extrema and their locations come from a parabola
through the three largest samples on the mid-line, where the MAC grid stores
the velocity exactly (u on the faces x = 0.5 and v on the faces y = 0.5 for an
even number of cells), so the location error is far below the grid spacing.

Steady state: the run advances in windows of 0.02 time units until the
relative change of both the mean Nusselt number and the kinetic energy over a
window is below 1e-6 (reached at t = 0.42 at Ra = 1e4, measured 2026-12-14).
"""

from __future__ import annotations

import numpy as np
import pytest

from mps.scene import load_scene
from reference.grid import grid_problem
from reference.projection import ProjectionSolver

DE_VAHL_DAVIS = {
    1.0e4: {"nu": 2.243, "u_max": 16.178, "y_u_max": 0.823, "v_max": 19.617, "x_v_max": 0.119},
    1.0e5: {"nu": 4.519, "u_max": 34.73, "y_u_max": 0.855, "v_max": 68.59, "x_v_max": 0.066},
}
RELATIVE_ERROR_BAR = {1.0e4: 0.002, 1.0e5: 0.003}
LOCATION_ERROR_BAR = 0.005
STEADY_WINDOW = 0.02
STEADY_TOLERANCE = 1e-6
T_MAX = 3.0


def _parabola_peak(values: np.ndarray, coords: np.ndarray) -> tuple[float, float]:
    """Maximum and its location from the parabola through the largest sample and its neighbours."""
    k = int(np.clip(np.argmax(values), 1, values.size - 2))
    left, centre, right = values[k - 1 : k + 2]
    shift = 0.5 * (left - right) / (left - 2.0 * centre + right)
    h = coords[1] - coords[0]
    return float(centre - 0.25 * (left - right) * shift), float(coords[k] + shift * h)


def cavity_metrics(solver: ProjectionSolver) -> dict[str, float]:
    """Mean Nu (cavity average of u T - dT/dx), mid-line velocity maxima, kinetic energy."""
    problem = solver.problem
    nx, ny, hx, hy = problem.nx, problem.ny, problem.dx, problem.dy
    if nx % 2 or ny % 2:
        raise ValueError(f"cavity metrics need an even grid (mid-lines on faces), got {nx}x{ny}")
    U, V = solver.face_velocity()
    T = solver.T
    t_hot = float(problem.wall("left").temperature)
    t_cold = float(problem.wall("right").temperature)
    # Horizontal heat flux on every vertical face; the wall faces use the ghost values
    # the scheme itself uses, so at steady state every column carries the same flux.
    padded = np.concatenate([2.0 * t_hot - T[:, :1], T, 2.0 * t_cold - T[:, -1:]], axis=1)
    flux = U * 0.5 * (padded[:, 1:] + padded[:, :-1]) - (padded[:, 1:] - padded[:, :-1]) / hx
    weights = np.ones(nx + 1)
    weights[[0, -1]] = 0.5  # trapezoid rule over the face columns
    nu_mean = float(np.sum(flux.sum(axis=0) * hy * weights) * hx / (t_hot - t_cold))
    u_max, y_u_max = _parabola_peak(U[:, nx // 2], problem.y)
    v_max, x_v_max = _parabola_peak(V[ny // 2, :], problem.x)
    u, v = solver.cell_velocity()
    return {
        "nu": nu_mean,
        "u_max": u_max,
        "y_u_max": y_u_max,
        "v_max": v_max,
        "x_v_max": x_v_max,
        "kinetic_energy": float(0.5 * np.sum(u * u + v * v) * hx * hy),
    }


def steady_cavity(Ra: float, n: int, cfl: float = 0.9) -> dict[str, float]:
    """Run the cavity scene at `Ra` on n x n cells to steady state; its metrics."""
    scene = load_scene("cavity", [f"physics.Ra={Ra}", f"time.end={T_MAX}", "time.outputs=[0.0]"])
    solver = ProjectionSolver(grid_problem(scene, n), {"cfl": cfl})
    previous = None
    while solver.t < T_MAX:
        solver.advance_to(solver.t + STEADY_WINDOW)
        metrics = cavity_metrics(solver)
        if previous is not None:
            change = max(
                abs(metrics[key] / previous[key] - 1.0) for key in ("nu", "kinetic_energy")
            )
            if change < STEADY_TOLERANCE:
                return {**metrics, "t_steady": solver.t, "steps": solver.steps}
        previous = metrics
    raise AssertionError(f"cavity Ra = {Ra} at {n}: not steady by t = {T_MAX}")


def _check_against_de_vahl_davis(Ra: float, metrics: dict[str, float]) -> None:
    ref = DE_VAHL_DAVIS[Ra]
    bar = RELATIVE_ERROR_BAR[Ra]
    for key in ("nu", "u_max", "v_max"):
        assert metrics[key] == pytest.approx(ref[key], rel=bar), (key, metrics[key], ref[key])
    for key in ("y_u_max", "x_v_max"):
        assert metrics[key] == pytest.approx(ref[key], abs=LOCATION_ERROR_BAR), (key, metrics)


def test_cavity_ra_1e4_matches_de_vahl_davis():
    """Ra = 1e4 at 96 x 96, the cheapest grid that passes (measured 2026-12-14).

    Mean Nu 2.2474 (bar 2.2385..2.2475), u_max 16.184 at y = 0.8232, v_max 19.633
    at x = 0.1189. At 80 x 80 mean Nu is 2.2485 and fails; mean Nu converges as
    2.2445 + 25 / n^2 (2.268, 2.2551, 2.2506 at 32, 48, 64), approaching the
    fine-grid 2.24475 of Hortmann et al. (1990).
    """
    _check_against_de_vahl_davis(1.0e4, steady_cavity(1.0e4, 96))


@pytest.mark.slow
def test_cavity_ra_1e4_matches_de_vahl_davis_finer():
    """Ra = 1e4 at 128 x 128 (measured 2026-12-14): mean Nu 2.2463, u_max 16.1835 at
    y = 0.8232, v_max 19.6306 at x = 0.1188; steady at t = 0.42 (2223 steps)."""
    _check_against_de_vahl_davis(1.0e4, steady_cavity(1.0e4, 128))


@pytest.mark.slow
def test_cavity_ra_1e5_matches_de_vahl_davis():
    """Ra = 1e5 at 160 x 160 (measured 2026-12-14): mean Nu 4.5280, u_max 34.751 at
    y = 0.8546, v_max 68.660 at x = 0.0659; steady at t = 0.32 (6654 steps).

    128 x 128 is the cheapest grid that passes (mean Nu 4.5316, bar 4.5054..4.5326;
    u_max 34.757 at y = 0.8546, v_max 68.671 at x = 0.0659); 64 x 64 fails (mean
    Nu 4.5615). Mean Nu converges as 4.5216 + 164 / n^2, toward the fine-grid
    4.52164 of Hortmann et al. (1990).
    """
    _check_against_de_vahl_davis(1.0e5, steady_cavity(1.0e5, 160))
