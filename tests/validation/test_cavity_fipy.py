"""The FiPy reference on the differentially heated cavity (de Vahl Davis 1983).

G. de Vahl Davis, Int. J. Numer. Meth. Fluids 3 (1983) 249-264, Table V, as
quoted in ../shared/REFERENCE_VALUES.md section 1. Tolerances are the paper's
own error estimate: 0.2 % (Ra = 1e4) and 0.3 % (Ra = 1e5) on values, +-0.005
on extremum locations.
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from scipy.interpolate import CubicSpline

from mps.scene import load_scene
from reference.fipy_solver import run_fipy

# Table V: (u_max on x = 0.5, its y), (v_max on y = 0.5, its x), mean Nu.
DE_VAHL_DAVIS = {
    1.0e4: {"u_max": 16.178, "y_u_max": 0.823, "v_max": 19.617, "x_v_max": 0.119, "nu": 2.243},
    1.0e5: {"u_max": 34.73, "y_u_max": 0.855, "v_max": 68.59, "x_v_max": 0.066, "nu": 4.519},
}
RELATIVE_ERROR = {1.0e4: 0.002, 1.0e5: 0.003}
LOCATION_ERROR = 0.005


def _profile_max(coord: np.ndarray, values: np.ndarray) -> tuple[float, float]:
    """Maximum of a wall-to-wall profile (zero on both no-slip walls) and its position.

    A cubic spline through the cell-centre values and the wall zeros, sampled
    every 5e-5, so the location is not limited to the cell spacing.
    """
    spline = CubicSpline(
        np.concatenate([[0.0], coord, [1.0]]), np.concatenate([[0.0], values, [0.0]])
    )
    fine = np.linspace(0.0, 1.0, 20001)
    k = int(np.argmax(spline(fine)))
    return float(spline(fine[k])), float(fine[k])


def cavity_metrics(ds: xr.Dataset) -> dict[str, float]:
    """de Vahl Davis's quantities from the last snapshot of a unit-cavity grid run."""
    u, v, T = (ds[name].isel(time=-1).values for name in ("u", "v", "T"))
    x, y = ds.x.values, ds.y.values
    u_mid = np.array([np.interp(0.5, x, row) for row in u])  # u on x = 0.5
    v_mid = np.array([np.interp(0.5, y, column) for column in v.T])  # v on y = 0.5
    u_max, y_u_max = _profile_max(y, u_mid)
    v_max, x_v_max = _profile_max(x, v_mid)
    # Cavity mean of u T - dT/dx; the conduction part integrates to T_left - T_right = 1.
    nu = 1.0 + float(np.mean(u * T))
    return {"u_max": u_max, "y_u_max": y_u_max, "v_max": v_max, "x_v_max": x_v_max, "nu": nu}


def _check_against_table(ra: float, metrics: dict[str, float]) -> None:
    table = DE_VAHL_DAVIS[ra]
    print({k: round(v, 5) for k, v in metrics.items()})
    for key in ("u_max", "v_max", "nu"):
        error = abs(metrics[key] - table[key]) / table[key]
        assert error <= RELATIVE_ERROR[ra], f"{key} = {metrics[key]:.5f} vs {table[key]}"
    for key in ("y_u_max", "x_v_max"):
        assert abs(metrics[key] - table[key]) <= LOCATION_ERROR, f"{key} = {metrics[key]:.5f}"


def _steady_cavity(ra: float, grid: int, end: float, cfl: float) -> xr.Dataset:
    scene = load_scene(
        "cavity",
        overrides=[
            f"physics.Ra={ra}",
            f"time.end={end}",
            f"time.outputs=[0.0, {end}]",
            "time.diagnostics_interval=2.5e-3",
        ],
    )
    ds = run_fipy(scene, grid, progress=False, options={"cfl": cfl})
    # Steady: over the last tenth of the run the hot-wall Nusselt number moves by
    # less than 1e-4 of itself, 20 times less than the 0.2 % bar. (At 48 x 48 the
    # approach is a damped oscillation: mean Nu is 1.7e-5 from its final value at
    # t = 0.3 and 1.3e-6 at t = 0.35 for Ra = 1e4.)
    nu_hot = ds.nusselt_left.values
    tail = nu_hot[int(0.9 * len(nu_hot)) :]
    assert np.ptp(tail) < 1e-4 * abs(nu_hot[-1]), f"not steady: Nu_hot moves by {np.ptp(tail)}"
    return ds


def test_cavity_ra1e4_matches_de_vahl_davis():
    """Ra = 1e4 at 96 x 96 (the cheapest grid found to pass), steady by t = 0.35.

    Measured on 2026-12-14: u_max 16.1781 at y = 0.8233, v_max 19.6258 at
    x = 0.1187, mean Nu 2.24729 (hot wall 2.24717). Nu converges at second
    order (2.26686 at 32, 2.25040 at 64, 2.24840 at 80): 80 x 80 misses the
    0.2 % bar (2.2475), 96 x 96 meets it.
    """
    _check_against_table(1.0e4, cavity_metrics(_steady_cavity(1.0e4, 96, 0.35, 0.9)))


@pytest.mark.slow
def test_cavity_ra1e5_matches_de_vahl_davis():
    """Ra = 1e5 at 128 x 128, steady by t = 0.25.

    Measured on 2026-12-14 (t = 0.3, cfl 0.5): u_max 34.749 at y = 0.8547, v_max
    68.659 at x = 0.0657, mean Nu 4.5317 (hot wall 4.5320); the 0.3 % bar on Nu
    is 4.5326.
    """
    _check_against_table(1.0e5, cavity_metrics(_steady_cavity(1.0e5, 128, 0.25, 0.9)))
