"""Is a relaxed configuration stable?  The lowest eigenmode of the force Jacobian.

A straight chain past the buckling threshold (docs/theory.md: Soft spheres) and a planar
zig-zag past its out-of-plane threshold are saddles that an optimiser, which
preserves their symmetry exactly, never leaves.  After each relaxation the
sweep asks for the lowest eigenvalue of the full Hessian (calculator + trap)
and, if it is negative, pushes the configuration along that mode.

The matrix is J = −∂F/∂x of the total forces: the calculator's analytic
Hessian where it offers ``hessian(atoms)`` (soft spheres), its
``force_jacobian(atoms)`` where the constraints are only the trap and gravity
(Morse–Witten: analytic for contact forces), else forward differences of the
total forces.  For forces that are not a gradient (Morse–Witten
with the paper's contact forces) J is not symmetric, and the stability of the
equilibrium of the relaxation dynamics ẋ ∝ F is decided by the real parts of
its eigenvalues, not by its symmetric part — the two differ near transitions,
where the symmetric part can show a spurious negative curvature along which
the energy in fact rises.  Units: lengths in D, eigenvalues in force per D.
"""

import numpy as np
import scipy.linalg
from ase.calculators.calculator import CalculationFailed
from ase.constraints import FixAtoms
from scipy.sparse.linalg import ArpackNoConvergence, LinearOperator, eigs, eigsh

from .caps import cell_axis
from .gravity import Gravity
from .trap import RadialConfinement, trap_of

#: Above this many coordinates the dense Hessian is replaced by Lanczos on Hessian-vector products.
DENSE_MAX = 600


def _total_forces(atoms, positions):
    saved = atoms.positions.copy()
    atoms.positions = positions
    try:
        return atoms.get_forces().ravel().copy()
    finally:
        atoms.positions = saved


def _only_smooth_body_forces(atoms):
    """True if the constraints are at most one trap and gravity, whose Jacobians are known (k on x, y; 0)."""
    kinds = [type(c) for c in atoms.constraints]
    return set(kinds) <= {RadialConfinement, Gravity} and kinds.count(RadialConfinement) <= 1


def _trap_hessian_diagonal(atoms):
    diag = np.zeros((len(atoms), 3))
    trap = trap_of(atoms)
    if trap is not None:
        idx = slice(None) if trap.indices is None else trap.indices
        diag[idx, :2] += trap.k
    return diag.ravel()


def hessian(atoms, step=1e-5):
    """Dense force Jacobian J = −∂F/∂x (3N, 3N) of the total forces (calculator + trap), force per D.

    The Hessian of the energy when the forces are its gradient (then symmetric).

    Parameters
    ----------
    atoms : ase.Atoms
        With a calculator; its trap, if any, is included.
    step : float
        Forward-difference step in D, used only where the Jacobian is not analytic.
    """
    calc = atoms.calc
    if hasattr(calc, "hessian"):
        return calc.hessian(atoms) + np.diag(_trap_hessian_diagonal(atoms))
    if hasattr(calc, "force_jacobian") and _only_smooth_body_forces(atoms):
        return calc.force_jacobian(atoms, step) + np.diag(_trap_hessian_diagonal(atoms))
    x0 = atoms.positions.copy()
    return forward_difference_jacobian(lambda x: _total_forces(atoms, x), x0, step)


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


class StabilityTestFailed(CalculationFailed):
    """The lowest eigenvalue could not be found (ARPACK did not converge); an ASE CalculationFailed."""


def dense_affordable(atoms):
    """Is the dense Jacobian and its eigen-decomposition the way to the lowest mode?

    Up to :data:`DENSE_MAX` coordinates always; up to 3 × DENSE_MAX where :func:`hessian` is
    analytic (soft spheres' ``hessian``; Morse–Witten contact forces' ``force_jacobian`` with only
    the trap and gravity as constraints), since then the matrix costs about one force call and
    only the O(N³) eigen-decomposition grows.
    """
    n3 = 3 * len(atoms)
    calc = atoms.calc
    analytic = hasattr(calc, "hessian") or (bool(getattr(calc, "analytic_jacobian", False))
                                            and _only_smooth_body_forces(atoms))
    return n3 <= DENSE_MAX or analytic and n3 <= 3 * DENSE_MAX


def free_basis(atoms, jacobian=None):
    """Orthonormal basis (3N, F) of the displacements that matter for stability and for Newton steps.

    Coordinates fixed by an ASE ``FixAtoms`` (e.g. glued bubbles) are left out:
    they cannot move, and a finite-difference Jacobian has zero rows but not
    zero columns there.  The trap and the caps are symmetric under rotation
    about the tube axis, so an off-axis configuration has an exact zero mode
    that says nothing about its stability; it is left out too, which makes the
    lowest eigenvalue informative and the Newton solve of
    :class:`ase_bubbles.optimize.PseudoTransient` regular.  With ``jacobian``
    given, the rotation (of the free bubbles) is kept if it is not a zero mode
    of it (e.g. glued off-centre bubbles break the symmetry).
    """
    n3 = 3 * len(atoms)
    fixed = np.zeros(len(atoms), dtype=bool)
    for constraint in atoms.constraints:
        if isinstance(constraint, FixAtoms):
            fixed[constraint.index] = True
    free = np.flatnonzero(~np.repeat(fixed, 3))
    embed = np.eye(n3)[:, free]
    offset = atoms.positions.copy()
    offset[:, :2] -= cell_axis(atoms)
    offset[fixed] = 0.0
    rotation = np.column_stack([-offset[:, 1], offset[:, 0], np.zeros(len(atoms))]).ravel()
    norm = np.linalg.norm(rotation)
    if norm < 1e-8:  # on the axis: rotation moves nothing
        return embed
    if jacobian is not None and np.linalg.norm(jacobian[free] @ rotation) > 1e-3 * np.abs(jacobian).max() * norm:
        return embed
    return embed @ scipy.linalg.null_space(rotation[free][None, :])


def lowest_mode(atoms, step=1e-5, guess=None, jacobian=None):
    """Eigenvalue of smallest real part (force per D) and its unit real mode (N, 3) of J.

    Fixed coordinates and the rigid rotation about the tube axis (an exact zero
    mode) are left out (:func:`free_basis`).  ``jacobian`` is J at the current
    positions if already known (dense sizes).
    Dense: ``eigh`` for an analytic (symmetric) Hessian, ``eig`` otherwise,
    where :func:`dense_affordable`; beyond, ARPACK on finite-difference
    Jacobian-vector products (``eigsh`` for gradient forces, ``eigs`` otherwise),
    started from ``guess`` (e.g. the previous step's mode); if ARPACK does not
    converge, :class:`StabilityTestFailed`.
    """
    n3 = 3 * len(atoms)
    symmetric = hasattr(atoms.calc, "hessian") or getattr(atoms.calc, "parameters", {}).get("forces") == "gradient"
    if dense_affordable(atoms):
        jacobian = hessian(atoms, step) if jacobian is None else jacobian
        basis = free_basis(atoms, jacobian)
        matrix = basis.T @ jacobian @ basis
        if symmetric:
            values, vectors = scipy.linalg.eigh(0.5 * (matrix + matrix.T), subset_by_index=[0, 0])
            return float(values[0]), (basis @ vectors[:, 0]).reshape(-1, 3)
        values, vectors = scipy.linalg.eig(matrix)
        k = int(np.argmin(values.real))
        mode = basis @ (vectors[:, k].real if np.abs(vectors[:, k].real).max() > 0 else vectors[:, k].imag)
        return float(values[k].real), (mode / np.linalg.norm(mode)).reshape(-1, 3)
    x0 = atoms.positions.copy()

    def matvec(v):
        dx = step * np.asarray(v).reshape(x0.shape) / max(np.linalg.norm(v), 1e-300)
        scale = max(np.linalg.norm(v), 1e-300)
        return scale * (_total_forces(atoms, x0 - dx) - _total_forces(atoms, x0 + dx)) / (2 * step)

    op = LinearOperator((n3, n3), matvec=matvec, dtype=float)
    v0 = None if guess is None else np.asarray(guess, dtype=float).ravel()
    try:
        if symmetric:
            values, vectors = eigsh(op, k=1, which="SA", v0=v0, tol=1e-6)
            return float(values[0]), vectors[:, 0].reshape(-1, 3)
        values, vectors = eigs(op, k=1, which="SR", v0=v0, tol=1e-6)
    except ArpackNoConvergence as exc:
        raise StabilityTestFailed(f"stability test at N = {len(atoms)}: ARPACK found no lowest eigenvalue of the "
                                  f"{n3}-dimensional Jacobian ({exc}); sweep with stability=False, or use a "
                                  "calculator with an analytic Jacobian (dense up to "
                                  f"{3 * DENSE_MAX} coordinates)") from exc
    mode = vectors[:, 0].real
    return float(values[0].real), (mode / np.linalg.norm(mode)).reshape(-1, 3)
