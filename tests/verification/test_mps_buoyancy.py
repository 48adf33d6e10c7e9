"""The buoyancy forms (mps.buoyancy): a pure pressure term less, and rest kept.

In a box with vertical side walls a force f(y) e_y is a gradient, so removing the horizontal
mean of the buoyancy at each height changes the pressure only. These tests hold the
profile's exactness and what it buys: a stably stratified fluid at rest stays at rest.
"""

import numpy as np
import pytest

from mps.buoyancy import horizontal_anomaly, horizontal_mean_profile, wall_reference_temperature
from mps.options import MPSOptions
from mps.run import SimulationBlowup, run_mps
from mps.scene import load_scene, loads_scene
from tests.analytic_scenes import scene_text


def _jittered_points(n_side: int, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    l0 = 1.0 / n_side
    centres = (np.arange(n_side) + 0.5) * l0
    x, y = (a.ravel() for a in np.meshgrid(centres, centres))
    rng = np.random.default_rng(seed)
    return x + rng.uniform(-0.3, 0.3, x.size) * l0, y + rng.uniform(-0.3, 0.3, y.size) * l0


def test_a_field_linear_in_height_is_its_own_profile():
    x, y = _jittered_points(30)
    values = 7.0e4 * y - 3.0
    anomaly = horizontal_anomaly(values, y, 1.0, 30)
    assert np.max(np.abs(anomaly)) < 1e-9 * np.max(np.abs(values))


def test_a_field_with_no_horizontal_mean_keeps_its_anomaly():
    # cos(2 pi x) has zero mean along every row of the lattice (30 equally spaced columns).
    centres = (np.arange(30) + 0.5) / 30.0
    x, y = (a.ravel() for a in np.meshgrid(centres, centres))
    values = np.cos(2.0 * np.pi * x) * (1.0 + y)
    profile = horizontal_mean_profile(values, y, 1.0, 30)
    assert np.max(np.abs(profile)) < 1e-12
    np.testing.assert_allclose(horizontal_anomaly(values, y, 1.0, 30), values, atol=1e-12)


def test_a_profile_is_a_function_of_height_alone():
    x, y = _jittered_points(20)
    rng = np.random.default_rng(0)
    values = rng.normal(size=x.size)
    profile = horizontal_mean_profile(values, y, 1.0, 20)
    # Two particles at the same height get the same profile value.
    order = np.argsort(y)
    again = horizontal_mean_profile(values, y[order], 1.0, 20)
    np.testing.assert_allclose(again, profile[order])


HYDROSTATIC_LONG = scene_text(
    "hydrostatic",
    "time.end=0.06",
    "time.outputs=[0.0, 0.06]",
    "time.diagnostics_interval=1.0e-3",
)


@pytest.mark.parametrize(
    ("buoyancy", "bound"),
    [
        # Measured 2026-12-17 (N = 2,500, jittered lattice 0.1 l0, best preset): peak max
        # speed 1.06, 0.047 at t = 0.06 (with the preset's fixed-stiffness relaxation and
        # Courant 0.1; 1.28 before them). With the full buoyancy the same run peaked at
        # 22.3 (16.7 at t = 0.06); the relaxed arrangement 1.57 against 22.9 (both before
        # them). With the preset's trapezoidal positions, Crank-Nicolson viscosity and
        # corrected-normalised Laplacian (2026-12-18): 1.06 again, 0.029 at t = 0.06.
        # Bound 1.3 x measured.
        ("horizontal-anomaly", 1.3 * 1.06),
    ],
)
def test_the_stratified_fluid_at_rest_stays_at_rest(buoyancy, bound):
    """T = y, Ra 1e5, Pr 1, no-slip box, to t = 0.06: the seed's full buoyancy lets the
    particle pressure gradient's error on the hydrostatic load Pr Ra y drive a speed of ~20
    (and the seed's method loses a particle from the lattice at step 31); the anomaly leaves
    only what the temperature's own departure from T(y) drives."""
    options = MPSOptions.from_dict(
        {"method": "best", "buoyancy": buoyancy, "particles": 2500, "arrangement": "jitter"}
    )
    ds = run_mps(loads_scene(HYDROSTATIC_LONG), options, progress=False)
    peak = float(ds.max_speed.values.max())
    print(f"peak max speed {peak:.3g}, at the end {float(ds.max_speed.values[-1]):.3g}")
    assert peak < bound


@pytest.mark.parametrize(
    ("scene", "reference"),
    [("hot_blob", 0.0), ("benard", 0.5), ("heavy_layer", 0.5), ("rayleigh_taylor", 0.0)],
)
def test_the_wall_reference_is_the_mean_of_the_fixed_wall_temperatures(scene, reference):
    # hot_blob: four walls at 0; benard and heavy_layer: 1 below, 0 above, insulated sides;
    # rayleigh_taylor has no fixed temperature, so its buoyancy stays the seed's.
    assert wall_reference_temperature(load_scene(scene)) == reference


def test_with_every_wall_at_zero_the_wall_reference_is_the_seeds_buoyancy_to_the_bit():
    """hot_blob's walls are all at T = 0, so the seed's problem 3.1 is unchanged by it."""
    scene = load_scene("hot_blob")
    runs = [
        run_mps(
            scene,
            MPSOptions.from_dict({"particles": 625, "buoyancy": form, "max_steps": 8}),
            progress=False,
        )
        for form in ("full", "wall-reference")
    ]
    for name in ("T", "x", "y", "u", "v", "p"):
        np.testing.assert_array_equal(runs[0][name].values, runs[1][name].values)


def test_the_seeds_method_at_rest_keeps_its_particles_with_the_wall_reference():
    """The cause of the seed's blow-up at rest: the hydrostatic load Pr Ra T, up to 1e5 on
    T = y, carried by its inexact (min-reference) pressure gradient. Its full buoyancy stops
    the run (from the jittered lattice its time step collapses at step 46, t = 0.0075; from
    the lattice a particle leaves through the top wall at step 16). Referred to the walls' mean
    temperature, the same flow under Boussinesq with half the load, it runs to t = 0.06.
    Measured 2026-12-18 (N = 2,500, jittered lattice 0.1 l0, seed's method): peak max speed
    6.92 at t = 0.001, 3.91 at t = 0.06 (from the lattice: 15.5 at t = 0.054, 3.75 at the end;
    the best preset's horizontal anomaly: 1.06). Bound 1.3 x measured."""
    scene = loads_scene(HYDROSTATIC_LONG)
    options = {"method": "seed", "particles": 2500, "arrangement": "jitter"}
    with pytest.raises(SimulationBlowup, match="time step collapsed"):
        run_mps(scene, MPSOptions.from_dict({**options, "buoyancy": "full"}), progress=False)
    ds = run_mps(
        scene, MPSOptions.from_dict({**options, "buoyancy": "wall-reference"}), progress=False
    )
    assert ds.attrs["stop_reason"] == "end_time"
    peak = float(ds.max_speed.values.max())
    print(f"peak max speed {peak:.3g}, at the end {float(ds.max_speed.values[-1]):.3g}")
    assert peak < 1.3 * 6.92


@pytest.mark.slow
@pytest.mark.parametrize(
    ("method", "buoyancy", "particles", "arrangement", "bound"),
    [
        # Measured 2026-12-18 on the loaded 2-core machine (issue 18 must 7), t = 0.06, peak
        # max speed: the best preset 1.06 / 0.563 / 0.191 at N = 2,500 / 10,000 / 40,000
        # (jittered lattice; 0.047 / 0.016 / 0.0089 at the end; 129 s and 852 s for the last
        # two); the seed's method with the wall reference 6.69 (10,000) and 4.19 (40,000,
        # at t = 0.058; 790 s) from the lattice, where its full buoyancy loses particle 8830
        # through the left wall at step 260 (N = 10,000). Bounds 1.3 x measured.
        ("best", "horizontal-anomaly", 10000, "jitter", 1.3 * 0.563),
        ("best", "horizontal-anomaly", 40000, "jitter", 1.3 * 0.191),
        ("seed", "wall-reference", 10000, "lattice", 1.3 * 6.69),
        ("seed", "wall-reference", 40000, "lattice", 1.3 * 4.19),
    ],
)
def test_at_rest_to_t_0p06_at_larger_counts(method, buoyancy, particles, arrangement, bound):
    options = MPSOptions.from_dict(
        {
            "method": method,
            "buoyancy": buoyancy,
            "particles": particles,
            "arrangement": arrangement,
        }
    )
    ds = run_mps(loads_scene(HYDROSTATIC_LONG), options, progress=False)
    assert ds.attrs["stop_reason"] == "end_time"
    assert float(ds.max_speed.values.max()) < bound
