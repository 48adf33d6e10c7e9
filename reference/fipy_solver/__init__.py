"""FiPy finite-volume reference: Boussinesq convection in primitive variables.

The scene is read through `reference.grid.grid_problem`; this package builds the
mesh (`fipy.Grid2D`), the variables with their wall conditions
(`CellVariable.constrain`; insulated and free-slip walls are FiPy's natural
zero-flux condition) and every implicit operator from FiPy terms: the Laplacian
of T, u, v with their walls (`DiffusionTerm`) and the pinned pressure-correction
Laplacian (`DiffusionTerm` plus an `ImplicitSourceTerm` pin). Their matrices and
boundary vectors are taken from FiPy once; the Crank-Nicolson matrices
I/dt - D/2 L formed from them are factorised once per distinct dt with
`scipy.sparse.linalg.splu` (FiPy's own LU solver refactorises at every solve:
234 s at 200 x 200). The explicit parts (advection, gradients, divergence) are
vectorised numpy on the (ny, nx) cell arrays, which are FiPy's cell order.

Method (collocated cell-centred finite volume, second order in space and time):
- temperature and momentum: Crank-Nicolson diffusion, second-order Adams-Bashforth
  (AB2, variable step) for advection, which is central and in flux form with the
  divergence-free face velocities; buoyancy Pr Ra (T - B C) e_y at t + dt/2 from
  the new temperature and composition;
- incremental pressure-correction projection: a provisional velocity with the old
  pressure gradient, Rhie-Chow face velocities, a pinned Neumann Poisson equation
  for the correction (its compact operator makes the face velocities divergence
  free to round-off), then cell velocities and pressure corrected. The cell
  pressure gradient is central inside and second-order one-sided in the wall
  cells, so a hydrostatic pressure (quadratic for T = y) is balanced exactly;
- composition C: no diffusion; a TVD scheme (van Leer limiter, or first-order
  upwind on request) in flux form with two-stage SSP Runge-Kutta, advected by the
  divergence-free face velocities at t + dt/2. It conserves the integral of C to
  round-off and keeps 0 <= C <= 1; its numerical diffusion is what comparisons see.
- time step: dt = (event interval) / k, k from the ladder 1, 2, 3, 4, 6, 8, 12, ...,
  the smallest that keeps the advective Courant number max(|u|/dx + |v|/dy) dt,
  extrapolated to the end of the step, <= cfl. Every output and diagnostics time
  is hit exactly and the matrices are refactorised only when k changes (a few
  times while a flow spins up; hot_blob at 200 x 200 keeps k = 1 throughout).

Measured on 2026-12-14 (2 cores shared with other jobs, load 2-4): hot_blob to
t = 0.005 at 200 x 200 in 20-41 s (500 steps, 3 factorisations); RMS difference
of T from reference.projection at 200 x 200: 2.4e-5.

What is FiPy's and what is this project's: FiPy makes the mesh and the variables
with their wall conditions and assembles the implicit operators' matrices and
boundary vectors (`operators`, FiPy imported through `fipy_import`). The rest is
this project's: the Crank-Nicolson matrices and their splu factorisations
(`operators`), the advection, limiter, gradient and divergence stencils
(`stencils`), the step with its projection (`solver`), the options (`options`),
and the step ladder and the run on the run driver mps.driver (`run`).
"""

from reference.fipy_solver.fipy_import import import_fipy
from reference.fipy_solver.options import FipyOptionError, resolve_options
from reference.fipy_solver.run import FipyRun, run_fipy

__all__ = ["FipyOptionError", "FipyRun", "import_fipy", "resolve_options", "run_fipy"]
