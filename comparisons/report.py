"""`make compare`: regenerate the report (reports/README.md and its pages) from stored or
fresh runs.

The index page (README.md) leads with the verdict table: one row per question of the
mission, each cell built from a study's headline numbers (`StudyResult.numbers`), with the
floor or tolerance that judges it and a link to the study's page. Each study's full section
is a page of its own (<study>.md, beside its figures and tables), as are the interpolation
floor (interpolation.md) and the one-line answers (answers.md); the index ends with
provenance. Every number in the report is computed by the studies, from run files.
"""

from __future__ import annotations

import importlib
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from comparisons.interpolate import interpolation_error_table
from comparisons.store import RunStore, checkout_relative
from comparisons.studies import STUDY_NAMES
from comparisons.studies.arrangement import run_study as run_arrangement_study
from comparisons.studies.common import (
    FIGURE_TIMES,
    StudyResult,
    StudySettings,
    format_order,
    format_percent,
    write_csv,
)
from comparisons.studies.heavy_layer_numbers import (
    BENARD_REFERENCES,
    steady_differences,
)
from comparisons.studies.measures import FLOOR_MARGIN
from comparisons.studies.method_variants import DEFAULT_NAME
from comparisons.verdict import NOT_RUN, section_heading, verdict_table
from mps.io import atomic_write_text
from mps.provenance import code_version, library_versions, machine

REPORT_DIR = Path(__file__).resolve().parent.parent / "reports"
# The arrangement study runs first, on the report's own set; the others after it.
OPTIONAL_STUDIES = tuple(name for name in STUDY_NAMES if name != "arrangement")


def interpolation_section(quick: bool, out_dir: Path) -> StudyResult:
    counts = (625, 2500, 10000) if quick else (625, 2500, 10000, 40000)
    rows = interpolation_error_table(counts=counts)
    path = write_csv(out_dir / "interpolation_floor.csv", rows)
    methods = sorted({r["method"] for r in rows})
    lines = [
        "## The interpolation floor",
        "",
        "Each interpolator's own error: the analytic field sampled at particles, interpolated "
        "onto the cell centres of a 200 x 200 grid and onto that grid shifted by irrational "
        "fractions of a cell (`comparisons.interpolate.FLOOR_SHIFTS`: never aligned with a "
        "particle lattice), compared with the exact field there; the floor is the largest. "
        "Each run is judged against the floor of its own arrangement (lattice, jitter; the "
        "larger of the two for any other). No mismatch in this report is claimed below the "
        "floor of the tool that measured it. Last column: the linear interpolant on the "
        "unshifted centres alone, where an aligned lattice reads round-off (why the floor "
        "uses shifted targets).",
        "",
        "| field | arrangement | N | "
        + " | ".join(f"{m} RMS" for m in methods)
        + " | linear RMS, aligned targets |",
        "|---|---|---|" + "---|" * (len(methods) + 1),
    ]
    keyed = {(r["field"], r["arrangement"], r["n_particles"], r["method"]): r for r in rows}
    for f in sorted({r["field"] for r in rows}):
        for a in sorted({r["arrangement"] for r in rows}):
            for n in counts:
                cells = [f"{keyed[(f, a, n, m)]['rms_error']:.2e}" for m in methods]
                cells.append(f"{keyed[(f, a, n, 'linear')]['aligned_rms_error']:.2e}")
                lines.append(f"| {f} | {a} | {n} | " + " | ".join(cells) + " |")
    lines += ["", "Table: `interpolation_floor.csv`.", ""]
    return StudyResult("interpolation", "\n".join(lines), tables=[path])


def answers(arrangement: StudyResult) -> str:
    n = arrangement.numbers
    mm = n["mismatch"]
    labels = sorted({k[0] for k in mm})
    lines = []
    ref = "converged" if any(k[1] == "converged" for k in mm) else None
    ref = ref or (sorted({k[1] for k in mm})[0] if mm else None)
    if ref is None or len(labels) < 2:
        lines.append(
            "- The arrangement study did not complete; see its failed runs on "
            "[arrangement.md](arrangement.md)."
        )
        return "\n".join(lines) + "\n"
    a_label = next(label for label in labels if label.startswith("(a)"))
    b_label = next(label for label in labels if label.startswith("(b)"))
    t = FIGURE_TIMES[-1]
    a, b = mm[(a_label, ref, t)], mm[(b_label, ref, t)]
    closer = a_label if a < b else b_label
    lines.append(
        f"- **Does MPS match the references?** At t = {t:g}, with "
        f"{n['plan'].particles} particles, the RMS difference of T from the {ref} reference "
        f"is {a:.2e} for {a_label} and {b:.2e} for {b_label} (interpolation floor "
        f"{n['floor']:.1e})." + _reference_spread(n.get("reference_pairs", []), t)
    )
    lines.append(
        f"- **Does the arrangement matter?** {closer} is closer to the {ref} reference, by a "
        f"factor {max(a, b) / min(a, b):.2f} at t = {t:g}. The seed found (a) closer than (b). "
        f"Note: {n['a_note']}."
    )
    walls = n["wall_times"]
    cost = ", ".join(f"{k} {v:.1f} s" for k, v in walls.items() if not math.isnan(v))
    lines.append(f"- **At what cost?** Wall time of each run (this machine): {cost}.")
    return "\n".join(lines) + "\n"


def study_answers(sections: list[StudyResult]) -> str:
    """One line each from the convergence, Pareto and stability studies, when they ran."""
    by_name = {s.name: s.numbers for s in sections}
    lines = []
    conv = by_name.get("convergence", {})
    if conv.get("orders"):
        fits = "; ".join(
            f"{name}: {format_order(slope, se, '+-')}"
            for name, (slope, se) in conv["orders"].items()
        )
        lines.append(
            f"- **Does MPS converge?** Observed order of the RMS error of T in l0 (fit of log "
            f"error against log l0): {fits}. A second-order method would show 2."
        )
    heavy = by_name.get("heavy_layer", {})
    if heavy.get("maxima"):
        counts_text = "; ".join(
            f"{label}: {len(found)} (" + ", ".join(f"t = {t:.3f}" for t, _, _ in found) + ")"
            for label, found in heavy["maxima"].items()
            if found
        )
        lines.append(
            "- **Does MPS show the seed's sudden kinetic-energy maxima (Fig. 3)?** Maxima found "
            f"(first one included): {counts_text}."
        )
    if heavy.get("steady"):
        mps_rows = [
            f"{solver}: Nu {dnu:+.1%}, vrms {dv:+.1%}"
            for solver, (dnu, dv) in steady_differences(heavy["steady"]).items()
            if solver not in BENARD_REFERENCES
        ]
        if mps_rows:
            lines.append(
                "- **Steady Benard against the references (their mean; N = "
                f"{heavy['plan'].particles}, arrangement (a))?** "
                + "; ".join(mps_rows)
                + ". "
                + benard_ladder_text(heavy.get("converged", {}).get("benard_rows", []))
                + "From a lattice at N = 2,500 and 10,000 it is the slow test "
                "tests/validation/test_benard.py (not run by this report; its measured values "
                "are written in that file)."
            )
    pareto = by_name.get("pareto", {})
    if pareto.get("front"):
        lines.append(
            "- **Run time against error:** the Pareto front is "
            + ", ".join(pareto["front"])
            + " (figure and tables on [pareto.md](pareto.md))."
        )
    stab = by_name.get("stability", {})
    if stab.get("answer"):
        lines.append(f"- **Where does it break?** {stab['answer']}")
    lines += [
        line for line in by_name.get("variants", {}).get("answers", []) if line.startswith("- ")
    ]
    at_particles = at_particles_orders_line(conv, by_name.get("variants", {}))
    if at_particles:
        lines.append(at_particles)
    return "\n".join(lines) + ("\n" if lines else "")


def benard_ladder_text(rows: list[dict[str, Any]]) -> str:
    """Each MPS method's steady Benard Nu (wall, volume), vrms and largest mean velocity at
    every count of the heavy-layer study's ladder, beside the references' finest level."""
    finest: dict[str, dict[str, Any]] = {}
    for r in rows:
        if r["solver"] in BENARD_REFERENCES:
            finest[r["solver"]] = r  # rows run coarse to fine
    by_method: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        if r["solver"] not in BENARD_REFERENCES:
            by_method.setdefault(r["solver"], []).append(r)
    if not by_method:
        return ""

    def series(method_rows: list[dict[str, Any]], name: str, spec: str) -> str:
        return " / ".join(format(r[name], spec) for r in method_rows)

    parts = [
        f"{solver} at {' / '.join(r['resolution'].removeprefix('N = ') for r in method_rows)}: "
        f"Nu wall {series(method_rows, 'nusselt_bottom', '.3f')}, Nu volume "
        f"{series(method_rows, 'nusselt_volume', '.3f')}, vrms "
        f"{series(method_rows, 'vrms', '.2f')}, max |<v>|/vrms "
        + " / ".join(format_percent(r["mean_v_max"], "-") for r in method_rows)
        for solver, method_rows in by_method.items()
    ]
    text = "By count, from arrangement (a): " + "; ".join(parts)
    if finest:
        ref = {
            name: sum(r[name] for r in finest.values()) / len(finest)
            for name in ("nusselt_bottom", "nusselt_volume", "vrms")
        }
        levels = ", ".join(f"{solver} {r['resolution']}" for solver, r in finest.items())
        text += (
            f"; references ({levels}): Nu wall {ref['nusselt_bottom']:.3f}, Nu volume "
            f"{ref['nusselt_volume']:.3f}, vrms {ref['vrms']:.2f}"
        )
    return text + " (the exact flow's mean velocity is zero; issue 18 must 6 asks below 0.5 %). "


def at_particles_orders_line(conv_numbers: dict[str, Any], variants: dict[str, Any]) -> str:
    """One answer line: the observed orders on the at-particles error (the converged reference
    sampled at the fluid particles), the seed's method against the variant with the highest,
    from the variants study's summary (last error time) and the convergence study's fits."""
    parts = []
    summary = variants.get("summary") or []
    # The per-time at-particles orders: "order_at_particles_t<t>" (the stderr, counts and
    # left-out keys have other prefixes).
    keys = [k for k in (summary[0] if summary else {}) if k.startswith("order_at_particles_t")]
    if keys:
        key = max(keys, key=lambda k: float(k.removeprefix("order_at_particles_t")))
        t = key.removeprefix("order_at_particles_t")

        def described(row: dict[str, Any]) -> str:
            slope = row[key]
            if not math.isfinite(slope):
                left = row.get(f"order_at_particles_left_out_t{t}", "")
                return "not measured (fewer than two jitter counts above the floor" + (
                    f"; left out: N = {left.replace(' ', ', ')})" if left else ")"
                )
            counts = row.get(f"order_at_particles_counts_t{t}", "").replace(" ", ", ")
            se = row.get(f"order_at_particles_stderr_t{t}", math.nan)
            return f"{format_order(slope, se, '+-')} (N = {counts})"

        seed = next((r for r in summary if r["variant"] == DEFAULT_NAME), None)
        others = [r for r in summary if r is not seed and math.isfinite(r[key])]
        text = f"variants study, jittered lattice, t = {t}: "
        text += f"the seed's method {described(seed)}" if seed else "the seed's method not run"
        if others:
            best = max(others, key=lambda r: r[key])
            text += f"; highest: {best['variant']} {described(best)}"
        parts.append(text)
    conv_orders = conv_numbers.get("orders_at_particles") or {}
    if conv_orders:
        parts.append(
            "convergence study (default options): "
            + "; ".join(
                f"{name}: {format_order(s, se, '+-')}" for name, (s, se) in conv_orders.items()
            )
        )
    if not parts:
        return ""
    return (
        "- **Observed order at the particles** (RMS over the fluid particles of T_particle - "
        f"T_ref(x_p, y_p), the converged reference sampled at the particles, points within "
        f"{FLOOR_MARGIN:g}x its own floor left out): " + "; ".join(parts) + "."
    )


def _reference_spread(pairs: list[dict[str, Any]], t: float) -> str:
    at_t = [r for r in pairs if abs(r["time"] - t) < 1e-12]
    if not at_t:
        return ""
    worst = max(at_t, key=lambda r: r["rms_T"])
    return (
        f" The Eulerian references differ from each other by at most {worst['rms_T']:.1e} "
        f"RMS ({worst['pair']}), so the MPS mismatch is an MPS error, not reference noise."
    )


def provenance_section(elapsed: float, quick: bool, full: bool) -> str:
    versions = ", ".join(f"{k} {v}" for k, v in library_versions().items())
    mode = "QUICK=1" if quick else ("FULL=1" if full else "default")
    return "\n".join(
        [
            "## Provenance",
            "",
            f"- Code version: `{code_version()}`",
            f"- Libraries: {versions}",
            f"- Machine: {machine()}",
            f"- `make compare` ({mode}) took {elapsed:.0f} s for the studies (runs reused from "
            "`runs/` where scene, options and solver code were unchanged).",
            "",
        ]
    )


def write_page(path: Path, title: str, body: str) -> Path:
    """One page of the report: its title, then its body."""
    atomic_write_text(path, checkout_relative(f"# {title}\n\n{body}\n"))
    return path


def write_study_page(result: StudyResult, out_dir: Path) -> Path:
    """One study's section as its own page, <out_dir>/<study>.md, beside its figures and
    tables (the report writes one per study; `mpsbench study` writes the one it ran)."""
    return write_page(out_dir / f"{result.name}.md", f"{result.name} study", result.markdown)


def not_made_banner(not_made: int, command: str) -> list[str]:
    """The index's warning that a render from the store alone lacked runs (none if none)."""
    if not not_made:
        return []
    return [
        f"**Incomplete: rendered from the run store alone (`mpsbench compare --from-store`), "
        f'which lacked {not_made} run(s).** Each reads "not made" where its row would be, '
        f"and every figure and answer that needs it is short of it; `{command}` makes them.",
        "",
    ]


def report_command(quick: bool, full: bool) -> str:
    """The command that makes the report of this mode."""
    return "make compare" + (" QUICK=1" if quick else "") + (" FULL=1" if full else "")


def report_dir(quick: bool, full: bool, root: Path = REPORT_DIR) -> Path:
    """Where a mode's report goes: the default in reports/, the full study sets in
    reports/full/, the quick smoke set in reports/quick/ (not committed), so that no mode's
    pages overwrite another's and both committed reports stay reproducible."""
    if full:
        return root / "full"
    if quick:
        return root / "quick"
    return root


def make_report(
    *,
    quick: bool = False,
    full: bool = False,
    scheduler: str | None = None,
    out_dir: Path | None = None,
    progress: bool = True,
    from_store: bool = False,
    store: RunStore | None = None,
) -> Path:
    """Run the studies of a mode (what the store lacks) and write its report; returns the
    index's path. With `from_store` no run is made: the report is rendered from the runs
    the store holds, and the index counts the runs it found missing (each reads "not made"
    where its row would be)."""
    started = time.perf_counter()
    out_dir = report_dir(quick, full) if out_dir is None else out_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    command = report_command(quick, full)
    # One run store for every study, so that a run two studies share is made once.
    store = RunStore() if store is None else store
    if from_store:
        store.clear_not_made()
    settings = StudySettings(
        quick=quick,
        scheduler=scheduler,
        progress=progress,
        out_dir=out_dir,
        store=store,
        command=command,
        from_store=from_store,
    )
    arrangement = run_arrangement_study(settings)
    sections: list[StudyResult] = [arrangement]
    # The other studies run their quick sets unless the full ones are asked for.
    optional_settings = replace(settings, quick=not full)
    for name in OPTIONAL_STUDIES:
        try:
            module = importlib.import_module(f"comparisons.studies.{name}")
        except ImportError:
            continue
        sections.append(module.run_study(optional_settings))
    sections.append(interpolation_section(quick, out_dir))
    not_made = len(store.not_made_records()) if from_store else 0
    return write_report(
        sections, out_dir, quick, full, time.perf_counter() - started, not_made=not_made
    )


def write_report(
    sections: list[StudyResult],
    out_dir: Path,
    quick: bool,
    full: bool,
    elapsed: float,
    *,
    not_made: int = 0,
) -> Path:
    """Every page of the report into out_dir: one per study (and the interpolation floor),
    the answers, and the index (README.md) with the verdict table, the list of pages and
    provenance. Returns the index's path. `not_made` runs were missing from a render from
    the store alone: the index says so first."""
    pages = [write_study_page(s, out_dir) for s in sections]
    by_name = {s.name: s for s in sections}
    arrangement = by_name.get("arrangement")
    answer_lines = (
        answers(arrangement)
        if arrangement is not None
        else f"- The arrangement study: {NOT_RUN}.\n"
    ) + study_answers(sections)
    answers_page = write_page(
        out_dir / "answers.md",
        "Answers",
        "One line per question, from the studies' numbers (the verdict table of "
        "[README.md](README.md) sums them up).\n\n" + answer_lines,
    )
    page_list = [f"- [Answers]({answers_page.name}): one line per question, every study."]
    page_list += [f"- [{section_heading(s)}]({page.name})" for s, page in zip(sections, pages)]
    command = report_command(quick, full)
    text = "\n".join(
        [
            "# mpsbench report",
            "",
            "MPS (Koshizuka & Oka 1996) against three Eulerian references on the seed's problems "
            "(Ichikawa, Labrosse & Kurita). All numbers are nondimensional (length L, time "
            "L^2/kappa) and were computed by the run that wrote this file. Regenerate with "
            f"`{command}`."
            + (
                ""
                if full or quick
                else " The full study sets (up to 160,000 particles) are a report of their own: "
                "[full/README.md](full/README.md) (`make compare FULL=1`)."
            )
            + " Each row of the verdict below is built from one study's numbers and links the "
            "page that holds its tables and figures.",
            "",
            *not_made_banner(not_made, command),
            "## Verdict",
            "",
            verdict_table(sections),
            "## Pages",
            "",
            *page_list,
            "",
            provenance_section(elapsed, quick, full),
        ]
    )
    path = out_dir / "README.md"
    atomic_write_text(path, checkout_relative(text))
    return path
