"""Is a relaxed configuration a minimum?  The lowest eigenmode of the Hessian.

A straight chain past the buckling threshold (physics.md §2) and a planar
zig-zag past its out-of-plane threshold are saddles that an optimiser, which
preserves their symmetry exactly, never leaves.  After each relaxation the
sweep asks for the lowest eigenvalue of the full Hessian (calculator + trap)
and, if it is negative, pushes the configuration along that mode.

The Hessian is the calculator's analytic one where it offers ``hessian(atoms)``
(soft spheres), else central finite differences of the total forces.  Units:
lengths in D, eigenvalues in force per D (k_b or γ).
"""

import numpy as np
import scipy.linalg
from scipy.sparse.linalg import LinearOperator, eigsh

from .trap import trap_of

#: Above this many coordinates the dense Hessian is replaced by Lanczos on Hessian-vector products.
DENSE_MAX = 600


def _total_forces(atoms, positions):
    saved = atoms.positions.copy()
    atoms.positions = positions
    try:
        return atoms.get_forces().ravel().copy()
    finally:
        atoms.positions = saved


def _trap_hessian_diagonal(atoms):
    diag = np.zeros((len(atoms), 3))
    trap = trap_of(atoms)
    if trap is not None:
        idx = slice(None) if trap.indices is None else trap.indices
        diag[idx, :2] += trap.k
    return diag.ravel()


def hessian(atoms, step=1e-5):
    """Dense Hessian (3N, 3N) of the total energy (calculator + trap), force per D.

    Parameters
    ----------
    atoms : ase.Atoms
        With a calculator; its trap, if any, is included.
    step : float
        Forward-difference step in D, used only when the calculator has no
        analytic ``hessian``.
    """
    calc = atoms.calc
    if hasattr(calc, "hessian"):
        return calc.hessian(atoms) + np.diag(_trap_hessian_diagonal(atoms))
    x0 = atoms.positions.copy()
    f0 = _total_forces(atoms, x0)
    n3 = x0.size
    hess = np.empty((n3, n3))
    for a in range(n3):
        dx = np.zeros(n3)
        dx[a] = step
        # forward differences: half the force calls of central ones, and O(step) is ample
        # to tell a saddle (eigenvalues ~1e-3 and more) from a minimum
        hess[a] = (f0 - _total_forces(atoms, x0 + dx.reshape(x0.shape))) / step
    return 0.5 * (hess + hess.T)


def lowest_mode(atoms, step=1e-5, guess=None):
    """Lowest eigenvalue (force per D) and unit eigenvector (N, 3) of the total Hessian.

    Dense diagonalisation up to :data:`DENSE_MAX` coordinates; beyond, ARPACK
    (``scipy.sparse.linalg.eigsh``) on finite-difference Hessian-vector
    products, started from ``guess`` (e.g. the previous step's mode).
    """
    n3 = 3 * len(atoms)
    if n3 <= DENSE_MAX or hasattr(atoms.calc, "hessian") and n3 <= 3 * DENSE_MAX:
        values, vectors = scipy.linalg.eigh(hessian(atoms, step), subset_by_index=[0, 0])
        return float(values[0]), vectors[:, 0].reshape(-1, 3)
    x0 = atoms.positions.copy()

    def matvec(v):
        dx = step * np.asarray(v).reshape(x0.shape) / max(np.linalg.norm(v), 1e-300)
        scale = max(np.linalg.norm(v), 1e-300)
        return scale * (_total_forces(atoms, x0 - dx) - _total_forces(atoms, x0 + dx)) / (2 * step)

    op = LinearOperator((n3, n3), matvec=matvec, dtype=float)
    v0 = None if guess is None else np.asarray(guess, dtype=float).ravel()
    values, vectors = eigsh(op, k=1, which="SA", v0=v0, tol=1e-6)
    return float(values[0]), vectors[:, 0].reshape(-1, 3)
