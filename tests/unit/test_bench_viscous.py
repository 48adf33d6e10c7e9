"""The viscous-preconditioner benchmark's sparsified matrix keeps what makes the operator."""

import numpy as np
import pytest
import scipy.sparse as sp

from comparisons.bench_viscous import sparsified


def _wide_laplacian_system(n_side: int = 12, radius: float = 3.1, alpha: float = 50.0):
    """I - alpha L on a jittered lattice, L a wide-stencil graph Laplacian (weights 1/r),
    with a wall-like loss on the first row: a matrix shaped like the MPS viscous one."""
    rng = np.random.default_rng(3)
    g = np.arange(n_side, dtype=float)
    x, y = (a.ravel() + 0.1 * rng.standard_normal(n_side * n_side) for a in np.meshgrid(g, g))
    d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
    w = np.where((d > 0) & (d < radius), 1.0 / np.where(d > 0, d, 1.0), 0.0)
    L = w - np.diag(w.sum(axis=1))
    L[np.arange(n_side), np.arange(n_side)] -= 2.0  # the Dirichlet-like wall row
    return sp.csr_matrix(np.eye(x.size) - alpha * L), x, y


def test_sparsified_keeps_row_sums_and_second_moments_with_fewer_pairs():
    M, x, y = _wide_laplacian_system()
    S = sparsified(M, x, y, 1.5)
    assert S.nnz < 0.4 * M.nnz
    ones = np.ones(M.shape[0])
    np.testing.assert_allclose(S @ ones, M @ ones, rtol=0, atol=1e-9)
    coo_m, coo_s = M.tocoo(), S.tocoo()

    def moments(c):
        off = c.row != c.col
        r2 = (x[c.row] - x[c.col]) ** 2 + (y[c.row] - y[c.col]) ** 2
        return np.bincount(c.row[off], c.data[off] * r2[off], M.shape[0])

    np.testing.assert_allclose(moments(coo_s), moments(coo_m), rtol=1e-12)
    # Only pairs within the radius are kept off the diagonal.
    off = coo_s.row != coo_s.col
    r = np.hypot(x[coo_s.row[off]] - x[coo_s.col[off]], y[coo_s.row[off]] - y[coo_s.col[off]])
    assert r.max() < 1.5


def test_sparsified_at_the_whole_stencil_is_the_matrix():
    M, x, y = _wide_laplacian_system()
    S = sparsified(M, x, y, 10.0)
    assert np.abs((S - M).toarray()).max() == pytest.approx(0.0, abs=1e-9)
