"""The accuracy tier: errors against a grid-converged hot_blob reference may not get worse.

`accuracy_metrics()` measures, against the grid-converged hot_blob reference on the quick
levels (50, 100, 200; `reference.converged`), at the seed's two times:
- the at-particles RMS error of T (`comparisons.studies.measures.at_particle_errors`: the
  reference sampled at every fluid particle) of the seed's method from the lattice at
  N = 2500 and of the best preset (`--method best`, mps.presets; the convergence study's
  series variant) from the jittered lattice at N = 625 and 2500;
- the observed order of the best preset from N = 625 to 2500 (`fit_order` against l0);
- the RMS error of T on the cells of the projection and FiPy references at 50 x 50
  (`grid_error`).

The quick reference is an honest one at these times: its estimated error (Richardson, order
2.0) is 1.5e-4 RMS, 15 times below the smallest error held here; the at-particles floor
(the spline's error on its 50 cells plus its level difference) is 2.2e-3 to 2.5e-3, and the
MPS errors are 2.7 to 22 times above it (measured 2026-12-17, the best preset with the
horizontal-anomaly buoyancy). Made in a temporary folder, it costs 4 to 11 s of the test's
25 to 45 s on this 2-core machine (shared load).

The exact tier (`tests.regression.small_study`) catches every change at round-off; this
tier is one-sided: an error may not grow, and an order may not fall, by more than its
margin, so an improvement passes. `python -m tests.regression.accuracy_study` rewrites the
baseline file; each margin comes from spreads measured by the exact tier's machinery
(`small_study.measure_spread` and `tolerance_from_spreads`, see `write_baseline`).
"""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path
from typing import Any

import xarray as xr

from tests.regression.small_study import (
    SENSITIVITY_TOLERANCE,
    hot_blob_mps_run,
    measure_spread,
    tolerance_from_spreads,
)

BASELINE = Path(__file__).resolve().parent / "baselines" / "accuracy_small.json"
ACCURACY_METRICS = "tests.regression.accuracy_study:accuracy_metrics"
# The seed's method from the lattice at N = 625 stops near t = 0.0034 (a particle crosses
# the top wall, see the stability study), so it runs at the seed's own count only.
SEED_PARTICLES = 2500
BEST_VARIANT_COUNTS = (625, 2500)
GRID_REFERENCES = (("projection", 50), ("fipy", 50))
# The other direct solve of the projection solver (its default is "tridiagonal"): the same
# equations by another rounding path, the grid references' stand-in for another platform.
# They solve directly with serial kernels, so neither the MPS solver tolerance nor the
# thread count moves their errors (measured spreads 0).
OTHER_DIRECT_SOLVE = {"solve": "transform"}
ORDER_MARK = "_order_"  # in the key of an observed order: larger is better


def converged_reference(directory: Path, options: dict[str, Any] | None = None) -> xr.Dataset:
    """The grid-converged hot_blob reference on the quick levels, made in `directory`;
    `options` are the projection solver's (default its own)."""
    from comparisons.studies.common import QUICK_LEVELS
    from reference.converged import load_converged_reference, make_converged_reference

    path = Path(directory) / "converged_hot_blob_quick.nc"
    make_converged_reference(path, levels=QUICK_LEVELS, progress=False, options=options)
    return load_converged_reference(path).load()


def accuracy_metrics(
    reference: xr.Dataset | None = None,
    *,
    tolerance: float | None = None,
    mps_changes: dict[str, Any] | None = None,
    projection_options: dict[str, Any] | None = None,
) -> dict[str, float]:
    """The errors and orders. `reference`: the converged reference (default: made here, in a
    temporary folder, with `projection_options`); `tolerance` overrides the MPS linear-solver
    tolerance (default 1e-8) and `mps_changes` other options of every MPS run;
    `projection_options` are the projection reference's."""
    from comparisons.solvers import run_function
    from comparisons.studies.common import FIGURE_TIMES
    from comparisons.studies.convergence import SERIES_VARIANT_OPTIONS
    from comparisons.studies.measures import at_particle_errors, fit_order, grid_error
    from mps.scene import load_scene

    if reference is None:
        with tempfile.TemporaryDirectory() as directory:
            reference = converged_reference(Path(directory), projection_options)
    changes = dict(mps_changes or {})
    if tolerance is not None:
        changes["tolerance"] = tolerance
    mps_set = [("seed_lattice", SEED_PARTICLES, "lattice", {})]
    mps_set += [("best_jitter", n, "jitter", SERIES_VARIANT_OPTIONS) for n in BEST_VARIANT_COUNTS]
    out: dict[str, float] = {}
    for name, particles, arrangement, variant in mps_set:
        options = {"particles": particles, "arrangement": arrangement, **variant, **changes}
        errors = at_particle_errors(hot_blob_mps_run(**options), reference, FIGURE_TIMES)
        for t in FIGURE_TIMES:
            key = f"mps_{name}_N{particles}_t{t:g}_rms_T_at_particles"
            out[key] = float(errors["rms_T"].sel(time=t))
    l0 = [1.0 / math.sqrt(n) for n in BEST_VARIANT_COUNTS]
    span = "_".join(map(str, BEST_VARIANT_COUNTS))
    for t in FIGURE_TIMES:
        errors = [
            out[f"mps_best_jitter_N{n}_t{t:g}_rms_T_at_particles"] for n in BEST_VARIANT_COUNTS
        ]
        out[f"mps_best_jitter_t{t:g}{ORDER_MARK}{span}"] = fit_order(l0, errors).slope
    scene = load_scene("hot_blob")
    for solver, n in GRID_REFERENCES:
        options = projection_options if solver == "projection" else None
        run = run_function(solver)(scene, (n, n), progress=False, options=options)
        for t in FIGURE_TIMES:
            out[f"{solver}_{n}_t{t:g}_rms_T"] = float(grid_error(run, reference, t)["rms_T"])
    return out


def worsening(key: str, got: float, baseline: float) -> float:
    """How much worse `got` is than `baseline` (negative: better): an error's growth, an
    order's fall. A value that is not finite is infinitely worse."""
    if not math.isfinite(got):
        return math.inf
    return baseline - got if ORDER_MARK in key else got - baseline


def worse_than_baselines(
    got: dict[str, float], stored: dict[str, dict[str, Any]]
) -> list[tuple[float, str, float, float, float]]:
    """(worsening / margin, key, got, baseline, margin) of every quantity, worst first."""
    return sorted(
        (
            (worsening(k, got[k], e["value"]) / e["margin"], k, got[k], e["value"], e["margin"])
            for k, e in stored.items()
        ),
        reverse=True,
    )


def write_baseline() -> None:
    """Values at the default options; spreads over 2 repeats at 1 and 2 Numba threads, against
    MPS solver tolerance 1e-10, and against the projection solver's other direct solve (for
    the converged reference and the projection run); margin = `tolerance_from_spreads`."""
    changes = {
        "solver_tolerance": {"tolerance": SENSITIVITY_TOLERANCE},
        "direct_solve": {"projection_options": OTHER_DIRECT_SOLVE},
    }
    values, spread, sensitivity = measure_spread(ACCURACY_METRICS, changes=changes)
    entries = {}
    for k, v in values.items():
        spreads = {name: sensitivity[name][k] for name in changes}
        entries[k] = {
            "value": v,
            "better": "higher" if ORDER_MARK in k else "lower",
            "spread_runs_and_threads": spread[k],
            **{f"spread_{name}": s for name, s in spreads.items()},
            "margin": tolerance_from_spreads(v, spread[k], *spreads.values()),
        }
    how = (
        "python -m tests.regression.accuracy_study: values at the default options against the "
        "converged hot_blob reference (levels 50, 100, 200); spreads over 2 repeats at "
        "NUMBA_NUM_THREADS = 1 and 2, against MPS solver tolerance 1e-10, and against the "
        "projection solver's other direct solve (transform) for the reference and the "
        "projection run; margin = 10 x the largest spread (at least 1e-11 relative). One-sided: "
        "an error may not grow, an order ('better': 'higher') may not fall, by more than its "
        "margin."
    )
    BASELINE.write_text(
        json.dumps({"how": how, "metrics": entries}, indent=1, sort_keys=True) + "\n"
    )


if __name__ == "__main__":
    write_baseline()
    print(BASELINE)
