"""The stability test of long columns: sparse shift-invert eigenvalues against dense LAPACK.

Every sparse answer (ase_bubbles.protocol.stability.sparse_lowest_mode) is compared with the dense
eigen-decomposition of the same Jacobian projected on the free coordinates without the
rotation about the axis (stability.free_basis), for stable (relaxed, buckled) and unstable
(straight past the buckling threshold) chains of both models, and must be an eigenpair of J.
"""

import warnings

import numpy as np
import pytest

from ase_bubbles.protocol import stability
from ase_bubbles.kernels.jacobian import SparseJacobian
from ase_bubbles.protocol.sweep import sweep
from ase_bubbles.system import make_system


def relaxed(model, n, fraction, **kwargs):
    atoms = make_system(model, n, 0.4, length=fraction * n, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sweep(atoms, to=fraction * n, step=0.1)  # stability on: leaves the straight saddle
    return atoms


def straight(model, n, fraction):
    atoms = make_system(model, n, 0.4, length=fraction * n, perturbation=0.0)
    atoms.positions[:, 2] = (np.arange(n) + 0.5) * atoms.cell[2, 2] / n
    return atoms


def dense_reference(atoms):
    jac = stability.hessian(atoms)
    basis = stability.free_basis(atoms, jac)
    values = np.linalg.eigvals(basis.T @ jac @ basis)
    return jac, float(values.real.min())


def check_eigenpair(atoms, value, mode):
    jac, expected = dense_reference(atoms)
    assert value == pytest.approx(expected, abs=1e-9 * max(1.0, np.abs(jac).max()))
    v = mode.ravel()
    assert np.linalg.norm(v) == pytest.approx(1.0)
    offset = atoms.positions[:, :2] - atoms.cell.diagonal()[:2] / 2
    rotation = np.column_stack([-offset[:, 1], offset[:, 0], np.zeros(len(atoms))]).ravel()
    residual = jac @ v - value * v
    if stability.free_coordinates(atoms, jac)[1] is not None:  # an exact zero mode: left out
        assert abs(v @ rotation) < 1e-6 * np.linalg.norm(rotation)
        residual -= (residual @ rotation) / (rotation @ rotation) * rotation
    assert np.linalg.norm(residual) < 1e-6 * max(1.0, np.abs(jac).max())


@pytest.mark.parametrize("model", ["soft", "mw"])
@pytest.mark.parametrize("state", ["buckled", "straight"])
def test_sparse_lowest_mode_is_the_dense_one(model, state):
    n = 60
    atoms = relaxed(model, n, 0.9) if state == "buckled" else straight(model, n, 0.9)
    jac = stability.hessian(atoms, sparse=True)
    value, mode = stability.sparse_lowest_mode(atoms, jac)
    assert jac.lowest == value
    if state == "straight":
        assert value < -1e-3  # past the buckling threshold: a saddle
    check_eigenpair(atoms, value, mode)


def test_the_lowest_of_a_deep_band_of_unstable_modes_is_found():
    """A straight soft chain squeezed far past threshold has a band of negative eigenvalues
    (zig-zags of every wavelength); shift-invert around zero sees the band's top first and
    must walk down to its bottom, certified by the inertia count."""
    atoms = straight("soft", 80, 0.8)
    jac, expected = dense_reference(atoms)
    values = np.linalg.eigvalsh(jac)
    assert (values < -1e-3).sum() > 20 and expected < -0.1
    value, mode = stability.sparse_lowest_mode(atoms, stability.hessian(atoms, sparse=True))
    check_eigenpair(atoms, value, mode)


def test_long_columns_take_the_sparse_path_without_a_dense_matrix(monkeypatch):
    """N = 150 (3N = 450 > DENSE_MAX): lowest_mode and a newton sweep never form J densely."""
    def refuse(self):
        raise AssertionError("dense Jacobian formed on the long-column path")

    n = 150
    assert not stability.dense_affordable(make_system("soft", n, 0.4))
    for model in ("soft", "mw"):
        atoms = straight(model, n, 0.95)
        expected = dense_reference(atoms)[1]
        monkeypatch.setattr(SparseJacobian, "toarray", refuse)
        assert stability.lowest_mode(atoms)[0] == pytest.approx(expected, abs=1e-9)
        atoms = make_system(model, n, 0.4, length=0.97 * n)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = sweep(atoms, to=0.97 * n - 0.1, step=0.1)
        assert result.converged.all() and result.attrs["sweep_optimizer"] == "newton"
        monkeypatch.undo()


def test_no_convergence_falls_back_to_dense_then_says_so(monkeypatch):
    from scipy.sparse.linalg import ArpackNoConvergence

    def no_convergence(*args, **kwargs):
        raise ArpackNoConvergence("ARPACK error -1: No convergence", np.zeros(0), np.zeros((0, 0)))

    atoms = straight("mw", 110, 0.95)  # 330 coordinates: sparse, dense still affordable as a fallback
    expected = dense_reference(atoms)[1]
    monkeypatch.setattr(stability, "eigs", no_convergence)
    monkeypatch.setattr(stability, "eigsh", no_convergence)
    assert stability.lowest_mode(atoms)[0] == pytest.approx(expected, abs=1e-9)
    monkeypatch.setattr(stability, "DENSE_FALLBACK_MAX", 90)  # now 330 > 90: no dense fallback
    with pytest.raises(stability.StabilityTestFailed, match="shift-invert ARPACK"):
        stability.lowest_mode(atoms)


@pytest.mark.parametrize("model", ["soft", "mw"])
def test_a_band_beyond_the_nearest_stable_modes_is_not_missed(monkeypatch, model):
    """A straight chain of 120 squeezed 10 % at once: a band of unstable modes from about −10⁻³
    down to −0.22 γ, with stable modes nearer zero.  With one eigenvalue per ARPACK search the
    nearest is stable; the inertia count (soft spheres) or the coarse look twice as deep
    (Morse–Witten, non-symmetric) must still lead the search to the bottom of the band."""
    monkeypatch.setattr(stability, "SPARSE_EIGENVALUES", 1)
    atoms = straight(model, 120, 0.9)
    value, mode = stability.sparse_lowest_mode(atoms, stability.hessian(atoms, sparse=True))
    check_eigenpair(atoms, value, mode)


@pytest.mark.parametrize("size", [2, 3, 30])
def test_orthogonal_complement_is_an_orthonormal_basis_of_the_complement(size):
    """Columns orthonormal, orthogonal to u, and with u they span the whole space (for u of either sign
    in its largest component)."""
    rng = np.random.default_rng(size)
    for sign in (1.0, -1.0):
        u = rng.standard_normal(size)
        u[np.argmax(np.abs(u))] = sign * 10.0
        u /= np.linalg.norm(u)
        basis = stability.orthogonal_complement(u)
        assert basis.shape == (size, size - 1)
        assert np.allclose(basis.T @ basis, np.eye(size - 1), atol=1e-13)
        assert np.allclose(basis.T @ u, 0.0, atol=1e-13)
        assert np.linalg.matrix_rank(np.column_stack([basis, u])) == size


def test_reduced_jacobian_is_the_fresh_projection_whatever_was_kept():
    """The kept projection Bᵀ J B equals a fresh one for the same J and basis, and is rebuilt when J,
    the bubbles' x, y or the fixed bubbles change (each changes B or J); z alone does not change B."""
    from ase.constraints import FixAtoms

    from ase_bubbles.protocol.relaxation import relax

    atoms = make_system("soft", 6, 0.4, length=5.0, seed=2)  # relaxed: a buckled chain, off the axis
    atoms.positions[:, :2] += 0.05 * np.random.default_rng(3).standard_normal((6, 2))
    assert relax(atoms, fmax=1e-9).converged
    jacobian = stability.hessian(atoms)
    assert stability.free_coordinates(atoms, jacobian)[1] is not None  # the rotation is left out

    def fresh(a, j):
        basis = stability.free_basis(a, j)
        return basis, basis.T @ j @ basis

    def check(a, j):
        basis, matrix = stability.reduced_jacobian(a, j)
        want_basis, want_matrix = fresh(a, j)
        np.testing.assert_array_equal(basis, want_basis)
        np.testing.assert_array_equal(matrix, want_matrix)
        assert not basis.flags.writeable and not matrix.flags.writeable
        return matrix

    first = check(atoms, jacobian)
    assert stability.reduced_jacobian(atoms, jacobian)[1] is first  # kept
    atoms.positions[:, 2] *= 0.98  # the affine predictor: the same basis
    assert stability.reduced_jacobian(atoms, jacobian)[1] is first
    changed = jacobian.copy()
    changed[0, 0] += 1.0
    assert not np.array_equal(check(atoms, changed), first)
    atoms.positions[2, 0] += 0.01
    assert not np.array_equal(check(atoms, jacobian), first)
    atoms.set_constraint([FixAtoms(indices=[0])] + list(atoms.constraints))
    assert check(atoms, jacobian).shape[0] < first.shape[0]


def test_a_kept_hessian_is_the_fresh_one_of_whatever_changed():
    """The dense soft-sphere Hessian of a repeated state is kept; it is the fresh calculator Hessian plus the
    trap's k on x and y, and a change of the centres, L, a diameter, a calculator parameter, the trap
    constant or a fixed bubble gives that state's own.  The caller may change what it gets."""
    from ase.constraints import FixAtoms

    from ase_bubbles.trap import trap_of

    atoms = make_system("soft", 6, 0.3, length=4.5, seed=4)
    stability._HESSIANS.clear()

    def fresh(a):
        trap = np.zeros((len(a), 3))
        trap[:, :2] = trap_of(a).k
        return a.calc.hessian(a) + np.diag(trap.ravel())

    first = stability.hessian(atoms)
    np.testing.assert_array_equal(first, fresh(atoms))
    first[:] = 0.0  # the caller's copy
    np.testing.assert_array_equal(stability.hessian(atoms), fresh(atoms))
    assert len(stability._HESSIANS) == 1  # the repeated state was not computed again

    def moved(a):
        a.positions[2, 2] += 1e-3

    def longer(a):  # the top cap lifted off the highest bubble (a Hooke cap's curvature is k_w while it touches)
        a.cell[2, 2] = a.positions[:, 2].max() + 0.7

    def wider(a):
        a.arrays["diameters"] = np.full(len(a), 1.0)
        a.arrays["diameters"][1] = 1.1

    def stiffer_caps(a):
        a.calc.set(k_w=3.0)

    def weaker_trap(a):
        trap_of(a).k = 0.1

    def glued(a):
        a.constraints = [FixAtoms(indices=[0])] + list(a.constraints)

    for change in (moved, longer, wider, stiffer_caps, weaker_trap, glued):
        before = stability.hessian(atoms)
        change(atoms)
        after = stability.hessian(atoms)
        np.testing.assert_array_equal(after, fresh(atoms))
        assert not np.array_equal(after, before), change.__name__
