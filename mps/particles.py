"""The particle system: fluid, wall and dummy particles and the MPS constants of their lattice.

Particles are ordered fluid [0, n_fluid), wall [n_fluid, n_fluid + n_wall),
dummy after that, so "in the pressure equation" is simply index < n_ppe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mps.arrangements import Arrangement, lattice_neighbourhood
from mps.boundaries import GhostRules, ghost_lattice, ghost_rules, kinds
from mps.options import MPSOptions
from mps.scene import Scene

DIMENSION = 2


@dataclass(frozen=True)
class KernelConstants:
    """n0 and lambda from a full lattice around an interior particle, for both radii."""

    re_laplacian: float  # absolute length
    re_gradient: float
    n0_laplacian: float
    n0_gradient: float  # the reference number density (PPE source, gradient)
    lam: float  # lambda = sum w r^2 / sum w at re_laplacian

    @property
    def laplacian_coef(self) -> float:
        return 2.0 * DIMENSION / (self.lam * self.n0_laplacian)

    @property
    def gradient_coef(self) -> float:
        return DIMENSION / self.n0_gradient


def kernel_constants(arrangement: Arrangement, options: MPSOptions) -> KernelConstants:
    l0 = arrangement.l0
    re_l = options.re_laplacian * l0
    re_g = options.re_gradient * l0
    off = lattice_neighbourhood(arrangement.lattice, arrangement.dx, arrangement.dy, re_l)
    r = np.hypot(off[:, 0], off[:, 1])
    w_l = re_l / r - 1.0
    inside_g = r < re_g
    w_g = re_g / r[inside_g] - 1.0
    return KernelConstants(
        re_laplacian=re_l,
        re_gradient=re_g,
        n0_laplacian=float(w_l.sum()),
        n0_gradient=float(w_g.sum()),
        lam=float((w_l * r * r).sum() / w_l.sum()),
    )


@dataclass(frozen=True)
class ParticleSystem:
    scene: Scene
    arrangement: Arrangement
    x0: np.ndarray  # initial positions of all particles
    y0: np.ndarray
    kind: np.ndarray
    n_fluid: int
    n_wall: int
    n_dummy: int
    constants: KernelConstants
    ghosts: GhostRules

    @property
    def l0(self) -> float:
        return self.arrangement.l0

    @property
    def n_ppe(self) -> int:
        return self.n_fluid + self.n_wall

    @property
    def n_total(self) -> int:
        return self.n_fluid + self.n_wall + self.n_dummy

    @property
    def n_ghost(self) -> int:
        return self.n_wall + self.n_dummy

    @property
    def particle_area(self) -> float:
        return self.scene.Lx * self.scene.Ly / self.n_fluid

    def bounds(self) -> tuple[float, float, float, float]:
        """The rectangle holding every particle (box plus the ghost band)."""
        depth = self.constants.re_laplacian
        return (-depth, -depth, self.scene.Lx + depth, self.scene.Ly + depth)


def build_system(
    scene: Scene,
    arrangement: Arrangement,
    options: MPSOptions,
    temperature_rule: str = "mirror",
) -> ParticleSystem:
    constants = kernel_constants(arrangement, options)
    gx, gy, gkind = ghost_lattice(scene, arrangement, constants.re_laplacian)
    nf = arrangement.n_fluid
    rules = ghost_rules(scene, gx, gy, gkind, nf, temperature_rule)
    x0 = np.ascontiguousarray(np.concatenate([arrangement.x, gx]))
    y0 = np.ascontiguousarray(np.concatenate([arrangement.y, gy]))
    n_wall = int(np.count_nonzero(gkind == 1))
    if not math.isfinite(constants.lam) or constants.n0_gradient <= 0.0:
        raise AssertionError("lattice constants are not finite")
    return ParticleSystem(
        scene=scene,
        arrangement=arrangement,
        x0=x0,
        y0=y0,
        kind=kinds(nf, gkind),
        n_fluid=nf,
        n_wall=n_wall,
        n_dummy=int(gkind.size - n_wall),
        constants=constants,
        ghosts=rules,
    )
