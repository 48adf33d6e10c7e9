"""Second-order staggered-grid (MAC) projection solver for 2-D Boussinesq convection.

Equations (nondimensional, ../shared/REFERENCE_VALUES.md):
    du/dt + u.grad u = -grad p + Pr lap u + Pr Ra (T - B C) e_y,   dT/dt + u.grad T = lap T,
    dC/dt + u.grad C = 0,   div u = 0,
with C the non-diffusing composition of the scene's [[composition]] regions and B its
buoyancy_ratio (B > 0 heavy, B < 0 light material); without composition the C terms
are absent.

Discretisation
- MAC grid: T and p at cell centres, u on vertical faces, v on horizontal
  faces. Normal velocity is zero on every wall; the tangential velocity and a
  fixed wall temperature enter through ghost cells (antisymmetric ghost for a
  Dirichlet value, symmetric ghost for free slip or an insulated wall).
- Advection: centred, conservative (divergence form), second order; on the
  MAC grid it conserves kinetic energy for divergence-free velocity.
- Composition (module `composition`): C at the cell centres in flux form,
  dC/dt = -div(u C_face), with the MAC face velocities, so the integral of C is
  constant to round-off (zero flux through every wall: u.n = 0 there). C_face is the
  upwind cell's MUSCL value C +- s/2 with the monotonised-central slope
  s = minmod(2 a, (a + b)/2, 2 b) of its one-sided differences a, b (zero-gradient
  ghosts: s = 0 in a wall cell, as C has no wall condition). MC over van Leer: both
  have the same TVD limit; on the time-reversed swirl MC's L1 error is 16-45 % smaller
  on a smooth bump and 11-14 % on a disc (tests), and it needs no division. Time: SSP
  Runge-Kutta 3 (Shu-Osher), stages at t, t + dt, t + dt/2, each a forward-Euler step
  of the limited scheme; the stage face velocities are extrapolated linearly from
  u^n and u^(n-1) (C is advanced before the momentum step, which needs C^(n+1)), so
  the coupled step stays second order (measured 1.96). Bounded: with div u = 0 each
  forward-Euler stage writes a cell as itself plus sum_f c_f (C_neighbour - C), every
  c_f in [0, dt |u_f| / h] (the MC slope ratio psi(r) and psi(r)/r lie in [0, 2]), so
  the update is a convex combination of C and its neighbours when
  dt (max|u|/dx + max|v|/dy) <= 1/2; the SSP stages are convex combinations of such
  steps. C stays in [0, 1] to round-off (that of the projected velocity's divergence).
  The cfl option (default 0.6) exceeds 1/2, so with composition the step also keeps
  dt (rate + growth dt) <= 1/2, growth bounding how fast the extrapolated stage
  velocities' rate can exceed the current one (composition_step_limit).
  The buoyancy uses T - B C exactly as T alone is used otherwise: on the v faces, the
  mean of the two cells and of the step's old and new field (time t + dt/2).
- What a scene does not need is skipped: without [[composition]] no C is stored or
  advanced (the results are those of the solver without composition, bit for bit); a
  temperature that cannot change (uniform, insulated walls or walls at that value:
  Scene.needs().temperature) has no energy equation, T stays its initial value, and
  the run file says so (attribute energy_equation).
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
- Cost: a step (without composition) is 8 in-place 1-D transforms (about 60 % of its time at
  200 x 200, profiled 2026-12-14), 4
  tridiagonal sweeps and 4 fused Numba passes over the grid (advection with
  the right-hand sides, divergence, correction); the fields are stored padded
  with their ghost and wall values, double-buffered, so that no loop branches
  and no step allocates. Composition adds 3 stage passes, one for T - B C and two
  maxima. Diagnostics are one pass, at the diagnostics times.
- The pressure is pure Neumann: the zero (constant) mode is set to zero, so
  the mean pressure is zero. The initial pressure is the projection of the
  initial buoyancy (u = 0 at t = 0).
- Step size: dt = cfl / (max|u|/dx + max|v|/dy), at most `dt_growth` times
  the previous limit, shrunk so that output and diagnostics times are hit
  exactly (equal steps between events). From rest the first step is 1 % of
  the advective estimate, so the start-up acceleration is resolved.

The reported pressure is the projection's p^{n-1/2} (half a step behind the
fields it is stored with). With composition the run file has C at the output times and
the diagnostics composition_spread_area and composition_max (reference.grid, as the
FiPy reference records them). Every scene feature is computed; none is refused.

Modules: `options` (the options and their check), `separable` (the DST/DCT and
tridiagonal solves of the implicit operators), `mac_kernels` (the Numba passes over
the padded MAC grid), `composition` (CompositionTransport: C and its SSP-RK3 step;
the composition step limit), `solver` (ProjectionSolver: state, step, step size,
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
