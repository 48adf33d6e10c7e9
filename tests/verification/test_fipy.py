"""Verification of the FiPy finite-volume reference (reference/fipy_solver/).

Analytic solutions from ../shared/REFERENCE_VALUES.md section 2; every bound
is the measured value (2026-12-14, this machine) times a stated margin.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mps.scene import load_scene, loads_scene
from reference.fipy_solver import FipyOptionError, resolve_options, run_fipy
from tests.analytic_scenes import scene_text

ROOT = Path(__file__).resolve().parents[2]

CONDUCTION = scene_text("conduction", "time.diagnostics_interval=1.0e-3")

HYDROSTATIC = scene_text(
    "hydrostatic", "walls.right.velocity='free-slip'", "time.diagnostics_interval=1.0e-3"
)


def _decay_rate(n: int) -> tuple[float, float]:
    """Measured decay rate of the sin-sin mode and the max error of T at t = 0.05."""
    ds = run_fipy(loads_scene(CONDUCTION), n, progress=False)
    X, Y = np.meshgrid(ds.x.values, ds.y.values)
    mode = np.sin(np.pi * X) * np.sin(np.pi * Y)
    T0, T1 = ds.T.isel(time=0).values, ds.T.isel(time=-1).values
    rate = -np.log(np.sum(T1 * mode) / np.sum(T0 * mode)) / 0.05
    field_error = float(np.max(np.abs(T1 - T0 * np.exp(-2.0 * np.pi**2 * 0.05))))
    return float(rate), field_error


def test_conduction_decays_at_two_pi_squared_at_second_order():
    """Relative error of the decay rate against 2 pi^2.

    Measured: -3.18e-3 at 16 x 16, -7.71e-4 at 32 x 32 (order 2.04); max field
    error 2.83e-4 at 32. Bounds: 1.5 x the measured values at 32, order >= 1.8.
    """
    exact = 2.0 * np.pi**2
    rate16, _ = _decay_rate(16)
    rate32, field32 = _decay_rate(32)
    err16, err32 = abs(rate16 - exact) / exact, abs(rate32 - exact) / exact
    order = np.log2(err16 / err32)
    print(f"decay rate error {err16:.3e} (16), {err32:.3e} (32), order {order:.2f}")
    assert err32 < 1.5 * 7.71e-4
    assert order > 1.8
    assert field32 < 1.5 * 2.83e-4


def test_hydrostatic_rest_stays_at_rest():
    """theta = y, Ra = 1e5, no-slip and free-slip sides, 100 steps to t = 0.1.

    The cell pressure gradient is exact for a quadratic pressure, so the
    balance holds to round-off: measured max speed 2.1e-13 (16 x 16) and
    8.9e-13 (32 x 32) over the whole run, pressure error 2.5e-11 of a pressure
    of size 5e4 (2026-12-18, balanced-force coupling: 2.2e-13 and 2.9e-11 at 32 x 32).
    Bounds: 1e-10 on speed, 1e-8 on pressure (round-off; a broken
    balance gives speeds of order 1 or more).
    """
    scene = loads_scene(HYDROSTATIC)
    ds = run_fipy(scene, 32, progress=False)
    max_speed = float(ds.max_speed.max())
    y = ds.y.values
    p_exact = scene.Pr * scene.Ra * y**2 / 2.0
    p_error = float(np.max(np.abs(ds.p.isel(time=-1).values - (p_exact - p_exact.mean())[:, None])))
    print(f"max speed {max_speed:.3e}, pressure error {p_error:.3e}")
    assert max_speed < 1e-10
    assert p_error < 1e-8


def _blob_with_heavy_layer():
    text = load_scene("hot_blob").to_toml()
    text += "\n[[composition]]\nregion = { y_max = 0.15 }\nbuoyancy_ratio = 0.5\n"
    return loads_scene(text, overrides=["time.end=0.0025", "time.outputs=[0.0, 0.0025]"])


def test_composition_bounded_conserved_and_less_diffused_by_tvd():
    """The hot blob (max speed ~170) stirs a heavy layer y < 0.15 for 250 steps.

    C is carried by FiPy's terms: fipy.VanLeerConvectionTerm (explicit) by default,
    fipy.UpwindConvectionTerm (implicit) for composition_limiter = "upwind".
    Measured at 32 x 32: max C = 1 exactly, min C = 0 exactly, relative change of
    the integral of C 1.2e-15; mixed area (0.05 < C < 0.95) 0.0879 with the van
    Leer term, 0.1582 with upwind (2026-12-18, balanced-force coupling: drift 8.9e-16,
    the rest unchanged). Bounds: C within [0, 1] to 1e-12 and the
    integral to 1e-12 (round-off), the TVD mixed area at most 0.8 of upwind's.
    """
    scene = _blob_with_heavy_layer()
    ds = run_fipy(scene, 32, progress=False)
    upwind = run_fipy(scene, 32, progress=False, options={"composition_limiter": "upwind"})
    C = ds.C.values
    total = C.sum(axis=(1, 2))
    drift = float(np.max(np.abs(total - total[0])) / total[0])
    spread, spread_upwind = (float(d.composition_spread_area[-1]) for d in (ds, upwind))
    print(
        f"C in [{C.min():.3e}, {C.max():.17g}], drift {drift:.3e}, spread {spread:.4f} "
        f"(upwind {spread_upwind:.4f})"
    )
    assert C.max() <= 1.0 + 1e-12 and C.min() >= -1e-12
    assert float(ds.composition_max.max()) <= 1.0 + 1e-12
    assert drift < 1e-12
    assert 0.0 < spread < 0.8 * spread_upwind
    # The run file layout: C with the other fields, output times hit exactly.
    assert set(ds.data_vars) >= {"u", "v", "p", "T", "C", "dt", "kinetic_energy", "nusselt_top"}
    assert ds.T.dims == ("time", "y", "x") and ds.T.shape == (2, 32, 32)
    np.testing.assert_array_equal(ds.time.values, [0.0, 0.0025])
    assert ds.attrs["solver"] == "fipy"
    assert len(ds.t_diag) == 251 and ds.t_diag.values[-1] == 0.0025


def test_insulated_free_slip_box_conserves_heat():
    """hot_blob with every wall free-slip and insulated: no heat can leave.

    Flux-form advection with zero wall flux and FiPy's zero-flux diffusion keep
    the heat content to round-off: measured relative drift 3.3e-14 at 32 x 32
    over 100 steps (max speed 207). Bound 1e-12. The tangential velocity at the
    walls is free: the wall-row |u| is within 2 % of the next row's.
    """
    walls = [
        f"walls.{wall}.{key}={value}"
        for wall in ("left", "right", "bottom", "top")
        for key, value in (("velocity", '"free-slip"'), ("temperature", '"insulated"'))
    ]
    scene = load_scene(
        "hot_blob", overrides=[*walls, "time.end=0.001", "time.outputs=[0.0, 0.001]"]
    )
    ds = run_fipy(scene, 32, progress=False)
    heat = ds.heat_content.values
    drift = float(np.max(np.abs(heat - heat[0])) / heat[0])
    u = ds.u.isel(time=-1).values
    print(f"heat drift {drift:.3e}, max speed {float(ds.max_speed.max()):.1f}")
    assert drift < 1e-12
    assert not any(name.startswith("nusselt") for name in ds.data_vars)
    assert np.abs(u[0]).max() > 0.9 * np.abs(u[1]).max() > 0.0


@pytest.mark.parametrize(
    "options, message",
    [
        ({"cfl": 0.0}, "cfl = 0.0"),
        ({"cfl": 1.5}, "cfl = 1.5"),
        ({"dt_max": -1.0}, "dt_max = -1.0"),
        (
            {"composition_limiter": "superbee"},
            r"composition_limiter = 'superbee': allowed: van_leer \(fipy.VanLeerConvectionTerm\), "
            r"upwind \(fipy.UpwindConvectionTerm\)",
        ),
        ({"courant": 0.5}, "'courant' = 0.5: unknown"),
    ],
)
def test_bad_options_are_refused_by_name(options, message):
    with pytest.raises(FipyOptionError, match=message):
        resolve_options(options)


def test_fipy_import_ignores_the_callers_command_line():
    """FiPy parses sys.argv on import; a --petsc meant for someone else must not reach it."""
    code = (
        "import sys; from reference.fipy_solver import import_fipy; import_fipy(); "
        "from fipy.solvers import DefaultSolver; "
        "print(DefaultSolver.__module__, sys.argv[1:])"
    )
    env = {k: v for k, v in os.environ.items() if k != "FIPY_SOLVERS"}
    env["PYTHONPATH"] = str(ROOT)
    result = subprocess.run(
        [sys.executable, "-c", code, "--petsc", "--cache"],
        capture_output=True,
        text=True,
        env=env,
        check=True,
        timeout=120,
    )
    assert "fipy.solvers.scipy" in result.stdout
    assert "['--petsc', '--cache']" in result.stdout


@pytest.mark.slow
def test_hot_blob_converges_at_second_order():
    """hot_blob to t = 0.005 at 50, 100, 200: successive RMS differences of T.

    Measured: RMS(T50 - T100) 1.82e-3, RMS(T100 - T200) 4.55e-4 (order 2.0); against
    a 400 x 400 FiPy run the RMS errors are 2.37e-3, 5.56e-4, 1.03e-4 at 50, 100, 200.
    Bound: observed order >= 1.8.
    """
    from scipy.interpolate import RectBivariateSpline

    scene = load_scene("hot_blob")
    runs = {n: run_fipy(scene, n, progress=False) for n in (50, 100, 200)}

    def rms(coarse, fine):
        T_fine = fine.T.isel(time=-1).values
        spline = RectBivariateSpline(fine.y.values, fine.x.values, T_fine, kx=3, ky=3)
        diff = coarse.T.isel(time=-1).values - spline(coarse.y.values, coarse.x.values)
        return float(np.sqrt(np.mean(diff**2)))

    d1, d2 = rms(runs[50], runs[100]), rms(runs[100], runs[200])
    order = np.log2(d1 / d2)
    print(f"RMS differences {d1:.3e}, {d2:.3e}; order {order:.2f}")
    assert order > 1.8
