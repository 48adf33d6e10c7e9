"""Benchmark of the implicit viscous solve's preconditioners in the Stokes limit (a benchmark,
not a test; part of `make bench`).

On `rayleigh_taylor` with the stokes preset (the composition study's MPS method closest to the
reference) the viscous solve takes 60-80 % of every step with the Jacobi preconditioner, whose
BiCGSTAB needs more iterations as the particles get finer. The option
viscosity_preconditioner = "amg" (mps.viscous_amg) replaces it by a reused AMG V-cycle. This
runs the same steps with each, one after the other in one process: the viscous solve's
iterations per solve (v component), its time and its hierarchy builds per step, and the step.
Wall times on whatever else the machine runs (the bench records its load).
"""

from __future__ import annotations

import time

import numpy as np

from mps.options import MPSOptions
from mps.scene import load_scene

SCENE = "rayleigh_taylor"
PRECONDITIONERS = ("jacobi", "amg")
WARMUP_STEPS = 5
STEPS = {2500: 60, 10000: 30}


def timed_steps(stepper, warmup: int, steps: int, on_start=None):
    """`warmup` steps from rest at the stable step, then `steps` at the stable step of that
    state, timed (the stepper's phase timer cleared between, `on_start` called there):
    (dt, the viscous solve's iterations of each timed step, wall seconds per timed step)."""
    state = stepper.initial_state()
    for _ in range(warmup):
        state = stepper.step(state, stepper.stable_dt(state))
    stepper.timer.seconds.clear()
    stepper.timer.calls.clear()
    if on_start is not None:
        on_start()
    iterations = []
    dt = stepper.stable_dt(state)
    t0 = time.perf_counter()
    for _ in range(steps):
        state = stepper.step(state, dt)
        iterations.append(stepper.implicit_iterations.get("viscosity_solve", 0))
    return dt, iterations, (time.perf_counter() - t0) / steps


def measure_preconditioner(n: int, preconditioner: str) -> dict[str, float]:
    """One row: STEPS[n] steps of rayleigh_taylor (stokes preset, hexagonal lattice) from rest
    after WARMUP_STEPS, with the given viscous preconditioner."""
    from mps.run import prepare

    options = MPSOptions.from_dict(
        {
            "method": "stokes",
            "particles": n,
            "arrangement": "hex",
            "viscosity_preconditioner": preconditioner,
        }
    )
    stepper = prepare(load_scene(SCENE), options)
    steps = STEPS[n]
    builds = []
    dt, iterations, step_s = timed_steps(
        stepper,
        WARMUP_STEPS,
        steps,
        on_start=lambda: builds.append(
            sum(p.rebuilds for p in stepper.viscous_preconditioners.values())
        ),
    )
    timer = stepper.timer
    return {
        "particles": stepper.system.n_fluid,
        "preconditioner": preconditioner,
        "viscous_number": dt * stepper.scheme.Pr / stepper.system.l0**2,
        "iterations": float(np.mean(iterations)),
        "viscosity_ms": 1e3 * timer.seconds.get("viscosity_solve", 0.0) / steps,
        "builds": sum(p.rebuilds for p in stepper.viscous_preconditioners.values()) - builds[0],
        "step_s": step_s,
    }


def measure(counts=(2500, 10000)) -> list[dict[str, float]]:
    return [measure_preconditioner(n, p) for n in counts for p in PRECONDITIONERS]


def markdown(rows: list[dict[str, float]]) -> list[str]:
    """The bench page's section, each AMG row beside the Jacobi row of its N."""
    jacobi = {r["particles"]: r for r in rows if r["preconditioner"] == "jacobi"}
    counts = ", ".join(f"{s} at N = {n:,}" for n, s in STEPS.items())
    lines = [
        "## The viscous solve's preconditioner in the Stokes limit (rayleigh_taylor, stokes "
        "preset)",
        "",
        f"{WARMUP_STEPS} steps from rest, then {counts} with each preconditioner "
        "(comparisons.bench_viscous; viscosity_preconditioner, mps.viscous_amg). Iterations: "
        "the v component's BiCGSTAB per solve; times per step (the viscous solve's includes its "
        "AMG builds); builds: those in the measured steps, both components (the hierarchy is "
        "reused from step to step).",
        "",
        "| N | dt Pr / l0^2 | preconditioner | viscous iterations | viscous solve (ms) | "
        "AMG builds | step (s) | step against Jacobi |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        base = jacobi.get(r["particles"])
        ratio = f"{r['step_s'] / base['step_s']:.2f}x" if base else "-"
        lines.append(
            f"| {r['particles']} | {r['viscous_number']:.0f} | {r['preconditioner']} | "
            f"{r['iterations']:.1f} | {r['viscosity_ms']:.1f} | {r['builds']} | "
            f"{r['step_s']:.4f} | {ratio} |"
        )
    return lines
