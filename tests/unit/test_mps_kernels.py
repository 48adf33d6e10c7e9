"""Numba kernels against brute-force NumPy versions (mps.kernels.numpy_reference)."""

import numpy as np
import pytest
import scipy.sparse as sp

from mps.kernels import numpy_reference as ref
from mps.kernels import operators as ops
from mps.options import MPSOptions
from mps.run import prepare
from mps.scene import load_scene

# Agreement bound for the same sums taken in another order: 1e-12 relative (rounding only).
RTOL = 1e-12


@pytest.fixture(scope="module")
def jittered():
    stepper = prepare(
        load_scene("hot_blob"),
        MPSOptions(particles=400, arrangement="jitter", jitter_amplitude=0.3, arrangement_seed=7),
    )
    state = stepper.initial_state()
    return stepper, state, stepper.find_neighbours(state)


def _close(a, b):
    scale = max(np.abs(b).max(), 1.0)
    assert np.abs(a - b).max() <= RTOL * scale


def test_neighbour_lists_equal_brute_force(jittered):
    stepper, state, hood = jittered
    radius = stepper.system.constants.re_laplacian
    brute = ref.brute_force_neighbours(state.x, state.y, radius)
    for i, expected in enumerate(brute):
        row = np.sort(hood.indices[hood.offsets[i] : hood.offsets[i + 1]])
        assert np.array_equal(row, expected), i
    r = np.hypot(
        state.x[hood.indices] - np.repeat(state.x, np.diff(hood.offsets)),
        state.y[hood.indices] - np.repeat(state.y, np.diff(hood.offsets)),
    )
    _close(hood.distances, r)


def test_operators_equal_numpy(jittered, rng):
    stepper, state, hood = jittered
    c = stepper.system.constants
    x, y = state.x, state.y
    n = x.size
    args = (hood.offsets, hood.indices, hood.distances)
    _close(ops.number_density(*args, c.re_gradient, n), ref.number_density(x, y, c.re_gradient))
    phi = rng.standard_normal(n)
    _close(
        ops.laplacian(phi, *args, c.re_laplacian, c.laplacian_coef, n),
        ref.laplacian(phi, x, y, c.re_laplacian, c.laplacian_coef),
    )
    gx, gy = ops.gradient_min_reference(phi, x, y, *args, c.re_gradient, c.gradient_coef, n)
    rx, ry = ref.gradient_min_reference(phi, x, y, c.re_gradient, c.gradient_coef)
    _close(gx, rx)
    _close(gy, ry)
    u, v = rng.standard_normal(n), rng.standard_normal(n)
    _close(
        ops.divergence(u, v, x, y, *args, c.re_gradient, c.gradient_coef, n),
        ref.divergence(u, v, x, y, c.re_gradient, c.gradient_coef),
    )


def test_pressure_matrix_equals_numpy_and_is_symmetric(jittered):
    stepper, state, hood = jittered
    s = stepper.system
    c = s.constants
    m = s.n_ppe
    indptr, cols, data, _ = ops.laplacian_matrix(
        hood.offsets, hood.indices, hood.distances, c.re_laplacian, c.laplacian_coef, m, m
    )
    A = sp.csr_matrix((data, cols, indptr), shape=(m, m)).toarray()
    dense = ref.laplacian_matrix_dense(
        state.x[:m], state.y[:m], c.re_laplacian, c.laplacian_coef, m, m
    )
    _close(A, dense)
    assert np.array_equal(A, A.T)
    _close(A.sum(axis=1), np.zeros(m))  # graph Laplacian: constants are its null space


def test_mirror_interpolation_is_exact_for_linear_fields(jittered):
    stepper, state, hood = jittered
    s = stepper.system
    f = 0.3 + 1.7 * state.x[: s.n_fluid] - 0.4 * state.y[: s.n_fluid]
    g = s.ghosts
    _close(hood.mirror @ f, 0.3 + 1.7 * g.mirror_x - 0.4 * g.mirror_y)


def test_fused_pressure_system_equals_separate_kernels(jittered, rng):
    stepper, state, hood = jittered
    s = stepper.system
    c = s.constants
    m = s.n_ppe
    x = state.x + 0.05 * s.l0 * rng.standard_normal(state.x.size)
    y = state.y + 0.05 * s.l0 * rng.standard_normal(state.y.size)
    dist, density, indptr, cols, data = ops.pressure_system(
        x, y, hood.offsets, hood.indices, c.re_laplacian, c.re_gradient, -c.laplacian_coef, m
    )
    expected_dist = ops.pair_distances(x, y, hood.offsets, hood.indices, m)
    assert np.array_equal(dist, expected_dist)
    _close(density, ops.number_density(hood.offsets, hood.indices, dist, c.re_gradient, m))
    e_ptr, e_cols, e_data, _ = ops.laplacian_matrix(
        hood.offsets, hood.indices, dist, c.re_laplacian, -c.laplacian_coef, m, m
    )
    assert np.array_equal(indptr, e_ptr) and np.array_equal(cols, e_cols)
    _close(data, e_data)


def test_drop_weak_couplings_keeps_a_symmetric_graph_laplacian(jittered):
    stepper, state, hood = jittered
    s = stepper.system
    c = s.constants
    m = s.n_ppe
    indptr, cols, data, _ = ops.laplacian_matrix(
        hood.offsets, hood.indices, hood.distances, c.re_laplacian, -c.laplacian_coef, m, m
    )
    threshold = c.laplacian_coef * (c.re_laplacian / (2.5 * s.l0) - 1.0)
    p, k, d = ops.drop_weak_couplings(indptr, cols, data, threshold)
    B = sp.csr_matrix((d, k, p), shape=(m, m)).toarray()
    A = sp.csr_matrix((data, cols, indptr), shape=(m, m)).toarray()
    off = ~np.eye(m, dtype=bool)
    kept = off & (np.abs(A) > threshold)
    assert np.array_equal(B[kept], A[kept]) and not np.any(B[off & ~kept])
    assert np.array_equal(B, B.T)
    _close(B.sum(axis=1), np.zeros(m))
    assert 0 < kept.sum() < (off & (A != 0)).sum()  # something dropped, something kept
