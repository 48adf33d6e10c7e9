"""Does the initial arrangement matter, and does the answer change as N grows?

The seed answers its problem 3.1 at one count. Here the convergence study's hot_blob runs
from (a) relaxed, (b) lattice and the jittered lattice, at every count of its plan, with
the seed's method and with the best preset, give per method, count and seed time:

- each arrangement's at-particles RMS error of T against the grid-converged reference
  (the primary MPS measure, `comparisons.studies.measures`), with its floor;
- the (a)-(b) difference: the RMS of T_a - T_b with both runs interpolated (METHOD) onto
  the reference's cells, and its floor, the root sum of squares of the two runs'
  interpolation floors (each the interpolator's own error on the initial field at that
  count and arrangement): a difference within FLOOR_MARGIN of it is not resolved;
- the verdict "(a) and (b) differ" when the difference is resolved;
- the same question at the particles: the gap between (a)'s and (b)'s at-particles errors
  against FLOOR_MARGIN x the root sum of squares of their at-particles floors (that floor
  does not grow as N falls, so this is the sharper test at small N).

Every number comes from the convergence study's stored runs.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import xarray as xr

from comparisons.plots import new_figure, save_figure
from comparisons.studies.common import (
    ARRANGEMENT_NAMES,
    StudyRun,
    format_counts,
    format_number,
)
from comparisons.studies.measures import ERROR_TIMES, FLOOR_MARGIN, METHOD, ab_difference

ARRANGEMENTS = ("relaxed", "lattice", "jitter")
SEED_METHOD = ""  # the variant name of the seed's options in the convergence rows


def method_label(variant: str) -> str:
    return "seed's method" if variant == SEED_METHOD else f"{variant} preset"


def effect_rows(
    runs: list[StudyRun],
    rows: list[dict[str, Any]],
    datasets: dict[str, xr.Dataset],
    reference: xr.Dataset,
    methods: tuple[str, ...],
) -> list[dict[str, Any]]:
    """One row per method (a convergence variant name, "" for the seed's), count and time."""
    by_key = {(r["variant"], r["arrangement"], r["particles"], r["time"]): r for r in rows}
    label_of = {(r.variant, r.arrangement, r.particles): r.label for r in runs}
    counts = sorted({r.particles for r in runs if r.solver == "mps"})
    out = []
    for variant in methods:
        for n in counts:
            a_label = label_of.get((variant, "relaxed", n))
            b_label = label_of.get((variant, "lattice", n))
            pair = [datasets.get(a_label or ""), datasets.get(b_label or "")]
            differences = (
                ab_difference(pair[0], pair[1], reference, ERROR_TIMES)
                if all(ds is not None for ds in pair)
                else {}
            )
            for t in ERROR_TIMES:
                row: dict[str, Any] = {"method": method_label(variant), "particles": n, "time": t}
                floors = []
                for arrangement in ARRANGEMENTS:
                    found = by_key.get((variant, arrangement, n, t))
                    name = arrangement
                    row[f"error_{name}"] = found["rms_T_at_particles"] if found else math.nan
                    row[f"floor_{name}"] = found["at_particles_floor_rms"] if found else math.nan
                    if found and arrangement in ("relaxed", "lattice"):
                        floors.append(found["interpolation_floor_rms"])
                difference = differences.get(t, math.nan)
                floor = math.sqrt(sum(f * f for f in floors)) if len(floors) == 2 else math.nan
                at_floor = math.hypot(row["floor_relaxed"], row["floor_lattice"])
                at_gap = abs(row["error_relaxed"] - row["error_lattice"])
                row.update(
                    error_gap_ab=at_gap,
                    error_gap_floor=at_floor,
                    error_gap_resolved=bool(
                        math.isfinite(at_gap) and at_gap > FLOOR_MARGIN * at_floor
                    ),
                    difference_ab=difference,
                    difference_floor=floor,
                    resolved=bool(math.isfinite(difference) and difference > FLOOR_MARGIN * floor),
                    error_ratio_ab=row["error_relaxed"] / row["error_lattice"],
                )
                out.append(row)
    return out


def answer_line(rows: list[dict[str, Any]]) -> str:
    """The one-line answer: per method, at the last time, over N: the (a)-(b) field
    difference and the gap of their at-particles errors, each against its floor, and the
    counts where a run of the pair stopped (or, rendered from the store alone, was not made)."""
    t = ERROR_TIMES[-1]
    parts = []
    for method in dict.fromkeys(r["method"] for r in rows):
        every = [r for r in rows if r["method"] == method and r["time"] == t]
        mine = [r for r in every if math.isfinite(r["difference_ab"])]
        missing = [r["particles"] for r in every if not math.isfinite(r["difference_ab"])]
        stopped = (
            f"; no (a)/(b) pair at N = {format_counts(missing)} (a run stopped or was not made, "
            "see the convergence page's failed runs)"
        )
        if not mine:
            parts.append(f"{method}: no (a)/(b) pair completed" + stopped)
            continue
        counts = format_counts(r["particles"] for r in mine)
        values = " / ".join(format_number(r["difference_ab"]) for r in mine)
        ratios = " / ".join(format_number(r["error_ratio_ab"], ".2f") for r in mine)
        parts.append(
            f"{method}: (a)-(b) RMS difference of T {values} at N = {counts} "
            f"({_where(mine, 'resolved')}); at the particles, error (a) / error (b) {ratios} "
            f"({_where(mine, 'error_gap_resolved')})" + (stopped if missing else "")
        )
    return f"At t = {t:g}: " + "; ".join(parts) + "."


def _where(rows: list[dict[str, Any]], flag: str) -> str:
    resolved = [r["particles"] for r in rows if r[flag]]
    if len(resolved) == len(rows):
        return "resolved at every N"
    if resolved:
        return f"resolved at N = {format_counts(resolved)} only"
    return "within its floor at every N"


def figure_arrangement_effect(rows: list[dict[str, Any]], out: Path, command: str) -> Path:
    fig, axes = new_figure(1, 2, figsize=(11, 4.4), constrained_layout=True)
    left, right = axes
    markers = {"relaxed": "o", "lattice": "s", "jitter": "^"}
    for i, method in enumerate(dict.fromkeys(r["method"] for r in rows)):
        colour = f"C{i}"
        for t, style in zip(ERROR_TIMES, ("--", "-")):
            mine = [r for r in rows if r["method"] == method and r["time"] == t]
            n = [r["particles"] for r in mine]
            left.plot(
                n,
                [r["difference_ab"] for r in mine],
                style,
                marker="o",
                color=colour,
                label=f"{method}, t = {t:g}",
            )
            if t == ERROR_TIMES[-1]:
                left.plot(
                    n,
                    [FLOOR_MARGIN * r["difference_floor"] for r in mine],
                    ":",
                    color=colour,
                    label=f"{method}: {FLOOR_MARGIN:g} x floor",
                )
                for arrangement, marker in markers.items():
                    right.plot(
                        n,
                        [r[f"error_{arrangement}"] for r in mine],
                        "-",
                        marker=marker,
                        color=colour,
                        label=f"{method}, {ARRANGEMENT_NAMES[arrangement]}",
                    )
    for ax in axes:
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("fluid particles N")
    left.set_ylabel(f"RMS of T(a) - T(b) on the reference cells ({METHOD})")
    left.set_title("(a) against (b)", fontsize=10)
    right.set_ylabel(f"at-particles RMS error of T, t = {ERROR_TIMES[-1]:g}")
    right.set_title("each arrangement against the converged reference", fontsize=10)
    left.legend(fontsize=7)
    right.legend(fontsize=7)
    return save_figure(fig, out, "Does the arrangement matter as N grows?", command)


def markdown_block(rows: list[dict[str, Any]], figure_name: str, table_name: str) -> list[str]:
    lines = [
        "### Does the arrangement matter as N grows?",
        "",
        answer_line(rows),
        "",
        "The (a)-(b) difference interpolates both runs the same way onto the reference's "
        f"cells ({METHOD}); its floor is the root sum of squares of their interpolation "
        f"floors, and a difference above {FLOOR_MARGIN:g}x that floor is resolved. Errors: "
        "at-particles RMS error of T against the converged reference (its floor beside it).",
        "",
        "| method | N | t | (a)-(b) | floor | resolved | err (a) relaxed | err (b) lattice "
        "| err jitter | at-particles floor | (a) / (b) | gap resolved at the particles |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['method']} | {r['particles']:,} | {r['time']:g} "
            f"| {format_number(r['difference_ab'])} | {format_number(r['difference_floor'])} "
            f"| {'yes' if r['resolved'] else 'no'} | {format_number(r['error_relaxed'])} "
            f"| {format_number(r['error_lattice'])} | {format_number(r['error_jitter'])} "
            f"| {format_number(r['floor_lattice'])} | {format_number(r['error_ratio_ab'], '.2f')} "
            f"| {'yes' if r['error_gap_resolved'] else 'no'} |"
        )
    lines += [
        "",
        f"![The arrangement effect against N]({figure_name})",
        "",
        f"Table: {table_name}.",
    ]
    return lines
