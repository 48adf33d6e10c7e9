"""What the heavy-layer study measures on a run: kinetic-energy maxima, the heavy fluid's
height, the composition's spread, and benard's steady Nu and vrms against the references.

The kinetic-energy maxima are found by one stated rule (`scipy.signal.find_peaks` with a
prominence threshold, PEAK_PROMINENCE). The heavy fluid is C of the fluid particles (MPS)
or the C field (grids). Steady values are means over the last STEADY_WINDOW of a benard
run; their differences are taken from the mean of the free-slip references.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import xarray as xr
from scipy.signal import find_peaks

from comparisons import metrics
from comparisons.studies.common import snapshot_at
from mps.diagnostics import volume_nusselt
from mps.io import KIND_FLUID, scene_of
from mps.relaxed import regular_samples
from mps.wall_flux import wall_nusselt_fit

# The heavy layer's initial top (the scene's region y < 0.1).
HEAVY_HEIGHT = 0.1
# A kinetic-energy maximum counts when its prominence (scipy.signal.find_peaks) is at least
# this fraction of the series' largest value. Chosen above the plain Benard run's own
# decaying overturn oscillation after its first maximum (prominence 0.30 and 0.11 of the
# maximum in FiPy at 64 x 64, measured 2026-12-14), so that Benard shows one maximum, as
# in the seed, and what is counted for the heavy layer stands out more than that.
PEAK_PROMINENCE = 0.35
# Steady-state values are means over the last STEADY_WINDOW of a benard run.
STEADY_WINDOW = 0.1
# The fluid's mean velocity over a steady window (mean_motion), as fractions of vrms.
MEAN_MOTION_MEASURES = ("mean_v_max", "mean_v_mean", "mean_u_max")
BENARD_REFERENCES = ("projection", "fipy", "pypde")  # all support free-slip walls


def kinetic_energy_series(ds: xr.Dataset) -> tuple[np.ndarray, np.ndarray]:
    """(t, kinetic energy) of a run, without MPS samples on abruptly shortened steps.

    See `mps.relaxed.regular_samples`: MPS velocity spikes for a step cut short; that
    sample is not the flow's state.
    """
    t, ke = ds["t_diag"].values, ds["kinetic_energy"].values
    keep = np.isfinite(ke)
    if ds.attrs.get("layout") == "particles":
        keep &= regular_samples(ds)
    return t[keep], ke[keep]


def kinetic_energy_maxima(t: np.ndarray, ke: np.ndarray) -> list[tuple[float, float, float]]:
    """(time, value, prominence) of each maximum with prominence >= PEAK_PROMINENCE x max."""
    t = np.asarray(t, dtype=np.float64)
    ke = np.asarray(ke, dtype=np.float64)
    if ke.size < 3:
        return []
    peaks, props = find_peaks(ke, prominence=PEAK_PROMINENCE * float(np.max(ke)))
    return [(float(t[k]), float(ke[k]), float(pr)) for k, pr in zip(peaks, props["prominences"])]


def heavy_series(ds: xr.Dataset) -> dict[str, np.ndarray]:
    """Heavy fluid's mean height and fraction above HEAVY_HEIGHT at each snapshot."""
    times = ds["time"].values
    height = np.full(times.size, math.nan)
    above = np.full(times.size, math.nan)
    particles = ds.attrs.get("layout") == "particles"
    fluid = ds["kind"].values == KIND_FLUID if particles else None
    for k in range(times.size):
        C = ds["C"].values[k]
        if particles:
            y, C = ds["y"].values[k, fluid], C[fluid]
        else:
            y = ds["y"].values  # cell centres; every cell has the same area
        height[k] = metrics.heavy_mean_height(y, C)
        above[k] = metrics.heavy_fraction_above(y, C, HEAVY_HEIGHT)
    return {"time": times, "mean_height": height, "fraction_above": above}


def particle_composition_check(ds: xr.Dataset) -> dict[str, Any]:
    """Heavy-particle count at every snapshot and the set of C values the fluid ever takes."""
    fluid = ds["kind"].values == KIND_FLUID
    C = ds["C"].values[:, fluid]
    counts = np.count_nonzero(C == 1.0, axis=1)
    values = np.unique(C)
    return {
        "heavy_count_first": int(counts[0]),
        "heavy_count_min": int(counts.min()),
        "heavy_count_max": int(counts.max()),
        "C_values": [float(v) for v in values],
    }


def steady_values(ds: xr.Dataset, window: float = STEADY_WINDOW) -> dict[str, float]:
    """Means over the last `window` of Nu (bottom, top) and vrms, and their relative spread.

    Grid runs: every quantity from the diagnostics series. Particle runs: vrms and kinetic
    energy from the diagnostics (at regular steps, see mps.relaxed.regular_samples); Nu
    from the snapshots in the window by mps.wall_flux.wall_nusselt_fit, whose along-wall
    modes keep the particles' uneven spacing out of the wall mean. The run's own
    diagnostic, the same fit at the diagnostics' samples, is kept beside it as
    nusselt_<wall>_diagnostic. Every run: the volume Nusselt number 1 + Ly <v (T - <T>)> / dT
    (mps.diagnostics.volume_nusselt) from the snapshots in the window, the fluid particles'
    or the cells' values (a uniform grid's cell mean is its volume mean).
    """
    t = ds["t_diag"].values
    last = t >= t[-1] - window * (1.0 - 1e-9)
    particles = ds.attrs.get("layout") == "particles" or "particle" in ds.dims
    if particles:
        last &= regular_samples(ds)
    series = {
        name: ds[name].values[last]
        for name in ("nusselt_bottom", "nusselt_top", "vrms", "kinetic_energy")
        if name in ds
    }
    scene = scene_of(ds)
    times = ds["time"].values
    snapshots = np.flatnonzero(times >= times[-1] - window * (1.0 - 1e-9))
    # read once: .values of a file-backed variable reads the whole array each time
    v, T = (ds[name].values[snapshots].reshape(snapshots.size, -1) for name in ("v", "T"))
    if particles:
        fluid = ds["kind"].values == KIND_FLUID
        v, T = v[:, fluid], T[:, fluid]
    series["nusselt_volume"] = np.array(
        [volume_nusselt(scene, v[k], T[k]) for k in range(v.shape[0])]
    )
    if particles:
        l0 = float(ds.attrs["mps_l0"])
        x, y = (ds[name].values[snapshots][:, fluid] for name in ("x", "y"))
        for wall in ("bottom", "top"):
            name = f"nusselt_{wall}"
            if name not in series:
                continue
            series[f"{name}_diagnostic"] = series[name]
            series[name] = np.array(
                [wall_nusselt_fit(x[k], y[k], T[k], scene, wall, l0) for k in range(snapshots.size)]
            )
    out: dict[str, float] = {}
    for name in ("nusselt_bottom", "nusselt_top", "vrms", "kinetic_energy"):
        if name not in series:
            out[name] = math.nan
    for name, values in series.items():
        mean = float(np.mean(values))
        out[name] = mean
        out[f"{name}_spread"] = float((values.max() - values.min()) / abs(mean))
    out |= mean_motion(ds, last)
    return out


def mean_motion(ds: xr.Dataset, samples: np.ndarray) -> dict[str, float]:
    """The fluid's mean velocity over vrms at the diagnostics' `samples` (issue 18 must 6):
    max and mean of |<v>| / vrms, max of |<u>| / vrms. In a closed box the exact flow's
    mean velocity is zero (mps.options MEAN_VELOCITIES); nan for a run without the
    diagnostic (the grid solvers do not write it)."""
    out = {name: math.nan for name in MEAN_MOTION_MEASURES}
    if "mean_v_over_vrms" not in ds or not samples.any():
        return out
    v = np.abs(ds["mean_v_over_vrms"].values[samples])
    u = np.abs(ds["mean_u_over_vrms"].values[samples])
    return {
        "mean_v_max": float(v.max()),
        "mean_v_mean": float(v.mean()),
        "mean_u_max": float(u.max()),
    }


def wall_time(ds: xr.Dataset) -> float:
    """The run's wall time (s): the whole solver call's, else the stepper's own."""
    return float(ds.attrs.get("run_wall_time", ds.attrs.get("wall_time_total", math.nan)))


def fipy_spread(ds: xr.Dataset) -> dict[str, float]:
    """How far FiPy's composition field spreads: area with 0.05 < C < 0.95, and max C."""
    area = ds["composition_spread_area"].values
    cmax = ds["composition_max"].values
    return {
        "area_start": float(area[0]),
        "area_end": float(area[-1]),
        "area_max": float(np.max(area)),
        "max_C_end": float(cmax[-1]),
        "max_C_min": float(np.min(cmax)),
    }


def steady_differences(rows: list[dict[str, Any]]) -> dict[str, tuple[float, float]]:
    """Each steady row's (Nu bottom, vrms) relative difference from the mean of the
    BENARD_REFERENCES rows (nan without them), by solver."""
    ref_rows = [r for r in rows if r["solver"] in BENARD_REFERENCES]
    ref_nu = float(np.mean([r["nusselt_bottom"] for r in ref_rows])) if ref_rows else math.nan
    ref_vrms = float(np.mean([r["vrms"] for r in ref_rows])) if ref_rows else math.nan
    return {
        r["solver"]: (
            (r["nusselt_bottom"] - ref_nu) / ref_nu,
            (r["vrms"] - ref_vrms) / ref_vrms,
        )
        for r in rows
    }


# Fixed early times of the converged heavy-fluid measures: before (t = 0.1) and after
# (t = 0.2) the first kinetic-energy maximum (FiPy t = 0.12), both before the sudden later
# maxima (t = 0.30 to 0.55), which move with resolution.
EARLY_TIMES = (0.1, 0.2)
# The chaotic window, where the later maxima come and go: statistics over it, not events.
CHAOTIC_WINDOW = (0.3, 0.6)


def converged_measures(ds: xr.Dataset) -> dict[str, float]:
    """The heavy layer's measures that can converge with resolution: the first kinetic-energy
    maximum (time, value); the heavy fraction above HEAVY_HEIGHT and the heavy fluid's mean
    height at EARLY_TIMES; mean and standard deviation of the kinetic energy and of the
    heavy fraction above over CHAOTIC_WINDOW; and the count of maxima after the first."""
    t, ke = kinetic_energy_series(ds)
    maxima = kinetic_energy_maxima(t, ke)
    out = {
        "first_max_time": maxima[0][0] if maxima else math.nan,
        "first_max_kinetic_energy": maxima[0][1] if maxima else math.nan,
        "maxima_after_first": float(max(len(maxima) - 1, 0)),
    }
    heavy = heavy_series(ds)
    for t_fixed in EARLY_TIMES:
        k = snapshot_at(heavy["time"], t_fixed)
        out[f"fraction_above@{t_fixed:g}"] = (
            heavy["fraction_above"][k] if k is not None else math.nan
        )
        out[f"mean_height@{t_fixed:g}"] = heavy["mean_height"][k] if k is not None else math.nan
    lo, hi = CHAOTIC_WINDOW
    in_window = (t >= lo) & (t <= hi)
    out["kinetic_energy_mean"] = float(np.mean(ke[in_window])) if in_window.any() else math.nan
    out["kinetic_energy_std"] = float(np.std(ke[in_window])) if in_window.any() else math.nan
    snap = (heavy["time"] >= lo) & (heavy["time"] <= hi)
    frac = heavy["fraction_above"][snap]
    out["fraction_above_mean"] = float(np.mean(frac)) if frac.size else math.nan
    out["fraction_above_std"] = float(np.std(frac)) if frac.size else math.nan
    return {k: float(v) for k, v in out.items()}
