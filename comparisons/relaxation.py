"""Making the seed's arrangement (a): fluid particle positions of a steady Benard run.

`make_relaxed_arrangement` runs the `benard` scene (in the requested box) with
MPS from a square lattice until it is steady, checks steadiness from the run's
own diagnostics, and stores the fluid positions with the scene, options and
code version that made them, where mps.relaxed finds them (shipped in
`mps/data/`, else cached per particle count and box). It lives above MPS
because it runs MPS: the MPS core only loads a stored arrangement, and
whoever starts runs calls `ensure_relaxed_arrangement` first.

Steady means: over the last STEADY_WINDOW of the run, the kinetic energy and
the bottom-wall Nusselt number each stay within STEADY_TOLERANCE (relative)
of their final values.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import xarray as xr

from mps.arrangements import relaxed_count
from mps.io import KIND_FLUID, write_run
from mps.options import MPSOptions
from mps.relaxed import cache_dir, regular_samples, relaxed_path
from mps.run import run_mps
from mps.scene import Scene, load_scene

# Time to steady state of benard (Ra 1e4, Pr 7) from T = 0, measured 2026-12-14. FiPy and
# py-pde at 64 x 64: kinetic energy peaks at t = 0.10 and is within 0.1 % of its final
# value from t = 0.4. MPS, N = 2500 from a lattice to t = 0.5 (14 min on 2 shared cores):
# first maximum near t = 0.08-0.1, then statistically steady from t ~ 0.25 (means over
# 0.025 windows stay within 762-788 for KE, 4.79-5.08 for Nu bottom). 0.4 is where all
# three have settled; it sets the run's length (most of its cost is in the first 0.25).
RELAXED_END_TIME = 0.4
STEADY_WINDOW = 0.05
# Allowed relative change between consecutive window means. Measured MPS N = 2500 scatter
# of 0.05-window means of Nu bottom in the steady state: ~1.4 %, so the difference of two
# has ~2 %; 0.05 is 2.5 of those. Kinetic energy changes by 0.1-0.3 % there.
STEADY_TOLERANCE = 0.05
STEADY_SERIES = ("dt", "kinetic_energy", "vrms", "nusselt_bottom", "nusselt_top")


class RelaxedArrangementError(RuntimeError):
    """The Benard run that makes a relaxed arrangement did not reach a steady state."""


def benard_box(Lx: float, Ly: float, end_time: float = RELAXED_END_TIME) -> Scene:
    """The benard scene in an Lx x Ly box, run to `end_time` (default RELAXED_END_TIME)."""
    if not (isinstance(end_time, (int, float)) and end_time > STEADY_WINDOW):
        raise ValueError(
            f"end_time = {end_time!r}: must be a number > the steadiness window {STEADY_WINDOW}"
        )
    scene = load_scene("benard", [f"domain.Lx={float(Lx)!r}", f"domain.Ly={float(Ly)!r}"])
    return scene.replace(
        end_time=float(end_time), output_times=(0.0, float(end_time)), diagnostics_interval=1e-3
    )


def steadiness(ds: xr.Dataset, window: float = STEADY_WINDOW) -> dict[str, float]:
    """Relative change of the mean over the last `window` from the mean over the one before.

    Window means, not single samples: MPS's bottom-wall Nusselt number carries particle
    noise of ~10 % from sample to sample even when the flow is steady. Samples on
    abruptly shortened steps (`mps.relaxed.regular_samples`) are left out.
    """
    t = ds["t_diag"].values
    regular = regular_samples(ds)
    last = (t > t[-1] - window) & regular
    before = (t > t[-1] - 2.0 * window) & (t <= t[-1] - window) & regular
    out = {}
    for name in ("kinetic_energy", "nusselt_bottom"):
        values = ds[name].values
        now, then = float(np.mean(values[last])), float(np.mean(values[before]))
        out[name] = abs(now - then) / abs(now)
    return out


def make_relaxed_arrangement(
    box: Scene,
    n: int,
    *,
    force: bool = False,
    progress: bool = True,
    out: Path | None = None,
    end_time: float = RELAXED_END_TIME,
    tolerance: float = STEADY_TOLERANCE,
) -> Path:
    """Run benard in `box`'s domain from a lattice to steady state; store the fluid positions.

    Returns the stored file at once if it exists (unless `force`). `end_time` and
    `tolerance` exist for tests (a tiny run); the arrangement the project uses is
    always made with the defaults. Raises RelaxedArrangementError when the run is
    not steady by `end_time`.
    """
    path = out or relaxed_path(box.Lx, box.Ly, n)
    if path.exists() and not force:
        return path
    scene = benard_box(box.Lx, box.Ly, end_time)
    options = MPSOptions.from_dict({"particles": n, "arrangement": "lattice"})
    ds = run_mps(scene, options, out=None, progress=progress)
    steady = steadiness(ds)
    if max(steady.values()) > tolerance:
        # Keep the unsteady run's diagnostics for inspection before refusing it.
        # (in the cache, never beside a shipped file: mps/data/*.nc is part of the MPS code hash).
        write_run(ds.drop_dims("particle"), cache_dir() / path.with_suffix(".unsteady.nc").name)
        raise RelaxedArrangementError(
            f"benard with {n} particles was not steady by t = {end_time}: relative "
            f"change over the last {STEADY_WINDOW} is {steady} (allowed {tolerance})"
        )
    final = ds.isel(time=[-1])
    fluid = ds["kind"].values == KIND_FLUID
    stored = final.isel(particle=np.nonzero(fluid)[0])
    # One snapshot of the fluid, plus the few diagnostic series that show it is steady.
    keep = ("x", "y", "u", "v", "p", "T", "kind") + STEADY_SERIES
    stored = stored[[v for v in keep if v in stored]]
    stored.attrs = dict(ds.attrs)
    stored.attrs.update(
        relaxed_from="benard from a square lattice",
        relaxed_end_time=float(end_time),
        relaxed_steadiness=json.dumps(steady),
        relaxed_steady_window=STEADY_WINDOW,
        relaxed_steady_tolerance=float(tolerance),
        relaxed_command=f"mpsbench arrangement relaxed --particles {n} --Lx {box.Lx:g} "
        f"--Ly {box.Ly:g} --force",
    )
    write_run(stored, path)
    return path


def ensure_relaxed_arrangement(
    scene: Scene, options: MPSOptions, *, progress: bool = True
) -> Path | None:
    """Make the relaxed arrangement an MPS run of `scene` with `options` needs, if missing.

    Returns its path, or None when `options` do not ask for arrangement "relaxed".
    Raises OptionsError for a particle count no square lattice fills the box with,
    as the run itself would.
    """
    if options.arrangement != "relaxed":
        return None
    return make_relaxed_arrangement(scene, relaxed_count(scene, options), progress=progress)
