"""The report's first screen: one verdict row per question of the mission.

Each row is built from the headline numbers the studies return (StudyResult.numbers),
never recomputed, with the floor or tolerance that judges it and a link to the evidence;
a study that did not run, or a number it does not have, reads NOT_RUN.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

from comparisons.studies.common import (
    StudyResult,
    format_counts,
    format_number,
    format_order,
)
from comparisons.studies.composition_numbers import first_peak_agreement
from comparisons.studies.heavy_layer_numbers import (
    PEAK_PROMINENCE,
)
from comparisons.studies.measures import FLOOR_MARGIN
from comparisons.studies.method_variants import DEFAULT_NAME
from comparisons.studies.stability import OUTCOMES, STOPPED, outcome_category

NOT_RUN = "not run in this report"
# An observed order counts as convergence when it is above zero by this many standard
# errors of its slope (a two-point fit has none: then its sign alone).
ORDER_SIGMAS = 2.0


@dataclass(frozen=True)
class Verdict:
    """The measured cells of one verdict row: the number, the floor or tolerance that
    judges it (named), and the answer in one line."""

    number: str
    floor: str
    answer: str


def heading_anchor(heading: str) -> str:
    """The anchor GitHub gives a markdown heading: lower case, punctuation other than
    hyphens and underscores dropped, spaces made hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def section_heading(result: StudyResult) -> str:
    """The first section heading of a study's markdown (its page's one section); the
    study's name when it has none."""
    for line in result.markdown.splitlines():
        if line.startswith("## "):
            return line[3:].strip()
    return result.name


def page_link(result: StudyResult) -> str:
    """A relative link to a study's page and its section, from the index beside it."""
    return f"[{result.name}]({result.name}.md#{heading_anchor(section_heading(result))})"


def _positive(slope: float, stderr: float) -> bool:
    if math.isfinite(stderr):
        return slope - ORDER_SIGMAS * stderr > 0.0
    return slope > 0.0


def _order_answer(name: str, slope: float, stderr: float) -> str:
    if not math.isfinite(slope):
        return f"{name}: order not measured"
    if _positive(slope, stderr):
        return f"{name}: converges, order {slope:.2f}"
    return f"{name}: does not converge (order {slope:.2f})"


def _fit_text(slope: float, stderr: float, counts: list[int]) -> str:
    if not math.isfinite(slope):
        return "not measured"
    return f"{format_order(slope, stderr)} (N = {format_counts(counts)})"


def _ratio(numerator: float, denominator: float) -> float:
    return numerator / denominator if denominator > 0.0 else math.inf


def arrangement_verdict(n: dict[str, Any] | None, conv: dict[str, Any] | None = None) -> Verdict:
    """(a) against (b): their RMS mismatch from the converged reference at the last figure
    time, judged by the gap against FLOOR_MARGIN x the interpolation floor; with the
    convergence study's numbers, the answer as N grows for each method as well."""
    if n is None:
        if not conv or "arrangement_answer" not in conv:
            raise KeyError("arrangement")
        return Verdict(
            "no (a)/(b) pair at the seed's count: the arrangement study did not run",
            "the (a)-(b) difference is judged against the root sum of squares of the two "
            "runs' interpolation floors at each N",
            f"As N grows: {conv['arrangement_answer']}",
        )
    verdict = _arrangement_at_the_seed_count(n)
    if not conv or "arrangement_answer" not in conv:
        return verdict
    return Verdict(
        verdict.number,
        verdict.floor + "; as N grows, the (a)-(b) difference is judged against the root "
        "sum of squares of the two runs' interpolation floors at each N",
        verdict.answer + f". As N grows: {conv['arrangement_answer']}",
    )


def _arrangement_at_the_seed_count(n: dict[str, Any]) -> Verdict:
    mm = n["mismatch"]
    ref = (
        "converged"
        if any(k[1] == "converged" for k in mm)
        else min((k[1] for k in mm), default=None)
    )
    at_ref = [k for k in mm if k[1] == ref]
    a_label = next((k[0] for k in at_ref if k[0].startswith("(a)")), None)
    b_label = next((k[0] for k in at_ref if k[0].startswith("(b)")), None)
    both = {k[2] for k in at_ref if k[0] == a_label} & {k[2] for k in at_ref if k[0] == b_label}
    if not both:
        return Verdict(
            "not measured",
            "-",
            "the arrangement study did not complete: no time with both arrangements' mismatch",
        )
    t = max(both)
    a, b = mm[(a_label, ref, t)], mm[(b_label, ref, t)]
    floor = n["floor"]
    bar = FLOOR_MARGIN * floor
    closer = a_label if a < b else b_label
    ratio = _ratio(max(a, b), min(a, b))
    gap = abs(a - b)
    spread = [r for r in n.get("reference_pairs", []) if abs(r["time"] - t) < 1e-12]
    floor_text = (
        f"interpolation floor {floor:.1e} (N = {n['plan'].particles}): a gap below "
        f"{FLOOR_MARGIN:g}x it ({bar:.1e}) is not resolved"
    )
    if spread:
        worst = max(spread, key=lambda r: r["rms_T"])
        floor_text += f"; the references differ by at most {worst['rms_T']:.1e}"
    number = (
        f"RMS difference of T from the {ref} reference at t = {t:g}, N = "
        f"{n['plan'].particles}: {a_label} {a:.2e}, {b_label} {b:.2e} (ratio {ratio:.2f})"
    )
    if gap > bar:
        answer = (
            f"Yes: {closer} is {ratio:.2f}x closer; the gap {gap:.1e} is above "
            f"{FLOOR_MARGIN:g}x the floor"
        )
    else:
        answer = f"Not resolved: the gap {gap:.1e} is within {FLOOR_MARGIN:g}x the floor"
    return Verdict(number, floor_text, answer)


def _variant_orders(
    summary: list[dict[str, Any]],
) -> tuple[str, dict[str, Any] | None, dict[str, Any] | None] | None:
    """The variants study's at-particles orders at its last error time: (time, the seed's
    row, the row of the variant with the highest order); None without such orders."""
    keys = [k for k in (summary[0] if summary else {}) if k.startswith("order_at_particles_t")]
    if not keys:
        return None
    t = max((k.removeprefix("order_at_particles_t") for k in keys), key=float)
    key = f"order_at_particles_t{t}"
    seed = next((r for r in summary if r["variant"] == DEFAULT_NAME), None)
    others = [r for r in summary if r is not seed and math.isfinite(r[key])]
    return t, seed, max(others, key=lambda r: r[key], default=None)


def _summary_fit(row: dict[str, Any], t: str) -> tuple[float, float, list[int]]:
    counts = str(row.get(f"order_at_particles_counts_t{t}", "")).split()
    return (
        row[f"order_at_particles_t{t}"],
        row.get(f"order_at_particles_stderr_t{t}", math.nan),
        [int(c) for c in counts],
    )


def convergence_verdict(variants: dict[str, Any], conv: dict[str, Any]) -> Verdict:
    """The observed order at the particles of the seed's method and of the best variant:
    the variants study's (every variant) first, the convergence study's (to larger N, its
    one series variant) beside it, both on the jittered lattice at the last error time."""
    parts, answers = [], []
    floor_note = ""
    found = _variant_orders(variants.get("summary") or [])
    if found:
        t, seed, best = found
        texts = []
        for row, name in ((seed, "seed's method"), (best, best and best["variant"])):
            if row is None:
                continue
            slope, se, counts = _summary_fit(row, t)
            texts.append(f"{name} {_fit_text(slope, se, counts)}")
            answers.append(_order_answer(name, slope, se))
        parts.append(f"variants study, t = {t}: " + "; ".join(texts))
        if seed is not None and math.isfinite(seed.get("at_particles_floor_max", math.nan)):
            floor_note = f" (largest at-particles floor {seed['at_particles_floor_max']:.1e})"
    # The convergence study's series on the variants study's order arrangement, the
    # jittered lattice.
    fits = [f for f in conv.get("at_particles_fits") or [] if f["arrangement"] == "jitter"]
    if fits:
        t_last = max(f["time"] for f in fits)
        texts = []
        for f in sorted((f for f in fits if f["time"] == t_last), key=lambda f: f["variant"]):
            name = "seed's options" if not f["variant"] else f["variant"]
            texts.append(f"{name} {_fit_text(f['slope'], f['stderr'], f['particles'])}")
            if not found:
                answers.append(_order_answer(name, f["slope"], f["stderr"]))
        parts.append(f"convergence study, t = {t_last:g}: " + "; ".join(texts))
    if not parts:
        raise KeyError("order_at_particles")
    floor_text = (
        "± standard error of the slope (none from two counts); counts within "
        f"{FLOOR_MARGIN:g}x the at-particles floor left out{floor_note}; convergence: order "
        f"above 0 by {ORDER_SIGMAS:g} standard errors"
    )
    number = "Order in l0 at the particles, jittered lattice: " + "; ".join(parts)
    return Verdict(number, floor_text, "; ".join(answers))


def pareto_verdict(n: dict[str, Any]) -> Verdict:
    """The wall time of the cheapest MPS series at the target error (FiPy's at its grid),
    against the cheapest run of each grid solver at that error; and the best MPS family's
    wall time over FiPy's and projection's along their fronts at the errors both reach."""
    result = n["answer"]
    target = result["target"]
    equal = list(n["equal_error"].values())
    compared = []
    for e in equal:
        if e["kind"] == "measured":
            low, high = f"{min(e['ratio']):.3g}x", f"{max(e['ratio']):.3g}x"
            span = low if low == high else f"{low}-{high}"
            errors = f"{e['errors'][0]:.1e}-{e['errors'][-1]:.1e}"
            compared.append(f"{span} {e['b']}'s (errors {errors})")
        else:
            why = "no common error" if e["kind"] == "no overlap" else "no error-time curve"
            compared.append(f"{e['b']}: {why}")
    equal_clause = (
        f"; along the fronts (interpolated, never extrapolated) {equal[0]['a']} needs "
        + ", ".join(compared)
        if equal
        else ""
    )
    if target is None:
        return Verdict(
            "not measured",
            "-",
            "the FiPy target run did not finish: no error to match" + equal_clause,
        )
    error = result["target_error"]
    floor_text = (
        f"target: {error:.2e}, the RMS error of T of {target['run']} at t = "
        f"{target['time']:g} against the converged reference (whose own error is "
        f"{target['reference_error_rms']:.1e}"
        + (
            ""
            if result["target_resolved"]
            else "; not resolved by it: the target is the larger of the two, a bound that "
            "favours MPS"
        )
        + ")"
    )
    priced = [
        e
        for e in result["arrangements"].values()
        if e["kind"] in ("measured", "extrapolated") and math.isfinite(e["wall_time"])
    ]
    grids: dict[str, list[dict[str, Any]]] = {}
    for r in n["grid_runs"]:
        grids.setdefault(r["solver"], []).append(r)
    cheapest = {
        solver: min(
            (r for r in runs if r["rms_T"] <= error and math.isfinite(r["wall_time"])),
            key=lambda r: r["wall_time"],
            default=None,
        )
        for solver, runs in grids.items()
    }
    if not priced:
        best_error = min(
            (e["best_error"] for e in result["arrangements"].values()), default=math.nan
        )
        return Verdict(
            f"MPS: no series reaches {error:.2e} (best {format_number(best_error)})",
            floor_text,
            "MPS does not reach the grid solvers' error in these runs and has no order to "
            "extrapolate from" + equal_clause,
        )
    best = min(priced, key=lambda e: e["wall_time"])
    extrapolated = best["kind"] == "extrapolated"
    how = (
        f"extrapolated to N ~ {best['particles']:.3g}"
        if extrapolated
        else f"measured at N = {best['particles']:,}"
    )
    cells, ratios, unreached = [], [], []
    for solver, run in cheapest.items():
        if run is None:
            least = min(r["rms_T"] for r in grids[solver])
            cells.append(f"{solver}: no run reaches it (best {least:.2e})")
            unreached.append(solver)
            continue
        ratio = _ratio(best["wall_time"], run["wall_time"])
        cells.append(f"{run['run']} {run['wall_time']:.1f} s (MPS {ratio:.3g}x)")
        ratios.append(f"{ratio:.3g}x {solver}'s")
    number = f"{best['name']}: {best['wall_time']:.3g} s ({how}); " + "; ".join(cells)
    if extrapolated:
        floor_text += (
            f"; MPS beyond N = {best['largest_n']:,} from its fitted error slope "
            f"{best['error_slope']:.2f} in N and wall time ~ N^{best['time_slope']:.2f}"
            + (
                f" (fitted to N = {' / '.join(f'{n:,}' for n in best['time_fit_counts'])})"
                if best.get("time_fit_counts")
                else ""
            )
        )
    answer = (
        f"At equal error MPS needs {', '.join(ratios)} wall time"
        if ratios
        else "No grid run reaches the target error"
    )
    if extrapolated:
        answer += " (extrapolated: no MPS run reaches it)"
    if unreached:
        answer += f"; no {', '.join(unreached)} run reaches it"
    return Verdict(number, floor_text, answer + equal_clause)


def stability_verdict(n: dict[str, Any]) -> Verdict:
    """The stress runs' outcomes, counted per outcome (stopped ones per cause), the
    absolute tolerance that separates the first two, and the study's answer per count."""
    outcomes = list(n["outcomes"].values())
    tolerance = n["tolerance"]
    counts = {o: sum(1 for x in outcomes if outcome_category(x) == o) for o in OUTCOMES}
    causes: dict[str, int] = {}
    for x in outcomes:
        if outcome_category(x) == STOPPED:
            causes[x] = causes.get(x, 0) + 1
    cells = []
    for o in OUTCOMES:
        if o == STOPPED and causes:
            cells += [f"{cause} {c}" for cause, c in sorted(causes.items())]
        else:
            cells.append(f"{o} {counts[o]}")
    number = f"{len(outcomes)} stress runs: " + ", ".join(cells)
    floor_text = (
        f"tolerance {tolerance:.2e}: the RMS error of T of {n['tolerance_run']} against the "
        "converged reference"
        if math.isfinite(tolerance)
        else f"tolerance not measured: {n['tolerance_run']} did not finish"
    )
    # The study's own line: it names the counts each statement holds at and labels a
    # sweep value whose outcome differs between them "not converged".
    answer = n["answer"]
    return Verdict(number, floor_text, answer)


def variants_verdict(n: dict[str, Any]) -> Verdict:
    """The variant that brings (a) and (b) closest and the one with the highest order at
    the particles, against the seed's method, with the cost per step of each."""
    summary = n["summary"]
    seed = next((r for r in summary if r["variant"] == DEFAULT_NAME), None)
    difference_keys = [
        k for k in (summary[0] if summary else {}) if k.startswith("difference_ab_t")
    ]
    if seed is None or not difference_keys:
        raise KeyError("difference_ab")
    t = max((k.removeprefix("difference_ab_t") for k in difference_keys), key=float)
    key = f"difference_ab_t{t}"
    paired = [r for r in summary if math.isfinite(r[key])]
    closest = min(paired, key=lambda r: r[key], default=None)
    orders = _variant_orders(summary)
    highest = orders[2] if orders else None
    floor = seed["floor"]
    parts, answers = [], []
    if closest is not None and math.isfinite(seed[key]):
        resolved = closest[key] > FLOOR_MARGIN * floor
        parts.append(
            f"closest (a)-(b): {closest['variant']}, RMS difference of T {closest[key]:.2e} at "
            f"t = {t} (seed's {seed[key]:.2e}, {_ratio(seed[key], closest[key]):.2f}x closer)"
            + ("" if resolved else f", within {FLOOR_MARGIN:g}x the floor: not resolved")
        )
        answers.append(
            f"{closest['variant']} brings (a) and (b) closest"
            if closest is not seed
            else "no variant brings (a) and (b) closer than the seed's method"
        )
    if highest is not None:
        o_t = orders[0]
        slope, se, _ = _summary_fit(highest, o_t)
        seed_slope = seed[f"order_at_particles_t{o_t}"]
        parts.append(
            f"highest order at the particles: {highest['variant']} {format_order(slope, se)} "
            f"(seed's {format_number(seed_slope, '.2f')})"
        )
        if math.isfinite(seed_slope) and seed_slope >= slope:
            highest = None  # no variant's order above the seed's: none is named for it
            answers.append("no variant raises the order above the seed's method's")
        else:
            answers.append(f"{highest['variant']} has the highest order ({slope:.2f})")
    for row in {id(r): r for r in (closest, highest) if r is not None and r is not seed}.values():
        ratio = row.get("cpu_per_step_ratio", math.nan)
        if math.isfinite(ratio):
            parts.append(f"{row['variant']} costs {ratio:.2f}x the seed's CPU per step")
    if not parts:
        raise KeyError(key)
    if closest is not None and closest is highest and closest is not seed:
        answers = [f"{closest['variant']}: closest (a)-(b) and the highest order"]
    floor_text = (
        f"interpolation floor {floor:.1e} (N of the (a), (b) runs): an (a)-(b) difference "
        f"within {FLOOR_MARGIN:g}x it is not resolved"
    )
    return Verdict("; ".join(parts), floor_text, "; ".join(answers))


def heavy_layer_verdict(n: dict[str, Any]) -> Verdict:
    """The heavy layer's converged measures first (the first kinetic-energy maximum and the
    heavy fraction above the layer at t = 0.2, FiPy on its ladder against MPS), then the
    seed's finding of two sudden later maxima, as a count labelled by whether FiPy's two
    finest levels agree on it."""
    c = n.get("converged")
    if not c or not c["rows"]:
        raise KeyError("converged")
    rows = {r["run"]: r for r in c["rows"]}
    fipy = [r for label, r in rows.items() if label.startswith("fipy")]
    mps = [r for label, r in rows.items() if not label.startswith("fipy")]
    if not fipy:
        raise KeyError("FiPy levels")
    finest = fipy[-1]

    def first(r: dict[str, Any]) -> str:
        return (
            f"t = {format_number(r['first_max_time'], '.3f')}, KE "
            f"{format_number(r['first_max_kinetic_energy'], '.4g')}"
        )

    number = (
        f"first kinetic-energy maximum: {finest['run']} {first(finest)}; "
        + "; ".join(f"{r['run']} {first(r)}" for r in mps)
        + f". Heavy fraction above y = 0.1 at t = 0.2: {finest['run']} "
        f"{format_number(finest.get('fraction_above@0.2'), '.3f')}; "
        + "; ".join(f"{r['run']} {format_number(r.get('fraction_above@0.2'), '.3f')}" for r in mps)
    )
    labels = c["labels"]
    floor_text = (
        f"FiPy levels {', '.join(r['run'] for r in fipy)}: first maximum's value "
        f"{labels['first_max_kinetic_energy']}; maxima after the first "
        f"{labels['maxima_after_first']}; "
        + (
            "; ".join(
                f"{solver} counts: first maximum's value {m['first_max_kinetic_energy']}"
                for solver, m in c.get("mps_labels", {}).items()
            )
            or "MPS at one count"
        )
    )
    later = ", ".join(f"{r['run']} {r['maxima_after_first']:.0f}" for r in (*mps, finest))
    reference_ke = finest["first_max_kinetic_energy"]
    errors = [
        f"{r['run']} {abs(r['first_max_kinetic_energy'] / reference_ke - 1):.0%}"
        for r in mps
        if math.isfinite(r["first_max_kinetic_energy"])
    ]
    answer = (
        "First maximum's kinetic energy off FiPy's finest level by: "
        + (", ".join(errors) or "-")
        + f". The seed's two sudden later maxima: counts {later} "
        + f"(prominence >= {PEAK_PROMINENCE:g}x the largest; FiPy's levels: "
        + f"{labels['maxima_after_first']})"
    )
    return Verdict(number, floor_text, answer)


def composition_verdict(n: dict[str, Any]) -> Verdict:
    """Rayleigh-Taylor: the first vrms maximum of the finest run of each solver series against
    the converged reference, the equal-run-time answer for the C L1 difference, and the later
    flow from the smoothed interface (composition_after_overturn.answer)."""
    ref = n["reference"]
    rows = n["rows"]
    if not rows:
        raise KeyError("rows")
    finest: dict[str, dict[str, Any]] = {}
    for r in rows:
        if r["series"] not in finest or r["resolution"] > finest[r["series"]]["resolution"]:
            finest[r["series"]] = r
    # Each series' first maximum at its two finest resolutions decides whether its finest
    # run's value is a finding.
    agreement = {series: first_peak_agreement(rows, series) for series in finest}
    number = (
        f"first vrms maximum: reference {ref['first_peak']:.4g} at t = "
        f"{ref['first_peak_time']:.1f} ({ref['first_peak_is']}); "
        + "; ".join(
            f"{r['label']} {format_number(r['first_peak'], '.3g')} at t = "
            f"{format_number(r['first_peak_time'], '.0f')} "
            f"({format_number(r.get('error first_peak'), '+.0%')}, {agreement[series]})"
            for series, r in finest.items()
        )
    )
    floors = ", ".join(
        f"{r['label']} {format_number(r.get('C_floor'), '.1e')}" for r in finest.values()
    )
    first_status = ref["scalars"].get("first_max_vrms", {}).get("status", "-")
    floor_text = (
        f"reference levels {format_counts(ref['levels'])}: first maximum {first_status}; "
        f"C L1 floors (each run's own on the exact initial C): {floors}"
    )
    answer = "C L1 at t = 300: " + n["answer"].get("C_l1@300", "-")
    answer += ". First maximum: " + n["answer"].get("first_peak", "-")
    answer += ". After the first overturn, " + n.get("after_overturn_answer", "not measured")
    return Verdict(number, floor_text, answer)


# (question, the studies its row is built from, the builder of its cells)
VERDICT_QUESTIONS: tuple[tuple[str, tuple[str, ...], Any], ...] = (
    (
        "(1) Does the initial arrangement matter?",
        ("arrangement", "convergence"),
        lambda s: arrangement_verdict(s.get("arrangement"), s.get("convergence")),
    ),
    (
        "(2) Does MPS converge, and at what order?",
        ("variants", "convergence"),
        lambda s: convergence_verdict(s.get("variants", {}), s.get("convergence", {})),
    ),
    (
        "(3) What does equal accuracy cost against each grid solver?",
        ("pareto",),
        lambda s: pareto_verdict(s["pareto"]),
    ),
    ("(4) Where does MPS break?", ("stability",), lambda s: stability_verdict(s["stability"])),
    ("(5) Which variant helps most?", ("variants",), lambda s: variants_verdict(s["variants"])),
    (
        "(6) Composition, heavy layer: does MPS match the converged measures and the seed's "
        "sudden maxima?",
        ("heavy_layer",),
        lambda s: heavy_layer_verdict(s["heavy_layer"]),
    ),
    (
        "(7) Chemical mixing (Rayleigh-Taylor): at equal run time, which solver is closer to "
        "the converged reference?",
        ("composition",),
        lambda s: composition_verdict(s["composition"]),
    ),
)


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def verdict_table(sections: list[StudyResult]) -> str:
    """The index's verdict table: one row per question, from the studies' numbers only; a
    study that did not run, or a number it did not report, gives a row that says so."""
    by_name = {s.name: s for s in sections}
    numbers = {s.name: s.numbers for s in sections}
    lines = [
        "| question | number | uncertainty or floor | answer | evidence |",
        "|---|---|---|---|---|",
    ]
    for question, studies, build in VERDICT_QUESTIONS:
        ran = [by_name[name] for name in studies if name in by_name]
        if not ran:
            verdict = Verdict(NOT_RUN, "-", f"{NOT_RUN}: the {' and '.join(studies)} study")
        else:
            try:
                verdict = build(numbers)
            except KeyError as missing:
                verdict = Verdict(
                    NOT_RUN, "-", f"{NOT_RUN}: the study's numbers have no {missing.args[0]}"
                )
        evidence = ", ".join(page_link(r) for r in ran) or "-"
        cells = (question, verdict.number, verdict.floor, verdict.answer, evidence)
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"
