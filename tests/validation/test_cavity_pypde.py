"""The py-pde reference on the differentially heated cavity (de Vahl Davis 1983).

G. de Vahl Davis, Int. J. Numer. Meth. Fluids 3 (1983) 249-264, Table V
(../shared/REFERENCE_VALUES.md section 1). Tolerances are the paper's own
error estimate: 0.2 % (Ra = 1e4) and 0.3 % (Ra = 1e5) on the values, +-0.005
on the extremum locations. Run to steady state with the Euler scheme (time
accuracy is irrelevant there): Ra = 1e4 changes by < 2e-5 after t = 0.3,
Ra = 1e5 by < 1e-4 after t = 0.3 (measured on the kinetic energy and Nu).

Measured (2026-12-14), mean Nu / u_max (y) / v_max (x):
- Ra = 1e4 at 72: 2.2433 / 16.157 (0.823) / 19.575 (0.120): v_max 0.21 % low, fails;
  at 80: 2.2436 / 16.161 (0.823) / 19.585 (0.119): passes (v_max 0.165 % low).
- Ra = 1e5 at 64: 4.5195 / 34.565 / 67.90: fails (u 0.5 %, v 1.0 % low);
  at 128: 4.5209 / 34.695 (0.855) / 68.46 (0.066): passes (v_max 0.19 % low).
"""

from __future__ import annotations

import numpy as np
import pytest

from mps.scene import load_scene
from reference.pypde_solver import run_pypde

DE_VAHL_DAVIS = {
    1.0e4: dict(u_max=16.178, y_umax=0.823, v_max=19.617, x_vmax=0.119, nu_mean=2.243),
    1.0e5: dict(u_max=34.73, y_umax=0.855, v_max=68.59, x_vmax=0.066, nu_mean=4.519),
}
RELATIVE_ERROR = {1.0e4: 0.002, 1.0e5: 0.003}
LOCATION_ERROR = 0.005


def _profile_max(s: np.ndarray, f: np.ndarray) -> tuple[float, float]:
    """Maximum of a sampled profile and its position, by a parabola through the top 3 points."""
    k = min(max(int(np.argmax(f)), 1), len(f) - 2)
    f0, f1, f2 = f[k - 1], f[k], f[k + 1]
    shift = 0.5 * (f0 - f2) / (f0 - 2.0 * f1 + f2)
    return float(f1 - 0.25 * (f0 - f2) * shift), float(s[k] + shift * (s[1] - s[0]))


def cavity_metrics(ds) -> dict[str, float]:
    """u_max on x = 0.5, v_max on y = 0.5, and the cavity-mean Nu of u T - dT/dx."""
    x, y = ds.x.values, ds.y.values
    nx, ny, h = len(x), len(y), float(x[1] - x[0])
    u, v, T = (ds[name].isel(time=-1).values for name in ("u", "v", "T"))
    t_hot = 1.0
    t_cold = 0.0
    # Even grids: the mid-lines are cell faces; average the two neighbouring columns/rows.
    u_mid = 0.5 * (u[:, nx // 2 - 1] + u[:, nx // 2]) if nx % 2 == 0 else u[:, nx // 2]
    v_mid = 0.5 * (v[ny // 2 - 1, :] + v[ny // 2, :]) if ny % 2 == 0 else v[ny // 2, :]
    u_max, y_umax = _profile_max(y, u_mid)
    v_max, x_vmax = _profile_max(x, v_mid)
    # Horizontal heat flux on every vertical face (second order), then the cavity mean.
    flux = np.empty((ny, nx + 1))
    flux[:, 1:-1] = (
        0.25 * (u[:, 1:] + u[:, :-1]) * (T[:, 1:] + T[:, :-1]) - (T[:, 1:] - T[:, :-1]) / h
    )
    flux[:, 0] = -(-8.0 * t_hot + 9.0 * T[:, 0] - T[:, 1]) / (3.0 * h)
    flux[:, -1] = (-8.0 * t_cold + 9.0 * T[:, -1] - T[:, -2]) / (3.0 * h)
    weights = np.ones(nx + 1)
    weights[[0, -1]] = 0.5
    nu_mean = float(np.mean(flux @ weights) / nx)
    return dict(u_max=u_max, y_umax=y_umax, v_max=v_max, x_vmax=x_vmax, nu_mean=nu_mean)


def _check_against_paper(Ra: float, grid: int, end: float) -> None:
    scene = load_scene(
        "cavity",
        [
            f"physics.Ra={Ra}",
            f"time.end={end}",
            f"time.outputs=[0.0, {end}]",
            "time.diagnostics_interval=0.01",
        ],
    )
    ds = run_pypde(scene, grid, progress=False, options={"scheme": "euler"})
    got = cavity_metrics(ds)
    want = DE_VAHL_DAVIS[Ra]
    report = {k: (round(got[k], 4), want[k]) for k in want}
    for key in ("u_max", "v_max", "nu_mean"):
        assert abs(got[key] / want[key] - 1.0) <= RELATIVE_ERROR[Ra], report
    for key in ("y_umax", "x_vmax"):
        assert abs(got[key] - want[key]) <= LOCATION_ERROR, report
    # The hot wall takes in what the cold wall gives out (steady state).
    assert abs(float(ds.nusselt_left[-1]) + float(ds.nusselt_right[-1])) <= 1e-3 * want["nu_mean"]


def test_cavity_ra1e4_matches_de_vahl_davis():
    """Ra = 1e4 at 80 x 80, the cheapest grid that passes (72 fails on v_max)."""
    _check_against_paper(1.0e4, 80, 0.4)


@pytest.mark.slow
def test_cavity_ra1e5_matches_de_vahl_davis():
    """Ra = 1e5 at 128 x 128 (64 fails on u_max and v_max)."""
    _check_against_paper(1.0e5, 128, 0.6)
