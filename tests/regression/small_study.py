"""A small version of the arrangement study whose key metrics CI holds as baselines.

`small_study_metrics()` runs hot_blob with MPS at N = 2500 from the lattice and
the jittered lattice, and the projection reference at 50 x 50, and returns the
metrics the report leads with. `python -m tests.regression.small_study` rewrites
the baseline file, with each quantity's tolerance derived from the spread
measured between repeated runs at 1 and 2 Numba threads (see `measure_spread`).
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

BASELINE = Path(__file__).resolve().parent / "baselines" / "arrangement_small.json"
# N = 625 (and 400) stops: a particle crosses the top wall near t = 0.0034 (a stability
# finding, see the stability study), so the regression runs the seed's own count.
PARTICLES = 2500
GRID = 50
TIMES = (0.0025, 0.005)
# A tolerance is SPREAD_FACTOR times the larger of two measured spreads: between repeated
# runs at 1 and 2 Numba threads, and between linear-solver tolerances 1e-8 and 1e-10. The
# second stands in for other platforms and library versions, which change the Krylov path
# (rounding, AMG hierarchy) but not the solver tolerance; one machine cannot show them.
SPREAD_FACTOR = 10.0
SENSITIVITY_TOLERANCE = 1e-10
# The smallest spread a tolerance is derived from, relative to the value: round-off of a
# quantity after a run's hundred-odd steps. Measured: the projection solver's two direct
# solves ("tridiagonal", "transform") change its 50-cell error against the converged
# reference by 1.1e-12 relative (tests.regression.accuracy_study).
RELATIVE_SPREAD_FLOOR = 1e-12
SMALL_STUDY_METRICS = "tests.regression.small_study:small_study_metrics"


def small_study_metrics(tolerance: float | None = None) -> dict[str, float]:
    """The metrics; `tolerance` overrides the MPS linear-solver tolerance (default 1e-8)."""
    from comparisons import metrics
    from comparisons.interpolate import particle_run_to_grid
    from comparisons.mismatch import field_mismatch
    from mps.io import KIND_FLUID
    from mps.scene import load_scene
    from reference.projection import run_projection

    scene = load_scene("hot_blob")
    reference = run_projection(scene, GRID, progress=False)
    out: dict[str, float] = {}
    for arrangement in ("lattice", "jitter"):
        chosen = {"particles": PARTICLES, "arrangement": arrangement}
        if tolerance is not None:
            chosen["tolerance"] = tolerance
        ds = hot_blob_mps_run(**chosen)
        fluid = ds["kind"].values == KIND_FLUID
        T_grid = particle_run_to_grid(
            ds, reference["x"].values, reference["y"].values, "linear", "T", TIMES
        )
        for t in TIMES:
            k = int(np.argmin(np.abs(ds["time"].values - t)))
            x, y, T = (ds[n].values[k, fluid] for n in ("x", "y", "T"))
            key = f"{arrangement}_t{t:g}"
            out[f"{key}_centroid_height"] = metrics.hot_centroid_height(x, y, T)
            out[f"{key}_max_T"] = float(T.max())
            out[f"{key}_kinetic_energy"] = metrics.energy_metrics_from_fields(ds, t)[
                "kinetic_energy"
            ]
            out[f"{key}_rms_T_vs_projection"] = field_mismatch(T_grid, reference, t)["rms_T"]
        out[f"{arrangement}_steps"] = float(ds.attrs["steps"])
    for t in TIMES:
        k = int(np.argmin(np.abs(reference["time"].values - t)))
        out[f"projection_t{t:g}_centroid_height"] = metrics.hot_centroid_height(
            reference["x"].values, reference["y"].values, reference["T"].values[k]
        )
    return out


@functools.cache
def _cached_mps_run(options_json: str) -> xr.Dataset:
    from mps.options import MPSOptions
    from mps.run import run_mps
    from mps.scene import load_scene

    options = MPSOptions.from_dict(json.loads(options_json))
    return run_mps(load_scene("hot_blob"), options, progress=False)


def hot_blob_mps_run(**options: Any) -> xr.Dataset:
    """An MPS run of hot_blob with these options (mps.options defaults for the rest), made
    once per process and set of full options: both tiers run the seed's method at N = 2500
    from the lattice, and a pytest session runs both tiers in one process. Read-only."""
    from mps.options import MPSOptions

    full = MPSOptions.from_dict(options).to_dict()
    return _cached_mps_run(json.dumps(full, sort_keys=True))


def metrics_in_subprocess(
    threads: int, metrics: str = SMALL_STUDY_METRICS, **arguments: Any
) -> dict[str, float]:
    """`metrics` ("module:function") called with `arguments` in a fresh interpreter at
    NUMBA_NUM_THREADS = `threads` (the thread count is fixed when Numba starts)."""
    module, function = metrics.split(":")
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads), OPENBLAS_NUM_THREADS="1")
    code = f"import json; from {module} import {function} as m; "
    code += f"print(json.dumps(m(**{arguments!r})))"
    root = Path(__file__).resolve().parents[2]
    result = subprocess.run(
        [sys.executable, "-c", code], env=env, cwd=root, capture_output=True, text=True, check=True
    )
    return json.loads(result.stdout.strip().splitlines()[-1])


def measure_spread(
    metrics: str = SMALL_STUDY_METRICS,
    repeats: int = 2,
    changes: dict[str, dict[str, Any]] | None = None,
) -> tuple[dict[str, float], dict[str, float], dict[str, dict[str, float]]]:
    """Values (first run), the spread over repeats at 1 and 2 threads, and for each harmless
    change (name: keyword arguments of `metrics`; default: the solver tolerance 1e-10) the
    difference it makes to each value."""
    if changes is None:
        changes = {"solver_tolerance": {"tolerance": SENSITIVITY_TOLERANCE}}
    runs = [metrics_in_subprocess(threads, metrics) for threads in (1, 2) for _ in range(repeats)]
    values = runs[0]
    spread = {k: max(abs(r[k] - values[k]) for r in runs) for k in values}
    sensitivity = {}
    for name, arguments in changes.items():
        changed = metrics_in_subprocess(1, metrics, **arguments)
        sensitivity[name] = {k: abs(changed[k] - values[k]) for k in values}
    return values, spread, sensitivity


def tolerance_from_spreads(value: float, *spreads: float) -> float:
    """SPREAD_FACTOR times the largest measured spread, at least RELATIVE_SPREAD_FLOOR |value|."""
    return SPREAD_FACTOR * max(*spreads, RELATIVE_SPREAD_FLOOR * abs(value))


def write_baseline() -> None:
    values, spread, changes = measure_spread()
    sensitivity = changes["solver_tolerance"]
    entries = {
        k: {
            "value": v,
            "spread_runs_and_threads": spread[k],
            "spread_solver_tolerance": sensitivity[k],
            "tolerance": tolerance_from_spreads(v, spread[k], sensitivity[k]),
        }
        for k, v in values.items()
    }
    BASELINE.write_text(
        json.dumps(
            {
                "how": "python -m tests.regression.small_study: values at the default solver "
                "tolerance; spreads over 2 repeats at NUMBA_NUM_THREADS = 1 and 2, and against "
                "solver tolerance 1e-10; tolerance = 10 x the larger spread (at least 1e-11 "
                "relative)",
                "metrics": entries,
            },
            indent=1,
            sort_keys=True,
        )
        + "\n"
    )


if __name__ == "__main__":
    write_baseline()
    print(BASELINE)
