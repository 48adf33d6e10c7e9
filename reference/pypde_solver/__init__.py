"""py-pde reference: Boussinesq convection in vorticity-streamfunction form.

An independent formulation of the same scene (../shared/DESIGN.md section 5):
vorticity omega = dv/dx - du/dy and temperature T live at the cell centres of
py-pde's `CartesianGrid`; the streamfunction psi (u = dpsi/dy, v = -dpsi/dx)
solves lap psi = -omega with psi = 0 on every wall.

    d omega/dt = -u.grad omega + Pr lap omega + Pr Ra dT/dx
    dT/dt      = -u.grad T     + lap T

py-pde steps the state: its explicit fixed-step stepper (the one its `solve()`
builds; forward Euler by default, or classical RK4) advances it from one of the
scene's times to the next (hit exactly: dt divides them), and the run driver
(mps.driver) samples the diagnostics and snapshots there and moves the run bar. The
right-hand side is Numba. With option
backend = "numba" py-pde compiles the whole stepper at every run (10-50 s) and
its steps were slower too (hot_blob at 200, RK4: 219 s against 131 s, measured
2026-12-14 under the same load); the default "numpy" backend drives the same
compiled right-hand side from py-pde's Python loop. The
streamfunction solve inside it is a fast sine transform along y (scipy.fft
DST-II) with tridiagonal solves along x factorised once, reached from compiled
code through `numba.objmode`.

Walls (cell-centred: each wall lies half a cell from the first centre):
- psi = 0 on every wall.
- no-slip: the wall vorticity is Thom's formula for a wall half a cell away,
  omega_w = -8 psi_1 / h^2 (from psi(h/2) = psi_nn(0) h^2/8 when psi = psi_n = 0).
  The streamfunction solve must then see the wall's curvature: psi_nn = -omega_w
  at a no-slip wall, so the Dirichlet ghost is -psi_1 - omega_w h^2/4, with
  omega_w extrapolated (quadratically) from the interior vorticity. The plain
  ghost -psi_1 assumes psi_nn = 0 there; its O(h^2) error in psi_1, divided by
  h^2 in the wall formula, is what made the Thom scheme only first order.
  Tangential velocity in the first cell uses the cubic ghost 2 psi_1 - psi_2/9
  (psi = psi_n = 0 at the wall).
- free-slip: omega = 0 on the wall, psi odd about it (ghost -psi_1, omega ghost -omega_1).
- fixed temperature: ghost 2 T_w - T_1 for diffusion, a one-sided second-order
  gradient (T_2 + 3 T_1 - 4 T_w)/(3h) in the first cell for advection and buoyancy.
- insulated: ghost T_1 (dT/dn = 0 at the wall).

Pressure is not computed: `p` is NaN and the run says so in its attributes.

Measured (2026-12-14, tests/verification/test_pypde.py): RMS error of T on
hot_blob at t = 0.005 against the projection solver at 400: 5.23e-3 (50),
1.27e-3 (100), 3.07e-4 (200), order 2.05; with the plain ghost
("thom-first-order", the prototype's treatment) 8.4e-3 (32), 3.4e-3 (64), order 1.3,
and unstable at 128 at the default dt.

Modules: `options` (the options and their check), `kernels` (the Numba right-hand
side and wall treatment), `streamfunction` (the fast streamfunction solve),
`equation` (the py-pde PDE class), `run` (PypdeRun, py-pde's stepper on the run
driver, with the time step and the run dataset; run_pypde).
"""

from reference.pypde_solver.options import PypdeOptionError, check_options
from reference.pypde_solver.run import PypdeRun, run_pypde

__all__ = ["PypdeOptionError", "PypdeRun", "check_options", "run_pypde"]
