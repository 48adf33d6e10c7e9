"""The MPS time loop: time-step control, output, diagnostics, safety and checkpoints.

- dt = min(Courant limit C l0 / max speed, sqrt(C l0 / max buoyancy
  acceleration) from rest, explicit diffusion limits), shortened so every
  output time is hit exactly (and split in two when the last step before an
  output would otherwise be tiny). A run with no limit at all (implicit
  diffusion of a fluid at rest) steps by the diagnostics interval.
- Diagnostics are sampled at the first step at or after each multiple of the
  scene's diagnostics interval (dt is not cut to hit them: that would
  multiply the steps of hot_blob by about 2.5); t_diag holds the actual time
  of each sample, so samples are at least one interval apart.
- Safety: after every step, a non-finite value or a fluid particle outside
  the box stops the run with `SimulationBlowup` naming particle, step and
  time; the last good state is written first (``<out>.lastgood.nc``).
- Checkpoints every K steps (``<out>.checkpoint.nc``); ``resume=True``
  continues from one to the same result as an uninterrupted run (the AMG
  hierarchy is rebuilt at the first step after every checkpoint in both).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from mps import io
from mps.arrangements import resolve
from mps.options import MPSOptions, OptionsError
from mps.particles import build_system
from mps.scene import Scene
from mps.scheme import scheme_for
from mps.stepper import State, Stepper

SOLVER = "mps"
CHECKPOINT_FIELDS = ("x", "y", "u", "v", "p", "T", "C", "q")
# Relative slack when comparing times (output and diagnostics times are hit to rounding).
TIME_EPS = 1e-12
# A run whose stable time step falls below this fraction of the largest one it has had is
# stopped as blown up: the flow has run away while every value is still finite and every
# particle inside (measured 2026-12-15: two hot_blob runs at N = 10,000 from the lattice
# reached dt = 2.7e-12 and 1.2e-28 at t ~ 0.0024 and stepped for over 12 minutes without
# advancing; legitimate runs here stay within 1e-2 of their largest step: hot_blob's dt
# falls from the diagnostics interval 1e-5 to ~1e-6 at Ra = 1e6 or Courant 0.05).
DT_COLLAPSE = 1e-4


class SimulationBlowup(RuntimeError):
    """The run produced a non-finite value or lost a particle through a wall."""


def checkpoint_path(out: Path) -> Path:
    return Path(out).with_suffix(".checkpoint.nc")


def lastgood_path(out: Path) -> Path:
    return Path(out).with_suffix(".lastgood.nc")


def prepare(scene: Scene, options: MPSOptions, temperature_rule: str = "mirror") -> Stepper:
    """Validate options against the scene and build the particle system and stepper."""
    if not isinstance(options, MPSOptions):
        raise OptionsError(f"options = {options!r}: must be an MPSOptions")
    arrangement = resolve(scene, options)
    system = build_system(scene, arrangement, options, temperature_rule)
    return Stepper(system, scheme_for(scene, options), options)


def diagnostic_names(stepper: Stepper) -> tuple[str, ...]:
    """The DESIGN section 7 diagnostics that apply to this scene and scheme."""
    sc = stepper.scheme
    scene = stepper.system.scene
    names = ["kinetic_energy", "vrms", "max_speed"]
    if sc.energy:
        names += [f"nusselt_{w}" for w, wall in scene.walls if wall.fixed_temperature]
        names.append("heat_content")
    names.append("dt")
    if sc.flow:
        names += [
            "density_deviation_max",
            "density_deviation_rms",
            "divergence_rms",
            "ppe_iterations",
            "ppe_residual",
        ]
    return tuple(names)


class Recorder:
    """Snapshots and diagnostic samples collected during a run."""

    def __init__(self, names: tuple[str, ...], with_C: bool) -> None:
        self.names = names
        self.with_C = with_C
        self.snap_times: list[float] = []
        self.snaps: dict[str, list[np.ndarray]] = {
            k: [] for k in ("x", "y", "u", "v", "p", "T") + (("C",) if with_C else ())
        }
        self.t_diag: list[float] = []
        self.diag: dict[str, list[float]] = {k: [] for k in names}

    def snapshot(self, stepper: Stepper, state: State) -> None:
        fields = full_fields(stepper, state)
        self.snap_times.append(state.t)
        for k in self.snaps:
            self.snaps[k].append(fields[k])

    def sample(self, stepper: Stepper, state: State) -> None:
        values = stepper.diagnostics(state, self.names)
        self.t_diag.append(state.t)
        for k in self.names:
            self.diag[k].append(values[k])


def full_fields(stepper: Stepper, state: State) -> dict[str, np.ndarray]:
    """Fields over all particles: ghosts carry their boundary values."""
    hood = stepper.neighbourhood or stepper.find_neighbours(state)
    stepper.neighbourhood = hood
    ug, vg = stepper.ghost_velocity(hood, state.u, state.v)
    Tg = stepper.ghost_temperature(hood, state.T) if stepper.scheme.energy else None
    n_ghost = stepper.system.n_ghost
    if Tg is None:
        Tg = np.full(n_ghost, state.T[0] if state.T.size else 0.0)
    out = {
        "x": state.x.copy(),
        "y": state.y.copy(),
        "u": np.concatenate([state.u, ug]),
        "v": np.concatenate([state.v, vg]),
        "p": state.p.copy(),
        "T": np.concatenate([state.T, Tg]),
    }
    if state.C is not None:
        out["C"] = np.concatenate([state.C, np.zeros(n_ghost)])
    return out


def _extra_attrs(stepper: Stepper, stop_reason: str, state: State) -> dict[str, Any]:
    s = stepper.system
    a = s.arrangement
    c = s.constants
    return {
        "mps_lattice": a.lattice,
        "mps_dx": a.dx,
        "mps_dy": a.dy,
        "mps_nx": a.nx,
        "mps_ny": a.ny,
        "mps_l0": s.l0,
        "mps_arrangement_source": a.source,
        "n_fluid": s.n_fluid,
        "n_wall": s.n_wall,
        "n_dummy": s.n_dummy,
        "mps_n0": c.n0_gradient,
        "mps_n0_laplacian": c.n0_laplacian,
        "mps_lambda": c.lam,
        "mps_active_terms": ",".join(stepper.scheme.active_terms),
        "steps": state.step,
        "stop_reason": stop_reason,
        "amg_rebuilds": stepper.pressure.rebuilds,
        # Over every step of this process (the diagnostics sample only when due):
        "ppe_solves": stepper.ppe_totals[0],
        "ppe_iterations_mean": stepper.ppe_totals[1] / max(stepper.ppe_totals[0], 1),
        "ppe_residual_max": stepper.ppe_totals[2],
        "diagnostics_sampling": "first step at or after each multiple of diagnostics_interval",
        "phase_calls": json.dumps(dict(stepper.timer.calls)),
        # Process (CPU) seconds per phase of this process: on a shared machine the wall
        # times above mostly measure the other jobs.
        "phase_cpu_seconds": json.dumps(
            {k: round(v, 6) for k, v in stepper.timer.cpu_seconds.items()}
        ),
    }


def _dataset(
    stepper: Stepper,
    options: MPSOptions,
    rec: Recorder,
    state: State,
    stop_reason: str,
    timings: dict[str, float],
    extra_snapshot: State | None = None,
) -> xr.Dataset:
    times = list(rec.snap_times)
    fields = {k: list(v) for k, v in rec.snaps.items()}
    if extra_snapshot is not None:
        f = full_fields(stepper, extra_snapshot)
        times.append(extra_snapshot.t)
        for k in fields:
            fields[k].append(f[k])
    n = stepper.system.n_total
    stacked = {k: np.stack(v) if v else np.zeros((0, n)) for k, v in fields.items()}
    return io.particle_dataset(
        scene=stepper.system.scene,
        solver=SOLVER,
        options=options.to_dict(),
        times=np.asarray(times),
        fields=stacked,
        kind=stepper.system.kind,
        t_diag=np.asarray(rec.t_diag),
        diagnostics={k: np.asarray(v, dtype=np.float64) for k, v in rec.diag.items()},
        timings=timings,
        extra_attrs=_extra_attrs(stepper, stop_reason, state),
    )


# --------------------------------------------------------------------------- safety


def check_state(stepper: Stepper, state: State) -> str | None:
    """None if the state is sane, else a description naming the first bad particle."""
    s = stepper.system
    nf = s.n_fluid
    Lx, Ly = s.scene.Lx, s.scene.Ly
    x, y = state.x[:nf], state.y[:nf]
    for name, values in (
        ("x", x),
        ("y", y),
        ("u", state.u),
        ("v", state.v),
        ("T", state.T),
        ("p", state.p),
    ):
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            return f"particle {bad[0]} has a non-finite {name} ({values[bad[0]]})"
    for wall, mask in (
        ("left", x < 0.0),
        ("right", x > Lx),
        ("bottom", y < 0.0),
        ("top", y > Ly),
    ):
        bad = np.flatnonzero(mask)
        if bad.size:
            i = bad[0]
            return (
                f"particle {i} left the box: it crossed the {wall} wall "
                f"(x = {x[i]:.6g}, y = {y[i]:.6g})"
            )
    return None


# --------------------------------------------------------------------------- checkpoints


def _write_checkpoint(
    path: Path,
    stepper: Stepper,
    options: MPSOptions,
    rec: Recorder,
    state: State,
    next_output: int,
    next_diag: int,
) -> None:
    ds = _dataset(stepper, options, rec, state, "checkpoint", dict(stepper.timer.seconds))
    for name in CHECKPOINT_FIELDS:
        value = getattr(state, name)
        if value is not None:
            ds[f"state_{name}"] = xr.Variable((f"state_{name}_dim",), value)
    ds.attrs.update(
        {
            "checkpoint": 1,
            "state_t": state.t,
            "state_step": state.step,
            "state_ppe_iterations": state.ppe_iterations,
            "state_ppe_residual": state.ppe_residual,
            "state_dt": state.dt,
            "next_output": next_output,
            "next_diag": next_diag,
            "timings_so_far": json.dumps(dict(stepper.timer.seconds)),
        }
    )
    io.write_run(ds, path)


def _read_checkpoint(path: Path, stepper: Stepper, options: MPSOptions, rec: Recorder):
    if not path.exists():
        raise OptionsError(f"--resume: no checkpoint {str(path)!r} to resume from")
    ds = io.read_run(path)
    if ds.attrs.get("scene") != stepper.system.scene.to_toml():
        raise OptionsError(f"--resume: checkpoint {str(path)!r} was written for another scene")
    saved = io.options_of(ds)
    mine = options.to_dict()
    for key in ("max_steps", "checkpoint_every"):
        saved.pop(key, None)
        mine.pop(key, None)
    if json.loads(json.dumps(mine, default=str)) != saved:
        raise OptionsError(
            f"--resume: checkpoint {str(path)!r} was written with other options: {saved}"
        )
    a = ds.attrs
    arrays = {}
    for name in CHECKPOINT_FIELDS:
        key = f"state_{name}"
        arrays[name] = np.asarray(ds[key].values, dtype=np.float64) if key in ds else None
    state = State(
        t=float(a["state_t"]),
        step=int(a["state_step"]),
        ppe_iterations=int(a["state_ppe_iterations"]),
        ppe_residual=float(a["state_ppe_residual"]),
        dt=float(a["state_dt"]),
        **arrays,
    )
    rec.snap_times = [float(t) for t in ds["time"].values]
    for k in rec.snaps:
        rec.snaps[k] = [np.asarray(ds[k].values[i]) for i in range(ds.sizes["time"])]
    rec.t_diag = [float(t) for t in ds["t_diag"].values]
    for k in rec.names:
        rec.diag[k] = [float(v) for v in ds[k].values]
    for phase, seconds in json.loads(a["timings_so_far"]).items():
        stepper.timer.seconds[phase] += seconds
    return state, int(a["next_output"]), int(a["next_diag"])


# --------------------------------------------------------------------------- the loop


def run_mps(
    scene: Scene,
    options: MPSOptions,
    *,
    out: str | Path | None = None,
    progress: bool = True,
    resume: bool = False,
    temperature_rule: str = "mirror",
) -> xr.Dataset:
    """Run `scene` with MPS; return (and write to `out`, atomically) the particle run dataset."""
    stepper = prepare(scene, options, temperature_rule)
    return simulate(stepper, out=out, progress=progress, resume=resume)


def simulate(
    stepper: Stepper,
    *,
    out: str | Path | None = None,
    progress: bool = True,
    resume: bool = False,
    initial: State | None = None,
) -> xr.Dataset:
    scene = stepper.system.scene
    options = stepper.options
    out = Path(out) if out is not None else None
    if (resume or options.checkpoint_every) and out is None:
        raise OptionsError(
            "checkpoint_every / resume: need an output path (checkpoints are written beside it)"
        )
    wall_start = time.perf_counter()
    rec = Recorder(diagnostic_names(stepper), stepper.scheme.composition)
    outputs = sorted(scene.output_times)
    interval = scene.diagnostics_interval
    end = scene.end_time
    if resume:
        state, next_output, next_diag = _read_checkpoint(
            checkpoint_path(out), stepper, options, rec
        )
    else:
        state = initial if initial is not None else stepper.initial_state()
        next_output, next_diag = 0, 0
        if next_output < len(outputs) and outputs[0] <= TIME_EPS * end:
            rec.snapshot(stepper, state)
            next_output = 1
        rec.sample(stepper, state)
        next_diag = 1
    bar = None
    if progress:
        from mps.progress import advance_to, run_bar  # tqdm is loaded only for a bar

        bar = run_bar(end, f"mps {scene.name}", initial=state.t)
    stop_reason = "end_time"
    largest_dt = 0.0  # of this process's steps (a resumed run starts again: a guard only)
    try:
        while state.t < end * (1.0 - TIME_EPS):
            if options.max_steps is not None and state.step >= options.max_steps:
                stop_reason = "max_steps"
                break
            target = outputs[next_output] if next_output < len(outputs) else end
            remaining = target - state.t
            dt = stepper.stable_dt(state)
            if not math.isfinite(dt):
                dt = interval
            largest_dt = max(largest_dt, dt)
            if dt < DT_COLLAPSE * largest_dt:
                problem = collapse_problem(stepper, state, dt, largest_dt)
                raise _blowup(stepper, options, rec, state, state, problem, out, wall_start)
            landing = dt >= remaining * (1.0 - 1e-9)
            if landing:
                dt = remaining
            elif dt > 0.5 * remaining:
                dt = 0.5 * remaining  # two even steps instead of one long and one tiny
            new = stepper.step(state, dt)
            if landing:
                new.t = target
            problem = check_state(stepper, new)
            if problem is not None:
                raise _blowup(stepper, options, rec, state, new, problem, out, wall_start)
            state = new
            if landing and next_output < len(outputs):
                with stepper.timer.phase("output"):
                    rec.snapshot(stepper, state)
                next_output += 1
            if state.t >= next_diag * interval * (1.0 - TIME_EPS):
                rec.sample(stepper, state)
                next_diag = int(math.floor(state.t / interval * (1.0 + TIME_EPS))) + 1
            if options.checkpoint_every and state.step % options.checkpoint_every == 0:
                with stepper.timer.phase("checkpoint"):
                    _write_checkpoint(
                        checkpoint_path(out), stepper, options, rec, state, next_output, next_diag
                    )
                stepper.reset_preconditioners()
            if bar is not None:
                advance_to(bar, state.t)
    finally:
        if bar is not None:
            bar.close()
    timings = _timings(stepper, wall_start)
    extra = state if stop_reason == "max_steps" and state.t not in rec.snap_times else None
    ds = _dataset(stepper, options, rec, state, stop_reason, timings, extra_snapshot=extra)
    if out is not None:
        with stepper.timer.phase("output"):
            io.write_run(ds, out)
    return ds


def collapse_problem(stepper: Stepper, state: State, dt: float, largest_dt: float) -> str:
    """The blow-up message of a collapsed time step, naming the fastest fluid particle."""
    speed = np.hypot(state.u, state.v)
    k = int(np.argmax(speed))
    return (
        f"time step collapsed: stable dt = {dt:.3g} < {DT_COLLAPSE:g} x the run's largest "
        f"{largest_dt:.3g}; fastest fluid particle {k} at (x = {state.x[k]:.6g}, "
        f"y = {state.y[k]:.6g}), speed {speed[k]:.3g}, before the step"
    )


def _timings(stepper: Stepper, wall_start: float) -> dict[str, float]:
    timings = dict(stepper.timer.seconds)
    total = time.perf_counter() - wall_start
    timings["other"] = max(0.0, total - sum(timings.values()))
    timings["total"] = total
    return timings


def _blowup(stepper, options, rec, good: State, bad: State, problem: str, out, wall_start):
    where = f"at step {bad.step}, t = {bad.t:.6g}"
    if out is not None:
        path = lastgood_path(out)
        ds = _dataset(
            stepper,
            options,
            rec,
            good,
            "blowup",
            _timings(stepper, wall_start),
            extra_snapshot=good if good.t not in rec.snap_times else None,
        )
        io.write_run(ds, path)
        saved = f"last good state (step {good.step}, t = {good.t:.6g}) written to {path}"
    else:
        saved = "last good state not written (no output path)"
    return SimulationBlowup(
        f"MPS run of {stepper.system.scene.name} stopped: {problem} {where}; {saved}"
    )
