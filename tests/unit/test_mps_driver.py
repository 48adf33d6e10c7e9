"""The run driver: event times, errors as data, and the MPS adapter's stops."""

import json
import pickle
from pathlib import Path

import numpy as np
import pytest

from mps import io
from mps.driver import RunStopped, event_times
from mps.options import MPSOptions
from mps.run import SimulationBlowup, run_mps
from mps.scene import load_scene


def test_event_times_hot_blob():
    ev = event_times(load_scene("hot_blob"))
    assert list(ev.outputs) == [0.0, 0.0025, 0.005]
    assert ev.diagnostics.size == 501 and ev.diagnostics[0] == 0.0
    assert ev.diagnostics[-1] == 0.005 and ev.diagnostics[250] == 0.0025  # hit exactly
    assert list(ev.stops(False)) == [0.0, 0.0025, 0.005]
    assert ev.stops(True).size == 501


def test_event_times_snap_to_outputs_and_append_the_end():
    # 450 x 1e-5 is 0.0045000000000000005: the output 0.0045 is the diagnostics time.
    outputs = tuple(float(round(k * 0.0005, 12)) for k in range(11))
    ev = event_times(load_scene("hot_blob").replace(output_times=outputs))
    assert ev.diagnostics[450] == 0.0045 and 450 * 1e-5 != 0.0045
    # An end that is not a multiple of the interval is a diagnostics time of its own.
    odd = load_scene("hot_blob", ["time.end=0.0012345", "time.outputs=[0.0, 0.0012345]"])
    ev = event_times(odd.replace(diagnostics_interval=1e-4))
    assert ev.diagnostics.size == 14 and list(ev.diagnostics[-2:]) == [12 * 1e-4, 0.0012345]
    # No outputs named: the start and the end.
    ev = event_times(odd.replace(output_times=()))
    assert list(ev.outputs) == [0.0, 0.0012345]


def test_run_stopped_fields_record_and_message():
    exc = SimulationBlowup(
        reason="left_box",
        step=12,
        time=1.25e-4,
        particle=7,
        position=(np.float64(-0.01), 0.5),
        detail="particle 7 left the box: it crossed the left wall (x = -0.01, y = 0.5)",
        solver="MPS",
        scene="hot_blob",
        details={"wall": "left"},
    )
    assert isinstance(exc, RunStopped)
    assert str(exc) == (
        "MPS run of hot_blob stopped: particle 7 left the box: it crossed the left wall "
        "(x = -0.01, y = 0.5) at step 12, t = 0.000125; last good state not written "
        "(no output path)"
    )
    exc.last_good(Path("/x/run.lastgood.nc"), 11, 1.2e-4)
    assert str(exc).endswith("last good state (step 11, t = 0.00012) written to /x/run.lastgood.nc")
    record = json.loads(json.dumps(exc.to_record(), allow_nan=False))
    assert record["reason"] == "left_box" and record["particle"] == 7
    assert record["position"] == [-0.01, 0.5] and record["step"] == 12
    assert record["details"] == {"wall": "left"} and record["message"] == str(exc)
    back = pickle.loads(pickle.dumps(exc))
    assert type(back) is SimulationBlowup and str(back) == str(exc) and back.particle == 7
    # A message alone is kept as given.
    assert str(SimulationBlowup("MPS run of x stopped: y at step 1, t = 0")).endswith("t = 0")


def test_mps_blowup_fills_the_fields(tmp_path: Path):
    options = MPSOptions(particles=400, ppe_relaxation=1.0, courant=1.0)
    out = tmp_path / "bad.nc"
    with pytest.raises(SimulationBlowup) as info:
        run_mps(load_scene("hot_blob"), options, out=out, progress=False)
    exc = info.value
    assert exc.reason in ("left_box", "non_finite") and exc.step >= 1 and exc.time > 0.0
    assert isinstance(exc.particle, int) and len(exc.position) == 2
    assert exc.last_good_path == str(out.with_suffix(".lastgood.nc"))
    assert exc.last_good_step == exc.step - 1
    good = io.read_run(exc.last_good_path)
    assert json.loads(good.attrs["stop"])["particle"] == exc.particle
