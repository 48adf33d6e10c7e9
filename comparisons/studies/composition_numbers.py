"""The composition study's numbers: each run of `rayleigh_taylor` scored against the
grid-converged composition reference, from its run file alone.

Per run (`run_measures`): the first vrms maximum (time, value) and the early growth rate;
at each snapshot time the run shares with the reference, C put on the reference's points
(grid runs: bilinear; particle runs: the nearest particle, which keeps MPS's 0/1 C sharp)
and its L1 difference from the reference's finest level there, and the interface length
on those points; the light volume and the mixed area (0.05 < C < 0.95) on the run's own
cells or particles. Errors (`run_errors`) are against the reference's Richardson estimate
where its levels converge, else against its finest level (said so). Every C difference is
stated beside its floor: the same method's L1 difference on the exact initial field.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import xarray as xr

from comparisons.studies.common import snapshot_at
from comparisons.studies.measures import agreement_label
from mps.io import KIND_FLUID
from mps.scene import Scene
from reference.composition_measures import (
    grid_to_points,
    growth_rate,
    initial_floor,
    interface_length,
    l1_difference,
    light_volume,
    mixed_area,
    particles_to_points,
    points_cell_area,
    vrms_maxima,
)

# The published values (van Keken et al. 1997, as quoted in ../shared/REFERENCE_VALUES.md):
# cross-checks, never targets.
PUBLISHED_FIRST_PEAK = 0.0031
PUBLISHED_FIRST_PEAK_TIME = 208.99
PUBLISHED_GROWTH_RATE = 0.0112
# The study's first maximum is the first overturn: a vrms maximum counts when its prominence
# is at least this fraction of the series' largest value (the reference's own rule,
# reference.composition_measures.VRMS_PEAK_PROMINENCE, keeps every later overturn of smooth
# series; the study reports only the first). Measured on this study's runs (2026-12-17):
# the first overturn stands 0.79 to 0.82 of the largest proud in MPS, 0.96 in the grids;
# start-up bumps reach 0.064 in MPS (the start from rest, t ~ 0.5, N = 616) and 0.0017 in
# FiPy at 32 cells per unit (t = 1 to 2); the grids' second overturn 0.036 to 0.060.
OVERTURN_PROMINENCE = 0.2
# The study's names of the reference's scalars (reference.converged_composition).
REFERENCE_SCALARS = {
    "first_peak": "first_max_vrms",
    "first_peak_time": "first_max_time",
    "growth_rate": "growth_rate",
}


def is_particles(ds: xr.Dataset) -> bool:
    return ds.attrs.get("layout") == "particles"


def snapshot_index(ds: xr.Dataset, t: float) -> int | None:
    """The snapshot of `ds` at time t (to round-off), or None."""
    return snapshot_at(ds["time"].values, t)


def composition_on_points(ds: xr.Dataset, k: int, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """C of snapshot k of a run on the points (x, y) (1-D coordinates of a cell-centre grid):
    the nearest fluid particle for particle runs, bilinear for grid runs."""
    if is_particles(ds):
        fluid = ds["kind"].values == KIND_FLUID
        return particles_to_points(
            ds["x"].values[k, fluid], ds["y"].values[k, fluid], ds["C"].values[k, fluid], x, y
        )
    return grid_to_points(ds["C"].values[k], ds["x"].values, ds["y"].values, x, y)


def own_light_volume_and_mixed_area(ds: xr.Dataset, k: int, Lx: float, Ly: float):
    """(light volume, mixed area) of snapshot k on the run's own cells or particles (each
    particle stands for the box area over the fluid count)."""
    if is_particles(ds):
        fluid = ds["kind"].values == KIND_FLUID
        C = ds["C"].values[k, fluid][None, :]  # one row of particles: the measures' (ny, nx)
        area = Lx * Ly / C.size
        return light_volume(C, area), mixed_area(C, area)
    C = ds["C"].values[k]
    area = points_cell_area(ds["x"].values, ds["y"].values)
    return light_volume(C, area), mixed_area(C, area)


def run_measures(ds: xr.Dataset, ref: xr.Dataset, scene: Scene) -> dict[str, Any]:
    """The measures of one run (see the module docstring), keyed by name; per snapshot time
    t of the reference the names carry `@t`."""
    t, vrms = ds["t_diag"].values, ds["vrms"].values
    maxima = vrms_maxima(t, vrms, prominence=OVERTURN_PROMINENCE)
    out: dict[str, Any] = {
        "first_peak_time": maxima[0].time if maxima else math.nan,
        "first_peak": maxima[0].value if maxima else math.nan,
        "growth_rate": growth_rate(t, vrms),
        "end_time": float(t[-1]),
    }
    x, y = ref["x"].values, ref["y"].values
    cell = points_cell_area(x, y)
    k0 = snapshot_index(ds, 0.0)
    volume0 = math.nan
    if k0 is not None:
        out["C_floor"] = initial_floor(composition_on_points(ds, k0, x, y), x, y, scene)
        volume0 = own_light_volume_and_mixed_area(ds, k0, scene.Lx, scene.Ly)[0]
    for t_ref in ref["time"].values:
        k = snapshot_index(ds, float(t_ref))
        if k is None:
            continue
        tag = f"@{float(t_ref):g}"
        C = composition_on_points(ds, k, x, y)
        out["C_l1" + tag] = float(l1_difference(C, ref["C"].sel(time=t_ref).values, cell))
        out["interface_length" + tag] = interface_length(C, x, y)
        volume, mixed = own_light_volume_and_mixed_area(ds, k, scene.Lx, scene.Ly)
        out["light_volume_drift" + tag] = (volume - volume0) / volume0
        out["mixed_area" + tag] = mixed
    return out


def reference_value(ref: xr.Dataset, name: str) -> tuple[float, str]:
    """The reference's value of the study's scalar `name` and what it is: the Richardson
    estimate where the levels converge, else the finest level's value (said so)."""
    row = ref.sel(scalar=REFERENCE_SCALARS[name])
    richardson = float(row["scalar_richardson"])
    if math.isfinite(richardson):
        return richardson, "Richardson estimate"
    return float(row["scalar_levels"].values[-1]), "finest level (" + str(
        row["scalar_status"].values
    ) + ")"


def run_errors(measures: dict[str, Any], ref: xr.Dataset) -> dict[str, float]:
    """Relative errors of the first maximum's value and time and of the growth rate against
    the reference; the C L1 differences are already errors."""
    errors: dict[str, float] = {}
    for name in REFERENCE_SCALARS:
        value, _ = reference_value(ref, name)
        errors[name] = abs(measures[name] - value) / abs(value)
    for key, value in measures.items():
        if key.startswith("C_l1@"):
            errors[key] = value
    return errors


def first_peak_agreement(rows: list[dict[str, Any]], series: str) -> str:
    """Whether the runs of `series` agree on the first vrms maximum at their two finest
    resolutions (measures.agreement_label): the study page and the verdict both say it."""
    ordered = sorted((r for r in rows if r["series"] == series), key=lambda r: r["resolution"])
    return agreement_label([r["first_peak"] for r in ordered])
