"""The viscous AMG's sparsified Laplacian keeps what makes the operator; the option is checked."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mps.options import MPSOptions, OptionsError
from mps.viscous_amg import ViscousPreconditioner, folded_matrix, sparsified_laplacian


def _standard_laplacian(n_side: int = 12, re: float = 4.0, coef: float = 0.7):
    """[L_ff | L_fg] as mps.kernels.operators.laplacian_rows makes it (entries coef (re / r - 1),
    diagonal first in each row, rows summing to zero) on a jittered lattice whose last row of
    particles stands for the ghosts."""
    rng = np.random.default_rng(3)
    g = np.arange(n_side, dtype=float)
    x, y = (a.ravel() + 0.1 * rng.standard_normal(n_side * n_side) for a in np.meshgrid(g, g))
    n_fluid = x.size - n_side
    indptr, cols, data = [0], [], []
    for i in range(n_fluid):
        r = np.hypot(x - x[i], y - y[i])
        near = np.flatnonzero((r > 0) & (r < re))
        w = coef * (re / r[near] - 1.0)
        cols += [i, *near]
        data += [-w.sum(), *w]
        indptr.append(len(data))
    # Built from (data, indices, indptr) as the solver does, so each diagonal stays first.
    L = sp.csr_matrix((data, cols, indptr), shape=(n_fluid, x.size))
    diagonal = np.asarray(indptr[:-1])
    return L, diagonal, x, y, re, coef


def test_sparsified_keeps_row_sums_and_second_moments_with_fewer_pairs():
    L, diagonal, x, y, re, coef = _standard_laplacian()
    S = sparsified_laplacian(L, diagonal, re, coef, 1.5)
    assert S.nnz < 0.3 * L.nnz
    np.testing.assert_allclose(S @ np.ones(L.shape[1]), 0.0, atol=1e-12)

    def moments(m):
        c = m.tocoo()
        off = c.row != c.col
        r2 = (x[c.row] - x[c.col]) ** 2 + (y[c.row] - y[c.col]) ** 2
        return np.bincount(c.row[off], c.data[off] * r2[off], m.shape[0])

    np.testing.assert_allclose(moments(S), moments(L), rtol=1e-12)
    c = S.tocoo()
    off = c.row != c.col
    assert np.hypot(x[c.row[off]] - x[c.col[off]], y[c.row[off]] - y[c.col[off]]).max() < 1.5


def test_sparsified_at_the_whole_stencil_is_the_laplacian_and_folding_adds_the_ghosts():
    L, diagonal, x, y, re, coef = _standard_laplacian()
    S = sparsified_laplacian(L, diagonal, re, coef, re)
    assert np.abs((S - L).toarray()).max() == pytest.approx(0.0, abs=1e-12)
    nf = L.shape[0]
    # A mirror that copies fluid particle k to ghost k (sign -1: a no-slip component).
    mirror = sp.csr_matrix(
        (np.ones(L.shape[1] - nf), (np.arange(L.shape[1] - nf),) * 2), shape=(L.shape[1] - nf, nf)
    )
    sign = -np.ones(L.shape[1] - nf)
    M = folded_matrix(L, mirror, sign, alpha=2.0)
    u = np.random.default_rng(0).standard_normal(nf)
    ghosts = sign * (mirror @ u)
    np.testing.assert_allclose(M @ u, u - 2.0 * (L @ np.concatenate([u, ghosts])), atol=1e-12)


def test_the_amg_preconditioner_is_an_option_of_the_standard_laplacian_only():
    assert MPSOptions().viscosity_preconditioner == "jacobi"
    assert MPSOptions(viscosity_preconditioner="amg").viscosity_preconditioner == "amg"
    with pytest.raises(OptionsError, match="viscosity_preconditioner.*allowed: jacobi, amg"):
        MPSOptions(viscosity_preconditioner="ilu")
    with pytest.raises(OptionsError, match="needs laplacian = standard"):
        MPSOptions(viscosity_preconditioner="amg", laplacian="lsmps")


def test_the_hierarchy_is_reused_until_it_goes_stale_or_is_invalidated():
    L, diagonal, x, y, re, coef = _standard_laplacian()
    nf = L.shape[0]
    mirror = sp.csr_matrix((L.shape[1] - nf, nf))  # no ghosts in use
    M = folded_matrix(L, mirror, np.ones(L.shape[1] - nf), alpha=30.0)
    pc = ViscousPreconditioner()
    built = []

    def build():
        built.append(1)
        return M

    first = pc.operator(build)
    assert pc.rebuilds == 1 and not pc.reused
    b = np.random.default_rng(1).standard_normal(nf)
    _, info = spla.bicgstab(M, b, rtol=1e-10, M=first)
    assert info == 0
    pc.record(4)
    pc.operator(build)
    pc.record(6)  # within the rule: max(1.5 x 4, 4 + 3)
    assert pc.rebuilds == 1 and pc.reused
    pc.record(8)  # beyond it: rebuilt at the next use
    pc.operator(build)
    assert pc.rebuilds == 2 and not pc.reused
    pc.invalidate()
    pc.operator(build)
    assert pc.rebuilds == 3 and len(built) == 3
