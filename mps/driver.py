"""The one run driver: a solver says how to advance and what to sample; the driver runs it.

Modelled on py-pde's controller and trackers. A solver (the `Solver` protocol below)
supplies only how to advance its state towards a time and how to sample its diagnostics
and fields; `run` owns everything else:

- the event times of the scene (`event_times`, the one definition for every solver):
  output times are hit exactly; diagnostics are sampled on their schedule;
- the record of snapshots and diagnostic samples (`Record`);
- the progress bar (mps.progress.run_bar), checkpoints every K steps and resuming from
  them, the run file (written atomically by mps.io), the last good state of a stopped
  run, and the stop reason (`STOP_REASONS`);
- errors as data: a solver that must stop raises `RunStopped` with the reason, step,
  time and (for particles) the particle and its position; `run` writes the last good
  state, fills it in, and re-raises.

How a solver plugs in (MPS: mps.run.MPSRun; the grids: reference.projection.run
ProjectionRun, reference.fipy_solver.run FipyRun, reference.pypde_solver.run PypdeRun):

    class ProjectionRun:
        label = "projection hot_blob 64x64"  # the progress bar's name
        title = "projection"                 # RunStopped messages: "<title> run of ..."
        exact_diagnostics = True             # diagnostics times are stops, hit exactly
        input_error = ProjectionOptionError  # raised for run control it does not support
        run_control = ()                     # of RUN_CONTROL (default: all of them)
        last_good_fields = False             # after RunStopped, fields() is not its state
        timer = Timer()                      # phases (output, checkpoint) of the run
        t, step                              # simulated time and steps taken
        def advance(self, until, *, hard_stop, max_steps): ...
            # ProjectionSolver.advance_to(hard_stop): equal steps that land on it
        def diagnostics(self): return {"vrms": ..., "dt": self.dt_previous, ...}
        def fields(self): return {"u": ..., "v": ..., "p": ..., "T": ...}
        def dataset(self, record, stop_reason, timings): return io.grid_dataset(...)
        def recorded_options(self): return dict(self.options)

and, with checkpoints in its run_control (MPS):

        def checkpoint_state(self): return {"U": ...}, {"t": ..., "step": ...}
        def restore(self, arrays, attrs): ...

`advance(until, *, hard_stop, max_steps)` takes at least one step and returns as soon
as t >= until (to TIME_EPS), or t == hard_stop, or `max_steps` steps were taken (None:
no limit). It never steps past `hard_stop` and lands on it exactly (t set to it).
`until <= hard_stop`: with exact diagnostics the driver passes until == hard_stop (the
next output, diagnostics time or end); with MPS's sampling `until` is the next
diagnostics time, which MPS may step past, and `hard_stop` the next output or the end.
On `RunStopped` the solver's t and step must be those of its last good state, and so
must fields() unless `last_good_fields` is False: the grids step their state in place
(a copy at every event would cost 12-17 % of a projection step at 32-200 cells), so after
a stop they report the time and step of their last event, whose diagnostics and any
snapshot the record holds, and the driver adds no snapshot of the state it stopped in.

`event_times(scene)` is the one definition of the event times for every solver: the
grids stop at `.stops(True)` and sample at `.diagnostics`; MPS lands on `.stops(False)`.
Each grid solver had its own definition before; for every built-in scene and every
scene the studies make they gave the same times, with one exception: in the
arrangement study's hot_blob (outputs every 0.0005, diagnostics every 1e-5) the
multiple 450 x 1e-5 = 0.0045000000000000005 lies one rounding unit above the output
0.0045; projection already recorded that sample at t_diag = 0.0045, FiPy stopped at
0.0045 but wrote 0.0045000000000000005 as its t_diag, and py-pde kept both as separate
interrupts. Here it is 0.0045 for all (no computed value changes).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import xarray as xr

from mps import io
from mps.scene import Scene
from mps.timing import Timer

# Relative slack when comparing times (output and diagnostics times are hit to rounding).
TIME_EPS = 1e-12
# A diagnostics time within this fraction of the interval of an output time or the end
# is that time (a multiple k x interval may differ from the output k x interval at
# rounding level), so no solver takes a step of rounding size between the two.
SAME_TIME = 1e-9

# The stop_reason attribute of a run file.
STOP_REASONS = {
    "end_time": "the run reached the scene's end time",
    "max_steps": "the run took the max_steps it was allowed",
    "blowup": "the last good state of a run stopped by RunStopped (the .lastgood.nc file)",
    "checkpoint": "a checkpoint of a run still going (the .checkpoint.nc file)",
}
# RunStopped.reason: why a solver stopped its run.
STOP_CAUSES = {
    "non_finite": "a state value is not finite",
    "left_box": "a fluid particle is outside the box",
    "dt_collapse": "the stable time step collapsed (a runaway flow with finite values)",
    "unstable": "a step's Courant number exceeded the solver's stability bound",
}
# Options that control a run, not its numbers: a resumed run may change them.
RUN_CONTROL_OPTIONS = ("max_steps", "checkpoint_every")
# The arguments of `run` that control a run; a solver's `run_control` lists those it
# supports (a solver without the attribute supports all of them).
RUN_CONTROL = ("max_steps", "checkpoint_every", "resume")


# --------------------------------------------------------------------------- event times


@dataclass(frozen=True)
class EventTimes:
    """The output, diagnostics and end times of a scene (see `event_times`)."""

    outputs: np.ndarray
    diagnostics: np.ndarray
    end: float

    def stops(self, exact_diagnostics: bool) -> np.ndarray:
        """Sorted times a solver must land on: outputs and the end, and the diagnostics
        times when it samples them exactly (the grids)."""
        times = [self.outputs, [self.end]]
        if exact_diagnostics:
            times.append(self.diagnostics)
        return np.unique(np.concatenate(times))


def event_times(scene: Scene) -> EventTimes:
    """The one definition of a run's output and diagnostics times.

    outputs: the scene's output times, or (0, end) when it names none.
    diagnostics: k x diagnostics_interval for k = 0, 1, ... up to the end, each one
    within SAME_TIME intervals of an output time or the end replaced by that time, and
    the end appended when it is not a multiple.

    The grid solvers stop at every diagnostics time and sample there exactly (t_diag is
    the time asked for). MPS does not shorten its step to hit them (that would multiply
    the steps of hot_blob by about 2.5): it samples at the first step at or after each
    diagnostics time, and its t_diag holds the time actually reached, up to one step
    later (samples are at least one interval apart; a step longer than the interval
    passes over some times, which are then not sampled).
    """
    end = float(scene.end_time)
    interval = float(scene.diagnostics_interval)
    tolerance = SAME_TIME * interval
    count = int(math.floor(end / interval + 1e-9))
    t_diag = interval * np.arange(count + 1)
    outputs = np.asarray(scene.output_times, dtype=np.float64)
    if outputs.size == 0:
        outputs = np.array([0.0, end])
    targets = np.append(outputs, end)
    distance = np.abs(t_diag[:, None] - targets[None, :])
    close = distance.min(axis=1) <= tolerance
    t_diag[close] = targets[distance.argmin(axis=1)[close]]
    if end - t_diag[-1] > tolerance:
        t_diag = np.append(t_diag, end)
    return EventTimes(outputs=outputs, diagnostics=t_diag, end=end)


# --------------------------------------------------------------------------- errors as data


class RunStopped(RuntimeError):
    """A solver stopped its run: the state went bad or cannot go on.

    Fields (attributes, and `to_record()` as a JSON-serialisable dict): `reason` (a
    STOP_CAUSES key), `step` and `time` of the state that failed, `particle` (index over
    all particles) and `position` (x, y) where a particle is to blame, `detail` (the
    description, e.g. "particle 7 has a non-finite u (nan)"), `solver` and `scene`, and,
    once the driver has written it, the last good state (`last_good_path`, `_step`,
    `_time`). The message is built from the fields; an exception made from a message
    alone (`RunStopped("text")`) keeps that text.
    """

    def __init__(
        self,
        message: str | None = None,
        *,
        reason: str = "",
        step: int | None = None,
        time: float | None = None,
        particle: int | None = None,
        position: tuple[float, float] | None = None,
        detail: str = "",
        solver: str = "",
        scene: str = "",
        details: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__(message)
        self._message = message
        self.reason = reason
        self.step = step
        self.time = time
        self.particle = particle
        self.position = None if position is None else (float(position[0]), float(position[1]))
        self.detail = detail
        self.solver = solver
        self.scene = scene
        self.details = dict(details or {})
        self.last_good_path: str | None = None
        self.last_good_step: int | None = None
        self.last_good_time: float | None = None

    def last_good(self, path: Path | None, step: int, t: float) -> None:
        """Record where the driver wrote the last good state (None: no output path)."""
        self.last_good_path = None if path is None else str(path)
        self.last_good_step = int(step)
        self.last_good_time = float(t)

    def __str__(self) -> str:
        if self._message is not None:
            return self._message
        where = f"at step {self.step}, t = {self.time:.6g}"
        if self.last_good_path is not None:
            saved = (
                f"last good state (step {self.last_good_step}, t = {self.last_good_time:.6g}) "
                f"written to {self.last_good_path}"
            )
        else:
            saved = "last good state not written (no output path)"
        return f"{self.solver} run of {self.scene} stopped: {self.detail} {where}; {saved}"

    def to_record(self) -> dict[str, Any]:
        """The fields as plain JSON values (non-finite numbers become None)."""

        def plain(value: Any) -> Any:
            if isinstance(value, float) and not math.isfinite(value):
                return None
            if isinstance(value, (list, tuple)):
                return [plain(v) for v in value]
            if isinstance(value, dict):
                return {str(k): plain(v) for k, v in value.items()}
            if isinstance(value, np.generic):
                return plain(value.item())
            return value

        return plain(
            {
                "reason": self.reason,
                "step": self.step,
                "time": self.time,
                "particle": self.particle,
                "position": self.position,
                "detail": self.detail,
                "solver": self.solver,
                "scene": self.scene,
                "details": self.details,
                "last_good_path": self.last_good_path,
                "last_good_step": self.last_good_step,
                "last_good_time": self.last_good_time,
                "message": str(self),
            }
        )

    def __reduce__(self):
        # Pickled across process pools with every field (the default keeps only args).
        return (_rebuild_stopped, (type(self), self._message, dict(self.__dict__)))


class NumericalBlowup(RunStopped, FloatingPointError):
    """A RunStopped whose cause is the run's numbers (reason "non_finite" or "unstable").

    Also a FloatingPointError: what the grid solvers raised for these stops before they
    ran on this driver, so callers catching that still catch it.
    """


def _rebuild_stopped(cls, message, fields):
    exc = cls.__new__(cls)
    RuntimeError.__init__(exc, message)
    exc.__dict__.update(fields)
    return exc


# --------------------------------------------------------------------------- the protocol


class Solver(Protocol):
    label: str
    title: str
    exact_diagnostics: bool
    input_error: type[Exception]
    timer: Timer
    # Optional attributes: run_control (default RUN_CONTROL), last_good_fields (default True).

    @property
    def t(self) -> float: ...

    @property
    def step(self) -> int: ...

    def advance(self, until: float, *, hard_stop: float, max_steps: int | None) -> None: ...

    def diagnostics(self) -> dict[str, float]: ...

    def fields(self) -> dict[str, np.ndarray]: ...

    def dataset(
        self, record: Record, stop_reason: str, timings: Mapping[str, float]
    ) -> xr.Dataset: ...

    def recorded_options(self) -> dict[str, Any]: ...

    # Only for a solver with checkpoint_every and resume in its run_control:
    def checkpoint_state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]: ...

    def restore(self, arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any]) -> None: ...


@dataclass
class Record:
    """Snapshots (at `times`) and diagnostic samples (at `t_diag`) collected by a run."""

    times: list[float] = field(default_factory=list)
    fields: dict[str, list[np.ndarray]] = field(default_factory=dict)
    t_diag: list[float] = field(default_factory=list)
    diagnostics: dict[str, list[float]] = field(default_factory=dict)

    def snapshot(self, t: float, values: Mapping[str, np.ndarray]) -> None:
        self.times.append(float(t))
        for name, value in values.items():
            self.fields.setdefault(name, []).append(value)

    def sample(self, t: float, values: Mapping[str, float]) -> None:
        self.t_diag.append(float(t))
        for name, value in values.items():
            self.diagnostics.setdefault(name, []).append(value)

    def with_snapshot(self, t: float, values: Mapping[str, np.ndarray]) -> Record:
        """A copy with one more snapshot (the state a run stopped at)."""
        out = Record(
            list(self.times),
            {k: list(v) for k, v in self.fields.items()},
            self.t_diag,
            self.diagnostics,
        )
        out.snapshot(t, values)
        return out

    def stacked(self, names: tuple[str, ...], empty_shape: tuple[int, ...]) -> dict:
        """Each named field's snapshots stacked along a first time axis."""
        return {
            k: np.stack(self.fields[k]) if self.fields.get(k) else np.zeros((0, *empty_shape))
            for k in names
        }


def checkpoint_path(out: str | Path) -> Path:
    return Path(out).with_suffix(".checkpoint.nc")


def lastgood_path(out: str | Path) -> Path:
    return Path(out).with_suffix(".lastgood.nc")


# --------------------------------------------------------------------------- the run


@dataclass
class _Schedule:
    """Where the run is in the scene's event times."""

    events: EventTimes
    next_output: int = 0
    next_diag: int = 0

    def hard_stop(self, exact_diagnostics: bool) -> float:
        outputs = self.events.outputs
        stop = outputs[self.next_output] if self.next_output < outputs.size else self.events.end
        if exact_diagnostics and self.next_diag < self.events.diagnostics.size:
            stop = min(stop, self.events.diagnostics[self.next_diag])
        return float(stop)

    def diagnostics_due(self) -> float:
        due = self.events.diagnostics
        return float(due[self.next_diag]) if self.next_diag < due.size else math.inf

    def output_reached(self, t: float) -> bool:
        outputs = self.events.outputs
        return self.next_output < outputs.size and t == outputs[self.next_output]

    def diagnostics_reached(self, t: float) -> bool:
        return t >= self.diagnostics_due() * (1.0 - TIME_EPS)

    def consume_diagnostics(self, t: float) -> None:
        """Every diagnostics time up to t is done (MPS may have stepped over several)."""
        due = self.events.diagnostics
        while self.next_diag < due.size and due[self.next_diag] * (1.0 - TIME_EPS) <= t:
            self.next_diag += 1


def run(
    solver: Solver,
    scene: Scene,
    *,
    out: str | Path | None = None,
    progress: bool = True,
    resume: bool = False,
    checkpoint_every: int = 0,
    max_steps: int | None = None,
) -> xr.Dataset:
    """Run `solver` on `scene` to its end time; return (and write to `out`) the run dataset.

    checkpoint_every = K > 0 writes ``<out>.checkpoint.nc`` after every K-th step;
    `resume` continues from it. On RunStopped the last good state is written to
    ``<out>.lastgood.nc`` (stop_reason "blowup") before the exception is re-raised.
    """
    out = Path(out) if out is not None else None
    _check_run_control(
        solver,
        max_steps=max_steps is not None,
        checkpoint_every=bool(checkpoint_every),
        resume=bool(resume),
    )
    if (resume or checkpoint_every) and out is None:
        raise solver.input_error(
            "checkpoint_every / resume: need an output path (checkpoints are written beside it)"
        )
    wall_start = time.perf_counter()
    schedule = _Schedule(event_times(scene))
    record = Record()
    end = schedule.events.end
    if resume:
        _read_checkpoint(checkpoint_path(out), solver, scene, record, schedule)
    else:
        outputs = schedule.events.outputs
        if outputs.size and outputs[0] <= TIME_EPS * end:
            record.snapshot(solver.t, solver.fields())
            schedule.next_output = 1
        record.sample(solver.t, solver.diagnostics())
        schedule.consume_diagnostics(solver.t)
    bar = None
    if progress:
        from mps.progress import advance_to, run_bar  # tqdm is loaded only for a bar

        bar = run_bar(end, solver.label, initial=solver.t)
    stop_reason = "end_time"
    exact = solver.exact_diagnostics
    try:
        while solver.t < end * (1.0 - TIME_EPS):
            if max_steps is not None and solver.step >= max_steps:
                stop_reason = "max_steps"
                break
            hard_stop = schedule.hard_stop(exact)
            until = hard_stop if exact else min(hard_stop, schedule.diagnostics_due())
            budget = None if max_steps is None else max_steps - solver.step
            if checkpoint_every:
                to_checkpoint = checkpoint_every - solver.step % checkpoint_every
                budget = to_checkpoint if budget is None else min(budget, to_checkpoint)
            steps_before = solver.step
            try:
                solver.advance(until, hard_stop=hard_stop, max_steps=budget)
            except RunStopped as exc:
                _keep_last_good(solver, record, out, exc, wall_start)
                raise
            t = solver.t
            if schedule.output_reached(t):
                with solver.timer.phase("output"):
                    record.snapshot(t, solver.fields())
                schedule.next_output += 1
            if schedule.diagnostics_reached(t):
                record.sample(t, solver.diagnostics())
                schedule.consume_diagnostics(t)
            stepped = solver.step != steps_before
            if checkpoint_every and stepped and solver.step % checkpoint_every == 0:
                with solver.timer.phase("checkpoint"):
                    _write_checkpoint(checkpoint_path(out), solver, record, schedule)
            if bar is not None:
                advance_to(bar, t)
    finally:
        if bar is not None:
            bar.close()
    timings = _timings(solver.timer, wall_start)
    final = record
    if stop_reason == "max_steps" and solver.t not in record.times:
        final = record.with_snapshot(solver.t, solver.fields())
    ds = solver.dataset(final, stop_reason, timings)
    if out is not None:
        with solver.timer.phase("output"):
            io.write_run(ds, out)
    return ds


def _check_run_control(solver: Solver, **asked: bool) -> None:
    supported = getattr(solver, "run_control", RUN_CONTROL)
    refused = [name for name, wanted in asked.items() if wanted and name not in supported]
    if refused:
        raise solver.input_error(
            f"{', '.join(refused)}: the {solver.title} run does not support "
            f"{'it' if len(refused) == 1 else 'them'} (it supports: "
            f"{', '.join(supported) or 'none of ' + ', '.join(RUN_CONTROL)})"
        )


def _timings(timer: Timer, wall_start: float) -> dict[str, float]:
    timings = dict(timer.seconds)
    total = time.perf_counter() - wall_start
    timings["other"] = max(0.0, total - sum(timings.values()))
    timings["total"] = total
    return timings


def _keep_last_good(
    solver: Solver, record: Record, out: Path | None, exc: RunStopped, wall_start: float
) -> None:
    """Write the solver's (last good) state beside `out` and note it in `exc`."""
    path = None
    if out is not None:
        path = lastgood_path(out)
        final = record
        if solver.t not in record.times and getattr(solver, "last_good_fields", True):
            final = record.with_snapshot(solver.t, solver.fields())
        ds = solver.dataset(final, "blowup", _timings(solver.timer, wall_start))
        ds.attrs["stop"] = json.dumps(exc.to_record())
        io.write_run(ds, path)
    exc.last_good(path, solver.step, solver.t)


# --------------------------------------------------------------------------- checkpoints


def _write_checkpoint(path: Path, solver: Solver, record: Record, schedule: _Schedule) -> None:
    ds = solver.dataset(record, "checkpoint", dict(solver.timer.seconds))
    arrays, attrs = solver.checkpoint_state()
    for name, value in arrays.items():
        ds[f"state_{name}"] = xr.Variable((f"state_{name}_dim",), np.asarray(value))
    ds.attrs.update({f"state_{k}": v for k, v in attrs.items()})
    ds.attrs.update(
        {
            "checkpoint": 1,
            "next_output": schedule.next_output,
            "next_diag": schedule.next_diag,
            "timings_so_far": json.dumps(dict(solver.timer.seconds)),
        }
    )
    io.write_run(ds, path)


def _read_checkpoint(
    path: Path, solver: Solver, scene: Scene, record: Record, schedule: _Schedule
) -> None:
    error = solver.input_error
    if not path.exists():
        raise error(f"--resume: no checkpoint {str(path)!r} to resume from")
    ds = io.read_run(path)
    if ds.attrs.get("scene") != scene.to_toml():
        raise error(f"--resume: checkpoint {str(path)!r} was written for another scene")
    saved = io.options_of(ds)
    mine = solver.recorded_options()
    for key in RUN_CONTROL_OPTIONS:
        saved.pop(key, None)
        mine.pop(key, None)
    if json.loads(json.dumps(mine, default=str)) != saved:
        raise error(f"--resume: checkpoint {str(path)!r} was written with other options: {saved}")
    a = ds.attrs
    arrays = {
        name[len("state_") :]: np.asarray(ds[name].values)
        for name in ds.data_vars
        if name.startswith("state_")
    }
    attrs = {k[len("state_") :]: v for k, v in a.items() if k.startswith("state_")}
    solver.restore(arrays, attrs)
    record.times = [float(t) for t in ds["time"].values]
    for name in ds.data_vars:
        var = ds[name]
        if var.dims and var.dims[0] == "time" and not name.startswith("state_"):
            record.fields[name] = [np.asarray(var.values[i]) for i in range(ds.sizes["time"])]
        elif var.dims == ("t_diag",):
            record.diagnostics[name] = [float(v) for v in var.values]
    record.t_diag = [float(t) for t in ds["t_diag"].values]
    schedule.next_output = int(a["next_output"])
    schedule.next_diag = int(a["next_diag"])
    for phase, seconds in json.loads(a["timings_so_far"]).items():
        solver.timer.seconds[phase] += seconds
