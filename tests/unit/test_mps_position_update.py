"""The step's position update (option position_update, mps.options POSITION_UPDATES).

Without shifting, a step moves each fluid particle by exactly dt u^{n+1} ("end-of-step", the
seed's) or dt (u^n + u^{n+1}) / 2 ("trapezoidal"); with mean_velocity = zero the fluid's
centroid then does not move, whichever update moves it.
"""

import numpy as np
import pytest

from mps.options import MPSOptions
from mps.run import prepare
from mps.scene import load_scene

STEPS = 4  # from rest: the first step has u^n = 0, the later ones do not


def _steps(update: str, **changes):
    options = MPSOptions.from_dict(
        {
            "method": "best",
            "particles": 400,
            "arrangement": "jitter",
            "shifting": "none",
            "position_update": update,
            **changes,
        }
    )
    stepper = prepare(load_scene("hot_blob"), options)
    state = stepper.initial_state()
    for _ in range(STEPS):
        new = stepper.step(state, stepper.stable_dt(state))
        yield stepper.system.n_fluid, state, new
        state = new


@pytest.mark.parametrize("update", ["end-of-step", "trapezoidal"])
def test_a_step_moves_the_particles_by_its_update_velocity(update: str):
    for nf, old, new in _steps(update):
        moved_u = new.u if update == "end-of-step" else 0.5 * (old.u + new.u)
        moved_v = new.v if update == "end-of-step" else 0.5 * (old.v + new.v)
        scale = new.dt * float(np.max(np.abs(new.v)))
        assert scale > 0.0
        np.testing.assert_allclose(
            new.x[:nf] - old.x[:nf], new.dt * moved_u, rtol=0, atol=1e-12 * scale
        )
        np.testing.assert_allclose(
            new.y[:nf] - old.y[:nf], new.dt * moved_v, rtol=0, atol=1e-12 * scale
        )
        np.testing.assert_array_equal(new.x[nf:], old.x[nf:])  # walls stay


@pytest.mark.parametrize("update", ["end-of-step", "trapezoidal"])
def test_with_the_mean_removed_the_fluid_centroid_stays(update: str):
    for nf, old, new in _steps(update, mean_velocity="zero"):
        step = new.dt * float(np.max(np.abs(new.v)))
        assert abs(new.x[:nf].mean() - old.x[:nf].mean()) < 1e-12 * step
        assert abs(new.y[:nf].mean() - old.y[:nf].mean()) < 1e-12 * step
