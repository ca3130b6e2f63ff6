"""The small dense solves of a short chain (3N ≲ 150) through SciPy's LAPACK wrappers directly.

At N = 10 (a 29 × 29 reduced Jacobian) ``scipy.linalg.lu_factor``, ``lu_solve``
and ``eigh`` spend as long in their Python front ends (batching, finiteness
checks, workspace queries) as LAPACK spends on the arithmetic, and a sweep calls
them a few times per step.  These call the same LAPACK routines (``dgetrf``,
``dgetrs``, ``dsyevr``) with the same arguments, so the results are the same to
the bit (tests/test_dense.py); input is checked once, for finiteness.
Arrays are float64; units are the caller's.
"""

import warnings
from functools import lru_cache

import numpy as np
from scipy.linalg import LinAlgError, LinAlgWarning, lapack


def _finite(a, name):
    a = np.asarray(a, dtype=float)
    if not np.isfinite(a).all():
        raise ValueError(f"{name} must not contain infs or NaNs")
    return a


def lu_factor(a):
    """LU factorisation with partial pivoting ``(lu, piv)`` of the square matrix ``a``
    (:func:`scipy.linalg.lu_factor`: ``dgetrf``; warns as it does if ``a`` is exactly singular)."""
    lu, piv, info = lapack.dgetrf(_finite(a, "the matrix"))
    if info < 0:
        raise ValueError(f"illegal value in argument {-info} of the LU factorisation (getrf)")
    if info > 0:
        warnings.warn(f"Diagonal number {info} is exactly zero. Singular matrix.", LinAlgWarning, stacklevel=2)
    return lu, piv


def lu_solve(factor, b):
    """The solution x of a x = ``b`` from ``factor`` = :func:`lu_factor` (a) (:func:`scipy.linalg.lu_solve`)."""
    lu, piv = factor
    x, info = lapack.dgetrs(lu, piv, _finite(b, "the right-hand side"))
    if info != 0:
        raise ValueError(f"illegal value in argument {-info} of the LU solve (getrs)")
    return x


@lru_cache(maxsize=16)
def _syevr_workspace(n):
    lwork, liwork, info = lapack.dsyevr_lwork(n, lower=1)
    if info != 0:
        raise LinAlgError(f"the eigensolver's workspace query failed (info {info})")
    return int(lwork), int(liwork)


def lowest_eigenpair(a):
    """The lowest eigenvalue and its unit eigenvector (n,) of the symmetric matrix ``a`` (its lower
    triangle): :func:`scipy.linalg.eigh` with ``subset_by_index=[0, 0]`` (``dsyevr``)."""
    a = _finite(a, "the matrix")
    lwork, liwork = _syevr_workspace(a.shape[0])
    w, v, found, _, info = lapack.dsyevr(a, compute_v=1, range="I", il=1, iu=1, lower=1,
                                          lwork=lwork, liwork=liwork)
    if info != 0 or found != 1:
        raise LinAlgError(f"the symmetric eigensolver (syevr) failed (info {info})")
    return float(w[0]), v[:, 0]
