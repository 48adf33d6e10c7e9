"""Which terms a scene needs: read `scene.needs()` once, run only those.

The stepper reads these flags once and never runs a disabled part (no C
array without composition, no energy equation when T cannot change, no
momentum or pressure solve when no body force can drive flow: a fluid that
starts at rest with no buoyancy stays at rest exactly). The Scheme is the one
source of truth of what a step runs: the stepper branches on its fields (the
methods: viscosity, diffusion, ppe_source, gradient, laplacian, shifting), never
on the options, and `active_terms` is derived from the same fields; the options
supply only the parameters (Courant number, tolerances, coefficients).
"""

from __future__ import annotations

from dataclasses import dataclass

from mps.options import MPSOptions
from mps.scene import Scene


@dataclass(frozen=True)
class Scheme:
    energy: bool  # the temperature diffusion step
    composition: bool  # a C array exists
    thermal_buoyancy: bool  # Pr Ra T
    compositional_buoyancy: bool  # - Pr Ra B C
    flow: bool  # viscosity, provisional move, pressure solve, correction
    viscosity: str  # implicit | explicit
    diffusion: str  # implicit | explicit
    ppe_source: str
    gradient: str  # pressure gradient: min-reference | corrected | lsmps
    laplacian: str  # viscosity: one of mps.options.LAPLACIANS
    heat_laplacian: str  # heat diffusion: one of mps.options.LAPLACIANS
    shifting: str  # none | fickian
    Ra: float
    Pr: float
    buoyancy_ratio: float

    @property
    def buoyancy(self) -> bool:
        return self.thermal_buoyancy or self.compositional_buoyancy

    @property
    def shifts(self) -> bool:
        """Whether the step ends with a particle shift (only moving particles shift)."""
        return self.flow and self.shifting == "fickian"

    @property
    def active_terms(self) -> tuple[str, ...]:
        """Names of the terms the stepper runs, in step order.

        An operator other than the seed's is appended as "@name" (viscosity:implicit@lsmps,
        pressure:hs@corrected), so the seed's method keeps the names it always had.
        """
        lap = "" if self.laplacian == "standard" else f"@{self.laplacian}"
        grad = "" if self.gradient == "min-reference" else f"@{self.gradient}"
        terms = []
        if self.flow:
            terms.append(f"viscosity:{self.viscosity}{lap}")
            if self.thermal_buoyancy:
                terms.append("buoyancy:thermal")
            if self.compositional_buoyancy:
                terms.append("buoyancy:compositional")
            terms.append(f"pressure:{self.ppe_source}{grad}")
        if self.energy:
            heat = "" if self.heat_laplacian == "standard" else f"@{self.heat_laplacian}"
            terms.append(f"diffusion:{self.diffusion}{heat}")
        if self.shifts:
            terms.append(f"shifting:{self.shifting}")
        return tuple(terms)


def scheme_for(scene: Scene, options: MPSOptions) -> Scheme:
    needs = scene.needs()
    compositional = needs.composition and scene.Ra > 0.0 and scene.buoyancy_ratio != 0.0
    return Scheme(
        energy=needs.temperature,
        composition=needs.composition,
        thermal_buoyancy=needs.thermal_buoyancy,
        compositional_buoyancy=compositional,
        flow=needs.thermal_buoyancy or compositional,
        viscosity=options.viscosity,
        diffusion=options.diffusion,
        ppe_source=options.ppe_source,
        gradient=options.gradient,
        laplacian=options.laplacian,
        heat_laplacian=options.resolved_heat_laplacian,
        shifting=options.shifting,
        Ra=scene.Ra,
        Pr=scene.Pr,
        buoyancy_ratio=scene.buoyancy_ratio,
    )
