"""The sparse Jacobian container (kernels/jacobian.py) against dense linear algebra.

J = A − Dᵀ H⁻¹ B is built from random sparse factors and compared with the same expression
formed densely by numpy; shifted solves with a rank-one penalty against numpy's solve; the
inertia count against numpy's eigenvalues.
"""

import numpy as np
import pytest
import scipy.sparse as sp

from ase_bubbles.kernels.jacobian import SparseJacobian, block_matrix, triplet_matrix


def random_factors(seed, n=90, c=25):
    rng = np.random.default_rng(seed)
    a = sp.random(n, n, density=0.05, random_state=seed, format="csr")
    a = a + a.T + sp.diags(rng.normal(size=n))
    d = sp.random(c, n, density=0.08, random_state=seed + 1, format="csr")
    b = sp.random(c, n, density=0.08, random_state=seed + 2, format="csr")
    k = sp.random(c, c, density=0.1, random_state=seed + 3)
    h = sp.diags(rng.uniform(2.0, 3.0, c)) + 0.2 * (k + k.T)  # diagonally dominant: positive definite
    return a, d, b, h


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_schur_products_solves_and_array_are_the_dense_ones(seed):
    a, d, b, h = random_factors(seed)
    dense = a.toarray() - d.toarray().T @ np.linalg.solve(h.toarray(), b.toarray())
    jac = SparseJacobian(a, d, b, h)
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(a.shape[0])
    np.testing.assert_allclose(jac.toarray(), dense, atol=1e-12)
    np.testing.assert_allclose(jac.diagonal(chunk=7), np.diagonal(dense), atol=1e-12)
    np.testing.assert_allclose(jac @ x, dense @ x, atol=1e-12)
    np.testing.assert_allclose(jac.T @ x, dense.T @ x, atol=1e-12)
    rotation = rng.standard_normal((a.shape[0], 1))
    rotation /= np.linalg.norm(rotation)
    solve = jac.shifted_solver(0.7, rotation, 5.0)
    np.testing.assert_allclose(solve(x), np.linalg.solve(dense + 0.7 * np.eye(len(x)) + 5.0 * rotation @ rotation.T, x),
                               atol=1e-9)
    # derived operators: scaled, plus a diagonal, restricted to some coordinates
    diagonal, free = rng.standard_normal(len(x)), np.arange(3, len(x), 2)
    np.testing.assert_allclose(jac.scaled(-2.0).plus_diagonal(diagonal).toarray(), -2.0 * dense + np.diag(diagonal),
                               atol=1e-11)
    np.testing.assert_allclose(jac.restrict(free).toarray(), dense[np.ix_(free, free)], atol=1e-12)
    zeroed = jac.zero_coordinates([0, 5]).toarray()
    assert not zeroed[[0, 5]].any() and not zeroed[:, [0, 5]].any()
    assert jac.count_below(0.0) is None  # no inertia certificate with a Schur part


@pytest.mark.parametrize("value", [-3.0, -0.1, 0.0, 0.4, 2.5])
def test_inertia_counts_the_eigenvalues_below(value):
    a, _, _, _ = random_factors(5, n=120)
    rng = np.random.default_rng(7)
    v = rng.standard_normal((120, 1))
    v /= np.linalg.norm(v)
    jac = SparseJacobian(a, symmetric=True)
    assert jac.count_below(value) == int((np.linalg.eigvalsh(a.toarray()) < value).sum())
    with_penalty = np.linalg.eigvalsh(a.toarray() + 50.0 * v @ v.T)
    assert jac.count_below(value, v, 50.0) == int((with_penalty < value).sum())


def test_triplets_add_duplicates_dense_and_sparse():
    rows, cols, vals = np.array([0, 1, 0, 2]), np.array([1, 1, 1, 0]), np.array([1.0, 2.0, 3.0, 4.0])
    expected = np.array([[0.0, 4.0], [0.0, 2.0], [4.0, 0.0]])
    np.testing.assert_array_equal(triplet_matrix(rows, cols, vals, (3, 2), False), expected)
    np.testing.assert_array_equal(triplet_matrix(rows, cols, vals, (3, 2), True).toarray(), expected)
    blocks = np.arange(18.0).reshape(2, 3, 3)
    full = block_matrix([0, 1], [1, 1], blocks, 2)
    np.testing.assert_array_equal(full[:3, 3:], blocks[0])
    np.testing.assert_array_equal(full[3:, 3:], blocks[1])
    np.testing.assert_array_equal(block_matrix([0, 1], [1, 1], blocks, 2, sparse=True).toarray(), full)
