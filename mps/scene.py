"""The scene: the physics of one convection problem, shared by every solver.

A scene is declared once (TOML or Python) and read by the MPS core and by all
Eulerian references, so a comparison can never pair different physics. The
TOML keys are a public interface (../shared/DESIGN.md section 3). Nothing in a
scene file is ever evaluated as code.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from mps.atomic_files import atomic_write_text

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


class SceneError(ValueError):
    """A scene value is invalid. The message names the key, the value and what is allowed."""


def _err(key: str, value: Any, allowed: str) -> SceneError:
    return SceneError(f"{key} = {value!r}: {allowed}")


# --------------------------------------------------------------------------- parts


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
    """Heavy fluid (C = 1) in the box x_min <= x <= x_max, y_min <= y <= y_max."""

    x_min: float | None = None
    x_max: float | None = None
    y_min: float | None = None
    y_max: float | None = None
    buoyancy_ratio: float = 0.0

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        inside = np.ones(np.broadcast(x, y).shape, dtype=bool)
        if self.x_min is not None:
            inside &= x >= self.x_min
        if self.x_max is not None:
            inside &= x <= self.x_max
        if self.y_min is not None:
            inside &= y >= self.y_min
        if self.y_max is not None:
            inside &= y <= self.y_max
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
        T = _profile_values(self, x, y)
        if self.perturbation is not None and self.perturbation.amplitude != 0.0:
            T = T + _perturbation_values(self, x, y)
        return np.asarray(T, dtype=np.float64)

    def initial_C(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Heavy-fluid indicator (1.0 inside any composition region, else 0.0)."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        C = np.zeros(np.broadcast(x, y).shape)
        for region in self.composition:
            C[region.contains(x, y)] = 1.0
        return C

    def conductive_walls(self) -> tuple[str, str]:
        """The two opposite fixed-temperature walls the conductive profile spans."""
        walls = dict(self.walls)
        pairs = [("bottom", "top"), ("left", "right")]
        usable = [p for p in pairs if all(walls[w].fixed_temperature for w in p)]
        if len(usable) != 1:
            raise _err(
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


def _profile_values(scene: Scene, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    it = scene.initial_temperature
    shape = np.broadcast(x, y).shape
    if it.profile == CALLABLE_PROFILE:
        assert it.function is not None
        return np.broadcast_to(np.asarray(it.function(x, y), dtype=np.float64), shape).copy()
    p = dict(it.params)
    if it.profile == "uniform":
        return np.full(shape, float(p["value"]))
    if it.profile == "linear":
        gx, gy = p["gradient"]
        return p["value"] + gx * x + gy * y
    if it.profile == "sin_sin":
        m, n = p["modes"]
        return p["amplitude"] * np.sin(m * np.pi * x / scene.Lx) * np.sin(n * np.pi * y / scene.Ly)
    if it.profile == "hot_blob":
        # Seed eq. (4): 1 inside r_inner, a cosine ramp to 0 at r_outer.
        cx, cy = p["center"]
        r_in, r_out = p["r_inner"], p["r_outer"]
        r = np.hypot(x - cx, y - cy)
        ramp = 0.5 * (np.cos((r - r_in) * np.pi / (r_out - r_in)) + 1.0)
        return p["value"] * np.where(r < r_in, 1.0, np.where(r < r_out, ramp, 0.0))
    if it.profile == "conductive":
        lo, hi = scene.conductive_walls()
        t_lo = float(scene.wall(lo).temperature)
        t_hi = float(scene.wall(hi).temperature)
        s = y / scene.Ly if lo == "bottom" else x / scene.Lx
        return t_lo + (t_hi - t_lo) * s
    raise AssertionError(it.profile)  # validate() rejects unknown profiles


def _perturbation_values(scene: Scene, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    pert = scene.perturbation
    assert pert is not None
    sx, sy = np.pi * x / scene.Lx, np.pi * y / scene.Ly
    if pert.mode is not None:
        m, n = pert.mode
        return pert.amplitude * np.cos(m * sx) * np.sin(n * sy)
    rng = np.random.default_rng(pert.seed)
    coeffs = rng.uniform(-1.0, 1.0, size=(4, 4))
    noise = np.zeros(np.broadcast(x, y).shape)
    for m in range(4):
        for n in range(4):
            noise += coeffs[m, n] * np.sin((m + 1) * sx) * np.sin((n + 1) * sy)
    # Normalise by the sum of |coefficients| so |noise| <= amplitude everywhere.
    return pert.amplitude * noise / np.abs(coeffs).sum()


# --------------------------------------------------------------------------- validation


def _finite(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _err(key, value, "must be a number")
    value = float(value)
    if not math.isfinite(value):
        raise _err(key, value, "must be finite")
    return value


def validate(scene: Scene) -> None:
    """Raise SceneError naming the first invalid value."""
    if not isinstance(scene.name, str) or not scene.name:
        raise _err("name", scene.name, "must be a non-empty string")
    for key in ("Lx", "Ly"):
        if _finite(f"domain.{key}", getattr(scene, key)) <= 0.0:
            raise _err(f"domain.{key}", getattr(scene, key), "must be > 0 (an empty domain)")
    if _finite("physics.Ra", scene.Ra) < 0.0:
        raise _err("physics.Ra", scene.Ra, "must be >= 0 (0 is pure conduction)")
    if _finite("physics.Pr", scene.Pr) <= 0.0:
        raise _err("physics.Pr", scene.Pr, "must be > 0")
    names = tuple(name for name, _ in scene.walls)
    if sorted(names) != sorted(WALL_NAMES):
        raise _err("walls", names, f"must name each of {', '.join(WALL_NAMES)} once")
    for name, wall in scene.walls:
        if wall.velocity not in VELOCITY_CONDITIONS:
            raise _err(f"walls.{name}.velocity", wall.velocity, "allowed: no-slip, free-slip")
        if wall.temperature != INSULATED:
            _finite(f"walls.{name}.temperature", wall.temperature)
    _validate_initial(scene)
    if scene.perturbation is not None:
        pert = scene.perturbation
        _finite("initial.perturbation.amplitude", pert.amplitude)
        if isinstance(pert.seed, bool) or not isinstance(pert.seed, int) or pert.seed < 0:
            raise _err("initial.perturbation.seed", pert.seed, "must be an integer >= 0")
        if pert.mode is not None:
            _check_modes("initial.perturbation.mode", pert.mode, allow_zero=True)
    ratios = set()
    for k, region in enumerate(scene.composition):
        key = f"composition[{k}]"
        bounds = {}
        for b in ("x_min", "x_max", "y_min", "y_max"):
            value = getattr(region, b)
            if value is not None:
                bounds[b] = _finite(f"{key}.region.{b}", value)
        lo_x, hi_x = bounds.get("x_min", 0.0), bounds.get("x_max", scene.Lx)
        lo_y, hi_y = bounds.get("y_min", 0.0), bounds.get("y_max", scene.Ly)
        if (
            not (lo_x < hi_x and lo_y < hi_y)
            or hi_x <= 0.0
            or lo_x >= scene.Lx
            or (hi_y <= 0.0 or lo_y >= scene.Ly)
        ):
            raise _err(
                f"{key}.region",
                bounds,
                f"must cover part of the domain [0, {scene.Lx}] x [0, {scene.Ly}]",
            )
        ratios.add(_finite(f"{key}.buoyancy_ratio", region.buoyancy_ratio))
    if len(ratios) > 1:
        raise _err(
            "composition.buoyancy_ratio",
            sorted(ratios),
            "all composition regions must share one buoyancy ratio (C is a single 0/1 flag)",
        )
    end = _finite("time.end", scene.end_time)
    if end <= 0.0:
        raise _err("time.end", scene.end_time, "must be > 0")
    previous = -math.inf
    for t in scene.output_times:
        t = _finite("time.outputs", t)
        if t < 0.0 or t > end:
            raise _err("time.outputs", t, f"every output time must lie in [0, time.end = {end}]")
        if t <= previous:
            raise _err("time.outputs", scene.output_times, "must be strictly increasing")
        previous = t
    if _finite("time.diagnostics_interval", scene.diagnostics_interval) <= 0.0:
        raise _err("time.diagnostics_interval", scene.diagnostics_interval, "must be > 0")


def _check_modes(key: str, modes: Any, allow_zero: bool = False) -> None:
    ok = (
        isinstance(modes, tuple)
        and len(modes) == 2
        and all(isinstance(m, int) and not isinstance(m, bool) for m in modes)
        and all(m >= (0 if allow_zero else 1) for m in modes)
    )
    if not ok:
        least = 0 if allow_zero else 1
        raise _err(key, modes, f"must be two integers >= {least}, e.g. [1, 1]")


def _validate_initial(scene: Scene) -> None:
    it = scene.initial_temperature
    key = "initial.temperature"
    if it.profile == CALLABLE_PROFILE:
        if not callable(it.function):
            raise _err(f"{key}.function", it.function, "must be callable f(x, y) -> T")
        return
    if it.profile not in PROFILE_KEYS:
        raise _err(f"{key}.profile", it.profile, f"allowed: {', '.join(PROFILE_KEYS)}")
    allowed = PROFILE_KEYS[it.profile]
    params = dict(it.params)
    for name, value in params.items():
        if name not in allowed:
            raise _err(
                f"{key}.{name}",
                value,
                f"unknown key for profile {it.profile!r}; allowed: {', '.join(allowed) or 'none'}",
            )
    missing = set(allowed) - set(params)
    if missing:
        raise _err(f"{key}", sorted(missing), "missing keys (loaders fill defaults)")
    for name, value in params.items():
        if name in ("value", "amplitude", "r_inner", "r_outer"):
            _finite(f"{key}.{name}", value)
        elif name in ("gradient", "center"):
            if not (isinstance(value, tuple) and len(value) == 2):
                raise _err(f"{key}.{name}", value, "must be two numbers, e.g. [0.5, 0.3]")
            for v in value:
                _finite(f"{key}.{name}", v)
        elif name == "modes":
            _check_modes(f"{key}.modes", value)
    if it.profile == "hot_blob":
        if not 0.0 <= params["r_inner"] < params["r_outer"]:
            raise _err(
                f"{key}.r_inner",
                params["r_inner"],
                f"must satisfy 0 <= r_inner < r_outer = {params['r_outer']}",
            )
    if it.profile == "conductive":
        scene.conductive_walls()


# --------------------------------------------------------------------------- TOML


TOP_KEYS = {"name", "description", "domain", "physics", "walls", "initial", "composition", "time"}


def _check_keys(table: Mapping[str, Any], allowed: set[str], where: str) -> None:
    if not isinstance(table, Mapping):
        raise _err(where or "scene", table, "must be a table")
    for key in table:
        if key not in allowed:
            full = f"{where}.{key}" if where else key
            raise _err(full, table[key], f"unknown key; allowed here: {', '.join(sorted(allowed))}")


def _pair(key: str, value: Any, kind: type = float) -> tuple:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise _err(key, value, "must be a list of two numbers")
    if kind is int:
        for v in value:
            if isinstance(v, bool) or not isinstance(v, int):
                raise _err(key, value, "must be a list of two integers")
        return (int(value[0]), int(value[1]))
    return (_finite(key, value[0]), _finite(key, value[1]))


def scene_from_dict(data: Mapping[str, Any]) -> Scene:
    """Build a Scene from a TOML-shaped mapping, with defaults and validation."""
    _check_keys(data, TOP_KEYS, "")
    name = data.get("name", "scene")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise _err("description", description, "must be a string")

    domain = data.get("domain", {})
    _check_keys(domain, {"Lx", "Ly"}, "domain")
    physics = data.get("physics", {})
    _check_keys(physics, {"Ra", "Pr"}, "physics")
    for k in ("Ra", "Pr"):
        if k not in physics:
            raise _err(f"physics.{k}", None, "is required")

    walls_table = data.get("walls", {})
    _check_keys(walls_table, set(WALL_NAMES), "walls")
    walls = []
    for w in WALL_NAMES:
        table = walls_table.get(w, {})
        _check_keys(table, {"velocity", "temperature"}, f"walls.{w}")
        velocity = table.get("velocity", "no-slip")
        temperature = table.get("temperature", INSULATED)
        if isinstance(temperature, str):
            if temperature != INSULATED:
                raise _err(f"walls.{w}.temperature", temperature, 'a number or "insulated"')
        else:
            temperature = _finite(f"walls.{w}.temperature", temperature)
        walls.append((w, Wall(velocity=velocity, temperature=temperature)))

    initial = data.get("initial", {})
    _check_keys(initial, {"temperature", "perturbation"}, "initial")
    it_table = dict(initial.get("temperature", {"profile": "uniform"}))
    profile = it_table.pop("profile", "uniform")
    if profile not in PROFILE_KEYS:
        raise _err("initial.temperature.profile", profile, f"allowed: {', '.join(PROFILE_KEYS)}")
    allowed = PROFILE_KEYS[profile]
    _check_keys(it_table, set(allowed), "initial.temperature")
    params = []
    for k, default in allowed.items():
        value = it_table.get(k, default)
        key = f"initial.temperature.{k}"
        if k == "modes":
            value = _pair(key, value, int)
        elif isinstance(default, tuple):
            value = _pair(key, value)
        else:
            value = _finite(key, value)
        params.append((k, value))
    initial_temperature = InitialTemperature(profile=profile, params=tuple(params))

    perturbation = None
    if "perturbation" in initial:
        pt = initial["perturbation"]
        _check_keys(pt, {"amplitude", "seed", "mode"}, "initial.perturbation")
        mode = pt.get("mode")
        perturbation = Perturbation(
            amplitude=_finite("initial.perturbation.amplitude", pt.get("amplitude", 0.0)),
            seed=pt.get("seed", 0),
            mode=None if mode is None else _pair("initial.perturbation.mode", mode, int),
        )

    regions = []
    comp = data.get("composition", [])
    if not isinstance(comp, list):
        raise _err("composition", comp, "must be an array of tables [[composition]]")
    for k, entry in enumerate(comp):
        _check_keys(entry, {"region", "buoyancy_ratio"}, f"composition[{k}]")
        region = entry.get("region", {})
        _check_keys(region, {"x_min", "x_max", "y_min", "y_max"}, f"composition[{k}].region")
        if "buoyancy_ratio" not in entry:
            raise _err(f"composition[{k}].buoyancy_ratio", None, "is required")
        regions.append(
            CompositionRegion(
                **{b: _finite(f"composition[{k}].region.{b}", v) for b, v in region.items()},
                buoyancy_ratio=_finite(f"composition[{k}].buoyancy_ratio", entry["buoyancy_ratio"]),
            )
        )

    time = data.get("time", {})
    _check_keys(time, {"end", "outputs", "diagnostics_interval"}, "time")
    if "end" not in time:
        raise _err("time.end", None, "is required")
    outputs = time.get("outputs", [])
    if not isinstance(outputs, list):
        raise _err("time.outputs", outputs, "must be a list of times")
    end = _finite("time.end", time["end"])
    return Scene(
        name=name,
        description=description,
        Lx=_finite("domain.Lx", domain.get("Lx", 1.0)),
        Ly=_finite("domain.Ly", domain.get("Ly", 1.0)),
        Ra=_finite("physics.Ra", physics["Ra"]),
        Pr=_finite("physics.Pr", physics["Pr"]),
        walls=tuple(walls),
        initial_temperature=initial_temperature,
        perturbation=perturbation,
        composition=tuple(regions),
        end_time=end,
        output_times=tuple(_finite("time.outputs", t) for t in outputs),
        diagnostics_interval=_finite(
            "time.diagnostics_interval", time.get("diagnostics_interval", end / 500.0)
        ),
    )


def scene_to_dict(scene: Scene) -> dict[str, Any]:
    it = scene.initial_temperature
    if it.profile == CALLABLE_PROFILE:
        raise SceneError(
            "initial.temperature.profile = 'callable': a Python callable cannot be written to "
            "TOML; use a named profile to save this scene"
        )
    data: dict[str, Any] = {"name": scene.name}
    if scene.description:
        data["description"] = scene.description
    data["domain"] = {"Lx": scene.Lx, "Ly": scene.Ly}
    data["physics"] = {"Ra": scene.Ra, "Pr": scene.Pr}
    data["walls"] = {
        name: {"velocity": w.velocity, "temperature": w.temperature} for name, w in scene.walls
    }
    initial: dict[str, Any] = {"temperature": {"profile": it.profile, **dict(it.params)}}
    if scene.perturbation is not None:
        pt: dict[str, Any] = {
            "amplitude": scene.perturbation.amplitude,
            "seed": scene.perturbation.seed,
        }
        if scene.perturbation.mode is not None:
            pt["mode"] = scene.perturbation.mode
        initial["perturbation"] = pt
    data["initial"] = initial
    if scene.composition:
        data["composition"] = [
            {
                "region": {
                    b: getattr(r, b)
                    for b in ("x_min", "x_max", "y_min", "y_max")
                    if getattr(r, b) is not None
                },
                "buoyancy_ratio": r.buoyancy_ratio,
            }
            for r in scene.composition
        ]
    data["time"] = {
        "end": scene.end_time,
        "outputs": list(scene.output_times),
        "diagnostics_interval": scene.diagnostics_interval,
    }
    return data


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isinf(value) or math.isnan(value):
            raise SceneError(f"cannot write non-finite number {value} to TOML")
        return repr(value)  # repr round-trips float64 exactly
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
        return f'"{escaped}"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise SceneError(f"cannot write {value!r} to TOML")


def dumps_toml(data: Mapping[str, Any]) -> str:
    """A minimal TOML writer for the scene and options layouts (tables, arrays of tables)."""
    lines: list[str] = []

    def emit_table(prefix: str, table: Mapping[str, Any]) -> None:
        scalars = {
            k: v
            for k, v in table.items()
            if not isinstance(v, Mapping)
            and not (isinstance(v, list) and v and isinstance(v[0], Mapping))
        }
        if prefix and scalars:  # a table holding only sub-tables needs no header
            lines.append("")
            lines.append(f"[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{k} = {_toml_value(v)}")
        for k, v in table.items():
            full = f"{prefix}.{k}" if prefix else k
            if isinstance(v, Mapping):
                emit_table(full, v)
            elif isinstance(v, list) and v and isinstance(v[0], Mapping):
                for item in v:
                    lines.append("")
                    lines.append(f"[[{full}]]")
                    for ik, iv in item.items():
                        lines.append(f"{ik} = {_toml_value(iv)}")

    emit_table("", data)
    return "\n".join(lines).lstrip("\n") + "\n"


def _parse_override(text: str) -> tuple[list[str], Any]:
    if "=" not in text:
        raise _err("--set", text, "must look like dotted.key=value, e.g. physics.Ra=1e4")
    path, raw = text.split("=", 1)
    keys = path.strip().split(".")
    if not all(keys):
        raise _err("--set", text, "the key must be a dotted path such as physics.Ra")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word is taken as a string, never evaluated
    return keys, value


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply `dotted.key=value` overrides to a TOML-shaped dict (a deep copy)."""
    import copy

    data = copy.deepcopy(data)
    for text in overrides:
        keys, value = _parse_override(text)
        node = data
        for k in keys[:-1]:
            if isinstance(node, list):
                try:
                    node = node[int(k)]
                    continue
                except (ValueError, IndexError):
                    raise _err("--set", text, f"no entry {k} in this list") from None
            node = node.setdefault(k, {})
            if not isinstance(node, (dict, list)):
                raise _err("--set", text, f"{k} is not a table")
        node[keys[-1]] = value
    return data


def loads_scene(text: str, overrides: list[str] | None = None) -> Scene:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"not valid TOML: {exc}") from None
    return scene_from_dict(apply_overrides(data, overrides or []))


def builtin_scene_names() -> list[str]:
    folder = resources.files("mps") / "scenes"
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def builtin_scene_text(name: str) -> str:
    if name not in builtin_scene_names():
        raise _err(
            "scene", name, f"not a built-in scene; built-in: {', '.join(builtin_scene_names())}"
        )
    return (resources.files("mps") / "scenes" / f"{name}.toml").read_text()


def load_scene(name_or_path: str | Path, overrides: list[str] | None = None) -> Scene:
    """A built-in scene by name, or a TOML file by path; `overrides` are `key=value` strings."""
    text_name = str(name_or_path)
    if text_name in builtin_scene_names():
        return loads_scene(builtin_scene_text(text_name), overrides)
    path = Path(name_or_path)
    if not path.exists():
        raise _err(
            "scene",
            text_name,
            f"no such file, and not a built-in scene ({', '.join(builtin_scene_names())})",
        )
    return loads_scene(path.read_text(), overrides)


def save_scene(scene: Scene, path: str | Path) -> None:
    atomic_write_text(Path(path), scene.to_toml())
