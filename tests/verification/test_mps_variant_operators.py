"""Consistent MPS operators and Fickian shifting on jittered particles: exactness and order.

Clouds: a square lattice of spacing l0 = 1/n over the unit square plus 5 lattice cells of
padding on each side, every particle jittered by U(-a, a) l0 per component (fixed seeds).
Rows are the particles inside the unit square (first in the arrays), so every row has its
full 4.0 l0 neighbourhood; the padding plays the ghosts (columns >= n_rows).
Standard MPS operators are inconsistent on such clouds (Tamai et al. 2017): their error
does not fall (gradients) or grows like 1/l0 (Laplacian); the corrected gradient is first
order, the quadratic LSMPS gradient second order and its Laplacian at least first order
(../shared/MPS_VARIANTS.md). Measured values (2026-12-14) are written beside each bound.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from mps.arrangements import SQUARE, lattice_neighbourhood
from mps.kernels import consistent as cs
from mps.kernels import operators as ops
from mps.kernels import shifting as sh
from mps.kernels.neighbours import CellGrid, neighbour_lists

PAD = 5  # lattice cells of padding: more than the 4.0 l0 radius plus the jitter
RE_GRADIENT = 2.1
RE_LAPLACIAN = 4.0
PI = np.pi


def _lists(l0, x, y):
    lo, hi = -(PAD + 1) * l0, 1.0 + (PAD + 1) * l0
    grid = CellGrid.covering(lo, lo, hi, hi, RE_LAPLACIAN * l0)
    return neighbour_lists(x, y, RE_LAPLACIAN * l0, grid)


def jittered_cloud(n: int, jitter: float, seed: int, jitter_ghosts: bool = True):
    """(l0, x, y, n_rows): rows = particles inside the unit square, listed first."""
    l0 = 1.0 / n
    c = (np.arange(n + 2 * PAD) - PAD + 0.5) * l0
    gx, gy = np.meshgrid(c, c)
    x, y = gx.ravel(), gy.ravel()
    inside = (x > 0) & (x < 1) & (y > 0) & (y < 1)
    order = np.argsort(~inside, kind="stable")
    x, y = x[order].copy(), y[order].copy()
    n_rows = int(inside.sum())
    moved = x.size if jitter_ghosts else n_rows
    shift = np.random.default_rng(seed).uniform(-jitter, jitter, (2, moved)) * l0
    x[:moved] += shift[0]
    y[:moved] += shift[1]
    return l0, x, y, n_rows


def lattice_constants(l0: float) -> tuple[float, float, float]:
    """(n0 at 2.1 l0, n0 at 4.0 l0, lambda at 4.0 l0) of the square lattice."""
    off = lattice_neighbourhood(SQUARE, l0, l0, RE_LAPLACIAN * l0)
    r = np.hypot(off[:, 0], off[:, 1])
    w_l = RE_LAPLACIAN * l0 / r - 1.0
    w_g = RE_GRADIENT * l0 / r[r < RE_GRADIENT * l0] - 1.0
    return float(w_g.sum()), float(w_l.sum()), float((w_l * r * r).sum() / w_l.sum())


def _plain_gradient(phi, x, y, offsets, indices, distances, re, d_over_n0, n_rows):
    """Standard MPS gradient without the minimum reference, (d/n0) sum (phi_j - phi_i) r w/r^2."""
    k = slice(0, offsets[n_rows])
    rows = np.repeat(np.arange(n_rows), np.diff(offsets[: n_rows + 1]))
    r, j = distances[k], indices[k]
    f = np.where(r < re, (re / r - 1.0) / r**2, 0.0) * (phi[j] - phi[rows]) * d_over_n0
    return (
        np.bincount(rows, f * (x[j] - x[rows]), n_rows),
        np.bincount(rows, f * (y[j] - y[rows]), n_rows),
    )


def operator_errors(n: int, jitter: float, seed: int = 11) -> dict[str, float]:
    """RMS errors over the rows of grad and Laplacian of sin(pi x) sin(pi y)."""
    l0, x, y, nr = jittered_cloud(n, jitter, seed)
    off, idx, dist = _lists(l0, x, y)
    n0_g, n0_l, lam = lattice_constants(l0)
    phi = np.sin(PI * x) * np.sin(PI * y)
    xi, yi = x[:nr], y[:nr]
    gx_exact = PI * np.cos(PI * xi) * np.sin(PI * yi)
    gy_exact = PI * np.sin(PI * xi) * np.cos(PI * yi)
    lap_exact = -2.0 * PI**2 * phi[:nr]

    def grad_err(g):
        return float(np.sqrt(np.mean((g[0] - gx_exact) ** 2 + (g[1] - gy_exact) ** 2)))

    def lap_err(lap):
        return float(np.sqrt(np.mean((lap - lap_exact) ** 2)))

    def apply(*coefs):
        return [cs.pair_operator(phi, c, off, idx, nr) for c in coefs]

    re_g, re_l = RE_GRADIENT * l0, RE_LAPLACIAN * l0
    args = (off, idx, dist)
    out = {
        "grad min-reference": grad_err(
            ops.gradient_min_reference(phi, x, y, *args, re_g, 2.0 / n0_g, nr)
        ),
        "grad plain": grad_err(_plain_gradient(phi, x, y, *args, re_g, 2.0 / n0_g, nr)),
        "grad corrected": grad_err(
            apply(*cs.corrected_gradient_coefficients(x, y, *args, re_g, n0_g, nr))
        ),
        "lap standard": lap_err(ops.laplacian(phi, *args, re_l, 4.0 / (lam * n0_l), nr)),
    }
    for re in (RE_GRADIENT, RE_LAPLACIAN):
        gx, gy, lap = apply(*cs.lsmps_coefficients(x, y, *args, re * l0, l0, nr))
        out[f"grad lsmps {re}"] = grad_err((gx, gy))
        out[f"lap lsmps {re}"] = lap_err(lap)
    return out


LADDER = (20, 40, 80)


@pytest.fixture(scope="module")
def order_tables():
    """{jitter: {operator: (errors on LADDER, orders between successive rungs)}}."""
    tables = {}
    for jitter in (0.1, 0.3):
        errs = [operator_errors(n, jitter) for n in LADDER]
        tables[jitter] = {
            key: (
                [e[key] for e in errs],
                [float(np.log2(errs[m][key] / errs[m + 1][key])) for m in range(len(LADDER) - 1)],
            )
            for key in errs[0]
        }
        for key, (e, o) in tables[jitter].items():
            print(f"jitter {jitter} {key:18s} rms {np.round(e, 6)} orders {np.round(o, 2)}")
    return tables


# Observed RMS orders (20 -> 40, 40 -> 80) measured 2026-12-14, seed 11:
#   jitter 0.1: min-ref -0.01, -0.01; plain 0.01, -0.00; corrected 1.40, 1.09;
#     lsmps grad 2.1: 2.00, 2.00, 4.0: 1.98, 2.00; lsmps lap 2.1: 1.53, 1.21, 4.0: 1.97, 1.94;
#     standard lap -0.99, -1.02.
#   jitter 0.3: min-ref -0.05, 0.01; plain -0.03, -0.01; corrected 1.10, 0.95;
#     lsmps grad 2.1: 2.00, 2.00, 4.0: 1.98, 2.00; lsmps lap 2.1: 1.20, 1.06, 4.0: 1.88, 1.71;
#     standard lap -1.02, -1.03.
# Bounds: expected order minus 0.15 for the consistent operators (the lowest measured rung,
# 0.95, is 0.05 under 1); the LSMPS Laplacian's theory is order 1 (p - 1 with p = 2), so it
# is held to 0.85 although it measured up to 1.97 at 4.0 l0 (pre-asymptotic).
MIN_ORDER = {
    "grad corrected": 0.85,
    "grad lsmps 2.1": 1.85,
    "grad lsmps 4.0": 1.85,
    "lap lsmps 2.1": 0.85,
    "lap lsmps 4.0": 0.85,
}

# RMS errors at 1/l0 = 80 (jitter 0.1, 0.3), measured 2026-12-14; bound = 1.5 x measured.
ERROR_AT_80 = {
    "grad corrected": (4.356e-03, 1.1677e-02),
    "grad lsmps 2.1": (1.450e-03, 1.573e-03),
    "grad lsmps 4.0": (5.514e-03, 5.520e-03),
    "lap lsmps 2.1": (1.1328e-02, 2.8397e-02),
    "lap lsmps 4.0": (1.7159e-02, 2.1938e-02),
}


@pytest.mark.parametrize("jitter", [0.1, 0.3])
@pytest.mark.parametrize("key", sorted(MIN_ORDER))
def test_consistent_operators_converge(order_tables, jitter, key):
    errors, orders = order_tables[jitter][key]
    assert min(orders) >= MIN_ORDER[key], (errors, orders)
    assert errors[-1] <= 1.5 * ERROR_AT_80[key][jitter == 0.3], errors


@pytest.mark.parametrize("jitter", [0.1, 0.3])
@pytest.mark.parametrize("key", ["grad min-reference", "grad plain"])
def test_standard_gradients_do_not_converge(order_tables, jitter, key):
    """Zero order: measured |order| <= 0.05 on every rung (see the table above)."""
    errors, orders = order_tables[jitter][key]
    assert max(abs(o) for o in orders) < 0.3, orders
    # And the error stays O(1) of |grad phi| ~ pi: measured RMS 0.17-3.4.
    assert errors[-1] > 0.1, errors


@pytest.mark.parametrize("jitter", [0.1, 0.3])
def test_standard_laplacian_diverges_like_one_over_l0(order_tables, jitter):
    _, orders = order_tables[jitter]["lap standard"]
    # Measured -0.99, -1.02 (jitter 0.1) and -1.02, -1.03 (0.3).
    assert all(-1.2 < o < -0.7 for o in orders), orders


def test_consistent_operators_are_exact_for_polynomials():
    """Linear (corrected) and quadratic (LSMPS) fields to rounding on a 0.3 l0 jittered cloud.

    Measured max errors 2026-12-14 (1/l0 = 40, seed 9): corrected gradient 1.6e-14;
    LSMPS gradient 1.2e-14 (2.1 l0) and 3.6e-15 (4.0 l0); LSMPS Laplacian 2.3e-12 (2.1 l0)
    and 5.7e-13 (4.0 l0). Rounding grows like 1/l0 (gradient) and 1/l0^2 (Laplacian): at
    1/l0 = 80 the largest were 4.1e-14 and 1.1e-11. Bounds: 1e-12 and 3e-11 (rounding level).
    """
    l0, x, y, nr = jittered_cloud(40, 0.3, 9)
    off, idx, dist = _lists(l0, x, y)
    n0_g, _, _ = lattice_constants(l0)
    xi, yi = x[:nr], y[:nr]
    linear = 0.3 * x - 0.7 * y + 2.0
    quad = 1.5 * x * x - 0.8 * x * y + 0.6 * y * y + 0.3 * x - 0.7 * y + 2.0
    cx, cy = cs.corrected_gradient_coefficients(x, y, off, idx, dist, RE_GRADIENT * l0, n0_g, nr)
    assert np.abs(cs.pair_operator(linear, cx, off, idx, nr) - 0.3).max() < 1e-12
    assert np.abs(cs.pair_operator(linear, cy, off, idx, nr) + 0.7).max() < 1e-12
    for re in (RE_GRADIENT, RE_LAPLACIAN):
        lx, ly, ll = cs.lsmps_coefficients(x, y, off, idx, dist, re * l0, l0, nr)
        gx = cs.pair_operator(quad, lx, off, idx, nr)
        gy = cs.pair_operator(quad, ly, off, idx, nr)
        assert np.abs(gx - (3.0 * xi - 0.8 * yi + 0.3)).max() < 1e-12
        assert np.abs(gy - (-0.8 * xi + 1.2 * yi - 0.7)).max() < 1e-12
        assert np.abs(cs.pair_operator(quad, ll, off, idx, nr) - 4.2).max() < 3e-11


@pytest.mark.slow
def test_orders_hold_at_160():
    """One more rung, 80 -> 160, jitter 0.3 (about 30,000 particles).

    Measured 2026-12-14 (RMS orders 80 -> 160): corrected 1.01, LSMPS gradient 2.00 (2.1 l0)
    and 2.00 (4.0 l0), LSMPS Laplacian 1.02 (2.1 l0) and 1.38 (4.0 l0: falling towards its
    asymptotic 1); standard Laplacian -0.99, gradients 0.05 (min-reference), 0.01 (plain).
    """
    e80, e160 = operator_errors(80, 0.3), operator_errors(160, 0.3)
    orders = {k: float(np.log2(e80[k] / e160[k])) for k in e80}
    print(orders)
    for key, bound in MIN_ORDER.items():
        assert orders[key] >= bound, (key, orders[key])
    assert -1.2 < orders["lap standard"] < -0.7


# ---------------------------------------------------------------------------- shifting

# A |u| dt / l0 = 2 x 0.1 in the tests below; shifts are clipped at 0.2 l0.
SHIFT_A = 2.0
CFL = 0.1
MAX_FRACTION = 0.2


def _density_std_history(n, coefficient, shifts, seed=3):
    """std(n_i)/n0 (2.1 l0) of the rows deeper than 5 l0 inside, before each shift.

    Fluid rows jittered by 0.3 l0, padding (ghosts) on the exact lattice and never moved.
    """
    l0, x, y, nr = jittered_cloud(n, 0.3, seed, jitter_ghosts=False)
    n0_g, _, _ = lattice_constants(l0)
    ghosts_x, ghosts_y = x[nr:].copy(), y[nr:].copy()
    deep = (x[:nr] > PAD * l0) & (x[:nr] < 1 - PAD * l0)
    deep &= (y[:nr] > PAD * l0) & (y[:nr] < 1 - PAD * l0)
    speed = np.ones(x.size)
    history, largest = [], []
    for _ in range(shifts + 1):
        off, idx, dist = _lists(l0, x, y)
        density = ops.number_density(off, idx, dist, RE_GRADIENT * l0, nr)
        history.append(float(density[deep].std() / n0_g))
        dx, dy = sh.fickian_shift(
            x, y, speed, off, idx, dist, l0, coefficient, CFL * l0, nr, MAX_FRACTION
        )
        assert dx.shape == (nr,) and dy.shape == (nr,)
        largest.append(float(np.hypot(dx, dy).max() / l0))
        x[:nr] += dx
        y[:nr] += dy
    assert np.array_equal(x[nr:], ghosts_x) and np.array_equal(y[nr:], ghosts_y)
    return history, largest


def test_shifting_reduces_disorder():
    """A = 2, |u| dt = 0.1 l0, 1/l0 = 40, seed 3.

    Measured 2026-12-14: std(n)/n0 0.1624 before, 0.0793 after one shift, 0.0354 after 5,
    0.0244 after 10, 0.0186 after 20 (the floor of an isotropic disordered packing: 0.016
    after 60 shifts for every A in 1-6). Largest |dr| 0.2 l0 (the clip) on the first shift.
    Bounds 1.25 x the measured ratios.
    """
    history, largest = _density_std_history(40, SHIFT_A, 20)
    print("std(n)/n0:", np.round(history, 4), "max |dr|/l0:", np.round(largest, 4))
    assert history[1] < 1.25 * (0.0793 / 0.1624) * history[0]
    assert history[20] < 1.25 * (0.0186 / 0.1624) * history[0]
    assert all(b < a for a, b in zip(history[:10], history[1:11]))  # monotone at first
    assert max(largest) <= MAX_FRACTION * (1.0 + 1e-12)


@pytest.mark.slow
def test_shifting_stability_limit():
    """The shift is explicit diffusion of C: it only depends on A |u| dt / l0.

    Measured 2026-12-14 (40 shifts, 1/l0 = 40, |u| dt = 0.1 l0): A = 1, 2, 4, 6 end at
    std(n)/n0 = 0.0187, 0.0164, 0.0161, 0.0161 (from 0.1624); A = 6 (A |u| dt = 0.6 l0)
    overshoots once (largest |dr| 0.167 l0 at shift 5); A = 8 (0.8 l0) oscillates at the clip
    (|dr| = 0.2 l0 every shift, std stays 0.046). Bounds: 1.5 x 0.0187 and 0.5 x 0.046.
    """
    for coefficient in (1.0, 2.0, 4.0, 6.0):
        history, _ = _density_std_history(40, coefficient, 40)
        assert history[-1] < 1.5 * 0.0187, (coefficient, history[-1])
    history, largest = _density_std_history(40, 8.0, 40)
    assert history[-1] > 0.5 * 0.046 and min(largest[-10:]) > 0.9 * MAX_FRACTION


def test_taylor_correction_after_shift():
    """T = sin(pi x) sin(pi y) carried by shifted particles, 1/l0 = 80, jitter 0.3 l0, seed 4.

    Without correction the RMS error of T against T(r + dr) equals RMS(dr . grad T): measured
    2.1578e-3 vs 2.1579e-3 (RMS |dr| |grad T| is 3.04e-3), RMS |dr| = 0.110 l0. With
    T += dr . grad T the error falls to 2.30e-5 (corrected gradient, ratio 0.0107) and 9.07e-6
    (LSMPS at 2.1 l0, ratio 0.0042; the exact gradient gives 8.96e-6, the Taylor remainder).
    Halving dr twice: LSMPS 9.07e-6, 2.36e-6, 6.74e-7 (orders 1.94, 1.81: second order);
    corrected 2.30e-5, 9.48e-6, 4.25e-6 (orders 1.28, 1.16: its O(l0) gradient error times
    |dr| is first order in |dr|, with a small constant). Bounds 1.5 x measured, orders - 0.3.
    """
    l0, x, y, nr = jittered_cloud(80, 0.3, 4)
    off, idx, dist = _lists(l0, x, y)
    n0_g, _, _ = lattice_constants(l0)
    temperature = np.sin(PI * x) * np.sin(PI * y)
    xi, yi = x[:nr], y[:nr]
    grad_x = PI * np.cos(PI * xi) * np.sin(PI * yi)
    grad_y = PI * np.sin(PI * xi) * np.cos(PI * yi)
    re_g = RE_GRADIENT * l0
    cx, cy = cs.corrected_gradient_coefficients(x, y, off, idx, dist, re_g, n0_g, nr)
    lx, ly, _ = cs.lsmps_coefficients(x, y, off, idx, dist, re_g, l0, nr)
    gradients = {
        "corrected": [cs.pair_operator(temperature, c, off, idx, nr) for c in (cx, cy)],
        "lsmps": [cs.pair_operator(temperature, c, off, idx, nr) for c in (lx, ly)],
    }
    speed = np.ones(x.size)

    def rms(e):
        return float(np.sqrt(np.mean(e * e)))

    errors = {"none": [], "corrected": [], "lsmps": []}
    for factor in (1.0, 0.5, 0.25):
        dx, dy = sh.fickian_shift(
            x, y, speed, off, idx, dist, l0, SHIFT_A, CFL * l0 * factor, nr, 1.0
        )
        exact = np.sin(PI * (xi + dx)) * np.sin(PI * (yi + dy))
        carried = temperature[:nr]
        errors["none"].append(rms(carried - exact))
        if factor == 1.0:
            first_order = rms(dx * grad_x + dy * grad_y)
            assert abs(errors["none"][0] / first_order - 1.0) < 0.01  # measured 5e-5
        for name, (gx, gy) in gradients.items():
            errors[name].append(rms(carried + dx * gx + dy * gy - exact))
    print({k: np.round(v, 9) for k, v in errors.items()})
    ratio = {k: errors[k][0] / errors["none"][0] for k in ("corrected", "lsmps")}
    assert ratio["corrected"] < 1.5 * 0.0107, ratio
    assert ratio["lsmps"] < 1.5 * 0.0042, ratio
    lsmps_orders = np.log2(np.array(errors["lsmps"][:-1]) / np.array(errors["lsmps"][1:]))
    corrected_orders = np.log2(
        np.array(errors["corrected"][:-1]) / np.array(errors["corrected"][1:])
    )
    assert lsmps_orders.min() > 1.81 - 0.3, lsmps_orders
    assert corrected_orders.min() > 1.16 - 0.3, corrected_orders


@pytest.mark.slow
def test_cost_per_call_at_40000():
    """CPU time per call on a 200 x 200 jittered (0.1 l0) lattice, 4.0 l0 lists (1.83e6 pairs).

    Measured 2026-12-14 (loaded 2-core machine, load 5-6; serial kernels, PARALLEL = False),
    against gradient_min_reference (21-24 ms): corrected_gradient_coefficients 19-27 ms
    (0.9-1.15 x), lsmps_coefficients 69-73 ms at 2.1 l0 (3.0-3.2 x) and 91-117 ms at
    4.0 l0 (4.2-4.9 x), pair_operator 6 ms (0.27 x), fickian_shift 17-18 ms (0.75-0.8 x).
    Bounds: 2 x the largest measured ratio.
    """
    n = 200
    l0 = 1.0 / n
    c = (np.arange(n) + 0.5) * l0
    gx, gy = np.meshgrid(c, c)
    rng = np.random.default_rng(1)
    x = gx.ravel() + rng.uniform(-0.1, 0.1, n * n) * l0
    y = gy.ravel() + rng.uniform(-0.1, 0.1, n * n) * l0
    grid = CellGrid.covering(-l0, -l0, 1 + l0, 1 + l0, RE_LAPLACIAN * l0)
    off, idx, dist = neighbour_lists(x, y, RE_LAPLACIAN * l0, grid)
    rows = x.size
    n0_g, _, _ = lattice_constants(l0)
    phi = np.sin(3 * x) * np.cos(2 * y)
    speed = np.ones(rows)
    coef, _ = cs.corrected_gradient_coefficients(x, y, off, idx, dist, 2.1 * l0, n0_g, rows)
    calls = {
        "min_reference": lambda: ops.gradient_min_reference(
            phi, x, y, off, idx, dist, 2.1 * l0, 2 / n0_g, rows
        ),
        "corrected": lambda: cs.corrected_gradient_coefficients(
            x, y, off, idx, dist, 2.1 * l0, n0_g, rows
        ),
        "lsmps_2.1": lambda: cs.lsmps_coefficients(x, y, off, idx, dist, 2.1 * l0, l0, rows),
        "lsmps_4.0": lambda: cs.lsmps_coefficients(x, y, off, idx, dist, 4.0 * l0, l0, rows),
        "pair_operator": lambda: cs.pair_operator(phi, coef, off, idx, rows),
        "shift": lambda: sh.fickian_shift(
            x, y, speed, off, idx, dist, l0, 2.0, 0.1 * l0, rows, 0.2
        ),
    }
    cost = {}
    for name, call in calls.items():
        call()
        start = time.process_time()
        for _ in range(5):
            call()
        cost[name] = (time.process_time() - start) / 5
    print({k: f"{v * 1e3:.1f} ms" for k, v in cost.items()})
    base = cost["min_reference"]
    assert cost["corrected"] < 2 * 1.15 * base
    assert cost["lsmps_2.1"] < 2 * 3.2 * base
    assert cost["lsmps_4.0"] < 2 * 4.9 * base
    assert cost["pair_operator"] < 2 * 0.28 * base
    assert cost["shift"] < 2 * 0.8 * base
