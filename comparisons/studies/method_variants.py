"""The MPS method variants the studies run: named changes from the seed's MPS options.

Each single variant changes one option of mps/options.py (PPE source, gradient, Laplacian,
shifting); a combination changes several. Variants the options module does not accept yet
are reported with its error text and not run (`available_variants`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from mps.options import MPSOptions, OptionsError
from mps.presets import preset_options

DEFAULT_NAME = "seed default"


@dataclass(frozen=True)
class MethodVariant:
    """A named change of MPS options from the seed's defaults ({} is the seed's method)."""

    name: str
    changes: dict[str, Any] = field(default_factory=dict)

    @property
    def changes_text(self) -> str:
        """The changes as "key = value, ..." for the report."""
        return ", ".join(f"{k} = {v}" for k, v in self.changes.items())

    @property
    def groups(self) -> tuple[str, ...]:
        """The options it changes (a combination changes several)."""
        return tuple(sorted(self.changes))


SEED = MethodVariant(DEFAULT_NAME, {})
# One change each from the seed's options, by the option values mps/options.py defines.
SINGLE_VARIANTS = (
    MethodVariant("ppe hs", {"ppe_source": "hs"}),
    MethodVariant("ppe hs-ecs", {"ppe_source": "hs-ecs"}),
    MethodVariant("ppe mixed", {"ppe_source": "mixed"}),
    MethodVariant("gradient corrected", {"gradient": "corrected"}),
    MethodVariant("gradient lsmps", {"gradient": "lsmps"}),
    MethodVariant("laplacian lsmps", {"laplacian": "lsmps"}),
    MethodVariant("shifting fickian", {"shifting": "fickian"}),
    MethodVariant("buoyancy horizontal-anomaly", {"buoyancy": "horizontal-anomaly"}),
)
# Combinations that the stepper's own measurements singled out (tests/verification/
# test_mps_variants.py, 2026-12-14): the corrected gradient, which blows up alone, runs
# with shifting and then gave the lowest lattice error and the right sign of onset; HS
# with shifting is the velocity-source counterpart. Run in every set beside the
# automatically picked combination.
COMBINED_VARIANTS = (
    MethodVariant(
        "gradient corrected + shifting fickian", {"gradient": "corrected", "shifting": "fickian"}
    ),
    MethodVariant("ppe hs + shifting fickian", {"ppe_source": "hs", "shifting": "fickian"}),
)
# The best preset (mps.presets "best", its evidence in its docstring) by its option values:
# the method the convergence, heavy-layer and composition studies run beside the seed's.
BEST = MethodVariant("best", preset_options("best"))
# The best preset for the Stokes limit (mps.presets "stokes"): the composition study's third
# MPS method, where the best preset's walls slip.
STOKES = MethodVariant("stokes", preset_options("stokes"))


def unavailable_reason(changes: dict[str, Any]) -> str | None:
    """None if MPSOptions accepts `changes`, else its error text (the option is not built yet)."""
    try:
        MPSOptions.from_dict(changes)
    except OptionsError as exc:
        return str(exc)
    return None


def available_variants(
    candidates: tuple[MethodVariant, ...] = SINGLE_VARIANTS,
) -> tuple[list[MethodVariant], dict[str, str]]:
    """The candidates the options module accepts, and the others with its error text."""
    ok, missing = [], {}
    for v in candidates:
        reason = unavailable_reason(v.changes)
        if reason is None:
            ok.append(v)
        else:
            missing[v.name] = reason
    return ok, missing


def variants_named(names: tuple[str, ...] | None = None) -> list[MethodVariant]:
    """The available single variants (all, or those named), for other studies' variant rows."""
    ok, _ = available_variants()
    return [v for v in ok if names is None or v.name in names]
