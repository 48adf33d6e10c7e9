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


# The conductive state T = 1 - y on particles displaced by the flow of the free-slip onset
# mode (tests/verification/test_onset.py): the exact Laplacian is 0 wherever they are.
# Projected on the mode phi = cos(pi x) sin(pi y), per unit displacement e, a nonzero value
# is a heat source on the mode that competes with its own diffusion, -2 pi^2 = -19.7
# (the mode's temperature is e phi for a displacement e).
MODE_DIFFUSION = 2.0 * np.pi**2


def _conductive_source_on_the_onset_mode(n: int, **options) -> float:
    """The Laplacian the heat diffusion applies (an explicit step of dt = 1 less the field,
    with the step's own ghost temperatures), projected on the mode per unit displacement."""
    from tests.verification.test_onset import linear_onset_scene

    stepper = prepare(linear_onset_scene(0.8), MPSOptions(particles=n, **options))
    s = stepper.system
    g = s.ghosts
    nf = s.n_fluid
    state = stepper.initial_state()
    e = 1e-3 * s.l0
    x0, y0 = state.x[:nf].copy(), state.y[:nf].copy()
    state.x[:nf] = x0 - e * np.sin(np.pi * x0) * np.cos(np.pi * y0)
    state.y[:nf] = y0 + e * np.cos(np.pi * x0) * np.sin(np.pi * y0)
    hood = stepper.find_neighbours(state)
    fluid_t = 1.0 - state.y[:nf]
    stepped = stepper.diffuse(
        hood,
        fluid_t,
        g.sign_T,
        g.offset_T,
        1.0,
        1.0,
        "explicit",
        None,
        "diffusion_solve",
        stepper.scheme.heat_laplacian,
    )
    lap = stepped - fluid_t
    phi = np.cos(np.pi * x0) * np.sin(np.pi * y0)
    return float(np.sum(lap * phi) / np.sum(phi * phi) / e)


@pytest.mark.parametrize("laplacian", ["lsmps", "corrected"])
def test_consistent_laplacians_of_the_conductive_state_are_zero_on_displaced_particles(
    laplacian: str,
):
    """LSMPS and the linear-corrected Laplacian are exact for linear fields: measured
    -1.3e-11 / -6.7e-11 (LSMPS) and -1.7e-12 / -9.7e-11 (corrected) at N = 900 / 3,600 on
    2026-12-18, round-off of a 1/l0^2 coefficient times e = 1e-3 l0."""
    for n in (900, 3600):
        assert abs(_conductive_source_on_the_onset_mode(n, heat_laplacian=laplacian)) < 1e-8


@pytest.mark.parametrize("kind", ["corrected", "normalised", "corrected-normalised"])
def test_the_corrected_and_normalised_laplacians_are_the_standard_one_on_the_lattice(kind):
    """Ghosts complete every neighbourhood point-symmetrically on the lattice, so b_i = 0 and
    the linear correction vanishes, and every row's second moment S_i is the lattice's
    lambda n0: each matrix agrees with the standard one to round-off (1e-12 relative)."""
    from tests.verification.test_onset import linear_onset_scene

    matrices = {}
    for name in ("standard", kind):
        stepper = prepare(linear_onset_scene(0.8), MPSOptions(particles=900, heat_laplacian=name))
        hood = stepper.find_neighbours(stepper.initial_state())
        matrices[name] = stepper._fluid_laplacian(hood, name)[0]
    difference = abs(matrices[kind] - matrices["standard"]).max()
    assert difference <= 1e-12 * abs(matrices["standard"]).max()


@pytest.mark.xfail(
    strict=True,
    reason="measured 2026-12-18 with the standard Laplacian: +5.96 / +10.3 / +18.8 at "
    "N = 900 / 3,600 / 14,400 (30 %, 52 %, 95 % of the mode's own diffusion 19.7, growing "
    "about like l0^-0.8), of which +4.96 / +8.79 / +17.0 from the fluid particles within r_e "
    "of a wall: the source that makes the best preset's onset mode grow below Ra_c "
    "(test_onset.py). Strict, so it reports when the Laplacian is made consistent.",
)
def test_standard_laplacian_source_on_the_onset_mode_is_small():
    """Target: below 10 % of the mode's own diffusion at N = 900 and 3,600."""
    for n in (900, 3600):
        source = _conductive_source_on_the_onset_mode(n)
        print(f"N = {n}: source on the mode {source:+.3f} per unit displacement")
        assert abs(source) < 0.1 * MODE_DIFFUSION


def test_on_shifted_particles_the_lattice_normalisation_is_off_and_the_pair_one_is_not():
    """The standard Laplacian divides every row by the lattice's lambda n0. The particles a
    shifted run leaves have a larger second moment S_i = sum w r^2: measured 2026-12-18 on
    hot_blob at t = 0.005 (best preset, jittered lattice, interior fluid rows) +1.03 % at
    N = 2,500, +0.97 % at 10,000 and +0.86 % at 40,000, so viscosity and heat diffusion are
    about 1 % too strong at every N (the error of the best preset at N = 40,000 is then
    1.88e-3 at the particles, against 8.8e-4 with laplacian = normalised). Here: N = 2,500,
    the standard rows' mean second moment over 2 d must be above 1.005, the normalised
    rows' within 0.1 % of 1 (measured 1.0103 and the pair mean's residual below it)."""
    from mps.io import KIND_FLUID
    from mps.kernels import consistent as cons
    from mps.kernels.neighbours import CellGrid, neighbour_lists
    from mps.run import run_mps
    from mps.scene import load_scene

    options = MPSOptions.from_dict({"method": "best", "particles": 2500, "arrangement": "jitter"})
    ds = run_mps(load_scene("hot_blob"), options, progress=False)
    l0, re = float(ds.attrs["mps_l0"]), 4.0 * float(ds.attrs["mps_l0"])
    kind = ds["kind"].values
    x, y = ds["x"].values[-1], ds["y"].values[-1]
    order = np.argsort(kind != KIND_FLUID, kind="stable")  # fluid rows first
    x, y = x[order], y[order]
    fluid = kind[order] == KIND_FLUID
    rows = int(fluid.sum())
    grid = CellGrid.covering(x.min() - re, y.min() - re, x.max() + re, y.max() + re, re)
    off, idx, dist = neighbour_lists(x, y, re, grid)
    # 2 d / (lambda n0), the lattice's constants as the run recorded them.
    coef = 4.0 / (float(ds.attrs["mps_lambda"]) * float(ds.attrs["mps_n0_laplacian"]))
    r_k = dist[: off[rows]]
    row = np.repeat(np.arange(rows), np.diff(off[: rows + 1]))
    interior = (x[:rows] > 6 * l0) & (x[:rows] < 1 - 6 * l0)
    interior &= (y[:rows] > 6 * l0) & (y[:rows] < 1 - 6 * l0)
    standard = np.where(r_k < re, coef * (re / r_k - 1.0), 0.0)
    normalised = cons.locally_normalised_laplacian(x, y, off, idx, dist, re, coef, rows)
    moment = {
        name: np.bincount(row, a * r_k**2, rows)[interior] / 4.0
        for name, a in (("standard", standard), ("normalised", normalised))
    }
    print({name: round(float(m.mean()), 5) for name, m in moment.items()})
    assert moment["standard"].mean() > 1.005
    assert abs(moment["normalised"].mean() - 1.0) < 1e-3
