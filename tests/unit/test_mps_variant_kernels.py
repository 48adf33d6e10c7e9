"""Numba kernels of the MPS variants against plain NumPy versions (numpy_reference_variants).

A small jittered cloud (0.3 l0) with ghost-like extra columns: rows are the particles
inside the unit square, the padding around it is listed after them and only appears
as neighbours (columns >= n_rows), as wall and dummy particles do in a run.
"""

from __future__ import annotations

import numpy as np
import pytest

from mps.kernels import consistent as cs
from mps.kernels import numpy_reference_variants as ref
from mps.kernels import operators as ops
from mps.kernels import shifting as sh
from mps.kernels.neighbours import CellGrid, neighbour_lists

# Agreement bound for the same sums taken in another order, or the same 5 x 5 system
# solved another way: 1e-12 relative (measured up to 2.0e-15 on 2026-12-14).
RTOL = 1e-12
N_SIDE = 12
PAD = 5
N0_GRADIENT = 13.0  # any positive n0 checks the fallback scaling; not a lattice value


def _lists(x, y, l0, radius=4.0):
    lo, hi = -(PAD + 1) * l0, 1.0 + (PAD + 1) * l0
    grid = CellGrid.covering(lo, lo, hi, hi, radius * l0)
    return neighbour_lists(x, y, radius * l0, grid)


@pytest.fixture(scope="module")
def cloud():
    l0 = 1.0 / N_SIDE
    c = (np.arange(N_SIDE + 2 * PAD) - PAD + 0.5) * l0
    gx, gy = np.meshgrid(c, c)
    x, y = gx.ravel(), gy.ravel()
    inside = (x > 0) & (x < 1) & (y > 0) & (y < 1)
    order = np.argsort(~inside, kind="stable")
    shift = np.random.default_rng(20261214).uniform(-0.3, 0.3, (2, x.size)) * l0
    x, y = x[order] + shift[0], y[order] + shift[1]
    n_rows = int(inside.sum())
    return l0, x, y, n_rows, _lists(x, y, l0)


def _gather(dense, offsets, indices, n_rows):
    """The entries of a dense (n_rows, n) matrix at the CSR pairs of rows < n_rows."""
    rows = np.repeat(np.arange(n_rows), np.diff(offsets[: n_rows + 1]))
    return dense[rows, indices[: offsets[n_rows]]]


def _close(a, b):
    scale = max(np.abs(b).max(), 1e-300)
    assert np.abs(a - b).max() <= RTOL * scale


def test_corrected_gradient_equals_numpy(cloud):
    l0, x, y, nr, (off, idx, dist) = cloud
    cx, cy = cs.corrected_gradient_coefficients(x, y, off, idx, dist, 2.1 * l0, N0_GRADIENT, nr)
    rx, ry = ref.corrected_gradient(x, y, 2.1 * l0, N0_GRADIENT, nr)
    assert cx.shape == (off[nr],)
    _close(cx, _gather(rx, off, idx, nr))
    _close(cy, _gather(ry, off, idx, nr))
    # Pairs beyond the operator's radius (listed at 4.0 l0) get exactly zero.
    beyond = dist[: off[nr]] >= 2.1 * l0
    assert beyond.any() and not cx[beyond].any() and not cy[beyond].any()


@pytest.mark.parametrize("re, scale", [(2.1, 1.0), (2.1, 2.1), (4.0, 1.0), (4.0, 4.0)])
def test_lsmps_equals_numpy(cloud, re, scale):
    l0, x, y, nr, (off, idx, dist) = cloud
    got = cs.lsmps_coefficients(x, y, off, idx, dist, re * l0, scale * l0, nr)
    want = ref.lsmps(x, y, re * l0, scale * l0, nr)
    for a, b in zip(got, want):
        _close(a, _gather(b, off, idx, nr))


def test_linear_corrected_laplacian_equals_numpy_and_is_exact_for_linear_fields(cloud, rng):
    l0, x, y, nr, (off, idx, dist) = cloud
    coef = 0.7 / l0**2  # any constant: it scales every coefficient
    got = cs.linear_corrected_laplacian(x, y, off, idx, dist, 4.0 * l0, coef, nr, False)
    _close(got, _gather(ref.linear_corrected_laplacian(x, y, 4.0 * l0, coef, nr), off, idx, nr))
    linear = 0.3 + 1.7 * x - 2.3 * y
    lap = cs.pair_operator(linear, got, off, idx, nr)
    # Round-off of coef (~1e2) times sums of w (phi_j - phi_i) (~1e1): measured < 1e-11.
    assert np.abs(lap).max() < 1e-9
    # The standard Laplacian is not exact for it on this cloud (jitter 0.3 l0).
    standard = np.where(dist[: off[nr]] < 4.0 * l0, coef * (4.0 * l0 / dist[: off[nr]] - 1.0), 0.0)
    assert np.abs(cs.pair_operator(linear, standard, off, idx, nr)).max() > 1.0


def test_locally_normalised_laplacian_equals_numpy_and_halves_the_second_moment_error(cloud):
    l0, x, y, nr, (off, idx, dist) = cloud
    re = 4.0 * l0
    # The lattice's 2 d / (lambda n0) at this radius (what the ghosts' rows take).
    g = np.arange(-5, 6) * l0
    r = np.hypot(*np.meshgrid(g, g)).ravel()
    r = r[(r > 0) & (r < re)]
    coef = 4.0 / np.sum((re / r - 1.0) * r * r)
    got = cs.locally_normalised_laplacian(x, y, off, idx, dist, re, coef, nr)
    _close(got, _gather(ref.locally_normalised_laplacian(x, y, re, coef, nr), off, idx, nr))
    # The second moment each row gives, sum_k a_k |r_ij|^2, is what scales its diffusion
    # (it is 2 d = 4 for the exact operator): the standard Laplacian's is coef S_i, off by
    # S_i / (lambda n0) - 1 on this cloud (jitter 0.3 l0); the pair mean leaves only the
    # spread of S between neighbours.
    r_k = dist[: off[nr]]
    standard = np.where(r_k < re, coef * (re / r_k - 1.0), 0.0)
    rows = np.repeat(np.arange(nr), np.diff(off[: nr + 1]))
    moment_normalised = np.bincount(rows, got * r_k**2, nr) - 4.0
    moment_standard = np.bincount(rows, standard * r_k**2, nr) - 4.0
    rms = lambda a: float(np.sqrt(np.mean(a * a)))  # noqa: E731
    # Measured 0.0418 against 0.0809 (2026-12-18).
    assert rms(moment_normalised) < 0.6 * rms(moment_standard)


def test_normalised_corrected_laplacian_is_exact_for_linear_fields_and_r_squared(cloud):
    l0, x, y, nr, (off, idx, dist) = cloud
    got = cs.linear_corrected_laplacian(x, y, off, idx, dist, 4.0 * l0, 1.0, nr, True)
    linear = 0.3 + 1.7 * x - 2.3 * y
    # Round-off of 1/l0^2 coefficients (~1e2) times sums of w (phi_j - phi_i) (~1e1).
    assert np.abs(cs.pair_operator(linear, got, off, idx, nr)).max() < 1e-9
    quadratic = (x - 0.5) ** 2 + (y - 0.5) ** 2  # lap = 2 d = 4 in every row
    assert np.abs(cs.pair_operator(quadratic, got, off, idx, nr) - 4.0).max() < 1e-9
    # The unnormalised one keeps its lattice normalisation's error on this cloud.
    plain = cs.linear_corrected_laplacian(x, y, off, idx, dist, 4.0 * l0, 1.0, nr, False)
    scaled = (
        plain
        * 4.0
        / np.bincount(
            np.repeat(np.arange(nr), np.diff(off[: nr + 1])), plain * dist[: off[nr]] ** 2, nr
        ).repeat(np.diff(off[: nr + 1]))
    )
    np.testing.assert_allclose(got, scaled, rtol=1e-12, atol=1e-12 * np.abs(got).max())


def test_pair_operator_equals_numpy(cloud, rng):
    l0, x, y, nr, (off, idx, dist) = cloud
    phi = rng.standard_normal(x.size)
    _, _, cl = cs.lsmps_coefficients(x, y, off, idx, dist, 4.0 * l0, l0, nr)
    dense = ref.lsmps(x, y, 4.0 * l0, l0, nr)[2]
    _close(cs.pair_operator(phi, cl, off, idx, nr), ref.apply(dense, phi))


def test_pair_gradient_is_the_two_pair_operators_bit_for_bit(cloud, rng):
    """The fused gradient kernel (the pressure gradient and the shifting correction) sums
    each component in pair_operator's order, so the run is unchanged by the fusion."""
    l0, x, y, nr, (off, idx, dist) = cloud
    phi = rng.standard_normal(x.size)
    cx, cy = cs.corrected_gradient_coefficients(x, y, off, idx, dist, 2.1 * l0, N0_GRADIENT, nr)
    gx, gy = cs.pair_gradient(phi, cx, cy, off, idx, nr)
    assert np.array_equal(gx, cs.pair_operator(phi, cx, off, idx, nr))
    assert np.array_equal(gy, cs.pair_operator(phi, cy, off, idx, nr))


def test_the_gradient_on_the_pairs_within_its_radius_is_the_full_lists_bit_for_bit(cloud, rng):
    """pairs_within keeps the pairs closer than r_e in their order (the NumPy mask), and the
    corrected gradient on that sub-list equals the one on the 4.0 l0 list exactly: the step
    takes it on the sub-list, which skips only zero terms."""
    l0, x, y, nr, (off, idx, dist) = cloud
    re = 2.1 * l0
    sub_off, sub_idx, sub_dist = ops.pairs_within(off, idx, dist, re, nr)
    keep = dist[: off[nr]] < re
    rows = np.repeat(np.arange(nr), np.diff(off[: nr + 1]))
    assert np.array_equal(
        sub_off, np.concatenate([[0], np.cumsum(np.bincount(rows[keep], minlength=nr))])
    )
    assert np.array_equal(sub_idx, idx[: off[nr]][keep])
    assert np.array_equal(sub_dist, dist[: off[nr]][keep])
    phi = rng.standard_normal(x.size)
    full = cs.pair_gradient(
        phi,
        *cs.corrected_gradient_coefficients(x, y, off, idx, dist, re, N0_GRADIENT, nr),
        off,
        idx,
        nr,
    )
    cx, cy = cs.corrected_gradient_coefficients(
        x, y, sub_off, sub_idx, sub_dist, re, N0_GRADIENT, nr
    )
    sub = cs.pair_gradient(phi, cx, cy, sub_off, sub_idx, nr)
    assert np.array_equal(full[0], sub[0]) and np.array_equal(full[1], sub[1])


def test_degenerate_rows_fall_back_to_standard_coefficients():
    """Row 0 has three collinear neighbours (moment matrices singular); row 1 has none."""
    l0 = 0.1
    x = np.array([0.0, 5.0, l0, -l0, 2.0 * l0, 0.0])
    y = np.array([0.0, 5.0, 0.0, 0.0, 0.0, 3.0 * l0])  # the last is beyond 2.1 l0
    rows = 2
    lo, hi = -1.0, 6.0
    off, idx, dist = neighbour_lists(x, y, 4.0 * l0, CellGrid.covering(lo, lo, hi, hi, 4.0 * l0))
    assert off[1] - off[0] == 4 and off[2] == off[1]
    re = 2.1 * l0
    k = slice(off[0], off[1])
    r, j = dist[k], idx[k]
    inside = r < re
    w = np.where(inside, re / r - 1.0, 0.0)
    ex = x[j] - x[0]
    cx, cy = cs.corrected_gradient_coefficients(x, y, off, idx, dist, re, N0_GRADIENT, rows)
    _close(cx[k], 2.0 / N0_GRADIENT * w * ex / r**2)
    assert not cy.any()
    lx, ly, ll = cs.lsmps_coefficients(x, y, off, idx, dist, re, l0, rows)
    _close(lx[k], 2.0 / w.sum() * w * ex / r**2)
    _close(ll[k], 4.0 * w / (w * r**2).sum())
    assert not ly.any()
    # The NumPy versions take the same branches.
    rx, _ = ref.corrected_gradient(x, y, re, N0_GRADIENT, rows)
    _close(cx, _gather(rx, off, idx, rows))
    for a, b in zip((lx, ly, ll), ref.lsmps(x, y, re, l0, rows)):
        assert np.abs(a - _gather(b, off, idx, rows)).max() <= RTOL * np.abs(lx).max()


def test_fickian_shift_equals_numpy_and_obeys_the_clip(cloud, rng):
    l0, x, y, nr, (off, idx, dist) = cloud
    speed = rng.uniform(0.0, 2.0, x.size)
    max_fraction = 0.05
    dx, dy = sh.fickian_shift(x, y, speed, off, idx, dist, l0, 4.0, 0.2 * l0, nr, max_fraction)
    rx, ry = ref.fickian_shift(x, y, speed, l0, 4.0, 0.2 * l0, nr, max_fraction)
    assert dx.shape == (nr,) and dy.shape == (nr,)  # ghosts (index >= n_rows) never move
    _close(dx, rx)
    _close(dy, ry)
    size = np.hypot(dx, dy) / l0
    assert size.max() <= max_fraction * (1.0 + 1e-12)
    clipped = np.isclose(size, max_fraction, rtol=1e-12)
    assert 0 < clipped.sum() < nr  # both branches are exercised


def test_fickian_shift_counts_ghosts_and_vanishes_on_a_lattice(cloud):
    l0, x, y, nr, (off, idx, dist) = cloud
    speed = np.ones(x.size)
    args = (l0, 2.0, 0.1 * l0, nr, 0.2)
    # On the exact lattice every row's neighbourhood is symmetric: no shift (rounding only;
    # measured 2026-12-14 max |dr| 4.2e-16 l0).
    lattice_x, lattice_y = (
        np.round(x / l0 - 0.5) * l0 + 0.5 * l0,
        np.round(y / l0 - 0.5) * l0 + 0.5 * l0,
    )
    lists = _lists(lattice_x, lattice_y, l0)
    dx, dy = sh.fickian_shift(lattice_x, lattice_y, speed, *lists, *args)
    assert np.hypot(dx, dy).max() < 1e-12 * l0
    # Moving one ghost changes the shift of the fluid rows near it, and of no other row.
    ghost = nr + int(np.argmin(np.hypot(x[nr:] - 0.5, y[nr:] + 0.5 * l0)))
    moved_x = lattice_x.copy()
    moved_x[ghost] += 0.2 * l0
    lists_moved = _lists(moved_x, lattice_y, l0)
    mx, my = sh.fickian_shift(moved_x, lattice_y, speed, *lists_moved, *args)
    changed = np.hypot(mx - dx, my - dy) > 1e-6 * l0
    near = np.hypot(lattice_x[:nr] - moved_x[ghost], lattice_y[:nr] - lattice_y[ghost])
    assert changed.any() and np.all(near[changed] < 2.0 * sh.SHIFT_H_OVER_L0 * l0)
    # No speed, no shift.
    zx, zy = sh.fickian_shift(x, y, np.zeros(x.size), off, idx, dist, *args)
    assert not zx.any() and not zy.any()
