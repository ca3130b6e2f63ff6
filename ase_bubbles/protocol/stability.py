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
the energy in fact rises.

Long columns: beyond :data:`DENSE_MAX` coordinates an analytic J is kept sparse
(:class:`ase_bubbles.kernels.jacobian.SparseJacobian`, O(N) memory) and the
lowest eigenvalues come from shift-invert ARPACK on sparse LU solves
(:func:`sparse_lowest_mode`), so that a stability test costs O(N).
Units: lengths in D, eigenvalues in force per D.
"""

from functools import lru_cache

import numpy as np
import scipy.linalg
from ase.calculators.calculator import CalculationFailed
from ase.constraints import FixAtoms
from scipy.sparse.linalg import ArpackError, ArpackNoConvergence, LinearOperator, eigs, eigsh

from ..caps import cap_separation, cell_axis
from ..gravity import Gravity
from ..kernels.dense import lowest_eigenpair
from ..kernels.jacobian import SparseJacobian, forward_difference_jacobian
from ..recent import Recent
from ..trap import RadialConfinement, trap_of

#: Up to this many coordinates an analytic Jacobian is dense and its eigenvalues come from
#: LAPACK; beyond, it is sparse (:func:`sparse_lowest_mode`).
DENSE_MAX = 150
#: Up to this many coordinates a forward-difference Jacobian (3N force calls) is formed densely;
#: beyond, ARPACK probes finite-difference Jacobian-vector products.
FD_DENSE_MAX = 600
#: Up to this many coordinates the dense eigenproblem is the fallback of a sparse search that failed.
DENSE_FALLBACK_MAX = 1800
#: Eigenvalues ARPACK finds around its shift per attempt (:func:`sparse_lowest_mode`).
SPARSE_EIGENVALUES = 6


def total_probe(atoms):
    """A function x ↦ (energy, total forces (N, 3)) of ``atoms`` at positions x (N, 3) in D.

    Total: calculator plus constraints (trap, gravity, fixed bubbles), as
    ``get_potential_energy()`` and ``get_forces()`` give them.  For the probes of
    one system at many nearby geometries (Jacobian columns, line searches,
    eigensolver products): with a bubble calculator the calculator part is its
    fast path :meth:`~ase_bubbles.calculators.base.BubbleCalculator.probe`
    (no state check or ``Atoms`` copy per probe), the constraints are applied
    as ASE applies them; any other calculator goes through ASE's ordinary
    calls.  The positions of ``atoms`` are restored after each probe; the cell
    (L) and diameters are those of ``atoms`` now (an ordinary calculation brings the
    calculator to them first, unless its probe does not need one:
    :meth:`~ase_bubbles.calculators.base.BubbleCalculator.probe_ready`).  Energies and forces in the
    model's units.
    """
    calc = atoms.calc
    if not hasattr(calc, "probe"):
        def ordinary(x):
            saved = atoms.positions.copy()
            atoms.positions = x
            try:
                return atoms.get_potential_energy(), atoms.get_forces()
            finally:
                atoms.positions = saved
        return ordinary
    if not calc.probe_ready(atoms):
        calc.get_forces(atoms)  # brings the calculator's cell, diameters, walls (and warm start) up to date
    length, constraints = cap_separation(atoms), atoms.constraints

    def probe(x):
        energy, forces = calc.probe(x, length)
        if constraints:
            saved = atoms.positions.copy()
            atoms.positions = x
            try:
                for c in constraints:
                    if hasattr(c, "adjust_potential_energy"):
                        energy += c.adjust_potential_energy(atoms)
                    c.adjust_forces(atoms, forces)
            finally:
                atoms.positions = saved
        return energy, forces
    return probe


def _total_forces(atoms, positions):
    return total_probe(atoms)(positions)[1].ravel()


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


def hessian(atoms, step=1e-5, sparse=False):
    """Force Jacobian J = −∂F/∂x (3N, 3N) of the total forces (calculator + trap), force per D.

    The Hessian of the energy when the forces are its gradient (then symmetric).

    Parameters
    ----------
    atoms : ase.Atoms
        With a calculator; its trap, if any, is included.
    step : float
        Forward-difference step in D, used only where the Jacobian is not analytic.
    sparse : bool
        False: a dense array.  True: a :class:`ase_bubbles.kernels.jacobian.SparseJacobian`
        (O(N) memory where J is analytic, see :func:`analytic_jacobian`; otherwise the
        forward-difference matrix, dense inside).
    """
    calc = atoms.calc
    if hasattr(calc, "hessian") and not sparse and getattr(calc, "stateless_probe", False):
        return _HESSIANS.get(_hessian_key(atoms), lambda: _kept(calc.hessian(atoms)
                                                                + np.diag(_trap_hessian_diagonal(atoms)))).copy()
    trap = _trap_hessian_diagonal(atoms)
    if hasattr(calc, "hessian"):
        if not sparse:
            return calc.hessian(atoms) + np.diag(trap)
        return SparseJacobian(calc.hessian(atoms, sparse=True), symmetric=True).plus_diagonal(trap)
    if hasattr(calc, "force_jacobian") and _only_smooth_body_forces(atoms):
        if not sparse:
            return calc.force_jacobian(atoms, step) + np.diag(trap)
        return calc.force_jacobian(atoms, step, sparse=True).plus_diagonal(trap)
    x0 = atoms.positions.copy()
    jac = forward_difference_jacobian(lambda x: _total_forces(atoms, x), x0, step)
    return SparseJacobian(jac) if sparse else jac


#: The last few dense analytic Hessians (:func:`hessian`): a relaxation's first iterate, its polish and
#: the stability test of the state it reaches ask for the Hessian of the same state.
_HESSIANS = Recent(4)


def _hessian_key(atoms):
    """Everything a stateless calculator's dense Hessian and the trap's diagonal depend on, as exact bytes:
    the calculator's class and parameters, centres, cell, diameters, fixed bubbles and the trap."""
    calc, trap = atoms.calc, trap_of(atoms)
    diameters = atoms.arrays.get("diameters")
    fixed = tuple(np.asarray(c.index).tobytes() for c in atoms.constraints if isinstance(c, FixAtoms))
    return (type(calc), repr(sorted(calc.parameters.items())), np.ascontiguousarray(atoms.positions).tobytes(),
            atoms.cell.array.tobytes(), None if diameters is None else np.ascontiguousarray(diameters).tobytes(),
            fixed, None if trap is None else (float(trap.k), None if trap.indices is None
                                              else np.asarray(trap.indices).tobytes()))


def _kept(array):
    array.setflags(write=False)
    return array


def analytic_jacobian(atoms):
    """Is :func:`hessian` analytic (soft spheres' ``hessian``; Morse–Witten contact forces'
    ``force_jacobian`` with only the trap and gravity as constraints), so about one force call?"""
    calc = atoms.calc
    return hasattr(calc, "hessian") or (bool(getattr(calc, "analytic_jacobian", False))
                                        and _only_smooth_body_forces(atoms))


def stability_jacobian(atoms, step=1e-5):
    """The Jacobian the stability test and Newton share, in the form that scales: dense where
    :func:`dense_affordable`, sparse beyond where analytic, else None (ARPACK then probes the
    forces, :func:`lowest_mode`)."""
    if dense_affordable(atoms):
        return hessian(atoms, step)
    return hessian(atoms, step, sparse=True) if analytic_jacobian(atoms) else None


class StabilityTestFailed(CalculationFailed):
    """The lowest eigenvalue could not be found (ARPACK did not converge); an ASE CalculationFailed."""


def dense_affordable(atoms):
    """Is the dense Jacobian and its eigen-decomposition the way to the lowest mode?

    An analytic J (:func:`analytic_jacobian`) up to :data:`DENSE_MAX` coordinates (N = 50),
    where LAPACK on the (3N, 3N) matrix is about as fast as sparse shift-invert
    (docs/performance.md), and sparse beyond; a forward-difference J up to
    :data:`FD_DENSE_MAX` coordinates, and ARPACK on its products beyond.
    """
    return 3 * len(atoms) <= (DENSE_MAX if analytic_jacobian(atoms) else FD_DENSE_MAX)


def free_coordinates(atoms, jacobian=None):
    """The free coordinates (index array) and the unit rotation about the tube axis on them
    (or None where it is not an exact zero mode), the sparse form of :func:`free_basis`."""
    n = len(atoms)
    glued = [constraint.index for constraint in atoms.constraints if isinstance(constraint, FixAtoms)]
    fixed = np.zeros(n, dtype=bool)
    for index in glued:
        fixed[index] = True
    free = np.flatnonzero(~np.repeat(fixed, 3)) if glued else _every_coordinate(3 * n)
    offset = atoms.positions[:, :2] - cell_axis(atoms)
    offset[fixed] = 0.0
    rotation = np.zeros((n, 3))
    rotation[:, 0], rotation[:, 1] = -offset[:, 1], offset[:, 0]
    rotation = rotation.ravel()
    norm = np.linalg.norm(rotation)
    if norm < 1e-8:  # on the axis: rotation moves nothing
        return free, None
    if jacobian is not None and np.linalg.norm((jacobian @ rotation)[free]) > 1e-3 * _scale(jacobian) * norm:
        return free, None
    return free, rotation[free] / norm


@lru_cache(maxsize=8)
def _every_coordinate(n3):
    """0, 1, ..., n3 − 1 (read-only): the free coordinates when no bubble is fixed."""
    index = np.arange(n3)
    index.setflags(write=False)
    return index


def _scale(jacobian):
    """The size of J (force per D): the root-mean-square eigenvalue magnitude ‖J x‖/‖x‖ of a
    fixed random x, the same for a dense and a sparse J without forming the latter."""
    x = _probe_vector(jacobian.shape[0])
    return float(np.linalg.norm(jacobian @ x))


@lru_cache(maxsize=8)
def _probe_vector(n):
    """A fixed random unit vector of length n (read-only)."""
    x = np.random.default_rng(0).standard_normal(n)
    x /= np.linalg.norm(x)
    x.setflags(write=False)
    return x


def free_basis(atoms, jacobian=None):
    """Orthonormal basis (3N, F) of the displacements that matter for stability and for Newton steps.

    Coordinates fixed by an ASE ``FixAtoms`` (e.g. glued bubbles) are left out:
    they cannot move, and a finite-difference Jacobian has zero rows but not
    zero columns there.  The trap and the caps are symmetric under rotation
    about the tube axis, so an off-axis configuration has an exact zero mode
    that says nothing about its stability; it is left out too, which makes the
    lowest eigenvalue informative and the Newton solve of
    :class:`ase_bubbles.protocol.optimize.PseudoTransient` regular.  With ``jacobian``
    given, the rotation (of the free bubbles) is kept if it is not a zero mode
    of it (e.g. glued off-centre bubbles break the symmetry).  Dense (small systems);
    long columns use :func:`free_coordinates` and a penalty instead.
    """
    free, rotation = free_coordinates(atoms, jacobian)
    # the embedding even when nothing is fixed: the product's memory layout sets BLAS's summation
    # order in BᵀJB, and the sweep's path at a pitchfork depends on that round-off
    embed = np.eye(3 * len(atoms))[:, free]
    if rotation is None:
        return embed
    return embed @ orthogonal_complement(rotation)


#: The last few :func:`reduced_jacobian` results: the stability test of a relaxed state and the next
#: Newton relaxation, which starts from the same J at the affinely compressed state (only z moves),
#: project the same J on the same basis.
_REDUCED = Recent(4)


def reduced_jacobian(atoms, jacobian):
    """``(basis, Bᵀ J B)``: the dense J (3N, 3N) projected on :func:`free_basis` B (3N, F), force per D.

    Kept for the last few (J, the bubbles' x and y, the axis, the fixed bubbles) — all B depends
    on — so a repeated projection is the one a fresh one gives.  Both arrays are read-only.
    """
    jacobian = np.ascontiguousarray(jacobian, dtype=float)
    fixed = [np.asarray(c.index).tobytes() for c in atoms.constraints if isinstance(c, FixAtoms)]
    key = (jacobian.tobytes(), np.ascontiguousarray(atoms.positions[:, :2]).tobytes(), cell_axis(atoms).tobytes(),
           tuple(fixed))

    def project():
        basis = free_basis(atoms, jacobian)
        matrix = basis.T @ jacobian @ basis
        for a in (basis, matrix):
            a.setflags(write=False)
        return basis, matrix
    return _REDUCED.get(key, project)


def orthogonal_complement(unit):
    """Orthonormal basis (F, F − 1) of the vectors orthogonal to the unit vector ``unit`` (F,).

    The columns of the Householder reflection H = I − 2 v vᵀ / vᵀv, v = u + sign(u_k) e_k
    (k the largest component of u), other than column k, which is ∓u: the same subspace
    as an SVD null space, in O(F²) operations without a factorisation.
    """
    u = np.asarray(unit, dtype=float)
    k = int(np.argmax(np.abs(u)))
    v = u.copy()
    v[k] += 1.0 if u[k] >= 0 else -1.0
    reflection = np.eye(len(u)) - np.outer(v, v) * (2.0 / (v @ v))
    return reflection[:, _without(len(u), k)]


@lru_cache(maxsize=256)
def _without(n, k):
    """0, ..., n − 1 without k (read-only): the columns :func:`orthogonal_complement` keeps."""
    index = np.delete(np.arange(n), k)
    index.setflags(write=False)
    return index


def rotation_penalty(jacobian):
    """Weight C of the penalty C r rᵀ that moves the rotation's zero mode far above the lowest
    eigenvalues (force per D): 100 × :func:`_scale`, at least 1."""
    return max(100.0 * _scale(jacobian), 1.0)


def lowest_mode(atoms, step=1e-5, guess=None, jacobian=None):
    """Eigenvalue of smallest real part (force per D) and its unit real mode (N, 3) of J.

    Fixed coordinates and the rigid rotation about the tube axis (an exact zero
    mode) are left out (:func:`free_basis`).  ``jacobian`` is J at the current
    positions if already known (:func:`stability_jacobian`: dense or sparse).
    Dense: ``eigh`` for an analytic (symmetric) Hessian, ``eig`` otherwise,
    where :func:`dense_affordable`.  Beyond, an analytic J is sparse and
    :func:`sparse_lowest_mode` finds the lowest eigenvalues by shift-invert; any
    other J is probed by ARPACK on finite-difference Jacobian-vector products
    (``eigsh`` for gradient forces, ``eigs`` otherwise).  ``guess`` (e.g. the
    previous step's mode) starts ARPACK.  If no eigensolver converges,
    :class:`StabilityTestFailed`.
    """
    n3 = 3 * len(atoms)
    symmetric = hasattr(atoms.calc, "hessian") or getattr(atoms.calc, "parameters", {}).get("forces") == "gradient"
    if jacobian is None and not dense_affordable(atoms) and analytic_jacobian(atoms):
        jacobian = hessian(atoms, step, sparse=True)
    if isinstance(jacobian, SparseJacobian):
        return sparse_lowest_mode(atoms, jacobian, guess)
    if dense_affordable(atoms) or jacobian is not None:
        jacobian = hessian(atoms, step) if jacobian is None else jacobian
        return _dense_lowest_mode(atoms, jacobian, symmetric)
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
                                  "calculator with an analytic Jacobian (sparse at any size)") from exc
    mode = vectors[:, 0].real
    return float(values[0].real), (mode / np.linalg.norm(mode)).reshape(-1, 3)


def _dense_lowest_mode(atoms, jacobian, symmetric):
    """:func:`lowest_mode` with LAPACK on the dense J projected on :func:`free_basis`."""
    basis, matrix = reduced_jacobian(atoms, jacobian)
    if symmetric:
        value, vector = lowest_eigenpair(0.5 * (matrix + matrix.T))
        return value, (basis @ vector).reshape(-1, 3)
    values, vectors = scipy.linalg.eig(matrix)
    k = int(np.argmin(values.real))
    mode = basis @ (vectors[:, k].real if np.abs(vectors[:, k].real).max() > 0 else vectors[:, k].imag)
    return float(values[k].real), (mode / np.linalg.norm(mode)).reshape(-1, 3)


def _coarse_eigenvalues(reduced, penalised, vectors, weight, sigma, k, ncv):
    """Real parts of a few eigenvalues near ``sigma`` to three digits, within a few ARPACK restarts
    (what has converged if ARPACK stops early; empty if nothing has)."""
    n = reduced.shape[0]
    try:
        inverse = LinearOperator((n, n), matvec=reduced.shifted_solver(-sigma, vectors, weight), dtype=float)
        values = eigs(penalised, k=k, sigma=sigma, OPinv=inverse, ncv=ncv, tol=1e-3, maxiter=5,
                      return_eigenvectors=False)
    except ArpackNoConvergence as exc:
        values = exc.eigenvalues
    except (ArpackError, RuntimeError):
        values = np.zeros(0)
    return np.asarray(values).real


def sparse_lowest_mode(atoms, jacobian, guess=None, attempts=16):
    """:func:`lowest_mode` for a sparse J (:class:`ase_bubbles.kernels.jacobian.SparseJacobian`).

    J is restricted to the free coordinates and the rotation about the axis is moved out
    of the way by a penalty C r rᵀ (:func:`rotation_penalty`; with J r = 0 the other
    eigenvalues are those of J on the complement of r, as with :func:`free_basis`).
    ARPACK in shift-invert mode (``eigsh`` for a symmetric J, ``eigs`` otherwise; each
    iteration one solve with the sparse LU of the bordered matrix of J − σI) finds the
    :data:`SPARSE_EIGENVALUES` eigenvalues nearest a shift σ below zero and below the
    Rayleigh quotient of ``guess``.  Where one of them lies below σ, lower ones may lie
    beyond the disc searched: σ moves below it (to about twice it, so that a deep band of
    unstable modes is crossed in a few steps) and the search repeats.  For a symmetric J
    the answer is certified by Sylvester's law of inertia (no eigenvalue below it,
    :meth:`~ase_bubbles.kernels.jacobian.SparseJacobian.count_below`); for a non-symmetric
    one, which has no such count, a coarse look twice as deep (:func:`_coarse_eigenvalues`,
    around 2λ, or 10⁻³ × the size of J below zero for λ ≥ 0) must find nothing lower.  Fallbacks: a new
    shift and a larger Krylov space when ARPACK does not converge, then LAPACK on the dense
    J where 3N ≤ :data:`DENSE_FALLBACK_MAX`, else :class:`StabilityTestFailed`.  The value is
    left in ``jacobian.lowest``.
    """
    n3 = 3 * len(atoms)
    free, rotation = free_coordinates(atoms, jacobian)
    reduced = jacobian.restrict(free) if len(free) < n3 else jacobian
    n = reduced.shape[0]
    weight = rotation_penalty(reduced) if rotation is not None else 1.0
    vectors = None if rotation is None else rotation[:, None]
    penalised = reduced if rotation is None else LinearOperator(
        (n, n), matvec=lambda x: reduced @ np.ravel(x) + weight * rotation * (rotation @ np.ravel(x)), dtype=float)
    scale = _scale(reduced)
    v0 = None
    sigma = 0.0
    if guess is not None:
        v0 = np.asarray(guess, dtype=float).ravel()[free]
        if np.linalg.norm(v0) > 0:
            sigma = min(sigma, float(v0 @ (penalised @ v0)) / float(v0 @ v0))
        else:
            v0 = None
    # just below zero: the soft modes of a long column cluster near zero (twists of a buckled
    # chain, ~1/N²), and a shift far below them would make shift-invert converge slowly
    sigma -= max(1e-3 * abs(sigma), 1e-6 * scale)
    k = min(SPARSE_EIGENVALUES, n - 2)
    ncv = min(n - 1, max(2 * k + 1, 20))
    failure = "no attempt"
    for _ in range(attempts):
        try:
            solve = reduced.shifted_solver(-sigma, vectors, weight)
            inverse = LinearOperator((n, n), matvec=solve, dtype=float)
            solver = eigsh if reduced.symmetric else eigs
            values, modes = solver(penalised, k=k, sigma=sigma, OPinv=inverse, v0=v0, ncv=ncv, tol=1e-9)
        except (ArpackNoConvergence, ArpackError, RuntimeError) as exc:  # RuntimeError: σ is an eigenvalue
            failure = str(exc)
            sigma -= max(0.1 * abs(sigma), 1e-3 * scale)
            ncv = min(n - 1, 2 * ncv)
            continue
        lowest = int(np.argmin(values.real))
        value = float(values[lowest].real)
        radius = float(np.abs(values - sigma).max())
        if value < sigma:  # eigenvalues below σ: lower ones may lie outside the disc searched
            # a band of unstable modes (a long straight chain past threshold) can reach far below:
            # step down geometrically (σ → ~2λ); a σ below the whole spectrum is harmless
            sigma = value - max(radius, abs(value), 1e-6 * scale)
            v0 = modes[:, lowest].real
            failure = f"the search moved below {value:.6g}"
            continue
        if reduced.symmetric:
            below = reduced.count_below(value - 1e-9 * max(abs(value), scale), vectors, weight)
            if below:  # not the lowest: search below it
                sigma = value - max(radius, abs(value), 1e-3 * scale)
                failure = f"{below} eigenvalue(s) below {value:.6g} (inertia)"
                continue
        else:
            # no inertia for a non-symmetric J: a short, coarse look twice as deep (or just below
            # zero) must see nothing lower — a band of unstable modes can lie beyond the stable
            # modes nearest σ (a straight chain of 1000 squeezed 10 % at once), and the walk down
            # a band can stop inside it
            depth = min(2.0 * value, 0.0) - 1e-3 * scale
            deeper = _coarse_eigenvalues(reduced, penalised, vectors, weight, depth, k, ncv)
            if deeper.size and deeper.min() < value - max(1e-2 * abs(value), 1e-6 * scale):
                sigma = float(deeper.min()) - max(radius, 1e-3 * scale)
                failure = f"a coarse look found {deeper.min():.6g}"
                continue
        mode = modes[:, lowest]
        mode = mode.real if np.abs(mode.real).max() > 0 else mode.imag
        full = np.zeros(n3)
        full[free] = mode / np.linalg.norm(mode)
        jacobian.lowest = value
        return value, full.reshape(-1, 3)
    if n3 <= DENSE_FALLBACK_MAX:
        value, mode = _dense_lowest_mode(atoms, jacobian.toarray(), reduced.symmetric)
        jacobian.lowest = value
        return value, mode
    raise StabilityTestFailed(f"stability test at N = {len(atoms)}: shift-invert ARPACK found no lowest eigenvalue "
                              f"of the sparse {n3}-dimensional Jacobian in {attempts} attempts ({failure}); "
                              "sweep with stability=False")
