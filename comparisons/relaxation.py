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

The split route (`make_split_arrangement`) makes the arrangement of N = 4 N_c
particles from the stored one of N_c: each coarse particle becomes four at
(+-l0c/4, +-l0c/4) with a small seeded jitter, kept off the walls and with close
pairs pushed apart (`split_positions`); the four inherit its velocity and
temperature, and a short benard run of SPLIT_RELAX_TIME continues the coarse
run's steady flow at the fine spacing until the number density has settled to
the full route's level. The fine run's ghost layers are the square lattice of N,
as the full route's are. Its cost is that of SPLIT_RELAX_TIME of steady flow
instead of RELAXED_END_TIME from rest.
"""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import numpy as np
import xarray as xr
from scipy.spatial import cKDTree

from mps.arrangements import file_sha256, relaxed_count, resolve, square_counts
from mps.io import KIND_FLUID, particle_dataset, read_run, scene_of, write_run
from mps.options import MPSOptions, OptionsError
from mps.particles import build_system
from mps.relaxed import cache_dir, making_command, regular_samples, relaxed_path
from mps.run import SOLVER, SimulationBlowup, prepare, run_mps, simulate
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
# The stored arrangement keeps these fields of its last snapshot.
STORED_FIELDS = ("x", "y", "u", "v", "p", "T", "kind")

ROUTE_FULL, ROUTE_SPLIT = "full", "split"
ROUTES = (ROUTE_FULL, ROUTE_SPLIT)
SPLIT_FACTOR = 4  # fine particles per coarse one (2 x 2)
# The largest count a missing arrangement is made for by the full route; larger ones are
# split from the count a quarter of theirs. The full route's Benard run from the lattice
# (the seed's method) stopped at N = 40,000 on a time-step collapse at t = 0.070 (step
# 754, a particle at speed 1.4e4; 2026-12-17), and it cost 1216 s of CPU at N = 10,000
# where the split route took 68 s.
FULL_ROUTE_LARGEST = 10000
# Length of the relaxing run of the split route, measured 2026-12-17 (diagnostics every
# 2e-4; means over the 0.002 before each time), from the full route's arrangements:
#                     625 -> 2500                 2500 -> 10000
#                     deviation RMS   max         deviation RMS   max
#   split, t = 0      0.121           0.575       0.122           0.518
#   t = 0.002         0.043           0.140       0.042           0.123
#   t = 0.005         0.0328          0.079       0.0351          0.081
#   t = 0.01          0.0323          0.078       0.0309          0.080
#   t = 0.02          0.0286          0.072       0.0317          0.074
#   t = 0.05          0.0279          0.070
#   full route        0.0290          0.074       0.0309          0.071
#    (its range)      (0.0273-0.0300) (0.059-0.088) (0.0306-0.0313) (0.063-0.092)
# ("full route": its arrangement of that N continued with its own flow, 101 samples over
# 0.02 at 2500, 51 over 0.01 at 10000; at 625 it is 0.0296 and 0.081.) At 2500 the RMS is
# ~10 % above the full route's range at 0.005 and 0.01 and inside it from 0.02; at 10000
# it is within 3 % of the full route's from 0.01 (window means 0.0300-0.0317 over
# 0.01-0.02) and the max inside its range. The run carries the coarse run's flow (see
# make_split_arrangement): started at rest instead (2500), the RMS stalls at 0.039-0.041
# and the max at 0.20-0.24 over 0.02-0.05, as the fluid barely moves that early. Cost, one
# core on a shared machine (user seconds): 625 -> 2500 12 s against the full route's 165 s;
# 2500 -> 10000 68 s against 1216 s.
SPLIT_RELAX_TIME = 0.02
# Uniform jitter of each split particle, per coordinate, in units of the fine spacing l0.
# Without it every coarse particle leaves an exact axis-aligned square of side l0; 0.05 l0
# breaks that alignment and is small enough to change no measured figure (at N = 2500 the
# run without it ends at RMS 0.0294, max 0.080 at t = 0.02, like the jittered one).
SPLIT_JITTER = 0.05
SPLIT_SEED = 0
# No split particle closer than this (in units of l0) to a wall: the lattice's first row,
# one l0 from the first wall particles. Needed: a coarse particle can be as close as 0.19
# l0c to a wall (625), so a quarter-spacing offset puts its children outside the box.
# (0.25 l0 settles to the same figures at N = 2500: RMS 0.0291 at t = 0.02.)
SPLIT_WALL_MARGIN = 0.5
# Split particles closer than this (in units of l0) are pushed apart before the run: the
# closest pair of the full route's arrangements (0.707 l0 at 2500, 0.714 at 625). The raw
# split has pairs at 0.22 l0 (625 -> 2500) and density deviation up to 1.5; its first step
# throws a particle through the wall, as it does after separating to only 0.5 l0.
SPLIT_MIN_SEPARATION = 0.7
SPLIT_SEPARATION_SWEEPS = 200
SPLIT_DIAGNOSTICS_INTERVAL = 2.0e-4
# The soft start of a split whose relaxing run stops (the only one so far: 40,000 -> 160,000,
# measured 2026-12-18). The split's density deviations kick the carried flow in the first
# step whatever N is (max speed 66 -> 226 at 40,000, 66 -> 338 at 160,000); at 40,000 the
# seed's method absorbs it (643, then falling), at 160,000 the next steps go 6,188 and
# 8.8e6 and a particle leaves the box at step 3. At Courant 0.05 with the fixed-stiffness
# density source (the best preset's; its pressure per unit deviation is that of the
# Courant-0.2 step) the kick peaks at 261 at step 6 and falls (204 at step 11). So such a
# split first takes SPLIT_SOFT_START_STEPS steps that way and then relaxes as any other;
# a split that relaxes without it is built as before, so every stored file stays what its
# command makes.
SPLIT_SOFT_START_STEPS = 100
SPLIT_SOFT_START_OPTIONS = {"courant": 0.05, "ppe_relaxation_scaling": "fixed-stiffness"}
# The stored settling figures are means over this last part of the relaxing run.
SPLIT_SETTLED_WINDOW = 0.002
SPLIT_SERIES = STEADY_SERIES + ("density_deviation_rms", "density_deviation_max")


class RelaxedArrangementError(RuntimeError):
    """The Benard run that makes a relaxed arrangement did not reach a steady state."""


class SplitRouteError(ValueError):
    """Bad input to the split route: a particle count it cannot make, or no coarse file."""


def _benard(Lx: float, Ly: float, end_time: float, diagnostics_interval: float) -> Scene:
    scene = load_scene("benard", [f"domain.Lx={float(Lx)!r}", f"domain.Ly={float(Ly)!r}"])
    return scene.replace(
        end_time=float(end_time),
        output_times=(0.0, float(end_time)),
        diagnostics_interval=float(diagnostics_interval),
    )


def benard_box(Lx: float, Ly: float, end_time: float = RELAXED_END_TIME) -> Scene:
    """The benard scene in an Lx x Ly box, run to `end_time` (default RELAXED_END_TIME)."""
    if not (isinstance(end_time, (int, float)) and end_time > STEADY_WINDOW):
        raise ValueError(
            f"end_time = {end_time!r}: must be a number > the steadiness window {STEADY_WINDOW}"
        )
    return _benard(Lx, Ly, end_time, 1e-3)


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
    return _store_fluid(
        ds,
        path,
        STEADY_SERIES,
        relaxed_route=ROUTE_FULL,
        relaxed_from="benard from a square lattice",
        relaxed_end_time=float(end_time),
        relaxed_steadiness=json.dumps(steady),
        relaxed_steady_window=STEADY_WINDOW,
        relaxed_steady_tolerance=float(tolerance),
        relaxed_command=_command(box, n, ROUTE_FULL),
    )


def _command(box: Scene, n: int, route: str, coarse: Path | None = None) -> str:
    """The command that regenerates the arrangement `route` makes of `n` particles in `box`
    (from the given `coarse` file, if the split was given one)."""
    route_flags = "" if route == ROUTE_FULL else f" --route {route}"
    if coarse is not None:
        route_flags += f" --coarse {coarse}"
    return (
        f"mpsbench arrangement relaxed --particles {n} --Lx {box.Lx:g} --Ly {box.Ly:g}"
        f"{route_flags} --force"
    )


def _store_fluid(ds: xr.Dataset, path: Path, series: tuple[str, ...], **attrs: object) -> Path:
    """Store the run's last snapshot of the fluid and its diagnostic `series`, with the run's
    attributes plus `attrs` (how it was made)."""
    final = ds.isel(time=[-1])
    fluid = ds["kind"].values == KIND_FLUID
    stored = final.isel(particle=np.nonzero(fluid)[0])
    stored = stored[[v for v in STORED_FIELDS + series if v in stored]]
    stored.attrs = dict(ds.attrs)
    stored.attrs.update(attrs)
    write_run(stored, path)
    return path


# --------------------------------------------------------------------------- split route


def split_positions(
    x: np.ndarray,
    y: np.ndarray,
    coarse_spacing: float,
    Lx: float,
    Ly: float,
    *,
    seed: int = SPLIT_SEED,
    jitter: float = SPLIT_JITTER,
    margin: float = SPLIT_WALL_MARGIN,
    separation: float = SPLIT_MIN_SEPARATION,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each particle (x, y) made four at (+-l0c/4, +-l0c/4), jittered, kept `margin` off the
    walls, and then no two closer than `separation` (`separate_pairs`).

    The fine spacing is l0 = l0c / 2; `jitter`, `margin` and `separation` are in units of
    it. Returns the fine positions and, for each, the index of its coarse particle
    (particles 4k .. 4k + 3 come from particle k).
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    l0 = 0.5 * coarse_spacing
    quarter = 0.25 * coarse_spacing
    ox = np.array([-quarter, quarter, -quarter, quarter])
    oy = np.array([-quarter, -quarter, quarter, quarter])
    parent = np.repeat(np.arange(x.size), SPLIT_FACTOR)
    fx = (x[:, None] + ox[None, :]).ravel()
    fy = (y[:, None] + oy[None, :]).ravel()
    shift = np.random.default_rng(seed).uniform(-jitter, jitter, (2, fx.size)) * l0
    edge = margin * l0
    fx = np.clip(fx + shift[0], edge, Lx - edge)
    fy = np.clip(fy + shift[1], edge, Ly - edge)
    fx, fy = separate_pairs(fx, fy, separation * l0, (edge, Lx - edge), (edge, Ly - edge))
    return np.ascontiguousarray(fx), np.ascontiguousarray(fy), parent


def separate_pairs(
    x: np.ndarray,
    y: np.ndarray,
    distance: float,
    x_range: tuple[float, float],
    y_range: tuple[float, float],
    sweeps: int = SPLIT_SEPARATION_SWEEPS,
) -> tuple[np.ndarray, np.ndarray]:
    """Push every pair closer than `distance` apart, symmetrically along the pair, keeping
    each point in the ranges, until none is closer than (1 - 1e-3) `distance` or `sweeps` run
    out. Each sweep moves a point by the sum of its pairs' half-overlaps."""
    x, y = x.copy(), y.copy()
    for _ in range(sweeps):
        pairs = cKDTree(np.stack([x, y], axis=1)).query_pairs(
            distance * (1.0 - 1e-3), output_type="ndarray"
        )
        if pairs.size == 0:
            break
        i, j = pairs[:, 0], pairs[:, 1]
        dx, dy = x[j] - x[i], y[j] - y[i]
        r = np.hypot(dx, dy)
        half = 0.5 * (distance - r) / np.maximum(r, 1e-12 * distance)
        mx = np.bincount(j, half * dx, x.size) - np.bincount(i, half * dx, x.size)
        my = np.bincount(j, half * dy, y.size) - np.bincount(i, half * dy, y.size)
        x = np.clip(x + mx, *x_range)
        y = np.clip(y + my, *y_range)
    return x, y


def split_count(box: Scene, n: object) -> int:
    """The coarse count N / 4 of a split to `n`; SplitRouteError unless N / 4 fills the box
    with a square lattice exactly (then N does too, at half its spacing)."""
    allowed = (
        f"the split route makes N = {SPLIT_FACTOR} x N_c, N_c a count whose square lattice "
        f"fills the {box.Lx:g} x {box.Ly:g} box exactly"
    )
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < SPLIT_FACTOR * 4:
        raise SplitRouteError(f"--particles = {n!r}: {allowed} (N_c >= 4)")
    coarse = int(n) // SPLIT_FACTOR
    try:
        nx, ny = square_counts(box, MPSOptions(particles=coarse))
    except OptionsError:
        nx = ny = 0
    if n % SPLIT_FACTOR or nx * ny != coarse:
        near = _split_counts_near(box, int(n))
        raise SplitRouteError(
            f"--particles = {n!r}: {allowed}" + (f"; nearest: {near}" if near else "")
        )
    return coarse


def _split_counts_near(box: Scene, n: int) -> list[int]:
    """Split counts near `n`: 4 x the square lattices near n / 4 (for the error message)."""
    ratio = box.Lx / box.Ly
    near = set()
    for ny in range(2, int(math.sqrt(n / SPLIT_FACTOR / ratio)) + 3):
        nx = ratio * ny
        if abs(nx - round(nx)) < 1e-6 * nx and round(nx) >= 2:
            near.add(SPLIT_FACTOR * int(round(nx)) * ny)
    return sorted(near, key=lambda c: (abs(c - n), c))[:3]


def coarse_arrangement(box: Scene, n: int) -> Path:
    """The stored relaxed arrangement of N / 4 the split to `n` starts from (found where
    mps.relaxed finds arrangements); SplitRouteError naming its command when missing."""
    coarse = split_count(box, n)
    path = relaxed_path(box.Lx, box.Ly, coarse)
    if not path.exists():
        raise SplitRouteError(
            f"--route split --particles {n}: the split starts from the relaxed arrangement of "
            f"{coarse} particles, which is not stored (looked for {path}); make it first with "
            f"`{making_command(coarse, box.Lx, box.Ly)}`"
        )
    return path


def write_split_start(box: Scene, n: int, coarse: xr.Dataset, path: Path, seed: int) -> Path:
    """The split of `coarse` (a stored relaxed arrangement of n / 4) as a particle run file
    that MPSOptions(arrangement=path) loads: its fluid particles are the split ones, its wall
    and dummy particles those of the square lattice of n (the ghosts of the full route), and
    u, v, T carry each coarse particle's values to its four."""
    lattice = resolve(box, MPSOptions(particles=n))
    system = build_system(box, lattice, MPSOptions(particles=n))
    nf, n_ghost = system.n_fluid, system.n_ghost
    coarse_box = scene_of(coarse)
    if (coarse_box.Lx, coarse_box.Ly) != (box.Lx, box.Ly):
        raise SplitRouteError(
            f"coarse arrangement of a {coarse_box.Lx:g} x {coarse_box.Ly:g} box: the split "
            f"needs one of the {box.Lx:g} x {box.Ly:g} box"
        )
    coarse_dx = float(coarse.attrs["mps_dx"])
    if not (math.isclose(coarse_dx, 2.0 * lattice.dx) and coarse["x"].shape[-1] * 4 == nf):
        raise SplitRouteError(
            f"coarse arrangement with {coarse['x'].shape[-1]} particles at l0 = {coarse_dx:g}: "
            f"the split to {n} needs {nf // SPLIT_FACTOR} at l0 = {2.0 * lattice.dx:g}"
        )
    last = coarse.isel(time=-1)
    fx, fy, parent = split_positions(
        last["x"].values, last["y"].values, coarse_dx, box.Lx, box.Ly, seed=seed
    )
    ghosts = np.zeros(n_ghost)
    fields = {
        "x": np.concatenate([fx, system.x0[nf:]]),
        "y": np.concatenate([fy, system.y0[nf:]]),
        **{name: np.concatenate([last[name].values[parent], ghosts]) for name in ("u", "v", "T")},
    }
    ds = particle_dataset(
        scene=box,
        solver=SOLVER,
        options=MPSOptions(particles=n).to_dict(),
        times=np.array([0.0]),
        fields={k: v[None, :] for k, v in fields.items()},
        kind=system.kind,
        t_diag=np.empty(0),
        diagnostics={},
        extra_attrs={
            "mps_lattice": lattice.lattice,
            "mps_dx": lattice.dx,
            "mps_dy": lattice.dy,
            "mps_nx": lattice.nx,
            "mps_ny": lattice.ny,
            "split_seed": int(seed),
            "split_jitter": SPLIT_JITTER,
            "split_wall_margin": SPLIT_WALL_MARGIN,
            "split_min_separation": SPLIT_MIN_SEPARATION,
        },
    )
    return write_run(ds, path)


def _relax_from(
    box: Scene,
    start: Path,
    n: int,
    relax_time: float,
    carry_flow: bool,
    progress: bool,
    **changes,
) -> xr.Dataset:
    """The split's relaxing run: benard in `box` for `relax_time` from the particles of run
    file `start` (with its u, v, T if `carry_flow`), seed's options plus `changes`."""
    scene = _benard(box.Lx, box.Ly, relax_time, min(SPLIT_DIAGNOSTICS_INTERVAL, relax_time / 10))
    options = MPSOptions.from_dict({"particles": n, "arrangement": str(start), **changes})
    stepper = prepare(scene, options)
    initial = stepper.initial_state()
    if carry_flow:
        carried = read_run(start).isel(time=-1)
        nf = stepper.system.n_fluid
        for name in ("u", "v", "T"):
            setattr(initial, name, np.ascontiguousarray(carried[name].values[:nf]))
    return simulate(stepper, progress=progress, initial=initial)


def make_split_arrangement(
    box: Scene,
    n: int,
    *,
    coarse: Path | None = None,
    force: bool = False,
    progress: bool = True,
    out: Path | None = None,
    relax_time: float = SPLIT_RELAX_TIME,
    seed: int = SPLIT_SEED,
    carry_flow: bool = True,
) -> Path:
    """Arrangement (a) of `n` = 4 N_c particles from the stored one of N_c: split, relax, store.

    `coarse` is the coarse arrangement's file (default: where mps.relaxed finds it). The
    relaxing run starts from the split with the coarse run's velocity and temperature
    (`carry_flow`, the default), or at rest with the scene's initial temperature.
    Carrying them is what makes the result arrangement (a): that is a snapshot of the
    steady flow, and the split continues the same steady flow at the fine spacing; the
    run's state is set here (mps.run.simulate's `initial`), as a file arrangement holds
    positions only. From rest the fluid barely moves in so short a run and the number
    density does not settle (see SPLIT_RELAX_TIME). Returns the stored file at once if it
    exists (unless `force`). `relax_time` and `carry_flow` exist for tests (a tiny run) and
    for the measurement that chose SPLIT_RELAX_TIME.
    """
    split_count(box, n)
    given = Path(coarse) if coarse is not None else None
    coarse = given if given is not None else coarse_arrangement(box, n)
    if not coarse.exists():
        raise SplitRouteError(f"--coarse = {str(coarse)!r}: no such file")
    path = out or relaxed_path(box.Lx, box.Ly, n)
    if path.exists() and not force:
        return path
    coarse_ds = read_run(coarse)
    soft_start, soft_time = "", 0.0
    with tempfile.TemporaryDirectory(prefix="split-start-") as tmp:
        start = write_split_start(box, n, coarse_ds, Path(tmp) / "start.nc", seed)
        try:
            ds = _relax_from(box, start, n, relax_time, carry_flow, progress)
        except SimulationBlowup as stop:
            soft = _relax_from(
                box,
                start,
                n,
                relax_time,
                carry_flow,
                progress,
                **SPLIT_SOFT_START_OPTIONS,
                max_steps=SPLIT_SOFT_START_STEPS,
            )
            soft_time = float(soft["time"].values[-1])
            soft_start = (
                f"the relaxing run stopped ({stop}); relaxed again after a soft start: "
                f"{SPLIT_SOFT_START_STEPS} steps with {json.dumps(SPLIT_SOFT_START_OPTIONS)} "
                f"to t = {soft_time:.3g}, then the rest of the relax time as any split"
            )
            softened = write_run(soft.isel(time=[-1]), Path(tmp) / "soft_start.nc")
            ds = _relax_from(box, softened, n, relax_time - soft_time, True, progress)
    # The run's options name its start, a temporary file: record what it was instead.
    recorded = json.loads(ds.attrs["options"])
    recorded["arrangement"] = f"split of {coarse.name}"
    ds.attrs["options"] = json.dumps(recorded, sort_keys=True)
    ds.attrs["mps_arrangement_source"] = recorded["arrangement"]
    return _store_fluid(
        ds,
        path,
        SPLIT_SERIES,
        relaxed_route=ROUTE_SPLIT,
        relaxed_from=f"benard from the relaxed arrangement of {n // SPLIT_FACTOR} particles, "
        "each split in four at (+-l0c/4, +-l0c/4) and jittered, "
        + ("with its velocity and temperature" if carry_flow else "from rest"),
        relaxed_end_time=float(relax_time),
        relaxed_coarse_file=str(coarse),
        relaxed_coarse_sha256=file_sha256(coarse),
        relaxed_coarse_command=str(coarse_ds.attrs.get("relaxed_command", "")),
        relaxed_split_seed=int(seed),
        relaxed_split_jitter=SPLIT_JITTER,
        relaxed_split_wall_margin=SPLIT_WALL_MARGIN,
        relaxed_split_min_separation=SPLIT_MIN_SEPARATION,
        relaxed_split_carry_flow=int(carry_flow),
        relaxed_split_soft_start=soft_start or "none",
        relaxed_split_soft_start_time=soft_time,
        relaxed_settling=json.dumps(settling_figures(ds)),
        relaxed_command=_command(box, n, ROUTE_SPLIT, given),
    )


def settling_figures(ds: xr.Dataset, window: float = SPLIT_SETTLED_WINDOW) -> dict[str, float]:
    """The relaxing run's number-density deviation (RMS and max over the fluid), kinetic
    energy and bottom Nusselt number (the flow it carried): at its start, and their means
    over its last `window` (single samples of the max scatter by up to 20 % in the steady state)."""
    t = ds["t_diag"].values
    last = t >= t[-1] - window * (1.0 + 1e-9)
    out = {}
    names = ("density_deviation_rms", "density_deviation_max", "kinetic_energy", "nusselt_bottom")
    for name in names:
        values = ds[name].values
        out[f"{name}_start"] = float(values[0])
        out[f"{name}_final_mean"] = float(np.mean(values[last]))
    return out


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
    n = relaxed_count(scene, options)
    if n > FULL_ROUTE_LARGEST:
        return make_split_arrangement(scene, n, progress=progress)
    return make_relaxed_arrangement(scene, n, progress=progress)
