"""Method options of the MPS core: everything that is not physics.

Options live beside the scene (../shared/DESIGN.md section 4). The keys are
the options-TOML keys, the CLI flag names (with - for _) and the names
recorded in run files. Every check runs on construction, so a bad value is an
`OptionsError` naming the option, the value and what is allowed before any
work starts. Checks that need the scene (does the particle count fill the
domain, does an arrangement file fit) are in `mps.arrangements.resolve`.
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mps.presets import method_name, preset_options
from mps.scene_schema import finite_number

ARRANGEMENTS = ("lattice", "hex", "jitter", "relaxed")
# How viscosity and heat diffusion advance in time (mps.diffusion.diffuse): "implicit", backward
# Euler (the seed's: first order, and L-stable, so a stiff mode dt nu / l0^2 >> 1 is damped);
# "crank-nicolson", theta = 1/2 (second order; a stiff mode is kept at amplification -1, so
# not for the Stokes limit); "explicit", forward Euler within DIFFUSION_NUMBER.
DIFFUSION_METHODS = ("implicit", "crank-nicolson", "explicit")
# The new value's share of the Laplacian in each implicit method.
IMPLICIT_WEIGHTS = {"implicit": 1.0, "crank-nicolson": 0.5}
LINEAR_SOLVERS = ("cg-amg", "cg-ilu", "direct")
DEFAULT_PARTICLES = 2500
# gamma and alpha of the "mixed" source: Tanaka & Masunaga's own range (gamma 0.01-0.05, no
# compressibility). Measured 2026-12-14 with the ghosts at rest and the matched pressure
# matrix (mps.stepper): gamma 0.03, alpha 0 holds hydrostatic rest (max speed 12.5 / 11.8 at
# N = 400 / 1600; the seed's method 21.1 / 16.3) and runs hot_blob N = 2500 (RMS T error
# 0.0456 lattice). The pair chosen before those fixes, gamma 0.9, alpha 1.0 (the only one of a
# 26-pair sweep that then finished hot_blob), is better on hot_blob (0.0402) but loses a
# particle at hydrostatic rest (step 14 at N = 400): a default must pass the rest test.
MIXED_WEIGHT_DEFAULT = 0.03
COMPRESSIBILITY_DEFAULT = 0.0
# A of the Fickian shift: hot_blob N = 2500 with the corrected gradient ran to t = 0.005 with
# A = 1, 2 and 4 and blew up with 6 (2026-12-14); 2 is the middle of that range and Lind et
# al.'s (2012) value.
SHIFTING_COEFFICIENT_DEFAULT = 2.0

# PPE sources by name: name -> one-line description. `mps.stepper` maps each
# name to the function that builds the right-hand side; add a source there and here.
PPE_SOURCES: dict[str, str] = {
    "density": "-(gamma/dt^2) (n* - n0)/n0, the seed's number-density deviation "
    "(Koshizuka & Oka 1996), gamma = ppe_relaxation",
    "hs": "-(1/(n0 dt)) Dn/Dt with u*, the higher-order source (Khayyer & Gotoh 2009)",
    "hs-ecs": "hs plus the error-compensating term with dynamic coefficients "
    "(Khayyer & Gotoh 2011)",
    "mixed": "(1 - gamma)/dt div u* - (gamma/dt^2) (n - n0)/n0 with the quasi-compressible "
    "diagonal alpha/(l0^2 dt^2) (Tanaka & Masunaga 2010), gamma = ppe_mixed_weight, "
    "alpha = ppe_compressibility",
}
# Pressure-gradient operators: min-reference (the seed's p-hat form), corrected (the
# corrective matrix, Khayyer & Gotoh 2011 / Duan et al. 2018), lsmps (Tamai & Koshizuka 2014).
GRADIENTS = ("min-reference", "corrected", "lsmps")
# Laplacian of viscosity and heat diffusion (the pressure matrix stays the standard one).
# "corrected": the standard one less the term it gives a linear field on displaced particles
# (mps.kernels.consistent.linear_corrected_laplacian); "normalised": the standard one with
# each pair's own second moment in place of the lattice's lambda n0, which is off by about
# +0.9 % on shifted particles at every N (mps.kernels.consistent.locally_normalised_laplacian);
# "corrected-normalised": "corrected" with each row's own second moment, exact for linear
# fields and for |r|^2; "lsmps": exact for quadratics.
LAPLACIANS = ("standard", "corrected", "normalised", "corrected-normalised", "lsmps")
SAME_LAPLACIAN = "same"  # heat_laplacian: the viscous one (option laplacian)
SHIFTINGS = ("none", "fickian")  # particle shifting after the correction (Lind et al. 2012)
# How buoyancy enters the momentum equation (mps.buoyancy): the seed's full Pr Ra (T - B C);
# "wall-reference", Pr Ra (T - T_w - B C) with T_w the mean of the fixed wall temperatures (the
# usual Boussinesq reference: a uniform force, so the same flow with a smaller hydrostatic load
# on the pressure); or its horizontal anomaly (less its horizontal mean at each height, a pure
# pressure term).
BUOYANCY_FORMS = ("full", "wall-reference", "horizontal-anomaly")
# The fluid's mean velocity over a step (mps.stepper Stepper.remove_mean_motion). In a box with
# impermeable walls the exact flow has int u dV = oint x (u . n) dS - int x div u dV = 0, so
# the fluid's centroid does not move. MPS's difference-form pressure gradient does not sum to
# the walls' force (sum_i grad p_i != 0), and its per-step net force drives the centroid in an
# oscillation: on benard (best preset, N = 625, t = 0.1-0.15) the pressure correction carries
# the step's change of <v> with correlation 0.999 (viscous solve 0.06, buoyancy 0.06,
# shifting -0.10). "free", the seed's: the step's mean is kept; "zero": each step removes the
# fluid's mean velocity and its mean advection (the least-squares projection onto the
# constraint, a uniform correction; the shift's mean displacement stays, since the shift
# re-samples the fields where it moves a particle and carries no fluid).
MEAN_VELOCITIES = ("free", "zero")
# How a step moves the fluid particles (mps.stepper Stepper.step). "end-of-step", the seed's
# (Koshizuka & Oka 1996): r^{n+1} = r^n + dt u^{n+1} with the corrected velocity (symplectic
# Euler), which for a parcel accelerating from rest at a runs ahead by a t dt / 2: a first-order
# error in time (hot_blob's heat rises too fast, by an amount linear in the Courant number).
# "trapezoidal": r^{n+1} = r^n + dt (u^n + u^{n+1}) / 2, exact for a constant acceleration. The
# pressure equation still sees r* = r^n + dt u* and the correction moves by -dt^2 grad p; the
# half step dt (u^n - u^{n+1}) / 2 follows the correction, and the density source meets what
# it changes in the next step.
POSITION_UPDATES = ("end-of-step", "trapezoidal")
# How the density source's relaxation gamma follows the time step (mps.ppe_sources.rhs_density),
# name -> the power k of gamma x min(1, dt / dt_ref)^k, dt_ref the step at
# RELAXATION_REFERENCE_COURANT. per-step (k = 0), the seed's: each step removes gamma of the
# deviation whatever dt is, so the pressure per unit deviation, gamma / dt^2, grows as 1/dt^2
# and the correction velocity grad q / dt as 1/dt. per-time (k = 1): the deviation relaxes at
# a rate per unit time. fixed-stiffness (k = 2): the pressure per unit deviation is that of the
# reference step whatever dt is, so a shorter step resolves the same pressure response.
RELAXATION_SCALINGS = {"per-step": 0, "per-time": 1, "fixed-stiffness": 2}
# The Courant number at which "per-time" gives the seed's gamma: the seed's own 0.2.
RELAXATION_REFERENCE_COURANT = 0.2
# The linear solves that have their own tolerance option (<solve>_tolerance, default
# `tolerance`): the pressure equation and the implicit viscosity and heat-diffusion steps.
SOLVES = ("ppe", "viscosity", "diffusion")
PRECONDITIONERS = ("jacobi", "amg")  # of the implicit viscous solve


class OptionsError(ValueError):
    """An MPS option is invalid. The message names the option, the value and what is allowed."""


def _err(key: str, value: Any, allowed: str) -> OptionsError:
    return OptionsError(f"MPS option {key} = {value!r}: {allowed}")


def _number(key: str, value: Any) -> float:
    return finite_number(key, value, _err)


def _integer(key: str, value: Any, least: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        raise _err(key, value, f"must be an integer >= {least}")
    return value


def _choice(key: str, value: Any, allowed: tuple[str, ...] | list[str]) -> str:
    if value not in allowed:
        raise _err(key, value, f"allowed: {', '.join(allowed)}")
    return value


@dataclass(frozen=True)
class MPSOptions:
    """MPS method options. Lengths (r_e) are in units of the spacing l0."""

    particles: int | None = None  # fluid particle count N; default 2500 when spacing is unset
    spacing: float | None = None  # l0 directly
    arrangement: str = "lattice"  # lattice | hex | jitter | relaxed | path to a run file
    jitter_amplitude: float = 0.1  # fraction of l0, uniform in [-a, a] per coordinate
    arrangement_seed: int = 0
    re_laplacian: float = 4.0
    re_gradient: float = 2.1
    ppe_source: str = "density"
    # Fraction of the number-density deviation the pressure removes per step (MPS-Basic's
    # relaxation coefficient 0.2). Measured on hot_blob, N = 2500, lattice: 1.0 and 0.5
    # blow up within 40 and 150 steps (growing even-odd pressure oscillation); 0.2 runs.
    ppe_relaxation: float = 0.2
    ppe_relaxation_scaling: str = "per-step"  # RELAXATION_SCALINGS
    # gamma and alpha of the "mixed" source (Tanaka & Masunaga 2010). alpha is nondimensional:
    # the pressure matrix gains alpha / l0^2 on its diagonal (q = dt^2 p units), i.e.
    # alpha = (l0 / (c dt))^2 for an artificial sound speed c. Defaults: see above.
    ppe_mixed_weight: float = MIXED_WEIGHT_DEFAULT
    ppe_compressibility: float = COMPRESSIBILITY_DEFAULT
    # beta of the pressure splitting (mps.stepper): the provisional step feels -beta grad p^n
    # and the pressure equation's solution q / dt^2 is added to beta p^n. 0: non-incremental,
    # the seed's; 1: incremental (Goda 1979). Measured: the "stokes" preset (mps.presets).
    pressure_increment: float = 0.0
    gradient: str = "min-reference"
    laplacian: str = "standard"
    # The heat-diffusion Laplacian: "same" follows `laplacian`. The standard Laplacian is not
    # exact for a linear field on displaced particles, so it gives the conductive state a
    # spurious source: on the lattice displaced by e times the free-slip onset mode's flow,
    # +5.96 e / +10.3 e on the mode at N = 900 / 3,600 against its own diffusion -19.7 e
    # (tests/verification/test_mps_operators.py), and the best preset's mode grows below
    # onset (tests/verification/test_onset.py). "corrected" and "lsmps" are exact for linear
    # fields and bring that mode within 5 % of linear theory at N = 3,600; not in the best
    # preset, since with Fickian shifting "corrected" raises hot_blob's error at N = 10,000
    # and 40,000 (0.00263 / 0.00217 against 0.00200 / 0.00189, t = 0.005, measured
    # 2026-12-18) and "lsmps" settles benard at N = 2,500 into two cells.
    heat_laplacian: str = "same"
    shifting: str = "none"
    # A of Lind et al. (2012): D = A l0 |u_i| dt.
    shifting_coefficient: float = SHIFTING_COEFFICIENT_DEFAULT
    buoyancy: str = "full"
    mean_velocity: str = "free"  # MEAN_VELOCITIES
    position_update: str = "end-of-step"  # POSITION_UPDATES
    viscosity: str = "implicit"
    # The implicit viscous solve's preconditioner: "jacobi" (its diagonal) or "amg" (a reused
    # smoothed-aggregation V-cycle whose iterations do not grow with resolution or dt Pr /
    # l0^2; mps.viscous_amg; the standard Laplacian only).
    viscosity_preconditioner: str = "jacobi"
    diffusion: str = "implicit"
    courant: float = 0.2
    linear_solver: str = "cg-amg"
    tolerance: float = 1.0e-8  # relative residual of every linear solve not set below
    ppe_tolerance: float | None = None  # the pressure solve's (None: tolerance)
    viscosity_tolerance: float | None = None  # the implicit viscosity solves' (None: tolerance)
    diffusion_tolerance: float | None = None  # the implicit diffusion solve's (None: tolerance)
    checkpoint_every: int = 0  # steps; 0 = off
    max_steps: int | None = None  # stop early (smoke tests)

    def __post_init__(self) -> None:
        if self.particles is not None and self.spacing is not None:
            raise _err(
                "particles",
                self.particles,
                f"give either particles or spacing, not both (spacing = {self.spacing!r})",
            )
        if self.particles is not None:
            _integer("particles", self.particles, 4)
        if self.spacing is not None and _number("spacing", self.spacing) <= 0.0:
            raise _err("spacing", self.spacing, "must be > 0")
        if not isinstance(self.arrangement, (str, Path)) or not str(self.arrangement):
            raise _err(
                "arrangement",
                self.arrangement,
                f"allowed: {', '.join(ARRANGEMENTS)} or the path of a particle run file",
            )
        if isinstance(self.arrangement, Path):
            object.__setattr__(self, "arrangement", str(self.arrangement))
        a = _number("jitter_amplitude", self.jitter_amplitude)
        if not 0.0 <= a < 0.5:
            raise _err(
                "jitter_amplitude", a, "must be in [0, 0.5) (a fraction of l0; 0.5 reaches walls)"
            )
        _integer("arrangement_seed", self.arrangement_seed, 0)
        for key in ("re_laplacian", "re_gradient"):
            re = _number(key, getattr(self, key))
            if re < 1.0:
                raise _err(
                    key, re, "must be >= 1.0 (in units of l0; below l0 a lattice has no neighbours)"
                )
            if re > 8.0:
                raise _err(key, re, "must be <= 8.0 (in units of l0)")
        if self.re_gradient > self.re_laplacian:
            raise _err(
                "re_gradient",
                self.re_gradient,
                f"must be <= re_laplacian = {self.re_laplacian} (one search at the larger radius)",
            )
        _choice("ppe_source", self.ppe_source, list(PPE_SOURCES))
        relax = _number("ppe_relaxation", self.ppe_relaxation)
        if not 0.0 < relax <= 1.0:
            raise _err("ppe_relaxation", relax, "must be in (0, 1]")
        _choice("ppe_relaxation_scaling", self.ppe_relaxation_scaling, list(RELAXATION_SCALINGS))
        weight = _number("ppe_mixed_weight", self.ppe_mixed_weight)
        if not 0.0 <= weight <= 1.0:
            raise _err("ppe_mixed_weight", weight, "must be in [0, 1]")
        if _number("ppe_compressibility", self.ppe_compressibility) < 0.0:
            raise _err("ppe_compressibility", self.ppe_compressibility, "must be >= 0")
        beta = _number("pressure_increment", self.pressure_increment)
        if not 0.0 <= beta <= 1.0:
            raise _err(
                "pressure_increment",
                beta,
                "must be in [0, 1] (0: non-incremental splitting, 1: incremental)",
            )
        _choice("gradient", self.gradient, GRADIENTS)
        _choice("laplacian", self.laplacian, LAPLACIANS)
        _choice("heat_laplacian", self.heat_laplacian, (SAME_LAPLACIAN, *LAPLACIANS))
        _choice("shifting", self.shifting, SHIFTINGS)
        if _number("shifting_coefficient", self.shifting_coefficient) <= 0.0:
            raise _err("shifting_coefficient", self.shifting_coefficient, "must be > 0")
        _choice("buoyancy", self.buoyancy, BUOYANCY_FORMS)
        _choice("mean_velocity", self.mean_velocity, MEAN_VELOCITIES)
        _choice("position_update", self.position_update, POSITION_UPDATES)
        _choice("viscosity", self.viscosity, DIFFUSION_METHODS)
        _choice("viscosity_preconditioner", self.viscosity_preconditioner, PRECONDITIONERS)
        if self.viscosity_preconditioner == "amg" and self.laplacian != "standard":
            raise _err(
                "viscosity_preconditioner",
                self.viscosity_preconditioner,
                f"needs laplacian = standard (got {self.laplacian!r}): its hierarchy is built "
                "on the standard Laplacian's nearer pairs; use jacobi",
            )
        _choice("diffusion", self.diffusion, DIFFUSION_METHODS)
        c = _number("courant", self.courant)
        if not 0.0 < c <= 1.0:
            raise _err("courant", c, "must be in (0, 1]")
        _choice("linear_solver", self.linear_solver, LINEAR_SOLVERS)
        for key in ("tolerance", *(f"{solve}_tolerance" for solve in SOLVES)):
            tol = getattr(self, key)
            if tol is None and key != "tolerance":
                continue
            if not 0.0 < _number(key, tol) < 1.0:
                raise _err(key, tol, "must be in (0, 1) (a relative residual)")
        _integer("checkpoint_every", self.checkpoint_every, 0)
        if self.max_steps is not None:
            _integer("max_steps", self.max_steps, 1)

    # -- derived
    @property
    def particle_count(self) -> int | None:
        """The requested fluid particle count (2500 if neither particles nor spacing is set)."""
        if self.particles is None and self.spacing is None:
            return DEFAULT_PARTICLES
        return self.particles

    @property
    def resolved_heat_laplacian(self) -> str:
        """The heat-diffusion Laplacian (`heat_laplacian`, or `laplacian` if "same")."""
        return self.laplacian if self.heat_laplacian == SAME_LAPLACIAN else self.heat_laplacian

    def solve_tolerance(self, solve: str) -> float:
        """The relative residual of linear solve `solve` (one of SOLVES)."""
        own = getattr(self, f"{solve}_tolerance")
        return self.tolerance if own is None else own

    @property
    def arrangement_is_file(self) -> bool:
        return self.arrangement not in ARRANGEMENTS

    # -- conversion
    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> MPSOptions:
        """Options from keys and values; a "method" key names a preset (mps.presets) whose
        values the other keys given override."""
        data = dict(data)
        allowed = [f.name for f in dataclasses.fields(cls)]
        for key, value in data.items():
            if key not in allowed and key != "method":
                raise _err(key, value, f"unknown option; allowed: method, {', '.join(allowed)}")
        if "method" in data:
            try:
                data = {**preset_options(data.pop("method")), **data}
            except ValueError as exc:
                raise OptionsError(str(exc)) from None
        return cls(**data)

    @classmethod
    def from_toml(cls, path: str | Path) -> MPSOptions:
        return cls.from_dict(read_options_toml(path))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @property
    def method(self) -> str:
        """The preset these options match, with what they change ("seed", "best with ...")."""
        return method_name(self.to_dict(), dataclasses.asdict(MPSOptions()))

    def replace(self, **changes: Any) -> MPSOptions:
        return dataclasses.replace(self, **changes)


def read_options_toml(path: str | Path) -> dict[str, Any]:
    """The keys and values of an options TOML file as written (a "method" key unresolved),
    checked by resolving them; top-level keys or one [mps] table."""
    path = Path(path)
    if not path.exists():
        raise OptionsError(f"options file {str(path)!r} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise OptionsError(f"options file {str(path)!r} is not valid TOML: {exc}") from None
    if "mps" in data and isinstance(data["mps"], dict) and len(data) == 1:
        data = data["mps"]  # an [mps] table is accepted as well as top-level keys
    MPSOptions.from_dict(data)
    return data
