"""Onset of convection in the free-slip unit box (REFERENCE_VALUES.md section 3).

Unit square, free-slip walls, insulated sides, theta = 1 below and 0 above:
Ra_c = 8 pi^4 = 779.27 for the one-roll mode. A small mode-(1, 1) perturbation
of the conductive state, T = 1 - y + a cos(pi x) sin(pi y), must decay below
Ra_c and grow above it. Linear theory also gives the rate sigma: with a = pi and
k^2 = 2 pi^2 (the mode's wavenumbers), (sigma + k^2)(sigma / Pr + k^2) = Ra a^2 / k^2
(Chandrasekhar 1961, ch. II, free-slip boundaries), so the measured growth rate
of the kinetic energy (2 sigma) is checked against it too.
"""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from mps.scene import Scene, builtin_scene_text, scene_from_dict

RA_CRITICAL = 8.0 * math.pi**4
PR = 7.0
BELOW, ABOVE = 0.8, 1.25  # Ra / Ra_c on either side of onset
FIT_FROM = 0.1  # fit log(KE) after the start-up transient (viscous time 1/(Pr k^2) ~ 0.007)


def critical_rayleigh(Lx: float = 1.0) -> float:
    """Ra_c of the (1, 1) free-slip mode in an Lx x 1 box: (a^2 + pi^2)^3 / a^2, a = pi / Lx
    (8 pi^4 for the unit square)."""
    a2 = (math.pi / Lx) ** 2
    return (a2 + math.pi**2) ** 3 / a2


def onset_scene(
    ra_factor: float, end_time: float = 0.4, amplitude: float = 0.01, Lx: float = 1.0
) -> Scene:
    """benard in an Lx x 1 box at Ra = ra_factor Ra_c(Lx), starting from the conductive state
    plus mode (1, 1)."""
    data = tomllib.loads(builtin_scene_text("benard"))
    data["name"] = "onset"
    data["domain"]["Lx"] = Lx
    data["physics"]["Ra"] = ra_factor * critical_rayleigh(Lx)
    data["initial"] = {
        "temperature": {"profile": "conductive"},
        "perturbation": {"amplitude": amplitude, "mode": [1, 1], "seed": 0},
    }
    scene = scene_from_dict(data)
    return scene.replace(end_time=end_time, output_times=(0.0, end_time), diagnostics_interval=0.01)


def linear_growth_rate(ra_factor: float, Pr: float = PR, Lx: float = 1.0) -> float:
    """sigma of the (1, 1) free-slip mode: the larger root of the dispersion relation."""
    a2 = (math.pi / Lx) ** 2
    k2 = a2 + math.pi**2
    ra = ra_factor * critical_rayleigh(Lx)
    A, B, C = 1.0 / Pr, k2 * (1.0 + 1.0 / Pr), k2 * k2 - ra * a2 / k2
    return (-B + math.sqrt(B * B - 4.0 * A * C)) / (2.0 * A)


def measured_growth_rate(t: np.ndarray, kinetic_energy: np.ndarray, fit_from: float) -> float:
    """sigma from a straight-line fit of log(KE) = 2 sigma t + c over t >= fit_from."""
    keep = t >= fit_from
    return float(np.polyfit(t[keep], np.log(kinetic_energy[keep]), 1)[0] / 2.0)


def test_linear_theory_has_onset_at_8_pi4():
    assert critical_rayleigh() == pytest.approx(RA_CRITICAL)
    assert linear_growth_rate(1.0) == pytest.approx(0.0, abs=1e-9)
    assert linear_growth_rate(1.0, Lx=2.0) == pytest.approx(0.0, abs=1e-9)
    assert linear_growth_rate(BELOW) < 0.0 < linear_growth_rate(ABOVE)


@pytest.mark.parametrize("ra_factor", [BELOW, ABOVE])
def test_projection_onset(ra_factor: float):
    """Projection at 32 x 32: measured on 2026-12-14, sigma = -3.552 (theory -3.533, 0.54 %)
    at 0.8 Ra_c and 4.138 (theory 4.206, 1.6 %) at 1.25 Ra_c; at 16 x 16 the errors are
    1.3 % and 3.0 %, so they shrink with the grid. Bound: 1.5 x the 32 x 32 errors. ~1 s."""
    from reference.projection import run_projection

    ds = run_projection(onset_scene(ra_factor), 32, progress=False)
    sigma = measured_growth_rate(ds.t_diag.values, ds.kinetic_energy.values, FIT_FROM)
    theory = linear_growth_rate(ra_factor)
    assert np.sign(sigma) == np.sign(theory)  # decays below Ra_c, grows above it
    bound = {BELOW: 1.5 * 0.0054, ABOVE: 1.5 * 0.016}[ra_factor]
    assert abs(sigma - theory) / abs(theory) < bound, (sigma, theory)


MPS_PARTICLES = 900  # 30 x 30; ~20 s per run on 2 shared cores (measured 2026-12-14)
MPS_AMPLITUDE = 0.1  # initial KE ~ 0.5-1, well above the MPS noise floor (~1e-2 at N = 900)


MPS_ONSET_FAILS = pytest.mark.xfail(
    strict=True,
    reason="measured 2026-12-14 with the MPS core of that day (N = 400 and 900, amplitude "
    "0.01 and 0.1, t <= 0.4): the mode decays on both sides of Ra_c (at 1.25 Ra_c, N = 900: "
    "KE 1.28 at t = 0.04 -> 0.11 at t = 0.19; fitted sigma -0.79 against +4.21), and the "
    "sample on the step shortened to land on the end time spikes (KE x 10-100). Strict, so "
    "the test reports when the core gets onset right.",
)


@pytest.mark.slow
@pytest.mark.parametrize("ra_factor", [BELOW, pytest.param(ABOVE, marks=MPS_ONSET_FAILS)])
def test_mps_onset(ra_factor: float):
    """MPS must decay the mode below Ra_c and grow it above (the sign of sigma); the rate
    is fitted over 0.05 <= t, leaving out samples on shortened landing steps."""
    from mps.options import MPSOptions
    from mps.relaxed import regular_samples
    from mps.run import run_mps

    scene = onset_scene(ra_factor, end_time=0.2, amplitude=MPS_AMPLITUDE)
    ds = run_mps(scene, MPSOptions(particles=MPS_PARTICLES), progress=False)
    keep = regular_samples(ds)
    sigma = measured_growth_rate(ds.t_diag.values[keep], ds.kinetic_energy.values[keep], 0.05)
    assert np.sign(sigma) == np.sign(linear_growth_rate(ra_factor)), sigma


# ----------------------------------------------------------------- the linear regime
# The tests above fit the kinetic energy of an amplitude-0.1 mode. That amplitude is not
# small: the converged solution itself grows 24 % slower than linear theory at 1.25 Ra_c
# (projection 32 x 32, measured below), so a 5 % test against theory must be made in the
# linear regime. There the mode's own temperature amplitude is fitted,
# a(t) = <(T - (1 - y)) phi> / <phi^2> with phi = cos(pi x) sin(pi y), which on particles
# also filters whatever else moves. The amplitude is 1e-3: the projection solver reads the
# same rates to 4 digits at 1e-3 and 1e-6, but MPS at 1e-6 is below what its implicit solves
# resolve at the best preset's relative tolerances (1e-7 of |T| ~ 0.5, against a per-step
# diffusion change of the mode of ~1e-8): its local rates wander by 20 % there and move by
# 10 % when the tolerances go to 1e-12, while at 1e-3 they are steady (measured 2026-12-18).
LINEAR_AMPLITUDE = 1e-3
MODE_FIT_FROM = 0.05
MODE_END = 0.2


def linear_onset_scene(
    ra_factor: float, amplitude: float = LINEAR_AMPLITUDE, Lx: float = 1.0
) -> Scene:
    """onset_scene to t = 0.2 with a snapshot every 0.01, for the mode fit."""
    times = tuple(np.round(np.arange(0.0, MODE_END + 1e-9, 0.01), 6))
    scene = onset_scene(ra_factor, end_time=MODE_END, amplitude=amplitude, Lx=Lx)
    return scene.replace(output_times=times)


def mode_amplitudes(ds, Lx: float = 1.0) -> np.ndarray:
    """The (1, 1) mode's temperature amplitude at each snapshot of a grid or particle run in
    an Lx x 1 box."""
    if "kind" in ds:
        from mps.io import KIND_FLUID

        fluid = ds["kind"].values == KIND_FLUID
        xs, ys = ds["x"].values[:, fluid], ds["y"].values[:, fluid]
        ts = ds["T"].values[:, fluid]
    else:
        X, Y = np.meshgrid(ds["x"].values, ds["y"].values)
        xs = np.broadcast_to(X, ds["T"].shape)
        ys = np.broadcast_to(Y, ds["T"].shape)
        ts = ds["T"].values
    phi = np.cos(np.pi * xs / Lx) * np.sin(np.pi * ys)
    axes = tuple(range(1, phi.ndim))
    return np.sum((ts - (1.0 - ys)) * phi, axis=axes) / np.sum(phi * phi, axis=axes)


def mode_growth_rate(ds, Lx: float = 1.0) -> float:
    """sigma from a straight-line fit of log |a(t)| over t >= MODE_FIT_FROM (a^2 grows as the
    kinetic energy does, so measured_growth_rate fits it)."""
    return measured_growth_rate(ds["time"].values, mode_amplitudes(ds, Lx) ** 2, MODE_FIT_FROM)


@pytest.mark.parametrize("ra_factor", [BELOW, ABOVE])
def test_projection_mode_rate_in_the_linear_regime_is_linear_theory(ra_factor: float):
    """Measured 2026-12-18 (amplitude 1e-3, fit 0.05 <= t <= 0.2): -0.50 % / -0.83 % at
    32 x 32 against theory at 0.8 / 1.25 Ra_c, -1.24 % / -2.24 % at 16 x 16 (converging);
    the same to 4 digits at amplitude 1e-6. Bound: 1.5 x the 32 x 32 errors."""
    from reference.projection import run_projection

    sigma = mode_growth_rate(run_projection(linear_onset_scene(ra_factor), 32, progress=False))
    theory = linear_growth_rate(ra_factor)
    bound = {BELOW: 1.5 * 0.0050, ABOVE: 1.5 * 0.0083}[ra_factor]
    assert abs(sigma - theory) / abs(theory) < bound, (sigma, theory)


def test_amplitude_0p1_is_outside_the_linear_regime():
    """The mode at amplitude 0.1 (MPS_AMPLITUDE, the KE tests above) grows 23.6 % slower than
    linear theory at 1.25 Ra_c in the converged solution (projection 32 x 32; 24.6 % at
    16 x 16; measured 2026-12-18): part of the -36 % those tests read for MPS is the
    amplitude's, not the method's. Bound: more than 15 % slow."""
    from reference.projection import run_projection

    scene = linear_onset_scene(ABOVE, amplitude=MPS_AMPLITUDE)
    sigma = mode_growth_rate(run_projection(scene, 32, progress=False))
    assert sigma < 0.85 * linear_growth_rate(ABOVE), sigma


def _mps_mode_rate(
    ra_factor: float, particles: int = MPS_PARTICLES, Lx: float = 1.0, **changes
) -> float:
    from mps.options import MPSOptions
    from mps.presets import preset_options
    from mps.run import run_mps

    options = MPSOptions.from_dict({**preset_options("best"), "particles": particles, **changes})
    ds = run_mps(linear_onset_scene(ra_factor, Lx=Lx), options, progress=False)
    return mode_growth_rate(ds, Lx)


# The best preset (mps.presets: the corrected-normalised Laplacian, trapezoidal positions,
# Crank-Nicolson viscosity), amplitude 1e-3, measured 2026-12-18 against theory: unit box
# 0.8 / 1.25 Ra_c +0.89 % / +4.79 % at N = 3,600 and +9.60 % / +10.09 % at 900 (order in l0
# 3.4 / 1.1); 2 x 1 box 0.8 / 1.5 Ra_c(2) = 608.8 / 1141.5 +1.80 % / +4.69 % at N = 3,528.
# The best preset before them (standard Laplacian, end-of-step positions, backward-Euler
# viscosity) grew the mode below onset: sigma +4.85 at 0.8 Ra_c (theory -3.53) and +11.5 at
# 1.25 Ra_c (theory +4.21) at N = 900, +7.82 / +11.3 at 3,600 and +7.81 / +8.80 at 14,400,
# not converging. Cause: the standard Laplacian is not exact for a linear field on displaced
# particles; on the lattice displaced by e times the mode's own flow it gives the conductive
# state a source of +5.96 e / +10.3 e on the mode at N = 900 / 3,600, most of it from the
# wall layer, against the mode's own diffusion -19.7 e (test_mps_operators.py).
BEST_LINEAR_CASES = [(1.0, BELOW, 3600), (1.0, ABOVE, 3600), (2.0, BELOW, 3528), (2.0, 1.5, 3528)]


@pytest.mark.parametrize("Lx, ra_factor, particles", BEST_LINEAR_CASES)
def test_mps_best_preset_linear_onset_rate(Lx: float, ra_factor: float, particles: int):
    """Issue 18 must 8: within 5 % of linear theory at N <= 3,600, in two aspect ratios."""
    sigma = _mps_mode_rate(ra_factor, particles=particles, Lx=Lx)
    theory = linear_growth_rate(ra_factor, Lx=Lx)
    assert abs(sigma - theory) / abs(theory) < 0.05, (sigma, theory)


# What made the Laplacian the cause, on the best preset of before (OLD_BEST: the standard
# viscous Laplacian, end-of-step positions, backward-Euler viscosity).
OLD_BEST = {"laplacian": "standard", "position_update": "end-of-step", "viscosity": "implicit"}


# OLD_BEST with a consistent Laplacian for heat diffusion only (heat_laplacian; the
# viscous Laplacian stays the standard one), amplitude 1e-3, measured 2026-12-18 against
# theory:
# - "corrected" (the standard Laplacian made exact for linear fields): unit box, 0.8 / 1.25
#   Ra_c: +9.6 % / +9.8 % at N = 900, +0.7 % / +4.3 % at 3,600; 2 x 1 box, 0.8 / 1.5
#   Ra_c(2) = 608.8 / 1141.5: +1.7 % / +4.5 % at N = 3,528.
# - "lsmps": unit box +11.4 % / +11.1 % at N = 900, +2.2 % / +4.7 % at 3,600 (order in l0
#   2.4 / 1.2); 2 x 1 box +6.0 % / +6.8 % at N = 1,800, +2.9 % / +4.8 % at 3,528. With the
#   LSMPS Laplacian for viscosity too: +12.9 % / +13.0 % at 900 and +2.7 % / +5.5 % at
#   3,600 in the unit box, no better.
# Both take the conductive state's spurious source to round-off (test_mps_operators.py);
# what is left at N = 900 converges away by 3,600.
CONSISTENT_HEAT_CASES = [
    (laplacian, Lx, ra_factor, particles)
    for laplacian in ("corrected", "lsmps")
    for Lx, ra_factor, particles in ((1.0, BELOW, 3600), (1.0, ABOVE, 3600), (2.0, 1.5, 3528))
]


@pytest.mark.parametrize("heat_laplacian, Lx, ra_factor, particles", CONSISTENT_HEAT_CASES)
def test_mps_old_best_with_a_consistent_heat_laplacian_has_the_linear_onset_rate(
    heat_laplacian: str, Lx: float, ra_factor: float, particles: int
):
    """The cause of issue 18 must 8: a consistent heat Laplacian alone brings the old best
    preset within 5 % of linear theory at N <= 3,600 (measured above)."""
    sigma = _mps_mode_rate(
        ra_factor, particles=particles, Lx=Lx, heat_laplacian=heat_laplacian, **OLD_BEST
    )
    theory = linear_growth_rate(ra_factor, Lx=Lx)
    assert abs(sigma - theory) / abs(theory) < 0.05, (sigma, theory)
