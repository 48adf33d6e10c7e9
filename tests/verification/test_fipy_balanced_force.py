"""The FiPy reference's pressure-velocity coupling with a sharp compositional buoyancy.

Measured 2026-12-18 on the built-in rayleigh_taylor scene (Pr Ra B = -1, steps of 0.5,
about 2000 times a cell's viscous time Pr / dy^2 at 64 cells per unit).
"""

from __future__ import annotations

import numpy as np

from mps.scene import load_scene
from reference.fipy_solver import run_fipy
from reference.fipy_solver.options import resolve_options
from reference.fipy_solver.solver import FipyBoussinesq
from reference.grid import grid_problem

FLAT_LAYER = ["composition.0.region.amplitude=0.0", "time.end=20.0", "time.outputs=[0.0, 20.0]"]


def test_a_flat_light_layer_stays_at_rest():
    """A flat sharp C step at y = 0.2 (no perturbation) has a hydrostatic pressure only.

    Measured max speed over 45 steps to t = 20 at 32 cells per unit: 6.2e-16 (1.8e-16 at
    16). With the cell value of the buoyancy in the momentum equation (before the
    balanced-force form) the Pr Ra |B| / 4 left beside the step drove 6.0e-3 (9.9e-3 at
    16). Bound 1e-12: round-off, far below either.
    """
    ds = run_fipy(load_scene("rayleigh_taylor", FLAT_LAYER), 32, progress=False)
    assert float(ds.max_speed.max()) < 1e-12


def test_a_pressure_checkerboard_is_removed_in_one_step():
    """A checkerboard of 1e-3 added to the hydrostatic pressure of the flat layer, dt = 0.5.

    Measured after one step at 32 cells per unit: 2.0e-5 of it is left (2 %), as with the
    plain incremental update (8.0e-5); the Crank-Nicolson diagonal 1/(1/dt + Pr (...)) as
    Rhie-Chow coefficient left -8.8e-4 (88 %, alternating in sign). Bound 10 %.
    """
    scene = load_scene("rayleigh_taylor", FLAT_LAYER)
    solver = FipyBoussinesq(grid_problem(scene, 32), resolve_options(None))
    ny, nx = solver.p.shape
    checkerboard = (-1.0) ** np.add.outer(np.arange(ny), np.arange(nx))
    rest = solver.p.copy()
    solver.p = rest + 1e-3 * checkerboard
    solver.step(0.5)
    left = solver.p - rest
    amplitude = float(np.mean((left - left.mean()) * checkerboard))
    assert abs(amplitude) < 0.1 * 1e-3
