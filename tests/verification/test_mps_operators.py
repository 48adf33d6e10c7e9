"""MPS operators on lattices (exact by construction) and on jittered particles (measured).

On a square or hexagonal lattice the lambda-Laplacian is exact for x^2 + y^2
and the minimum-reference gradient is exact for linear fields on the square
lattice, to rounding (../shared/MPS_VARIANTS.md, "Original MPS"). Ghost
particles carry the same fields, so "away from walls" is every particle whose
r_e disc lies inside the box.
"""

import numpy as np
import pytest

from mps.kernels import operators as ops
from mps.options import MPSOptions
from mps.run import prepare
from mps.scene import load_scene


def _errors(arrangement: str, n: int):
    stepper = prepare(load_scene("hot_blob"), MPSOptions(particles=n, arrangement=arrangement))
    s = stepper.system
    c = s.constants
    state = stepper.initial_state()
    hood = stepper.find_neighbours(state)
    x, y = state.x, state.y
    nf = s.n_fluid
    xf, yf = x[:nf], y[:nf]
    r = c.re_laplacian
    interior = (xf > r) & (xf < 1 - r) & (yf > r) & (yf < 1 - r)
    args = (hood.offsets, hood.indices, hood.distances)
    lap = ops.laplacian(x * x + y * y, *args, c.re_laplacian, c.laplacian_coef, nf)
    gx, gy = ops.gradient_min_reference(
        0.3 * x - 0.7 * y + 2.0, x, y, *args, c.re_gradient, c.gradient_coef, nf
    )
    lap_err = np.abs(lap[interior] - 4.0).max()
    grad_err = max(np.abs(gx[interior] - 0.3).max(), np.abs(gy[interior] + 0.7).max())
    return lap_err, grad_err


@pytest.mark.parametrize("n", [400, 1600])
def test_lattice_is_exact(n):
    lap_err, grad_err = _errors("lattice", n)
    # Rounding only: measured 3.8e-14 / 3.2e-13 (Laplacian, grows like 1/l0^2 with the
    # coefficient) and 6e-15 / 1.3e-14 (gradient) on 2026-12-14.
    assert lap_err < 1e-11
    assert grad_err < 1e-12


def test_hex_laplacian_is_exact():
    lap_err, grad_err = _errors("hex", 1600)
    assert lap_err < 1e-11  # measured 3.8e-13
    # The minimum-pressure reference term does not vanish on the (slightly
    # anisotropic, dy/dx = 0.93 * sqrt(3)/2-ish) rows: measured 9.45e-4.
    assert grad_err < 1.5e-3


def test_jittered_errors_are_reported_and_bounded():
    """Jitter 0.1 l0: the MPS operators are inconsistent on disordered particles.

    Measured 2026-12-14 (max over interior particles): Laplacian of x^2 + y^2 off by
    1.41 (N = 400), 3.33 (1600), 8.44 (6400), growing about like 1/l0; gradient of a
    linear field off by 0.57, 0.68, 0.71 (|grad| = 0.76), not shrinking. These are
    the known inconsistencies of the original MPS (Tamai et al. 2017); the bounds are
    1.5 x measured at N = 1600 so a regression shows.
    """
    lap_err, grad_err = _errors("jitter", 1600)
    print(f"jitter 0.1, N = 1600: Laplacian error {lap_err:.3g}, gradient error {grad_err:.3g}")
    assert lap_err < 1.5 * 3.33
    assert grad_err < 1.5 * 0.68
