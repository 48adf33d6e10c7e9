"""Initial particle arrangements: square lattice, hexagonal, jittered, relaxed, from a file.

The particle count N sets l0 = sqrt(Lx Ly / N), rounded so that whole rows
and columns fill the box (../shared/DESIGN.md section 3): on the unit square
N = 2500 is the seed's 50 x 50 lattice with l0 = 0.02. Fluid particles sit at
cell centres, (i + 1/2) l0, so the first row is l0/2 from the wall; wall and
dummy particles continue the same lattice outside the box (mps.boundaries).

"hex" rows are spaced dy and offset by dx/2 in turn, with dy/dx as close to
sqrt(3)/2 as whole rows and columns allow (exact hexagons cannot tile a
rectangle); n0 and lambda are taken from that same lattice.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mps.io import KIND_FLUID, RunFileError, read_run, scene_of
from mps.options import MPSOptions, OptionsError
from mps.relaxed import relaxed_path, relaxed_positions
from mps.scene import Scene

SQUARE, HEX = "square", "hex"
# A requested count may be rounded to the nearest count that fills the box by at most this much.
COUNT_TOLERANCE = 0.05
HEX_RATIO = math.sqrt(3.0) / 2.0


@dataclass(frozen=True)
class Arrangement:
    """Fluid particle positions plus the regular lattice that wall and dummy particles continue."""

    x: np.ndarray
    y: np.ndarray
    lattice: str  # SQUARE or HEX: the pattern of the ghost layers and of n0 / lambda
    dx: float  # lattice spacing along x (column spacing)
    dy: float  # lattice spacing along y (row spacing)
    nx: int
    ny: int
    source: str  # the arrangement name, or the file it came from
    ghost_x: np.ndarray | None = None  # wall/dummy positions read from a file, else None
    ghost_y: np.ndarray | None = None
    ghost_kind: np.ndarray | None = None

    @property
    def n_fluid(self) -> int:
        return int(self.x.size)

    @property
    def l0(self) -> float:
        """Mean particle spacing sqrt(area per particle)."""
        return math.sqrt(self.dx * self.dy)


def _err(key: str, value: object, allowed: str) -> OptionsError:
    return OptionsError(f"MPS option {key} = {value!r}: {allowed}")


# --------------------------------------------------------------------------- counts


def square_counts(scene: Scene, options: MPSOptions) -> tuple[int, int]:
    """Columns and rows of a square lattice that fills the box, for the requested N or l0."""
    Lx, Ly = scene.Lx, scene.Ly
    if options.spacing is not None:
        l0 = options.spacing
        nx, ny = Lx / l0, Ly / l0
        if abs(nx - round(nx)) > 1e-6 * nx or abs(ny - round(ny)) > 1e-6 * ny or round(nx) < 2:
            raise _err(
                "spacing",
                l0,
                f"must divide the box {Lx} x {Ly} into whole columns and rows "
                f"(got {nx:.4g} x {ny:.4g})",
            )
        return int(round(nx)), int(round(ny))
    n = options.particle_count
    assert n is not None
    ideal_ny = Ly / math.sqrt(Lx * Ly / n)
    candidates = []
    for ny in range(max(2, int(ideal_ny * 0.7)), int(ideal_ny * 1.3) + 2):
        nx = Lx * ny / Ly
        if abs(nx - round(nx)) < 1e-6 * nx and round(nx) >= 2:
            candidates.append((abs(round(nx) * ny - n), int(round(nx)), ny))
    if not candidates or min(candidates)[0] > COUNT_TOLERANCE * n:
        near = sorted(c[1] * c[2] for c in candidates)[:4]
        raise _err(
            "particles",
            n,
            f"a square lattice with whole columns and rows in the {Lx} x {Ly} box needs a count "
            f"within {COUNT_TOLERANCE:.0%} of one that fills it"
            + (f"; nearest that fill: {near}" if near else ""),
        )
    _, nx, ny = min(candidates)
    return nx, ny


def hex_counts(scene: Scene, options: MPSOptions) -> tuple[int, int]:
    """Columns and rows of the nearly hexagonal lattice (dy/dx ~ sqrt(3)/2)."""
    Lx, Ly = scene.Lx, scene.Ly
    if options.spacing is not None:
        n = Lx * Ly / options.spacing**2
        key, value = "spacing", options.spacing
    else:
        n = options.particle_count
        key, value = "particles", n
    side = math.sqrt(Lx * Ly / (HEX_RATIO * n))  # hexagon side with the same area per particle
    nx = max(2, round(Lx / side))
    ny = max(2, round(Ly / (HEX_RATIO * side)))
    if abs(nx * ny - n) > COUNT_TOLERANCE * n:
        raise _err(
            key,
            value,
            f"no hexagonal lattice with whole rows fills the {Lx} x {Ly} box within "
            f"{COUNT_TOLERANCE:.0%} of {n:.0f} particles (nearest: {nx} x {ny} = {nx * ny})",
        )
    return nx, ny


# --------------------------------------------------------------------------- lattices


def lattice_points(
    lattice: str, dx: float, dy: float, i: np.ndarray, j: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Point (i, j) of the infinite lattice whose fluid part fills [0, Lx] x [0, Ly]."""
    if lattice == SQUARE:
        return (i + 0.5) * dx, (j + 0.5) * dy
    # Hex: alternate rows shifted by half a column; both patterns stay l0/4 off the walls.
    return (i + 0.25 + 0.5 * (j % 2)) * dx, (j + 0.5) * dy


def lattice_positions(lattice: str, nx: int, ny: int, dx: float, dy: float):
    j, i = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
    x, y = lattice_points(lattice, dx, dy, i.ravel(), j.ravel())
    return np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(y, dtype=np.float64)


def lattice_neighbourhood(lattice: str, dx: float, dy: float, radius: float) -> np.ndarray:
    """Offsets r_j - r_i from an interior particle to its lattice neighbours closer than radius."""
    m = int(math.ceil(radius / min(dx, dy))) + 2
    j, i = np.meshgrid(np.arange(-m, m + 1), np.arange(-m, m + 1), indexing="ij")
    j0 = 2 * m  # an even row, so the centre's pattern is that of row 0
    x, y = lattice_points(lattice, dx, dy, i.ravel(), j.ravel() + j0)
    cx, cy = lattice_points(lattice, dx, dy, np.array([0]), np.array([j0]))
    ox, oy = x - cx[0], y - cy[0]
    r = np.hypot(ox, oy)
    keep = (r > 0.0) & (r < radius)
    return np.stack([ox[keep], oy[keep]], axis=1)


# --------------------------------------------------------------------------- arrangements


def relaxed_count(scene: Scene, options: MPSOptions) -> int:
    """The particle count of the relaxed arrangement `options` ask for in `scene`.

    Arrangement (a) replaces the square lattice of the same count, so that lattice's
    n0 and lambda and its ghost layers apply to it.
    """
    nx, ny = square_counts(scene, options)
    return nx * ny


def arrangement_file(scene: Scene, options: MPSOptions) -> Path | None:
    """The file whose positions `options` start from in `scene`: the stored relaxed
    arrangement of that count and box (which may not exist yet), the given run file, or
    None for a lattice, hex or jittered start (made from the options alone)."""
    if options.arrangement_is_file:
        return Path(options.arrangement)
    if options.arrangement == "relaxed":
        return relaxed_path(scene.Lx, scene.Ly, relaxed_count(scene, options))
    return None


def arrangement_sha256(scene: Scene, options: MPSOptions) -> str | None:
    """SHA-256 of the content of `arrangement_file`, or None when the run starts from no
    file or its file does not exist. The run file records it and the run store keys on it:
    the positions decide every number, so a regenerated arrangement is a different run, and
    a run that starts from no file depends on no arrangement file."""
    path = arrangement_file(scene, options)
    if path is None or not path.is_file():
        return None
    return file_sha256(path)


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's content (hex)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def resolve(scene: Scene, options: MPSOptions) -> Arrangement:
    """The fluid positions and lattice for `options` in `scene`; raises OptionsError.

    Arrangement "relaxed" is loaded from its stored file (mps.relaxed); a missing one
    raises MissingArrangementError (an OptionsError) naming the command that makes it.
    """
    name = options.arrangement
    if options.arrangement_is_file:
        return from_file(scene, options, Path(name))
    if name == "hex":
        nx, ny = hex_counts(scene, options)
        dx, dy = scene.Lx / nx, scene.Ly / ny
        x, y = lattice_positions(HEX, nx, ny, dx, dy)
        return Arrangement(x, y, HEX, dx, dy, nx, ny, name)
    nx, ny = square_counts(scene, options)
    dx, dy = scene.Lx / nx, scene.Ly / ny
    if name == "relaxed":
        x, y = relaxed_positions(scene, nx * ny)
        return Arrangement(np.asarray(x, float), np.asarray(y, float), SQUARE, dx, dy, nx, ny, name)
    x, y = lattice_positions(SQUARE, nx, ny, dx, dy)
    if name == "jitter":
        rng = np.random.default_rng(options.arrangement_seed)
        shift = rng.uniform(-options.jitter_amplitude, options.jitter_amplitude, (2, x.size))
        x = x + shift[0] * dx
        y = y + shift[1] * dy
    return Arrangement(x, y, SQUARE, dx, dy, nx, ny, name)


def from_file(scene: Scene, options: MPSOptions, path: Path) -> Arrangement:
    """The last snapshot of an earlier particle run (fluid and ghost positions)."""
    key = "arrangement"
    if not path.exists():
        raise _err(
            key, str(path), "no such file; allowed: lattice, hex, jitter, relaxed or a run file"
        )
    try:
        ds = read_run(path)
    except RunFileError as exc:
        raise _err(key, str(path), f"not a readable run file ({exc})") from None
    if ds.attrs.get("layout") != "particles" or "mps_dx" not in ds.attrs:
        raise _err(key, str(path), "not an MPS particle run file (no particles / mps_dx)")
    other = scene_of(ds)
    if (other.Lx, other.Ly) != (scene.Lx, scene.Ly):
        raise _err(
            key,
            str(path),
            f"was computed in a {other.Lx} x {other.Ly} box; this scene's box is "
            f"{scene.Lx} x {scene.Ly}",
        )
    last = ds.isel(time=-1)
    kind = np.asarray(ds["kind"].values)
    fluid = kind == KIND_FLUID
    x = np.asarray(last["x"].values, dtype=np.float64)
    y = np.asarray(last["y"].values, dtype=np.float64)
    xf, yf = x[fluid], y[fluid]
    outside = ~(
        np.isfinite(xf) & np.isfinite(yf) & (xf > 0) & (xf < scene.Lx) & (yf > 0) & (yf < scene.Ly)
    )
    if outside.any():
        raise _err(key, str(path), f"{int(outside.sum())} fluid particles lie outside the box")
    if options.particles is not None and options.particles != xf.size:
        raise _err(
            "particles",
            options.particles,
            f"the arrangement file {str(path)!r} holds {xf.size} fluid particles",
        )
    dx, dy = float(ds.attrs["mps_dx"]), float(ds.attrs["mps_dy"])
    if options.spacing is not None and not math.isclose(options.spacing, math.sqrt(dx * dy)):
        raise _err(
            "spacing",
            options.spacing,
            f"the arrangement file {str(path)!r} has l0 = {math.sqrt(dx * dy)}",
        )
    # A file of fluid particles only (a stored relaxed arrangement is one) has its walls
    # continue the lattice of the run that wrote it, as arrangement "relaxed" does; an empty
    # ghost set would leave the box without walls.
    has_ghosts = bool((~fluid).any())
    return Arrangement(
        np.ascontiguousarray(xf),
        np.ascontiguousarray(yf),
        str(ds.attrs.get("mps_lattice", SQUARE)),
        dx,
        dy,
        int(ds.attrs.get("mps_nx", 0)),
        int(ds.attrs.get("mps_ny", 0)),
        str(path),
        ghost_x=np.ascontiguousarray(x[~fluid]) if has_ghosts else None,
        ghost_y=np.ascontiguousarray(y[~fluid]) if has_ghosts else None,
        ghost_kind=kind[~fluid].astype(np.int8) if has_ghosts else None,
    )
