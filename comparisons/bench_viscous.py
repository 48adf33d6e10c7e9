"""Benchmark of preconditioners for the implicit viscous solve in the Stokes limit (a benchmark,
not a test; part of `make bench`).

On `rayleigh_taylor` with the stokes preset (the composition study's MPS method closest to the
reference) the viscous solve takes 60-80 % of every step, and its Jacobi-preconditioned
BiCGSTAB needs more iterations as the particles get finer (about 45-55 at N = 2,500 and 70-90
at 10,000, reports/bench/mps.md). This measures, on the assembled viscous matrix of one step
(v component, M = I - dt Pr L with the mirror ghosts folded in), what a preconditioner whose
iterations do not grow with resolution would buy:

- `jacobi`: the run's own iteration (mps.diffusion.jacobi_bicgstab), on the assembled matrix
  and its diagonal;
- `amg`: scipy's BiCGSTAB preconditioned by one V-cycle of pyamg's smoothed aggregation of M
  (`symmetry="nonsymmetric"`: the folded ghosts make M non-symmetric);
- `amg sparse`: the same V-cycle on a sparsified M, which keeps only the pairs within
  SPARSE_RADIUS l0, scaled per row to keep the second moment sum_j M_ij r_ij^2 (the part that
  makes the Laplacian) and the row sum (the walls' share): a cheaper hierarchy of the same
  operator;
- `amg stale`: `amg sparse` with the hierarchy built STALE_STEPS steps earlier, as a solver that
  rebuilt it only now and then would use.

Set-up and solve are timed apart; a hierarchy that is reused for many steps costs its set-up
once. Wall times on whatever else the machine runs (the bench records its load).
"""

from __future__ import annotations

import time

import numpy as np
import pyamg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mps.diffusion import jacobi_bicgstab
from mps.options import MPSOptions
from mps.scene import load_scene

SCENE = "rayleigh_taylor"
WARMUP_STEPS = 20
STALE_STEPS = 20
SPARSE_RADIUS = 3.0  # in l0; measured 1.5 / 2.1 / 3.0: 10 / 7 / 4-5 iterations at N = 10,000


def _viscous_matrix(stepper, state, dt: float) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """The v component's assembled viscous matrix at `state`, and the fluid positions."""
    hood = stepper.find_neighbours(state)
    L, _ = stepper._fluid_laplacian(hood)
    nf = L.shape[0]
    sign = stepper.system.ghosts.sign_v
    folded = L[:, :nf] + L[:, nf:] @ sp.diags(sign) @ hood.mirror
    alpha = dt * stepper.scheme.Pr
    return (sp.identity(nf) - alpha * folded).tocsr(), state.x[:nf], state.y[:nf]


def sparsified(M: sp.csr_matrix, x: np.ndarray, y: np.ndarray, radius: float) -> sp.csr_matrix:
    """M with only the off-diagonal pairs within `radius` (a length), each row's kept entries
    scaled to keep its second moment sum_j M_ij |r_ij|^2, and its diagonal set to keep its
    row sum."""
    coo = M.tocoo()
    i, j, w = coo.row, coo.col, coo.data
    off = i != j
    r2 = (x[i] - x[j]) ** 2 + (y[i] - y[j]) ** 2
    keep = off & (r2 < radius * radius)
    n = M.shape[0]
    moment_all = np.bincount(i[off], w[off] * r2[off], n)
    moment_kept = np.bincount(i[keep], w[keep] * r2[keep], n)
    has = moment_kept != 0.0
    scale = np.ones(n)
    scale[has] = moment_all[has] / moment_kept[has]
    kept = sp.csr_matrix((w[keep] * scale[i[keep]], (i[keep], j[keep])), shape=M.shape)
    row_sum = np.asarray(M.sum(axis=1)).ravel()
    diagonal = row_sum - np.asarray(kept.sum(axis=1)).ravel()
    return (kept + sp.diags(diagonal)).tocsr()


def _amg_solve(M, b, rtol, hierarchy) -> tuple[int, float]:
    """BiCGSTAB on M b with one V-cycle of `hierarchy` as the preconditioner: (iterations, s)."""
    count = [0]

    def callback(_):
        count[0] += 1

    t0 = time.perf_counter()
    _, info = spla.bicgstab(
        M, b, x0=b, rtol=rtol, M=hierarchy.aspreconditioner(cycle="V"), callback=callback
    )
    seconds = time.perf_counter() - t0
    return (count[0] if info == 0 else -1), seconds


def measure_preconditioners(n: int) -> dict[str, float]:
    """One row: the viscous solve of one rayleigh_taylor step at N = n with each
    preconditioner (module docstring)."""
    from mps.run import prepare

    options = MPSOptions.from_dict({"method": "stokes", "particles": n, "arrangement": "hex"})
    stepper = prepare(load_scene(SCENE), options)
    rtol = options.solve_tolerance("viscosity")
    state = stepper.initial_state()
    for _ in range(WARMUP_STEPS):
        state = stepper.step(state, stepper.stable_dt(state))
    dt = stepper.stable_dt(state)
    M0, x0, y0 = _viscous_matrix(stepper, state, dt)
    stale = pyamg.smoothed_aggregation_solver(
        sparsified(M0, x0, y0, SPARSE_RADIUS * stepper.system.l0), symmetry="nonsymmetric"
    )
    for _ in range(STALE_STEPS):
        state = stepper.step(state, dt)
    M, x, y = _viscous_matrix(stepper, state, dt)
    # A right-hand side like the step's: the velocity with a little of every scale in it.
    rng = np.random.default_rng(0)
    b = state.v + 1e-3 * float(np.abs(state.v).max()) * rng.standard_normal(M.shape[0])
    alpha = dt * stepper.scheme.Pr
    identity_part = M.diagonal()
    t0 = time.perf_counter()
    _, jacobi_its, info = jacobi_bicgstab(
        lambda z: (z - M @ z) / alpha, alpha, b, b, 1.0 / identity_part, rtol, 0.0, 5000
    )
    jacobi_s = time.perf_counter() - t0
    row: dict[str, float] = {
        "particles": stepper.system.n_fluid,
        "viscous_number": alpha / stepper.system.l0**2,
        "jacobi_iterations": jacobi_its if info == 0 else -1,
        "jacobi_solve_ms": 1e3 * jacobi_s,
    }
    for name, matrix in (
        ("amg", M),
        ("amg_sparse", sparsified(M, x, y, SPARSE_RADIUS * stepper.system.l0)),
    ):
        t0 = time.perf_counter()
        hierarchy = pyamg.smoothed_aggregation_solver(matrix, symmetry="nonsymmetric")
        row[f"{name}_setup_ms"] = 1e3 * (time.perf_counter() - t0)
        its, seconds = _amg_solve(M, b, rtol, hierarchy)
        row[f"{name}_iterations"] = its
        row[f"{name}_solve_ms"] = 1e3 * seconds
    its, seconds = _amg_solve(M, b, rtol, stale)
    row["amg_stale_iterations"] = its
    row["amg_stale_solve_ms"] = 1e3 * seconds
    return row


def markdown(rows: list[dict[str, float]]) -> list[str]:
    """The bench page's section."""
    lines = [
        "## Preconditioners for the viscous solve in the Stokes limit "
        "(rayleigh_taylor, stokes preset)",
        "",
        f"One viscous solve (v component) after {WARMUP_STEPS + STALE_STEPS} steps from rest, "
        "on the assembled matrix, to the preset's tolerance (comparisons.bench_viscous: "
        "Jacobi is the run's own; AMG one pyamg V-cycle per application; sparse: the pairs "
        f"within {SPARSE_RADIUS:g} l0 with the second moment and row sums kept; stale: that "
        f"hierarchy built {STALE_STEPS} steps earlier). -1: did not converge.",
        "",
        "| N | dt Pr / l0^2 | Jacobi its | Jacobi solve (ms) | AMG set-up (ms) | AMG its | "
        "AMG solve (ms) | sparse set-up (ms) | sparse its | sparse solve (ms) | stale its | "
        "stale solve (ms) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['particles']} | {r['viscous_number']:.0f} | {r['jacobi_iterations']} | "
            f"{r['jacobi_solve_ms']:.1f} | {r['amg_setup_ms']:.1f} | {r['amg_iterations']} | "
            f"{r['amg_solve_ms']:.1f} | {r['amg_sparse_setup_ms']:.1f} | "
            f"{r['amg_sparse_iterations']} | {r['amg_sparse_solve_ms']:.1f} | "
            f"{r['amg_stale_iterations']} | {r['amg_stale_solve_ms']:.1f} |"
        )
    return lines
