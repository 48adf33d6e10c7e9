"""The MPS run loop: run files, exact output times, blow-up reports, checkpoint and resume."""

import hashlib
from pathlib import Path

import numpy as np
import pytest

from mps import io
from mps.options import MPSOptions
from mps.run import SimulationBlowup, checkpoint_path, run_mps
from mps.scene import load_scene

SHORT = ["time.end=2e-4", "time.outputs=[0.0, 1e-4, 2e-4]", "time.diagnostics_interval=2e-5"]


def test_run_file_layout_and_exact_output_times(tmp_path: Path):
    out = tmp_path / "hb.nc"
    ds = run_mps(load_scene("hot_blob", SHORT), MPSOptions(particles=400), out=out, progress=False)
    back = io.read_run(out)
    assert list(back.time.values) == [0.0, 1e-4, 2e-4]  # hit exactly
    for name in ("x", "y", "u", "v", "p", "T", "kind"):
        assert name in back
    assert "C" not in back
    for name in (
        "kinetic_energy",
        "max_speed",
        "nusselt_top",
        "heat_content",
        "dt",
        "density_deviation_max",
        "divergence_rms",
        "ppe_iterations",
        "ppe_residual",
        "mean_u_over_vrms",
        "mean_v_over_vrms",
    ):
        assert name in back, name
    # The mean velocity over the fluid, as a fraction of vrms, can be no more than 1.
    assert np.all(np.abs(back.mean_v_over_vrms.values) <= 1.0 + 1e-12)
    assert io.options_of(back)["particles"] == 400
    assert back.attrs["mps_method"] == "seed" and back.attrs["mps_arrangement_sha256"] == ""
    assert back.attrs["n_fluid"] == 400 and back.attrs["stop_reason"] == "end_time"
    assert np.all(np.diff(back.t_diag.values) >= 2e-5 * (1 - 1e-9))
    assert float(back.ppe_residual.values[1:].max()) < 1e-8
    assert ds.attrs["wall_time_ppe_solve"] > 0.0
    # The file can seed another run's arrangement.
    again = run_mps(
        load_scene("hot_blob", SHORT),
        MPSOptions(arrangement=str(out), max_steps=1),
        progress=False,
    )
    fluid = again.kind.values == 0
    assert np.array_equal(again.x.values[0][fluid], back.x.values[-1][back.kind.values == 0])
    # ... and records the content of the file it started from.
    assert again.attrs["mps_arrangement_sha256"] == hashlib.sha256(out.read_bytes()).hexdigest()


def test_blowup_names_particle_step_time_and_writes_last_good_state(tmp_path: Path):
    # Without the pressure relaxation and at Courant 1 the number-density source is unstable.
    options = MPSOptions(particles=400, ppe_relaxation=1.0, courant=1.0)
    out = tmp_path / "bad.nc"
    with pytest.raises(SimulationBlowup, match=r"particle \d+ .* at step \d+, t = ") as info:
        run_mps(load_scene("hot_blob"), options, out=out, progress=False)
    lastgood = out.with_suffix(".lastgood.nc")
    assert str(lastgood) in str(info.value)
    good = io.read_run(lastgood)
    assert good.attrs["stop_reason"] == "blowup"
    assert np.isfinite(good.x.values[-1]).all()


def test_collapsing_time_step_stops_the_run(tmp_path: Path, monkeypatch):
    """A run whose stable dt keeps shrinking (a runaway flow with finite values, particles
    inside) stops once dt < DT_COLLAPSE x its largest, names the fastest particle, step and
    time, and keeps its last good state. Here the stable dt is made to fall 10x per step."""
    from mps import run as run_module
    from mps.stepper import Stepper

    original = Stepper.stable_dt
    calls = []

    def shrinking(self, state):
        calls.append(state.step)
        return original(self, state) * 0.1 ** len(calls)

    monkeypatch.setattr(Stepper, "stable_dt", shrinking)
    out = tmp_path / "collapse.nc"
    with pytest.raises(
        SimulationBlowup, match=r"time step collapsed: .* particle \d+ .* at step 4, t = "
    ) as info:
        run_mps(load_scene("hot_blob"), MPSOptions(particles=400), out=out, progress=False)
    # dt_k = 0.1^k dt_stable: the fifth stable dt is 1e-4 of the first, the first below it.
    assert run_module.DT_COLLAPSE == 1e-4 and len(calls) == 5
    assert str(out.with_suffix(".lastgood.nc")) in str(info.value)
    good = io.read_run(out.with_suffix(".lastgood.nc"))
    assert good.attrs["stop_reason"] == "blowup" and int(good.attrs["steps"]) == 4
    assert not out.exists()


def test_resume_equals_uninterrupted_run(tmp_path: Path):
    scene = load_scene("hot_blob")
    common = {"particles": 400, "checkpoint_every": 4}
    whole = run_mps(
        scene, MPSOptions(**common, max_steps=10), out=tmp_path / "a.nc", progress=False
    )
    part = tmp_path / "b.nc"
    run_mps(scene, MPSOptions(**common, max_steps=6), out=part, progress=False)
    assert checkpoint_path(part).exists()  # written at step 4; the run went on to 6
    resumed = run_mps(
        scene, MPSOptions(**common, max_steps=10), out=part, progress=False, resume=True
    )
    assert resumed.attrs["steps"] == whole.attrs["steps"] == 10
    for name in ("x", "y", "u", "v", "p", "T"):
        assert np.array_equal(resumed[name].values, whole[name].values), name
    for name in ("kinetic_energy", "ppe_iterations", "dt"):
        assert np.array_equal(resumed[name].values, whole[name].values, equal_nan=True), name
