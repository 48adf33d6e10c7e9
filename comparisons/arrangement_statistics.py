"""Statistics of an initial MPS particle arrangement: what sets arrangement (a) apart from (b).

Arrangement (a) (relaxed: the fluid positions of a steady Benard run) and (b) (the square
lattice) start the same MPS method from different particle positions; these measures say
how the positions differ in the terms the method is built on:

- the number-density deviation (n_i - n0)/n0, the source of the seed's pressure equation,
  at the gradient radius and at the Laplacian radius;
- the neighbour counts within both radii (how many particles each stencil sums over);
- the radial distribution function g(r), its first peak and the nearest-neighbour distance;
- the anisotropy of the bonds within the gradient radius: the fabric tensor and the 4-fold
  and 6-fold bond-orientational order;
- the zeroth-moment errors of the standard Laplacian and gradient stencils.

The particle system is built exactly as MPS builds it (`mps.arrangements.resolve`,
`mps.particles.build_system`: n0 and lambda of the lattice, wall and dummy particles
continuing it outside the box) and the neighbour lists are those of the stepper (the cell
search of `mps.kernels.neighbours` at the Laplacian radius, number density from
`mps.kernels.operators`); a run file of fluid particles only (a relaxed arrangement file)
gets the ghost layers of its lattice there, as arrangement "relaxed" does.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from comparisons.plots import new_figure, save_figure
from comparisons.studies.common import format_number
from mps.arrangements import resolve
from mps.atomic_files import atomic_write_text
from mps.kernels import neighbours as nbr
from mps.kernels import operators as ops
from mps.options import ARRANGEMENTS, MPSOptions
from mps.particles import DIMENSION, ParticleSystem, build_system
from mps.scene import Scene, load_scene

SCENE = "hot_blob"
# g(r) out to the Laplacian radius of the default options (4.0 l0), the widest stencil.
RDF_MAX = 4.0  # l0
RDF_BIN = 0.05  # l0: resolves the square lattice's shells 1, sqrt(2), 2 l0 apart
# The first coordination shell lies below this: square lattice 1 l0, hex 1.07 l0, and the
# next shell of either lattice (sqrt(2) and sqrt(3) x 1.07 = 1.86 l0) lies above 1.41 l0.
FIRST_SHELL = 1.4  # l0
# Neighbours per particle for the bond-orientational orders: the first shell of the lattice
# each order detects (4 for the square lattice, 6 for the hexagonal one).
BOND_ORDERS = (4, 6)
# Relative distance below r_e within which a neighbour counts as at r_e (weight 0, not
# counted): far above the round-off of a lattice distance (~1e-15), far below any spacing.
AT_RADIUS = 1e-9
# Top of the g(r) axis: disordered arrangements peak below 3 (jitter 2.9, relaxed 2.5-2.7 at
# N = 2500); the lattices' shells (up to 12.7 square, 13.4 hex) run off it, peak named.
RDF_AXIS_TOP = 4.0


@dataclass(frozen=True)
class ArrangementStatistics:
    """The measures of one arrangement: `numbers` (floats, lengths in l0) and the arrays
    behind the figure."""

    label: str
    numbers: dict[str, float]
    rdf_r: np.ndarray  # bin centres, in l0
    rdf_g: np.ndarray
    density_deviation: np.ndarray  # (n_i - n0)/n0 at re_gradient, every fluid particle


def _bad(field: str, value: object, allowed: str) -> ValueError:
    return ValueError(f"arrangement statistics: {field} = {value!r}: {allowed}")


# --------------------------------------------------------------------------- the system


def arrangement_system(
    arrangement: str | Path,
    particles: int | None = None,
    *,
    scene: Scene | str = SCENE,
    options: MPSOptions | None = None,
) -> ParticleSystem:
    """The particle system MPS builds for `arrangement` (a name in mps.options.ARRANGEMENTS
    or a particle run file) with `particles` fluid particles in `scene`.

    `options` supplies everything else (radii, jitter amplitude and seed; default
    MPSOptions()). Raises ValueError naming the field for an unknown arrangement.
    """
    name = str(arrangement)
    if name not in ARRANGEMENTS and not Path(name).is_file():
        raise _bad(
            "arrangement",
            name,
            f"allowed: {', '.join(ARRANGEMENTS)} or the path of an existing particle run file",
        )
    scene = load_scene(scene) if isinstance(scene, str) else scene
    base = options if options is not None else MPSOptions()
    opts = base.replace(arrangement=name, particles=particles)
    return build_system(scene, resolve(scene, opts), opts)


def stepper_neighbourhood(system: ParticleSystem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All pairs closer than re_laplacian at the initial positions, CSR over every particle:
    the lists the stepper's first step works on (its cell grid over the ghost band)."""
    lo_x, lo_y, hi_x, hi_y = system.bounds()
    l0 = system.l0
    grid = nbr.CellGrid.covering(
        lo_x - l0, lo_y - l0, hi_x + l0, hi_y + l0, system.constants.re_laplacian
    )
    return nbr.neighbour_lists(system.x0, system.y0, system.constants.re_laplacian, grid)


def wall_distance(system: ParticleSystem) -> np.ndarray:
    """Distance of every fluid particle to its nearest wall."""
    nf = system.n_fluid
    x, y = system.x0[:nf], system.y0[:nf]
    sc = system.scene
    return np.minimum(np.minimum(x, sc.Lx - x), np.minimum(y, sc.Ly - y))


# --------------------------------------------------------------------------- the measures


def _summary(prefix: str, values: np.ndarray, stats: Sequence[str]) -> dict[str, float]:
    funcs = {
        "mean": lambda v: float(np.mean(v)),
        "rms": lambda v: float(np.sqrt(np.mean(v * v))),
        "max_abs": lambda v: float(np.max(np.abs(v))),
        "std": lambda v: float(np.std(v)),
        "min": lambda v: float(np.min(v)),
        "max": lambda v: float(np.max(v)),
    }
    if values.size == 0:
        return {f"{prefix}_{s}": math.nan for s in stats}
    return {f"{prefix}_{s}": funcs[s](values) for s in stats}


def density_deviation(
    system: ParticleSystem, hood: tuple[np.ndarray, np.ndarray, np.ndarray], re: float, n0: float
) -> np.ndarray:
    """(n_i - n0)/n0 of every fluid particle at radius `re`, n0 the system's constant.

    Why it matters: the seed's pressure source is -(gamma/dt^2) (n* - n0)/n0, so a
    deviation present at t = 0 drives a pressure, and with it a velocity, that the lattice
    (deviation zero) never sees; the gradient and Laplacian coefficients divide by n0 too.
    """
    offsets, indices, distances = hood
    n = ops.number_density(offsets, indices, distances, re, system.n_fluid)
    return (n - n0) / n0


def density_statistics(
    system: ParticleSystem, hood: tuple[np.ndarray, np.ndarray, np.ndarray]
) -> tuple[dict[str, float], np.ndarray]:
    """Mean, RMS and max |.| of the number-density deviation at re_gradient and re_laplacian,
    over all fluid particles and over the interior ones (farther than that radius from every
    wall: near a wall the ghost layers, not the arrangement, set n_i); and the deviation at
    re_gradient per particle."""
    c = system.constants
    to_wall = wall_distance(system)
    out: dict[str, float] = {}
    at_gradient = np.empty(0)
    for name, re, n0 in (
        ("gradient", c.re_gradient, c.n0_gradient),
        ("laplacian", c.re_laplacian, c.n0_laplacian),
    ):
        dev = density_deviation(system, hood, re, n0)
        stats = ("mean", "rms", "max_abs")
        out |= _summary(f"nd_dev_{name}_all", dev, stats)
        out |= _summary(f"nd_dev_{name}_interior", dev[to_wall > re], stats)
        out[f"n_interior_{name}"] = float(np.count_nonzero(to_wall > re))
        if name == "gradient":
            at_gradient = dev
    return out, at_gradient


def _pair_rows(offsets: np.ndarray, n_rows: int) -> np.ndarray:
    return np.repeat(np.arange(n_rows), np.diff(offsets[: n_rows + 1]))


def neighbour_counts(
    system: ParticleSystem, hood: tuple[np.ndarray, np.ndarray, np.ndarray]
) -> dict[str, float]:
    """Mean, std, min and max of the number of particles (fluid and ghost) within re_gradient
    and within re_laplacian of each fluid particle.

    Why it matters: every MPS operator is a weighted sum over these neighbours normalised by
    the lattice's n0 and lambda; a spread in the count is a spread in each stencil's weight
    sum and moments (the lattice's count is the same for every particle). A particle at
    r = re within round-off (the square lattice's (4, 0) l0 at re_laplacian = 4 l0) has
    weight 0 and is not counted.
    """
    offsets, _, distances = hood
    nf = system.n_fluid
    rows = _pair_rows(offsets, nf)
    d = distances[: offsets[nf]]
    c = system.constants
    out: dict[str, float] = {}
    for name, re in (("gradient", c.re_gradient), ("laplacian", c.re_laplacian)):
        within = d < re * (1.0 - AT_RADIUS)
        count = np.bincount(rows[within], minlength=nf).astype(np.float64)
        out |= _summary(f"neighbours_{name}", count, ("mean", "std", "min", "max"))
    return out


def check_rdf_bins(rdf_max: float, rdf_bin: float) -> None:
    """Raise ValueError naming the field unless 0 < rdf_bin <= rdf_max, both finite."""
    if not (isinstance(rdf_max, (int, float)) and math.isfinite(rdf_max) and rdf_max > 0.0):
        raise _bad("rdf_max", rdf_max, "must be a finite radius > 0 (in units of l0)")
    if not (isinstance(rdf_bin, (int, float)) and math.isfinite(rdf_bin)) or not (
        0.0 < rdf_bin <= rdf_max
    ):
        raise _bad("rdf_bin", rdf_bin, f"must be a bin width in (0, rdf_max = {rdf_max}] l0")


def radial_distribution(
    system: ParticleSystem, rdf_max: float = RDF_MAX, rdf_bin: float = RDF_BIN
) -> tuple[np.ndarray, np.ndarray, int]:
    """g(r) of the fluid particles out to rdf_max - rdf_bin / 2 (l0, bins of `rdf_edges`):
    (bin centres in l0, g, centre count).

    Normalised by the ideal-gas count: the pairs in a bin [r1, r2) per centre divided by
    rho pi (r2^2 - r1^2), rho = N / (Lx Ly). Centres are restricted to fluid particles
    farther than the outer edge from every wall, so each disc lies inside the box and needs
    no edge correction; their partners are all fluid particles (ghosts are not counted).

    Why it matters: the lattice's g is a comb of shells at fixed distances, which is what
    n0 and lambda are computed from; a broadened first shell and pairs closer than l0 are
    the arrangement's own pair structure, which the stencils' weights re/r - 1 (steep near
    r = 0) feel most.
    """
    check_rdf_bins(rdf_max, rdf_bin)
    nf, l0 = system.n_fluid, system.l0
    points = np.column_stack((system.x0[:nf], system.y0[:nf]))
    edges, centres = rdf_edges(rdf_max, rdf_bin)
    reach = edges[-1] * l0
    centre_index = np.flatnonzero(wall_distance(system) > reach)
    if centre_index.size == 0:
        raise _bad(
            "rdf_max",
            rdf_max,
            f"no fluid particle lies farther than rdf_max l0 from every wall "
            f"(l0 = {l0:.4g}, box {system.scene.Lx:g} x {system.scene.Ly:g})",
        )
    pairs = cKDTree(points[centre_index]).sparse_distance_matrix(
        cKDTree(points), reach, output_type="ndarray"
    )
    other = pairs["j"] != centre_index[pairs["i"]]
    counts, _ = np.histogram(pairs["v"][other] / l0, bins=edges)
    rho = nf / (system.scene.Lx * system.scene.Ly) * l0 * l0  # particles per l0^2
    ideal = centre_index.size * rho * np.pi * (edges[1:] ** 2 - edges[:-1] ** 2)
    return centres, counts / ideal, int(centre_index.size)


def rdf_edges(rdf_max: float, rdf_bin: float) -> tuple[np.ndarray, np.ndarray]:
    """Bin edges and centres (l0) of g(r): bins centred on the multiples k rdf_bin, k >= 1,
    below rdf_max, after a first half bin [0, rdf_bin / 2).

    Edges at odd multiples of rdf_bin / 2 never meet a square-lattice distance sqrt(a^2 +
    b^2) l0 for rdf_bin = 0.05 (that would need (2m + 1)^2 / 1600 to be an integer), so
    round-off cannot move a lattice pair between bins and the first peak sits at 1 l0."""
    n = max(1, int(round(rdf_max / rdf_bin)))
    edges = np.concatenate(([0.0], (np.arange(n) + 0.5) * rdf_bin))
    centres = np.concatenate(([0.25 * rdf_bin], np.arange(1, n) * rdf_bin))
    return edges, centres


def rdf_statistics(r: np.ndarray, g: np.ndarray) -> dict[str, float]:
    """Height and position (l0) of the first peak of g: its largest value below FIRST_SHELL.

    Why it matters: a tall narrow first peak is a crystal's first shell (the lattice's n0
    holds exactly); a low broad one is a disordered packing whose nearest neighbours sit at
    scattered distances, so each particle's weight sum differs from n0.
    """
    shell = r < FIRST_SHELL
    k = int(np.argmax(np.where(shell, g, -np.inf)))
    return {"rdf_peak_height": float(g[k]), "rdf_peak_position": float(r[k])}


def nearest_bonds(system: ParticleSystem, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each fluid particle its k nearest particles (fluid or ghost): their distances and
    the components of the bond vectors, each (n_fluid, k), nearest first."""
    nf = system.n_fluid
    everyone = np.column_stack((system.x0, system.y0))
    dist, idx = cKDTree(everyone).query(everyone[:nf], k=k + 1)
    dist, idx = dist[:, 1:], idx[:, 1:]  # column 0 is the particle itself
    return dist, system.x0[idx] - system.x0[:nf, None], system.y0[idx] - system.y0[:nf, None]


def nearest_distance(dist: np.ndarray, l0: float) -> dict[str, float]:
    """Smallest and mean distance (l0) from a fluid particle to its nearest particle.

    Why it matters: the weight re/r - 1 and the gradient's 1/r^2 grow without bound as two
    particles approach, so the closest pair sets the largest pressure-gradient repulsion the
    first step applies (the lattice's nearest distance is exactly l0).
    """
    nearest = dist[:, 0] / l0
    return {"nearest_min": float(nearest.min()), "nearest_mean": float(nearest.mean())}


def bond_order(dx: np.ndarray, dy: np.ndarray, fold: int) -> dict[str, float]:
    """4- or 6-fold bond-orientational order over each particle's `fold` nearest bonds:
    psi = |<exp(i fold theta)>| over every bond (global: 1 for one lattice orientation
    everywhere) and psi_local, the mean over particles of |<exp(i fold theta)>| over its own
    bonds (1 for a perfect local crystal of any orientation).

    Why it matters: the standard stencils are exact for the lattice they were derived on
    (n0, lambda); high psi4 says the particles still sit on a square lattice, high psi6 on a
    hexagonal one, low both an orientation-free packing.
    """
    phase = np.exp(1j * fold * np.arctan2(dy[:, :fold], dx[:, :fold]))
    return {
        f"psi{fold}": float(np.abs(phase.mean())),
        f"psi{fold}_local": float(np.abs(phase.mean(axis=1)).mean()),
    }


def _eigen_ratio(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Largest over smallest eigenvalue of the symmetric 2 x 2 tensors [[a, b], [b, c]]."""
    mean = 0.5 * (a + c)
    half_gap = np.sqrt((0.5 * (a - c)) ** 2 + b * b)
    return (mean + half_gap) / (mean - half_gap)


def _bond_vectors(system: ParticleSystem, hood, re: float):
    """Fluid rows' pairs closer than re: (row, unit vector x, unit vector y, distance)."""
    offsets, indices, distances = hood
    nf = system.n_fluid
    rows = _pair_rows(offsets, nf)
    d = distances[: offsets[nf]]
    keep = d < re
    rows, cols, d = rows[keep], indices[: offsets[nf]][keep], d[keep]
    nx = (system.x0[cols] - system.x0[rows]) / d
    ny = (system.y0[cols] - system.y0[rows]) / d
    return rows, nx, ny, d


def fabric_statistics(
    system: ParticleSystem, hood: tuple[np.ndarray, np.ndarray, np.ndarray]
) -> dict[str, float]:
    """Eigenvalue ratio (largest / smallest, 1 for isotropic) of the fabric tensor
    F = <n n^T> of the unit bond vectors within re_gradient: over every fluid particle's bonds
    (fabric_ratio) and per particle (fabric_ratio_local_mean / _max, over all particles).

    Why it matters: the standard MPS gradient (d/n0) sum w (phi_j - phi_i) r_ij / r_ij^2
    is exact for a linear field only where the bonds are isotropic; a directional bias in
    the bonds is a directional bias in the pressure gradient and so in the velocity.
    """
    nf = system.n_fluid
    rows, nx, ny, _ = _bond_vectors(system, hood, system.constants.re_gradient)
    glob = _eigen_ratio(np.mean(nx * nx), np.mean(nx * ny), np.mean(ny * ny))
    count = np.bincount(rows, minlength=nf)
    local = _eigen_ratio(
        np.bincount(rows, nx * nx, nf) / count,
        np.bincount(rows, nx * ny, nf) / count,
        np.bincount(rows, ny * ny, nf) / count,
    )
    return {
        "fabric_ratio": float(glob),
        "fabric_ratio_local_mean": float(local.mean()),
        "fabric_ratio_local_max": float(local.max()),
    }


def stencil_moment_errors(
    system: ParticleSystem, hood: tuple[np.ndarray, np.ndarray, np.ndarray]
) -> dict[str, float]:
    """The zeroth-moment errors of the standard stencils per fluid particle, RMS over the
    interior (farther than the stencil's radius from every wall) and over all particles.

    Laplacian: sum_j w r^2 / (lambda n0) - 1, the relative error of the MPS Laplacian of
    |x - x_i|^2 (exact value 2d). Gradient: the spectral norm of (d/n0) sum_j w n n^T - I,
    the error of the MPS gradient of a linear field. Both are zero on the interior of the
    lattice, whose n0 and lambda make them so.

    Why it matters: these are the consistency errors the standard operators make at t = 0
    on this arrangement; diffusion of T and the pressure gradient inherit them.
    """
    c = system.constants
    nf = system.n_fluid
    to_wall = wall_distance(system)
    out: dict[str, float] = {}
    rows, _, _, d = _bond_vectors(system, hood, c.re_laplacian)
    w = c.re_laplacian / d - 1.0
    lap = np.bincount(rows, w * d * d, nf) / (c.lam * c.n0_laplacian) - 1.0
    # The mean too: a mean offset is a diffusion rate wrong by that fraction everywhere.
    out |= _summary("laplacian_moment_all", lap, ("mean", "rms"))
    out |= _summary("laplacian_moment_interior", lap[to_wall > c.re_laplacian], ("mean", "rms"))
    rows, nx, ny, d = _bond_vectors(system, hood, c.re_gradient)
    w = (c.re_gradient / d - 1.0) * DIMENSION / c.n0_gradient
    a = np.bincount(rows, w * nx * nx, nf) - 1.0
    b = np.bincount(rows, w * nx * ny, nf)
    cc = np.bincount(rows, w * ny * ny, nf) - 1.0
    # Spectral norm of the symmetric error matrix: its largest |eigenvalue|.
    grad = np.abs(0.5 * (a + cc)) + np.sqrt((0.5 * (a - cc)) ** 2 + b * b)
    out |= _summary("gradient_moment_all", grad, ("rms",))
    out |= _summary("gradient_moment_interior", grad[to_wall > c.re_gradient], ("rms",))
    return out


# --------------------------------------------------------------------------- one arrangement


def system_statistics(
    system: ParticleSystem,
    label: str,
    rdf_max: float = RDF_MAX,
    rdf_bin: float = RDF_BIN,
) -> ArrangementStatistics:
    """Every measure of the system's initial arrangement (lengths in l0)."""
    hood = stepper_neighbourhood(system)
    numbers: dict[str, float] = {
        "n_fluid": float(system.n_fluid),
        "l0": float(system.l0),
        "n0_gradient": system.constants.n0_gradient,
        "n0_laplacian": system.constants.n0_laplacian,
    }
    density, at_gradient = density_statistics(system, hood)
    numbers |= density
    numbers |= neighbour_counts(system, hood)
    r, g, centres = radial_distribution(system, rdf_max, rdf_bin)
    numbers["rdf_centres"] = float(centres)
    numbers |= rdf_statistics(r, g)
    dist, bx, by = nearest_bonds(system, max(BOND_ORDERS))
    numbers |= nearest_distance(dist, system.l0)
    for fold in BOND_ORDERS:
        numbers |= bond_order(bx, by, fold)
    numbers |= fabric_statistics(system, hood)
    numbers |= stencil_moment_errors(system, hood)
    return ArrangementStatistics(label, numbers, r, g, at_gradient)


def measure_arrangement(
    arrangement: str | Path,
    particles: int | None = None,
    *,
    label: str | None = None,
    scene: Scene | str = SCENE,
    options: MPSOptions | None = None,
    rdf_max: float = RDF_MAX,
    rdf_bin: float = RDF_BIN,
) -> ArrangementStatistics:
    """The statistics of `arrangement` as MPS builds it (see `arrangement_system`)."""
    check_rdf_bins(rdf_max, rdf_bin)  # before the system is built
    system = arrangement_system(arrangement, particles, scene=scene, options=options)
    return system_statistics(system, label or str(arrangement), rdf_max, rdf_bin)


# --------------------------------------------------------------------------- tables, figure


def arrangement_table(rows: Sequence[ArrangementStatistics]) -> list[dict[str, Any]]:
    """One row per arrangement (its label, then every number) for `write_csv`."""
    return [{"arrangement": s.label, **s.numbers} for s in rows]


def figure_arrangement_statistics(
    stats_by_label: Mapping[str, ArrangementStatistics], out: Path, command: str
) -> Path:
    """g(r) of every arrangement in one panel, histograms of the number-density deviation
    at re_gradient (all fluid particles) in the other."""
    fig, (left, right) = new_figure(1, 2, figsize=(11, 4.4), constrained_layout=True)
    for label, s in stats_by_label.items():
        peak = float(np.max(s.rdf_g))
        off_axis = peak > RDF_AXIS_TOP
        if off_axis:
            label = f"{label} (peaks to {peak:.1f}, off the axis)"
        # A lattice's comb of shells drawn lighter, so the disordered curves stay readable.
        left.plot(
            s.rdf_r,
            s.rdf_g,
            drawstyle="steps-mid",
            lw=1.0,
            alpha=0.5 if off_axis else 1.0,
            label=label,
        )
    left.axhline(1.0, color="0.6", lw=0.6, ls=":")
    left.set_ylim(0.0, RDF_AXIS_TOP)
    left.set_xlabel("r / l0")
    left.set_ylabel("g(r) (interior centres)")
    left.legend(fontsize=8)
    devs = [s.density_deviation for s in stats_by_label.values()]
    reach = max((float(np.max(np.abs(d))) for d in devs if d.size), default=0.0)
    reach = reach if reach > 0.0 else 1e-3
    edges = np.linspace(-reach, reach, 62)  # an odd bin count: 0 (a lattice) is a bin centre
    for label, d in zip(stats_by_label, devs, strict=True):
        right.hist(d, bins=edges, histtype="step", lw=1.2, label=label)
    right.set_yscale("log")
    right.set_xlabel("(n_i - n0) / n0 at re_gradient")
    right.set_ylabel("fluid particles")
    right.legend(fontsize=8)
    caption = (
        "Initial arrangements: radial distribution function of the fluid particles (left) and "
        "number-density deviation at the gradient radius (right)."
    )
    return save_figure(fig, out, caption, command)


def statistics_markdown(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """A markdown table of the headline measures of each `arrangement_table` row."""

    def triple(row: Mapping[str, Any], prefix: str) -> str:
        return " / ".join(
            format_number(row.get(f"{prefix}_{k}"), ".2e") for k in ("mean", "rms", "max_abs")
        )

    lines = [
        "Over interior particles (farther than the radius from every wall): number-density "
        "deviation (n - n0)/n0 as mean / RMS / max |.| at the gradient and density radius "
        "2.1 l0 and the Laplacian radius 4.0 l0; neighbours within 2.1 l0 (mean, std); "
        "g(r) first peak height at its position (l0); nearest distance min (l0); the mean "
        "over particles of each one's fabric-tensor eigenvalue ratio within 2.1 l0 (1 is "
        "isotropic); bond order |<exp(4i theta)>| / |<exp(6i theta)>| over the 4 and 6 "
        "nearest bonds; the stencil moment errors the standard operators make at t = 0 "
        "(Laplacian sum w r^2 / (lambda n0) - 1 as mean / RMS, gradient (d/n0) sum w n n^T - I "
        "as RMS norm).",
        "",
        "| arrangement | N | ND dev 2.1 l0 | ND dev 4.0 l0 | neighbours 2.1 l0 | g first peak "
        "| nearest min | fabric ratio (local) | psi4 / psi6 | Laplacian moment | gradient moment |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        cells = [
            str(r["arrangement"]),
            f"{int(r['n_fluid']):,}",
            triple(r, "nd_dev_gradient_interior"),
            triple(r, "nd_dev_laplacian_interior"),
            f"{format_number(r.get('neighbours_gradient_mean'), '.2f')} ± "
            f"{format_number(r.get('neighbours_gradient_std'), '.2f')}",
            f"{format_number(r.get('rdf_peak_height'), '.2f')} at "
            f"{format_number(r.get('rdf_peak_position'), '.2f')}",
            format_number(r.get("nearest_min"), ".3f"),
            format_number(r.get("fabric_ratio_local_mean"), ".3f"),
            f"{format_number(r.get('psi4'), '.2f')} / {format_number(r.get('psi6'), '.2f')}",
            f"{format_number(r.get('laplacian_moment_interior_mean'), '.2e')} / "
            f"{format_number(r.get('laplacian_moment_interior_rms'), '.2e')}",
            format_number(r.get("gradient_moment_interior_rms"), ".3f"),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


# --------------------------------------------------------------------------- records

# How close two particles of a shipped arrangement may be, as a fraction of l0: the
# closest pairs measured are 0.66-0.71 l0 in the full route's files at N = 625 to 10,000.
MIN_DISTANCE_FRACTION = 0.5
RECORDED = (
    "nd_dev_gradient_interior_mean",
    "nd_dev_gradient_interior_rms",
    "nd_dev_gradient_interior_max_abs",
    "nd_dev_laplacian_interior_rms",
    "neighbours_gradient_mean",
    "neighbours_gradient_std",
    "rdf_peak_height",
    "nearest_min",
    "fabric_ratio_local_mean",
    "psi4",
    "psi6",
    "laplacian_moment_interior_mean",
    "gradient_moment_interior_rms",
)


def statistics_record_path(arrangement_file: Path) -> Path:
    """Where the statistics of a stored arrangement file are recorded (beside it)."""
    return arrangement_file.with_suffix(".statistics.json")


def arrangement_record(arrangement_file: Path) -> dict[str, float]:
    """The RECORDED statistics of a stored arrangement file, as MPS builds it."""
    numbers = measure_arrangement(arrangement_file).numbers
    return {k: float(numbers[k]) for k in ("n_fluid", "l0", *RECORDED)}


def write_statistics_record(arrangement_file: Path) -> Path:
    """Record the statistics of `arrangement_file` beside it (atomically): the shipped
    arrangement must reproduce them (tests/verification), and the report quotes them. The
    record is outside the arrangement file, so the runs keyed on that file's content stay
    valid when it is written."""
    path = statistics_record_path(Path(arrangement_file))
    record = arrangement_record(Path(arrangement_file))
    atomic_write_text(path, json.dumps(record, indent=1, sort_keys=True) + "\n")
    return path
