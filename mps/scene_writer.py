"""Writing a scene as TOML: its TOML-shaped dict and a minimal TOML writer."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from mps.scene_schema import CALLABLE_PROFILE, REGION_DEFAULTS, REGION_KEYS, SceneError

if TYPE_CHECKING:
    from mps.scene_model import Scene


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
                    for b in REGION_KEYS
                    if getattr(r, b) is not None and getattr(r, b) != REGION_DEFAULTS.get(b)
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
