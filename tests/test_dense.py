"""ase_bubbles.kernels.dense: SciPy's LAPACK routines called directly, against SciPy's own front ends.

The kernels promise the same results to the bit (they call the same routines with the
same arguments), so equality here is exact, on the sizes a short chain produces and
on matrices like the ones the sweep factorises (a shifted, reduced force Jacobian).
"""

import numpy as np
import pytest
import scipy.linalg
from scipy.linalg import LinAlgWarning

from ase_bubbles.kernels.dense import lowest_eigenpair, lu_factor, lu_solve
from ase_bubbles.protocol.stability import hessian, reduced_jacobian
from ase_bubbles.system import make_system


def matrices(seed=0):
    rng = np.random.default_rng(seed)
    for n in (1, 2, 5, 29, 30, 87):
        a = rng.standard_normal((n, n))
        yield a, a + a.T  # general, symmetric (indefinite)
    atoms = make_system("soft", 10, 0.4, length=9.0)
    atoms.positions[:, :2] += 0.05 * rng.standard_normal((10, 2))
    _, reduced = reduced_jacobian(atoms, hessian(atoms))
    yield reduced + 1e-4 * np.eye(len(reduced)), 0.5 * (reduced + reduced.T)


def test_lu_factor_and_solve_are_scipys_to_the_bit():
    rng = np.random.default_rng(1)
    for general, _ in matrices():
        b = rng.standard_normal(len(general))
        lu, piv = lu_factor(general)
        expect_lu, expect_piv = scipy.linalg.lu_factor(general)
        assert np.array_equal(lu, expect_lu) and np.array_equal(piv, expect_piv)
        x = lu_solve((lu, piv), b)
        assert np.array_equal(x, scipy.linalg.lu_solve((expect_lu, expect_piv), b))
        np.testing.assert_allclose(general @ x, b, atol=1e-8 * np.abs(b).max() * np.linalg.cond(general))


def test_lowest_eigenpair_is_scipys_eigh_to_the_bit():
    for _, symmetric in matrices(seed=2):
        value, vector = lowest_eigenpair(symmetric)
        values, vectors = scipy.linalg.eigh(symmetric, subset_by_index=[0, 0])
        assert value == values[0] and np.array_equal(vector, vectors[:, 0])
        assert value == pytest.approx(np.linalg.eigvalsh(symmetric)[0], abs=1e-12 * np.abs(symmetric).max())
        np.testing.assert_allclose(symmetric @ vector, value * vector, atol=1e-10 * np.abs(symmetric).max())


def test_singular_and_non_finite_input():
    with pytest.warns(LinAlgWarning, match="exactly zero"):
        lu_factor(np.array([[1.0, 2.0], [2.0, 4.0]]))
    bad = np.eye(3)
    bad[1, 2] = np.nan
    for call in (lambda: lu_factor(bad), lambda: lowest_eigenpair(bad),
                 lambda: lu_solve(lu_factor(np.eye(3)), np.array([1.0, np.inf, 0.0]))):
        with pytest.raises(ValueError, match="infs or NaNs"):
            call()
