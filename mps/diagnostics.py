"""The MPS run's diagnostics of a state (DESIGN section 7), each computed only if named."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from mps.kernels import operators as ops
from mps.scene_schema import WALL_NAMES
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
    if "nusselt_volume" in names:
        out["nusselt_volume"] = volume_nusselt(s.scene, state.v, state.T)
    if "heat_content" in names:
        out["heat_content"] = float(state.T.sum() * area)
    for wall in WALL_NAMES:
        if f"nusselt_{wall}" in names:
            out[f"nusselt_{wall}"] = wall_nusselt(stepper, state, wall)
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


def heated_from_below(scene) -> bool:
    """Whether the box is heated from below: bottom and top at fixed, different temperatures
    and insulated sides, so that the mean upward heat flux over the box is the Nusselt number
    times the conductive flux (T_bottom - T_top) / Ly."""
    walls = dict(scene.walls)
    bottom, top = walls["bottom"], walls["top"]
    return (
        bottom.fixed_temperature
        and top.fixed_temperature
        and float(bottom.temperature) != float(top.temperature)
        and not walls["left"].fixed_temperature
        and not walls["right"].fixed_temperature
    )


def volume_nusselt(scene, v: np.ndarray, T: np.ndarray) -> float:
    """1 + Ly <v (T - <T>)> / (T_bottom - T_top), the box-mean upward heat flux over the
    conductive one (thermal-diffusion units, kappa = 1), over the fluid particles.

    The box-mean of -dT/dy is (T_bottom - T_top) / Ly for any field with those wall values, so
    this is the mean of the advective flux plus 1. The exact flow has <v> = 0, where centring T
    changes nothing; the MPS velocity field's <v> is not zero (mean_v_over_vrms), and the
    uncentred 1 + <v T> carries the bias <v> <T> (<T> ~ 0.5). Measured 2026-12-17 on benard,
    N = 2,500 from the relaxed arrangement, the best preset, 16 snapshots over t = 0.3-0.6:
    centred 4.79-4.87 (std 0.018) against uncentred 4.60-4.96 (std 0.104); FiPy 64 x 64, whose
    <v> is ~1e-7, reads 4.859 both ways over t = 0.5-0.6, its wall value 4.885.
    """
    walls = dict(scene.walls)
    drop = float(walls["bottom"].temperature) - float(walls["top"].temperature)
    return 1.0 + scene.Ly * float(np.mean(v * (T - T.mean()))) / drop


def wall_nusselt(stepper: Stepper, state: State, wall: str) -> float:
    """Wall-mean heat flux into the fluid, -dT/dn (inward normal n), positive where heat
    enters: the fit with along-wall modes over the fluid particles near the wall
    (mps.wall_flux), unbiased by their uneven spacing."""
    s = stepper.system
    nf = s.n_fluid
    return wall_nusselt_fit(state.x[:nf], state.y[:nf], state.T[:nf], s.scene, wall, s.l0)
