"""Reading and saving scenes: TOML text and files, --set overrides, the built-in scenes.

A scene is declared once (TOML or Python) and read by the MPS core and by all
Eulerian references, so a comparison can never pair different physics. The
TOML keys are a public interface (../shared/DESIGN.md section 3). Nothing in a
scene file is ever evaluated as code.

Callers get scenes from here: besides the readers this module re-exports Scene and
InitialTemperature (from mps.scene_model: the frozen Scene and its parts) and
SceneError and INSULATED (from mps.scene_schema: the allowed values and validate()).
The initial temperature profiles are in mps.scene_initial, the TOML writer in
mps.scene_writer.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from mps.atomic_files import atomic_write_text
from mps.scene_model import CompositionRegion, InitialTemperature, Perturbation, Scene, Wall
from mps.scene_schema import (
    INSULATED,
    PROFILE_KEYS,
    REGION_KEYS,
    WALL_NAMES,
    SceneError,
    finite_number,
    scene_error,
)

__all__ = [
    "INSULATED",
    "InitialTemperature",
    "Scene",
    "SceneError",
    "apply_overrides",
    "builtin_scene_names",
    "builtin_scene_text",
    "load_scene",
    "loads_scene",
    "save_scene",
    "scene_from_dict",
]

TOP_KEYS = {"name", "description", "domain", "physics", "walls", "initial", "composition", "time"}


def _check_keys(table: Mapping[str, Any], allowed: set[str], where: str) -> None:
    if not isinstance(table, Mapping):
        raise scene_error(where or "scene", table, "must be a table")
    for key in table:
        if key not in allowed:
            full = f"{where}.{key}" if where else key
            raise scene_error(
                full, table[key], f"unknown key; allowed here: {', '.join(sorted(allowed))}"
            )


def _pair(key: str, value: Any, kind: type = float) -> tuple:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise scene_error(key, value, "must be a list of two numbers")
    if kind is int:
        for v in value:
            if isinstance(v, bool) or not isinstance(v, int):
                raise scene_error(key, value, "must be a list of two integers")
        return (int(value[0]), int(value[1]))
    return (finite_number(key, value[0]), finite_number(key, value[1]))


def scene_from_dict(data: Mapping[str, Any]) -> Scene:
    """Build a Scene from a TOML-shaped mapping, with defaults and validation."""
    _check_keys(data, TOP_KEYS, "")
    name = data.get("name", "scene")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise scene_error("description", description, "must be a string")

    domain = data.get("domain", {})
    _check_keys(domain, {"Lx", "Ly"}, "domain")
    physics = data.get("physics", {})
    _check_keys(physics, {"Ra", "Pr"}, "physics")
    for k in ("Ra", "Pr"):
        if k not in physics:
            raise scene_error(f"physics.{k}", None, "is required")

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
                raise scene_error(f"walls.{w}.temperature", temperature, 'a number or "insulated"')
        else:
            temperature = finite_number(f"walls.{w}.temperature", temperature)
        walls.append((w, Wall(velocity=velocity, temperature=temperature)))

    initial = data.get("initial", {})
    _check_keys(initial, {"temperature", "perturbation"}, "initial")
    it_table = dict(initial.get("temperature", {"profile": "uniform"}))
    profile = it_table.pop("profile", "uniform")
    if profile not in PROFILE_KEYS:
        raise scene_error(
            "initial.temperature.profile", profile, f"allowed: {', '.join(PROFILE_KEYS)}"
        )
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
            value = finite_number(key, value)
        params.append((k, value))
    initial_temperature = InitialTemperature(profile=profile, params=tuple(params))

    perturbation = None
    if "perturbation" in initial:
        pt = initial["perturbation"]
        _check_keys(pt, {"amplitude", "seed", "mode"}, "initial.perturbation")
        mode = pt.get("mode")
        perturbation = Perturbation(
            amplitude=finite_number("initial.perturbation.amplitude", pt.get("amplitude", 0.0)),
            seed=pt.get("seed", 0),
            mode=None if mode is None else _pair("initial.perturbation.mode", mode, int),
        )

    regions = []
    comp = data.get("composition", [])
    if not isinstance(comp, list):
        raise scene_error("composition", comp, "must be an array of tables [[composition]]")
    for k, entry in enumerate(comp):
        _check_keys(entry, {"region", "buoyancy_ratio"}, f"composition[{k}]")
        region = entry.get("region", {})
        _check_keys(region, set(REGION_KEYS), f"composition[{k}].region")
        if "buoyancy_ratio" not in entry:
            raise scene_error(f"composition[{k}].buoyancy_ratio", None, "is required")
        regions.append(
            CompositionRegion(
                **{b: finite_number(f"composition[{k}].region.{b}", v) for b, v in region.items()},
                buoyancy_ratio=finite_number(
                    f"composition[{k}].buoyancy_ratio", entry["buoyancy_ratio"]
                ),
            )
        )

    time = data.get("time", {})
    _check_keys(time, {"end", "outputs", "diagnostics_interval"}, "time")
    if "end" not in time:
        raise scene_error("time.end", None, "is required")
    outputs = time.get("outputs", [])
    if not isinstance(outputs, list):
        raise scene_error("time.outputs", outputs, "must be a list of times")
    end = finite_number("time.end", time["end"])
    return Scene(
        name=name,
        description=description,
        Lx=finite_number("domain.Lx", domain.get("Lx", 1.0)),
        Ly=finite_number("domain.Ly", domain.get("Ly", 1.0)),
        Ra=finite_number("physics.Ra", physics["Ra"]),
        Pr=finite_number("physics.Pr", physics["Pr"]),
        walls=tuple(walls),
        initial_temperature=initial_temperature,
        perturbation=perturbation,
        composition=tuple(regions),
        end_time=end,
        output_times=tuple(finite_number("time.outputs", t) for t in outputs),
        diagnostics_interval=finite_number(
            "time.diagnostics_interval", time.get("diagnostics_interval", end / 500.0)
        ),
    )


def _parse_override(text: str) -> tuple[list[str], Any]:
    if "=" not in text:
        raise scene_error("--set", text, "must look like dotted.key=value, e.g. physics.Ra=1e4")
    path, raw = text.split("=", 1)
    keys = path.strip().split(".")
    if not all(keys):
        raise scene_error("--set", text, "the key must be a dotted path such as physics.Ra")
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
                    raise scene_error("--set", text, f"no entry {k} in this list") from None
            node = node.setdefault(k, {})
            if not isinstance(node, (dict, list)):
                raise scene_error("--set", text, f"{k} is not a table")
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
        raise scene_error(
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
        raise scene_error(
            "scene",
            text_name,
            f"no such file, and not a built-in scene ({', '.join(builtin_scene_names())})",
        )
    return loads_scene(path.read_text(), overrides)


def save_scene(scene: Scene, path: str | Path) -> None:
    atomic_write_text(Path(path), scene.to_toml())
