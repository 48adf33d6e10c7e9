"""Verification of the py-pde vorticity-streamfunction reference (reference/pypde_solver/).

Analytic solutions (../shared/REFERENCE_VALUES.md section 2), linear onset of
free-slip convection (section 3) and grid convergence on hot_blob. Every
tolerance is taken from this solver's measured convergence (numbers beside
each test, measured 2026-12-14 on the 2-core machine).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.interpolate import RectBivariateSpline

from mps.scene import load_scene, loads_scene
from reference.grid import UnsupportedScene
from reference.pypde_solver import PypdeOptionError, check_options, run_pypde
from reference.pypde_solver.run import PRESSURE_NOTE
from tests.analytic_scenes import scene_text

CONDUCTION = scene_text(
    "conduction", "time.outputs=[0.0, 0.025, 0.05]", "time.diagnostics_interval=0.005"
)

HYDROSTATIC = scene_text(
    "hydrostatic",
    "physics.Ra=5.0e4",
    "physics.Pr=7.0",
    "time.end=0.01",
    "time.outputs=[0.0, 0.01]",
    "time.diagnostics_interval=0.001",
)

# Unit square, free-slip walls, insulated sides, heated below: the mode
# T' = cos(pi x) sin(pi y) is an exact linear eigenmode.
ONSET = scene_text(
    "free_slip_onset",
    "physics.Ra=3000.0",
    "physics.Pr=7.0",
    "initial.perturbation.amplitude=1.0e-6",
    "time.end=0.1",
    "time.outputs=[0.0, 0.1]",
    "time.diagnostics_interval=1.0e-3",
)


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a * a)))


def test_options_are_checked_by_name():
    assert check_options(None)["scheme"] == "euler"
    with pytest.raises(PypdeOptionError, match="unknown"):
        check_options({"sheme": "euler"})
    with pytest.raises(PypdeOptionError, match="scheme = 'rk2'"):
        check_options({"scheme": "rk2"})
    with pytest.raises(PypdeOptionError, match="dt_safety"):
        check_options({"dt_safety": 1.5})
    with pytest.raises(PypdeOptionError, match="dt = -1"):
        check_options({"dt": -1.0})


def test_composition_is_refused():
    with pytest.raises(UnsupportedScene, match="composition"):
        run_pypde(load_scene("heavy_layer"), 8, progress=False)


# scheme: (coarse grid, fine grid, RMS error of T at t = 0.05 measured on the fine grid).
# Measured 2026-12-14 at the default dt: Euler 2.21e-3 (8), 9.27e-4 (16), 2.47e-4 (32),
# 6.17e-5 (64); RK4 2.37e-3 (8), 5.91e-4 (16), 1.48e-4 (32), 3.69e-5 (64).
CONDUCTION_LADDER = {"euler": (16, 32, 2.47e-4), "runge-kutta": (8, 16, 5.91e-4)}


@pytest.mark.parametrize("scheme", sorted(CONDUCTION_LADDER))
def test_conduction_decays_at_two_pi_squared(scheme):
    """theta0 = sin(pi x) sin(pi y) decays as exp(-2 pi^2 t) (REFERENCE_VALUES 2.1).

    Bound: 1.2 x the measured RMS error on the fine grid, observed order >= 1.8
    (measured 1.91 for Euler 16 -> 32, 2.00 for RK4 8 -> 16).
    """
    scene = loads_scene(CONDUCTION)
    coarse, fine, measured = CONDUCTION_LADDER[scheme]
    errors = []
    for n in (coarse, fine):
        ds = run_pypde(scene, n, progress=False, options={"scheme": scheme})
        X, Y = np.meshgrid(ds.x.values, ds.y.values)
        t = float(ds.time[-1])
        exact = math.exp(-2.0 * math.pi**2 * t) * np.sin(np.pi * X) * np.sin(np.pi * Y)
        errors.append(_rms(ds.T.isel(time=-1).values - exact))
        assert float(ds.max_speed.max()) == 0.0  # Ra = 0: no flow at all
    assert errors[1] <= 1.2 * measured
    assert math.log2(errors[0] / errors[1]) >= 2.0 - 0.2


def test_hydrostatic_rest_stays_at_rest():
    """T = y between T = 0 below and T = 1 above, insulated sides: u = 0 exactly (2.2).

    dT/dx vanishes identically on the grid, so no vorticity is ever made: the
    speed stays at round-off (measured 0.0) and T at its initial values.
    """
    scene = loads_scene(HYDROSTATIC)
    ds = run_pypde(scene, 16, progress=False)
    assert float(ds.max_speed.max()) <= 1e-10
    assert float(np.abs(ds.T.isel(time=-1) - ds.T.isel(time=0)).max()) <= 1e-12


def test_free_slip_onset_growth_rate():
    """Growth rate of the (1, 1) mode above onset, free-slip box with insulated sides (3).

    Linear theory for T' = cos(pi x) sin(pi y), k^2 = 2 pi^2:
    sigma^2/Pr + sigma k^2 (1 + 1/Pr) + k^4 - Ra pi^2/k^2 = 0; sigma = 39.393 at
    Ra = 3000, Pr = 7 (kinetic energy grows as exp(2 sigma t)).
    Measured relative error (Euler): -9.25e-3 (16), -2.32e-3 (32), -5.79e-4 (64):
    order 2.0. Bound: 1.2 x the measured value at 32; order >= 1.8.
    """
    scene = loads_scene(ONSET)
    k2 = 2.0 * math.pi**2
    a, b, c = 1.0 / scene.Pr, k2 * (1.0 + 1.0 / scene.Pr), k2 * k2 - scene.Ra * math.pi**2 / k2
    sigma = (-b + math.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)
    errors = []
    for n in (16, 32):
        ds = run_pypde(scene, n, progress=False, options={"scheme": "euler"})
        t = ds.t_diag.values
        late = t >= 0.05  # the decaying companion mode (rate -197) has gone by then
        slope = np.polyfit(t[late], np.log(ds.kinetic_energy.values[late]), 1)[0] / 2.0
        errors.append(abs(slope / sigma - 1.0))
    assert errors[1] <= 1.2 * 2.32e-3
    assert math.log2(errors[0] / errors[1]) >= 2.0 - 0.2


def test_hot_blob_converges_at_second_order():
    """hot_blob to t = 0.0025 at 32, 64, 128 (Euler): order from successive differences.

    Measured RMS differences of T: |T32 - T64| = 1.02e-2, |T64 - T128| = 2.36e-3:
    order 2.12 (2026-12-14). With the prototype's wall treatment ("thom-first-order")
    the same ladder gave order 1.3 and blew up at 128. Bound: order >= 2 - 0.3.
    Also checks the run layout: output times hit exactly, p NaN with its note.
    """
    end = 0.0025
    scene = load_scene("hot_blob").replace(
        end_time=end, output_times=(0.0, end), diagnostics_interval=end / 10
    )
    runs = {
        n: run_pypde(scene, n, progress=False, options={"scheme": "euler"}) for n in (32, 64, 128)
    }

    def onto(fine, coarse):
        spline = RectBivariateSpline(fine.y.values, fine.x.values, fine.T[-1].values, kx=3, ky=3)
        return spline(coarse.y.values, coarse.x.values)

    d_coarse = _rms(runs[32].T[-1].values - onto(runs[64], runs[32]))
    d_fine = _rms(runs[64].T[-1].values - onto(runs[128], runs[64]))
    assert math.log2(d_coarse / d_fine) >= 2.0 - 0.3

    ds = runs[32]
    np.testing.assert_array_equal(ds.time.values, [0.0, end])
    assert ds.T.shape == (2, 32, 32)
    assert ds.attrs["solver"] == "pypde" and ds.attrs["pressure"] == PRESSURE_NOTE
    assert bool(np.isnan(ds.p).all())
    assert len(ds.t_diag) == 11 and "nusselt_top" in ds and "dt" in ds


@pytest.mark.slow
def test_compiled_rate_matches_numpy_rate():
    """The numba-compiled right-hand side (py-pde's numba backend) equals the numpy one.

    Slow: py-pde's numba backend compiles for 5-20 s on this machine.
    """
    import pde

    from reference.grid import grid_problem
    from reference.pypde_solver.equation import make_pde_class

    problem = grid_problem(load_scene("benard"), 12)
    equation = make_pde_class()(problem)
    grid = pde.CartesianGrid([[0.0, 1.0], [0.0, 1.0]], [12, 12])
    rng = np.random.default_rng(3)
    state = pde.FieldCollection(
        [
            pde.ScalarField(grid, rng.normal(size=(12, 12))),
            pde.ScalarField(grid, problem.initial_T().T),
        ]
    )
    compiled = pde.backends.get_backend("numba").make_pde_rhs(equation, state)
    np.testing.assert_allclose(
        compiled(state.data, 0.0), equation._rate_data(state.data), rtol=1e-12, atol=1e-9
    )


def test_step_lands_on_every_event_time():
    """dt divides the diagnostics interval and every output time; odd schedules are refused."""
    from reference.pypde_solver.run import _lattice_dt

    scene = load_scene("hot_blob")  # outputs 0, 0.0025, 0.005; diagnostics every 1e-5
    dt = _lattice_dt(scene, 7.9e-7)
    assert dt <= 7.9e-7
    for t in (1e-5, 0.0025, 0.005):
        assert abs(t / dt - round(t / dt)) < 1e-9
    odd = scene.replace(output_times=(0.0, 0.0012345678901, 0.005))
    with pytest.raises(PypdeOptionError, match="time.outputs"):
        _lattice_dt(odd, 7.9e-7)


@pytest.mark.slow
def test_hot_blob_converges_to_the_projection_solver():
    """hot_blob at t = 0.005 against the projection solver (reference/projection/).

    Measured RMS error of T against projection at 200: 5.18e-3 (50), 1.23e-3 (100):
    order 2.07; pypde 200 vs projection 200 on the same cells: 2.85e-4 (2.46e-4 at
    t = 0.0025). Against projection at 400 pypde gave 5.23e-3, 1.27e-3, 3.07e-4 at
    50, 100, 200 (orders 2.04, 2.05). Bounds: 1.2 x measured; order >= 2 - 0.3.
    """
    from reference.projection import run_projection

    scene = load_scene("hot_blob")
    reference = run_projection(scene, 200, progress=False)
    spline = RectBivariateSpline(
        reference.y.values, reference.x.values, reference.T[-1].values, kx=3, ky=3
    )
    errors = {}
    for n in (50, 100, 200):
        ds = run_pypde(scene, n, progress=False)
        errors[n] = _rms(ds.T[-1].values - spline(ds.y.values, ds.x.values))
    assert errors[100] <= 1.2 * 1.23e-3
    assert math.log2(errors[50] / errors[100]) >= 2.0 - 0.3
    assert errors[200] <= 1.2 * 2.85e-4
