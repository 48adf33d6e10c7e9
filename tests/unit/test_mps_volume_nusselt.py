"""The volume Nusselt diagnostic of a box heated from below (mps.diagnostics.volume_nusselt)."""

import dataclasses

import numpy as np
import pytest

from mps.diagnostics import heated_from_below, volume_nusselt
from mps.options import MPSOptions
from mps.run import run_mps
from mps.scene import load_scene
from mps.scene_model import Wall


def _roll(n: int, Ly: float):
    """Cell midpoints of an n x n grid on [0, 1] x [0, Ly] and one convection roll on them."""
    x, y = np.meshgrid((np.arange(n) + 0.5) / n, Ly * (np.arange(n) + 0.5) / n)
    mode = np.cos(np.pi * x) * np.sin(np.pi * y / Ly)
    return x.ravel(), y.ravel(), mode.ravel()


@pytest.mark.parametrize("Ly, hot, cold", [(1.0, 1.0, 0.0), (2.0, 3.0, 1.0)])
def test_volume_nusselt_of_a_roll_is_one_plus_its_advective_flux(Ly, hot, cold):
    scene = load_scene("benard")
    walls = dict(scene.walls)
    walls["bottom"] = dataclasses.replace(walls["bottom"], temperature=hot)
    walls["top"] = dataclasses.replace(walls["top"], temperature=cold)
    scene = dataclasses.replace(scene, Ly=Ly, walls=tuple(walls.items()))
    _, y, mode = _roll(64, Ly)
    A, B = 30.0, 0.2
    v = A * mode
    T = hot + (cold - hot) * y / Ly + B * mode
    # <v T> = A B <cos^2 sin^2> = A B / 4 (the midpoint rule is exact for these modes); the
    # conductive profile carries no flux against v's zero-mean mode.
    expected = 1.0 + Ly * A * B / 4.0 / (hot - cold)
    assert volume_nusselt(scene, v, T) == pytest.approx(expected, rel=1e-12)
    # A uniform drift of v, which the exact flow of a closed box does not have, moves the
    # uncentred 1 + Ly <v T> / dT by drift <T> Ly / dT but leaves the centred value alone.
    drift = 0.05 * A
    assert volume_nusselt(scene, v + drift, T) == pytest.approx(expected, rel=1e-12)
    uncentred = 1.0 + Ly * np.mean((v + drift) * T) / (hot - cold)
    assert abs(uncentred - expected) > 0.1 * drift * Ly / (hot - cold)


def test_heated_from_below_only_for_fixed_unequal_bottom_and_top_with_insulated_sides():
    assert heated_from_below(load_scene("benard"))
    assert not heated_from_below(load_scene("hot_blob"))
    assert not heated_from_below(load_scene("rayleigh_taylor"))
    benard = load_scene("benard")
    walls = dict(benard.walls)
    walls["left"] = Wall(velocity=walls["left"].velocity, temperature=0.5)
    assert not heated_from_below(dataclasses.replace(benard, walls=tuple(walls.items())))


def test_benard_run_file_carries_the_volume_nusselt_number():
    scene = load_scene(
        "benard", ["time.end=2e-4", "time.outputs=[0.0, 2e-4]", "time.diagnostics_interval=1e-4"]
    )
    ds = run_mps(scene, MPSOptions(particles=400, max_steps=4), progress=False)
    values = ds.nusselt_volume.values
    assert np.all(np.isfinite(values))
    # At rest (t = 0) the advective flux is zero: exactly conduction's 1.
    assert values[0] == 1.0
    hot = run_mps(
        load_scene("hot_blob", ["time.end=1e-4", "time.outputs=[0.0, 1e-4]"]),
        MPSOptions(particles=400, max_steps=2),
        progress=False,
    )
    assert "nusselt_volume" not in hot
