"""Verification of the MAC projection solver against analytic solutions.

Analytic values: ../shared/REFERENCE_VALUES.md section 2 (conduction decay,
hydrostatic balance) and section 3 (linear growth rate of free-slip convection).
Tolerances come from the convergence measured on 2026-12-14, written beside
each test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import reference.projection as projection
import reference.projection.separable as separable
from mps.scene import SceneError, load_scene, loads_scene
from reference.grid import grid_diagnostics, grid_problem
from reference.projection import ProjectionOptionError, ProjectionSolver, run_projection
from tests.analytic_scenes import scene_text

CONDUCTION = scene_text("conduction")

HYDROSTATIC = scene_text(
    "hydrostatic",
    "initial.temperature={profile='conductive'}",
    "time.end=0.2",
    "time.outputs=[0.0, 0.2]",
)

# Heated from below between free-slip walls, insulated sides: the (1, 1) mode
# T' = cos(pi x) sin(pi y), psi ~ sin(pi x) sin(pi y) is an exact eigenmode.
FREE_SLIP_ONSET = scene_text("free_slip_onset")


def _conduction_error(n: int) -> float:
    scene = loads_scene(CONDUCTION)
    # dt proportional to h, so the Crank-Nicolson error falls at second order too.
    ds = run_projection(scene, n, progress=False, options={"dt_max": 0.05 / n})
    X, Y = np.meshgrid(ds.x.values, ds.y.values)
    exact = np.sin(np.pi * X) * np.sin(np.pi * Y) * math.exp(-2.0 * math.pi**2 * 0.05)
    return float(np.max(np.abs(ds.T.sel(time=0.05).values - exact)) / np.max(exact))


def test_conduction_decays_at_two_pi_squared_with_second_order():
    """sin(pi x) sin(pi y) decays as exp(-2 pi^2 t) (REFERENCE_VALUES.md 2.1).

    Measured 2026-12-14 (relative max error at t = 0.05): 2.97e-3 at 16, 7.27e-4
    at 32, 1.79e-4 at 64 (orders 2.03, 2.02). Bounds: 1.2 x measured, order >= 1.9.
    """
    coarse, fine = _conduction_error(16), _conduction_error(32)
    assert coarse < 1.2 * 2.97e-3
    assert fine < 1.2 * 7.27e-4
    assert math.log2(coarse / fine) >= 1.9


def test_hydrostatic_rest_stays_at_rest():
    """T = y, bottom 0, top 1: u = 0 and p = Pr Ra y^2 / 2 + const (REFERENCE_VALUES.md 2.2).

    The discrete balance is exact on the MAC grid, so any velocity is round-off:
    measured max speed 1.2e-11 over 0.2 time units at 24 x 24 (the buoyancy Pr Ra
    is 1e5); bound 1e-6. The pressure matches to 1.9e-15 relative; bound 1e-8.
    """
    scene = loads_scene(HYDROSTATIC)
    ds = run_projection(scene, 24, progress=False)
    assert float(ds.max_speed.max()) < 1e-6
    assert float(ds.divergence_rms.max()) < 1e-6
    Y = np.broadcast_to(ds.y.values[:, None], (ds.y.size, ds.x.size))
    expected = 0.5 * scene.Pr * scene.Ra * Y**2
    p = ds.p.sel(time=0.2).values
    difference = (p - p.mean()) - (expected - expected.mean())
    assert np.max(np.abs(difference)) < 1e-8 * scene.Pr * scene.Ra
    np.testing.assert_allclose(ds.T.sel(time=0.2).values, Y, atol=1e-12)


def _free_slip_growth_rate(n: int) -> float:
    scene = loads_scene(FREE_SLIP_ONSET)
    ds = run_projection(scene, n, progress=False, options={"dt_max": 0.04 / n})
    t = ds.t_diag.values
    late = t >= 0.2  # the decaying companion mode (rate -51) has died out by then
    slope = np.polyfit(t[late], np.log(ds.kinetic_energy.values[late]), 1)[0]
    return 0.5 * slope  # kinetic energy grows at twice the amplitude's rate


def test_free_slip_onset_growth_rate_converges_at_second_order():
    """Linear growth rate of the (1, 1) mode between free-slip walls.

    (s + k^2)(s + Pr k^2) = Pr Ra kx^2 / k^2 with kx = pi, k^2 = 2 pi^2 (the
    Rayleigh problem in this scaling; s = 0 at Ra = 8 pi^4, REFERENCE_VALUES.md
    section 3). Exercises free-slip and insulated walls.
    Measured 2026-12-14: exact rate 11.8836; relative error 7.84e-3 at 16, 1.97e-3
    at 32 (order 1.99). Bounds: 1.2 x measured, order >= 1.9.
    """
    Ra, Pr = 2000.0, 1.0
    k2 = 2.0 * math.pi**2
    b = (1.0 + Pr) * k2
    c = Pr * k2**2 - Pr * Ra * math.pi**2 / k2
    exact = 0.5 * (-b + math.sqrt(b * b - 4.0 * c))
    errors = [abs(_free_slip_growth_rate(n) / exact - 1.0) for n in (16, 32)]
    assert errors[0] < 1.2 * 7.84e-3
    assert errors[1] < 1.2 * 1.97e-3
    assert math.log2(errors[0] / errors[1]) >= 1.9


def test_free_slip_convection_keeps_mirror_symmetry():
    """A mirror-symmetric start (mode (2, 1), Ra = 1e4) stays mirror-symmetric.

    T(x) = T(1 - x) and u(x) = -u(1 - x) through growth and saturation (the mode
    grows at about 40 per unit time, so the flow is nonlinear by t = 0.4). The
    discretisation is mirror-symmetric, so this holds to round-off: measured
    3e-16 (T) and 5e-16 relative (u) at 16 x 16 on 2026-12-14; bound 1e-10.
    """
    scene = loads_scene(
        FREE_SLIP_ONSET,
        [
            "physics.Ra=1.0e4",
            "initial.perturbation.mode=[2, 1]",
            "initial.perturbation.amplitude=1e-3",
        ],
    )
    ds = run_projection(scene, 16, progress=False)
    T = ds.T.sel(time=0.4).values
    u = ds.u.sel(time=0.4).values
    assert float(ds.max_speed.isel(t_diag=-1)) > 1.0  # it convects
    assert np.max(np.abs(T - T[:, ::-1])) < 1e-10
    assert np.max(np.abs(u + u[:, ::-1])) < 1e-10 * np.max(np.abs(u))


def test_output_times_are_hit_and_fields_are_recorded():
    scene = load_scene("hot_blob", ["time.end=5e-4", "time.outputs=[0.0, 2e-4, 5e-4]"])
    ds = run_projection(scene, 16, progress=False)
    np.testing.assert_array_equal(ds.time.values, [0.0, 2e-4, 5e-4])
    assert set(ds.data_vars) >= {"u", "v", "p", "T", "kinetic_energy", "dt", "nusselt_left"}
    assert ds.T.shape == (3, 16, 16)
    assert ds.attrs["solver"] == "projection"
    assert ds.attrs["wall_time_build"] >= 0.0 and ds.attrs["wall_time_solve"] > 0.0
    assert np.isclose(ds.t_diag.values[-1], 5e-4)
    assert float(ds.max_speed.isel(t_diag=-1)) > 0.0


def test_rectangle_grid_spec_and_mixed_walls_run():
    """A 1.4 x 1 box, mixed wall types on every side, --grid 10 -> 14 x 10 cells."""
    scene = loads_scene(
        """
name = "mixed"
[domain]
Lx = 1.4
[physics]
Ra = 1.0e4
Pr = 7.0
[walls.left]
velocity = "free-slip"
temperature = 1.0
[walls.right]
temperature = "insulated"
[walls.bottom]
temperature = 0.5
[walls.top]
velocity = "free-slip"
temperature = "insulated"
[initial.temperature]
profile = "uniform"
[time]
end = 0.01
outputs = [0.0, 0.01]
diagnostics_interval = 0.005
"""
    )
    ds = run_projection(scene, 10, progress=False)
    assert ds.T.shape == (2, 10, 14)
    assert float(ds.divergence_rms.max()) < 1e-9 * float(ds.max_speed.max()) * 10
    assert 0.0 <= float(ds.T.min()) and float(ds.T.max()) <= 1.0 + 1e-9


def test_composition_is_computed():
    # Composition is no longer refused (tests/verification/test_projection_composition.py).
    scene = load_scene("heavy_layer", ["time.end=0.002", "time.outputs=[0.0, 0.002]"])
    ds = run_projection(scene, 16, progress=False)
    assert ds.C.shape == (2, 16, 16) and "composition_spread_area" in ds


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"cfl": 0.0}, "cfl"),
        ({"cfl": "big"}, "cfl"),
        ({"scheme": "rk4"}, "scheme"),
        ({"dt_max": -1.0}, "dt_max"),
        ({"dt_growth": 5.0}, "dt_growth"),
        ({"bogus": 1}, "bogus"),
    ],
)
def test_bad_options_name_the_option(options, match):
    with pytest.raises(ProjectionOptionError, match=match):
        ProjectionSolver(grid_problem(load_scene("hot_blob"), 8), options)


def test_bad_scene_override_is_a_scene_error():
    with pytest.raises(SceneError):
        load_scene("hot_blob", ["physics.Pr=-1"])


# --------------------------------------------------------------------------- solver parts


def _dense_second_difference(axis) -> np.ndarray:
    """The 1-D operator an _Axis diagonalises, as a dense matrix (ghosts folded in)."""
    n = axis.eigenvalues.size
    D = (np.diag(np.full(n - 1, 1.0), -1) + np.diag(np.full(n - 1, 1.0), 1)) - 2.0 * np.eye(n)
    D[0, 0] += axis.lo_ghost
    D[-1, -1] += axis.hi_ghost
    return D / axis.h**2


def _dense_laplacian(x_axis, y_axis) -> np.ndarray:
    nx, ny = x_axis.eigenvalues.size, y_axis.eigenvalues.size
    return np.kron(np.eye(ny), _dense_second_difference(x_axis)) + np.kron(
        _dense_second_difference(y_axis), np.eye(nx)
    )


AXES = {
    "DD": lambda n, h: separable.cell_axis(n, h, True, True),
    "NN": lambda n, h: separable.cell_axis(n, h, False, False),
    "DN": lambda n, h: separable.cell_axis(n, h, True, False),
    "ND": lambda n, h: separable.cell_axis(n, h, False, True),
    "face": lambda n, h: separable.face_axis(n + 1, h),
}


@pytest.mark.parametrize("x_kind", sorted(AXES))
@pytest.mark.parametrize("y_kind", ["DD", "ND", "face"])
@pytest.mark.parametrize(
    ("method", "transform_axis"), [("tridiagonal", 1), ("tridiagonal", 0), ("transform", 1)]
)
def test_separable_helmholtz_solves_the_discrete_system(
    x_kind, y_kind, method, transform_axis, rng
):
    """(I - c L) x = r to round-off for every boundary pair and both sweep directions.

    Measured residuals 1e-15 relative (2026-12-14); bound 1e-12. The strided view is
    how the solver passes its padded fields.
    """
    nx, ny, hx, hy = 9, 7, 1.0 / 9, 1.4 / 7
    x_axis, y_axis = AXES[x_kind](nx, hx), AXES[y_kind](ny, hy)
    solver = separable.SeparableSolver(x_axis, y_axis, method, transform_axis)
    L = _dense_laplacian(x_axis, y_axis)
    for c in (3e-3, 0.2, 3e-3):  # a repeated c reuses the cached factors
        padded = np.zeros((ny + 2, nx + 2))
        rhs = rng.standard_normal((ny, nx))
        padded[1:-1, 1:-1] = rhs
        x = solver.helmholtz(padded[1:-1, 1:-1], c)
        residual = (np.eye(nx * ny) - c * L) @ x.ravel() - rhs.ravel()
        assert np.max(np.abs(residual)) < 1e-12 * np.max(np.abs(rhs))
        assert np.shares_memory(x, padded)  # solved in place
        assert np.all(padded[0] == 0.0) and np.all(padded[:, 0] == 0.0)


@pytest.mark.parametrize("method", ["tridiagonal", "transform"])
def test_pure_neumann_poisson_solves_compatible_data_with_zero_mean(method, rng):
    """L x = r for mean-free r (as div u* is: the walls carry no flux), mean(x) = 0.

    Measured 1e-14 relative (2026-12-14); bound 1e-10.
    """
    nx, ny = 10, 6
    x_axis = separable.cell_axis(nx, 1.0 / nx, False, False)
    y_axis = separable.cell_axis(ny, 0.6 / ny, False, False)
    solver = separable.SeparableSolver(x_axis, y_axis, method)
    rhs = rng.standard_normal((ny, nx))
    rhs -= rhs.mean()
    x = solver.poisson(rhs.copy())
    residual = _dense_laplacian(x_axis, y_axis) @ x.ravel() - rhs.ravel()
    scale = np.max(np.abs(rhs))
    assert np.max(np.abs(residual)) < 1e-10 * scale
    assert abs(x.mean()) < 1e-12 * np.max(np.abs(x))


def test_adams_bashforth_weights():
    """Constant steps give the textbook weights; the first steps use the history there is."""
    np.testing.assert_allclose(projection.adams_bashforth_weights(0.1, [], 2), [1, 0, 0])
    np.testing.assert_allclose(
        projection.adams_bashforth_weights(0.1, [0.1], 2), [1.5, -0.5, 0], rtol=1e-14
    )
    np.testing.assert_allclose(
        projection.adams_bashforth_weights(0.1, [0.1, 0.1], 3),
        np.array([23.0, -16.0, 5.0]) / 12.0,
        rtol=1e-14,
    )
    # Variable step AB2: 1 + r/2 and -r/2 with r = dt / dt_previous.
    np.testing.assert_allclose(
        projection.adams_bashforth_weights(0.2, [0.1], 2), [2.0, -1.0, 0], rtol=1e-14
    )


def test_fused_diagnostics_equal_the_shared_definitions():
    """ProjectionSolver.diagnostics (one pass over the faces) against reference.grid's
    grid_diagnostics of the cell-centred state, on a state with flow in it, mixed walls.
    Measured agreement 1e-16 relative (2026-12-14); bound 1e-12."""
    scene = load_scene(
        "hot_blob", ['walls.left.velocity="free-slip"', 'walls.top.temperature="insulated"']
    )
    solver = ProjectionSolver(grid_problem(scene, (12, 10)))
    solver.advance_to(0.002)
    u, v = solver.cell_velocity()
    expected = grid_diagnostics(solver.problem, u, v, solver.T)
    expected["divergence_rms"] = float(np.sqrt(np.mean(solver.divergence() ** 2)))
    got = solver.diagnostics()
    assert set(got) == set(expected)
    assert expected["max_speed"] > 1.0
    # The divergence is round-off (about 6e-14 here): compared on the scale of u / h.
    divergence_scale = expected["max_speed"] / solver.hx
    assert got.pop("divergence_rms") == pytest.approx(
        expected.pop("divergence_rms"), abs=1e-12 * divergence_scale
    )
    for name, value in expected.items():
        assert got[name] == pytest.approx(value, rel=1e-12), name
