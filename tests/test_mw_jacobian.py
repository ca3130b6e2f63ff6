"""The analytic force Jacobian of the Morse–Witten contact solve against finite differences.

dF/dY from implicit differentiation of the KKT conditions (contacts.centre_force_jacobian)
is compared with central differences of the solver's own forces — an independent
derivative of the same function — on ideal packings, random compressed clusters and
slanted walls.  Units: R = 1, forces γR.
"""

import warnings

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

from ase_bubbles import ideal
from ase_bubbles.calculators.base import BubbleCalculator
from ase_bubbles.kernels import contacts as ct
from ase_bubbles.protocol.stability import hessian
from ase_bubbles.system import make_system
from test_mw_contacts import random_cluster


def central_differences(centres, walls, h=1e-6, cylinder=None):
    """(3M, 3M) dF/dY by central differences, or None if a probe changes the loaded contacts.

    ``cylinder`` (radius, axis) in R: a cylinder wall rebuilt around every probe's centres."""
    def solve(y, warm=None):
        bubble_walls = None if cylinder is None else ct.cylinder_walls(y, *cylinder, turn=True)
        return ct.solve_contacts(y, walls, warm_start=warm, tol=1e-14, bubble_walls=bubble_walls)

    base = solve(centres)
    loaded = base.forces > 0
    jac = np.empty((centres.size, centres.size))
    for a in range(centres.size):
        out = []
        for sign in (1, -1):
            y = centres.copy()
            y.flat[a] += sign * h
            sol = solve(y, base)
            if sol.forces.shape != base.forces.shape or not np.array_equal(sol.forces > 0, loaded):
                return base, None
            out.append(sol.centre_forces("contact").ravel())
        jac[:, a] = (out[0] - out[1]) / (2 * h)
    return base, jac


def _check(centres, walls, cylinder=None):
    base, fd = central_differences(centres, walls, cylinder=cylinder)
    if fd is None:
        return False
    analytic = base.centre_force_jacobian()
    scale = np.abs(fd).max()
    np.testing.assert_allclose(analytic, fd, atol=2e-6 * max(scale, 1.0))
    # the sparse Schur factors (long columns): the same matrix, and its products without forming it
    sparse = base.centre_force_jacobian(sparse=True)
    np.testing.assert_allclose(sparse.toarray(), analytic, atol=1e-10 * max(scale, 1.0))
    v = np.random.default_rng(0).standard_normal(fd.shape[0])
    np.testing.assert_allclose(sparse @ v, fd @ v, atol=2e-6 * max(scale, 1.0) * np.abs(v).sum())
    np.testing.assert_allclose(sparse.T @ v, fd.T @ v, atol=2e-6 * max(scale, 1.0) * np.abs(v).sum())
    return True


@pytest.mark.parametrize("label", ["straight", "buckled", "doublet", "zipper", "twisted zipper", "2-2-0-A",
                                   "3-2-1", "2-2-0-B", "4-2-2", "3-3-0"])
def test_ideal_packings_pressed_together(label):
    pos = ideal.build(label, 12 if label == "3-3-0" else 10, compression=0.96)
    length = ideal.ideal_length(pos, 0.96) - 0.02
    centres = 2.0 * (pos - [0.0, 0.0, 0.01])  # D → R, both caps pressed
    assert _check(centres, ct.cap_walls(2.0 * length))


def test_slanted_walls_and_a_free_end():
    centres, length = random_cluster(3, 6)
    tilt = np.array([0.15, -0.1, 1.0]) / np.linalg.norm([0.15, -0.1, 1.0])
    walls = np.array([[[0.0, 0.0, 0.05], tilt]])  # one slanted cap only, the top end open
    assert _check(centres, walls)


def test_cylinder_wall_turning_with_its_bubbles():
    """Soft 3-2-1-like column squeezed by a cylinder: its contact directions turn with the bubbles."""
    pos = ideal.build("3-2-1", 10, compression=0.98)
    centres = 2.0 * (pos - [0.0, 0.0, 0.005])
    radial = np.linalg.norm(centres[:, :2], axis=1).max()
    cylinder = (radial + 0.97, (0.0, 0.0))  # every bubble presses on the wall
    base, _ = central_differences(centres, ct.cap_walls(2.0 * ideal.ideal_length(pos, 0.98) - 0.02),
                                  cylinder=cylinder)
    assert (base.pairs[base.forces > 0][:, 1] == -3).sum() >= 5  # loaded cylinder contacts (wall 2)
    assert _check(centres, ct.cap_walls(2.0 * ideal.ideal_length(pos, 0.98) - 0.02), cylinder=cylinder)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), m=st.integers(2, 8))
def test_random_compressed_clusters(seed, m):
    centres, length = random_cluster(seed, m)
    assume(_check(centres, ct.cap_walls(length)))


def test_newtons_third_law_and_rigid_translation_in_the_plane():
    """Translating every bubble sideways changes no contact: dF/dY annihilates it (caps are planes ⊥ z)."""
    pos = ideal.build("3-2-1", 10, compression=0.96)
    centres = 2.0 * (pos - [0.0, 0.0, 0.01])
    sol = ct.solve_contacts(centres, ct.cap_walls(2.0 * (ideal.ideal_length(pos, 0.96) - 0.02)))
    jac = sol.centre_force_jacobian()
    for axis in (0, 1):
        shift = np.zeros_like(centres)
        shift[:, axis] = 1.0
        np.testing.assert_allclose(jac @ shift.ravel(), 0.0, atol=1e-9)
    # internal forces sum to the wall loads only: the x, y rows of dF summed over bubbles vanish
    total = jac.reshape(10, 3, -1).sum(axis=0)
    np.testing.assert_allclose(total[:2], 0.0, atol=1e-9)


def test_calculator_jacobian_is_the_finite_difference_one():
    """MorseWitten.force_jacobian (analytic, γD/D) = forward differences through compute; the trap is added."""
    atoms = make_system("mw", 10, 0.4)
    from ase_bubbles.protocol.sweep import sweep

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sweep(atoms, to=4.2, step=0.1, fmax=1e-5)
    analytic = atoms.calc.force_jacobian(atoms)
    fd = BubbleCalculator.force_jacobian(atoms.calc, atoms, 1e-6)
    np.testing.assert_allclose(analytic, fd, atol=1e-4 * np.abs(fd).max())
    trap = np.zeros((10, 3))
    trap[:, :2] = 0.4
    np.testing.assert_allclose(hessian(atoms), analytic + np.diag(trap.ravel()), atol=1e-12)
    sparse = hessian(atoms, sparse=True)
    assert sparse.schur and not sparse.symmetric
    np.testing.assert_allclose(sparse.toarray(), analytic + np.diag(trap.ravel()), atol=1e-12)
    # the results of the state itself are untouched
    before = atoms.get_forces().copy()
    atoms.calc.force_jacobian(atoms)
    np.testing.assert_array_equal(atoms.get_forces(), before)


def test_sparse_jacobian_of_a_long_buckled_column_is_local_and_exact():
    """N = 120 buckled MW chain: the Schur factors hold O(N) numbers, J v equals central
    differences of the calculator's forces along v, and the dense matrix they stand for."""
    n = 120
    atoms = make_system("mw", n, 0.4, length=0.97 * n, perturbation=0.05, seed=3)
    atoms.get_forces()
    jac = atoms.calc.force_jacobian(atoms, sparse=True)
    contacts = len(atoms.calc.results["contact_forces"])
    assert contacts >= n - 1 and jac.nnz < 60 * (3 * n + contacts)  # O(N), not (3N)² = 129600
    x0, h = atoms.positions.copy(), 1e-6
    rng = np.random.default_rng(1)
    for _ in range(3):
        v = rng.standard_normal(x0.shape)
        out = []
        for sign in (1, -1):
            atoms.positions = x0 + sign * h * v
            out.append(atoms.calc.get_forces(atoms).ravel())
        atoms.positions = x0
        fd = -(out[0] - out[1]) / (2 * h)
        np.testing.assert_allclose(jac @ v.ravel(), fd, atol=1e-6 * np.abs(fd).max())
    np.testing.assert_allclose(jac.toarray(), atoms.calc.force_jacobian(atoms), atol=1e-12)
