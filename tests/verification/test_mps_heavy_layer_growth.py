"""The heavy layer's convective instability grows in MPS as on the grid.

heavy_layer (seed 3.2: free-slip box, hot bottom, a heavy non-diffusing layer in
y < 0.1, uniform T = 0 with a smooth 1e-3 perturbation at t = 0) is the composition
scene whose first kinetic-energy maximum the report compares. Before that maximum the
kinetic energy grows about fifty-fold from t = 0.06 to 0.08; its rate there,
sigma = ln(KE(0.08) / KE(0.06)) / 0.02, is the instability's and is what sets the
time of the overturn. Measured 2026-12-18 (best preset; the projection solver with
its composition transport):

    run                                         sigma
    projection 64 x 64 / 128 x 128              199.2 / 194.6   (FiPy 199 / 194)
    MPS best, jittered lattice, N = 2,500       200.4
    MPS best, lattice, N = 2,500 / 10,000       202.9 / 200
    MPS best, jittered lattice, N = 10,000      198
    MPS best, arrangement (a), N = 10,000       129             (see below)
    (the 10,000-particle values from kinetic energies printed to two digits)

From the shipped relaxed arrangement (a) at N = 10,000 the same method starts with a
two-roll flow (v on cos(2 pi x) sin(pi y) 7.1e-2 at t = 0.02, 1.2e-3 from the lattice)
that grows by about 3.5x per 0.02 and holds back the one-roll mode: its first maximum
comes at t = 0.235 (FiPy 0.118). That is the start's, not the method's, so the report's
heavy-layer study also runs the best preset from the jittered lattice; it is not tested
here (a 10,000-particle run is a minute).

Bound: within 5 % of the projection solver at 128 x 128 (the linear-growth target of the
onset tests), over the grid's own change of 2.3 % from 64 to 128 and the measured +3.0 %.
"""

from __future__ import annotations

import math

import numpy as np

from mps.options import MPSOptions
from mps.run import run_mps
from mps.scene import load_scene
from reference.projection import run_projection

START, END = 0.06, 0.08
BOUND = 0.05


def _scene():
    return load_scene("heavy_layer", [f"time.end={END}", f"time.outputs=[0.0, {START}, {END}]"])


def _growth_rate(ds) -> float:
    t = ds["t_diag"].values
    ke = ds["kinetic_energy"].values
    start, end = (int(np.argmin(np.abs(t - time))) for time in (START, END))
    return math.log(ke[end] / ke[start]) / (t[end] - t[start])


def test_best_preset_heavy_layer_growth_rate_is_the_grids():
    grid = _growth_rate(run_projection(_scene(), 128, progress=False))
    options = MPSOptions.from_dict({"method": "best", "particles": 2500, "arrangement": "jitter"})
    particles = _growth_rate(run_mps(_scene(), options, progress=False))
    print(f"growth rate of KE over t = {START}-{END}: MPS {particles:.1f}, grid {grid:.1f}")
    assert abs(particles / grid - 1.0) < BOUND
