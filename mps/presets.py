"""Named MPS methods: a name for a set of option values, resolved before a run exists.

- "seed": the seed study's method, every option at its default (Koshizuka & Oka's
  number-density source, the min-reference gradient, the standard Laplacian, no
  shifting, full buoyancy).
- "best": the measured best variant. The corrected gradient with Fickian shifting is
  the only variant with a converging at-particles error on hot_blob: order 2.29 in l0
  at t = 0.005 from the jittered lattice at N = 625 and 2,500, where the seed's method
  reads -0.01 (reports/variants.md, `make compare`). Buoyancy enters as its horizontal
  anomaly (mps.buoyancy), which leaves a pure pressure term out of the momentum
  equation. Measured 2026-12-17 with the accuracy tier's runs (tests/regression/
  accuracy_study.py, against the converged reference at t = 0.005): at-particles RMS
  error of T 0.0104 -> 0.0069 at N = 2,500 and 0.0506 -> 0.0433 at N = 625, order
  2.29 -> 2.66; the seed's method from the lattice 0.048 -> 0.030. The stratified fluid
  at rest (T = y, Ra 1e5, Pr 1, to t = 0.06, N = 2,500) peaks at a speed of 1.3
  (jittered lattice) and 1.6 (relaxed) where the full buoyancy reaches 22
  (tests/verification/test_mps_buoyancy.py). It does not change the Rayleigh-Taylor
  overturn: first vrms maximum 0.00687 at t = 132.5 against 0.00684 at 130.5 (N = 625,
  hex), both about twice the converged 0.00312 (reports/composition.md).
  The density source's relaxation is "fixed-stiffness" (mps.ppe_sources.rhs_density:
  the seed's per-step gamma makes the error grow as the step shrinks) and the Courant
  number 0.1, the largest whose hot_blob error at t = 0.005 is within 10 % of Courant
  0.05's at N = 2,500 and 10,000 (jittered lattice: 1.07 and 0.84 times it; lattice at
  2,500: 1.06; at Courant 0.2, 1.34 at 2,500). The linear-solve tolerances are the
  largest whose change to T at t = 0.005 (N = 2,500, against every solve at 1e-12) stays
  below 1 % of the at-particles floor, 7.1e-5: PPE 1e-5 (RMS change 1.4e-7; 1e-4 gives
  9.9e-7), viscosity 1e-7 (2.0e-7; 1e-6 gives 7.5e-7), diffusion 1e-7 (2.2e-7; 1e-6 gives
  7.5e-6); all three together 3.7e-7. Measured 2026-12-17.
- "stokes": the best preset for a flow in the Stokes limit (a viscous step dt Pr / l0^2 >>
  1, as in the Rayleigh-Taylor benchmark: 42 at N = 625, 119 at 2,500). The best preset's
  non-incremental splitting leaves a wall slip of dt |grad p|, which is then O(1): its
  no-slip walls act nearly free-slip and the layer overturns at twice the benchmark's vrms.
  Here the provisional step feels 0.99 grad p^n (pressure_increment) with the mixed source
  (ppe_source), and the slip is 0.01 dt |grad p| + dt |grad (p^{n+1} - p^n)|. Measured
  2026-12-17 on rayleigh_taylor from the hexagonal lattice, against the converged reference
  (vrms 3.31e-4 at t = 50, first maximum 0.00313 at t = 209.6): N = 2,500: vrms(50) 3.10e-4,
  first maximum 0.00351 at t = 248.8, growth rate +1.4 % (best: 1.4e-3, 0.00647 at 144, +90
  %); N = 625: 4.44e-4, 0.00240 at 216.9, +8.8 % (best: 1.43e-3, 0.00667 at 134.5)
  (reports/composition.md). Not converged: the first maximum moves from -23 % to +12 %
  between the two counts. pressure_increment at N = 625 (first maximum, mixed source, runs
  to t = 250): 0.9 0.00370 at 196.6, 0.95 0.00292 at 217, 0.99 0.00240 at 215.6; 1.0 lost a
  particle through a side wall at t = 133. With the density source the increment
  destabilises hot_blob: its time step collapses at pressure_increment 0.7, 0.8, 0.9 and 1.0
  (0.5 runs: 0.0050; N = 2,500, jittered lattice). It is not the general best: on hot_blob
  (N = 2,500, jittered lattice, at-particles RMS error of T at t = 0.005) it reads 0.0071 /
  0.0050 / 0.0052 / 0.0109 at Courant 0.4 / 0.2 / 0.1 / 0.05, its error doubling as the step
  halves below 0.1, where the best preset's falls (0.0071 / 0.0056 / 0.0053 at 0.2 / 0.1 /
  0.05). Its viscous solve is preconditioned by a reused AMG V-cycle (mps.viscous_amg), whose
  iterations do not grow with N where Jacobi's do (dt Pr / l0^2 >> 1): measured 2026-12-17 on
  rayleigh_taylor, about 4 BiCGSTAB iterations at N = 2,500 and 10,000 against Jacobi's 23
  and 48, the step 0.71x and 0.50x Jacobi's (reports/bench/mps.md); end to end, N = 2,500 to
  t = 300 (6,837 steps, 15 hierarchy builds), viscous time 71.6 s against 104.3 s with the
  first vrms maximum the same to 4 digits; N = 10,000 to t = 5, 16.2 s against 30.0 s.

A preset is sugar for its option values: MPSOptions.from_dict({"method": "best", ...})
is the options of the preset updated with the other keys given (flags override the
preset), and the run file and the run store hold those resolved values only, never the
name. So the code that computes a run never reads this module; the run file's
`mps_method` names the preset its options match (`method_name`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

PRESETS: dict[str, dict[str, Any]] = {
    "seed": {},
    "best": {
        "gradient": "corrected",
        "shifting": "fickian",
        "buoyancy": "horizontal-anomaly",
        "ppe_relaxation_scaling": "fixed-stiffness",
        "courant": 0.1,
        "ppe_tolerance": 1e-5,
        "viscosity_tolerance": 1e-7,
        "diffusion_tolerance": 1e-7,
    },
}
# The best preset's method with the pressure in the provisional step (docstring): the
# density source's relaxation scaling does not act on the mixed source, so it is left out.
PRESETS["stokes"] = {
    **{k: v for k, v in PRESETS["best"].items() if k != "ppe_relaxation_scaling"},
    "ppe_source": "mixed",
    "pressure_increment": 0.99,
    "viscosity_preconditioner": "amg",
}

# Options that say where a run starts and how it is run, not which method it is.
NOT_METHOD = frozenset(
    {
        "particles",
        "spacing",
        "arrangement",
        "jitter_amplitude",
        "arrangement_seed",
        "checkpoint_every",
        "max_steps",
    }
)


def preset_options(name: Any) -> dict[str, Any]:
    """The option values of preset `name`; a ValueError names the allowed presets."""
    if not isinstance(name, str) or name not in PRESETS:
        raise ValueError(
            f"MPS option method = {name!r}: allowed: {', '.join(PRESETS)} (a named preset)"
        )
    return dict(PRESETS[name])


def method_name(options: Mapping[str, Any], defaults: Mapping[str, Any]) -> str:
    """The preset that `options` (a full options dict) match, with what they change.

    "best" for the best preset's values, "best with courant=0.1" for it with one change;
    among presets the one needing the fewest changes, the seed's on a tie.
    """
    described = []
    for name, values in PRESETS.items():
        expected = {**defaults, **values}
        changes = {k: v for k, v in options.items() if k not in NOT_METHOD and v != expected.get(k)}
        described.append((len(changes), name, changes))
    count, name, changes = min(described, key=lambda item: item[0])
    if not count:
        return name
    return f"{name} with " + ", ".join(f"{k}={v}" for k, v in sorted(changes.items()))
