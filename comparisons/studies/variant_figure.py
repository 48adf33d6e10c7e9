"""The variants study's figure: error against cost per step at N = PAIR_PARTICLES, and
error against N from the jittered lattice, on both errors with their floors.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.lines import Line2D

from comparisons.plots import new_figure, save_figure
from comparisons.studies.measures import AT_PARTICLES, FLOOR_MARGIN, METHOD
from comparisons.studies.method_variants import MethodVariant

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
    """Left: RMS error of T at the last error time against CPU seconds per step, (a) and (b)
    at N = `pair_particles`. Right: the same error against N from the jittered lattice, on
    both errors, with FLOOR_MARGIN times each floor."""
    t = times[-1]
    at_t = [r for r in rows if abs(r["time"] - t) < 1e-12 and r["completed"]]
    marker = {v.name: MARKERS[i % len(MARKERS)] for i, v in enumerate(variants)}
    fig, (left, right) = new_figure(1, 2, figsize=(12, 5), constrained_layout=True)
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
            [FLOOR_MARGIN * floors[n] for n in ns],
            "k:",
            lw=1,
            label=f"{FLOOR_MARGIN:g}x interpolation floor ({METHOD})",
        )
    if at_floors:
        ns = sorted(at_floors)
        right.plot(
            ns,
            [FLOOR_MARGIN * at_floors[n] for n in ns],
            "k--",  # dashed like the at-particles errors; the linear floor is dotted
            lw=0.8,
            label=f"{FLOOR_MARGIN:g}x {AT_PARTICLES} floor",
        )
    right.set_xscale("log")
    right.set_yscale("log")
    right.set_xlabel("fluid particles N (jittered lattice 0.1 l0)")
    right.set_ylabel(f"RMS error of T, t = {t:g} (nondimensional)")
    right.set_title(
        f"Error against N; solid: {METHOD}, dashed (open markers): {AT_PARTICLES}",
        fontsize=9,
    )
    if floors:
        right.legend(fontsize=7)
    caption = "MPS variants on hot_blob, RMS error of T against the grid-converged reference."
    return save_figure(fig, out, caption, command)
