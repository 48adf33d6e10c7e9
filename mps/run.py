"""The MPS solver on the run driver (mps.driver): time-step control, safety, run files.

- dt = min(Courant limit C l0 / max speed, sqrt(C l0 / max buoyancy
  acceleration) from rest, explicit diffusion limits), shortened so every
  output time is hit exactly in equal steps (`landing_step`). A run with no limit at
  all (implicit diffusion of a fluid at rest) steps by the diagnostics interval.
- Diagnostics are sampled at the first step at or after each diagnostics time
  (mps.driver.event_times: dt is not cut to hit them); t_diag holds the actual time
  of each sample, so samples are at least one interval apart.
- Safety: after every step, a non-finite value or a fluid particle outside
  the box stops the run with `SimulationBlowup` (a mps.driver.RunStopped naming
  reason, particle, position, step and time); the driver writes the last good
  state first (``<out>.lastgood.nc``).
- Checkpoints every K steps (``<out>.checkpoint.nc``) change nothing: they hold the
  state and what the solvers carry from step to step (Stepper.carried_state), and
  ``resume=True`` continues from one to the same result, bit for bit, as a run without
  checkpoints.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from mps import driver, io
from mps.arrangements import arrangement_sha256, resolve
from mps.diagnostics import heated_from_below
from mps.driver import TIME_EPS, RunStopped, checkpoint_path, lastgood_path
from mps.options import MPSOptions, OptionsError
from mps.particles import build_system
from mps.scene import Scene
from mps.scheme import scheme_for
from mps.stepper import State, Stepper

__all__ = [
    "TIME_EPS",
    "MPSRun",
    "SimulationBlowup",
    "checkpoint_path",
    "lastgood_path",
    "prepare",
    "run_mps",
    "simulate",
]

SOLVER = "mps"
CHECKPOINT_FIELDS = ("x", "y", "u", "v", "p", "T", "C", "q")
SNAPSHOT_FIELDS = ("x", "y", "u", "v", "p", "T")
# A run whose stable time step falls below this fraction of the largest one it has had is
# stopped as blown up: the flow has run away while every value is still finite and every
# particle inside (measured 2026-12-15: two hot_blob runs at N = 10,000 from the lattice
# reached dt = 2.7e-12 and 1.2e-28 at t ~ 0.0024 and stepped for over 12 minutes without
# advancing; legitimate runs here stay within 1e-2 of their largest step: hot_blob's dt
# falls from the diagnostics interval 1e-5 to ~1e-6 at Ra = 1e6 or Courant 0.05).
DT_COLLAPSE = 1e-4
# A stable step within this relative slack of the remaining time lands on the target.
LANDING_SLACK = 1e-9


class SimulationBlowup(RunStopped):
    """The MPS run produced a non-finite value, lost a particle through a wall, or its
    time step collapsed (fields: see mps.driver.RunStopped)."""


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
    if sc.flow:
        names += ["mean_u_over_vrms", "mean_v_over_vrms"]
    if sc.energy:
        names += [f"nusselt_{w}" for w, wall in scene.walls if wall.fixed_temperature]
        if sc.flow and heated_from_below(scene):
            names.append("nusselt_volume")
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


# --------------------------------------------------------------------------- safety


def check_state(stepper: Stepper, state: State) -> SimulationBlowup | None:
    """None if the state is sane, else the stop naming the first bad particle."""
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
            i = int(bad[0])
            return _stop(
                stepper,
                state,
                "non_finite",
                f"particle {i} has a non-finite {name} ({values[i]})",
                i,
                {"field": name},
            )
    for wall, mask in (
        ("left", x < 0.0),
        ("right", x > Lx),
        ("bottom", y < 0.0),
        ("top", y > Ly),
    ):
        bad = np.flatnonzero(mask)
        if bad.size:
            i = int(bad[0])
            return _stop(
                stepper,
                state,
                "left_box",
                f"particle {i} left the box: it crossed the {wall} wall "
                f"(x = {x[i]:.6g}, y = {y[i]:.6g})",
                i,
                {"wall": wall},
            )
    return None


def collapse_stop(stepper: Stepper, state: State, dt: float, largest_dt: float):
    """The stop of a collapsed time step, naming the fastest fluid particle."""
    speed = np.hypot(state.u, state.v)
    k = int(np.argmax(speed))
    detail = (
        f"time step collapsed: stable dt = {dt:.3g} < {DT_COLLAPSE:g} x the run's largest "
        f"{largest_dt:.3g}; fastest fluid particle {k} at (x = {state.x[k]:.6g}, "
        f"y = {state.y[k]:.6g}), speed {speed[k]:.3g}, before the step"
    )
    details = {"stable_dt": dt, "largest_dt": largest_dt, "speed": float(speed[k])}
    return _stop(stepper, state, "dt_collapse", detail, k, details)


def _stop(stepper, state, reason, detail, particle, details) -> SimulationBlowup:
    return SimulationBlowup(
        reason=reason,
        step=state.step,
        time=state.t,
        particle=particle,
        position=(state.x[particle], state.y[particle]),
        detail=detail,
        solver="MPS",
        scene=stepper.system.scene.name,
        details=details,
    )


def landing_step(stable: float, remaining: float) -> tuple[float, bool]:
    """(dt, whether it lands on the target): equal steps, none longer than `stable`, to
    the next output time (or the end).

    dt = remaining / ceil(remaining / stable), recomputed every step: while the stable
    step holds, every step to the target has the same length, and no step is shortened to
    less than half the stable step (remaining / ceil(remaining / stable) > stable / 2 for
    remaining >= stable). The number-density pressure source corrects a position error
    that does not scale with dt, so the velocity carries a correction grad q / dt and any
    change of dt between two steps disturbs it. Full stable steps with the last two split
    evenly (dt cut by up to half in one step before each output) left the snapshot's vrms
    at +357 % and +584 % of the diagnostics around it (benard N = 900 from rest, t = 0.03
    and 0.05); equal steps at -1.6 % and +0.4 % (tests/unit/test_mps_landing.py). A stable
    step that more than doubles between two steps can still leave a landing step shorter
    than half of it.
    """
    # The slack keeps a remaining time of k stable steps plus rounding at k steps.
    if stable >= remaining * (1.0 - LANDING_SLACK):
        return remaining, True
    return remaining / math.ceil(remaining / stable * (1.0 - LANDING_SLACK)), False


# --------------------------------------------------------------------------- the adapter


class MPSRun:
    """The MPS stepper as mps.driver runs it (see the driver's Solver protocol)."""

    title = "MPS"
    exact_diagnostics = False
    input_error = OptionsError

    def __init__(self, stepper: Stepper, initial: State | None = None) -> None:
        self.stepper = stepper
        self.timer = stepper.timer
        self.state = initial if initial is not None else stepper.initial_state()
        self.names = diagnostic_names(stepper)
        self.label = f"mps {stepper.system.scene.name}"
        self.largest_dt = 0.0  # of the run's stable steps (kept in a checkpoint)

    @property
    def t(self) -> float:
        return self.state.t

    @property
    def step(self) -> int:
        return self.state.step

    def advance(self, until: float, *, hard_stop: float, max_steps: int | None) -> None:
        taken = 0
        while max_steps is None or taken < max_steps:
            self._step_towards(hard_stop)
            taken += 1
            if self.state.t == hard_stop or self.state.t >= until * (1.0 - TIME_EPS):
                return

    def _step_towards(self, target: float) -> None:
        stepper, state = self.stepper, self.state
        remaining = target - state.t
        dt = stepper.stable_dt(state)
        if not math.isfinite(dt):
            dt = stepper.system.scene.diagnostics_interval
        self.largest_dt = max(self.largest_dt, dt)
        if dt < DT_COLLAPSE * self.largest_dt:
            raise collapse_stop(stepper, state, dt, self.largest_dt)
        dt, landing = landing_step(dt, remaining)
        new = stepper.step(state, dt)
        if landing:
            new.t = target
        problem = check_state(stepper, new)
        if problem is not None:
            raise problem
        self.state = new

    def diagnostics(self) -> dict[str, float]:
        return self.stepper.diagnostics(self.state, self.names)

    def fields(self) -> dict[str, np.ndarray]:
        return full_fields(self.stepper, self.state)

    def recorded_options(self) -> dict[str, Any]:
        return self.stepper.options.to_dict()

    def dataset(
        self, record: driver.Record, stop_reason: str, timings: Mapping[str, float]
    ) -> xr.Dataset:
        stepper = self.stepper
        names = SNAPSHOT_FIELDS + (("C",) if stepper.scheme.composition else ())
        return io.particle_dataset(
            scene=stepper.system.scene,
            solver=SOLVER,
            options=stepper.options.to_dict(),
            times=np.asarray(record.times),
            fields=record.stacked(names, (stepper.system.n_total,)),
            kind=stepper.system.kind,
            t_diag=np.asarray(record.t_diag),
            diagnostics={
                k: np.asarray(record.diagnostics.get(k, []), dtype=np.float64) for k in self.names
            },
            timings=timings,
            extra_attrs=self._extra_attrs(stop_reason),
        )

    def _extra_attrs(self, stop_reason: str) -> dict[str, Any]:
        stepper = self.stepper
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
            "mps_method": stepper.options.method,
            # The positions' file content ("" for a lattice, hex or jittered start).
            "mps_arrangement_sha256": arrangement_sha256(s.scene, stepper.options) or "",
            "n_fluid": s.n_fluid,
            "n_wall": s.n_wall,
            "n_dummy": s.n_dummy,
            "mps_n0": c.n0_gradient,
            "mps_n0_laplacian": c.n0_laplacian,
            "mps_lambda": c.lam,
            "mps_active_terms": ",".join(stepper.scheme.active_terms),
            "steps": self.state.step,
            "stop_reason": stop_reason,
            "amg_rebuilds": stepper.pressure.rebuilds,
            # The viscous solves' AMG builds (both components; 0 with the Jacobi preconditioner).
            "viscosity_amg_rebuilds": sum(
                p.rebuilds for p in stepper.viscous_preconditioners.values()
            ),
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

    # ------------------------------------------------------------------ checkpoints
    def checkpoint_state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        state = self.state
        arrays = {
            name: getattr(state, name)
            for name in CHECKPOINT_FIELDS
            if getattr(state, name) is not None
        }
        attrs = {
            "t": state.t,
            "step": state.step,
            "ppe_iterations": state.ppe_iterations,
            "ppe_residual": state.ppe_residual,
            "dt": state.dt,
        }
        carried_arrays, carried_attrs = self.stepper.carried_state()
        arrays.update({f"carried_{k}": v for k, v in carried_arrays.items()})
        attrs.update({f"carried_{k}": v for k, v in carried_attrs.items()})
        attrs["largest_dt"] = self.largest_dt
        return arrays, attrs

    def restore(self, arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any]) -> None:
        values = {
            name: np.asarray(arrays[name], dtype=np.float64) if name in arrays else None
            for name in CHECKPOINT_FIELDS
        }
        self.state = State(
            t=float(attrs["t"]),
            step=int(attrs["step"]),
            ppe_iterations=int(attrs["ppe_iterations"]),
            ppe_residual=float(attrs["ppe_residual"]),
            dt=float(attrs["dt"]),
            **values,
        )
        prefix = "carried_"
        if f"{prefix}increments" in attrs:  # else a checkpoint without them: start afresh
            self.stepper.restore_carried_state(
                {k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)},
                {k[len(prefix) :]: v for k, v in attrs.items() if k.startswith(prefix)},
            )
            self.largest_dt = float(attrs["largest_dt"])


# --------------------------------------------------------------------------- runs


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
    """Run a prepared stepper from `initial` (default: the scene's initial state)."""
    options = stepper.options
    return driver.run(
        MPSRun(stepper, initial),
        stepper.system.scene,
        out=out,
        progress=progress,
        resume=resume,
        checkpoint_every=options.checkpoint_every,
        max_steps=options.max_steps,
    )
