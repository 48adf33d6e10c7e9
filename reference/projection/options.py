"""The options of the projection solver: defaults, allowed values, and their check."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

SOLVER_NAME = "projection"
# Advection by Adams-Bashforth of this order; diffusion and buoyancy by Crank-Nicolson.
ADAMS_BASHFORTH_ORDER = {"ab2cn": 2, "ab3cn": 3}
SCHEMES = tuple(ADAMS_BASHFORTH_ORDER)
DEFAULT_OPTIONS: dict[str, Any] = {
    # Courant number of the advective step limit. On hot_blob (T error at t = 0.005
    # against an 800 x 800 run at cfl 0.5, 2026-12-14) 0.6 takes 518 steps at 200
    # and 951 at 400 (0.5: 739 and 1188) with errors 1.290e-4 and 2.630e-5 (0.5:
    # 1.327e-4, 2.666e-5; 0.7: 1.290e-4, 2.660e-5; 0.9: 1.290e-4, 2.691e-5). AB2
    # amplifies undamped centred-advection modes (by up to 2.7 % a step at 0.5,
    # 6.8 % at 0.6); diffusion damps them, so much larger values need care.
    "cfl": 0.6,
    "scheme": "ab2cn",  # AB2 advection + Crank-Nicolson diffusion, incremental projection
    "dt_max": None,  # optional cap on dt (needed only when nothing moves, e.g. Ra = 0)
    "dt_growth": 1.1,  # largest ratio of consecutive steps (keeps variable-step AB2 stable)
    "solve": "tridiagonal",  # implicit solves: one-axis transform + Thomas, or both axes
}
SOLVE_METHODS = ("tridiagonal", "transform")


class ProjectionOptionError(ValueError):
    """An option of the projection solver has a bad value."""


def check_options(options: Mapping[str, Any] | None) -> dict[str, Any]:
    """Defaults filled in; every key and value checked, errors name the option."""
    merged = dict(DEFAULT_OPTIONS)
    for key, value in (options or {}).items():
        if key not in DEFAULT_OPTIONS:
            raise ProjectionOptionError(
                f"projection option {key!r} = {value!r}: unknown; allowed: "
                f"{', '.join(DEFAULT_OPTIONS)}"
            )
        merged[key] = value
    cfl = merged["cfl"]
    if isinstance(cfl, bool) or not isinstance(cfl, (int, float)) or not 0.0 < cfl <= 1.0:
        raise ProjectionOptionError(f"projection option cfl = {cfl!r}: must be a number in (0, 1]")
    merged["cfl"] = float(cfl)
    if merged["scheme"] not in SCHEMES:
        raise ProjectionOptionError(
            f"projection option scheme = {merged['scheme']!r}: allowed: {', '.join(SCHEMES)}"
        )
    if merged["solve"] not in SOLVE_METHODS:
        raise ProjectionOptionError(
            f"projection option solve = {merged['solve']!r}: allowed: {', '.join(SOLVE_METHODS)}"
        )
    dt_max = merged["dt_max"]
    if dt_max is not None:
        if isinstance(dt_max, bool) or not isinstance(dt_max, (int, float)) or not dt_max > 0:
            raise ProjectionOptionError(
                f"projection option dt_max = {dt_max!r}: must be a number > 0 (or None)"
            )
        merged["dt_max"] = float(dt_max)
    growth = merged["dt_growth"]
    if isinstance(growth, bool) or not isinstance(growth, (int, float)) or not 1.0 <= growth <= 2:
        raise ProjectionOptionError(
            f"projection option dt_growth = {growth!r}: must be a number in [1, 2]"
        )
    merged["dt_growth"] = float(growth)
    return merged
