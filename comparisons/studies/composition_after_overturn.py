"""The composition study after the first overturn: the second vrms maximum and the mean vrms
over a late window, from the sharp and from the smoothed interface, for the reference's
levels (the projection solver), FiPy and the MPS stokes preset.

ASPECT's cookbook finds the second vrms maximum of this benchmark converging from a smoothed
initial interface and not from a sharp one. This part of the study measures that for grids and
particles with one rule for every run (composition_numbers.after_overturn_measures): the most
prominent vrms maximum after the first overturn up to t = LATE_WINDOW[1] (a second overturn if
it stands SECOND_OVERTURN_PROMINENCE proud), and the mean vrms over LATE_WINDOW; beside them the
first overturn, which the smoothed interface moves too. Each run is compared with the
reference's finest level from the same interface on the first maximum and the mean vrms, and
each series says whether its two finest resolutions agree (measures.agreement_label).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import xarray as xr

from comparisons.plots import new_figure, save_figure
from comparisons.studies.common import format_number, run_wall_time
from comparisons.studies.composition_numbers import (
    LATE_WINDOW,
    SECOND_OVERTURN_PROMINENCE,
    after_overturn_measures,
)
from comparisons.studies.measures import agreement_label

INTERFACES = ("sharp", "smoothed")


def reference_rows(ref: xr.Dataset, interface: str) -> list[dict[str, Any]]:
    """One row per level of a converged composition reference (reference.converged_composition)."""
    rows = []
    t = ref["t_diag"].values
    for k, level in enumerate(int(n) for n in ref["level"].values):
        rows.append(
            {
                "label": f"reference (projection) {level}",
                "series": f"reference (projection) {interface}",
                "interface": interface,
                "resolution": float(level),
                "wall_time": float(ref["wall_time"].values[k]),
                **after_overturn_measures(t, ref["vrms_levels"].values[k]),
            }
        )
    return rows


def run_row(label: str, series: str, resolution: float, interface: str, ds: xr.Dataset):
    """The row of one run file."""
    return {
        "label": label,
        "series": f"{series} {interface}",
        "interface": interface,
        "resolution": float(resolution),
        "wall_time": run_wall_time(ds),
        **after_overturn_measures(ds["t_diag"].values, ds["vrms"].values),
    }


# The measures each row is compared on with the reference's finest level (same interface).
COMPARED = ("first_peak", "late_mean_vrms")


def with_reference_differences(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each row with `<measure>_difference` for each of COMPARED: its value against the
    reference's finest level from the same interface, relative."""
    finest: dict[str, dict[str, Any]] = {}
    for interface in INTERFACES:
        ref = [r for r in rows if r["series"] == f"reference (projection) {interface}"]
        if ref:
            finest[interface] = max(ref, key=lambda r: r["resolution"])
    out = []
    for r in rows:
        diffs = {}
        for name in COMPARED:
            base = finest.get(r["interface"], {}).get(name, math.nan)
            ok = math.isfinite(base) and base != 0.0
            diffs[f"{name}_difference"] = (r.get(name, math.nan) - base) / base if ok else math.nan
        out.append(r | diffs)
    return out


def series_agreement(rows: list[dict[str, Any]]) -> dict[str, dict[str, str]]:
    """Per series, whether its two finest runs agree on the mean vrms and on the time of the
    second overturn (where the finest run has one)."""
    out: dict[str, dict[str, str]] = {}
    for series in dict.fromkeys(r["series"] for r in rows):
        ordered = sorted((r for r in rows if r["series"] == series), key=lambda r: r["resolution"])
        seconds = [r["second_overturn_time"] for r in ordered]
        out[series] = {
            "late_mean_vrms": agreement_label([r["late_mean_vrms"] for r in ordered]),
            "second_overturn_time": (
                agreement_label(seconds)
                if math.isfinite(seconds[-1])
                else "none at the finest resolution"
            ),
        }
    return out


def answer(rows: list[dict[str, Any]], agreement: dict[str, dict[str, str]]) -> str:
    """One line: from the smoothed interface, the reference's finest level against the finest
    MPS run, on the mean vrms, the second overturn and the first maximum."""
    smoothed = [r for r in rows if r["interface"] == "smoothed"]
    ref = [r for r in smoothed if r["series"].startswith("reference")]
    mps = [r for r in smoothed if r["label"].startswith("MPS")]
    if not ref or not mps:
        return "not enough runs to compare"
    r0 = max(ref, key=lambda r: r["resolution"])
    m = max(mps, key=lambda r: r["resolution"])
    w = f"{LATE_WINDOW[0]:g}-{LATE_WINDOW[1]:g}"
    return (
        f"from the smoothed interface, mean vrms over t = {w}: {r0['label']} "
        f"{format_number(r0['late_mean_vrms'], '.3g')} ({agreement[r0['series']]['late_mean_vrms']}"
        f"), {m['label']} {format_number(m['late_mean_vrms'], '.3g')} "
        f"({format_number(m['late_mean_vrms_difference'], '+.1%')}; "
        f"{agreement[m['series']]['late_mean_vrms']}); the second overturn: "
        f"{_second_text(r0)} for the reference, {_second_text(m)} for MPS; that MPS run's "
        f"first maximum {format_number(m.get('first_peak_difference'), '+.1%')} against the "
        "smoothed reference's"
    )


def _second_text(r: dict[str, Any]) -> str:
    """A row's second overturn, or its most prominent later bump when there is none."""
    if math.isfinite(r["second_overturn_time"]):
        return (
            f"at t = {format_number(r['second_overturn_time'], '.0f')} standing "
            f"{format_number(r['later_max_prominence'], '.3f')} of the largest vrms"
        )
    return (
        f"none (its most prominent later maximum stands "
        f"{format_number(r['later_max_prominence'], '.3f')}, at t = "
        f"{format_number(r['later_max_time'], '.0f')})"
    )


def figure(
    reference: dict[str, xr.Dataset], runs: dict[str, tuple[str, xr.Dataset]], out: Path, command
) -> Path:
    """vrms(t) to the end of LATE_WINDOW: one panel per interface, the reference's levels and
    the runs from that interface (runs: label -> (interface, run file))."""
    fig, axes = new_figure(1, 2, figsize=(12, 4.4), constrained_layout=True, sharey=True)
    for ax, interface in zip(axes, INTERFACES):
        ref = reference[interface]
        for k, level in enumerate(int(n) for n in ref["level"].values):
            ax.plot(
                ref["t_diag"].values,
                ref["vrms_levels"].values[k],
                "-",
                color=str(0.6 - 0.25 * k),
                lw=1.0 + 0.5 * k,
                label=f"reference {level}",
            )
        for label, (run_interface, ds) in sorted(runs.items()):
            if run_interface == interface:
                ax.plot(ds["t_diag"].values, ds["vrms"].values, "--", lw=1.0, label=label)
        ax.axvspan(*LATE_WINDOW, color="0.9", zorder=-1)
        ax.set_xlim(0.0, LATE_WINDOW[1])
        ax.set_title(f"{interface} interface", fontsize=9)
        ax.set_xlabel("t (thermal-diffusion times)")
        ax.legend(fontsize=6)
    axes[0].set_ylabel("vrms")
    return save_figure(
        fig,
        out,
        "rayleigh_taylor after the first overturn (shaded: the mean-vrms window).",
        command,
    )


def markdown(rows: list[dict[str, Any]], agreement: dict[str, dict[str, str]]) -> list[str]:
    """The page's section."""
    w = f"{LATE_WINDOW[0]:g}-{LATE_WINDOW[1]:g}"
    lines = [
        "### After the first overturn: sharp against smoothed interface, grids and particles",
        "",
        "ASPECT's cookbook finds the second vrms maximum converging from a smoothed initial "
        "interface and not from a sharp one. Every run is read with one rule up to "
        f"t = {LATE_WINDOW[1]:g}: its most prominent vrms maximum after the first overturn "
        "(prominence as a fraction of the run's largest vrms; the reference's own rule, the "
        "next maximum, picks up MPS's step-to-step wiggles beside the first peak), a second "
        f"overturn when it stands at least {SECOND_OVERTURN_PROMINENCE:g} proud (the smoothed "
        "reference's stands 0.058 to 0.093; composition_numbers gives every measured "
        "prominence), and its mean "
        f"vrms over t = {w}, a statistic of the later flow that needs no peak. The projection "
        "solver's rows are the reference's levels; MPS runs the stokes preset from both "
        "interfaces (half-width of the smoothed one: the smoothed reference's).",
        "",
        "| run | interface | wall time (s) | first maximum (t, vrms) | against the "
        "reference's finest | most prominent later maximum (t, vrms) | "
        f"prominence | second overturn | mean vrms t = {w} | against the reference's finest |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        second = "yes" if math.isfinite(r["second_overturn_time"]) else "none"
        lines.append(
            f"| {r['label']} | {r['interface']} | {format_number(r['wall_time'], '.1f')} | "
            f"{format_number(r['first_peak_time'], '.1f')}, "
            f"{format_number(r['first_peak'], '.4g')} | "
            f"{format_number(r['first_peak_difference'], '+.1%')} | "
            f"{format_number(r['later_max_time'], '.1f')}, "
            f"{format_number(r['later_max'], '.3e')} | "
            f"{format_number(r['later_max_prominence'], '.3f')} | {second} | "
            f"{format_number(r['late_mean_vrms'], '.3e')} | "
            f"{format_number(r['late_mean_vrms_difference'], '+.1%')} |"
        )
    lines += ["", "Does each series converge? Its two finest runs:", ""]
    lines += [
        f"- {series}: mean vrms {a['late_mean_vrms']}; time of the second overturn "
        f"{a['second_overturn_time']}"
        for series, a in agreement.items()
    ]
    return lines
