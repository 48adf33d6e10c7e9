"""The projection solver converges at second order on hot_blob; the converged-reference tools.

The fast test runs the ladder 32, 64, 128 through `make_converged_reference`
itself, so the Richardson machinery that builds the 200/400/800 reference is
exercised on every run. Numbers measured on 2026-12-14.
"""

from __future__ import annotations

import numpy as np
import pytest

from mps.io import read_run, write_run
from mps.scene import load_scene
from reference.converged import (
    ConvergedReferenceError,
    error_against_reference,
    interpolation_matrix,
    load_converged_reference,
    make_converged_reference,
    restrict,
)
from reference.projection import run_projection


def test_hot_blob_converges_at_second_order(tmp_path):
    """Observed order of T from the levels 32, 64, 128 (differences on the 32 grid).

    Measured: order 2.10 at t = 0.0025 and 2.04 at t = 0.005; Richardson
    estimate of the rms error of the 128 level 3.4e-4 and 3.5e-4.
    Bounds: order in [1.8, 2.4]; error estimate < 1.5 x measured.
    """
    path = make_converged_reference(tmp_path / "ref.nc", levels=(32, 64, 128), progress=False)
    ref = load_converged_reference(path)
    assert ref.T.shape == (3, 32, 32)
    orders = ref.T_observed_order.sel(time=[0.0025, 0.005]).values
    assert np.all((orders >= 1.8) & (orders <= 2.4)), orders
    errors = ref.T_error_rms.sel(time=[0.0025, 0.005]).values
    assert np.all(errors < 1.5 * np.array([3.4e-4, 3.5e-4])), errors
    # The extrapolated field is closer to the finest level than the coarse levels are.
    t = 0.005
    finest = ref.T_levels.sel(level=128, time=t).values
    richardson = ref.T_richardson.sel(time=t).values
    coarsest = ref.T_levels.sel(level=32, time=t).values
    assert np.sqrt(np.mean((richardson - finest) ** 2)) < 0.2 * np.sqrt(
        np.mean((coarsest - finest) ** 2)
    )
    # A run at a level of the ladder has, against the reference, the error the ladder saw.
    run64 = run_projection(load_scene("hot_blob"), 64, progress=False)
    err = error_against_reference(run64, ref, t)
    measured = float(ref.T_level_difference_rms.sel(time=t).values[1])
    assert err["rms"] == pytest.approx(measured, rel=1e-6)


def test_interpolation_is_exact_for_cubics():
    fine = (np.arange(40) + 0.5) / 40
    coarse = (np.arange(10) + 0.5) / 10
    R = interpolation_matrix(fine, coarse)
    cubic = lambda x: 1.0 - 2.0 * x + 3.0 * x**2 - 4.0 * x**3
    np.testing.assert_allclose(R @ cubic(fine), cubic(coarse), atol=1e-13)
    field = cubic(fine)[:, None] * cubic(fine)[None, :]
    np.testing.assert_allclose(
        restrict(field, fine, fine, coarse, coarse),
        np.outer(cubic(coarse), cubic(coarse)),
        atol=1e-12,
    )


def test_block_mean_restriction_averages_blocks():
    fine = (np.arange(8) + 0.5) / 8
    coarse = (np.arange(4) + 0.5) / 4
    field = np.arange(64.0).reshape(8, 8)
    out = restrict(field, fine, fine, coarse, coarse, "block_mean")
    assert out[0, 0] == pytest.approx(np.mean(field[:2, :2]))
    with pytest.raises(ConvergedReferenceError, match="block"):
        restrict(field, fine, fine, (np.arange(3) + 0.5) / 3, coarse, "block_mean")


def test_bad_levels_and_files_are_refused(tmp_path):
    with pytest.raises(ConvergedReferenceError, match="levels"):
        make_converged_reference(tmp_path / "x.nc", levels=(50, 100, 300), progress=False)
    with pytest.raises(ConvergedReferenceError, match="restriction"):
        make_converged_reference(tmp_path / "x.nc", levels=(8, 16, 32), restriction="spline")
    scene = load_scene("hot_blob", ["time.end=1e-4", "time.outputs=[0.0, 1e-4]"])
    plain = write_run(run_projection(scene, 8, progress=False), tmp_path / "plain.nc")
    assert read_run(plain).attrs["solver"] == "projection"
    with pytest.raises(ConvergedReferenceError, match="not a grid-converged reference"):
        load_converged_reference(plain)


@pytest.mark.slow
def test_hot_blob_converges_at_second_order_on_finer_grids(tmp_path):
    """Levels 100, 200, 400 (the fast test's ladder, finer).

    Measured 2026-12-14 (default cfl 0.6): order 2.16 at t = 0.0025 and 2.11 at
    t = 0.005; Richardson rms error of the 400 level 3.09e-5 (with cfl 0.5: 2.06,
    2.05 and 3.37e-5). Bounds: order in [1.8, 2.3]; error < 1.5 x measured.
    """
    path = make_converged_reference(tmp_path / "ref.nc", levels=(100, 200, 400), progress=False)
    ref = load_converged_reference(path)
    orders = ref.T_observed_order.sel(time=[0.0025, 0.005]).values
    assert np.all((orders >= 1.8) & (orders <= 2.3)), orders
    assert float(ref.T_error_rms.sel(time=0.005)) < 1.5 * 3.09e-5
