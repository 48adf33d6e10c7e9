"""The van Keken et al. (1997) Rayleigh-Taylor benchmark, case 1a (built-in scene
`rayleigh_taylor`), with the projection solver.

Published (../shared/REFERENCE_VALUES.md section 4, as quoted by Underworld's benchmark
notebook): first vrms maximum 0.0031 at t = 208.99; the codes of the paper agree to about
1-2 % on these, so 2 % in value and in time is the tolerance (the published spread between
codes, not a fit to this solver).
"""

import numpy as np
import pytest

from mps.scene import load_scene
from reference.projection import run_projection

PUBLISHED_PEAK = 0.0031
PUBLISHED_TIME = 208.99
PUBLISHED_SPREAD = 0.02


def first_peak(ds) -> tuple[float, float]:
    """(value, time) of the first vrms maximum, refined by a parabola through its samples."""
    t, v = ds["t_diag"].values, ds["vrms"].values
    k = int(np.argmax(v))
    a, b, c = v[k - 1], v[k], v[k + 1]
    d = 0.5 * (a - c) / (a - 2.0 * b + c)
    return float(b - 0.25 * (a - c) * d), float(t[k] + d * (t[1] - t[0]))


def first_overturn(overrides: list[str], grid: int):
    scene = load_scene(
        "rayleigh_taylor", ["time.end=400.0", "time.outputs=[0.0, 400.0]", *overrides]
    )
    return run_projection(scene, grid, progress=False)


def test_projection_64_reproduces_the_published_first_peak():
    # Measured 2026-12-17 at the scene's Pr = 1: 0.0031221 at t = 207.20 on 59 x 64 cells
    # (+0.7 %, -0.9 %); at Pr = 1000 it was 0.0031243 at t = 206.82.
    ds = first_overturn([], 64)
    value, time = first_peak(ds)
    assert value == pytest.approx(PUBLISHED_PEAK, rel=PUBLISHED_SPREAD)
    assert time == pytest.approx(PUBLISHED_TIME, rel=PUBLISHED_SPREAD)
    # No energy equation runs (uniform T, insulated walls), and the run file says so.
    assert ds.attrs["energy_equation"].startswith("off")
    np.testing.assert_array_equal(ds["T"].values, 0.0)


def test_the_benchmark_is_infinite_prandtl_at_the_scene_s_pr():
    # Inertia is negligible at the scene's Pr = 1: the first peak moves by less than 0.1 %
    # from Pr = 1 to 10 and 100 (measured at 32 cells per unit with this scene's steps:
    # 0.00328773, 0.00328946, 0.00328967, a spread of 0.06 %).
    peaks = [first_peak(first_overturn([f"physics.Pr={pr}"], 32))[0] for pr in (1.0, 10.0, 100.0)]
    assert max(peaks) / min(peaks) - 1.0 < 1e-3
