"""Second-order staggered-grid (MAC) projection solver for 2-D Boussinesq convection.

Equations (nondimensional, ../shared/REFERENCE_VALUES.md):
    du/dt + u.grad u = -grad p + Pr lap u + Pr Ra T e_y,   dT/dt + u.grad T = lap T,
    div u = 0.

Discretisation
- MAC grid: T and p at cell centres, u on vertical faces, v on horizontal
  faces. Normal velocity is zero on every wall; the tangential velocity and a
  fixed wall temperature enter through ghost cells (antisymmetric ghost for a
  Dirichlet value, symmetric ghost for free slip or an insulated wall).
- Advection: centred, conservative (divergence form), second order; on the
  MAC grid it conserves kinetic energy for divergence-free velocity.
- Time (scheme "ab2cn", the default): variable-step Adams-Bashforth 2 for
  advection, Crank-Nicolson for viscosity, conduction and buoyancy (T at
  t + dt/2 from the new and old temperatures); incremental pressure projection
  with the rotational update (Brown, Cortez & Minion 2001). "ab3cn" uses
  Adams-Bashforth 3 for advection (still second order overall; measured no
  more accurate on hot_blob, where the time error is not advective).
- Solves: every implicit operator on a rectangle is separable and each 1-D
  factor, with these boundary conditions, is diagonalised by one of the
  discrete sine/cosine transforms (scipy.fft):
    cell-centred, Dirichlet/Dirichlet  -> DST-II   Neumann/Neumann -> DCT-II
    cell-centred, Dirichlet/Neumann    -> DST-IV   Neumann/Dirichlet -> DCT-IV
    face-centred normal velocity (zero at both walls) -> DST-I.
  So every wall combination (no-slip/free-slip, fixed/insulated) is solved
  exactly and no sparse factorisation is needed. By default ("solve" =
  "tridiagonal") one axis is transformed and each mode is a tridiagonal system
  along the other (Thomas algorithm): x is transformed for T, v and p, y for u
  (a cell transform instead of u's DST-I, which costs about 1.5 times as much).
  The LU factors depend only on dt, which between events takes few values, so
  they are cached per dt. "transform" transforms both axes (same result to
  round-off, measured 1e-14).
- Cost: a step is 8 in-place 1-D transforms (about 60 % of its time at
  200 x 200, profiled 2026-12-14), 4
  tridiagonal sweeps and 4 fused Numba passes over the grid (advection with
  the right-hand sides, divergence, correction); the fields are stored padded
  with their ghost and wall values, double-buffered, so that no loop branches
  and no step allocates. Diagnostics are one pass, at the diagnostics times.
- The pressure is pure Neumann: the zero (constant) mode is set to zero, so
  the mean pressure is zero. The initial pressure is the projection of the
  initial buoyancy (u = 0 at t = 0).
- Step size: dt = cfl / (max|u|/dx + max|v|/dy), at most `dt_growth` times
  the previous limit, shrunk so that output and diagnostics times are hit
  exactly (equal steps between events). From rest the first step is 1 % of
  the advective estimate, so the start-up acceleration is resolved.

The reported pressure is the projection's p^{n-1/2} (half a step behind the
fields it is stored with). Composition is not computed: such scenes are
refused (reference.grid.UnsupportedScene).

Modules: `options` (the options and their check), `separable` (the DST/DCT and
tridiagonal solves of the implicit operators), `mac_kernels` (the Numba passes over
the padded MAC grid), `solver` (ProjectionSolver: state, step, step size,
diagnostics), `run` (ProjectionRun, the solver on the run driver mps.driver, with the
run dataset; run_projection).
"""

from reference.projection.options import SOLVER_NAME, ProjectionOptionError, check_options
from reference.projection.run import ProjectionRun, run_projection
from reference.projection.solver import ProjectionSolver, adams_bashforth_weights

__all__ = [
    "SOLVER_NAME",
    "ProjectionOptionError",
    "ProjectionRun",
    "ProjectionSolver",
    "adams_bashforth_weights",
    "check_options",
    "run_projection",
]
