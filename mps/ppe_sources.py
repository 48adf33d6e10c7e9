"""The right-hand sides of the MPS pressure equation -L q = b (q = dt^2 p), option ppe_source.

density: the seed's gamma (n* - n0)/n0; hs: Khayyer & Gotoh (2009); hs-ecs: with their
error-compensating source (2011); mixed: Tanaka & Masunaga (2010). The velocity sources use
the matched matrix (MATCHED_POWER) and see the ghosts at rest (velocities_walls_at_rest).
"""

from __future__ import annotations

import math

import numpy as np

from mps.arrangements import lattice_neighbourhood
from mps.kernels import operators as ops
from mps.options import RELAXATION_REFERENCE_COURANT, RELAXATION_SCALINGS
from mps.particles import DIMENSION, ParticleSystem

# The velocity PPE sources' matrix: pair weight w(r) / r^MATCHED_POWER at r_e(gradient), the
# growth of the applied coupling (1/n0) Dn/Dt(grad p) of a close pair (w r_e / r^3 ~ r^-4),
# scaled so that long waves see -Laplacian. With the standard 4.0 l0 matrix (weight ~ r^-1)
# pairs closing up in a converging flow drove the largest eigenvalue of the projection
# K A^+ from 1.42 to 2.15, 3.08, 3.75 (steps 10, 20, 24 of hs on hot_blob N = 2500, min
# pair distance 0.78, 0.66, 0.61 l0): beyond 2 the correction over-shoots and the run blew
# up; with this matrix on the same states 1.40, 1.54, 1.59, 1.60 (2026-12-14).
MATCHED_POWER = 3
VELOCITY_SOURCES = ("hs", "hs-ecs", "mixed")


def matched_coefficient(system: ParticleSystem) -> float:
    """2d / sum_j w(r_j) r_j^2 / r_j^MATCHED_POWER over an interior lattice particle's
    neighbours within r_e(gradient): the matched PPE matrix is then -Laplacian on long waves
    (sum_j c_j (p_j - p_i) -> (sum_j c_j r_j^2 / (2d)) lap p on an isotropic lattice)."""
    a = system.arrangement
    re = system.constants.re_gradient
    offsets = lattice_neighbourhood(a.lattice, a.dx, a.dy, re)
    r = np.hypot(offsets[:, 0], offsets[:, 1])
    r = r[(r > 0.0) & (r < re)]
    return 2.0 * DIMENSION / float(np.sum((re / r - 1.0) * r**2 / r**MATCHED_POWER))


def velocities_walls_at_rest(stepper, u: np.ndarray, v: np.ndarray):
    """Fluid velocities, zero on every wall and dummy particle (for the PPE sources).

    The ghosts never move (every wall is at rest), so the number density changes at the
    rate with ghost velocity zero, and that is the rate the pressure correction changes:
    the velocity sources must see the same ghosts as the projection. With the mirror
    (no-slip) ghost velocities of the viscous step, the HS projection K A^+ (K = the
    applied (1/n0) Dn/Dt of the correction, A the PPE matrix) had eigenvalues up to 2.36
    on the wall rows of hot_blob N = 400 (over-correction > 2: the step-to-step pressure
    oscillation grows), 1.85 for the divergence of "mixed"; with the ghosts at rest both
    fall to the bulk values, 1.42 and 1.06 (lattice, 2026-12-14).
    """
    rest = np.zeros(stepper.system.n_ghost)
    return np.concatenate([u, rest]), np.concatenate([v, rest])


def rhs_density(stepper, state, hood, x, y, dist, n_star, u_star, v_star, dt) -> np.ndarray:
    """gamma (n* - n0)/n0, the seed's source, gamma from `relaxation`.

    Why the seed's method gets worse as its step shrinks: with gamma fixed per step (the
    seed's "per-step") a short step gets the same q = dt^2 p, so the pressure per unit
    deviation grows as 1/dt^2 and the correction velocity grad q / dt as 1/dt. Measured on
    hot_blob at t = 0.005, at-particles RMS error of T against the 200/400/800 reference
    (2026-12-17; the stability study's Courant sweep, make compare FULL=1), Courant 0.2 ->
    0.05: the seed's method from the lattice at N = 2500 0.048 -> 0.227; the corrected
    gradient + shifting from the jittered lattice 0.0069 -> 0.0175 (N = 2500). "per-time"
    (gamma ~ dt) cures N = 2500 (0.0071 -> 0.0053) but not N = 10,000 (0.0019 -> 0.0052):
    its pressure per unit deviation still grows as 1/dt. "fixed-stiffness" (gamma ~ dt^2)
    keeps it at the reference step's: 0.0071 -> 0.0053 at 2500, 0.0019 -> 0.0020 (Courant
    0.1) at 10,000.
    """
    n0 = stepper.system.constants.n0_gradient
    return relaxation(stepper, state, dt) * (n_star - n0) / n0


def relaxation(stepper, state, dt: float) -> float:
    """gamma of the density source this step: ppe_relaxation x min(1, dt / dt_ref)^k, k of
    option ppe_relaxation_scaling (mps.options.RELAXATION_SCALINGS)."""
    options = stepper.options
    gamma = options.ppe_relaxation
    power = RELAXATION_SCALINGS[options.ppe_relaxation_scaling]
    if power:
        reference = stepper.stable_dt(state, courant=RELAXATION_REFERENCE_COURANT)
        if math.isfinite(reference) and reference > 0.0:
            gamma *= min(1.0, dt / reference) ** power
    return gamma


def hs_rate(stepper, hood, x, y, dist, u, v) -> np.ndarray:
    """Dn/Dt over the pressure rows at positions (x, y), velocities u, v over the fluid
    (ghosts at rest, as they are)."""
    s = stepper.system
    u_all, v_all = velocities_walls_at_rest(stepper, u, v)
    return ops.number_density_rate(
        u_all, v_all, x, y, hood.offsets, hood.indices, dist, s.constants.re_gradient, s.n_ppe
    )


def rhs_hs(stepper, state, hood, x, y, dist, n_star, u_star, v_star, dt) -> np.ndarray:
    """(dt/n0) Dn/Dt with u* at r* (Khayyer & Gotoh 2009): -L q = b with q = dt^2 p is
    L p = -(1/(n0 dt)) Dn/Dt. r* is where the matrix and the correction gradient are."""
    n0 = stepper.system.constants.n0_gradient
    return (dt / n0) * hs_rate(stepper, hood, x, y, dist, u_star, v_star)


def rhs_hs_ecs(stepper, state, hood, x, y, dist, n_star, u_star, v_star, dt) -> np.ndarray:
    """HS plus the error-compensating source of Khayyer & Gotoh (2011), dynamic coefficients:
    (dt/n0) [Dn*/Dt + |e| (Dn/Dt)^k + |(dt/n0) (Dn/Dt)^k| (n0/dt) e], e = (n^k - n0)/n0,
    with n^k and (Dn/Dt)^k (from u^n) at r^n."""
    s = stepper.system
    n0 = s.constants.n0_gradient
    b = rhs_hs(stepper, state, hood, x, y, dist, n_star, u_star, v_star, dt)
    n_k = ops.number_density(
        hood.offsets, hood.indices, hood.distances, s.constants.re_gradient, s.n_ppe
    )
    error = (n_k - n0) / n0
    rate_k = hs_rate(stepper, hood, state.x, state.y, hood.distances, state.u, state.v)
    return b + (dt / n0) * np.abs(error) * rate_k + np.abs(dt * rate_k / n0) * error


def rhs_mixed(stepper, state, hood, x, y, dist, n_star, u_star, v_star, dt) -> np.ndarray:
    """-(1 - gamma) dt div u* + gamma (n^k - n0)/n0 (Tanaka & Masunaga 2010, times dt^2),
    div u* at r* with the standard MPS divergence (ghosts at rest), n^k at r^n; the
    quasi-compressible diagonal is added to the matrix in step()."""
    s = stepper.system
    c = s.constants
    weight = stepper.options.ppe_mixed_weight
    u_all, v_all = velocities_walls_at_rest(stepper, u_star, v_star)
    div = ops.divergence(
        u_all,
        v_all,
        x,
        y,
        hood.offsets,
        hood.indices,
        dist,
        c.re_gradient,
        c.gradient_coef,
        s.n_ppe,
    )
    n_k = ops.number_density(hood.offsets, hood.indices, hood.distances, c.re_gradient, s.n_ppe)
    return -(1.0 - weight) * dt * div + weight * (n_k - c.n0_gradient) / c.n0_gradient


# ppe_source name -> the function (stepper, state, hood, x, y, dist, n_star, u_star, v_star,
# dt) building b of -L q = b (q = dt^2 p over the pressure rows). Add a source here and in
# mps.options.PPE_SOURCES.
PPE_RIGHT_HAND_SIDES = {
    "density": rhs_density,
    "hs": rhs_hs,
    "hs-ecs": rhs_hs_ecs,
    "mixed": rhs_mixed,
}
