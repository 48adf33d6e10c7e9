"""FiPy against the MAC projection reference on hot_blob: two independent grid methods agree.

Measured 2026-12-14, T at t = 0.005, the coarse grid's cell centres, the fine
field by bicubic spline:
- FiPy 200 vs projection 200: RMS 2.42e-5 (bound 1.5 x: 3.6e-5);
- FiPy 50, 100, 200 vs projection 400: 2.38e-3, 5.58e-4, 1.03e-4 (orders 2.09,
  2.43; bound: both orders >= 1.8).
Measured again 2026-12-18 with FiPy's balanced-force coupling: 3.04e-5 (2.99e-5 with the
code before it on that date); 2.37e-3, 5.58e-4, 1.04e-4 (orders 2.09, 2.42).
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from scipy.interpolate import RectBivariateSpline

from mps.scene import load_scene
from reference.fipy_solver import run_fipy
from reference.projection import run_projection


def _rms_T(coarse: xr.Dataset, fine: xr.Dataset, t: float = 0.005) -> float:
    spline = RectBivariateSpline(
        fine.y.values, fine.x.values, fine.T.sel(time=t).values, kx=3, ky=3
    )
    diff = coarse.T.sel(time=t).values - spline(coarse.y.values, coarse.x.values)
    return float(np.sqrt(np.mean(diff**2)))


@pytest.mark.slow
def test_fipy_agrees_with_projection_and_converges_toward_it():
    scene = load_scene("hot_blob")
    fipy = {n: run_fipy(scene, n, progress=False) for n in (50, 100, 200)}
    projection_200 = run_projection(scene, 200, progress=False)
    projection_400 = run_projection(scene, 400, progress=False)
    same_grid = _rms_T(fipy[200], projection_200)
    errors = [_rms_T(fipy[n], projection_400) for n in (50, 100, 200)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    print(f"FiPy vs projection at 200: {same_grid:.3e}; vs projection 400: {errors}, {orders}")
    assert same_grid < 3.6e-5
    assert np.all(orders >= 1.8)
