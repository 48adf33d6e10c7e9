"""Benchmark of the MPS core on hot_blob (a benchmark, not a test): `make bench`.

For each particle count: wall and CPU time per phase per step, steps per second, the
time of one product with the step's own pressure matrix and the step time as
a multiple of it; the pressure solve's CG iterations per step, its CPU (set-up + solve)
per step in such products, the CPU of one AMG build and the rebuilds in the measured
steps; Numba compile time cold (empty cache, in a subprocess) and cached; the full
hot_blob run at N = 2500. Each for the seed's method and the best preset (mps.presets,
METHODS), whose targets (issue 18) are the ones judged. Then the implicit viscous solve on
rayleigh_taylor: its iterations against Pr, and its two preconditioners in the Stokes limit
(comparisons.bench_viscous). Results go to mps.md and mps.csv.
Timings are wall times on whatever else the machine is running; the load
average at the start and end is recorded beside them.
"""

from __future__ import annotations

import csv
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from comparisons import bench_viscous
from mps.options import MPSOptions
from mps.scene import load_scene

PHASES = (
    "neighbours",
    "assembly",
    "viscosity_solve",
    "ppe_setup",
    "ppe_solve",
    "correction",
    "diffusion_solve",
    "shifting",  # the best preset's Fickian shift (absent from the seed's step)
)
COMPILE_PROBE = """
import time
t0 = time.perf_counter()
from mps.options import MPSOptions
from mps.run import run_mps
from mps.scene import load_scene
run_mps(load_scene("hot_blob"), MPSOptions(particles=400, max_steps=2), progress=False)
print(time.perf_counter() - t0)
"""


def _load() -> float:
    try:
        return os.getloadavg()[0]
    except OSError:
        return math.nan


# The named methods measured (mps.presets); the targets are judged on the best preset's rows.
METHODS = ("seed", "best")
TARGET_METHOD = "best"
# Issue 18's targets: a 40,000 step in its own PPE matrix-vector products; step-time growth
# from 10,000 to 160,000 as a power of N; hot_blob N = 2500 to t = 0.005 in seconds.
TARGET_STEP_MATVECS = 80
TARGET_GROWTH = 1.15
TARGET_FULL_RUN_S = 3.0


def _options(method: str, **values) -> MPSOptions:
    return MPSOptions.from_dict({"method": method, **values})


# Max speed of hot_blob over most of its run (measured 120-170 at N = 2500): the benchmark
# steps use the Courant step at that speed, as a real run does, rather than the start-up step.
TYPICAL_SPEED = 150.0


def measure_steps(n: int, steps: int, warmup: int = 2, method: str = "seed") -> dict[str, float]:
    """Per-step phase times of hot_blob at N = n, from rest after `warmup` steps.

    dt = min(stable dt, C l0 / TYPICAL_SPEED). The AMG set-up of the warm-up steps is
    not counted (hierarchies are reused for about 25 steps in a run; see ppe_setup in
    the full-run line).
    """
    from mps.run import prepare

    stepper = prepare(load_scene("hot_blob"), _options(method, particles=n))
    state = stepper.initial_state()
    typical_dt = stepper.options.courant * stepper.system.l0 / TYPICAL_SPEED
    for _ in range(warmup):
        state = stepper.step(state, min(stepper.stable_dt(state), typical_dt))
    timer = stepper.timer
    # CPU of one AMG set-up, from the builds of the warm-up steps (at least the first).
    setup_cpu = timer.cpu_seconds.get("ppe_setup", 0.0) / max(timer.calls.get("ppe_setup", 0), 1)
    rebuilds_before = getattr(stepper.pressure, "rebuilds", 0)
    timer.seconds.clear()
    timer.cpu_seconds.clear()
    timer.calls.clear()
    iterations = []
    t0 = time.perf_counter()
    c0 = time.process_time()
    for _ in range(steps):
        state = stepper.step(state, min(stepper.stable_dt(state), typical_dt))
        iterations.append(state.ppe_iterations)
    step_time = (time.perf_counter() - t0) / steps
    step_cpu = (time.process_time() - c0) / steps
    A = stepper.last_pressure_matrix
    v = np.ones(A.shape[0])
    reps = max(5, int(2e7 // max(A.nnz, 1)))
    walls, cpus = [], []
    for _ in range(5):  # the median of five batches: one slow batch on a shared machine
        t1 = time.perf_counter()
        c1 = time.process_time()
        for _ in range(reps):
            A @ v
        walls.append((time.perf_counter() - t1) / reps)
        cpus.append((time.process_time() - c1) / reps)
    matvec = float(np.median(walls))
    matvec_cpu = float(np.median(cpus))
    row = {
        "method": method,
        "particles": n,
        "total_particles": stepper.system.n_total,
        "ppe_unknowns": A.shape[0],
        "ppe_nonzeros": A.nnz,
        "steps_measured": steps,
        "step_s": step_time,
        "steps_per_s": 1.0 / step_time,
        "ppe_iterations_mean": float(np.mean(iterations)),
        "matvec_s": matvec,
        "step_in_matvecs": step_time / matvec,
        # Process (CPU) times: on a shared machine the wall times mostly measure the others.
        "step_cpu_s": step_cpu,
        "matvec_cpu_s": matvec_cpu,
        "step_in_matvecs_cpu": step_cpu / matvec_cpu,
    }
    ppe_cpu = (
        timer.cpu_seconds.get("ppe_setup", 0.0) + timer.cpu_seconds.get("ppe_solve", 0.0)
    ) / steps
    row["ppe_cpu_s"] = ppe_cpu
    row["ppe_in_matvecs_cpu"] = ppe_cpu / matvec_cpu
    row["amg_build_cpu_s"] = setup_cpu
    row["amg_build_in_matvecs_cpu"] = setup_cpu / matvec_cpu
    row["ppe_rebuilds"] = getattr(stepper.pressure, "rebuilds", 0) - rebuilds_before
    for phase in PHASES:
        row[f"{phase}_s"] = timer.seconds.get(phase, 0.0) / steps
        row[f"{phase}_cpu_s"] = timer.cpu_seconds.get(phase, 0.0) / steps
    row["other_s"] = step_time - sum(row[f"{p}_s"] for p in PHASES)
    row["other_cpu_s"] = step_cpu - sum(row[f"{p}_cpu_s"] for p in PHASES)
    return row


# The implicit viscous solve at the Rayleigh-Taylor benchmark's Pr (the scene's, 1) and at
# hot_blob's Pr = 7 and a high Pr: its BiCGSTAB (Jacobi) iterations grow with dt Pr / l0^2.
VISCOSITY_PRANDTL = (1.0, 7.0, 1000.0)


def measure_viscosity(n: int, prandtl: float, steps: int = 5, warmup: int = 2) -> dict[str, float]:
    """Viscous-solve iterations and share of the step of rayleigh_taylor at N = n and Pr,
    from rest after `warmup` steps, at the stable step (set by the body force from rest)."""
    from mps.run import prepare

    stepper = prepare(
        load_scene("rayleigh_taylor", [f"physics.Pr={prandtl!r}"]),
        MPSOptions(particles=n, arrangement="hex"),
    )
    dt, iterations, step_s = bench_viscous.timed_steps(stepper, warmup, steps)
    viscosity_s = stepper.timer.seconds.get("viscosity_solve", 0.0) / steps
    return {
        "particles": stepper.system.n_fluid,
        "prandtl": prandtl,
        "dt": dt,
        "viscous_number": dt * prandtl / stepper.system.l0**2,
        "iterations": float(np.mean(iterations)),
        "step_s": step_s,
        "viscosity_share": viscosity_s / step_s,
    }


def _probe_seconds(env: dict[str, str]) -> float:
    """Seconds of import + first two steps at N = 400 in a subprocess with environment `env`."""
    result = subprocess.run(
        [sys.executable, "-c", COMPILE_PROBE], env=env, check=True, capture_output=True, text=True
    )
    return float(result.stdout.split()[-1])


def compile_times() -> tuple[float, float]:
    """(cold, cached) seconds for import + first two steps at N = 400, each in a subprocess."""
    with tempfile.TemporaryDirectory() as empty:
        cold = _probe_seconds(dict(os.environ, NUMBA_CACHE_DIR=empty))
    env = dict(os.environ)
    _probe_seconds(env)  # make sure the cache is filled
    return cold, _probe_seconds(env)


def full_run(n: int = 2500, method: str = "seed") -> dict[str, float]:
    from mps.run import run_mps

    scene = load_scene("hot_blob")
    run_mps(scene, _options(method, particles=400, max_steps=2), progress=False)  # compiled
    t0 = time.perf_counter()
    c0 = time.process_time()
    ds = run_mps(scene, _options(method, particles=n), progress=False)
    wall = time.perf_counter() - t0
    return {
        "method": method,
        "wall_s": wall,
        "cpu_s": time.process_time() - c0,
        "steps": int(ds.attrs["steps"]),
        # Over every step (the ppe_iterations variable holds only the diagnostics samples).
        "ppe_iterations_mean": float(ds.attrs["ppe_iterations_mean"]),
        "ppe_residual_max": float(ds.attrs["ppe_residual_max"]),
        "amg_rebuilds": int(ds.attrs.get("amg_rebuilds", -1)),
    }


def run_bench(out_dir: Path, quick: bool = False) -> Path:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    load_start = _load()
    counts = [2500, 10000, 40000] + ([] if quick else [160000])
    steps = {2500: 20, 10000: 10, 40000: 5, 160000: 3}
    cold, cached = compile_times()
    rows = [measure_steps(n, steps[n], method=m) for m in METHODS for n in counts]
    runs = {m: full_run(method=m) for m in METHODS}
    viscous = [measure_viscosity(n, pr) for n in (2500, 10000) for pr in VISCOSITY_PRANDTL]
    preconditioners = bench_viscous.measure()
    load_end = _load()
    csv_path = out_dir / "mps.csv"
    with csv_path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    top = counts[-1]
    growth: dict[str, tuple[float, float]] = {}
    for m in METHODS:
        by = {r["particles"]: r for r in rows if r["method"] == m}
        growth[m] = tuple(
            math.log(by[top][key] / by[10000][key]) / math.log(top / 10000)
            for key in ("step_s", "step_cpu_s")
        )
    target = {r["particles"]: r for r in rows if r["method"] == TARGET_METHOD}
    run = runs[TARGET_METHOD]
    seed_40k = next(r for r in rows if r["method"] == "seed" and r["particles"] == 40000)
    lines = [
        "# MPS core benchmark: hot_blob",
        "",
        f"Load average (1 min) at start {load_start:.2f}, at end {load_end:.2f} on "
        f"{os.cpu_count()} cores; wall times, so a loaded machine inflates them.",
        "",
        "| method | N | particles (all) | PPE nnz | step (s) | steps/s | PPE its | matvec (ms) | "
        "step / matvec | " + " | ".join(p.replace("_", " ") for p in PHASES) + " | other |",
        "|" + "---|" * (10 + len(PHASES)),
    ]
    for r in rows:
        phases = " | ".join(f"{1e3 * r[f'{p}_s']:.1f}" for p in PHASES)
        lines.append(
            f"| {r['method']} | {r['particles']} | {r['total_particles']} | {r['ppe_nonzeros']} | "
            f"{r['step_s']:.4f} | {r['steps_per_s']:.2f} | {r['ppe_iterations_mean']:.1f} | "
            f"{1e3 * r['matvec_s']:.3f} | {r['step_in_matvecs']:.0f} | {phases} | "
            f"{1e3 * r['other_s']:.1f} |"
        )
    lines += [
        "",
        "Phase columns are milliseconds per step (wall).",
        "",
        "| method | N | step CPU (s) | matvec CPU (ms) | step / matvec (CPU) | PPE its | "
        "PPE solve / matvec (CPU) | AMG set-up (ms, matvecs) | AMG rebuilds in the steps | "
        + " | ".join(p.replace("_", " ") for p in PHASES)
        + " | other |",
        "|" + "---|" * (10 + len(PHASES)),
        *(
            f"| {r['method']} | {r['particles']} | {r['step_cpu_s']:.4f} | "
            f"{1e3 * r['matvec_cpu_s']:.3f} | "
            f"{r['step_in_matvecs_cpu']:.0f} | {r['ppe_iterations_mean']:.1f} | "
            f"{r['ppe_in_matvecs_cpu']:.1f} | {1e3 * r['amg_build_cpu_s']:.1f} "
            f"({r['amg_build_in_matvecs_cpu']:.0f}) | {r['ppe_rebuilds']} of "
            f"{r['steps_measured']} | "
            + " | ".join(f"{1e3 * r[f'{p}_cpu_s']:.1f}" for p in PHASES)
            + f" | {1e3 * r['other_cpu_s']:.1f} |"
            for r in rows
        ),
        "",
        "CPU table: phase columns are CPU milliseconds per step; the PPE solve column is the "
        "CPU of ppe_setup + ppe_solve per step over the CPU of one product with the step's "
        "pressure matrix; AMG set-up is the CPU of one hierarchy build (from the warm-up steps).",
        "",
        f"Numba compile (import + 2 steps at N = 400): cold {cold:.1f} s, cached {cached:.1f} s.",
        "",
        "## Targets",
        "",
        f"Judged on the {TARGET_METHOD} preset's rows (issue 18); the seed's method beside it.",
        "",
        "| target | measured | seed's method | met |",
        "|---|---|---|---|",
        f"| step time grows no faster than N^{TARGET_GROWTH} from 10,000 to {top:,} | "
        f"N^{growth[TARGET_METHOD][0]:.2f} | N^{growth['seed'][0]:.2f} | "
        f"{'yes' if growth[TARGET_METHOD][0] <= TARGET_GROWTH else 'no'} |",
        f"| the same on CPU time | N^{growth[TARGET_METHOD][1]:.2f} | N^{growth['seed'][1]:.2f} | "
        f"{'yes' if growth[TARGET_METHOD][1] <= TARGET_GROWTH else 'no'} |",
        f"| a 40,000 step costs <= {TARGET_STEP_MATVECS} of its own PPE matvecs | "
        f"{target[40000]['step_in_matvecs']:.0f} | "
        f"{seed_40k['step_in_matvecs']:.0f} | "
        f"{'yes' if target[40000]['step_in_matvecs'] <= TARGET_STEP_MATVECS else 'no'} |",
        f"| the same on CPU time | {target[40000]['step_in_matvecs_cpu']:.0f} | - | "
        f"{'yes' if target[40000]['step_in_matvecs_cpu'] <= TARGET_STEP_MATVECS else 'no'} |",
        f"| (of which the PPE set-up + solve, CPU) | {target[40000]['ppe_in_matvecs_cpu']:.0f} "
        "| - | - |",
        f"| hot_blob N = 2500 to t = 0.005 at most {TARGET_FULL_RUN_S:g} s after compilation | "
        f"{run['wall_s']:.1f} s ({run['steps']} steps, mean PPE iterations "
        f"{run['ppe_iterations_mean']:.1f}, {run['amg_rebuilds']} AMG builds, largest PPE "
        f"residual {run['ppe_residual_max']:.1e}) | {runs['seed']['wall_s']:.1f} s "
        f"({runs['seed']['steps']} steps) | "
        f"{'yes' if run['wall_s'] <= TARGET_FULL_RUN_S else 'no'} |",
        f"| the same on CPU time | {run['cpu_s']:.1f} s | {runs['seed']['cpu_s']:.1f} s | "
        f"{'yes' if run['cpu_s'] <= TARGET_FULL_RUN_S else 'no'} |",
        "",
        "## The implicit viscous solve (rayleigh_taylor, hexagonal lattice, from rest)",
        "",
        "Iterations of the last viscous BiCGSTAB solve per step (v component, Jacobi "
        "preconditioner) at the stable step, which from rest is set by the body force, "
        "sqrt(C l0 / (Pr Ra |B|)).",
        "",
        "| N | Pr | dt | dt Pr / l0^2 | viscous iterations | step (s) | viscous share of step |",
        "|---|---|---|---|---|---|---|",
        *(
            f"| {r['particles']} | {r['prandtl']:g} | {r['dt']:.3g} | {r['viscous_number']:.3g} "
            f"| {r['iterations']:.0f} | {r['step_s']:.4f} | {r['viscosity_share']:.0%} |"
            for r in viscous
        ),
        "",
        *bench_viscous.markdown(preconditioners),
        "",
        f'Regenerate: `python -c "from comparisons.bench_mps import run_bench; '
        f"run_bench(__import__('pathlib').Path('{out_dir}'), quick={quick})\"`",
    ]
    md = out_dir / "mps.md"
    md.write_text("\n".join(lines) + "\n")
    return md


if __name__ == "__main__":
    quick = "--quick" in sys.argv
    print(run_bench(Path("reports/bench"), quick=quick))
