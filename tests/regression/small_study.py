"""A small version of the arrangement study whose key metrics CI holds as baselines.

`small_study_metrics()` runs hot_blob with MPS at N = 625 from the lattice and
the jittered lattice, and the projection reference at 50 x 50, and returns the
metrics the report leads with. `python -m tests.regression.small_study` rewrites
the baseline file, with each quantity's tolerance derived from the spread
measured between repeated runs at 1 and 2 Numba threads (see `measure_spread`).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

BASELINE = Path(__file__).resolve().parent / "baselines" / "arrangement_small.json"
PARTICLES = 625
GRID = 50
TIMES = (0.0025, 0.005)
# A tolerance is this many times the spread measured between runs and thread counts,
# and never below the floor (relative), which covers platform-level rounding (BLAS,
# libm) the spread on one machine cannot show.
SPREAD_FACTOR = 10.0
RELATIVE_FLOOR = 1e-6


def small_study_metrics() -> dict[str, float]:
    from comparisons import metrics
    from comparisons.interpolate import particle_run_to_grid
    from mps.io import KIND_FLUID
    from mps.options import MPSOptions
    from mps.run import run_mps
    from mps.scene import load_scene
    from reference.projection import run_projection

    scene = load_scene("hot_blob")
    reference = run_projection(scene, GRID, progress=False)
    out: dict[str, float] = {}
    for arrangement in ("lattice", "jitter"):
        options = MPSOptions.from_dict({"particles": PARTICLES, "arrangement": arrangement})
        ds = run_mps(scene, options, progress=False)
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
            out[f"{key}_rms_T_vs_projection"] = metrics.field_mismatch(T_grid, reference, t)[
                "rms_T"
            ]
        out[f"{arrangement}_steps"] = float(ds.attrs["steps"])
    for t in TIMES:
        k = int(np.argmin(np.abs(reference["time"].values - t)))
        out[f"projection_t{t:g}_centroid_height"] = metrics.hot_centroid_height(
            reference["x"].values, reference["y"].values, reference["T"].values[k]
        )
    return out


def _metrics_in_subprocess(threads: int) -> dict[str, float]:
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads), OPENBLAS_NUM_THREADS="1")
    code = "import json; from tests.regression.small_study import small_study_metrics as m; "
    code += "print(json.dumps(m()))"
    root = Path(__file__).resolve().parents[2]
    result = subprocess.run(
        [sys.executable, "-c", code], env=env, cwd=root, capture_output=True, text=True, check=True
    )
    return json.loads(result.stdout.strip().splitlines()[-1])


def measure_spread(repeats: int = 2) -> tuple[dict[str, float], dict[str, float]]:
    """Values (first run) and the largest difference over repeats at 1 and 2 threads."""
    runs = [_metrics_in_subprocess(threads) for threads in (1, 2) for _ in range(repeats)]
    values = runs[0]
    spread = {k: max(abs(r[k] - values[k]) for r in runs) for k in values}
    return values, spread


def write_baseline() -> None:
    values, spread = measure_spread()
    entries = {
        k: {
            "value": v,
            "measured_spread": spread[k],
            "tolerance": max(SPREAD_FACTOR * spread[k], RELATIVE_FLOOR * abs(v)),
        }
        for k, v in values.items()
    }
    BASELINE.write_text(
        json.dumps(
            {
                "how": "python -m tests.regression.small_study (spread over 2 repeats at "
                "NUMBA_NUM_THREADS = 1 and 2; tolerance = max(10 x spread, 1e-6 x |value|))",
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
