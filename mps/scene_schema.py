"""What a valid scene is: the wall, profile and key names, SceneError, and validate().

Every error names the key, the value and what is allowed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from mps.scene_model import Scene

WALL_NAMES = ("left", "right", "bottom", "top")
VELOCITY_CONDITIONS = ("no-slip", "free-slip")
INSULATED = "insulated"

# Allowed keys of each profile, with their defaults. A default of None means
# "required" (hot_blob's geometry has the seed's values as defaults instead).
PROFILE_KEYS: dict[str, dict[str, Any]] = {
    "uniform": {"value": 0.0},
    "linear": {"value": 0.0, "gradient": (0.0, 0.0)},
    "conductive": {},
    "sin_sin": {"amplitude": 1.0, "modes": (1, 1)},
    "hot_blob": {"value": 1.0, "center": (0.5, 0.3), "r_inner": 0.17, "r_outer": 0.23},
}
CALLABLE_PROFILE = "callable"
# Keys of a composition region: the box bounds, and the cosine interface on its top
# (y_max + amplitude cos(2 pi x / wavelength)) with its smoothing half-width.
REGION_BOUNDS = ("x_min", "x_max", "y_min", "y_max")
REGION_INTERFACE = ("amplitude", "wavelength", "smoothing")
REGION_KEYS = REGION_BOUNDS + REGION_INTERFACE
# A flat, sharp top unless told otherwise (the writer leaves defaults out, so a scene that
# uses none of the interface keys keeps its TOML text).
REGION_DEFAULTS = {"amplitude": 0.0, "wavelength": None, "smoothing": 0.0}


class SceneError(ValueError):
    """A scene value is invalid. The message names the key, the value and what is allowed."""


def scene_error(key: str, value: Any, allowed: str) -> SceneError:
    return SceneError(f"{key} = {value!r}: {allowed}")


def finite_number(
    key: str, value: Any, error: Callable[[str, Any, str], Exception] = scene_error
) -> float:
    """`value` as a float if it is a finite number (a bool is not); else the exception
    `error(key, value, what is allowed)` (a SceneError unless, as for the MPS options,
    another is given)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise error(key, value, "must be a number")
    value = float(value)
    if not math.isfinite(value):
        raise error(key, value, "must be finite")
    return value


def validate(scene: Scene) -> None:
    """Raise SceneError naming the first invalid value."""
    if not isinstance(scene.name, str) or not scene.name:
        raise scene_error("name", scene.name, "must be a non-empty string")
    for key in ("Lx", "Ly"):
        if finite_number(f"domain.{key}", getattr(scene, key)) <= 0.0:
            raise scene_error(f"domain.{key}", getattr(scene, key), "must be > 0 (an empty domain)")
    if finite_number("physics.Ra", scene.Ra) < 0.0:
        raise scene_error("physics.Ra", scene.Ra, "must be >= 0 (0 is pure conduction)")
    if finite_number("physics.Pr", scene.Pr) <= 0.0:
        raise scene_error("physics.Pr", scene.Pr, "must be > 0")
    names = tuple(name for name, _ in scene.walls)
    if sorted(names) != sorted(WALL_NAMES):
        raise scene_error("walls", names, f"must name each of {', '.join(WALL_NAMES)} once")
    for name, wall in scene.walls:
        if wall.velocity not in VELOCITY_CONDITIONS:
            raise scene_error(
                f"walls.{name}.velocity", wall.velocity, "allowed: no-slip, free-slip"
            )
        if wall.temperature != INSULATED:
            finite_number(f"walls.{name}.temperature", wall.temperature)
    _validate_initial(scene)
    if scene.perturbation is not None:
        pert = scene.perturbation
        finite_number("initial.perturbation.amplitude", pert.amplitude)
        if isinstance(pert.seed, bool) or not isinstance(pert.seed, int) or pert.seed < 0:
            raise scene_error("initial.perturbation.seed", pert.seed, "must be an integer >= 0")
        if pert.mode is not None:
            _check_modes("initial.perturbation.mode", pert.mode, allow_zero=True)
    ratios = set()
    for k, region in enumerate(scene.composition):
        key = f"composition[{k}]"
        bounds = {}
        for b in REGION_BOUNDS:
            value = getattr(region, b)
            if value is not None:
                bounds[b] = finite_number(f"{key}.region.{b}", value)
        lo_x, hi_x = bounds.get("x_min", 0.0), bounds.get("x_max", scene.Lx)
        lo_y, hi_y = bounds.get("y_min", 0.0), bounds.get("y_max", scene.Ly)
        if (
            not (lo_x < hi_x and lo_y < hi_y)
            or hi_x <= 0.0
            or lo_x >= scene.Lx
            or (hi_y <= 0.0 or lo_y >= scene.Ly)
        ):
            raise scene_error(
                f"{key}.region",
                bounds,
                f"must cover part of the domain [0, {scene.Lx}] x [0, {scene.Ly}]",
            )
        _validate_interface(scene, key, region, lo_y)
        ratios.add(finite_number(f"{key}.buoyancy_ratio", region.buoyancy_ratio))
    if len(ratios) > 1:
        raise scene_error(
            "composition.buoyancy_ratio",
            sorted(ratios),
            "all composition regions must share one buoyancy ratio (C is a single 0/1 flag)",
        )
    end = finite_number("time.end", scene.end_time)
    if end <= 0.0:
        raise scene_error("time.end", scene.end_time, "must be > 0")
    previous = -math.inf
    for t in scene.output_times:
        t = finite_number("time.outputs", t)
        if t < 0.0 or t > end:
            raise scene_error(
                "time.outputs", t, f"every output time must lie in [0, time.end = {end}]"
            )
        if t <= previous:
            raise scene_error("time.outputs", scene.output_times, "must be strictly increasing")
        previous = t
    if finite_number("time.diagnostics_interval", scene.diagnostics_interval) <= 0.0:
        raise scene_error("time.diagnostics_interval", scene.diagnostics_interval, "must be > 0")


def _validate_interface(scene: Scene, key: str, region: Any, lo_y: float) -> None:
    """The cosine interface on a region's top: inside the box, thinner than the layer."""
    amplitude = finite_number(f"{key}.region.amplitude", region.amplitude)
    smoothing = finite_number(f"{key}.region.smoothing", region.smoothing)
    if region.wavelength is not None:
        if finite_number(f"{key}.region.wavelength", region.wavelength) <= 0.0:
            raise scene_error(f"{key}.region.wavelength", region.wavelength, "must be > 0")
    if smoothing < 0.0:
        raise scene_error(f"{key}.region.smoothing", smoothing, "must be >= 0 (0: sharp)")
    if amplitude == 0.0 and smoothing == 0.0:
        return
    if region.y_max is None:
        raise scene_error(
            f"{key}.region.y_max",
            None,
            "is required with an amplitude or smoothing (the interface's mean height)",
        )
    if amplitude != 0.0 and region.wavelength is None:
        raise scene_error(f"{key}.region.wavelength", None, "is required with an amplitude")
    thickness = region.y_max - lo_y
    if abs(amplitude) >= thickness:
        raise scene_error(
            f"{key}.region.amplitude",
            amplitude,
            f"|amplitude| must be < the layer thickness y_max - y_min = {thickness:g}",
        )
    if region.y_max + abs(amplitude) >= scene.Ly:
        raise scene_error(
            f"{key}.region.y_max",
            region.y_max,
            f"the interface y_max + |amplitude| = {region.y_max + abs(amplitude):g} must lie "
            f"below the top of the box (Ly = {scene.Ly:g})",
        )


def _check_modes(key: str, modes: Any, allow_zero: bool = False) -> None:
    ok = (
        isinstance(modes, tuple)
        and len(modes) == 2
        and all(isinstance(m, int) and not isinstance(m, bool) for m in modes)
        and all(m >= (0 if allow_zero else 1) for m in modes)
    )
    if not ok:
        least = 0 if allow_zero else 1
        raise scene_error(key, modes, f"must be two integers >= {least}, e.g. [1, 1]")


def _validate_initial(scene: Scene) -> None:
    it = scene.initial_temperature
    key = "initial.temperature"
    if it.profile == CALLABLE_PROFILE:
        if not callable(it.function):
            raise scene_error(f"{key}.function", it.function, "must be callable f(x, y) -> T")
        return
    if it.profile not in PROFILE_KEYS:
        raise scene_error(f"{key}.profile", it.profile, f"allowed: {', '.join(PROFILE_KEYS)}")
    allowed = PROFILE_KEYS[it.profile]
    params = dict(it.params)
    for name, value in params.items():
        if name not in allowed:
            raise scene_error(
                f"{key}.{name}",
                value,
                f"unknown key for profile {it.profile!r}; allowed: {', '.join(allowed) or 'none'}",
            )
    missing = set(allowed) - set(params)
    if missing:
        raise scene_error(f"{key}", sorted(missing), "missing keys (loaders fill defaults)")
    for name, value in params.items():
        if name in ("value", "amplitude", "r_inner", "r_outer"):
            finite_number(f"{key}.{name}", value)
        elif name in ("gradient", "center"):
            if not (isinstance(value, tuple) and len(value) == 2):
                raise scene_error(f"{key}.{name}", value, "must be two numbers, e.g. [0.5, 0.3]")
            for v in value:
                finite_number(f"{key}.{name}", v)
        elif name == "modes":
            _check_modes(f"{key}.modes", value)
    if it.profile == "hot_blob":
        if not 0.0 <= params["r_inner"] < params["r_outer"]:
            raise scene_error(
                f"{key}.r_inner",
                params["r_inner"],
                f"must satisfy 0 <= r_inner < r_outer = {params['r_outer']}",
            )
    if it.profile == "conductive":
        scene.conductive_walls()
