"""Fickian particle shifting (Lind et al. 2012) with Taylor-corrected fields."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from mps.kernels import consistent as cons
from mps.kernels import operators as ops
from mps.kernels import shifting as shf

if TYPE_CHECKING:
    from mps.stepper import Neighbourhood, State, Stepper

# Fickian shifting: no particle moves more than this fraction of l0 in one shift
# (a guard for the first steps of a disordered start; Lind et al. 2012 need none).
SHIFT_MAX_FRACTION = 0.2


def shift(stepper: Stepper, new: State, hood: Neighbourhood, dt: float) -> None:
    """Fickian shift of the fluid particles of `new` (Lind et al. 2012), in place.

    Each moved particle's T, u and v are Taylor-corrected, phi += dr . grad phi, with the
    corrected gradient at the unshifted r^{n+1} (without the correction the shift acts as
    numerical diffusion); ghost values come from the step's mirror interpolation.
    C is a particle label and moves unchanged.
    """
    s = stepper.system
    c = s.constants
    nf = s.n_fluid
    dist = ops.pair_distances(new.x, new.y, hood.offsets, hood.indices, nf)
    speed = np.sqrt(new.u * new.u + new.v * new.v)
    dx, dy = shf.fickian_shift(
        new.x,
        new.y,
        speed,
        hood.offsets,
        hood.indices,
        dist,
        s.l0,
        stepper.options.shifting_coefficient,
        dt,
        nf,
        SHIFT_MAX_FRACTION,
    )
    off, idx, cx, cy = cons.corrected_gradient_on_its_pairs(
        new.x, new.y, hood.offsets, hood.indices, dist, c.re_gradient, c.n0_gradient, nf
    )

    def taylor(field_all: np.ndarray) -> np.ndarray:
        gx, gy = cons.pair_gradient(field_all, cx, cy, off, idx, nf)
        return dx * gx + dy * gy

    u_all, v_all = _velocities_everywhere(stepper, hood, new.u, new.v)
    if stepper.scheme.energy:
        new.T = new.T + taylor(np.concatenate([new.T, stepper.ghost_temperature(hood, new.T)]))
    new.u = new.u + taylor(u_all)
    new.v = new.v + taylor(v_all)
    new.x = new.x.copy()
    new.y = new.y.copy()
    new.x[:nf] += dx
    new.y[:nf] += dy


def _velocities_everywhere(stepper, hood: Neighbourhood, u: np.ndarray, v: np.ndarray):
    ug, vg = stepper.ghost_velocity(hood, u, v)
    return np.concatenate([u, ug]), np.concatenate([v, vg])
