"""The force Jacobian J = −∂F/∂x of a long column in sparse form (force per length).

Soft spheres: J is the Hessian of the energy, one 3×3 block per touching pair and per
bubble, as sparse as the contact graph.  Morse–Witten contact forces: implicit
differentiation of the contact problem (:meth:`ase_bubbles.kernels.contacts.ContactSolution.
centre_force_jacobian`, docs/theory.md) gives the Schur complement

    J = A − Dᵀ H⁻¹ B,

A (3N, 3N) the part at fixed contact forces, D and B (C, 3N) how the gaps of the C loaded
contacts move with the centres, H (C, C) the Hessian of the contact problem.  All four are
as sparse as the contact graph, but H⁻¹, hence J, is dense (a displacement changes every
contact force, with a weight that decays along the column).  :class:`SparseJacobian` keeps
the four factors: a product J v costs one sparse solve with H, and a shifted solve
(J + s I + V C Vᵀ) x = b (Newton steps, shift-invert eigenvalues; V a few penalty vectors such
as the rotation about the tube axis) is one sparse LU (SuperLU) of the bordered matrix

    [A + s I   −Dᵀ     V   ] [x]   [b]
    [B         −H      0   ] [y] = [0]        (y = H⁻¹ B x,  t = C Vᵀ x),
    [Vᵀ         0    −C⁻¹  ] [t]   [0]

of size 3N + C + p with O(N) non-zeros (the solves factor it without the V rows and
columns, which would fill the factors, and add V by the Sherman–Morrison–Woodbury formula).  Without the Schur part and with A symmetric the
bordered matrix is symmetric, and the signs of the pivots of its LDLᵀ factorisation count
the eigenvalues below a shift (Sylvester's law of inertia), which certifies the lowest one.
Units: whatever the caller's (the calculators: force per D).
"""

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from scipy.sparse.linalg import LinearOperator, splu


def triplet_matrix(rows, cols, values, shape, sparse):
    """Sum of ``values`` at (``rows``, ``cols``) (duplicates add) as a CSR matrix or a dense array."""
    if sparse:
        return sp.csr_matrix((values, (rows, cols)), shape=shape)
    flat = np.bincount(np.ravel_multi_index((rows, cols), shape), weights=values, minlength=shape[0] * shape[1])
    return flat.reshape(shape)


def block_matrix(first, second, blocks, n, sparse=False):
    """(3N, 3N) matrix from 3×3 ``blocks`` (B, 3, 3) at block rows ``first`` and columns ``second``
    (duplicates add): dense, or CSR with ``sparse``."""
    xyz = np.arange(3)
    rows = (3 * np.asarray(first)[:, None, None] + xyz[:, None]).repeat(3, axis=2)
    cols = (3 * np.asarray(second)[:, None, None] + xyz[None, :]).repeat(3, axis=1)
    return triplet_matrix(rows.ravel(), cols.ravel(), np.asarray(blocks, dtype=float).ravel(), (3 * n, 3 * n), sparse)


class SparseJacobian(LinearOperator):
    """J = A − Dᵀ H⁻¹ B (n, n) from sparse factors; J = A when ``d`` is None.

    Parameters
    ----------
    a : (n, n) sparse or dense
        The explicit part.
    d, b : (C, n) sparse, optional
        Left and right factors of the Schur part.
    h : (C, C) sparse, optional
        The symmetric positive definite middle factor.
    symmetric : bool
        Whether J is symmetric (a Hessian); then ``eigsh`` and the inertia certificate apply.

    Attributes
    ----------
    lowest : float or None
        The lowest eigenvalue (real part) on the free coordinates once found
        (:func:`ase_bubbles.protocol.stability.lowest_mode` leaves it there), else None.
    """

    def __init__(self, a, d=None, b=None, h=None, symmetric=False):
        a = sp.csr_matrix(a)
        super().__init__(dtype=np.float64, shape=a.shape)
        self.a = a
        schur = d is not None and d.shape[0] > 0
        self.d = sp.csr_matrix(d) if schur else None
        self.b = sp.csr_matrix(b) if schur else None
        self.h = sp.csc_matrix(h) if schur else None
        self.symmetric = bool(symmetric)
        self.lowest = None
        self._h_lu = None

    @property
    def schur(self):
        """True if J has a Schur part (it is then dense as a matrix)."""
        return self.d is not None

    @property
    def nnz(self):
        """Stored non-zeros of all factors: O(N) for a column."""
        return self.a.nnz + (self.d.nnz + self.b.nnz + self.h.nnz if self.schur else 0)

    def _solve_h(self, rhs):
        if self._h_lu is None:
            self._h_lu = splu(self.h)
        return self._h_lu.solve(rhs)

    def _matvec(self, x):
        x = np.ravel(x)
        y = self.a @ x
        if self.schur:
            y = y - self.d.T @ self._solve_h(self.b @ x)
        return y

    def _rmatvec(self, x):
        x = np.ravel(x)
        y = self.a.T @ x
        if self.schur:  # H is symmetric
            y = y - self.b.T @ self._solve_h(self.d @ x)
        return y

    def _derived(self, a, d=None):
        out = SparseJacobian(a, self.d if d is None else d, self.b, self.h, self.symmetric)
        out._h_lu = self._h_lu
        return out

    def scaled(self, factor):
        """factor · J."""
        return self._derived(factor * self.a, None if not self.schur else factor * self.d)

    def plus_diagonal(self, diagonal):
        """J + diag(``diagonal``) (e.g. the trap's stiffness)."""
        return self._derived(self.a + sp.diags(np.asarray(diagonal, dtype=float)))

    def zero_coordinates(self, index):
        """J with the rows and columns of coordinates ``index`` set to zero (fixed coordinates)."""
        keep = np.ones(self.shape[0])
        keep[index] = 0.0
        mask = sp.diags(keep)
        out = SparseJacobian(mask @ self.a @ mask, None if not self.schur else self.d @ mask,
                             None if not self.schur else self.b @ mask, self.h, self.symmetric)
        out._h_lu = self._h_lu
        return out

    def restrict(self, free):
        """J on the coordinates ``free`` (index array) only: rows and columns kept."""
        a = self.a[free][:, free]
        if not self.schur:
            return SparseJacobian(a, symmetric=self.symmetric)
        out = SparseJacobian(a, self.d[:, free], self.b[:, free], self.h, self.symmetric)
        out._h_lu = self._h_lu
        return out

    def diagonal(self, chunk=256):
        """The diagonal of J (n,): diag(A) − diag(Dᵀ H⁻¹ B), the latter from solves with H on
        ``chunk`` columns of B at a time (O(n) memory, O(n·C) time: H⁻¹ B is dense)."""
        diag = self.a.diagonal().astype(float)
        if self.schur:
            d = self.d.tocsc()
            b = self.b.tocsc()
            for start in range(0, self.shape[0], chunk):
                cols = slice(start, min(start + chunk, self.shape[0]))
                y = self._solve_h(b[:, cols].toarray())
                diag[cols] -= np.einsum("ck,ck->k", d[:, cols].toarray(), y)
        return diag

    def toarray(self):
        """Dense (n, n) J (O(n²) memory: small systems and tests only)."""
        dense = self.a.toarray()
        if self.schur:
            dense -= self.d.T.toarray() @ scipy.linalg.solve(self.h.toarray(), self.b.toarray(), assume_a="pos")
        return dense

    def bordered(self, shift=0.0, vectors=None, weight=1.0):
        """The sparse bordered matrix (CSC) whose LU solves (J + shift·I + weight·V Vᵀ) x = b.

        ``vectors`` (n, p) are the penalty directions V (None: none), ``weight`` C > 0.
        """
        n = self.shape[0]
        blocks = [[self.a + shift * sp.identity(n, format="csr")]]
        if self.schur:
            blocks[0].append(-self.d.T)
            blocks.append([self.b, -self.h])
        if vectors is not None:
            v = sp.csr_matrix(np.asarray(vectors, dtype=float).reshape(n, -1))
            p = v.shape[1]
            blocks[0].append(v)
            for row in blocks[1:]:
                row.append(None)
            blocks.append([v.T] + [None] * (len(blocks[0]) - 2) + [sp.identity(p) * (-1.0 / weight)])
        return sp.bmat(blocks, format="csc")

    def shifted_solver(self, shift=0.0, vectors=None, weight=1.0):
        """x = (J + shift·I + weight·V Vᵀ)⁻¹ b as a function of b (one sparse LU, then O(N) per solve).

        The LU (SuperLU, minimum-degree ordering of AᵀA, which keeps the band of a column
        narrow) is of the bordered matrix without V; the penalty enters by the
        Sherman–Morrison–Woodbury formula, so that its dense columns do not fill the factors.
        Raises RuntimeError (SuperLU's "Factor is exactly singular") where the matrix is singular.
        """
        n = self.shape[0]
        matrix = self.bordered(shift)
        lu = splu(matrix, permc_spec="MMD_ATA")
        extra = matrix.shape[0] - n

        def base(rhs):
            rhs = np.asarray(rhs, dtype=float)
            return lu.solve(np.concatenate([rhs, np.zeros((extra,) + rhs.shape[1:])]))[:n]

        if vectors is None:
            return base
        v = np.asarray(vectors, dtype=float).reshape(n, -1)
        z = base(v)                                               # (J + sI)⁻¹ V
        small = np.linalg.inv(np.eye(v.shape[1]) / weight + v.T @ z)

        def solve(rhs):
            y = base(rhs)
            return y - z @ (small @ (v.T @ y))

        return solve

    def count_below(self, value, vectors=None, weight=1.0):
        """Eigenvalues of J + weight·V Vᵀ below ``value`` (symmetric J without a Schur part).

        Sylvester's law of inertia on an LDLᵀ factorisation (SuperLU with symmetric ordering
        and diagonal pivots) of the bordered matrix at shift −``value``; its −I/weight block
        adds one negative pivot per penalty vector.  None when no certificate is available
        (not symmetric, a Schur part, or SuperLU had to pivot off the diagonal).
        """
        if not self.symmetric or self.schur:
            return None
        matrix = self.bordered(-value, vectors, weight)
        try:
            lu = splu(matrix, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                      options={"SymmetricMode": True})
        except RuntimeError:  # exactly singular: ``value`` is an eigenvalue
            return None
        if not np.array_equal(lu.perm_r, lu.perm_c):
            return None
        pivots = lu.U.diagonal()
        if not np.all(np.isfinite(pivots)):
            return None
        extra = matrix.shape[0] - self.shape[0]
        return int(np.count_nonzero(pivots < 0)) - extra


def forward_difference_jacobian(forces, x0, step, f0=None):
    """J = −∂F/∂x (n, n) by forward differences of ``forces(x)`` (positions (N, 3) → array of n values).

    ``f0`` is ``forces(x0)`` if already known.

    Forward, not central: half the force calls, and O(step) is ample to tell a
    saddle (eigenvalues ~1e-3 and more) from a minimum or to steer Newton steps.
    """
    f0 = np.asarray(forces(x0) if f0 is None else f0).ravel()
    jacobian = np.empty((f0.size, x0.size))
    for a in range(x0.size):
        x = x0.copy()
        x.flat[a] += step
        jacobian[:, a] = (f0 - np.asarray(forces(x)).ravel()) / step
    return jacobian
