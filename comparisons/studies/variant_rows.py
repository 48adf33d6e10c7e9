"""The variants study's numbers: per run (errors, outcome, cost), per variant (orders, the
(a)-(b) difference, the summary against the seed's method) and the combination picked
from the single variants.

Errors are `comparisons.studies.measures`': RMS of T against the grid-converged reference,
"linear" interpolation onto its cells with its floor rule, and the at-particles error
against its own floor.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from comparisons.studies.common import StudyRun, run_wall_time
from comparisons.studies.failures import failure_details, failure_record
from comparisons.studies.measures import (
    METHOD,
    ORDER_MEASURES,
    ab_difference,
    at_particle_errors,
    fit_order,
    particle_errors,
    reference_error_at,
    reference_errors,
    resolved,
    resolved_at_particles,
    split_resolved,
)
from comparisons.studies.method_variants import DEFAULT_NAME, MethodVariant, unavailable_reason

ROLES = ("a", "b", "jitter")  # of a VariantRun: arrangement (a), (b), or a jitter count


@dataclass(frozen=True)
class VariantRun:
    variant: MethodVariant
    role: str  # one of ROLES
    run: StudyRun


# --------------------------------------------------------------------------- per run


def cost_of(ds: xr.Dataset) -> dict[str, Any]:
    """Cost per step of a finished MPS run: wall (whole run and per phase), CPU, PPE iterations.

    The whole-run wall time (run_wall_time) is the solver call, from set-up to the returned
    result; since the executor's warm-up (comparisons/executor.py WARM_UP_OPTIONS: each pool
    worker compiles or loads every Numba kernel before its first run) no run's times include
    compilation. The stepping wall time is the stepper's own (wall_time_total); the CPU time
    is the sum of the stepper's per-phase process times (mps.timing), NaN if not recorded.
    """
    a = ds.attrs
    steps = int(a.get("steps", 0) or 0)
    per = 1.0 / steps if steps > 0 else math.nan
    cpu = math.nan
    if "phase_cpu_seconds" in a:
        cpu = float(sum(json.loads(a["phase_cpu_seconds"]).values()))
    out: dict[str, Any] = {
        "steps": steps,
        "wall_time": run_wall_time(ds),
        "wall_per_step": run_wall_time(ds) * per,
        "stepping_wall_per_step": float(a.get("wall_time_total", math.nan)) * per,
        "cpu_per_step": cpu * per,
        "ppe_iterations_per_step": float(a.get("ppe_iterations_mean", math.nan)),
    }
    for key, value in a.items():
        if key.startswith("wall_time_") and key != "wall_time_total":
            out[f"wall_per_step_{key.removeprefix('wall_time_')}"] = float(value) * per
    return out


def failure_of(record: dict[str, Any]) -> dict[str, Any]:
    """Outcome, reason and cost of a failed run from its .failed.json record."""
    details = failure_details(record)
    step = details.get("step")
    wall = record.get("wall_time")
    stopped = details["outcome"] == "stopped by safety checks"
    where = f" at step {step}, t = {details['stop_time']:.4g}" if stopped else ""
    return {
        "outcome": ("stopped" if stopped else "failed") + f": {details['reason']}{where}",
        "stop_time": details["stop_time"] if stopped else math.nan,
        "completed": False,
        "steps": int(step) if isinstance(step, int) else 0,
        "wall_time": float(wall) if isinstance(wall, (int, float)) else math.nan,
        "wall_per_step": float(wall) / step
        if isinstance(wall, (int, float)) and isinstance(step, int) and step > 0
        else math.nan,
        "stepping_wall_per_step": math.nan,
        "cpu_per_step": math.nan,
        "ppe_iterations_per_step": math.nan,
    }


def run_rows(
    vruns: list[VariantRun],
    paths: dict[str, Path],
    datasets: dict[str, xr.Dataset],
    reference: xr.Dataset,
    times: tuple[float, ...],
) -> list[dict[str, Any]]:
    """One row per run and error time: error, floor, resolved (METHOD and at-particles),
    outcome and cost."""
    reference_error = reference_errors(reference)
    rows = []
    for vr in vruns:
        r = vr.run
        base = {
            "variant": vr.variant.name,
            "changes": json.dumps(vr.variant.changes, sort_keys=True),
            "role": vr.role,
            "arrangement": r.arrangement,
            "particles": r.particles,
            "l0": 1.0 / r.resolution,
            "run": r.label,
        }
        ds = datasets.get(r.label)
        if ds is None:
            path = paths[r.label]
            base.update(failure_of(failure_record(path)), record=str(path))
            for t in times:
                rows.append(
                    {
                        **base,
                        "time": t,
                        "rms_T": math.nan,
                        "floor": math.nan,
                        "resolved": False,
                        "rms_T_at_particles": math.nan,
                        "at_particles_floor": math.nan,
                        "resolved_at_particles": False,
                    }
                )
            continue
        base.update(cost_of(ds), outcome="completed", completed=True, record="")
        mm = particle_errors(ds, reference, METHOD, times=list(times))
        at = at_particle_errors(ds, reference, list(times))
        floor = float(mm.attrs["interpolation_floor_rms"])
        for t in times:
            rms = float(mm["rms_T"].sel(time=t))
            ref_err = reference_error_at(reference_error, t)
            at_rms = float(at["rms_T"].sel(time=t))
            at_floor = float(at["at_particles_floor_rms"].sel(time=t))
            rows.append(
                {
                    **base,
                    "time": t,
                    "rms_T": rms,
                    "floor": floor,
                    "reference_error_rms": ref_err,
                    "resolved": resolved(rms, floor, ref_err),
                    "rms_T_at_particles": at_rms,
                    "at_particles_floor": at_floor,
                    "resolved_at_particles": resolved_at_particles(at_rms, at_floor),
                }
            )
    return rows


def pair_differences(
    vruns: list[VariantRun],
    datasets: dict[str, xr.Dataset],
    reference: xr.Dataset,
    times: tuple[float, ...],
) -> dict[str, dict[float, float]]:
    """RMS difference of T between (a) and (b) per variant and time, both interpolated
    (METHOD) onto the reference's cells; variants with a failed (a) or (b) are absent."""
    by_variant: dict[str, dict[str, xr.Dataset]] = {}
    for vr in vruns:
        if vr.role in ("a", "b") and vr.run.label in datasets:
            by_variant.setdefault(vr.variant.name, {})[vr.role] = datasets[vr.run.label]
    out = {}
    for name, pair in by_variant.items():
        if len(pair) < 2:
            continue
        out[name] = ab_difference(pair["a"], pair["b"], reference, times)
    return out


# --------------------------------------------------------------------------- per variant


def variant_orders(
    rows: list[dict[str, Any]], times: tuple[float, ...]
) -> dict[tuple[str, float], dict[str, Any]]:
    """Observed order in l0 per variant and time from its resolved jitter runs.

    Entry keys: "fit", "used", "left_out" on the METHOD error, and "fit_at_particles",
    "used_at_particles", "left_out_at_particles" on the at-particles error (each against
    its own floor). "used" lists the particle counts above the floor, "left_out" the others.
    """
    out: dict[tuple[str, float], dict[str, Any]] = {}
    for t in times:
        groups: dict[str, list[dict[str, Any]]] = {}
        for r in rows:
            if r["role"] == "jitter" and abs(r["time"] - t) < 1e-12:
                groups.setdefault(r["variant"], []).append(r)
        for name, group in groups.items():
            entry: dict[str, Any] = {}
            for error, resolved_key, suffix in ORDER_MEASURES:
                used, left_out = split_resolved(group, resolved_key)
                entry[f"used{suffix}"] = [g["particles"] for g in used]
                entry[f"left_out{suffix}"] = [g["particles"] for g in left_out]
                entry[f"fit{suffix}"] = None
                if len({g["l0"] for g in used}) >= 2:
                    entry[f"fit{suffix}"] = fit_order(
                        [g["l0"] for g in used], [g[error] for g in used]
                    )
            out[(name, t)] = entry
    return out


def _geometric_mean(values: list[float]) -> float:
    good = [v for v in values if math.isfinite(v) and v > 0.0]
    return math.exp(sum(map(math.log, good)) / len(good)) if good else math.nan


def summary_rows(
    variants: list[MethodVariant],
    rows: list[dict[str, Any]],
    differences: dict[str, dict[float, float]],
    orders: dict[tuple[str, float], dict[str, Any]],
    times: tuple[float, ...],
) -> list[dict[str, Any]]:
    """One row per variant: errors of (a) and (b), their difference, order, cost vs the seed.

    Cost ratios are geometric means, over the runs (same role and N) that completed for
    both the variant and the seed's method, of the variant's cost per step over the seed's.
    """
    first = [r for r in rows if r["time"] == times[0]]  # one row per run
    seed_cost = {(r["role"], r["particles"]): r for r in first if r["variant"] == DEFAULT_NAME}
    out = []
    for v in variants:
        mine = [r for r in rows if r["variant"] == v.name]
        row: dict[str, Any] = {"variant": v.name, "changes": json.dumps(v.changes, sort_keys=True)}
        for role in ("a", "b"):
            at = {r["time"]: r for r in mine if r["role"] == role}
            some = next(iter(at.values()), None)
            row[f"outcome_{role}"] = some["outcome"] if some else "not run"
            row[f"stop_time_{role}"] = some.get("stop_time", math.nan) if some else math.nan
            for t in times:
                row[f"error_{role}_t{t:g}"] = at[t]["rms_T"] if t in at else math.nan
        for t in times:
            row[f"difference_ab_t{t:g}"] = differences.get(v.name, {}).get(t, math.nan)
            entry = orders.get((v.name, t), {})
            fit = entry.get("fit")
            row[f"order_t{t:g}"] = fit.slope if fit else math.nan
            row[f"order_stderr_t{t:g}"] = fit.stderr if fit else math.nan
            row[f"order_points_t{t:g}"] = fit.points if fit else 0
            at = entry.get("fit_at_particles")
            row[f"order_at_particles_t{t:g}"] = at.slope if at else math.nan
            row[f"order_at_particles_stderr_t{t:g}"] = at.stderr if at else math.nan
            # Which jitter counts are above the at-particles floor (used in its fit).
            row[f"order_at_particles_counts_t{t:g}"] = " ".join(
                str(n) for n in sorted(entry.get("used_at_particles", []))
            )
            row[f"order_at_particles_left_out_t{t:g}"] = " ".join(
                str(n) for n in sorted(entry.get("left_out_at_particles", []))
            )
        pair_floor = [r["floor"] for r in mine if r["role"] in ("a", "b") and r["completed"]]
        row["floor"] = pair_floor[0] if pair_floor else math.nan
        at_floors = [r.get("at_particles_floor", math.nan) for r in mine if r["completed"]]
        at_floors = [f for f in at_floors if math.isfinite(f)]
        # The largest at-particles floor of the variant's runs (it varies a little with N
        # and with where the particles are).
        row["at_particles_floor_max"] = max(at_floors) if at_floors else math.nan
        ratios: dict[str, list[float]] = {"cpu_per_step": [], "wall_per_step": []}
        mine_first = [r for r in first if r["variant"] == v.name]
        for r in mine_first:
            seed = seed_cost.get((r["role"], r["particles"]))
            if seed is None or not (r["completed"] and seed["completed"]):
                continue
            for key in ratios:
                ratios[key].append(r[key] / seed[key])
        row["cpu_per_step_ratio"] = _geometric_mean(ratios["cpu_per_step"])
        row["wall_per_step_ratio"] = _geometric_mean(ratios["wall_per_step"])
        pair_runs = [r for r in mine_first if r["role"] in ("a", "b") and r["completed"]]
        for key in (
            "cpu_per_step",
            "wall_per_step",
            "stepping_wall_per_step",
            "ppe_iterations_per_step",
        ):
            values = [r[key] for r in pair_runs if math.isfinite(r.get(key, math.nan))]
            row[f"{key}_pair_mean"] = float(np.mean(values)) if values else math.nan
        row["runs"] = len(mine_first)
        row["completed"] = sum(1 for r in mine_first if r["completed"])
        out.append(row)
    return out


def score(row: dict[str, Any], t: float) -> float:
    """How far a variant is from the reference: the larger of the (a) and (b) errors at t.

    A variant that brings both arrangements close to the reference also brings them close
    to each other (the difference is at most the sum), so lower is better on both counts.
    """
    values = [row[f"error_a_t{t:g}"], row[f"error_b_t{t:g}"]]
    return max(values) if all(math.isfinite(x) for x in values) else math.inf


def pick_combination(
    summary: list[dict[str, Any]], variants: list[MethodVariant], t: float
) -> tuple[MethodVariant | None, str]:
    """The combination of, per option, the single variant with the lowest `score` among
    those that beat the seed's method; None (with why) if fewer than two options improve."""
    by_name = {r["variant"]: r for r in summary}
    seed = by_name.get(DEFAULT_NAME)
    if seed is None or not math.isfinite(score(seed, t)):
        return None, "the seed's method did not complete both arrangements"
    best: dict[str, tuple[float, MethodVariant]] = {}
    for v in variants:
        if len(v.groups) != 1 or v.name not in by_name:
            continue
        s = score(by_name[v.name], t)
        if s < score(seed, t) and s < best.get(v.groups[0], (math.inf, v))[0]:
            best[v.groups[0]] = (s, v)
    if len(best) < 2:
        improved = ", ".join(v.name for _, v in best.values()) or "none"
        return None, (
            f"fewer than two options improve on the seed's method (improving: {improved}), so "
            "no combination differs from a single variant"
        )
    chosen = [best[g][1] for g in sorted(best)]
    changes = {k: val for v in chosen for k, val in v.changes.items()}
    combo = MethodVariant(" + ".join(v.name for v in chosen), changes)
    reason = unavailable_reason(changes)
    if reason is not None:
        return None, f"the combination {combo.name} is not accepted: {reason}"
    scores = ", ".join(f"{v.name} {best[g][0]:.2e}" for g, v in zip(sorted(best), chosen))
    return combo, (
        f"{combo.name}: per option, the single variant with the lowest max((a), (b)) error at "
        f"t = {t:g} among those that beat the seed's method ({scores}; seed {score(seed, t):.2e})"
    )
