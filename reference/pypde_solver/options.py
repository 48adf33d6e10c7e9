"""The options of the py-pde reference: defaults, allowed values, and their check."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

SOLVER_NAME = "pypde"
SCHEMES = ("euler", "runge-kutta")
WALL_VORTICITY = ("thom", "thom-first-order")

OPTION_DEFAULTS: dict[str, Any] = {
    "scheme": "euler",
    "dt": None,
    "dt_safety": 0.9,
    "wall_vorticity": "thom",
    "backend": "numpy",
}


class PypdeOptionError(ValueError):
    """An option of the py-pde reference is unknown or has a bad value."""


def check_options(options: Mapping[str, Any] | None) -> dict[str, Any]:
    """Defaults filled in; an unknown key or bad value raises PypdeOptionError by name."""
    merged = dict(OPTION_DEFAULTS)
    for key, value in (options or {}).items():
        if key not in OPTION_DEFAULTS:
            raise PypdeOptionError(
                f"pypde option {key!r} = {value!r}: unknown; allowed: {', '.join(OPTION_DEFAULTS)}"
            )
        merged[key] = value
    if merged["scheme"] not in SCHEMES:
        raise PypdeOptionError(
            f"pypde option scheme = {merged['scheme']!r}: allowed: {', '.join(SCHEMES)}"
        )
    if merged["wall_vorticity"] not in WALL_VORTICITY:
        raise PypdeOptionError(
            f"pypde option wall_vorticity = {merged['wall_vorticity']!r}: "
            f"allowed: {', '.join(WALL_VORTICITY)}"
        )
    if merged["backend"] not in ("numba", "numpy"):
        raise PypdeOptionError(
            f"pypde option backend = {merged['backend']!r}: allowed: numba, numpy"
        )
    dt = merged["dt"]
    if dt is not None and (
        isinstance(dt, bool) or not isinstance(dt, (int, float)) or not 0.0 < dt < math.inf
    ):
        raise PypdeOptionError(f"pypde option dt = {dt!r}: must be a number > 0 (or None: auto)")
    safety = merged["dt_safety"]
    if isinstance(safety, bool) or not isinstance(safety, (int, float)) or not 0.0 < safety <= 1.0:
        raise PypdeOptionError(f"pypde option dt_safety = {safety!r}: must lie in (0, 1]")
    return merged
