"""MPS variants on `hot_blob` (issue 8, musts 4 and 6): which fix the seed's method, at what cost.

For the seed's method ("seed default") and each MPS variant of mps/options.py (one change
each: PPE source, gradient, Laplacian, shifting), plus one combination picked from the
single-variant results (`pick_combination`), hot_blob runs from

- arrangement (a) relaxed and (b) lattice at N = PAIR_PARTICLES, and
- a jittered lattice (0.1 l0) at several N, for the observed order,

and the study measures, per variant: the RMS error of T against the grid-converged
reference at the error times (the convergence study's errors, its "linear" interpolation
onto the reference's cells and its floor rule), the at-particles error (the reference
sampled at the fluid particles, `comparisons.metrics.error_at_particles`, judged against
its own, much lower floor), the RMS difference of T between (a) and (b) (both interpolated
the same way onto the same cells), the observed order in l0 from the jitter counts on both
errors, the cost per step (wall and CPU seconds, PPE iterations) and the
outcome (completed, or stopped with its reason). Variants the options module does not
accept yet are listed with its error text and not run.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from comparisons import metrics
from comparisons.executor import is_failure
from comparisons.interpolate import particle_run_to_grid
from comparisons.store import RunStore
from comparisons.studies import convergence as conv
from comparisons.studies.arrangement import StudyResult, _write_csv, study_scene, study_start
from mps.io import read_run
from mps.scene import Scene

DEFAULT_NAME = "seed default"
PAIR_PARTICLES = 2500
# N = 10000 is left out of the quick set: a hot_blob run there takes ~50 s per variant and
# there are ~10 variants, far more than the quick set's budget.
QUICK_JITTER_COUNTS = (625, 2500)
FULL_JITTER_COUNTS = (625, 2500, 10000)
ROLES = ("a", "b", "jitter")


@dataclass(frozen=True)
class MethodVariant:
    """A named change of MPS options from the seed's defaults ({} is the seed's method)."""

    name: str
    changes: dict[str, Any] = field(default_factory=dict)

    @property
    def groups(self) -> tuple[str, ...]:
        """The options it changes (a combination changes several)."""
        return tuple(sorted(self.changes))


SEED = MethodVariant(DEFAULT_NAME, {})
# The single variants of the lead's contract (/tmp/variant_api.md, mps/options.py).
SINGLE_VARIANTS = (
    MethodVariant("ppe hs", {"ppe_source": "hs"}),
    MethodVariant("ppe hs-ecs", {"ppe_source": "hs-ecs"}),
    MethodVariant("ppe mixed", {"ppe_source": "mixed"}),
    MethodVariant("gradient corrected", {"gradient": "corrected"}),
    MethodVariant("gradient lsmps", {"gradient": "lsmps"}),
    MethodVariant("laplacian lsmps", {"laplacian": "lsmps"}),
    MethodVariant("shifting fickian", {"shifting": "fickian"}),
)
# Combinations that the stepper's own measurements singled out (tests/verification/
# test_mps_variants.py, 2026-12-14): the corrected gradient, which blows up alone, runs
# with shifting and then gave the lowest lattice error and the right sign of onset; HS
# with shifting is the velocity-source counterpart. Run in every set beside the
# automatically picked combination.
COMBINED_VARIANTS = (
    MethodVariant(
        "gradient corrected + shifting fickian", {"gradient": "corrected", "shifting": "fickian"}
    ),
    MethodVariant("ppe hs + shifting fickian", {"ppe_source": "hs", "shifting": "fickian"}),
)


def unavailable_reason(changes: dict[str, Any]) -> str | None:
    """None if MPSOptions accepts `changes`, else its error text (the option is not built yet)."""
    from mps.options import MPSOptions, OptionsError

    try:
        MPSOptions.from_dict(changes)
    except OptionsError as exc:
        return str(exc)
    return None


def available_variants(
    candidates: tuple[MethodVariant, ...] = SINGLE_VARIANTS,
) -> tuple[list[MethodVariant], dict[str, str]]:
    """The candidates the options module accepts, and the others with its error text."""
    ok, missing = [], {}
    for v in candidates:
        reason = unavailable_reason(v.changes)
        if reason is None:
            ok.append(v)
        else:
            missing[v.name] = reason
    return ok, missing


def variants_named(names: tuple[str, ...] | None = None) -> list[MethodVariant]:
    """The available single variants (all, or those named), for other studies' variant rows."""
    ok, _ = available_variants()
    return [v for v in ok if names is None or v.name in names]


@dataclass(frozen=True)
class VariantsPlan:
    pair_particles: int
    jitter_counts: tuple[int, ...]
    converged_levels: tuple[int, int, int]
    error_times: tuple[float, ...] = conv.ERROR_TIMES
    output_step: float = conv.OUTPUT_STEP
    scene: Scene | None = None  # None: hot_blob with the arrangement study's snapshots
    reference_path: Path | None = None  # None: the shared grid-converged reference
    variants: tuple[MethodVariant, ...] | None = None  # None: every available single variant
    combine: bool = True
    max_steps: int | None = None


def plan(quick: bool) -> VariantsPlan:
    if quick:
        return VariantsPlan(PAIR_PARTICLES, QUICK_JITTER_COUNTS, conv.QUICK_LEVELS)
    return VariantsPlan(PAIR_PARTICLES, FULL_JITTER_COUNTS, conv.FULL_LEVELS)


@dataclass(frozen=True)
class VariantRun:
    variant: MethodVariant
    role: str  # "a", "b" or "jitter"
    run: conv.StudyRun


def arrangement_of_a(particles: int) -> tuple[str, str]:
    """The arrangement standing for (a) at this count, and a note for the report."""
    from mps.relaxed import relaxed_available

    if relaxed_available(particles):
        return "relaxed", "arrangement (a) is the relaxed Benard arrangement"
    return (
        "jitter",
        f"no relaxed arrangement exists for N = {particles:,}: a jittered lattice (0.1 l0) "
        "stands in for (a)",
    )


def variant_runs(p: VariantsPlan, scene: Scene, variants: list[MethodVariant]) -> list[VariantRun]:
    a_name, _ = arrangement_of_a(p.pair_particles)
    extra = {} if p.max_steps is None else {"max_steps": p.max_steps}
    out = []
    for v in variants:
        tag = "" if v is SEED or not v.changes else v.name
        changes = {**v.changes, **extra}
        for role, arrangement in (("a", a_name), ("b", "lattice")):
            run = conv.mps_run(scene, p.pair_particles, arrangement, tag, **changes)
            out.append(VariantRun(v, role, run))
        for n in p.jitter_counts:
            out.append(VariantRun(v, "jitter", conv.mps_run(scene, n, "jitter", tag, **changes)))
    return out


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
        "wall_time": float(a.get("run_wall_time", math.nan)),
        "wall_per_step": float(a.get("run_wall_time", math.nan)) * per,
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
    from comparisons.studies.stability import failure_details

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
    """One row per run and error time: error, floor, resolved (conv.METHOD and at-particles),
    outcome and cost."""
    reference_error = dict(
        zip(map(float, reference["time"].values), map(float, reference["T_error_rms"].values))
    )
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
            record = json.loads(Path(path).read_text())
            base.update(failure_of(record), record=str(path))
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
        mm = metrics.mismatch_over_time(ds, reference, conv.METHOD, times=list(times))
        at = metrics.error_at_particles(ds, reference, list(times))
        floor = float(mm.attrs["interpolation_floor_rms"])
        for t in times:
            rms = float(mm["rms_T"].sel(time=t))
            ref_err = min(reference_error.items(), key=lambda kv: abs(kv[0] - t))[1]
            resolved = rms > conv.FLOOR_MARGIN * floor and rms > conv.FLOOR_MARGIN * ref_err
            at_rms = float(at["rms_T"].sel(time=t))
            at_floor = float(at["at_particles_floor_rms"].sel(time=t))
            rows.append(
                {
                    **base,
                    "time": t,
                    "rms_T": rms,
                    "floor": floor,
                    "reference_error_rms": ref_err,
                    "resolved": bool(resolved),
                    "rms_T_at_particles": at_rms,
                    "at_particles_floor": at_floor,
                    "resolved_at_particles": conv.resolved_at_particles(at_rms, at_floor),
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
    (conv.METHOD) onto the reference's cells; variants with a failed (a) or (b) are absent."""
    gx, gy = reference["x"].values, reference["y"].values
    by_variant: dict[str, dict[str, xr.Dataset]] = {}
    for vr in vruns:
        if vr.role in ("a", "b") and vr.run.label in datasets:
            by_variant.setdefault(vr.variant.name, {})[vr.role] = datasets[vr.run.label]
    out = {}
    for name, pair in by_variant.items():
        if len(pair) < 2:
            continue
        fields = {
            role: particle_run_to_grid(ds, gx, gy, conv.METHOD, "T", list(times)).values
            for role, ds in pair.items()
        }
        out[name] = {
            t: metrics.rms_difference(fields["a"][k], fields["b"][k]) for k, t in enumerate(times)
        }
    return out


# --------------------------------------------------------------------------- per variant


# The two errors an order is fitted on: (error key, resolved key, suffix of the entry's keys).
def variant_orders(
    rows: list[dict[str, Any]], times: tuple[float, ...]
) -> dict[tuple[str, float], dict[str, Any]]:
    """Observed order in l0 per variant and time from its resolved jitter runs.

    Entry keys: "fit", "used", "left_out" on the conv.METHOD error, and "fit_at_particles",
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
            for error, resolved, suffix in conv.ORDER_MEASURES:
                used = [g for g in group if g.get(resolved, False)]
                entry[f"used{suffix}"] = [g["particles"] for g in used]
                entry[f"left_out{suffix}"] = [
                    g["particles"] for g in group if not g.get(resolved, False)
                ]
                entry[f"fit{suffix}"] = None
                if len({g["l0"] for g in used}) >= 2:
                    entry[f"fit{suffix}"] = conv.fit_order(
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


# --------------------------------------------------------------------------- answers


def _fmt(x: float, spec: str = ".2e") -> str:
    return format(x, spec) if isinstance(x, (int, float)) and math.isfinite(x) else "-"


def answer_lines(
    summary: list[dict[str, Any]],
    orders: dict[tuple[str, float], dict[str, Any]],
    times: tuple[float, ...],
    two_point: bool,
) -> list[str]:
    """The section's lead: closest (a)-(b), highest order, cost per step, outcomes."""
    t_last, t_first = times[-1], times[0]
    by_name = {r["variant"]: r for r in summary}
    seed = by_name.get(DEFAULT_NAME)
    lines = []
    key = f"difference_ab_t{t_last:g}"
    with_pair = [r for r in summary if math.isfinite(r[key])]
    if seed is None or not math.isfinite(seed[key]):
        lines.append(
            "- **Which variant brings (a) and (b) closest?** Not measured relative to the seed: "
            "its (a) or (b) run did not complete."
        )
        if with_pair:
            best = min(with_pair, key=lambda r: r[key])
            lines[-1] += f" Smallest difference: {best['variant']} ({best[key]:.2e})."
    else:
        best = min(with_pair, key=lambda r: r[key])
        floor_note = _floor_note(best, key)
        first_key = f"difference_ab_t{t_first:g}"
        if best["variant"] == DEFAULT_NAME:
            others = [r for r in with_pair if r["variant"] != DEFAULT_NAME]
            text = (
                f"- **Which variant brings (a) and (b) closest?** None beats the seed's method: "
                f"its RMS difference of T between (a) and (b) is {seed[key]:.2e} at "
                f"t = {t_last:g}{floor_note}."
            )
            if others:
                nxt = min(others, key=lambda r: r[key])
                text += (
                    f" The next closest is {nxt['variant']} ({nxt[key]:.2e}, "
                    f"{nxt[key] / seed[key]:.2f}x the seed's)."
                )
            lines.append(text)
        else:
            lines.append(
                f"- **Which variant brings (a) and (b) closest?** {best['variant']}: RMS "
                f"difference of T between (a) and (b) {best[key]:.2e} at t = {t_last:g} against "
                f"{seed[key]:.2e} with the seed's method, {seed[key] / best[key]:.2f}x closer "
                f"(at t = {t_first:g}: {_fmt(best[first_key])} against "
                f"{_fmt(seed[first_key])}, {_ratio(seed[first_key], best[first_key])}x)"
                f"{floor_note}."
            )
        err = {role: f"error_{role}_t{t_last:g}" for role in ("a", "b")}
        for role, name in (("a", "(a)"), ("b", "(b)")):
            done = [r for r in summary if math.isfinite(r[err[role]])]
            if done and math.isfinite(seed[err[role]]):
                top = min(done, key=lambda r: r[err[role]])
                lines.append(
                    f"  Closest to the converged reference from {name}: {top['variant']} "
                    f"({top[err[role]]:.2e} at t = {t_last:g}; seed {seed[err[role]]:.2e}, "
                    f"{seed[err[role]] / top[err[role]]:.2f}x)."
                )
    lines.append(
        "- **Which variant raises the observed order?** "
        + _order_answer(orders, t_last, two_point, "")
        + " "
        + _order_answer(orders, t_last, two_point, "_at_particles")
    )
    ratios = [
        r
        for r in summary
        if r["variant"] != DEFAULT_NAME and math.isfinite(r["cpu_per_step_ratio"])
    ]
    if ratios:
        listed = "; ".join(f"{r['variant']} {r['cpu_per_step_ratio']:.2f}x" for r in ratios)
        lines.append(
            "- **Cost per step vs the seed's method** (CPU seconds per step, geometric mean "
            f"over the runs both completed): {listed}."
        )
    runs = sum(r["runs"] for r in summary)
    done = sum(r["completed"] for r in summary)
    lines.append(
        f"- **Outcomes:** {done} of {runs} runs completed"
        + (" (the others are listed below)." if done < runs else ".")
    )
    return lines


def _counts(ns: list[int]) -> str:
    return ", ".join(f"{n:,}" for n in sorted(ns))


def _order_answer(
    orders: dict[tuple[str, float], dict[str, Any]], t: float, two_point: bool, suffix: str
) -> str:
    """One sentence on the observed orders at time t on one error (suffix "" for conv.METHOD,
    "_at_particles" for the at-particles error): the highest, the seed's, and which variants
    beat the seed's, with the jitter counts above the floor."""
    what = (
        f"On the {conv.METHOD} error onto the reference's cells"
        if not suffix
        else f"On the {conv.AT_PARTICLES} error (the reference sampled at the fluid particles, "
        "against its own floor)"
    )
    fit_key, used_key, left_key = f"fit{suffix}", f"used{suffix}", f"left_out{suffix}"
    at_t = {name: e for (name, tt), e in orders.items() if tt == t}
    fits = [(name, e[fit_key]) for name, e in at_t.items() if e.get(fit_key) is not None]
    floor = "floor" if suffix else "interpolation floor or the reference's own error"
    if not fits:
        left = sorted({n for e in at_t.values() for n in e.get(left_key, [])})
        left_text = f"; left out as unresolved or stopped: N = {_counts(left)}" if left else ""
        return (
            f"{what}: no variant has two resolved jitter counts at t = {t:g} (errors within "
            f"{conv.FLOOR_MARGIN:g}x the {floor} are left out{left_text}), so no order is "
            "measured."
        )
    name, fit = max(fits, key=lambda nf: nf[1].slope)
    kind = "least squares"
    if fit.points == 2:  # e.g. the quick set's two counts, or a count left out at the floor
        kind = "two-point fit" + (" (quick set)" if two_point else "")
    se = "" if math.isnan(fit.stderr) else f" ± {fit.stderr:.2f}"
    seed_entry = at_t.get(DEFAULT_NAME, {})
    seed_fit = seed_entry.get(fit_key)
    text = (
        f"{what}: highest {name}, {fit.slope:.2f}{se} in l0 at t = {t:g} (jittered lattice, "
        f"N = {_counts(at_t[name][used_key])} above {conv.FLOOR_MARGIN:g}x the {floor}, {kind})"
    )
    if seed_fit is None:
        left = seed_entry.get(left_key, [])
        return text + (
            "; the seed's method has fewer than two resolved jitter counts"
            + (f" (left out: N = {_counts(left)})" if left else "")
            + "."
        )
    text += f"; the seed's method: {seed_fit.slope:.2f} (N = {_counts(seed_entry[used_key])})"
    higher = sorted(
        ((n, f) for n, f in fits if n != DEFAULT_NAME and f.slope > seed_fit.slope),
        key=lambda nf: -nf[1].slope,
    )
    if higher:
        text += "; higher than the seed's: " + ", ".join(f"{n} {f.slope:.2f}" for n, f in higher)
    else:
        text += "; no variant's is higher than the seed's"
    return text + "."


def _ratio(a: float, b: float) -> str:
    return f"{a / b:.2f}" if math.isfinite(a) and math.isfinite(b) and b > 0 else "-"


def _floor_note(row: dict[str, Any], key: str) -> str:
    floor = row["floor"]
    if not math.isfinite(floor):
        return ""
    if row[key] > conv.FLOOR_MARGIN * floor:
        return f"; interpolation floor {floor:.1e}, so the difference is resolved"
    return (
        f"; interpolation floor {floor:.1e}: within {conv.FLOOR_MARGIN:g}x of it, so the "
        "difference is not resolved"
    )


# --------------------------------------------------------------------------- figure

ROLE_COLOURS = {"a": "tab:blue", "b": "tab:orange"}
MARKERS = "osD^v<>phX*P"


def figure_variants(
    rows: list[dict[str, Any]],
    variants: list[MethodVariant],
    times: tuple[float, ...],
    out: Path,
    command: str,
    a_name: str,
    pair_particles: int,
) -> Path:
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    t = times[-1]
    at_t = [r for r in rows if abs(r["time"] - t) < 1e-12 and r["completed"]]
    marker = {v.name: MARKERS[i % len(MARKERS)] for i, v in enumerate(variants)}
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 5), constrained_layout=True)
    for r in at_t:
        if r["role"] not in ROLE_COLOURS:
            continue
        cost = r["cpu_per_step"] if math.isfinite(r["cpu_per_step"]) else r["wall_per_step"]
        left.scatter(
            cost,
            r["rms_T"],
            marker=marker[r["variant"]],
            color=ROLE_COLOURS[r["role"]],
            edgecolors="k",
            linewidths=0.5,
            s=55,
        )
    handles = [
        Line2D([], [], marker=marker[v.name], ls="", color="0.6", markeredgecolor="k", label=v.name)
        for v in variants
    ]
    handles += [
        Line2D([], [], marker="s", ls="", color=c, label=label)
        for c, label in ((ROLE_COLOURS["a"], f"(a) {a_name}"), (ROLE_COLOURS["b"], "(b) lattice"))
    ]
    left.legend(handles=handles, fontsize=7)
    offsets = [np.asarray(o.get_offsets())[:, 0] for o in left.collections]
    costs = [x for x in np.concatenate(offsets) if x > 0] if offsets else []
    if costs and max(costs) > 3.0 * min(costs):  # log only when the costs span a wide range
        left.set_xscale("log")
    left.set_yscale("log")
    left.set_xlabel("CPU seconds per step (s)")
    left.set_ylabel(f"RMS error of T, t = {t:g} (nondimensional)")
    left.set_title(f"Error against cost per step, N = {pair_particles:,}", fontsize=9)
    floors: dict[int, float] = {}
    at_floors: dict[int, float] = {}
    for v in variants:
        series = sorted(
            (r for r in at_t if r["role"] == "jitter" and r["variant"] == v.name),
            key=lambda r: r["particles"],
        )
        if series:
            (line,) = right.plot(
                [r["particles"] for r in series],
                [r["rms_T"] for r in series],
                marker=marker[v.name],
                label=v.name,
            )
            floors.update({r["particles"]: r["floor"] for r in series})
            at_series = [r for r in series if math.isfinite(r.get("rms_T_at_particles", math.nan))]
            right.plot(
                [r["particles"] for r in at_series],
                [r["rms_T_at_particles"] for r in at_series],
                ls="--",
                marker=marker[v.name],
                mfc="none",
                color=line.get_color(),
            )
            for r in at_series:  # the largest over the variants (it depends on the positions)
                n = r["particles"]
                at_floors[n] = max(r["at_particles_floor"], at_floors.get(n, 0.0))
    if floors:
        ns = sorted(floors)
        right.plot(
            ns,
            [conv.FLOOR_MARGIN * floors[n] for n in ns],
            "k:",
            lw=1,
            label=f"{conv.FLOOR_MARGIN:g}x interpolation floor ({conv.METHOD})",
        )
    if at_floors:
        ns = sorted(at_floors)
        right.plot(
            ns,
            [conv.FLOOR_MARGIN * at_floors[n] for n in ns],
            "k--",  # dashed like the at-particles errors; the linear floor is dotted
            lw=0.8,
            label=f"{conv.FLOOR_MARGIN:g}x {conv.AT_PARTICLES} floor",
        )
    right.set_xscale("log")
    right.set_yscale("log")
    right.set_xlabel("fluid particles N (jittered lattice 0.1 l0)")
    right.set_ylabel(f"RMS error of T, t = {t:g} (nondimensional)")
    right.set_title(
        f"Error against N; solid: {conv.METHOD}, dashed (open markers): {conv.AT_PARTICLES}",
        fontsize=9,
    )
    if floors:
        right.legend(fontsize=7)
    fig.suptitle(
        f"MPS variants on hot_blob, RMS error of T against the grid-converged reference. "
        f"Regenerate: {command}",
        fontsize=8,
    )
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out


# --------------------------------------------------------------------------- the study


@dataclass
class VariantsData:
    plan: VariantsPlan
    variants: list[MethodVariant]
    unavailable: dict[str, str]
    combination_note: str
    vruns: list[VariantRun]
    rows: list[dict[str, Any]]
    differences: dict[str, dict[float, float]]
    orders: dict[tuple[str, float], dict[str, Any]]
    summary: list[dict[str, Any]]
    failed: dict[str, Path]
    reference_error: dict[float, float]


def _reference(p: VariantsPlan, store: RunStore, progress: bool) -> xr.Dataset:
    from reference.converged import load_converged_reference

    path = p.reference_path or conv.converged_reference(p.converged_levels, store.root, progress)
    if path is None:
        raise conv.StudyError("the grid-converged reference (reference.converged) is not available")
    return load_converged_reference(path)


def _measure(
    p: VariantsPlan,
    scene: Scene,
    variants: list[MethodVariant],
    reference: xr.Dataset,
    store: RunStore,
    scheduler: str | None,
    progress: bool,
) -> tuple[list[VariantRun], dict[str, Path], dict[str, xr.Dataset], list[dict[str, Any]]]:
    vruns = variant_runs(p, scene, variants)
    unique = list({vr.run.label: vr.run for vr in vruns}.values())
    paths = conv.execute(unique, store, scheduler, progress)
    datasets = {label: read_run(path) for label, path in paths.items() if not is_failure(path)}
    return vruns, paths, datasets, run_rows(vruns, paths, datasets, reference, p.error_times)


def collect(
    p: VariantsPlan, store: RunStore, scheduler: str | None, progress: bool
) -> VariantsData:
    scene = p.scene or study_scene(p.output_step)
    reference = _reference(p, store, progress)
    times = p.error_times
    if p.variants is None:
        singles, unavailable = available_variants(SINGLE_VARIANTS + COMBINED_VARIANTS)
    else:
        singles, unavailable = available_variants(p.variants)
    variants = [SEED, *singles]
    vruns, paths, datasets, rows = _measure(
        p, scene, variants, reference, store, scheduler, progress
    )
    orders = variant_orders(rows, times)
    differences = pair_differences(vruns, datasets, reference, times)
    summary = summary_rows(variants, rows, differences, orders, times)
    note = "not asked for (plan.combine = False)"
    if p.combine:
        combo, note = pick_combination(summary, variants, times[-1])
        if combo is not None and any(v.changes == combo.changes for v in variants):
            note += " (already run as a fixed combination)"
            combo = None
        if combo is not None:
            more, more_paths, more_data, more_rows = _measure(
                p, scene, [combo], reference, store, scheduler, progress
            )
            variants.append(combo)
            vruns += more
            paths.update(more_paths)
            datasets.update(more_data)
            rows += more_rows
            orders = variant_orders(rows, times)
            differences = pair_differences(vruns, datasets, reference, times)
            summary = summary_rows(variants, rows, differences, orders, times)
    failed = {label: path for label, path in paths.items() if is_failure(path)}
    reference_error = dict(
        zip(map(float, reference["time"].values), map(float, reference["T_error_rms"].values))
    )
    return VariantsData(
        p,
        variants,
        unavailable,
        note,
        vruns,
        rows,
        differences,
        orders,
        summary,
        failed,
        reference_error,
    )


def run_study(
    *,
    quick: bool = False,
    scheduler: str | None = None,
    progress: bool = True,
    out_dir: Path = Path("reports"),
    store: RunStore | None = None,
    plan_override: VariantsPlan | None = None,
) -> StudyResult:
    """The variants study (see the module docstring); `plan_override` is for tests."""
    started = time.perf_counter()
    p = plan_override or plan(quick)
    store, command = study_start("mpsbench study variants", quick, out_dir, store)
    data = collect(p, store, scheduler, progress)
    a_name, a_note = arrangement_of_a(p.pair_particles)
    figure = figure_variants(
        data.rows,
        data.variants,
        p.error_times,
        out_dir / "fig_variants.png",
        command,
        a_name,
        p.pair_particles,
    )
    runs_table = out_dir / "variants_runs.csv"
    _write_csv(runs_table, data.rows)
    summary_table = out_dir / "variants_summary.csv"
    _write_csv(summary_table, data.summary)
    # One entry per run ((a) and a jitter count can be the same run).
    unique = {r["run"]: r for r in data.rows if r["time"] == p.error_times[0]}
    seen = {k: r["wall_time"] for k, r in unique.items() if math.isfinite(r["wall_time"])}
    cpu = sum(
        r["cpu_per_step"] * r["steps"]
        for r in unique.values()
        if r["completed"] and math.isfinite(r["cpu_per_step"])
    )
    elapsed = time.perf_counter() - started
    markdown = _markdown(data, a_name, a_note, command, len(p.jitter_counts) == 2)
    markdown += conv.timing_note(started, sum(seen.values()))
    markdown += (
        f"The completed runs' stepping took {cpu:.0f} CPU seconds in all (phase process "
        "times), a measure of the set's cost that does not depend on the machine's load.\n"
    )
    numbers = {
        "summary": data.summary,
        "rows": data.rows,
        "unavailable": data.unavailable,
        "combination": data.combination_note,
        "failed": {k: str(v) for k, v in data.failed.items()},
        "elapsed": elapsed,
        "run_seconds": sum(seen.values()),
        "answers": answer_lines(
            data.summary, data.orders, p.error_times, len(p.jitter_counts) == 2
        ),
    }
    return StudyResult("variants", markdown, [figure], [runs_table, summary_table], numbers)


def _markdown(data: VariantsData, a_name: str, a_note: str, command: str, two_point: bool) -> str:
    p = data.plan
    times = p.error_times
    t_last = times[-1]
    counts = ", ".join(f"{n:,}" for n in p.jitter_counts)
    levels = " / ".join(map(str, p.converged_levels))
    lines = [
        "## MPS variants (hot_blob)",
        "",
        *answer_lines(data.summary, data.orders, times, two_point),
        "",
        f"Each variant is one change from the seed's MPS options (a combination: several), run "
        f"on hot_blob from (a) {a_name} and (b) lattice at N = {p.pair_particles:,} and from a "
        f"jittered lattice (0.1 l0) at N = {counts} for the observed order"
        + (" (two counts: a two-point fit, no standard error)" if two_point else "")
        + f". Errors: RMS of T against the grid-converged reference (projection {levels}), "
        f"{conv.METHOD} interpolation onto its cells; the (a)-(b) difference interpolates both "
        f"runs the same way onto the same cells. Points within {conv.FLOOR_MARGIN:g}x the "
        "interpolation floor or the reference's own error are left out of the order fits. "
        f"The {conv.AT_PARTICLES} error samples the reference at the fluid particles instead "
        "(bicubic spline; RMS over the particles of T_particle - T_ref(x_p, y_p)); its floor is "
        "the reference's level difference at the particles and the spline's own error, and its "
        f"order fit leaves out the points within {conv.FLOOR_MARGIN:g}x that floor. Cost: "
        "seconds per step on this shared 2-core machine, two runs at a time (see below the "
        f"table). Note: {a_note}.",
        "",
        f"Combination: {data.combination_note}.",
        "",
    ]
    if data.unavailable:
        lines += ["Variants not run (the options module does not accept them yet):", ""]
        lines += [f"- {name}: {reason}" for name, reason in data.unavailable.items()]
        lines += [""]
    head = [f"err (a) t={t:g}" for t in times] + [f"err (b) t={t:g}" for t in times]
    head += [f"(a)-(b) t={t:g}" for t in times]
    lines += [
        "| variant | outcome (a) / (b) | "
        + " | ".join(head)
        + f" | order t={t_last:g} | order {conv.AT_PARTICLES} t={t_last:g} | CPU s/step | "
        "CPU vs seed | stepping wall s/step | run wall s/step | PPE it/step |",
        "|---|---|" + "---|" * (len(head) + 7),
    ]
    for r in data.summary:
        cells = [_fmt(r[f"error_a_t{t:g}"]) for t in times]
        cells += [_fmt(r[f"error_b_t{t:g}"]) for t in times]
        cells += [_fmt(r[f"difference_ab_t{t:g}"]) for t in times]
        order = _fmt_order(r[f"order_t{t_last:g}"], r[f"order_stderr_t{t_last:g}"])
        order_at = _fmt_order(
            r[f"order_at_particles_t{t_last:g}"], r[f"order_at_particles_stderr_t{t_last:g}"]
        )
        outcome = " / ".join(
            _short(r[f"outcome_{role}"], r[f"stop_time_{role}"]) for role in ("a", "b")
        )
        lines.append(
            f"| {r['variant']} | {outcome} | "
            + " | ".join(cells)
            + f" | {order} | {order_at} | {_fmt(r['cpu_per_step_pair_mean'], '.3g')} | "
            f"{_fmt(r['cpu_per_step_ratio'], '.2f')} | "
            f"{_fmt(r['stepping_wall_per_step_pair_mean'], '.3g')} | "
            f"{_fmt(r['wall_per_step_pair_mean'], '.3g')} | "
            f"{_fmt(r['ppe_iterations_per_step_pair_mean'], '.1f')} |"
        )
    lines += [
        "",
        "Per-step costs are means over the (a) and (b) runs: CPU (the stepper's phase process "
        "times), stepping wall (the stepper's own wall time) and run wall (the whole solver call "
        "from set-up to its result; Numba compilation is not in it: each pool worker compiles "
        "before its first run). CPU vs seed is the geometric mean over every run (same "
        "arrangement and N) completed by both; it is the cost figure to quote, as wall times "
        "on this shared machine mostly measure the other jobs.",
        "",
        f"Jittered-lattice errors (RMS of T against the converged reference) by N, {conv.METHOD} "
        f'and {conv.AT_PARTICLES} (its floor in brackets; "(floor)": within '
        f"{conv.FLOOR_MARGIN:g}x the floor, left out of the fit):",
        "",
        "| variant | t | "
        + " | ".join(f"N={n:,} ({conv.METHOD})" for n in p.jitter_counts)
        + f" | order ({conv.METHOD}) | "
        + " | ".join(f"N={n:,} ({conv.AT_PARTICLES})" for n in p.jitter_counts)
        + f" | order ({conv.AT_PARTICLES}) |",
        "|---|---|" + "---|" * (2 * len(p.jitter_counts) + 2),
    ]
    for v in data.variants:
        for t in times:
            at = {
                r["particles"]: r
                for r in data.rows
                if r["variant"] == v.name and r["role"] == "jitter" and r["time"] == t
            }
            cells, cells_at = [], []
            for n in p.jitter_counts:
                r = at.get(n)
                if r is None or not r["completed"]:
                    cells.append("stopped" if r is not None else "-")
                    cells_at.append(cells[-1])
                else:
                    cells.append(_fmt(r["rms_T"]) + ("" if r["resolved"] else " (floor)"))
                    cells_at.append(
                        f"{_fmt(r['rms_T_at_particles'])} [{_fmt(r['at_particles_floor'], '.1e')}]"
                        + ("" if r["resolved_at_particles"] else " (floor)")
                    )
            entry = data.orders.get((v.name, t), {})
            lines.append(
                f"| {v.name} | {t:g} | "
                + " | ".join(cells)
                + f" | {conv._fmt_fit(entry.get('fit'))} | "
                + " | ".join(cells_at)
                + f" | {conv._fmt_fit(entry.get('fit_at_particles'))} |"
            )
    if data.failed:
        lines += ["", "Runs that did not complete:", "", *conv.failure_lines(data.failed)]
    lines += [
        "",
        "![MPS variants](fig_variants.png)",
        "",
        f"Tables: `variants_runs.csv` (one row per run and time, with per-phase wall seconds per "
        f"step), `variants_summary.csv`. Regenerate: `{command}`.",
        "",
    ]
    return "\n".join(lines)


def _fmt_order(slope: float, stderr: float) -> str:
    order = _fmt(slope, ".2f")
    if order != "-" and math.isfinite(stderr):
        order += f" ± {stderr:.2f}"
    return order


def _short(outcome: str, stop_time: float) -> str:
    if outcome in ("completed", "not run"):
        return outcome
    word = outcome.split(":")[0]
    return f"{word} at t = {stop_time:.2g}" if math.isfinite(stop_time) else word
