"""Verification of the projection solver's composition C (non-diffusing, limited flux form).

The transport alone is checked on LeVeque's time-reversed swirl (a prescribed velocity,
through the same CompositionTransport step the solver takes); the coupled solver on
the heavy_layer scene (against FiPy) and on a light, cosine-interface layer at uniform
temperature (no energy equation). Measured numbers, with the commands' grids, are
beside each test (2026-12-17; the runs are deterministic).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mps.scene import load_scene, loads_scene
from reference.grid import grid_problem
from reference.projection import ProjectionSolver, run_projection
from reference.projection.composition import (
    COMPOSITION_CFL,
    CompositionTransport,
    composition_step_limit,
    pad_face_velocity,
)
from reference.projection.run import ENERGY_OFF

# Round-off bounds: C within [0, 1] and its integral constant, to this.
ROUND_OFF = 1e-12

# --------------------------------------------------------------------------- prescribed swirl

# LeVeque (1996): psi = sin^2(pi x) sin^2(pi y) cos(pi t / PERIOD) / pi in the unit box.
# psi = 0 on the walls, so the normal velocity is zero there; the flow deforms the blob
# into a thin spiral and, reversed, brings it back to the start exactly at t = PERIOD.
PERIOD = 1.0
CENTRE, RADIUS = (0.5, 0.75), 0.15


def _swirl_faces(n: int) -> tuple[np.ndarray, np.ndarray]:
    """u = dpsi/dy, v = -dpsi/dx as differences of psi at the cell corners: divergence-free
    to round-off on the MAC grid, zero on the walls (psi = 0 there)."""
    h = 1.0 / n
    X, Y = np.meshgrid(np.arange(n + 1) * h, np.arange(n + 1) * h)
    psi = np.sin(np.pi * X) ** 2 * np.sin(np.pi * Y) ** 2 / np.pi
    return pad_face_velocity((psi[1:] - psi[:-1]) / h, -(psi[:, 1:] - psi[:, :-1]) / h)


def _blob(n: int, shape: str) -> np.ndarray:
    x = (np.arange(n) + 0.5) / n
    X, Y = np.meshgrid(x, x)
    r = np.hypot(X - CENTRE[0], Y - CENTRE[1]) / RADIUS
    if shape == "disc":
        return (r <= 1.0).astype(np.float64)
    return np.where(r < 1.0, 0.5 * (1.0 + np.cos(np.pi * np.minimum(r, 1.0))), 0.0)


def _swirl_run(n: int, shape: str) -> dict[str, float]:
    """One period of the swirl; the L1 error of the return and the extremes of every step.

    The velocity history is handed over as in the solver's step: the field at the step's
    start and at the previous start, extrapolated to the stage times (none at the first
    step). dt from composition_step_limit with max|cos| = 1 and max|d cos/dt| = pi/PERIOD,
    so every stage keeps the TVD bound.
    """
    h = 1.0 / n
    U0, V0 = _swirl_faces(n)
    rate = (np.abs(U0).max() + np.abs(V0).max()) / h
    steps = math.ceil(PERIOD / composition_step_limit(rate, rate * math.pi / PERIOD))
    dt = PERIOD / steps
    C0 = _blob(n, shape)
    transport = CompositionTransport(C0, h, h)
    low, high, drift = math.inf, -math.inf, 0.0
    for k in range(steps):
        now = math.cos(math.pi * k * dt / PERIOD)
        before = math.cos(math.pi * (k - 1) * dt / PERIOD)
        transport.step(dt, now * U0, now * V0, before * U0, before * V0, float(k > 0))
        C = transport.C
        low, high = min(low, float(C.min())), max(high, float(C.max()))
        drift = max(drift, abs(float(C.sum()) - float(C0.sum())) / float(C0.sum()))
    error = float(np.sum(np.abs(transport.C - C0)) * h * h)
    return {"error": error, "low": low, "high": high, "drift": drift}


@pytest.mark.parametrize(
    ("shape", "measured", "measured_order", "margin"),
    [
        # Cosine bump: 9.026e-3, 2.528e-3, 4.878e-4 at 32, 64, 128 (orders 1.84, 2.37; 2.10
        # over the span). The limiter clips the bump's peak (max 1 - 3.3e-3 at 128), so
        # the order only nears 2 once the peak is resolved.
        ("bump", (9.026e-3, 2.528e-3, 4.878e-4), 2.10, 0.05),
        # Disc: 3.023e-2, 1.764e-2, 1.055e-2 (orders 0.78, 0.74; 0.76 over the span): a
        # discontinuity smeared over a few cells, less than first order in L1.
        ("disc", (3.023e-2, 1.764e-2, 1.055e-2), 0.76, 0.05),
    ],
)
def test_swirl_returns_the_blob_bounded_conserved_at_its_order(
    shape, measured, measured_order, margin
):
    """A blob deformed by the swirl and brought back after one period (LeVeque 1996).

    The numbers are deterministic (round-off only), so the margins (0.05 on the order,
    5 % on each error) only absorb a different summation order or libm; a real loss of
    accuracy (e.g. a first-order face value) moves them by far more (upwind: order < 1
    on the bump). The van Leer limiter, measured for the choice of limiter: bump
    1.073e-2, 3.618e-3, 8.634e-4, disc 3.387e-2, 1.993e-2, 1.205e-2 (MC is 16 to 45 %
    and 11 to 14 % more accurate). Bounds: min C 0 and max C <= 1 exactly at every step;
    integral of C constant to 3e-14 (128). Bounds asserted: round-off, 1e-12.
    """
    runs = [_swirl_run(n, shape) for n in (32, 64, 128)]
    errors = [run["error"] for run in runs]
    print(shape, [f"{e:.4e}" for e in errors], [run["drift"] for run in runs])
    for error, expected in zip(errors, measured, strict=True):
        assert error < 1.05 * expected
    assert math.log2(errors[0] / errors[-1]) / 2.0 >= measured_order - margin
    for run in runs:
        assert run["low"] >= -ROUND_OFF and run["high"] <= 1.0 + ROUND_OFF
        assert run["drift"] < ROUND_OFF


def test_step_limit_is_the_tvd_courant_bound_with_growth():
    # dt (rate + growth dt) = 1/2 at the limit; without growth it is 1/2 over the rate.
    assert composition_step_limit(4.0, 0.0) == COMPOSITION_CFL / 4.0
    dt = composition_step_limit(4.0, 30.0)
    assert dt * (4.0 + 30.0 * dt) == pytest.approx(COMPOSITION_CFL, rel=1e-14)
    assert composition_step_limit(0.0, 0.0) == math.inf


# --------------------------------------------------------------------------- coupled solver


def _heavy_layer(end: float, *overrides: str):
    return load_scene(
        "heavy_layer", [f"time.end={end}", f"time.outputs=[0.0, {end / 2}, {end}]", *overrides]
    )


def test_heavy_layer_composition_stays_bounded_and_conserved_every_step():
    """heavy_layer at 32 x 32 to t = 0.1 (105 steps; convection starts stirring the layer).

    Measured: C in [0, 1 + 1.4e-14] over the steps (the excess is the round-off of the
    projected velocity's divergence), integral drift 4.9e-15. Bounds: 1e-12.
    """
    solver = ProjectionSolver(grid_problem(_heavy_layer(0.1), 32))
    total = float(solver.C.sum())
    extremes = []

    def check(dt: float) -> None:
        C = solver.C
        extremes.append((float(C.min()), float(C.max()), abs(float(C.sum()) - total) / total))

    solver.advance_to(0.1, check)
    low, high, drift = (f(values) for f, values in zip((min, max, max), zip(*extremes)))
    print(f"{solver.steps} steps, C in [{low:.3e}, 1 + {high - 1:.3e}], drift {drift:.2e}")
    assert solver.diagnostics()["max_speed"] > 10.0  # it convects
    assert low >= -ROUND_OFF and high <= 1.0 + ROUND_OFF
    assert drift < ROUND_OFF


def test_heavy_layer_run_matches_fipy_and_its_run_file():
    """The run file has C and FiPy's composition diagnostics; KE(t = 0.1) near FiPy's.

    Measured (heavy_layer, its diagnostics interval 1e-3, to t = 0.1; projection vs
    FiPy at the same grid, FiPy carrying C with its own VanLeerConvectionTerm): kinetic
    energy 199.98 vs 199.76 at 32 x 32 (0.1 %), 209.5 vs 206.77 at 64 (1.3 %); with
    FiPy's earlier hand-written scheme 125.8 vs 124.2 at 128 (1.3 %); KE grows about sevenfold per
    0.01 here, so a small difference in the start of convection is a large one in KE.
    Bound: 5 %, over three times the difference of the two schemes at the finer grids.
    (Before t ~ 0.06 FiPy's collocated grid has start-up velocities the MAC grid does
    not (KE 0.1 vs 0.01 at t = 0.05), so an earlier time compares the schemes' noise.)
    """
    from reference.fipy_solver import run_fipy

    scene = _heavy_layer(0.1)
    ds = run_projection(scene, 32, progress=False)
    fipy = run_fipy(scene, 32, progress=False)
    assert {"C", "composition_spread_area", "composition_max"} <= set(ds.data_vars)
    assert ds.C.dims == fipy.C.dims and ds.C.shape == fipy.C.shape == (3, 32, 32)
    np.testing.assert_array_equal(ds.C.isel(time=0).values, fipy.C.isel(time=0).values)
    assert "composition_method" in ds.attrs and "energy_equation" not in ds.attrs
    ke, ke_fipy = (float(d.kinetic_energy.sel(t_diag=0.1)) for d in (ds, fipy))
    print(f"KE(0.1) projection {ke:.5g}, fipy {ke_fipy:.5g}")
    assert abs(ke - ke_fipy) < 0.05 * ke_fipy
    assert float(ds.composition_max.max()) <= 1.0 + ROUND_OFF


def test_coupled_step_is_second_order_in_time():
    """heavy_layer with a smoothed interface (half-width 0.05) at 32 x 32 to t = 0.09, in
    steps of at most 0.09 / 250, / 500, / 1000 (uniform after the start-up, which
    dt_growth 2 keeps to a few steps: at 1.1 its fixed ladder of steps, the same in
    every run, blurs the measured order to 1.86).

    Measured, mean |difference| of successive runs: C 3.79e-5, 9.77e-6 (order 1.96),
    T 7.09e-5, 1.83e-5 (1.96): the stage velocities extrapolated from the last two
    steps keep the coupling second order. Bound: order >= 1.9.
    """
    text = load_scene("heavy_layer").to_toml()
    text = text.replace("region = { y_max = 0.1 }", "region = { y_max = 0.1, smoothing = 0.05 }")
    scene = loads_scene(text, ["time.end=0.09", "time.outputs=[0.0, 0.09]"])
    states = []
    for steps in (250, 500, 1000):
        solver = ProjectionSolver(
            grid_problem(scene, 32), {"dt_max": 0.09 / steps, "dt_growth": 2.0}
        )
        solver.advance_to(0.09)
        states.append((solver.C.copy(), solver.T.copy()))
    for k in range(2):
        coarse = np.mean(np.abs(states[0][k] - states[1][k]))
        fine = np.mean(np.abs(states[1][k] - states[2][k]))
        print("CT"[k], coarse, fine)
        assert math.log2(coarse / fine) >= 1.9


# A light layer (B < 0) under uniform temperature between insulated walls: the
# Rayleigh-Taylor set-up of van Keken et al. (1997) (aspect 0.9142, interface
# 0.2 + 0.02 cos(2 pi x / 1.8284)); free-slip sides, no-slip bottom and top.
LIGHT_LAYER = """
name = "light_layer"
[domain]
Lx = 0.9142
Ly = 1.0
[physics]
Ra = 1.0
Pr = 1.0e3
[walls.left]
velocity = "free-slip"
temperature = "insulated"
[walls.right]
velocity = "free-slip"
temperature = "insulated"
[walls.bottom]
temperature = "insulated"
[walls.top]
temperature = "insulated"
[initial.temperature]
profile = "uniform"
value = 0.0
[[composition]]
region = { y_max = 0.2, amplitude = 0.02, wavelength = 1.8284 }
buoyancy_ratio = -1.0
[time]
end = 0.05
outputs = [0.0, 0.05]
diagnostics_interval = 0.01
"""


def test_light_layer_runs_without_an_energy_equation():
    """Uniform T, insulated walls: no energy equation, T stays 0 exactly, the light layer
    moves (measured at 32 x 29: 51 steps to t = 0.05, vrms 1.95e-4, C in [0, 1])."""
    scene = loads_scene(LIGHT_LAYER)
    assert not scene.needs().temperature and scene.buoyancy_ratio < 0.0
    ds = run_projection(scene, 32, progress=False)
    assert ds.attrs["energy_equation"] == ENERGY_OFF
    assert ds.T.shape == (2, 32, 29)
    np.testing.assert_array_equal(ds.T.values, 0.0)
    assert ds.attrs["steps"] > 5
    assert float(ds.vrms.isel(t_diag=-1)) > 1e-5  # it moves: B < 0 is light material
    C = ds.C.values
    assert C.min() >= -ROUND_OFF and C.max() <= 1.0 + ROUND_OFF
    total = C.sum(axis=(1, 2))
    assert abs(total[-1] - total[0]) < ROUND_OFF * total[0]


def test_scenes_without_composition_carry_none():
    solver = ProjectionSolver(grid_problem(load_scene("hot_blob"), 8))
    assert solver.composition is None and solver.C is None and solver.with_temperature
