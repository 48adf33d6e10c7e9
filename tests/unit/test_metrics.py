"""Metrics on analytic fields, grid matching, and mismatch over time."""

import math

import numpy as np
import pytest

from comparisons.interpolate import interpolation_error, interpolation_floor, lattice_positions
from comparisons.metrics import (
    MetricError,
    composition_spread_area,
    diagnostic,
    energy_metrics_from_fields,
    heavy_fraction_above,
    heavy_mean_height,
    hot_centroid_height,
    plume_top,
    temperature_centroid_height,
)
from comparisons.mismatch import (
    common_times,
    field_mismatch,
    max_difference,
    mismatch_over_time,
    reference_on_grid,
    rms_difference,
)
from mps.io import KIND_FLUID, KIND_WALL, grid_dataset, particle_dataset
from mps.scene import load_scene

HOT_BLOB = load_scene("hot_blob")


def centres(n):
    return (np.arange(n) + 0.5) / n


def hot_blob_grid(n):
    c = centres(n)
    X, Y = np.meshgrid(c, c)
    return c, HOT_BLOB.initial_T(X, Y)


def test_differences():
    a = np.zeros((3, 4))
    b = np.zeros((3, 4))
    b[1, 2] = 2.0
    assert rms_difference(a, b) == pytest.approx(2.0 / math.sqrt(12.0), rel=1e-15)
    assert max_difference(a, b) == 2.0
    with pytest.raises(MetricError, match=r"shapes \(3, 4\) and \(4, 3\)"):
        rms_difference(a, b.T)


@pytest.mark.parametrize("n", [200, 150])
def test_hot_blob_centroid_on_symmetric_grids_is_exact(n):
    # 0.3 n is an integer: the cells are symmetric about y = 0.3, so the
    # centroid is 0.3 up to rounding (measured 0.0 and 5.6e-17).
    c, T = hot_blob_grid(n)
    assert abs(hot_centroid_height(c, c, T) - 0.3) <= 1e-15
    assert abs(temperature_centroid_height(c, c, T) - 0.3) <= 1e-15


@pytest.mark.parametrize(
    ("n", "measured", "measured_weighted"), [(101, 5.43e-4, 2.65e-6), (201, 1.26e-4, 2.25e-7)]
)
def test_hot_blob_centroid_on_offset_grids(n, measured, measured_weighted):
    # Cells not symmetric about 0.3: the threshold region is quantised by the
    # cells. Measured |error| 5.43e-4 (n = 101), 1.26e-4 (201) on 2026-12-14;
    # T-weighted variant 2.65e-6, 2.25e-7 (a smooth integrand). Bound: 1.5x measured.
    c, T = hot_blob_grid(n)
    assert abs(hot_centroid_height(c, c, T) - 0.3) <= 1.5 * measured
    assert abs(temperature_centroid_height(c, c, T) - 0.3) <= 1.5 * measured_weighted


def test_hot_blob_centroid_of_particles():
    # A lattice of 2500 is symmetric about 0.3 (rows at 0.01 + 0.02 k): exact.
    p = lattice_positions(2500)
    T = HOT_BLOB.initial_T(p[:, 0], p[:, 1])
    assert abs(hot_centroid_height(p[:, 0], p[:, 1], T) - 0.3) <= 1e-15
    # Area weights are normalised away when equal.
    weighted = hot_centroid_height(p[:, 0], p[:, 1], T, weights=np.full(2500, 4e-4))
    assert weighted == pytest.approx(0.3, abs=1e-15)
    assert math.isnan(hot_centroid_height(p[:, 0], p[:, 1], np.zeros(2500)))


def test_plume_top_of_the_initial_hot_blob():
    # T = 0.5 where the cosine ramp is half way: r = 0.2, so the top is y = 0.5.
    # Grid 200: the nearest columns are 0.0025 off centre, so the crossing is at
    # 0.3 + sqrt(0.2^2 - 0.0025^2) = 0.5 - 1.5625e-5 (measured -1.554e-5);
    # the linear refinement along the column adds < 1e-6.
    c, T = hot_blob_grid(200)
    assert plume_top(c, c, T) == pytest.approx(0.5 - 1.5625e-5, abs=1e-6)
    # Grid 137 (no column at x = 0.5): within the same geometric offset plus 1e-6.
    c, T = hot_blob_grid(137)
    offset = np.min(np.abs(c - 0.5))
    assert plume_top(c, c, T) == pytest.approx(0.3 + math.sqrt(0.04 - offset**2), abs=1e-6)


def test_plume_top_of_particles_is_within_one_spacing():
    p = lattice_positions(2500)
    T = HOT_BLOB.initial_T(p[:, 0], p[:, 1])
    top = plume_top(p[:, 0], p[:, 1], T)
    # The highest lattice row with T >= 0.5: measured 0.49 (l0 = 0.02).
    assert 0.5 - 0.02 <= top <= 0.5


def test_plume_top_at_the_lid_and_nowhere():
    c = centres(10)
    T = np.zeros((10, 10))
    T[-1, 3] = 1.0
    assert plume_top(c, c, T) == c[-1]
    assert math.isnan(plume_top(c, c, np.zeros((10, 10))))


def test_composition_metrics_of_a_heavy_layer():
    c = centres(100)
    X, Y = np.meshgrid(c, c)
    C = np.where(Y < 0.1, 1.0, 0.0)  # rows 0..9
    assert heavy_fraction_above(c, C, 0.1) == 0.0
    assert heavy_fraction_above(c, C, 0.05) == pytest.approx(0.5, abs=1e-15)
    assert heavy_mean_height(c, C) == pytest.approx(0.05, abs=1e-15)
    # Particles: same answers from the flattened cells.
    assert heavy_mean_height(Y.ravel(), C.ravel()) == pytest.approx(0.05, abs=1e-15)
    # Spread area of C = x: cells with 0.05 < x < 0.95 are columns 5..94 -> 0.9.
    assert composition_spread_area(X, c, c) == pytest.approx(0.9, abs=1e-12)
    assert composition_spread_area(C, c, c) == 0.0


def test_reference_on_grid_block_average_and_bilinear():
    fine = centres(120)
    FX, FY = np.meshgrid(fine, fine)
    field = 0.2 + 3.0 * FX - 2.0 * FY  # linear: both restrictions are exact
    coarse = centres(40)
    CX, CY = np.meshgrid(coarse, coarse)
    exact = 0.2 + 3.0 * CX - 2.0 * CY
    values, how = reference_on_grid(field, fine, fine, coarse, coarse)
    assert how == "block average 3 x 3"
    np.testing.assert_allclose(values, exact, atol=1e-13)
    odd = centres(70)
    OX, OY = np.meshgrid(odd, odd)
    values, how = reference_on_grid(field, fine, fine, odd, odd)
    assert how == "bilinear"
    np.testing.assert_allclose(values, 0.2 + 3.0 * OX - 2.0 * OY, atol=1e-13)
    assert reference_on_grid(field, fine, fine, fine, fine)[1] == "same grid"


def _grid_run(n, T_of, times=(0.0, 0.0025), u=0.0, v=0.0):
    c = centres(n)
    X, Y = np.meshgrid(c, c)
    T = np.stack([T_of(X, Y)] * len(times))
    return grid_dataset(
        scene=HOT_BLOB,
        solver="projection",
        options={"grid": n},
        times=np.array(times),
        x=c,
        y=c,
        fields={"T": T, "u": np.full(T.shape, u), "v": np.full(T.shape, v)},
        t_diag=np.array([0.0, 1.0]),
        diagnostics={"kinetic_energy": np.array([0.0, 2.0])},
    )


def test_field_mismatch_against_a_reference():
    import xarray as xr

    ref = _grid_run(100, HOT_BLOB.initial_T, u=3.0, v=4.0)
    c = centres(50)
    X, Y = np.meshgrid(c, c)
    coarse_ref, _ = reference_on_grid(ref["T"].values[1], ref.x.values, ref.y.values, c, c)
    run_T = xr.DataArray(coarse_ref + 0.01, dims=("y", "x"), coords={"y": c, "x": c})
    run_speed = xr.DataArray(np.full((50, 50), 5.5), dims=("y", "x"), coords={"y": c, "x": c})
    out = field_mismatch(run_T, ref, 0.0025, run_grid_speed=run_speed)
    assert out["comparison"] == "block average 2 x 2"
    assert out["rms_T"] == pytest.approx(0.01, rel=1e-10)
    assert out["max_T"] == pytest.approx(0.01, rel=1e-10)
    assert out["rms_speed"] == pytest.approx(0.5, rel=1e-14)
    with pytest.raises(ValueError, match="not an output time"):
        field_mismatch(run_T, ref, 0.001)


def test_energy_metrics_and_diagnostics():
    ref = _grid_run(20, HOT_BLOB.initial_T, u=1.0, v=0.0)
    out = energy_metrics_from_fields(ref, 0.0)
    assert out == pytest.approx({"kinetic_energy": 0.5, "vrms": 1.0, "max_speed": 1.0}, rel=1e-14)
    assert diagnostic(ref, "kinetic_energy").values.tolist() == [0.0, 2.0]
    with pytest.raises(MetricError, match="diagnostic = 'nusselt_top'.*available: kinetic_energy"):
        diagnostic(ref, "nusselt_top")


def _lattice_particle_run(n, T_of):
    fluid = lattice_positions(n)
    walls = np.array([[0.0, 0.0], [1.0, 1.0]])
    points = np.vstack((fluid, walls))
    kind = np.r_[np.full(n, KIND_FLUID), np.full(2, KIND_WALL)]
    times = np.array([0.0, 0.0025, 0.004])
    T = np.r_[T_of(fluid[:, 0], fluid[:, 1]), [5.0, 5.0]]
    m = points.shape[0]
    return particle_dataset(
        scene=HOT_BLOB,
        solver="mps",
        options={},
        times=times,
        fields={
            "x": np.vstack([points[:, 0]] * 3),
            "y": np.vstack([points[:, 1]] * 3),
            "u": np.zeros((3, m)),
            "v": np.zeros((3, m)),
            "T": np.vstack([T] * 3),
        },
        kind=kind,
        t_diag=times,
        diagnostics={"kinetic_energy": np.zeros(3)},
        extra_attrs={"l0": 1.0 / math.sqrt(n)},
    )


def test_mismatch_over_time_equals_the_interpolation_error_for_an_exact_field():
    # Particles carry the exact hot_blob and the reference is the exact field on
    # its grid: the mismatch is then exactly the method's own error.
    particles = _lattice_particle_run(625, HOT_BLOB.initial_T)
    reference = _grid_run(40, HOT_BLOB.initial_T)
    np.testing.assert_array_equal(common_times(particles, reference), [0.0, 0.0025])
    out = mismatch_over_time(particles, reference, "shepard-mps")
    own = interpolation_error("shepard-mps", 625, "hot_blob", "lattice", 40)
    np.testing.assert_allclose(out["rms_T"].values, own["rms"], rtol=1e-12)
    np.testing.assert_allclose(out["max_T"].values, own["max"], rtol=1e-12)
    np.testing.assert_array_equal(out["rms_speed"].values, 0.0)
    assert out.attrs["comparison"] == "same grid"
    # The floor is the largest error over targets shifted off the lattice and the cell
    # centres themselves, so an exact field's mismatch is never resolved above it.
    assert out.attrs["interpolation_floor_rms"] == interpolation_floor(
        "shepard-mps", 625, "hot_blob", grid_n=40
    )
    assert out.attrs["interpolation_floor_rms"] >= own["rms"]
    assert not out["rms_T_resolved"].values.any()
    # On a coarser comparison grid the reference is block-averaged.
    coarse = mismatch_over_time(particles, reference, "linear", grid_n=20)
    assert coarse.attrs["comparison"] == "block average 2 x 2"
    assert coarse.attrs["grid"] == "20 x 20"


# --------------------------------------------------------------------------- particle wall Nu

BENARD = load_scene("benard")


def _near_wall_field(x, y):
    """T = 1 - g(x) y + c(x) y^2 near the bottom wall (T_w = 1): wall mean of -dT/dy = 4.5."""
    g = 4.5 + 3.0 * np.cos(np.pi * x) + 1.0 * np.cos(2.0 * np.pi * x)
    c = 2.0 + 1.5 * np.cos(np.pi * x)
    return 1.0 - g * y + c * y * y


def _uneven_particles(rng, n_side=50):
    """Particles of a 1/n_side lattice, crowded toward x = 0 near the bottom (x -> x^1.5)
    and jittered by 0.2 l0: the uneven spacing of a shifted run near a wall."""
    l0 = 1.0 / n_side
    c = (np.arange(n_side) + 0.5) * l0
    x, y = (a.ravel() for a in np.meshgrid(c, c))
    x = x**1.5
    x = np.clip(x + rng.uniform(-0.2, 0.2, x.size) * l0, 1e-6, 1.0 - 1e-6)
    y = np.clip(y + rng.uniform(-0.2, 0.2, y.size) * l0, 1e-6, 1.0 - 1e-6)
    return x, y, l0


def test_wall_nusselt_fit_recovers_the_wall_mean_on_uneven_particles(rng):
    from mps.wall_flux import wall_nusselt_fit

    x, y, l0 = _uneven_particles(rng)
    T = _near_wall_field(x, y)
    # exact: the field lies in the fit's space once it has the modes k = 0, 1, 2
    assert wall_nusselt_fit(x, y, T, BENARD, "bottom", l0) == pytest.approx(4.5, abs=1e-10)
    # one fit over the wall weights each part of it by its particles: biased by 5 %
    one_fit = wall_nusselt_fit(x, y, T, BENARD, "bottom", l0, modes=0)
    assert abs(one_fit - 4.5) > 0.1  # measured 4.729 (the rng fixture's seed)


def test_wall_nusselt_fit_other_walls_and_signs(rng):
    from mps.wall_flux import wall_nusselt_fit

    x, y, l0 = _uneven_particles(rng)
    # conduction T = 1 - y: heat enters at the bottom (+1) and leaves at the top (-1)
    T = 1.0 - y
    assert wall_nusselt_fit(x, y, T, BENARD, "bottom", l0) == pytest.approx(1.0, abs=1e-10)
    assert wall_nusselt_fit(x, y, T, BENARD, "top", l0) == pytest.approx(-1.0, abs=1e-10)


def test_wall_nusselt_fit_bad_input(rng):
    from mps.wall_flux import WallFitError, wall_nusselt_fit

    x, y, l0 = _uneven_particles(rng)
    with pytest.raises(WallFitError, match=r"wall = 'left': not a fixed-temperature wall; allowed"):
        wall_nusselt_fit(x, y, 1.0 - y, BENARD, "left", l0)
    with pytest.raises(WallFitError, match="particles within 2 l0 of the bottom wall for"):
        wall_nusselt_fit(x, y, 1.0 - y, BENARD, "bottom", l0, modes=60)
