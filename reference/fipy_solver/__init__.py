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
234 s at 200 x 200). The explicit parts of T, u, v (advection, gradients,
divergence) are vectorised numpy on the (ny, nx) cell arrays, which are FiPy's
cell order. The composition C is FiPy's throughout: an equation of FiPy terms
that FiPy builds and solves at every step (`composition`), so it checks the
projection solver's composition with a scheme written independently of it.

Method (collocated cell-centred finite volume, second order in space and time):
- temperature and momentum: Crank-Nicolson diffusion, second-order Adams-Bashforth
  (AB2, variable step) for advection, which is central and in flux form with the
  divergence-free face velocities; buoyancy Pr Ra (T - B C) e_y at t + dt/2 from
  the new temperature and composition, on the faces normal to y the mean of the two
  cells; in the cells T's part is its cell value and C's part (a step) is balanced
  force: the reconstruction of its face values that the cell pressure gradient is of
  the compact face gradients (the mean of a cell's two faces; in a wall cell the
  linear extrapolation of its two interior faces);
- incremental pressure-correction projection in rotational form: a provisional
  velocity with the old pressure gradient, Rhie-Chow face velocities (the mean of the
  cells' velocities without pressure gradient and buoyancy, plus both compact on the
  face, times the coefficient 1/(1/dt + 2 Pr (1/dx^2 + 1/dy^2)), not dt), a pinned
  Neumann Poisson equation for the correction (its compact operator makes the face
  velocities divergence free to round-off), then cell velocities corrected and the
  pressure by phi - (Pr/2) div(u*). The cell pressure gradient is the reconstruction
  of the compact face gradients: central inside and second-order one-sided in the
  wall cells, so a hydrostatic pressure (quadratic for T = y) is balanced exactly,
  and so is one with a sharp C step. Why each of these (`solver`): on
  rayleigh_taylor (steps 2000 times a cell's viscous time at 64 cells per unit)
  the cell buoyancy, the coefficient dt and the plain incremental update each moved
  the first vrms maximum. Measured at 32 cells per unit (reference.projection:
  0.0032877 at t = 208.5): 0.0037431 at t = 185.3 with all three, 0.0018096 at
  t = 294.1 with the balanced force alone, 0.0033839 at t = 194.9 without the
  rotational update, 0.0033080 at t = 208.2 without the balanced force, and
  0.0032910 at t = 209.1 with none of them; the rotational update with the
  coefficient dt blows up in three steps (Courant number 31 at t = 0.25);
- composition C: no diffusion; the CellVariable C in
  `TransientTerm() + VanLeerConvectionTerm(coeff=face velocity) == 0`, the face
  velocity a rank-1 FaceVariable holding the divergence-free face velocities
  extrapolated to t + dt/2, no constraint (FiPy's natural zero wall flux). FiPy's
  TVD terms are explicit only: its face value is the upwind value plus half the
  limited (monotonised-central) slope times (h - |u| dt), a one-step limited
  Lax-Wendroff form with its own time correction, so it takes one step with the
  mid-step velocity, not a Runge-Kutta around it. Option composition_limiter =
  "upwind" takes the implicit `UpwindConvectionTerm` instead. Measured on
  heavy_layer at 32 x 32 to t = 0.1 (111 steps): the integral of C kept to 1.5e-16,
  min C >= 0 exactly, max C 1 + 4.4e-13, which is the coupled face velocities'
  round-off divergence (1e-13; with a velocity divergence-free to 1.8e-15 FiPy's
  term keeps max C = 1 exactly); its numerical diffusion is what comparisons see.
- time step: dt = (event interval) / k, k from the ladder 1, 2, 3, 4, 6, 8, 12, ...,
  the smallest that keeps the advective Courant number max(|u|/dx + |v|/dy) dt,
  extrapolated to the end of the step, <= cfl. Every output and diagnostics time
  is hit exactly and the matrices are refactorised only when k changes (a few
  times while a flow spins up; hot_blob at 200 x 200 keeps k = 1 throughout).

Measured on 2026-12-14 (2 cores shared with other jobs, load 2-4): hot_blob to
t = 0.005 at 200 x 200 in 20-41 s (500 steps, 3 factorisations); RMS difference
of T from reference.projection at 200 x 200: 2.4e-5.

Measured on 2026-12-17 (load 2.5-3.4 on 2 cores; two runs each), heavy_layer to
t = 0.1: FiPy's composition step costs 12-13 ms at 32 x 32 and 23-33 ms at 64 x 64
(the numpy TVD scheme it replaced: 0.7-0.8 and 1.1-1.4 ms); at 64 x 64 about 40 %
of it is the Python loop over the faces in FiPy's explicit-term assembly
(fipy.tools.vector.putAdd), the rest FiPy's variable updates, matrix assembly and
LU solve. The whole run takes 2.8-3.0 s at 32 x 32 and 3.7-5.2 s at 64 x 64 (was
1.8-2.2 s and 1.0-1.1 s). L1 difference of C from reference.projection at t = 0.1
(integral of |C - C_projection|): 9.7e-4 at 32 x 32 and 8.6e-4 at 64 x 64 (the
numpy scheme: 1.15e-3 and 9.8e-4); kinetic energy 199.8 and 206.8 (the numpy
scheme: 199.3 and 206.5; projection 200.0 and 209.5). With the balanced-force
coupling (2026-12-18): L1 8.3e-4 and 7.5e-4, kinetic energy 202.5 and 208.4; on
hot_blob at 200 x 200 the RMS difference of T from reference.projection is 3.04e-5
(2.99e-5 before it on this date).

Measured on 2026-12-18 (load about 3 on 2 cores), rayleigh_taylor: first vrms
maximum 0.0031261 at t = 207.40 at 64 cells per unit (58 x 64; published 0.0031 at
t = 208.99; reference.projection 0.0031221 at t = 207.20), second 0.001339 at
t = 434.5 (reference.projection 0.001341 at t = 432.0); vrms within 1.3 % of
reference.projection's at every diagnostics time to t = 2000. Wall time to t = 400:
25-45 s at 32 and 65 s at 64 cells per unit; to t = 2000 at 64: 454 s.

What is FiPy's and what is this project's: FiPy makes the mesh and the variables
with their wall conditions and assembles the implicit operators' matrices and
boundary vectors (`operators`, FiPy imported through `fipy_import`), and it
carries the composition: its convection term, assembly and LU solve (`composition`
only fills the face velocity and reads C back). The rest is this project's: the
Crank-Nicolson matrices and their splu factorisations (`operators`), the
advection, gradient and divergence stencils of T, u, v (`stencils`), the step with
its projection and the mid-step face velocity (`solver`), the options (`options`),
and the step ladder and the run on the run driver mps.driver (`run`).
"""

from reference.fipy_solver.fipy_import import import_fipy
from reference.fipy_solver.options import FipyOptionError, resolve_options
from reference.fipy_solver.run import FipyRun, run_fipy

__all__ = ["FipyOptionError", "FipyRun", "import_fipy", "resolve_options", "run_fipy"]
