"""Named MPS methods: a name for a set of option values, resolved before a run exists.

- "seed": the seed study's method, every option at its default (Koshizuka & Oka's
  number-density source, the min-reference gradient, the standard Laplacian, no
  shifting, full buoyancy).
- "best": the measured best variant. The corrected gradient with Fickian shifting is
  the only variant with a converging at-particles error on hot_blob: order 2.29 in l0
  at t = 0.005 from the jittered lattice at N = 625 and 2,500, where the seed's method
  reads -0.01 (reports/variants.md, `make compare`). Buoyancy enters as its horizontal
  anomaly (mps.buoyancy), which leaves a pure pressure term out of the momentum
  equation: the stratified fluid at rest (T = y, Ra 1e5, Pr 1, to t = 0.06, N = 2,500)
  peaked at a speed of 1.3 (jittered lattice) and 1.6 (relaxed) where the full buoyancy
  reaches 22 (tests/verification/test_mps_buoyancy.py). The density source's relaxation is
  "fixed-stiffness" (mps.ppe_sources.rhs_density: the seed's per-step gamma makes the error
  grow as the step shrinks).
  Time (issue 18 must 2; measured 2026-12-18, hot_blob at t = 0.005 against the 200/400/800
  converged reference). The heat centroid y_c = sum T y / sum T, MPS minus reference, is a
  smooth measure of where the heat is; with the seed's time scheme it moves linearly with the
  Courant number (N = 2,500, jittered lattice: +7.50e-3 / +4.09e-3 / +3.06e-3 / +2.51e-3 /
  +2.25e-3 at Courant 0.4 / 0.2 / 0.1 / 0.05 / 0.025). Two first-order errors of opposite
  sign make that slope: the end-of-step position update (the heat rises too fast; trapezoidal
  positions alone give +2.70e-3 / +1.16e-3 / +1.73e-3 / +1.99e-3 / +2.15e-3) and the
  backward-Euler viscosity (the rise responds too slowly; with Crank-Nicolson viscosity too,
  +4.56e-3 / +2.12e-3 / +2.34e-3 / +2.15e-3 at 0.4 to 0.05: flat from Courant 0.2). At
  N = 10,000 the same two errors cancelled against the spatial lag of the heat, so the
  previous best preset's RMS error grew as the step shrank (2.00e-3 / 2.39e-3 / 2.46e-3 at
  Courant 0.1 / 0.05 / 0.025), towards the limit that the trapezoidal run approaches from
  above (2.76e-3 at 0.025). So the preset takes position_update = "trapezoidal" and viscosity
  = "crank-nicolson" (mps.options), and the corrected-normalised Laplacian, whose rows are
  exact for linear fields and for |r|^2 on the shifted particles (the standard one's lattice
  normalisation is about 1 % off there at every N, which stalled the error between 10,000 and
  40,000, and it gives the onset rates of issue 18 must 8, tests/verification/test_onset.py).
  At-particles RMS error of T at t = 0.005 with this preset, the mean over jittered-lattice
  seeds 0, 1, 2 (one run where marked 1), and from the lattice:

  | start, N | Courant 0.8 | 0.4 | 0.2 | 0.1 | 0.05 |
  |---|---|---|---|---|---|
  | jittered, 2,500 | 2.08e-2 | 1.05e-2 | 5.81e-3 | 5.41e-3 | 5.37e-3 |
  | jittered, 10,000 | 8.17e-3 (1) | 2.58e-3 (1) | 1.63e-3 | 1.65e-3 | 1.53e-3 |
  | lattice, 2,500 | 1.96e-2 | 1.28e-2 | 7.32e-3 | 6.35e-3 | 6.20e-3 |
  | lattice, 10,000 | | 3.19e-3 | 2.52e-3 | 2.53e-3 | 2.67e-3 |

  At one Courant number the seeds at 10,000 differ by up to 0.6e-3 (1.33e-3 to 1.94e-3 at
  0.1, 1.26e-3 to 1.72e-3 at 0.05), so the 10,000 rows are flat from Courant 0.2 within that
  spread, and a single run's rise of 5 % (the lattice, 0.1 to 0.05) is inside it. The
  Courant number is 0.1, the largest whose error is within 10 % of Courant 0.05's at both N
  from both starts (1.01, 1.07, 1.02, 0.95); at 0.2 the lattice at 2,500 reads 1.18 times
  it (from the jittered lattice alone 0.2 would do: 1.08 and 1.07).
  The linear-solve tolerances are the largest whose change to T at t = 0.005 (N = 2,500,
  jittered lattice, against every solve at 1e-12) stays below 7.1e-7, 1 % of the
  at-particles floor 7.1e-5. RMS change of T with this preset (measured 2026-12-18; with the
  preset of 2026-12-17 in brackets): PPE 1e-6 7.3e-9, 1e-5 1.5e-7 (1.4e-7), 1e-4 1.1e-6
  (9.9e-7); viscosity 1e-8 1.8e-8, 1e-7 2.7e-7 (2.0e-7), 1e-6 1.5e-6 (7.5e-7); diffusion
  1e-8 7.4e-8, 1e-7 5.2e-7 (2.2e-7), 1e-6 5.0e-6 (7.5e-6); all three at 1e-5 / 1e-7 / 1e-7
  together 6.6e-7 (3.7e-7). So PPE 1e-5, viscosity 1e-7, diffusion 1e-7.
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
        "laplacian": "corrected-normalised",
        "position_update": "trapezoidal",
        "viscosity": "crank-nicolson",
        "courant": 0.1,
        "ppe_tolerance": 1e-5,
        "viscosity_tolerance": 1e-7,
        "diffusion_tolerance": 1e-7,
    },
    # The best preset of 2026-12-17 (before its time scheme and Laplacian) with the pressure
    # in the provisional step (docstring). The density source's relaxation scaling does not
    # act on the mixed source; the reused AMG is built on the standard Laplacian; and
    # backward-Euler viscosity damps the stiff modes of the Stokes limit, which
    # Crank-Nicolson keeps at amplification -1.
    "stokes": {
        "gradient": "corrected",
        "shifting": "fickian",
        "buoyancy": "horizontal-anomaly",
        "courant": 0.1,
        "ppe_tolerance": 1e-5,
        "viscosity_tolerance": 1e-7,
        "diffusion_tolerance": 1e-7,
        "ppe_source": "mixed",
        "pressure_increment": 0.99,
        "viscosity_preconditioner": "amg",
    },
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
