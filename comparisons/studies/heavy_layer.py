"""The heavy-layer study: seed problem 3.2 (Fig. 3) answered in numbers.

Benard convection against convection with a heavy, non-diffusing layer
(`heavy_layer`), with MPS from the seed's arrangement (a) (the relaxed Benard
arrangement, `mps.relaxed`) and with the FiPy reference side by side:

- kinetic energy over time, with its maxima found by one stated rule
  (`scipy.signal.find_peaks` with a prominence threshold, PEAK_PROMINENCE);
- the heavy fluid's mean height and the fraction of it above its initial
  height over time (MPS: C of the fluid particles; FiPy: the C field);
- how far FiPy's composition field spreads (area with 0.05 < C < 0.95, max C),
  against MPS, whose C can only be 0 or 1;
- snapshots of T and C;
- benard at steady state: Nu and vrms from MPS (the seed's method and the
  corrected+fickian variant) against every reference that supports free-slip walls
  (projection, fipy, pypde), with the differences from their mean.

Every number comes from stored run files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from comparisons import metrics
from comparisons.executor import outcomes, run_specs
from comparisons.plots import style_unit_panel
from comparisons.store import RunSpec, RunStore
from comparisons.studies.arrangement import StudyResult, _write_csv, study_start
from mps.io import KIND_FLUID, read_run, scene_of
from mps.scene import Scene, load_scene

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
BENARD_REFERENCES = ("projection", "fipy", "pypde")  # all support free-slip walls
# Beside the seed's method, the heavy layer with the MPS variant that fixed the lattice
# start and the onset in the variants study (mps.options; tests/verification/
# test_mps_variants.py): the corrected gradient with Fickian shifting.
VARIANT_OPTIONS = {"gradient": "corrected", "shifting": "fickian"}
VARIANT_NAME = "corrected gradient + Fickian shifting"
VARIANT_SOLVER = "mps corrected+fickian"  # its name in the steady table
VARIANT_LABEL = f"{VARIANT_SOLVER} heavy_layer"
# The same variant's benard run: its steady Nu and vrms beside the seed's method's.
VARIANT_BENARD_LABEL = f"{VARIANT_SOLVER} benard"
# End time of both scenes in this study (the seed gives none); chosen from the runs, see
# END_TIME_REASON, which the report prints.
END_TIME = 0.6
END_TIME_REASON = (
    "FiPy at 64 x 64 (2026-12-14) has its first kinetic-energy maximum at t = 0.12 and its "
    "later sudden maxima between t = 0.30 and 0.55, by when the heavy fluid is lifted and "
    "stirred through the roll; after that the maxima decay. t = 0.6 shows them all and keeps "
    "each 2,500-particle MPS run near 15 minutes on this machine"
)


@dataclass(frozen=True)
class HeavyPlan:
    particles: int
    grid: int
    end_time: float
    output_step: float


def plan(quick: bool) -> HeavyPlan:
    if quick:
        return HeavyPlan(particles=2500, grid=64, end_time=END_TIME, output_step=0.02)
    return HeavyPlan(particles=2500, grid=128, end_time=END_TIME, output_step=0.02)


def study_scene(name: str, end_time: float, step: float) -> Scene:
    """`name` (benard or heavy_layer) to `end_time`, with snapshots every `step`."""
    scene = load_scene(name)
    n = round(end_time / step)
    outputs = tuple(float(round(k * step, 12)) for k in range(n + 1))
    return scene.replace(end_time=float(end_time), output_times=outputs)


def mps_spec(
    scene: Scene, particles: int, label: str, variant: dict[str, Any] | None = None
) -> RunSpec:
    from mps.options import MPSOptions

    chosen = {"particles": particles, "arrangement": "relaxed", **(variant or {})}
    options = MPSOptions.from_dict(chosen)
    return RunSpec("mps", scene, options.to_dict(), label=label)


def study_specs(p: HeavyPlan) -> dict[str, RunSpec]:
    """Every run of the study, by label: MPS and FiPy for both scenes; the other
    free-slip references for benard."""
    scenes = {
        name: study_scene(name, p.end_time, p.output_step) for name in ("benard", "heavy_layer")
    }
    specs: dict[str, RunSpec] = {}
    for name, scene in scenes.items():
        specs[f"mps {name}"] = mps_spec(scene, p.particles, f"mps {name}")
        specs[f"fipy {name}"] = RunSpec("fipy", scene, {"grid": p.grid}, label=f"fipy {name}")
    specs[VARIANT_LABEL] = mps_spec(
        scenes["heavy_layer"], p.particles, VARIANT_LABEL, VARIANT_OPTIONS
    )
    specs[VARIANT_BENARD_LABEL] = mps_spec(
        scenes["benard"], p.particles, VARIANT_BENARD_LABEL, VARIANT_OPTIONS
    )
    for solver in BENARD_REFERENCES:
        if solver != "fipy":
            specs[f"{solver} benard"] = RunSpec(
                solver, scenes["benard"], {"grid": p.grid}, label=f"{solver} benard"
            )
    return specs


# --------------------------------------------------------------------------- numbers


def kinetic_energy_series(ds: xr.Dataset) -> tuple[np.ndarray, np.ndarray]:
    """(t, kinetic energy) of a run, without MPS samples on shortened landing steps.

    See `mps.relaxed.regular_samples`: MPS velocity spikes for the one step that is
    shortened to land on an output time; that sample is not the flow's state.
    """
    from mps.relaxed import regular_samples

    t, ke = ds["t_diag"].values, ds["kinetic_energy"].values
    keep = np.isfinite(ke)
    if ds.attrs.get("layout") == "particles":
        keep &= regular_samples(ds)
    return t[keep], ke[keep]


def kinetic_energy_maxima(t: np.ndarray, ke: np.ndarray) -> list[tuple[float, float, float]]:
    """(time, value, prominence) of each maximum with prominence >= PEAK_PROMINENCE x max."""
    from scipy.signal import find_peaks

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
    from the snapshots in the window by metrics.particle_wall_nusselt, whose along-wall
    modes keep the particles' uneven spacing out of the wall mean. The run's own one-fit
    diagnostic is kept as nusselt_<wall>_diagnostic: on the shifted corrected+fickian
    arrangement it read 5.15 where the snapshot fit reads 4.86 (benard N = 2,500, t = 0.5,
    2026-12-15).
    """
    from mps.relaxed import regular_samples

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
    if particles:
        scene = scene_of(ds)
        l0 = float(ds.attrs["mps_l0"])
        times = ds["time"].values
        snapshots = np.flatnonzero(times >= times[-1] - window * (1.0 - 1e-9))
        fluid = ds["kind"].values == KIND_FLUID
        # read once: .values of a file-backed variable reads the whole array each time
        x, y, T = (ds[name].values[snapshots][:, fluid] for name in ("x", "y", "T"))
        for wall in ("bottom", "top"):
            name = f"nusselt_{wall}"
            if name not in series:
                continue
            series[f"{name}_diagnostic"] = series[name]
            series[name] = np.array(
                [
                    metrics.particle_wall_nusselt(x[k], y[k], T[k], scene, wall, l0)
                    for k in range(snapshots.size)
                ]
            )
    out: dict[str, float] = {}
    for name in ("nusselt_bottom", "nusselt_top", "vrms", "kinetic_energy"):
        if name not in series:
            out[name] = math.nan
    for name, values in series.items():
        mean = float(np.mean(values))
        out[name] = mean
        out[f"{name}_spread"] = float((values.max() - values.min()) / abs(mean))
    return out


def wall_time(ds: xr.Dataset) -> float:
    return float(ds.attrs.get("run_wall_time", ds.attrs.get("wall_time_total", math.nan)))


# --------------------------------------------------------------------------- figures


def figure_kinetic_energy(
    series: dict[str, tuple[np.ndarray, np.ndarray]],
    maxima: dict[str, list],
    out: Path,
    command: str,
) -> Path:
    """Seed Fig. 3: kinetic energy over time, Benard against heavy layer, MPS | FiPy."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True, constrained_layout=True)
    for ax, solver in zip(axes, ("mps", "fipy")):
        curves = [(f"{solver} benard", "--"), (f"{solver} heavy_layer", "-")]
        if solver == "mps":
            curves += [(VARIANT_BENARD_LABEL, "--"), (VARIANT_LABEL, "-")]
        for label, style in curves:
            if label not in series:
                continue
            ax.plot(*series[label], style, lw=1.2, label=label)
            if maxima.get(label):
                tm, km, _ = zip(*maxima[label])
                ax.plot(tm, km, "v", ms=6, label=f"maxima of {label}")
        ax.set_xlabel("t (nondimensional)")
        ax.set_title("MPS, arrangement (a)" if solver == "mps" else "FiPy finite volume")
        ax.legend(fontsize=7)
    axes[0].set_ylabel("kinetic energy (nondimensional)")
    fig.suptitle(
        f"Fig. 3: kinetic energy, Benard vs heavy layer. Regenerate: {command}", fontsize=8
    )
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out


def figure_heavy(series: dict[str, dict], fipy: xr.Dataset | None, out: Path, command: str) -> Path:
    import matplotlib.pyplot as plt

    n = 3 if fipy is not None else 2
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.8), constrained_layout=True)
    for label, s in series.items():
        axes[0].plot(s["time"], s["mean_height"], marker="o", ms=2, label=label)
        axes[1].plot(s["time"], s["fraction_above"], marker="o", ms=2, label=label)
    axes[0].set_ylabel("heavy fluid mean height (nondimensional)")
    axes[1].set_ylabel(f"heavy fraction above y = {HEAVY_HEIGHT:g}")
    if fipy is not None:
        ax = axes[2]
        ax.plot(fipy["t_diag"].values, fipy["composition_spread_area"].values, label="area")
        ax.set_ylabel("area with 0.05 < C < 0.95 (nondimensional)")
        twin = ax.twinx()
        twin.plot(fipy["t_diag"].values, fipy["composition_max"].values, "r--", label="max C")
        twin.set_ylabel("max C (FiPy)")
        ax.set_title("FiPy: composition spread", fontsize=9)
    for ax in axes:
        ax.set_xlabel("t (nondimensional)")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"Heavy fluid over time. Regenerate: {command}", fontsize=8)
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out


def figure_snapshots(
    mps: xr.Dataset | None, fipy: xr.Dataset | None, times: list[float], out: Path, command: str
) -> Path:
    """T and C of the heavy layer: rows are times; MPS particles and FiPy grid side by side."""
    import matplotlib.pyplot as plt

    columns = []
    if mps is not None:
        columns += [("MPS T", mps, "T"), ("MPS C", mps, "C")]
    if fipy is not None:
        columns += [("FiPy T", fipy, "T"), ("FiPy C", fipy, "C")]
    fig, axes = plt.subplots(
        len(times),
        len(columns),
        figsize=(2.4 * len(columns) + 1.2, 2.4 * len(times) + 0.6),
        constrained_layout=True,
        squeeze=False,
    )
    images = {}
    for row, t in enumerate(times):
        for col, (title, ds, name) in enumerate(columns):
            ax = axes[row, col]
            k = int(np.argmin(np.abs(ds["time"].values - t)))  # nearest snapshot
            cmap = "inferno" if name == "T" else "viridis"
            if ds.attrs.get("layout") == "particles":
                fluid = ds["kind"].values == KIND_FLUID
                images[name] = ax.scatter(
                    ds["x"].values[k, fluid],
                    ds["y"].values[k, fluid],
                    c=ds[name].values[k, fluid],
                    s=1.5,
                    cmap=cmap,
                    vmin=0.0,
                    vmax=1.0,
                )
            else:
                images[name] = ax.pcolormesh(
                    ds["x"].values,
                    ds["y"].values,
                    ds[name].values[k],
                    cmap=cmap,
                    vmin=0.0,
                    vmax=1.0,
                    shading="nearest",
                )
            style_unit_panel(
                ax,
                f"{title}, t = {ds['time'].values[k]:.3g}",
                bottom=row == len(times) - 1,
                left=col == 0,
                size=8,
            )
    for name, label in (("T", "T (nondimensional)"), ("C", "C (heavy fraction)")):
        if name in images:
            fig.colorbar(images[name], ax=axes, shrink=0.5, label=label)
    fig.suptitle(f"heavy_layer snapshots of T and C. Regenerate: {command}", fontsize=8)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


# --------------------------------------------------------------------------- the study


def run_study(
    *,
    quick: bool = False,
    scheduler: str | None = None,
    progress: bool = True,
    out_dir: Path = Path("reports"),
    store: RunStore | None = None,
) -> StudyResult:
    p = plan(quick)
    store, command = study_start("mpsbench study heavy_layer", quick, out_dir, store)
    specs = study_specs(p)
    paths = dict(
        zip(
            specs,
            run_specs(list(specs.values()), store=store, scheduler=scheduler, progress=progress),
        )
    )
    ok = outcomes(paths.values())
    failed = {label: str(path) for label, path in paths.items() if not ok[path]}
    runs = {label: read_run(path) for label, path in paths.items() if ok[path]}

    series = {
        label: kinetic_energy_series(ds)
        for label, ds in runs.items()
        if label.startswith(("mps", "fipy"))
    }
    maxima = {label: kinetic_energy_maxima(*s) for label, s in series.items()}
    figures = [figure_kinetic_energy(series, maxima, out_dir / "fig3_kinetic_energy.png", command)]
    heavy = {
        label: heavy_series(runs[label])
        for label in ("mps heavy_layer", VARIANT_LABEL, "fipy heavy_layer")
        if label in runs
    }
    fipy_heavy = runs.get("fipy heavy_layer")
    mps_heavy = runs.get("mps heavy_layer")
    if heavy:
        figures.append(figure_heavy(heavy, fipy_heavy, out_dir / "fig_heavy_fluid.png", command))
    snapshot_times = _snapshot_times(maxima.get("mps heavy_layer", []), p.end_time)
    if mps_heavy is not None or fipy_heavy is not None:
        figures.append(
            figure_snapshots(
                mps_heavy, fipy_heavy, snapshot_times, out_dir / "fig_heavy_snapshots.png", command
            )
        )

    maxima_rows = [
        {"run": label, "index": i + 1, "time": t, "kinetic_energy": v, "prominence": pr}
        for label, found in maxima.items()
        for i, (t, v, pr) in enumerate(found)
    ]
    steady_rows = []
    for solver in ("mps", VARIANT_SOLVER) + BENARD_REFERENCES:
        ds = runs.get(f"{solver} benard")
        if ds is not None:
            steady_rows.append({"solver": solver, **steady_values(ds), "wall_time": wall_time(ds)})
    heavy_rows = [
        {"run": label, "time": float(t), "mean_height": float(h), "fraction_above": float(f)}
        for label, s in heavy.items()
        for t, h, f in zip(s["time"], s["mean_height"], s["fraction_above"])
    ]
    tables = [out_dir / "heavy_layer_maxima.csv", out_dir / "benard_steady.csv"]
    tables.append(out_dir / "heavy_layer_heavy_fluid.csv")
    _write_csv(tables[0], maxima_rows)
    _write_csv(tables[1], steady_rows)
    _write_csv(tables[2], heavy_rows)

    numbers: dict[str, Any] = {
        "plan": p,
        "maxima": maxima,
        "steady": steady_rows,
        "failed": failed,
        "wall_times": {label: wall_time(ds) for label, ds in runs.items()},
        "composition_check": particle_composition_check(mps_heavy) if mps_heavy else None,
        "variant_composition_check": (
            particle_composition_check(runs[VARIANT_LABEL]) if VARIANT_LABEL in runs else None
        ),
        "fipy_spread": _fipy_spread(fipy_heavy) if fipy_heavy is not None else None,
        "heavy_final": {
            label: {
                "mean_height": float(s["mean_height"][-1]),
                "fraction_above": float(s["fraction_above"][-1]),
                "fraction_above_max": float(np.nanmax(s["fraction_above"])),
            }
            for label, s in heavy.items()
        },
    }
    numbers["arrangement_note"] = _arrangement_note()
    markdown = _markdown(numbers, command)
    return StudyResult("heavy_layer", markdown, figures, tables, numbers)


def _arrangement_note() -> str:
    """How the relaxed arrangement was made: command, steadiness, wall time."""
    from mps.relaxed import relaxed_available, relaxed_path

    if not relaxed_available(2500):
        return "Arrangement (a) for 2,500 particles is not available (it is made on first use)."
    ds = read_run(relaxed_path(1.0, 1.0, 2500))
    a = ds.attrs
    seconds = float(a.get("wall_time_total", math.nan))
    return (
        f"Arrangement (a): benard from a square lattice to t = {a.get('relaxed_end_time')} "
        f"(`{a.get('relaxed_command')}`), {seconds:.0f} s of wall time; "
        f"largest relative change over the last {a.get('relaxed_steady_window')} "
        f"(allowed {a.get('relaxed_steady_tolerance')}): {a.get('relaxed_steadiness')}."
    )


def _snapshot_times(mps_maxima: list[tuple[float, float, float]], end_time: float) -> list[float]:
    """t = 0, each MPS kinetic-energy maximum (at most three) and the end."""
    times = [0.0] + [m[0] for m in mps_maxima[:3]] + [end_time]
    return sorted(set(round(t, 9) for t in times))


def _fipy_spread(ds: xr.Dataset) -> dict[str, float]:
    area = ds["composition_spread_area"].values
    cmax = ds["composition_max"].values
    return {
        "area_start": float(area[0]),
        "area_end": float(area[-1]),
        "area_max": float(np.max(area)),
        "max_C_end": float(cmax[-1]),
        "max_C_min": float(np.min(cmax)),
    }


def _options_text(options: dict[str, Any]) -> str:
    return ", ".join(f"{k} = {v}" for k, v in options.items())


def _maxima_text(found: list[tuple[float, float, float]]) -> str:
    if not found:
        return "none"
    return ", ".join(f"t = {t:.3f} (KE {v:.4g})" for t, v, _ in found)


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


def steady_table_rows(rows: list[dict[str, Any]]) -> list[str]:
    """The steady Benard table's rows, with `steady_differences`."""
    differences = steady_differences(rows)
    return [
        f"| {r['solver']} | {r['nusselt_bottom']:.4g} | {r['nusselt_top']:.4g} "
        f"| {r['vrms']:.4g} | {r['nusselt_bottom_spread']:.1e} / {r['vrms_spread']:.1e} "
        f"| {differences[r['solver']][0]:+.1%} | {differences[r['solver']][1]:+.1%} "
        f"| {r['wall_time']:.1f} | {_one_fit_text(r)} |"
        for r in rows
    ]


def _one_fit_text(row: dict[str, Any]) -> str:
    value = row.get("nusselt_bottom_diagnostic")
    return "" if value is None or not math.isfinite(value) else f"{value:.4g}"


def _markdown(numbers: dict[str, Any], command: str) -> str:
    p = numbers["plan"]
    mx = numbers["maxima"]
    lines = [
        "## Seed problem 3.2: Benard convection with a heavy, non-diffusing layer (Fig. 3)",
        "",
        f"MPS: {p.particles} particles from arrangement (a) (the relaxed Benard arrangement); "
        f"FiPy: {p.grid} x {p.grid} cells, composition advected by a TVD scheme with no "
        f"diffusion. Both run to t = {p.end_time:g}: {END_TIME_REASON}. Beside the seed's "
        f"method, the heavy layer also runs with the MPS variant {VARIANT_NAME} "
        f"(`{_options_text(VARIANT_OPTIONS)}`, same arrangement (a)).",
        "",
        numbers["arrangement_note"],
        "",
        "![Fig. 3](fig3_kinetic_energy.png)",
        "",
        f"Maxima of the kinetic energy (rule: `scipy.signal.find_peaks` with prominence >= "
        f"{PEAK_PROMINENCE:g} x the series' largest value):",
        "",
        "| run | number of maxima | after the first | (time, kinetic energy) |",
        "|---|---|---|---|",
    ]
    for label in (
        "mps benard",
        "mps heavy_layer",
        VARIANT_BENARD_LABEL,
        VARIANT_LABEL,
        "fipy benard",
        "fipy heavy_layer",
    ):
        if label in mx:
            found = mx[label]
            lines.append(
                f"| {label} | {len(found)} | {max(0, len(found) - 1)} | {_maxima_text(found)} |"
            )
    for name, check in (
        ("MPS", numbers["composition_check"]),
        (f"MPS with {VARIANT_NAME}", numbers["variant_composition_check"]),
    ):
        if check is not None:
            lines += [
                "",
                f"{name} heavy particles: {check['heavy_count_first']} at t = 0, between "
                f"{check['heavy_count_min']} and {check['heavy_count_max']} at every snapshot; "
                f"the values C takes on fluid particles: {check['C_values']}.",
            ]
    spread = numbers["fipy_spread"]
    if spread is not None:
        lines += [
            "",
            f"FiPy composition: area with 0.05 < C < 0.95 grows from {spread['area_start']:.4f} "
            f"to {spread['area_end']:.4f} (largest {spread['area_max']:.4f}; the layer's area is "
            f"{HEAVY_HEIGHT:g}); max C falls to {spread['max_C_min']:.4f} "
            f"(end {spread['max_C_end']:.4f}).",
        ]
    for label, h in numbers["heavy_final"].items():
        lines.append(
            f"- {label}: at t = {p.end_time:g} the heavy fluid's mean height is "
            f"{h['mean_height']:.4f} (initially {HEAVY_HEIGHT / 2:g}) and "
            f"{100 * h['fraction_above']:.1f} % of it is above y = {HEAVY_HEIGHT:g} "
            f"(largest {100 * h['fraction_above_max']:.1f} %)."
        )
    lines += [
        "",
        "![Heavy fluid](fig_heavy_fluid.png)",
        "",
        "![Snapshots](fig_heavy_snapshots.png)",
        "",
        f"Benard at steady state (means over the last {STEADY_WINDOW:g} of the run; spread = "
        "(max - min) / mean over that window; differences relative to the mean of the "
        f"references ({', '.join(BENARD_REFERENCES)}) at {p.grid} x {p.grid}). MPS Nu is "
        "fitted at each snapshot in the window to the particles within 2 l0 of the wall with "
        "modes along it (`comparisons.metrics.particle_wall_nusselt`); the run's own "
        "diagnostic fits one profile to the whole wall, which weights each part of the wall "
        "by the particles near it (last column: biased where shifting leaves them unevenly "
        "spaced; the grid references' Nu is their one-sided wall gradient):",
        "",
        "| solver | Nu bottom | Nu top | vrms | spread Nu / vrms | Nu bottom diff | "
        "vrms diff | wall s | MPS one-fit Nu bottom |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    lines += steady_table_rows(numbers["steady"])
    lines += ["", "Wall time of every run (s):", ""]
    lines += [f"- {label}: {w:.1f}" for label, w in numbers["wall_times"].items()]
    if numbers["failed"]:
        lines += ["", "Runs that failed (their records are in runs/):", ""]
        lines += [f"- {k}: `{v}`" for k, v in numbers["failed"].items()]
    lines += [
        "",
        "Tables: `heavy_layer_maxima.csv`, `benard_steady.csv`, `heavy_layer_heavy_fluid.csv`. "
        f"Regenerate: `{command}`.",
        "",
    ]
    return "\n".join(lines)
