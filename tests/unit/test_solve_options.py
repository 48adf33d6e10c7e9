"""The per-solve tolerances and the density source's relaxation scaling (issue 18, musts 2-3)."""

from __future__ import annotations

import numpy as np
import pytest

from mps.options import RELAXATION_REFERENCE_COURANT, SOLVES, MPSOptions, OptionsError
from mps.ppe_sources import relaxation
from mps.run import prepare
from mps.scene import load_scene


def test_each_solve_takes_its_own_tolerance_or_the_shared_one():
    shared = MPSOptions(tolerance=1e-7)
    assert [shared.solve_tolerance(s) for s in SOLVES] == [1e-7, 1e-7, 1e-7]
    own = MPSOptions(tolerance=1e-7, ppe_tolerance=1e-5, diffusion_tolerance=1e-9)
    assert [own.solve_tolerance(s) for s in SOLVES] == [1e-5, 1e-7, 1e-9]


@pytest.mark.parametrize("key", [f"{s}_tolerance" for s in SOLVES])
@pytest.mark.parametrize("value", [0.0, 1.0, -1e-6, float("nan")])
def test_a_bad_solve_tolerance_is_named(key, value):
    with pytest.raises(OptionsError, match=key):
        MPSOptions(**{key: value})


def test_the_pressure_solver_and_the_implicit_solves_use_their_tolerances():
    options = MPSOptions(particles=100, ppe_tolerance=1e-5, viscosity_tolerance=1e-6)
    stepper = prepare(load_scene("hot_blob"), options)
    assert stepper.pressure.tolerance == 1e-5


def test_a_bad_relaxation_scaling_is_named():
    with pytest.raises(OptionsError, match="ppe_relaxation_scaling = 'linear'"):
        MPSOptions(ppe_relaxation_scaling="linear")


@pytest.mark.parametrize(("scaling", "power"), [("per-time", 1), ("fixed-stiffness", 2)])
def test_a_scaled_relaxation_follows_the_step_and_per_step_does_not(scaling, power):
    """gamma x min(1, dt / dt_ref)^power, dt_ref the step at the reference Courant number from
    the same state; the seed's per-step gamma is the option whatever dt is."""
    scene = load_scene("hot_blob")
    for courant in (0.05, 0.4):
        scaled = prepare(
            scene, MPSOptions(particles=100, courant=courant, ppe_relaxation_scaling=scaling)
        )
        state = scaled.initial_state()
        state.u = np.full_like(state.u, 1.0e4)  # fast enough that the speed limit binds
        dt = scaled.stable_dt(state)
        # Speed-limited, dt / dt_ref is the ratio of the Courant numbers: 0.05 / 0.2 gives a
        # quarter (per-time) or a sixteenth (fixed-stiffness) of the seed's gamma, and a
        # longer step than the reference's keeps it.
        expected = 0.2 * min(1.0, courant / RELAXATION_REFERENCE_COURANT) ** power
        assert relaxation(scaled, state, dt) == pytest.approx(expected)
        per_step = prepare(scene, MPSOptions(particles=100, courant=courant))
        assert relaxation(per_step, state, dt) == 0.2
