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
from scipy.signal import find_peaks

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


# After the first overturn: the second vrms maximum is ASPECT's test of convergence from a
# sharp against a smoothed interface. The study reads it, for every run with one rule and up to
# the end of LATE_WINDOW (where its MPS runs end), as the most prominent vrms maximum after the
# first overturn (scipy's peak prominence, as a fraction of the series' largest vrms), because
# the reference's rule (the next maximum of prominence >= 1e-3) picks up MPS's step-to-step
# wiggles beside the first peak. It counts as a second overturn when it stands at least
# SECOND_OVERTURN_PROMINENCE proud. Measured on this study's runs up to t = 1000 (2026-12-17):
# the smoothed reference's second maximum stands 0.058 / 0.089 / 0.093 on 64 / 128 / 256 cells
# per unit (t = 913 / 876 / 874); the sharp one's 0.036 / 0.069 at 64 / 128 (t = 432 / 904)
# and 0.001 at 256 (its maximum at t = 924 has not fallen by t = 1000); FiPy's (sharp) 0.060 /
# 0.037 at 32 / 64; the stokes preset's most prominent later bumps 0.004 to 0.020 (N = 625 and
# 2,500, both interfaces, the study's runs; 0.006 to 0.026 in probe runs with other snapshot
# times).
# And the mean vrms over LATE_WINDOW, a statistic of the later flow that needs no peak: over
# the smoothed reference's levels 6.53e-4 / 6.63e-4 / 6.67e-4, over the sharp ones 5.03e-4 /
# 7.85e-4 / 5.43e-4. An MPS run's later flow is sensitive to its step sequence: the stokes
# preset rerun with snapshots at other times (so other landing steps) has the same first
# maximum to 4 digits but a mean vrms 0.9 % (smoothed) and 9 % (sharp) away at N = 625, 1.0 %
# and 1.0 % at 2,500, and its most prominent later maximum elsewhere (sharp: t = 882 instead
# of 755 at 625, 841 instead of 908 at 2,500; 2026-12-17).
SECOND_OVERTURN_PROMINENCE = 0.03
LATE_WINDOW = (500.0, 1000.0)


def later_maximum(t: np.ndarray, vrms: np.ndarray) -> dict[str, float]:
    """The most prominent vrms maximum after the first overturn (OVERTURN_PROMINENCE):
    `later_max_time`, `later_max` (the sample's values) and `later_max_prominence` (its
    prominence over the series' largest vrms); and, if it stands at least
    SECOND_OVERTURN_PROMINENCE proud, the same time and value as `second_overturn_time` and
    `second_overturn`. NaN where there is none."""
    t = np.asarray(t, dtype=np.float64)
    vrms = np.asarray(vrms, dtype=np.float64)
    names = ("later_max_time", "later_max", "later_max_prominence", "second_overturn_time")
    none = {name: math.nan for name in names + ("second_overturn",)}
    keep = np.isfinite(t) & np.isfinite(vrms)
    t, vrms = t[keep], vrms[keep]
    if vrms.size < 3:
        return none
    # The peaks and prominences of vrms_maxima's own rule (scipy's find_peaks), so that the
    # first overturn here is the sample vrms_maxima refines.
    peaks, props = find_peaks(vrms, prominence=0.0)
    fractions = props["prominences"] / float(np.max(vrms))
    overturns = np.flatnonzero(fractions >= OVERTURN_PROMINENCE)
    if overturns.size == 0:
        return none
    later = [(fractions[j], peaks[j]) for j in range(overturns[0] + 1, peaks.size)]
    if not later:
        return none
    fraction, k = max(later)
    counts = fraction >= SECOND_OVERTURN_PROMINENCE
    return {
        "later_max_time": float(t[k]),
        "later_max": float(vrms[k]),
        "later_max_prominence": float(fraction),
        "second_overturn_time": float(t[k]) if counts else math.nan,
        "second_overturn": float(vrms[k]) if counts else math.nan,
    }


def window_mean(t: np.ndarray, vrms: np.ndarray, window: tuple[float, float] = LATE_WINDOW):
    """The time average of vrms over `window` (trapezoid rule over the samples inside it);
    NaN if the series does not cover the window."""
    t = np.asarray(t, dtype=np.float64)
    vrms = np.asarray(vrms, dtype=np.float64)
    start, end = window
    inside = (t >= start) & (t <= end) & np.isfinite(vrms)
    # Covered: samples within 1 time unit (two diagnostics intervals of rayleigh_taylor) of
    # both ends.
    if np.count_nonzero(inside) < 2 or t[inside][0] > start + 1.0 or t[inside][-1] < end - 1.0:
        return math.nan
    ti, vi = t[inside], vrms[inside]
    return float(np.trapezoid(vi, ti) / (ti[-1] - ti[0]))


def after_overturn_measures(t: np.ndarray, vrms: np.ndarray) -> dict[str, float]:
    """The first overturn (`first_peak_time`, `first_peak`: run_measures' rule) and
    `later_maximum`, both up to the end of LATE_WINDOW (where the study's MPS runs end, so that
    every run is read over the same times), and the mean vrms over LATE_WINDOW
    (`late_mean_vrms`)."""
    t = np.asarray(t, dtype=np.float64)
    until = t <= LATE_WINDOW[1] + 1e-9
    vrms = np.asarray(vrms, dtype=np.float64)
    first = vrms_maxima(t[until], vrms[until], prominence=OVERTURN_PROMINENCE)
    return {
        "first_peak_time": first[0].time if first else math.nan,
        "first_peak": first[0].value if first else math.nan,
        **later_maximum(t[until], vrms[until]),
        "late_mean_vrms": window_mean(t, vrms),
    }
