"""The composition measures (reference.composition_measures) on fields and series whose
answers are known analytically."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from mps.scene import load_scene
from reference import composition_measures as cm

LX = 0.9142  # the rayleigh_taylor box: 0.9142 x 1


def cell_centres(per_unit: int) -> tuple[np.ndarray, np.ndarray]:
    """The cell centres of the rayleigh_taylor box at `per_unit` cells per unit length."""
    nx = round(LX * per_unit)
    return (np.arange(nx) + 0.5) * LX / nx, (np.arange(per_unit) + 0.5) / per_unit


def cosine_ramp(x, y, amplitude: float, half_width: float) -> np.ndarray:
    """C falling linearly in y from 1 to 0 across y = 0.5 + amplitude cos(pi x / LX)."""
    X, Y = np.meshgrid(x, y)
    top = 0.5 + amplitude * np.cos(np.pi * X / LX)
    return np.clip(0.5 + (top - Y) / (2.0 * half_width), 0.0, 1.0)


# --------------------------------------------------------------------------- vrms series


def test_growth_rate_of_an_exponential_is_its_rate():
    t = np.arange(0.0, 100.0, 0.5)
    assert cm.growth_rate(t, 1e-4 * np.exp(0.0112 * t)) == pytest.approx(0.0112, rel=1e-12)
    # Only the window counts: a different rate outside it changes nothing.
    vrms = np.where(t < 10.0, 1e-4 * np.exp(0.05 * t), 1e-4 * np.exp(0.5 + 0.0112 * (t - 10.0)))
    assert cm.growth_rate(t, vrms, (10.0, 20.0)) == pytest.approx(0.0112, rel=1e-12)


def test_growth_rate_refuses_a_window_without_samples():
    t = np.arange(0.0, 5.0, 0.5)
    with pytest.raises(cm.CompositionMeasureError, match=r"window = \(10.0, 20.0\): 0 samples"):
        cm.growth_rate(t, np.exp(t), (10.0, 20.0))


def test_maxima_of_two_bumps_are_their_peaks_in_time_order():
    # Two Gaussians, far apart: the maxima are at their centres to the parabola's error.
    t = np.arange(0.0, 1000.0, 0.5)
    vrms = 3.1e-3 * np.exp(-(((t - 208.99) / 60.0) ** 2)) + 8.5e-4 * np.exp(
        -(((t - 875.3) / 120.0) ** 2)
    )
    first, second = cm.vrms_maxima(t, vrms)
    # Measured: times off by 3.5e-7 and 6.3e-7, values by 3e-12 and 6e-11 relative (the
    # parabola through samples 0.5 apart on Gaussians 60 and 120 wide).
    assert first.time == pytest.approx(208.99, abs=1e-5)
    assert first.value == pytest.approx(3.1e-3, rel=1e-9)
    assert second.time == pytest.approx(875.3, abs=1e-5)
    assert second.value == pytest.approx(8.5e-4, rel=1e-9)


def test_maxima_below_the_prominence_rule_are_not_counted():
    t = np.arange(0.0, 100.0, 0.5)
    vrms = np.exp(-(((t - 40.0) / 10.0) ** 2)) + 1e-4 * np.sin(t)  # wiggles of 1e-4
    assert len(cm.vrms_maxima(t, vrms, prominence=0.0)) > 1
    assert len(cm.vrms_maxima(t, vrms, prominence=1e-3)) == 1


# --------------------------------------------------------------------------- fields


def test_flat_interface_is_as_long_as_the_box_is_wide():
    x, y = cell_centres(64)
    X, Y = np.meshgrid(x, y)
    assert cm.interface_length((Y < 0.3).astype(float), x, y) == pytest.approx(LX, rel=1e-12)


def test_cosine_interface_length_is_its_arc_length_to_second_order():
    amplitude = 0.1  # the arc is 3 % longer than the box is wide: well resolved by the test
    arc = quad(
        lambda s: math.hypot(1.0, amplitude * math.pi / LX * math.sin(math.pi * s / LX)), 0, LX
    )[0]
    errors = []
    for n in (32, 64, 128):
        x, y = cell_centres(n)
        errors.append(abs(cm.interface_length(cosine_ramp(x, y, amplitude, 0.05), x, y) - arc))
    # Measured: 2.5e-5, 6.1e-6, 1.6e-6 (the polyline through the edge crossings: O(h^2)).
    assert errors[-1] < 2e-6
    assert errors[0] / errors[1] > 3.5 and errors[1] / errors[2] > 3.5


def test_mixed_area_of_a_sharp_field_is_zero_and_of_a_ramp_its_band():
    x, y = cell_centres(128)
    X, Y = np.meshgrid(x, y)
    area = cm.points_cell_area(x, y)
    assert cm.mixed_area((Y < 0.3).astype(float), area) == 0.0
    # A flat ramp of half-width w: 0.05 < C < 0.95 on a band 0.9 * 2w high, counted by whole
    # rows of cells, so to one row (measured: 3.4e-3 over, a row is 7.1e-3).
    ramp = cosine_ramp(x, y, 0.0, 0.05)
    assert cm.mixed_area(ramp, area) == pytest.approx(0.9 * 0.1 * LX, abs=LX / 128)


def test_light_volume_of_the_initial_field_is_the_layer_to_half_a_cell_per_column():
    scene = load_scene("rayleigh_taylor")
    for n in (64, 256):
        x, y = cell_centres(n)
        C0 = cm.exact_initial_composition(scene, x, y)
        # The cosine integrates to 0 over the box; sampled at the cell centres each column's
        # height is that of its centre, to half a cell: |error| <= LX / (2 n).
        # Measured: 1.40e-3 at 64, 1.19e-4 at 256.
        error = cm.light_volume(C0, cm.points_cell_area(x, y)) - LX * 0.2
        assert abs(error) <= LX / (2 * n)


def test_l1_difference_of_complementary_fields_is_the_box():
    x, y = cell_centres(32)
    X, Y = np.meshgrid(x, y)
    C = (Y < 0.4).astype(float)
    area = cm.points_cell_area(x, y)
    assert cm.l1_difference(C, 1.0 - C, area) == pytest.approx(LX * 1.0, rel=1e-12)
    assert cm.l1_difference(C, C, area) == 0.0


def test_measures_refuse_fields_of_the_wrong_shape():
    x, y = cell_centres(16)
    with pytest.raises(cm.CompositionMeasureError, match=r"C: shape \(3,\)"):
        cm.light_volume(np.zeros(3), 1.0)
    with pytest.raises(cm.CompositionMeasureError, match="C_a .* and C_b .*: must match"):
        cm.l1_difference(np.zeros((2, 2)), np.zeros((3, 2)), 1.0)
    with pytest.raises(cm.CompositionMeasureError, match="uniform"):
        cm.points_cell_area(np.array([0.0, 0.1, 0.3]), y)


# --------------------------------------------------------------------------- transfers


def test_grid_to_points_is_exact_for_bilinear_fields_and_keeps_the_wall_value():
    x_from, y_from = cell_centres(32)
    x_to, y_to = cell_centres(20)
    X, Y = np.meshgrid(x_from, y_from)
    field = np.stack([1.0 + 2.0 * X - 3.0 * Y + 0.5 * X * Y, X])  # two frames
    out = cm.grid_to_points(field, x_from, y_from, x_to, y_to)
    Xt, Yt = np.meshgrid(x_to, y_to)
    # Inside the hull of the centres: exact; outside (next to the walls): the edge value.
    Xc = np.clip(Xt, x_from[0], x_from[-1])
    Yc = np.clip(Yt, y_from[0], y_from[-1])
    np.testing.assert_allclose(out[0], 1.0 + 2.0 * Xc - 3.0 * Yc + 0.5 * Xc * Yc, atol=1e-13)
    np.testing.assert_allclose(out[1], Xc, atol=1e-13)
    # On its own points a grid is returned unchanged.
    np.testing.assert_allclose(cm.grid_to_points(field, x_from, y_from, x_from, y_from), field)


def test_particles_to_points_takes_the_nearest_particle():
    xp, yp, Cp = np.array([0.1, 0.8]), np.array([0.5, 0.5]), np.array([1.0, 0.0])
    out = cm.particles_to_points(xp, yp, Cp, np.array([0.0, 0.2, 0.6, 0.9]), np.array([0.5]))
    np.testing.assert_array_equal(out, [[1.0, 1.0, 0.0, 0.0]])


def test_nearest_particle_floor_shrinks_linearly_with_the_spacing():
    # Jittered lattices (0.1 l0, as MPS particles once moved) of the initial field, onto the
    # 256-per-unit comparison points. A point is misplaced when its nearest particle is
    # across the interface: a band of mean height l0 / 4 under a cosine that sweeps many
    # rows, so the floor is ~ LX l0 / 4 = 0.23 l0.
    # Measured floor / l0: 0.220, 0.158, 0.212, 0.186 at l0 = 1/16, 1/32, 1/64, 1/128;
    # order of the fit 1.03. The bounds: order 1 +- 0.2, ratio within 0.6 to 1.2 of LX / 4.
    scene = load_scene("rayleigh_taylor")
    x, y = cell_centres(256)
    rng = np.random.default_rng(0)
    spacings, floors = [], []
    for side in (16, 32, 64, 128):
        l0 = 1.0 / side
        xs, ys = cell_centres(side)
        PX, PY = np.meshgrid(xs, ys)
        PX = PX + 0.1 * l0 * rng.uniform(-1.0, 1.0, PX.shape)
        PY = PY + 0.1 * l0 * rng.uniform(-1.0, 1.0, PY.shape)
        Cp = scene.initial_C(PX, PY)
        C0 = cm.particles_to_points(PX.ravel(), PY.ravel(), Cp.ravel(), x, y)
        spacings.append(l0)
        floors.append(cm.initial_floor(C0, x, y, scene))
    order = np.polyfit(np.log(spacings), np.log(floors), 1)[0]
    assert order == pytest.approx(1.0, abs=0.2)
    ratios = np.array(floors) / np.array(spacings)
    assert np.all((ratios > 0.6 * LX / 4) & (ratios < 1.2 * LX / 4))


def test_a_grid_s_floor_on_its_own_points_is_zero():
    scene = load_scene("rayleigh_taylor")
    x, y = cell_centres(64)
    assert cm.initial_floor(cm.exact_initial_composition(scene, x, y), x, y, scene) == 0.0
