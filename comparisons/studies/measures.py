"""Errors of study runs against the grid-converged reference, and observed orders from them.

Errors of particle runs: `comparisons.mismatch.mismatch_over_time` with the "linear"
interpolation (Delaunay, piecewise linear) onto the reference's own cell centres: its floor
(own error on the analytic hot_blob field) is 1.5 to 7 times lower than that of
"shepard-mps" at N = 2,500 to 40,000, so more of the MPS error is resolved; the
shepard-mps value is tabulated as well. Points within FLOOR_MARGIN of the floor, or of the
reference's own error, are not resolved and are left out of a fit.

Every MPS run is also measured the opposite way, "at-particles"
(`comparisons.at_particles.error_at_particles`): the converged reference sampled at the
fluid particles (bicubic spline, walls by mirrored ghost cells), RMS over the particles of
T_particle - T_ref(x_p, y_p). Nothing is interpolated from the scattered particles, so its
floor (the reference's level difference at the particles and the spline's own error on the
reference's cells) does not grow as N falls: against the 200-cell reference it was 5e-5 to
8e-5 at N = 625 and 2,500, where the "linear" floor is 3.2e-2 and 9.2e-3 (stored hot_blob
runs, 2026-12-15; against the quick 50-cell reference it is about 2.3e-3, the spline's
error on 50 cells). It is judged by the same FLOOR_MARGIN rule against its own floor.

Errors of grid runs: the run's T, brought to the reference's cells by the same cubic
restriction the reference uses for its own levels when the run is finer, then
`comparisons.mismatch.field_mismatch`.

The observed order is the least-squares slope of log(error) against log(l0) (or log N),
with its standard error (`fit_order`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import xarray as xr
from scipy.stats import linregress

from comparisons.at_particles import AT_PARTICLES, error_at_particles
from comparisons.interpolate import particle_run_to_grid, time_index
from comparisons.mismatch import field_mismatch, mismatch_over_time, rms_difference
from comparisons.studies.common import FIGURE_TIMES, StudyError, StudyRun, run_wall_time
from reference.converged import restrict

METHOD = "linear"  # the interpolation of every cell error (lowest floor, see above)
OTHER_METHOD = "shepard-mps"  # also tabulated
# A point whose error is below FLOOR_MARGIN times the interpolation floor is not resolved
# by the measurement (the floor is the interpolator's own error), so it is left out of a fit.
FLOOR_MARGIN = 2.0
ERROR_TIMES = FIGURE_TIMES  # (0.0025, 0.005)
# The error measures an order is fitted on: (error column, its "resolved" column, suffix of
# the fit's keys).
ORDER_MEASURES = (
    ("rms_T", "resolved", ""),
    ("rms_T_at_particles", "resolved_at_particles", f"_{AT_PARTICLES.replace('-', '_')}"),
)


# --------------------------------------------------------------------------- errors


def reference_errors(reference: xr.Dataset) -> dict[float, float]:
    """The converged reference's own estimated RMS error of T, by output time."""
    return {
        float(t): float(e)
        for t, e in zip(reference["time"].values, reference["T_error_rms"].values)
    }


def reference_error_at(errors: dict[float, float], t: float) -> float:
    """The reference's own error at the output time nearest t."""
    return min(errors.items(), key=lambda kv: abs(kv[0] - t))[1]


def resolved(rms: float, floor: float, reference_error: float) -> bool:
    """The FLOOR_MARGIN rule on a cell error: above the interpolation floor and above the
    reference's own error, each by FLOOR_MARGIN."""
    return bool(rms > FLOOR_MARGIN * floor and rms > FLOOR_MARGIN * reference_error)


def resolved_at_particles(rms: float, floor: float) -> bool:
    """The FLOOR_MARGIN rule against the at-particles floor (which already holds the
    reference's own uncertainty at the particles, so no second test against it is needed)."""
    return bool(math.isfinite(rms) and rms > FLOOR_MARGIN * floor)


def split_resolved(
    rows: list[dict[str, Any]], resolved_key: str
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The rows an order fit uses (true in column `resolved_key`) and those it leaves out."""
    used = [r for r in rows if r.get(resolved_key, False)]
    left_out = [r for r in rows if not r.get(resolved_key, False)]
    return used, left_out


def grid_error(run: xr.Dataset, reference: xr.Dataset, time: float) -> dict[str, Any]:
    """RMS/max error of T of a grid run against the converged reference at `time`."""
    k = time_index(run["time"].values, float(time), "time")
    T = run["T"].isel(time=k)
    if run["x"].size > reference["x"].size:
        # Finer than the reference's cells: the reference's own cubic restriction, so the
        # comparison does not add the error of interpolating the (coarser) reference.
        values = restrict(
            T.values,
            run["x"].values,
            run["y"].values,
            reference["x"].values,
            reference["y"].values,
        )
        T = xr.DataArray(values, dims=("y", "x"), coords={"x": reference["x"], "y": reference["y"]})
    return field_mismatch(T, reference, time)


def ab_difference(
    first: xr.Dataset, second: xr.Dataset, reference: xr.Dataset, times: Sequence[float]
) -> dict[float, float]:
    """RMS difference of T between two particle runs at `times`, both interpolated (METHOD)
    onto the reference's cells: the (a)-(b) difference of the arrangement question."""
    gx, gy = reference["x"].values, reference["y"].values
    fields = [
        particle_run_to_grid(ds, gx, gy, METHOD, "T", list(times)).values for ds in (first, second)
    ]
    return {t: rms_difference(fields[0][k], fields[1][k]) for k, t in enumerate(times)}


def particle_errors(
    run: xr.Dataset,
    reference: xr.Dataset,
    method: str = METHOD,
    times: Sequence[float] = ERROR_TIMES,
) -> xr.Dataset:
    """mismatch_over_time at `times` (default the error times), on the reference's own cells."""
    return mismatch_over_time(run, reference, method, times=times)


def at_particle_errors(
    run: xr.Dataset, reference: xr.Dataset, times: Sequence[float] = ERROR_TIMES
) -> xr.Dataset:
    """error_at_particles at `times` (default the error times): the reference sampled at the
    fluid particles."""
    return error_at_particles(run, reference, times)


def error_rows(
    runs: list[StudyRun], datasets: dict[str, xr.Dataset], reference: xr.Dataset
) -> list[dict[str, Any]]:
    """One row per run and error time: error (METHOD), floor, other-method error, the
    at-particles error and its floor (MPS; NaN for grid runs), wall time."""
    rows = []
    errors = reference_errors(reference)
    for r in runs:
        ds = datasets.get(r.label)
        if ds is None:
            continue
        wall = run_wall_time(ds)
        if r.solver == "mps":
            main = particle_errors(ds, reference, METHOD)
            other = particle_errors(ds, reference, OTHER_METHOD)
            at = at_particle_errors(ds, reference)
            floor = float(main.attrs["interpolation_floor_rms"])
            for t in ERROR_TIMES:
                rows.append(
                    error_row(
                        r,
                        t,
                        float(main["rms_T"].sel(time=t)),
                        float(main["max_T"].sel(time=t)),
                        floor,
                        wall,
                        ds,
                        errors,
                        other=float(other["rms_T"].sel(time=t)),
                        at_particles=at.sel(time=t),
                    )
                )
        else:
            for t in ERROR_TIMES:
                e = grid_error(ds, reference, t)
                rows.append(error_row(r, t, e["rms_T"], e["max_T"], 0.0, wall, ds, errors))
    return rows


def error_row(
    r: StudyRun,
    t: float,
    rms: float,
    max_: float,
    floor: float,
    wall: float,
    ds: xr.Dataset,
    reference_error: dict[float, float],
    other: float = math.nan,
    at_particles: xr.Dataset | None = None,
) -> dict[str, Any]:
    """The row of `error_rows` of one run at one time."""
    ref_err = reference_error_at(reference_error, t)
    at_rms = at_max = at_floor = math.nan
    if at_particles is not None:
        at_rms = float(at_particles["rms_T"])
        at_max = float(at_particles["max_T"])
        at_floor = float(at_particles["at_particles_floor_rms"])
    return {
        "run": r.label,
        "solver": r.solver,
        "arrangement": r.arrangement,
        "variant": r.variant,
        "particles": r.particles,
        "grid": r.grid,
        "l0": 1.0 / r.resolution,
        "time": float(t),
        "rms_T": rms,
        "max_T": max_,
        f"rms_T_{OTHER_METHOD}": other,
        "interpolation_floor_rms": floor,
        "resolved": resolved(rms, floor, ref_err),
        "reference_error_rms": ref_err,
        "rms_T_at_particles": at_rms,
        "max_T_at_particles": at_max,
        "at_particles_floor_rms": at_floor,
        "resolved_at_particles": resolved_at_particles(at_rms, at_floor),
        "wall_time": wall,
        "steps": int(ds.attrs.get("steps", 0) or 0),
        "wall_time_solve": float(ds.attrs.get("wall_time_solve", math.nan)),
    }


# --------------------------------------------------------------------------- order fit


@dataclass(frozen=True)
class OrderFit:
    """log(error) = intercept + slope log(x) by least squares; stderr of the slope."""

    slope: float
    stderr: float
    intercept: float
    points: int
    x: tuple[float, ...] = field(default_factory=tuple)

    def predict(self, x: float) -> float:
        return math.exp(self.intercept + self.slope * math.log(x))

    def solve(self, error: float) -> float:
        """The x at which the fitted error equals `error`."""
        if self.slope == 0.0 or not math.isfinite(self.slope):
            return math.nan
        return math.exp((math.log(error) - self.intercept) / self.slope)


def fit_order(x: Any, error: Any) -> OrderFit:
    """Least-squares fit of log(error) against log(x).

    With x = l0 the slope is the observed order p (error ~ l0^p); with x = N it
    is -p/2 in 2-D. The standard error needs at least three points (nan with two).
    """
    x = np.asarray(x, dtype=np.float64)
    error = np.asarray(error, dtype=np.float64)
    if x.shape != error.shape or x.ndim != 1:
        raise StudyError(f"x, error: shapes {x.shape}, {error.shape}; must be equal 1-d")
    if x.size < 2:
        raise StudyError(f"x: {x.size} points; a fit needs at least 2")
    if np.any(x <= 0.0) or np.any(error <= 0.0):
        raise StudyError("x, error: must be > 0 (a log-log fit)")
    if np.unique(x).size < 2:
        raise StudyError("x: needs at least two distinct values")
    lx, le = np.log(x), np.log(error)
    if x.size == 2:
        slope = float((le[1] - le[0]) / (lx[1] - lx[0]))
        return OrderFit(slope, math.nan, float(le[0] - slope * lx[0]), 2, tuple(x))
    fit = linregress(lx, le)
    return OrderFit(float(fit.slope), float(fit.stderr), float(fit.intercept), x.size, tuple(x))


def format_fit(fit: OrderFit | None) -> str:
    """An order fit as "slope ± stderr" for a table cell (or why there is none)."""
    if fit is None:
        return "not enough resolved points"
    se = "n/a (2 points)" if math.isnan(fit.stderr) else f"{fit.stderr:.2f}"
    return f"{fit.slope:.2f} ± {se}"


# Two resolutions of one solver agree on a value when they differ by less than this, relative:
# ASPECT's cookbook calls the Rayleigh-Taylor first peak converged within 1 % on 32 x 32,
# the criterion a user of a community benchmark expects.
AGREEMENT = 0.01


def agreement_label(values: list[float], tolerance: float = AGREEMENT) -> str:
    """Whether a solver's two finest resolutions (values in order of resolution) agree on a
    value within `tolerance`: a finding shown at two or more resolutions is labelled so."""
    finite = [v for v in values if math.isfinite(v)]
    if len(finite) < 2:
        return "one resolution only"
    a, b = finite[-2], finite[-1]
    spread = abs(a - b) / max(abs(b), 1e-300)
    if spread <= tolerance:
        return f"converged ({spread:.1%} between the two finest)"
    return f"not converged ({spread:.1%} between the two finest, tolerance {tolerance:.0%})"
