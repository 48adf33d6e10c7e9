"""The wall-mean heat flux (Nusselt number) at a fixed-temperature wall, from particles.

One definition, used by the MPS run's own diagnostics (mps.diagnostics) and by every
comparison that reads Nu from particle snapshots: a least-squares fit over the particles
within 2 l0 of the wall, with along-wall modes so that the particles' uneven spacing does
not weight the wall mean.
"""

from __future__ import annotations

from typing import Any

import numpy as np

# Particles per along-wall mode: modes = wall length / (this x l0), 8 at N = 2,500 and 16
# at 10,000 on the unit square. Measured 2026-12-15 on the projection reference's steady
# benard T (128 x 128) sampled at particle positions, bottom wall, against its own Nu
# 4.869: on a 50 x 50 lattice 4.897 for every mode count 0-16; at the positions of a
# corrected+fickian MPS run (N = 2,500, t = 0.5) 5.328 with no modes (one fit over the
# wall) and 4.920 / 4.918 / 4.917 / 4.916 with 4 / 8 / 12 / 16.
WALL_FIT_SPACING = 6.0


class WallFitError(ValueError):
    """A wall fit cannot be made: the message names the argument and what is allowed."""


def wall_nusselt_fit(
    x: Any, y: Any, T: Any, scene: Any, wall: str, l0: float, modes: int | None = None
) -> float:
    """Wall-mean inward heat flux -dT/dn at a fixed-temperature wall, from particles.

    Least squares over the particles within 2 l0 of the wall (d = distance to it, s =
    position along it, length Lw): T - T_w = sum_k (a_k d + b_k d^2) cos(k pi s / Lw),
    k = 0..modes; the wall mean of -dT/dn is -a_0, since the k >= 1 modes average to zero
    along the wall; first order or better, as particle wall fluxes are
    (../shared/REFERENCE_VALUES.md section 1). Without the along-wall modes (modes = 0:
    one fit T - T_w = a d + b d^2 over the whole wall) the fit weights each part of the
    wall by how many particles lie near it and how close: exact on a lattice, but on a
    shifted arrangement it gave 5.33 for a field whose wall Nu is 4.87 (see
    WALL_FIT_SPACING). `x`, `y`, `T` are the fluid particles' (ghosts carry no flux).
    """
    x, y, T = (np.asarray(a, dtype=np.float64).ravel() for a in (x, y, T))
    walls = dict(scene.walls)
    if wall not in walls or not walls[wall].fixed_temperature:
        fixed = [w for w, spec in walls.items() if spec.fixed_temperature]
        raise WallFitError(f"wall = {wall!r}: not a fixed-temperature wall; allowed {fixed}")
    Lx, Ly = float(scene.Lx), float(scene.Ly)
    d, s, length = {
        "left": (x, y, Ly),
        "right": (Lx - x, y, Ly),
        "bottom": (y, x, Lx),
        "top": (Ly - y, x, Lx),
    }[wall]
    if modes is None:
        modes = int(length / (WALL_FIT_SPACING * l0))
    near = d < 2.0 * l0
    dn, sn = d[near], s[near]
    theta = T[near] - float(walls[wall].temperature)
    columns = []
    for k in range(modes + 1):
        phase = np.cos(k * np.pi * sn / length)
        columns += [dn * phase, dn * dn * phase]
    basis = np.stack(columns, axis=1)
    if basis.shape[0] < basis.shape[1]:
        raise WallFitError(
            f"{basis.shape[0]} particles within 2 l0 of the {wall} wall for "
            f"{basis.shape[1]} unknowns (modes = {modes}); use fewer modes"
        )
    coef, *_ = np.linalg.lstsq(basis, theta, rcond=None)
    return float(-coef[0])
