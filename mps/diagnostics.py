"""The MPS run's diagnostics of a state (DESIGN section 7), each computed only if named."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from mps.kernels import operators as ops
from mps.wall_flux import wall_nusselt_fit

if TYPE_CHECKING:
    from mps.stepper import State, Stepper


def state_diagnostics(stepper: Stepper, state: State, names: tuple[str, ...]) -> dict[str, float]:
    s = stepper.system
    c = s.constants
    nf = s.n_fluid
    area = s.particle_area
    out: dict[str, float] = {}
    speed2 = state.u * state.u + state.v * state.v
    vrms = float(np.sqrt(speed2.mean())) if speed2.size else 0.0
    if "kinetic_energy" in names:
        out["kinetic_energy"] = float(0.5 * speed2.sum() * area)
    if "vrms" in names:
        out["vrms"] = vrms
    if "max_speed" in names:
        out["max_speed"] = float(np.sqrt(speed2.max()))
    # The mean velocity over the fluid of a closed box is zero for the exact flow (the
    # box's volume does not move), so <u>/vrms and <v>/vrms measure how far the MPS
    # velocity field is from conserving volume; a flux such as 1 + <v T> carries that bias.
    for name, component in (("mean_u_over_vrms", state.u), ("mean_v_over_vrms", state.v)):
        if name in names:
            out[name] = float(component.mean()) / vrms if vrms > 0.0 else 0.0
    if "heat_content" in names:
        out["heat_content"] = float(state.T.sum() * area)
    for name in names:
        if name.startswith("nusselt_"):
            out[name] = wall_nusselt(stepper, state, name[len("nusselt_") :])
    if "dt" in names:
        out["dt"] = float(state.dt)
    if "ppe_iterations" in names:
        out["ppe_iterations"] = float(state.ppe_iterations)
    if "ppe_residual" in names:
        out["ppe_residual"] = float(state.ppe_residual)
    wants_density = "density_deviation_max" in names or "density_deviation_rms" in names
    if wants_density or "divergence_rms" in names:
        hood = stepper.neighbourhood
        if hood is None:
            hood = stepper.find_neighbours(state)
        dist = ops.pair_distances(state.x, state.y, hood.offsets, hood.indices, nf)
        if wants_density:
            n = ops.number_density(hood.offsets, hood.indices, dist, c.re_gradient, nf)
            dev = (n - c.n0_gradient) / c.n0_gradient
            out["density_deviation_max"] = float(np.max(np.abs(dev)))
            out["density_deviation_rms"] = float(np.sqrt(np.mean(dev * dev)))
        if "divergence_rms" in names:
            ug, vg = stepper.ghost_velocity(hood, state.u, state.v)
            div = ops.divergence(
                np.concatenate([state.u, ug]),
                np.concatenate([state.v, vg]),
                state.x,
                state.y,
                hood.offsets,
                hood.indices,
                dist,
                c.re_gradient,
                c.gradient_coef,
                nf,
            )
            out["divergence_rms"] = float(np.sqrt(np.mean(div * div)))
    return out


def wall_nusselt(stepper: Stepper, state: State, wall: str) -> float:
    """Wall-mean heat flux into the fluid, -dT/dn (inward normal n), positive where heat
    enters: the fit with along-wall modes over the fluid particles near the wall
    (mps.wall_flux), unbiased by their uneven spacing."""
    s = stepper.system
    nf = s.n_fluid
    return wall_nusselt_fit(state.x[:nf], state.y[:nf], state.T[:nf], s.scene, wall, s.l0)
