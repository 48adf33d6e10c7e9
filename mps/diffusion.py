"""Diffusion of a particle field, explicit or implicit (viscosity and heat), and its solver.

The implicit step (I - dt D L) phi^{n+1} = phi^n + dt source with the mirror ghosts taken at
the new time level (the operator is then not symmetric): Jacobi-preconditioned BiCGSTAB, or
for the viscous solve optionally a reused AMG V-cycle (mps.viscous_amg).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse.linalg as spla

from mps.kernels import consistent as cons
from mps.kernels import operators as ops
from mps.options import IMPLICIT_WEIGHTS
from mps.viscous_amg import (
    SPARSE_RADIUS,
    ViscousPreconditioner,
    folded_matrix,
    sparsified_laplacian,
)

if TYPE_CHECKING:
    from mps.stepper import Neighbourhood, Stepper

IMPLICIT_MAXITER = 1000
# The implicit solves' absolute floor, as a fraction of tolerance x the field's scale (diffuse).
IMPLICIT_FLOOR = 1e-3
# Start each implicit solve from phi^n + (dt / dt_prev) x the last step's increment of that
# field (u* - u^n, T^{n+1} - T^n) instead of the right-hand side. Measured on hot_blob
# (2026-12-14): viscosity 3.54 -> 3.00 BiCGSTAB iterations per solve, diffusion 2 -> 1 at
# N = 2500 (steps 3-40); viscosity 7.0 -> 6.3 at N = 40,000 (steps 3-10). Saved in a
# checkpoint (carried_state), so a resumed run continues the same way.
IMPLICIT_EXTRAPOLATE = True


def solution_scale(
    phi: np.ndarray,
    ghost_offset: np.ndarray,
    source: np.ndarray | None,
    dt: float,
    scale: float,
    n: int,
) -> float:
    """sqrt(n) x the largest of |phi|, |ghost_offset|, dt |source| and `scale` (the 2-norm
    of an n-vector of that size), at least 1e-300: the implicit solves' absolute floor."""
    size = max(scale, float(np.max(np.abs(phi), initial=0.0)))
    size = max(size, float(np.max(np.abs(ghost_offset), initial=0.0)))
    if source is not None:
        size = max(size, dt * float(np.max(np.abs(source), initial=0.0)))
    return max(size * math.sqrt(n), 1e-300)


def jacobi_bicgstab(
    product: Callable[[np.ndarray], np.ndarray],
    alpha: float,
    b: np.ndarray,
    x0: np.ndarray,
    inv_diag: np.ndarray,
    rtol: float,
    atol: float,
    maxiter: int,
) -> tuple[np.ndarray, int, int]:
    """Jacobi-preconditioned BiCGSTAB on M x = x - alpha product(x): (x, iterations, info).

    The iteration, stopping tests and return codes of scipy.sparse.linalg.bicgstab (scipy
    1.17: 0, -10 rho breakdown, -11 omega breakdown, maxiter), with its vector work in five
    fused passes per iteration (mps.kernels.operators bicgstab_*) instead of about twenty;
    dots are summed in order (scipy's BLAS dots differ at rounding level). iterations
    counts full iterations, as scipy's callback does.
    """
    bnorm = float(np.linalg.norm(b))
    if bnorm == 0.0:
        return b.copy(), 0, 0
    stop = max(float(atol), rtol * bnorm)
    x = np.array(x0, dtype=np.float64, copy=True)
    r = b - (x - alpha * product(x)) if x.any() else b.copy()
    rtilde = r.copy()
    p, v, phat, shat, t = (np.empty_like(r) for _ in range(5))
    rr = float(r @ r)
    rho = rr
    rhotol = np.finfo(np.float64).eps ** 2
    rho_prev = omega = step = 0.0
    for iteration in range(maxiter):
        if math.sqrt(rr) < stop:
            return x, iteration, 0
        if abs(rho) < rhotol:
            return x, iteration, -10
        beta = 0.0
        if iteration > 0:
            if abs(omega) < rhotol:
                return x, iteration, -11
            beta = (rho / rho_prev) * (step / omega)
        ops.bicgstab_direction(p, r, v, beta, omega, inv_diag, phat, iteration == 0)
        rv, _ = ops.bicgstab_operator(phat, product(phat), alpha, rtilde, v)
        if rv == 0.0:
            return x, iteration, -11
        step = rho / rv
        ss = ops.bicgstab_half_step(r, v, step, inv_diag, shat)
        if math.sqrt(ss) < stop:
            x += step * phat
            return x, iteration, 0
        ts, tt = ops.bicgstab_operator(shat, product(shat), alpha, r, t)
        omega = ts / tt
        rho_prev = rho
        rr, rho = ops.bicgstab_update(x, phat, shat, step, omega, r, t, rtilde)
    return x, maxiter, maxiter


def amg_bicgstab(
    product: Callable[[np.ndarray], np.ndarray],
    alpha: float,
    b: np.ndarray,
    x0: np.ndarray,
    preconditioner: spla.LinearOperator,
    rtol: float,
    atol: float,
    maxiter: int,
) -> tuple[np.ndarray, int, int]:
    """scipy's BiCGSTAB on M x = x - alpha product(x) with `preconditioner`:
    (x, iterations, info), iterations counted as jacobi_bicgstab counts them."""
    n = b.size
    M = spla.LinearOperator((n, n), matvec=lambda x: x - alpha * product(x), dtype=np.float64)
    count = [0]

    def tick(_):
        count[0] += 1

    x, info = spla.bicgstab(
        M, b, x0=x0, rtol=rtol, atol=atol, M=preconditioner, maxiter=maxiter, callback=tick
    )
    return x, count[0], info


class ImplicitSolveError(RuntimeError):
    """An implicit viscosity or diffusion solve did not converge."""


def diffuse(
    stepper: Stepper,
    hood: Neighbourhood,
    phi: np.ndarray,
    ghost_sign: np.ndarray,
    ghost_offset: np.ndarray,
    diffusivity: float,
    dt: float,
    method: str,
    source: np.ndarray | None,
    phase: str,
    laplacian: str,
    tolerance: float = 0.0,
    scale: float = 0.0,
    guess: np.ndarray | None = None,
    preconditioner: ViscousPreconditioner | None = None,
) -> np.ndarray:
    """phi + dt (diffusivity lap phi + source): implicit (backward Euler or Crank-Nicolson,
    `method` of mps.options DIFFUSION_METHODS) or explicit.

    Ghost values are ghost_sign * (mirror @ phi) + ghost_offset, of the same time
    level as the fluid values they reflect. `scale`: the size of the field phi is a part
    of (the speed, for a velocity component), for the implicit solve's absolute floor.
    `guess`: the implicit solve's start (default: the right-hand side). `preconditioner`:
    the implicit solve's reused AMG (mps.viscous_amg; default Jacobi). `laplacian`: which
    Laplacian, one of mps.options.LAPLACIANS (the scheme's viscous or heat one). `tolerance`: the
    implicit solve's relative residual (its own option, MPSOptions.solve_tolerance); `phase`
    names the timer phase only.
    """
    s = stepper.system
    c = s.constants
    if method == "explicit":
        phi_all = np.concatenate([phi, ghost_sign * (hood.mirror @ phi) + ghost_offset])
        with stepper.timer.phase(phase):
            if laplacian != "standard":
                lap = cons.pair_operator(
                    phi_all, hood.pair_laplacians[laplacian], hood.offsets, hood.indices, s.n_fluid
                )
            else:
                lap = ops.laplacian(
                    phi_all,
                    hood.offsets,
                    hood.indices,
                    hood.distances,
                    c.re_laplacian,
                    c.laplacian_coef,
                    s.n_fluid,
                )
            out = phi + dt * diffusivity * lap
            if source is not None:
                out += dt * source
        return out
    L, diag = stepper._fluid_laplacian(hood, laplacian)
    # theta of the implicit solves (mps.options DIFFUSION_METHODS): the new value's share of
    # the Laplacian, 1 (backward Euler) or 1/2 (Crank-Nicolson); alpha is the matrix's.
    theta = IMPLICIT_WEIGHTS[method]
    explicit_alpha = (1.0 - theta) * dt * diffusivity
    alpha = theta * dt * diffusivity
    if not tolerance > 0.0:
        raise ValueError(f"diffuse: tolerance = {tolerance!r}: an implicit solve needs one > 0")
    with stepper.timer.phase(phase):
        nf = L.shape[0]
        # Ghost values are sign * (mirror @ phi) + offset, taken implicitly: the matrix
        # gains alpha * L_fg diag(sign) mirror; the offsets go to the right-hand side.
        rhs = phi.copy()
        if np.any(ghost_offset):
            offsets = np.zeros(L.shape[1])
            offsets[nf:] = ghost_offset
            rhs += alpha * (L @ offsets)
        if explicit_alpha > 0.0:
            # The old value's share: (1 - theta) dt diffusivity lap phi^n, ghosts included.
            rhs += explicit_alpha * (
                L @ np.concatenate([phi, ghost_sign * (hood.mirror @ phi) + ghost_offset])
            )
        if source is not None:
            rhs += dt * source
        # M x = x - alpha [L_ff | L_fg] [x; sign * (mirror @ x)], applied without
        # assembling the product: assembling L + G diag(sign) mirror in Numba each step
        # cost 0.39 s of CPU over the hot_blob N = 2500 run and saved 0.1 s in the solves
        # (2026-12-14). One product with the joined matrix instead of L x + G g saves
        # G's pass over the fluid rows and a sum. (Scaling the matrix to I - alpha L
        # once per solve cost 2.4-3.0 ms at N = 40,000, about what it saved: 0.1 ms per
        # product over the step's 25-30 products, 2026-12-14.)
        mirror = hood.mirror
        joined = np.empty(L.shape[1])

        def product(x, L=L, sign=ghost_sign, joined=joined):
            joined[:nf] = x
            np.multiply(sign, mirror @ x, out=joined[nf:])
            return L @ joined

        # The right-hand side (old value plus the sources) is closer to the answer than
        # the old value: viscosity at N = 40,000 took 7 iterations from it, 8 from u^n
        # (4 and 3 at N = 2500; 2026-12-14). The step passes a better one (see
        # IMPLICIT_EXTRAPOLATE).
        start = rhs if guess is None else guess
        # An absolute floor at the solution's scale: a component that is only round-off
        # (|rhs| ~ 1e-13 beside a speed of 100) cannot reach rtol relative to itself, and
        # BiCGSTAB broke down there (info -10: scipy's breakdown tests are absolute, eps^2,
        # 2026-12-14). IMPLICIT_FLOOR keeps the floor below rtol |rhs| unless the component
        # is under 1e-3 of the field's scale, so ordinary solves stop where they did.
        floor = (
            IMPLICIT_FLOOR * tolerance * solution_scale(phi, ghost_offset, source, dt, scale, nf)
        )
        if preconditioner is None:
            # Jacobi on I - alpha L. (An AMG V-cycle of I - alpha L as the preconditioner
            # stalled BiCGSTAB: 231 and 1000+ iterations at N = 40,000, 2026-12-14; the
            # viscous AMG of mps.viscous_amg is built differently, see there.)
            inv_diag = 1.0 / (1.0 - alpha * L.data[diag])
            out, iterations, info = jacobi_bicgstab(
                product, alpha, rhs, start, inv_diag, tolerance, floor, IMPLICIT_MAXITER
            )
        else:

            def build_matrix():
                sparse = sparsified_laplacian(
                    L, diag, c.re_laplacian, c.laplacian_coef, SPARSE_RADIUS * s.l0
                )
                return folded_matrix(sparse, mirror, ghost_sign, alpha)

            def solve():
                return amg_bicgstab(
                    product,
                    alpha,
                    rhs,
                    start,
                    preconditioner.operator(build_matrix),
                    tolerance,
                    floor,
                    IMPLICIT_MAXITER,
                )

            out, iterations, info = solve()
            if info != 0 and preconditioner.reused:
                # A hierarchy kept from earlier steps that no longer serves: build it on
                # this step's matrix and solve again, before calling the solve failed.
                preconditioner.invalidate()
                out, iterations, info = solve()
            preconditioner.record(iterations)
        stepper.implicit_iterations[phase] = iterations
        if info != 0:
            raise ImplicitSolveError(
                f"{phase}: BiCGSTAB did not reach the relative residual "
                f"{tolerance} in {iterations} iterations (info {info})"
            )
    return out
