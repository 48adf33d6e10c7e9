"""Checkpoints are invisible: with or without them, and resumed from one, a run is the same."""

from pathlib import Path

import numpy as np

from mps.options import MPSOptions
from mps.run import checkpoint_path, run_mps
from mps.scene import load_scene


def test_plain_checkpointed_and_resumed_runs_are_equal(tmp_path: Path):
    scene = load_scene("hot_blob", ["time.end=0.003", "time.outputs=[0.0, 0.001, 0.003]"])
    common = {"particles": 625}
    plain = run_mps(scene, MPSOptions(**common), out=tmp_path / "plain.nc", progress=False)
    every = {**common, "checkpoint_every": 10}
    checkpointed = run_mps(scene, MPSOptions(**every), out=tmp_path / "ck.nc", progress=False)
    part = tmp_path / "part.nc"
    run_mps(scene, MPSOptions(**every, max_steps=25), out=part, progress=False)
    assert checkpoint_path(part).exists()  # written at step 20; the run went on to 25
    resumed = run_mps(scene, MPSOptions(**every), out=part, progress=False, resume=True)
    steps = int(plain.attrs["steps"])
    assert steps > 40 and resumed.attrs["steps"] == checkpointed.attrs["steps"] == steps
    # The AMG hierarchy was rebuilt during the run (48 steps, 3 builds), so the resumed
    # run reuses a restored hierarchy and rebuilds on the restored schedule.
    assert int(plain.attrs["amg_rebuilds"]) >= 2
    for other in (checkpointed, resumed):
        for name in plain.variables:
            assert np.array_equal(plain[name].values, other[name].values, equal_nan=True), name
        for key in ("amg_rebuilds", "ppe_solves", "ppe_iterations_mean", "ppe_residual_max"):
            assert plain.attrs[key] == other.attrs[key], key
