"""Run files: self-describing NetCDF for particle runs and grid runs.

One module writes and reads both layouts (../shared/DESIGN.md section 7):
- particle run: dims ``time``, ``particle``; ``x, y, u, v, p, T`` (``C`` only
  with composition); ``kind(particle)`` 0 fluid, 1 wall, 2 dummy.
- grid run: dims ``time, y, x`` (cell centres), the same field names.
- both: diagnostics on ``t_diag``; attributes carry the scene (TOML), the
  method options (JSON), the solver, the code version, library versions and
  wall time per phase. Writes are atomic: a temporary file, then a rename.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

# atomic_write_text is part of this module's interface: callers write tables and records with it.
from mps.atomic_files import atomic_replace, atomic_write_text  # noqa: F401
from mps.provenance import provenance_attrs
from mps.scene import Scene, loads_scene

KIND_FLUID, KIND_WALL, KIND_DUMMY = 0, 1, 2
FIELD_UNITS = "nondimensional"
FIELD_LONG_NAMES = {
    "x": "x position",
    "y": "y position",
    "u": "x velocity (units kappa/L)",
    "v": "y velocity (units kappa/L)",
    "p": "pressure",
    "T": "temperature",
    "C": "heavy-fluid indicator (1 heavy, 0 light)",
}
DIAGNOSTIC_NAMES = (
    "kinetic_energy",
    "vrms",
    "max_speed",
    "mean_u_over_vrms",
    "mean_v_over_vrms",
    "nusselt_left",
    "nusselt_right",
    "nusselt_bottom",
    "nusselt_top",
    "heat_content",
    "dt",
    "density_deviation_max",
    "density_deviation_rms",
    "divergence_rms",
    "ppe_iterations",
    "ppe_residual",
)


class RunFileError(ValueError):
    """A run file is missing or does not have the expected layout."""


def _diagnostics_vars(t_diag: np.ndarray, diagnostics: Mapping[str, np.ndarray]) -> dict:
    out = {}
    for name, values in diagnostics.items():
        values = np.asarray(values)
        if values.shape != t_diag.shape:
            raise ValueError(f"diagnostic {name}: shape {values.shape} != t_diag {t_diag.shape}")
        out[name] = xr.Variable(("t_diag",), values, {"units": FIELD_UNITS})
    return out


def _common_attrs(
    scene: Scene,
    solver: str,
    options: Mapping[str, Any],
    timings: Mapping[str, float] | None,
    extra: Mapping[str, Any] | None,
) -> dict[str, Any]:
    attrs: dict[str, Any] = {
        "title": f"{scene.name} computed by {solver}",
        "solver": solver,
        "scene_name": scene.name,
        "scene": scene.to_toml(),
        "options": json.dumps(dict(options), sort_keys=True, default=json_default),
        "units": "nondimensional: length L, time L^2/kappa, velocity kappa/L",
        "Conventions": "CF-1.8",
    }
    attrs.update(provenance_attrs(solver))
    for phase, seconds in (timings or {}).items():
        attrs[f"wall_time_{phase}"] = float(seconds)
    for key, value in (extra or {}).items():
        attrs[key] = value if isinstance(value, (str, int, float)) else json.dumps(value)
    return attrs


def json_default(value: Any) -> Any:
    """`json.dumps`'s `default` for what run options and failure records hold beside plain
    JSON: numpy scalars and arrays, tuples and paths; a TypeError naming anything else."""
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, (tuple, np.ndarray)):
        return list(value)
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{value!r} of type {type(value).__name__} is not JSON-serialisable")


def _field_vars(dims: tuple[str, ...], fields: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """The run's fields as variables over (time, *dims)."""
    return {
        name: xr.Variable(
            ("time", *dims),
            np.asarray(values),
            {"units": FIELD_UNITS, "long_name": FIELD_LONG_NAMES.get(name, name)},
        )
        for name, values in fields.items()
    }


def _run_dataset(
    layout: str,
    data_vars: dict[str, Any],
    times: np.ndarray,
    space: dict[str, Any],
    t_diag: np.ndarray,
    diagnostics: Mapping[str, np.ndarray],
    attrs: dict[str, Any],
) -> xr.Dataset:
    """What every run file has around its fields: the diagnostics over t_diag, the output
    times, the coordinates in `space` (a grid's x and y), the attributes and the layout."""
    times = np.asarray(times, dtype=np.float64)
    t_diag = np.asarray(t_diag, dtype=np.float64)
    data_vars.update(_diagnostics_vars(t_diag, diagnostics))
    ds = xr.Dataset(
        data_vars,
        coords={
            "time": ("time", times, {"units": FIELD_UNITS, "long_name": "time (L^2/kappa)"}),
            **space,
            "t_diag": ("t_diag", t_diag, {"units": FIELD_UNITS}),
        },
        attrs=attrs,
    )
    ds.attrs["layout"] = layout
    return ds


def particle_dataset(
    *,
    scene: Scene,
    solver: str,
    options: Mapping[str, Any],
    times: np.ndarray,
    fields: Mapping[str, np.ndarray],
    kind: np.ndarray,
    t_diag: np.ndarray,
    diagnostics: Mapping[str, np.ndarray],
    timings: Mapping[str, float] | None = None,
    extra_attrs: Mapping[str, Any] | None = None,
) -> xr.Dataset:
    """Assemble a particle run. ``fields[name]`` has shape (time, particle)."""
    data_vars = _field_vars(("particle",), fields)
    data_vars["kind"] = xr.Variable(
        ("particle",),
        np.asarray(kind, dtype=np.int8),
        {
            "flag_values": np.array([KIND_FLUID, KIND_WALL, KIND_DUMMY], dtype=np.int8),
            "flag_meanings": "fluid wall dummy",
            "long_name": "particle kind",
        },
    )
    attrs = _common_attrs(scene, solver, options, timings, extra_attrs)
    return _run_dataset("particles", data_vars, times, {}, t_diag, diagnostics, attrs)


def grid_dataset(
    *,
    scene: Scene,
    solver: str,
    options: Mapping[str, Any],
    times: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    fields: Mapping[str, np.ndarray],
    t_diag: np.ndarray,
    diagnostics: Mapping[str, np.ndarray],
    timings: Mapping[str, float] | None = None,
    extra_attrs: Mapping[str, Any] | None = None,
) -> xr.Dataset:
    """Assemble a grid run. ``fields[name]`` has shape (time, y, x) at cell centres."""
    space = {
        "x": ("x", np.asarray(x, dtype=np.float64), {"units": FIELD_UNITS}),
        "y": ("y", np.asarray(y, dtype=np.float64), {"units": FIELD_UNITS}),
    }
    attrs = _common_attrs(scene, solver, options, timings, extra_attrs)
    return _run_dataset(
        "grid", _field_vars(("y", "x"), fields), times, space, t_diag, diagnostics, attrs
    )


def write_run(ds: xr.Dataset, path: str | Path) -> Path:
    """Write a run file atomically: an interrupted write keeps any earlier file intact."""
    path = Path(path)
    encoding = {
        name: {"zlib": True, "complevel": 1}
        for name, var in ds.data_vars.items()
        if var.dtype.kind == "f" and var.size > 1000
    }
    atomic_replace(
        path, lambda tmp: ds.to_netcdf(tmp, engine="netcdf4", format="NETCDF4", encoding=encoding)
    )
    return path


def read_run(path: str | Path) -> xr.Dataset:
    """Read a run file fully into memory (the file is closed on return)."""
    path = Path(path)
    if not path.exists():
        raise RunFileError(f"run file {str(path)!r} does not exist")
    try:
        with xr.open_dataset(path, engine="netcdf4") as ds:
            loaded = ds.load()
    except OSError as exc:
        raise RunFileError(f"run file {str(path)!r} cannot be read as NetCDF: {exc}") from None
    if loaded.attrs.get("layout") not in ("particles", "grid"):
        raise RunFileError(f"run file {str(path)!r} is not an mpsbench run (no 'layout' attribute)")
    return loaded


def scene_of(ds: xr.Dataset) -> Scene:
    """The scene a run file was computed for."""
    return loads_scene(ds.attrs["scene"])


def options_of(ds: xr.Dataset) -> dict[str, Any]:
    return json.loads(ds.attrs.get("options", "{}"))
