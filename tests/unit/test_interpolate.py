"""Particle-to-grid interpolation: exactness, own-error convergence, run files."""

import math

import numpy as np
import pytest

from comparisons.interpolate import (
    FLOOR_SHIFTS,
    METHODS,
    InterpolationError,
    interpolate,
    interpolate_with_fill_count,
    interpolation_error,
    interpolation_error_table,
    interpolation_floor,
    jittered_positions,
    lattice_positions,
    particle_run_to_grid,
    particle_spacing,
)
from mps.io import KIND_FLUID, KIND_WALL, particle_dataset
from mps.scene import load_scene

GRID = (np.arange(50) + 0.5) / 50


def _random_particles(rng, n=900):
    # Disordered positions: exactness must not rely on a lattice.
    return rng.uniform(0.0, 1.0, n), rng.uniform(0.0, 1.0, n)


@pytest.mark.parametrize("method", ["shepard-mps", "sph-wendland"])
def test_shepard_methods_reproduce_a_constant(method, rng):
    x, y = _random_particles(rng)
    out = interpolate(x, y, np.full(x.size, 0.37), GRID, GRID, method, l0=1.0 / 30.0)
    # Shepard normalisation: sum w c / sum w = c up to rounding (measured 2.2e-16
    # shepard-mps, 2.8e-16 sph-wendland on 2026-12-14; bound a few ulp).
    assert out.shape == (GRID.size, GRID.size)
    assert np.max(np.abs(out - 0.37)) <= 1e-15


def test_shepard_mps_takes_the_value_of_a_coincident_particle():
    x, y = lattice_positions(100).T  # centres (k + 0.5) / 10
    values = np.arange(100.0)
    grid = (np.arange(10) + 0.5) / 10  # every grid point sits on a particle
    out = interpolate(x, y, values, grid, grid, "shepard-mps", l0=0.1)
    np.testing.assert_array_equal(out.ravel(), values)


def test_linear_reproduces_a_linear_field_inside_the_hull(rng):
    x, y = _random_particles(rng)
    f = lambda x, y: 0.3 + 2.0 * x - 1.5 * y  # noqa: E731
    out, n_filled = interpolate_with_fill_count(x, y, f(x, y), GRID, GRID, "linear", l0=1 / 30)
    from scipy.spatial import Delaunay

    gx, gy = np.meshgrid(GRID, GRID)
    inside = Delaunay(np.column_stack((x, y))).find_simplex(
        np.column_stack((gx.ravel(), gy.ravel()))
    )
    inside = (inside >= 0).reshape(gx.shape)
    # Barycentric weights of a linear field are exact up to rounding (measured 4.4e-16).
    assert np.max(np.abs(out[inside] - f(gx, gy)[inside])) <= 1e-13
    assert n_filled == np.count_nonzero(~inside) > 0  # the strip outside the hull


def test_outside_the_support_takes_the_nearest_particle_value():
    x = np.array([0.1, 0.2, 0.15])
    y = np.array([0.1, 0.1, 0.2])
    values = np.array([1.0, 2.0, 3.0])
    grid = np.array([0.9])
    for method in METHODS:
        out, n_filled = interpolate_with_fill_count(x, y, values, grid, grid, method, l0=0.05)
        assert n_filled == 1
        assert out[0, 0] == 3.0  # (0.15, 0.2) is nearest to (0.9, 0.9)


def test_several_fields_at_once_match_one_at_a_time(rng):
    x, y = _random_particles(rng, 400)
    a, b = np.sin(3 * x) * y, np.cos(2 * y)
    for method in METHODS:
        both = interpolate(x, y, np.stack((a, b)), GRID, GRID, method, l0=0.05)
        np.testing.assert_allclose(both[1], interpolate(x, y, b, GRID, GRID, method, l0=0.05))
        assert both.shape == (2, GRID.size, GRID.size)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"method": "cubic"}, "method = 'cubic'"),
        ({"l0": -1.0}, "l0 = -1.0"),
        ({"values": np.ones(7)}, "values: shape (7,)"),
        ({"domain": (0.5, 1.0)}, "must lie in the domain"),
    ],
)
def test_bad_input_names_the_argument(kwargs, message):
    x, y = lattice_positions(16).T
    args = {"values": np.ones(16), "method": "linear", "l0": 0.25, "domain": None, **kwargs}
    with pytest.raises(InterpolationError, match=message.replace("(", r"\(").replace(")", r"\)")):
        interpolate(
            x, y, args["values"], GRID, GRID, args["method"], l0=args["l0"], domain=args["domain"]
        )


def test_own_error_converges_at_the_measured_order():
    # Measured 2026-12-14 on a 200 x 200 grid, sin.sin, lattice N = 625 -> 2500
    # (l0 halves): RMS 1.18e-2 -> 4.25e-3 (shepard-mps, order 1.47),
    # 1.26e-2 -> 4.37e-3 (sph-wendland, 1.53), 7.37e-3 -> 2.52e-3 (linear, 1.55).
    # Not 2: near each wall the average is one-sided (Shepard) or nearest-filled
    # (linear) in a strip of width ~l0, an O(l0) error over O(l0) of the area
    # gives O(l0^1.5) in RMS. Bound: order >= 1.35 (measured minus 0.1).
    for method in METHODS:
        coarse = interpolation_error(method, 625, "sin_sin", "lattice", 200)["rms"]
        fine = interpolation_error(method, 2500, "sin_sin", "lattice", 200)["rms"]
        assert math.log2(coarse / fine) >= 1.35, (method, coarse, fine)
        # and the size itself (measured values above, bound 1.2x measured)
        assert (
            fine
            <= 1.2 * {"shepard-mps": 4.25e-3, "sph-wendland": 4.37e-3, "linear": 2.52e-3}[method]
        )


def test_error_table_rows_and_custom_arrangement():
    rows = interpolation_error_table(
        arrangements=("jitter", lambda n: jittered_positions(n, 0.2, seed=3)),
        counts=(625,),
        fields=("hot_blob",),
        methods=("linear",),
        grid_n=40,
    )
    assert [(r["arrangement"], r["n_particles"]) for r in rows] == [
        ("jitter", 625),
        ("custom-1", 625),
    ]
    assert all(r["rms_error"] > 0.0 and r["max_error"] >= r["rms_error"] for r in rows)
    assert rows[0]["l0"] == 0.04


def test_floor_is_the_worst_arrangement_and_shift():
    worst = max(
        interpolation_error("linear", 625, "hot_blob", a, 40, shift)["rms"]
        for a in ("lattice", "jitter")
        for shift in FLOOR_SHIFTS
    )
    assert interpolation_floor("linear", 625, "hot_blob", grid_n=40) == worst


@pytest.mark.parametrize("method", ["linear", "shepard-mps"])
def test_floor_of_an_aligned_lattice_is_not_zero(method):
    # 20 x 20 particles on 20 x 20 cells: each target sits on a particle, so the aligned
    # error of the linear interpolant is round-off, for a field that is not polynomial; the
    # floor, the largest over shifted targets too, is the interpolator's error between
    # particles.
    aligned = interpolation_error(method, 400, "hot_blob", "lattice", 20)["rms"]
    floor = interpolation_floor(method, 400, "hot_blob", arrangements=("lattice",), grid_n=20)
    if method == "linear":
        assert aligned < 1e-14
    assert floor > 1e-3
    # and the same order as on a target grid of another spacing (no alignment there)
    other = interpolation_error(method, 400, "hot_blob", "lattice", 27)["rms"]
    assert 0.3 < floor / other < 3.0


def test_jitter_is_seeded_and_bounded():
    a, b = jittered_positions(400), jittered_positions(400)
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a - lattice_positions(400))) <= 0.1 * 0.05 + 1e-15


def _particle_run(T_fluid, n_side=20, with_l0=True, u=0.0, v=0.0):
    scene = load_scene("hot_blob")
    fluid = lattice_positions(n_side * n_side)
    # Wall particles outside the fluid carry nonsense values: they must be ignored.
    walls = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    points = np.vstack((fluid, walls))
    kind = np.r_[np.full(len(fluid), KIND_FLUID), np.full(len(walls), KIND_WALL)]
    n = len(points)
    times = np.array([0.0, 0.0025])
    T = np.vstack([np.r_[T_fluid(fluid[:, 0], fluid[:, 1]), np.full(4, 99.0)]] * 2)
    fields = {
        "x": np.vstack([points[:, 0]] * 2),
        "y": np.vstack([points[:, 1]] * 2),
        "u": np.full((2, n), u),
        "v": np.full((2, n), v),
        "p": np.zeros((2, n)),
        "T": T,
    }
    return particle_dataset(
        scene=scene,
        solver="mps",
        options={},
        times=times,
        fields=fields,
        kind=kind,
        t_diag=times,
        diagnostics={"kinetic_energy": np.zeros(2)},
        extra_attrs={"l0": 1.0 / n_side} if with_l0 else None,
    )


def test_particle_run_to_grid_uses_fluid_particles_only():
    ds = _particle_run(lambda x, y: np.full(x.shape, 0.25), with_l0=False)
    assert particle_spacing(ds) == pytest.approx(0.05, rel=1e-12)  # sqrt(1 / 400)
    for method in METHODS:
        grid = particle_run_to_grid(ds, GRID, GRID, method)
        assert grid.dims == ("time", "y", "x") and grid.shape == (2, 50, 50)
        assert np.max(np.abs(grid.values - 0.25)) <= 1e-15
        assert grid.attrs["interpolation"] == method


def test_particle_run_to_grid_speed_and_time_selection():
    ds = _particle_run(lambda x, y: x, u=3.0, v=-4.0)
    speed = particle_run_to_grid(ds, GRID, GRID, "sph-wendland", field="speed", times=[0.0025])
    assert speed["time"].values.tolist() == [0.0025]
    np.testing.assert_allclose(speed.values, 5.0, rtol=1e-14)
    with pytest.raises(InterpolationError, match="not an output time"):
        particle_run_to_grid(ds, GRID, GRID, "linear", times=[0.001])
    with pytest.raises(InterpolationError, match="field = 'C'"):
        particle_run_to_grid(ds, GRID, GRID, "linear", field="C")


@pytest.mark.slow
def test_full_error_table_converges():
    # The whole table (48 rows, about 8 s). Observed orders between successive
    # counts 625 -> 2500 -> 10000 measured 2026-12-14: 1.33 to 1.86 (min: jitter,
    # sin_sin, shepard-mps, 2500 -> 10000). Bound: 1.2 (measured min - 0.13).
    # 40000 is left out of the order check: on a 200 x 200 grid the lattice
    # particles sit exactly on the cell centres (error 0 for shepard-mps and
    # linear), an alignment artefact, not convergence.
    rows = interpolation_error_table()
    assert len(rows) == 2 * 4 * 2 * 3
    table = {}
    for r in rows:
        table.setdefault((r["arrangement"], r["field"], r["method"]), {})[r["n_particles"]] = r
    for key, by_n in table.items():
        for coarse, fine in ((625, 2500), (2500, 10000)):
            order = math.log2(by_n[coarse]["rms_error"] / by_n[fine]["rms_error"])
            assert order >= 1.2, (key, coarse, fine, order)
