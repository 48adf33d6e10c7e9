"""The composition C of the projection solver: limited flux-form advection, no diffusion.

dC/dt + div(u C) = 0 on the cell centres of the MAC grid, with the solver's face
velocities (the package docstring gives the scheme and why). `CompositionTransport`
holds C, padded and double-buffered, and advances it by one SSP Runge-Kutta 3 step
with face velocities given for the step's start and the step before: the solver's
step calls it with its velocity history, a test with a prescribed velocity field.
`composition_step_limit` is the step size that keeps the update bounded.
"""

from __future__ import annotations

import math

import numpy as np

from reference.projection.mac_kernels import composition_stage_kernel, fill_composition_ghosts

# The TVD Courant limit of forward Euler with MUSCL and the monotonised-central limiter
# (the SSP Runge-Kutta 3 stages are convex combinations of such steps, SSP coefficient 1):
# dt (max|u| / hx + max|v| / hy) <= 1/2 keeps every cell a convex combination of its
# neighbours (the package docstring has the argument).
COMPOSITION_CFL = 0.5
COMPOSITION_METHOD = (
    "non-diffusing C at cell centres: conservative flux form with the MAC face velocities, "
    "MUSCL reconstruction with the monotonised-central limiter, SSP Runge-Kutta 3 "
    "(Shu-Osher) with the face velocities at the stage times extrapolated linearly from "
    "the last two steps; dt (max|u|/dx + max|v|/dy + growth dt) <= 1/2; zero-gradient "
    "ghosts, zero wall flux; buoyancy Pr Ra (T - B C) at t + dt/2 on the v faces"
)
# The Shu-Osher form: stage k is keep_k C^n + weight_k (C_k + dt L(C_k, t + offset_k dt)).
SSP_RK3_STAGES = ((0.0, 1.0, 0.0), (0.75, 0.25, 1.0), (1.0 / 3.0, 2.0 / 3.0, 0.5))


def composition_step_limit(rate: float, rate_growth: float, cfl: float = COMPOSITION_CFL) -> float:
    """The largest dt with dt (rate + rate_growth dt) <= cfl.

    rate = max|u|/hx + max|v|/hy now; rate_growth bounds how fast the extrapolated stage
    velocities can exceed it (max|u^n - u^(n-1)|/hx + ..., per unit time), so the
    Courant number of every stage, up to t + dt, stays within cfl.
    """
    if rate_growth <= 0.0:
        return math.inf if rate <= 0.0 else cfl / rate
    return 2.0 * cfl / (rate + math.sqrt(rate * rate + 4.0 * rate_growth * cfl))


def pad_face_velocity(u_faces: np.ndarray, v_faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """u on all vertical faces (ny, nx + 1) and v on all horizontal faces (ny + 1, nx) in
    the solver's padded layout (mac_kernels), the ghost rows and columns zero."""
    ny, nx_faces = u_faces.shape
    nx = nx_faces - 1
    if v_faces.shape != (ny + 1, nx):
        raise ValueError(
            f"v_faces: shape {v_faces.shape}; with u_faces {u_faces.shape} it must be "
            f"{(ny + 1, nx)}"
        )
    Uf = np.zeros((ny + 2, nx + 1))
    Vf = np.zeros((ny + 1, nx + 2))
    Uf[1:-1] = u_faces
    Vf[:, 1:-1] = v_faces
    return Uf, Vf


class CompositionTransport:
    """C at the cell centres, advanced by SSP-RK3 steps of the limited flux form.

    `C` is a read-only view of the current buffer (the step after next overwrites it:
    copy to keep). A step allocates nothing.
    """

    def __init__(self, C0: np.ndarray, hx: float, hy: float) -> None:
        ny, nx = C0.shape
        self.hx, self.hy = float(hx), float(hy)
        self._Cg = [np.zeros((ny + 2, nx + 2)) for _ in range(2)]
        self._stages = [np.zeros((ny + 2, nx + 2)) for _ in range(2)]
        self._flux_south = np.zeros(nx + 2)
        self._Cg[0][1:-1, 1:-1] = C0
        fill_composition_ghosts(self._Cg[0])

    @property
    def C(self) -> np.ndarray:
        return self._Cg[0][1:-1, 1:-1]

    @property
    def padded(self) -> np.ndarray:
        """The current C with its ghosts (the layout of the solver's padded T)."""
        return self._Cg[0]

    def step(
        self,
        dt: float,
        Uf: np.ndarray,
        Vf: np.ndarray,
        Uf_prev: np.ndarray,
        Vf_prev: np.ndarray,
        extrapolation: float,
    ) -> None:
        """Advance by dt; the velocity at t + s dt is Uf + s extrapolation (Uf - Uf_prev).

        Uf, Vf: the padded face velocity at the step's start (zero on the walls);
        Uf_prev, Vf_prev: at the start of the previous step; extrapolation: dt over the
        previous step's length (0 without a previous step, or for a steady field).
        """
        C_now, C_next = self._Cg
        stage_in = C_now
        outputs = (self._stages[0], self._stages[1], C_next)
        for (keep, weight, offset), out in zip(SSP_RK3_STAGES, outputs, strict=True):
            composition_stage_kernel(
                stage_in, C_now, Uf, Uf_prev, Vf, Vf_prev, offset * extrapolation, dt,
                self.hx, self.hy, keep, weight, self._flux_south, out,
            )  # fmt: skip
            stage_in = out
        self._Cg.reverse()
