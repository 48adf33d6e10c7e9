"""The options of the FiPy reference: defaults, allowed values, and their check."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from reference.fipy_solver.composition import COMPOSITION_TERMS

SOLVER_NAME = "fipy"
DEFAULT_OPTIONS: dict[str, Any] = {
    "cfl": 0.5,
    "dt_max": None,
    # Names FiPy's convection term for C (composition.COMPOSITION_TERMS).
    "composition_limiter": "van_leer",
}


class FipyOptionError(ValueError):
    """An option of the FiPy reference is unknown or out of range."""


def resolve_options(options: Mapping[str, Any] | None) -> dict[str, Any]:
    """Defaults merged with `options`; unknown keys and bad values raise FipyOptionError."""
    merged = dict(DEFAULT_OPTIONS)
    for key, value in (options or {}).items():
        if key not in DEFAULT_OPTIONS:
            raise FipyOptionError(
                f"fipy option {key!r} = {value!r}: unknown; allowed: {', '.join(DEFAULT_OPTIONS)}"
            )
        merged[key] = value
    cfl = merged["cfl"]
    if isinstance(cfl, bool) or not isinstance(cfl, (int, float)) or not 0.0 < cfl <= 1.0:
        raise FipyOptionError(f"fipy option cfl = {cfl!r}: must be a number in (0, 1]")
    merged["cfl"] = float(cfl)
    dt_max = merged["dt_max"]
    if dt_max is not None:
        if isinstance(dt_max, bool) or not isinstance(dt_max, (int, float)) or not dt_max > 0.0:
            raise FipyOptionError(f"fipy option dt_max = {dt_max!r}: must be a number > 0 or None")
        merged["dt_max"] = float(dt_max)
    if merged["composition_limiter"] not in COMPOSITION_TERMS:
        terms = COMPOSITION_TERMS.items()
        allowed = ", ".join(f"{name} (fipy.{term})" for name, (term, _) in terms)
        raise FipyOptionError(
            f"fipy option composition_limiter = {merged['composition_limiter']!r}: "
            f"allowed: {allowed}"
        )
    return merged
