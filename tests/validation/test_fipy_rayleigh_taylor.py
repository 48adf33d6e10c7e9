"""The van Keken et al. (1997) Rayleigh-Taylor benchmark, case 1a (built-in scene
`rayleigh_taylor`), with the FiPy reference.

Published (../shared/REFERENCE_VALUES.md section 4, as quoted by Underworld's benchmark
notebook): first vrms maximum 0.0031 at t = 208.99; the codes of the paper agree to about
1-2 % on these, so 2 % in value and in time is the tolerance (the published spread between
codes, not a fit to this solver), as in test_rayleigh_taylor.py for the projection solver.
"""

import numpy as np
import pytest

from mps.scene import load_scene
from reference.fipy_solver import run_fipy
from reference.projection import run_projection
from tests.validation.test_rayleigh_taylor import (
    PUBLISHED_PEAK,
    PUBLISHED_SPREAD,
    PUBLISHED_TIME,
    first_peak,
)


def _scene(end: float):
    return load_scene("rayleigh_taylor", [f"time.end={end}", f"time.outputs=[0.0, {end}]"])


def test_fipy_64_reproduces_the_published_first_peak():
    # Measured 2026-12-18: 0.0031261 at t = 207.40 on 58 x 64 cells (+0.8 %, -0.8 %), in
    # 32 s (load 2 on 2 cores; 65 s at load 3-4); the projection solver: 0.0031221 at
    # t = 207.20. Before the balanced-force coupling FiPy gave 0.0037431 at t = 185.29
    # already at 32 cells per unit.
    value, time = first_peak(run_fipy(_scene(400.0), 64, progress=False))
    assert value == pytest.approx(PUBLISHED_PEAK, rel=PUBLISHED_SPREAD)
    assert time == pytest.approx(PUBLISHED_TIME, rel=PUBLISHED_SPREAD)


def test_fipy_early_growth_matches_the_projection_solver_at_32():
    # vrms at t = 20, FiPy against the projection solver, measured 2026-12-18: 2.52763e-4
    # against 2.52822e-4 at 32 cells per unit (-0.023 %), 2.22420e-4 against 2.22401e-4 at
    # 64 (+0.009 %). Bound 0.1 %: four times the larger difference. Before the
    # balanced-force coupling FiPy gave 8.84e-4 at 32 (3.5 times the projection's).
    scene = _scene(20.0)
    fipy, projection = (run(scene, 32, progress=False) for run in (run_fipy, run_projection))
    np.testing.assert_array_equal(fipy.t_diag.values, projection.t_diag.values)
    assert float(fipy.vrms[-1]) == pytest.approx(float(projection.vrms[-1]), rel=1e-3)
