"""The grid solvers on the run driver: event times hit exactly, run control refused, and a
stop that carries its fields (reason, step, time, last good event)."""

import json
from pathlib import Path

import numpy as np
import pytest

from mps import driver, io
from mps.scene import load_scene
from reference.fipy_solver import FipyRun, resolve_options
from reference.grid import grid_problem
from reference.projection import ProjectionRun
from reference.pypde_solver import PypdeRun, check_options

# 3 x 1e-4 and 6 x 1e-4 lie one rounding unit off the outputs 0.0003 and 0.0006 (the
# diagnostics times become the outputs), 0.00037 is an output between diagnostics times,
# and 9 x 1e-4 = 0.0009000000000000001 is a diagnostics time of its own.
SCENE = load_scene(
    "hot_blob",
    [
        "time.end=0.001",
        "time.outputs=[0.0, 0.0003, 0.00037, 0.0006, 0.001]",
        "time.diagnostics_interval=1e-4",
    ],
)


def _adapter(name: str, n: int = 8):
    problem = grid_problem(SCENE, n)
    if name == "projection":
        return ProjectionRun(problem)
    if name == "fipy":
        return FipyRun(problem, resolve_options(None))
    return PypdeRun(problem, check_options(None))


GRIDS = ("projection", "fipy", "pypde")


@pytest.mark.parametrize("name", GRIDS)
def test_grid_run_hits_every_output_and_diagnostics_time(name: str):
    events = driver.event_times(SCENE)
    assert 3 * 1e-4 != 0.0003 and events.diagnostics[3] == 0.0003
    ds = driver.run(_adapter(name), SCENE, progress=False)
    assert np.array_equal(ds["time"].values, events.outputs)
    assert np.array_equal(ds["t_diag"].values, events.diagnostics)
    assert (
        ds.attrs["stop_reason"] == "end_time" and ds.attrs["steps"] >= events.stops(True).size - 1
    )
    assert ds["T"].shape == (events.outputs.size, 8, 8)
    assert np.all(np.isfinite(ds["dt"].values)) and np.all(ds["dt"].values > 0.0)


@pytest.mark.parametrize("name", GRIDS)
def test_grid_run_refuses_run_control(name: str, tmp_path: Path):
    adapter = _adapter(name)
    with pytest.raises(adapter.input_error, match="max_steps: the .* run does not support it"):
        driver.run(adapter, SCENE, progress=False, max_steps=3)
    with pytest.raises(adapter.input_error, match="checkpoint_every, resume"):
        driver.run(adapter, SCENE, out=tmp_path / "x.nc", resume=True, checkpoint_every=2)


def _poison_fourth_interval(adapter) -> None:
    """From the fourth event interval on, the state goes bad in the solver's own way."""
    name = adapter.title
    original_advance = adapter.advance
    calls = {"n": 0}

    def advance(until, *, hard_stop, max_steps):
        calls["n"] += 1
        if calls["n"] == 4:
            if name == "projection":
                adapter.solver.T[2, 3] = np.nan
            elif name == "fipy":
                solver, step = adapter.solver, adapter.solver.step

                def runaway(dt):  # finite, but a Courant number far above the bound
                    step(dt)
                    solver.u *= 1e4

                solver.step = runaway
            else:
                adapter.state.data[1][2, 3] = np.nan
        original_advance(until, hard_stop=hard_stop, max_steps=max_steps)

    adapter.advance = advance


@pytest.mark.parametrize("name", GRIDS)
def test_grid_stop_carries_fields_and_keeps_the_last_good_event(name: str, tmp_path: Path):
    stops = driver.event_times(SCENE).stops(True)
    adapter = _adapter(name)
    _poison_fourth_interval(adapter)
    out = tmp_path / "run.nc"
    with pytest.raises(driver.NumericalBlowup) as info:
        driver.run(adapter, SCENE, out=out, progress=False)
    exc = info.value
    assert isinstance(exc, FloatingPointError) and isinstance(exc, driver.RunStopped)
    assert exc.reason == ("unstable" if name == "fipy" else "non_finite")
    assert exc.reason in driver.STOP_CAUSES
    assert exc.solver == name and exc.scene == "hot_blob"
    # The last good state is the last event before the bad interval.
    assert exc.last_good_time == stops[3] == 0.0003 and exc.time > stops[3]
    assert exc.step > exc.last_good_step >= 3
    record = json.loads(json.dumps(exc.to_record(), allow_nan=False))
    assert record["reason"] == exc.reason and record["step"] == exc.step
    assert str(exc).startswith(f"{name} run of hot_blob stopped: ")
    assert f"last good state (step {exc.last_good_step}, t = " in str(exc)
    # The last good file holds what was recorded up to that event, no bad snapshot.
    good = io.read_run(out.with_suffix(".lastgood.nc"))
    assert good.attrs["stop_reason"] == "blowup" and good.attrs["steps"] == exc.last_good_step
    assert np.array_equal(good["t_diag"].values, stops[:4])
    assert list(good["time"].values) == [0.0, 0.0003]  # the outputs reached
    assert json.loads(good.attrs["stop"])["reason"] == exc.reason
