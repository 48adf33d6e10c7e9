"""The answers of the variants study, from its summary rows and order fits: which variant
brings (a) and (b) closest, which raises the observed order, at what cost per step, and
how the runs ended.
"""

from __future__ import annotations

import math
from typing import Any

from comparisons.studies.common import format_counts, format_number
from comparisons.studies.measures import AT_PARTICLES, FLOOR_MARGIN, METHOD
from comparisons.studies.method_variants import DEFAULT_NAME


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
                f"(at t = {t_first:g}: {format_number(best[first_key])} against "
                f"{format_number(seed[first_key])}, {_ratio(seed[first_key], best[first_key])}x)"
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


def _order_answer(
    orders: dict[tuple[str, float], dict[str, Any]], t: float, two_point: bool, suffix: str
) -> str:
    """One sentence on the observed orders at time t on one error (suffix "" for METHOD,
    "_at_particles" for the at-particles error): the highest, the seed's, and which variants
    beat the seed's, with the jitter counts above the floor."""
    what = (
        f"On the {METHOD} error onto the reference's cells"
        if not suffix
        else f"On the {AT_PARTICLES} error (the reference sampled at the fluid particles, "
        "against its own floor)"
    )
    fit_key, used_key, left_key = f"fit{suffix}", f"used{suffix}", f"left_out{suffix}"
    at_t = {name: e for (name, tt), e in orders.items() if tt == t}
    fits = [(name, e[fit_key]) for name, e in at_t.items() if e.get(fit_key) is not None]
    floor = "floor" if suffix else "interpolation floor or the reference's own error"
    if not fits:
        left = sorted({n for e in at_t.values() for n in e.get(left_key, [])})
        left_text = (
            f"; left out as unresolved or stopped: N = {_sorted_counts(left)}" if left else ""
        )
        return (
            f"{what}: no variant has two resolved jitter counts at t = {t:g} (errors within "
            f"{FLOOR_MARGIN:g}x the {floor} are left out{left_text}), so no order is "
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
        f"N = {_sorted_counts(at_t[name][used_key])} above {FLOOR_MARGIN:g}x the {floor}, {kind})"
    )
    if seed_fit is None:
        left = seed_entry.get(left_key, [])
        return text + (
            "; the seed's method has fewer than two resolved jitter counts"
            + (f" (left out: N = {_sorted_counts(left)})" if left else "")
            + "."
        )
    text += (
        f"; the seed's method: {seed_fit.slope:.2f} (N = {_sorted_counts(seed_entry[used_key])})"
    )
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
    if row[key] > FLOOR_MARGIN * floor:
        return f"; interpolation floor {floor:.1e}, so the difference is resolved"
    return (
        f"; interpolation floor {floor:.1e}: within {FLOOR_MARGIN:g}x of it, so the "
        "difference is not resolved"
    )


def _sorted_counts(ns: list[int]) -> str:
    return format_counts(sorted(ns))
