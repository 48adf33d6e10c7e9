"""The one translation from a Scene to a grid problem, shared by all Eulerian references.

Every reference reads the scene through `grid_problem`, so they all see the
same physics. A scene feature a particular reference cannot do is refused with
`UnsupportedScene` by that reference (`require`), never approximated.
Diagnostics of cell-centred fields are defined here once for all references.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mps.scene_model import Scene, Wall


class UnsupportedScene(ValueError):
    """This reference solver cannot compute a feature the scene declares."""


class GridSpecError(ValueError):
    """A --grid value is malformed or too small."""


def parse_grid(spec: str | int, scene: Scene) -> tuple[int, int]:
    """`--grid N` is N cells per unit length on each axis; `--grid NXxNY` names both."""
    text = str(spec).strip()
    match = re.fullmatch(r"(\d+)(?:x(\d+))?", text)
    if not match:
        raise GridSpecError(f"--grid = {text!r}: expected N (cells per unit length) or NXxNY")
    if match.group(2) is not None:
        nx, ny = int(match.group(1)), int(match.group(2))
    else:
        n = int(match.group(1))
        nx, ny = round(n * scene.Lx), round(n * scene.Ly)
    if nx < 4 or ny < 4:
        raise GridSpecError(f"--grid = {text!r}: gives {nx} x {ny} cells; at least 4 x 4 allowed")
    return nx, ny


@dataclass(frozen=True)
class GridProblem:
    """A scene on a uniform nx x ny grid of cells (cell centres at x[i], y[j])."""

    scene: Scene
    nx: int
    ny: int

    @property
    def dx(self) -> float:
        return self.scene.Lx / self.nx

    @property
    def dy(self) -> float:
        return self.scene.Ly / self.ny

    @property
    def x(self) -> np.ndarray:
        return (np.arange(self.nx) + 0.5) * self.dx

    @property
    def y(self) -> np.ndarray:
        return (np.arange(self.ny) + 0.5) * self.dy

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre coordinates, each of shape (ny, nx)."""
        return np.meshgrid(self.x, self.y, indexing="xy")

    def wall(self, name: str) -> Wall:
        return self.scene.wall(name)

    def initial_T(self) -> np.ndarray:
        X, Y = self.mesh()
        return self.scene.initial_T(X, Y)

    def initial_C(self) -> np.ndarray:
        X, Y = self.mesh()
        return self.scene.initial_C(X, Y)


def grid_problem(scene: Scene, grid: str | int | tuple[int, int]) -> GridProblem:
    if isinstance(grid, tuple):
        nx, ny = grid
    else:
        nx, ny = parse_grid(grid, scene)
    return GridProblem(scene=scene, nx=int(nx), ny=int(ny))


def require(
    scene: Scene,
    solver: str,
    *,
    composition: bool = True,
    free_slip: bool = True,
    insulated: bool = True,
) -> None:
    """Refuse, by name, the scene features `solver` cannot compute."""
    needs = scene.needs()
    if needs.composition and not composition:
        raise UnsupportedScene(f"solver {solver} does not compute composition ([[composition]])")
    if needs.free_slip_walls and not free_slip:
        raise UnsupportedScene(f"solver {solver} does not support free-slip walls")
    if needs.insulated_walls and not insulated:
        raise UnsupportedScene(f"solver {solver} does not support insulated walls")


# --------------------------------------------------------------------------- diagnostics


def kinetic_energy(problem: GridProblem, u: np.ndarray, v: np.ndarray) -> float:
    """Integral of |u|^2/2 over the box, from cell-centred velocities (midpoint rule)."""
    return float(0.5 * np.sum(u * u + v * v) * problem.dx * problem.dy)


def vrms(problem: GridProblem, u: np.ndarray, v: np.ndarray) -> float:
    area = problem.scene.Lx * problem.scene.Ly
    return float(np.sqrt(2.0 * kinetic_energy(problem, u, v) / area))


def max_speed(u: np.ndarray, v: np.ndarray) -> float:
    return float(np.sqrt(np.max(u * u + v * v)))


def heat_content(problem: GridProblem, T: np.ndarray) -> float:
    return float(np.sum(T) * problem.dx * problem.dy)


def wall_nusselt(problem: GridProblem, T: np.ndarray) -> dict[str, float]:
    """Wall-mean heat flux into the fluid at each fixed-temperature wall.

    Positive where heat enters. The wall gradient is one-sided and second
    order from the wall value and the first two cell centres:
    dT/dn = (-8 T_w + 9 T_1 - T_2) / (3 h).
    """
    out = {}
    h = {"left": problem.dx, "right": problem.dx, "bottom": problem.dy, "top": problem.dy}
    first_two = {
        "left": (T[:, 0], T[:, 1]),
        "right": (T[:, -1], T[:, -2]),
        "bottom": (T[0, :], T[1, :]),
        "top": (T[-1, :], T[-2, :]),
    }
    for name, (t1, t2) in first_two.items():
        wall = problem.wall(name)
        if not wall.fixed_temperature:
            continue
        tw = float(wall.temperature)
        inward_gradient = (-8.0 * tw + 9.0 * t1 - t2) / (3.0 * h[name])
        # Heat entering the fluid = -k dT/dn_inward.
        out[f"nusselt_{name}"] = float(-np.mean(inward_gradient))
    return out


# A cell counts as mixed (smeared or stirred material) when C is strictly inside this band.
COMPOSITION_SPREAD_BAND = (0.05, 0.95)


def composition_diagnostics(problem: GridProblem, C: np.ndarray) -> dict[str, float]:
    """The composition diagnostics of a cell-centred C: the mixed area and the largest C."""
    low, high = COMPOSITION_SPREAD_BAND
    mixed = np.count_nonzero((C > low) & (C < high))
    return {
        "composition_spread_area": float(mixed) * (problem.dx * problem.dy),
        "composition_max": float(np.max(C)),
    }


def grid_diagnostics(
    problem: GridProblem, u: np.ndarray, v: np.ndarray, T: np.ndarray | None
) -> dict[str, float]:
    """The DESIGN section 7 diagnostics of a cell-centred state."""
    ke = kinetic_energy(problem, u, v)
    out = {
        "kinetic_energy": ke,
        "vrms": float(np.sqrt(2.0 * ke / (problem.scene.Lx * problem.scene.Ly))),
        "max_speed": max_speed(u, v),
    }
    if T is not None:
        out["heat_content"] = heat_content(problem, T)
        out.update(wall_nusselt(problem, T))
    return out


def recorded_grid_run(
    problem: GridProblem,
    solver: str,
    options: Any,
    record: Any,
    field_names: Sequence[str],
    diagnostics: Any,
    timings: Any,
    extra_attrs: Any,
):
    """The grid run dataset (mps.io.grid_dataset) of what the run driver recorded
    (mps.driver.Record): the snapshots of `field_names` on the problem's cells at the
    record's times, and the given diagnostics, timings and attributes. One translation
    for every grid solver's adapter."""
    from mps.io import grid_dataset  # xarray is loaded only when a run is made

    return grid_dataset(
        scene=problem.scene,
        solver=solver,
        options=options,
        times=np.asarray(record.times, dtype=np.float64),
        x=problem.x,
        y=problem.y,
        fields=record.stacked(tuple(field_names), (problem.ny, problem.nx)),
        t_diag=np.asarray(record.t_diag, dtype=np.float64),
        diagnostics=diagnostics,
        timings=timings,
        extra_attrs=extra_attrs,
    )
