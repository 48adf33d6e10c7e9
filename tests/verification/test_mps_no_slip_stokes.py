"""No-slip walls in the Stokes limit: the Rayleigh-Taylor benchmark's early growth.

van Keken et al. (1997) case 1a (scene rayleigh_taylor) has no-slip top and bottom walls;
with free-slip ones the same layer overturns about twice as fast. The projection solver
gives vrms at t = 50 of 6.2e-4 / 3.7e-4 / 3.2e-4 on 16 / 32 / 64 cells per unit length
(measured 2026-12-17), converging. The MPS best preset at N = 625 (spacing 0.038, finer
than the 16-cell grid's 0.0625) reads 1.43e-3, near the free-slip value (MPS 2.0e-3,
projection 1.85e-3 with free-slip top and bottom): its walls do not hold the fluid.

The cause is the splitting: with the best preset the provisional velocity feels no
pressure, so the projection's grad p has a tangential part at the wall and leaves a slip of
dt |grad p|, which in the Stokes limit (dt Pr / l0^2 = 42 at N = 625, 119 at 2,500) is not
small. It shrinks with the step, slowly: vrms at t = 50 is 1.52e-3 / 1.43e-3 / 1.33e-3 /
1.19e-3 / 0.97e-3 at Courant 0.2 / 0.1 / 0.05 / 0.02 / 0.005. The "stokes" preset's
provisional step feels 0.99 grad p^n (mps.presets), and its walls hold: 4.44e-4 at N = 625
(3.10e-4 at 2,500, against the converged reference's 3.31e-4), measured 2026-12-17. The
bound is the coarser 16-cell grid's value, computed in the test.
"""

from __future__ import annotations

import numpy as np
import pytest

from mps.options import MPSOptions
from mps.run import run_mps
from mps.scene import load_scene

END = 50.0
PARTICLES = 625
COARSE_GRID = 16  # cells per unit length: coarser than the particles, still no-slip


def _vrms_at_end(ds) -> float:
    name = ds.vrms.dims[0]
    return float(np.interp(END, ds[name].values, ds.vrms.values))


def _scene():
    return load_scene("rayleigh_taylor", [f"time.end={END}", f"time.outputs=[0.0, {END}]"])


@pytest.fixture(scope="module")
def coarse_grid_vrms() -> float:
    from comparisons.solvers import run_function

    scene = _scene()
    grid = run_function("projection")(
        scene, (round(COARSE_GRID * scene.Lx), COARSE_GRID), progress=False, options=None
    )
    return _vrms_at_end(grid)


def _mps_vrms(method: str) -> float:
    mps = run_mps(
        _scene(),
        MPSOptions.from_dict({"method": method, "particles": PARTICLES, "arrangement": "hex"}),
        progress=False,
    )
    return _vrms_at_end(mps)


def test_mps_stokes_preset_walls_hold_the_rayleigh_taylor_layer(coarse_grid_vrms):
    measured = _mps_vrms("stokes")
    print(
        f"vrms(t = {END:g}): MPS stokes {measured:.3g}, projection {COARSE_GRID} cells "
        f"{coarse_grid_vrms:.3g}"
    )
    assert measured <= coarse_grid_vrms


@pytest.mark.xfail(
    strict=True,
    reason="measured 2026-12-17: MPS best N = 625 vrms(t = 50) 1.43e-3 against the "
    "projection's 6.2e-4 on 16 cells (3.2e-4 on 64): the non-incremental splitting lets "
    "the no-slip walls slip in the Stokes limit (module docstring); 1.20e-3 with the preset's "
    "trapezoidal positions, Crank-Nicolson viscosity and corrected-normalised Laplacian "
    "(2026-12-18)",
)
def test_mps_best_preset_walls_hold_the_rayleigh_taylor_layer(coarse_grid_vrms):
    measured = _mps_vrms("best")
    print(
        f"vrms(t = {END:g}): MPS best {measured:.3g}, projection {COARSE_GRID} cells "
        f"{coarse_grid_vrms:.3g}"
    )
    assert measured <= coarse_grid_vrms
