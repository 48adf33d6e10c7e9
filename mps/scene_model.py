"""The scene's parts and the frozen Scene: its walls, initial temperature, perturbation
and composition regions, what it needs computed (needs()) and its initial fields.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mps.scene_initial import perturbation_values, profile_values
from mps.scene_schema import INSULATED, WALL_NAMES, scene_error, validate
from mps.scene_writer import dumps_toml, scene_to_dict


@dataclass(frozen=True)
class Wall:
    velocity: str = "no-slip"
    temperature: float | str = INSULATED  # a number (fixed value) or "insulated"

    @property
    def fixed_temperature(self) -> bool:
        return self.temperature != INSULATED

    @property
    def free_slip(self) -> bool:
        return self.velocity == "free-slip"


@dataclass(frozen=True)
class Perturbation:
    """Seeded, smooth noise added to the initial temperature.

    The noise is a function of position (a seeded sum of sine modes, zero on
    every wall), so particles and grid cells sample the same field.
    `mode = (m, n)` replaces the noise by amplitude cos(m pi x/Lx) sin(n pi y/Ly).
    """

    amplitude: float = 0.0
    seed: int = 0
    mode: tuple[int, int] | None = None


@dataclass(frozen=True)
class InitialTemperature:
    profile: str = "uniform"
    params: tuple[tuple[str, Any], ...] = ()
    function: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = field(
        default=None, compare=False
    )

    def param(self, key: str) -> Any:
        return dict(self.params)[key]


@dataclass(frozen=True)
class CompositionRegion:
    """Material C = 1 in x_min <= x <= x_max, y_min <= y <= y_top(x), where the top is the
    interface y_top(x) = y_max + amplitude cos(2 pi x / wavelength) (flat when amplitude is
    0). With smoothing w > 0, C falls from 1 to 0 across y_top over a band of half-width w
    (C = (1 + sin(pi s / 2)) / 2 with s = (y_top - y) / w, clipped to [-1, 1]: bounded, C^1,
    and exactly 0 or 1 outside the band); the other bounds stay sharp. Its sign of
    buoyancy_ratio says heavy (> 0) or light (< 0) material."""

    x_min: float | None = None
    x_max: float | None = None
    y_min: float | None = None
    y_max: float | None = None
    buoyancy_ratio: float = 0.0
    amplitude: float = 0.0
    wavelength: float | None = None
    smoothing: float = 0.0

    def interface_height(self, x: np.ndarray) -> np.ndarray | float | None:
        """y_top(x): the upper boundary (None when the region has no y_max)."""
        if self.y_max is None:
            return None
        if self.amplitude == 0.0:
            return self.y_max
        assert self.wavelength is not None  # validate() requires it with an amplitude
        return self.y_max + self.amplitude * np.cos(2.0 * np.pi * x / self.wavelength)

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Sharp membership: below the interface (at its mid-level when smoothed)."""
        inside = self._within_other_bounds(x, y)
        top = self.interface_height(x)
        if top is not None:
            inside &= y <= top
        return inside

    def fraction(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """C of this region at (x, y), in [0, 1]."""
        if self.smoothing == 0.0:
            return self.contains(x, y).astype(np.float64)
        s = np.clip((self.interface_height(x) - y) / self.smoothing, -1.0, 1.0)
        ramp = 0.5 * (1.0 + np.sin(0.5 * np.pi * s))
        return np.where(self._within_other_bounds(x, y), ramp, 0.0)

    def _within_other_bounds(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        inside = np.ones(np.broadcast(x, y).shape, dtype=bool)
        if self.x_min is not None:
            inside &= x >= self.x_min
        if self.x_max is not None:
            inside &= x <= self.x_max
        if self.y_min is not None:
            inside &= y >= self.y_min
        return inside


@dataclass(frozen=True)
class Needs:
    """What a scene needs computed; solvers skip everything else."""

    temperature: bool  # the energy equation must be solved
    composition: bool  # a heavy component exists
    free_slip_walls: bool
    insulated_walls: bool
    thermal_buoyancy: bool  # Pr Ra T varies in space, so it drives flow


@dataclass(frozen=True)
class Scene:
    name: str = "scene"
    description: str = ""
    Lx: float = 1.0
    Ly: float = 1.0
    Ra: float = 0.0
    Pr: float = 1.0
    walls: tuple[tuple[str, Wall], ...] = tuple((w, Wall()) for w in WALL_NAMES)
    initial_temperature: InitialTemperature = InitialTemperature()
    perturbation: Perturbation | None = None
    composition: tuple[CompositionRegion, ...] = ()
    end_time: float = 1.0
    output_times: tuple[float, ...] = ()
    diagnostics_interval: float = 1.0e-3

    def __post_init__(self) -> None:
        validate(self)

    # -- access
    def wall(self, name: str) -> Wall:
        return dict(self.walls)[name]

    @property
    def buoyancy_ratio(self) -> float:
        return self.composition[0].buoyancy_ratio if self.composition else 0.0

    def needs(self) -> Needs:
        walls = dict(self.walls)
        fixed_values = {float(w.temperature) for w in walls.values() if w.fixed_temperature}
        it = self.initial_temperature
        constant_initial = it.profile == "uniform" and (
            self.perturbation is None or self.perturbation.amplitude == 0.0
        )
        uniform_value = it.param("value") if constant_initial else None
        temperature_static = constant_initial and fixed_values <= {uniform_value}
        return Needs(
            temperature=not temperature_static,
            composition=bool(self.composition),
            free_slip_walls=any(w.free_slip for w in walls.values()),
            insulated_walls=any(not w.fixed_temperature for w in walls.values()),
            thermal_buoyancy=self.Ra > 0.0 and not temperature_static,
        )

    def replace(self, **changes: Any) -> Scene:
        return dataclasses.replace(self, **changes)

    # -- fields
    def initial_T(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Initial temperature at points (x, y), float64."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        T = profile_values(self, x, y)
        if self.perturbation is not None and self.perturbation.amplitude != 0.0:
            T = T + perturbation_values(self, x, y)
        return np.asarray(T, dtype=np.float64)

    def initial_C(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Material fraction: 1.0 inside any composition region, 0.0 outside, in between
        only across a smoothed interface (the largest over overlapping regions)."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        C = np.zeros(np.broadcast(x, y).shape)
        for region in self.composition:
            if region.smoothing == 0.0:
                C[region.contains(x, y)] = 1.0
            else:
                C = np.maximum(C, region.fraction(x, y))
        return C

    def conductive_walls(self) -> tuple[str, str]:
        """The two opposite fixed-temperature walls the conductive profile spans."""
        walls = dict(self.walls)
        pairs = [("bottom", "top"), ("left", "right")]
        usable = [p for p in pairs if all(walls[w].fixed_temperature for w in p)]
        if len(usable) != 1:
            raise scene_error(
                "initial.temperature.profile",
                "conductive",
                "needs exactly one pair of opposite fixed-temperature walls "
                "(bottom/top or left/right)",
            )
        return usable[0]

    # -- TOML
    def to_dict(self) -> dict[str, Any]:
        return scene_to_dict(self)

    def to_toml(self) -> str:
        return dumps_toml(scene_to_dict(self))
