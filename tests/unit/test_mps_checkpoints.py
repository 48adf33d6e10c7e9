"""Checkpoints are invisible: with or without them, and resumed from one, a run is the same."""

from pathlib import Path

import numpy as np
import pytest

from mps.options import MPSOptions
from mps.run import checkpoint_path, run_mps
from mps.scene import load_scene


# The seed's method, and the stokes preset, whose pressure p^n enters the next step (the
# incremental splitting) and so must come back from the checkpoint exactly; and the stokes
# preset with the viscous AMG, whose reused hierarchies (one per velocity component) must too;
# and the best preset, whose trapezoidal positions and Crank-Nicolson viscosity take u^n into
# the step.
@pytest.mark.parametrize(
    "method, more",
    [
        ("seed", {}),
        ("best", {}),
        ("stokes", {}),
        ("stokes", {"viscosity_preconditioner": "amg"}),
    ],
)
def test_plain_checkpointed_and_resumed_runs_are_equal(tmp_path: Path, method: str, more):
    scene = load_scene("hot_blob", ["time.end=0.003", "time.outputs=[0.0, 0.001, 0.003]"])
    common = {"particles": 625, "method": method, **more}

    def options(**more):
        return MPSOptions.from_dict({**common, **more})

    plain = run_mps(scene, options(), out=tmp_path / "plain.nc", progress=False)
    checkpointed = run_mps(
        scene, options(checkpoint_every=10), out=tmp_path / "ck.nc", progress=False
    )
    part = tmp_path / "part.nc"
    run_mps(scene, options(checkpoint_every=10, max_steps=25), out=part, progress=False)
    assert checkpoint_path(part).exists()  # written at step 20; the run went on to 25
    resumed = run_mps(scene, options(checkpoint_every=10), out=part, progress=False, resume=True)
    steps = int(plain.attrs["steps"])
    assert steps > 40 and resumed.attrs["steps"] == checkpointed.attrs["steps"] == steps
    # The AMG hierarchy was rebuilt during the run (48 steps, 3 builds), so the resumed
    # run reuses a restored hierarchy and rebuilds on the restored schedule.
    assert int(plain.attrs["amg_rebuilds"]) >= 2
    for other in (checkpointed, resumed):
        for name in plain.variables:
            assert np.array_equal(plain[name].values, other[name].values, equal_nan=True), name
        for key in (
            "amg_rebuilds",
            "viscosity_amg_rebuilds",
            "ppe_solves",
            "ppe_iterations_mean",
            "ppe_residual_max",
        ):
            assert plain.attrs[key] == other.attrs[key], key
    if more:
        # Two components' hierarchies at least, and the checkpoint's hierarchy restored.
        assert int(plain.attrs["viscosity_amg_rebuilds"]) >= 2
