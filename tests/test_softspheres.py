"""Soft-sphere calculator and radial trap: analytic cases and invariants."""

import numpy as np
import pytest
from ase import Atoms
from ase.calculators.fd import calculate_numerical_forces

from ase_bubbles.caps import cell_axis, set_cap_separation
from ase_bubbles.calculators import SoftSpheres
from ase_bubbles.chain import make_chain
from ase_bubbles.kernels.neighbours import BRUTE_FORCE_MAX, candidate_pairs
from ase_bubbles.protocol.stability import hessian
from ase_bubbles.protocol.relaxation import relax
from ase_bubbles.system import make_system
from ase_bubbles.trap import RadialConfinement


def jammed_cluster(seed, n=8, law="hooke", polydisperse=False, k=0.3):
    """A random overlapping cluster squeezed between the caps, with a trap."""
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.8, 1.2, n) if polydisperse else np.ones(n)
    atoms = make_chain(n, length=0.8 * d.sum(), diameters=d)
    atoms.positions[:, :2] += rng.normal(0, 0.25, (n, 2))
    atoms.positions[:, 2] += rng.normal(0, 0.1, n)
    atoms.calc = SoftSpheres(law=law, k_w=1.7)
    atoms.set_constraint(RadialConfinement(k, axis=cell_axis(atoms)))
    return atoms


def central_difference(atoms, a, value, h=1e-6):
    """(value() at x + h e_a − value() at x − h e_a) / 2h: the derivative of ``value`` along coordinate ``a``
    (flat index into the positions, D) by central differences; the positions are restored."""
    x0, sides = atoms.positions.copy(), []
    for sign in (1, -1):
        x = x0.copy()
        x.flat[a] += sign * h
        atoms.positions = x
        sides.append(value())
    atoms.positions = x0
    return (sides[0] - sides[1]) / (2 * h)


@pytest.mark.parametrize("law", ["hooke", "hertz"])
@pytest.mark.parametrize("polydisperse", [False, True])
def test_energy_force_consistency_with_trap(law, polydisperse):
    atoms = jammed_cluster(1, law=law, polydisperse=polydisperse)
    forces = atoms.get_forces()
    assert np.abs(forces).max() > 1e-2  # a real test: the cluster is under load
    np.testing.assert_allclose(forces, calculate_numerical_forces(atoms, eps=1e-6), atol=1e-7)


def test_force_balance_caps_and_trap():
    atoms = jammed_cluster(2)
    total = atoms.get_forces().sum(axis=0)
    caps = atoms.calc.results["cap_forces"]
    trap = -atoms.constraints[0].k * (atoms.positions[:, :2] - cell_axis(atoms)).sum(axis=0)
    assert caps.min() > 0
    np.testing.assert_allclose(total, [trap[0], trap[1], caps[0] - caps[1]], atol=1e-12)


def test_pair_third_law_and_magnitude():
    atoms = Atoms("X2", positions=[[0, 0, 1.0], [0.3, 0.4, 1.8]], cell=np.diag([3, 3, 5.0]))
    atoms.calc = SoftSpheres(k_b=2.0)
    f = atoms.get_forces()
    d = np.linalg.norm([0.3, 0.4, 0.8])
    np.testing.assert_allclose(f[0], -f[1], atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(f[0]), 2.0 * (1 - d), rtol=1e-12)
    np.testing.assert_allclose(atoms.get_potential_energy(), 0.5 * 2.0 * (1 - d) ** 2, rtol=1e-12)


@pytest.mark.parametrize("k_w", [1.0, 0.5])
def test_straight_chain_springs_in_series(k_w):
    """Relaxed straight chain: every contact carries F = (N − L) / ((N−1)/k_b + 2/k_w)."""
    n, length = 6, 5.7
    atoms = make_chain(n, length=length)
    atoms.calc = SoftSpheres(k_b=1.0, k_w=k_w)
    assert relax(atoms, fmax=1e-10, optimizer="bfgs").converged
    expected = (n - length) / ((n - 1) + 2 / k_w)
    np.testing.assert_allclose(atoms.calc.results["cap_forces"], [expected, expected], rtol=1e-8)
    assert (atoms.calc.results["contacts"] == 2).all()


@pytest.mark.parametrize("law", ["hooke", "hertz"])
def test_analytic_hessian_matches_finite_differences(law):
    atoms = jammed_cluster(3, law=law, polydisperse=True)
    analytic = hessian(atoms)
    x0 = atoms.positions.copy()
    h = 1e-6
    numeric = np.empty_like(analytic)
    for a in range(x0.size):
        dx = np.zeros(x0.size)
        dx[a] = h
        atoms.positions = x0 + dx.reshape(x0.shape)
        fp = atoms.get_forces().ravel()
        atoms.positions = x0 - dx.reshape(x0.shape)
        fm = atoms.get_forces().ravel()
        numeric[a] = -(fp - fm) / (2 * h)
    atoms.positions = x0
    np.testing.assert_allclose(analytic, numeric, atol=1e-6)
    sparse = hessian(atoms, sparse=True)
    assert sparse.symmetric and not sparse.schur
    np.testing.assert_allclose(sparse.toarray(), numeric, atol=1e-6)


@pytest.mark.parametrize("law", ["hooke", "hertz"])
@pytest.mark.parametrize("walls", ["flat", "slanted", "cylinder"])
def test_short_chain_dense_hessian_is_the_block_assembled_one(law, walls):
    """Up to DENSE_MAX spheres the dense Hessian comes from (N, N) arrays of all pairs at once; it
    equals the block-by-block (CSR) assembly of the touching pairs, and central differences."""
    from ase_bubbles.kernels.softspheres import DENSE_MAX

    for seed, n in ((5, 10), (6, 3), (7, DENSE_MAX)):
        atoms = jammed_cluster(seed, n=n, law=law, polydisperse=True)
        if walls == "slanted":
            atoms.calc.set(caps={"bottom": {"angle": 10.0, "azimuth": 30.0}, "top": "flat"})
        if walls == "cylinder":
            atoms.calc.set(cylinder_diameter=1.2)
        dense = atoms.calc.hessian(atoms)
        assert isinstance(dense, np.ndarray) and dense.shape == (3 * n, 3 * n)
        np.testing.assert_allclose(dense, atoms.calc.hessian(atoms, sparse=True).toarray(), rtol=0, atol=1e-13)
        for a in (0, 4, atoms.positions.size - 1):
            slope = central_difference(atoms, a, lambda: atoms.get_forces(apply_constraint=False).ravel())
            np.testing.assert_allclose(dense[:, a], -slope, atol=1e-6)


@pytest.mark.parametrize("walls", ["flat", "slanted", "cylinder"])
def test_sparse_hessian_is_the_dense_one_with_walls_and_glued_spheres(walls):
    """The CSR Hessian (long columns) equals the dense one entry by entry, and central
    differences of the forces; spheres held by FixAtoms have zero rows and columns in both."""
    from ase.constraints import FixAtoms

    from ase_bubbles.kernels.neighbours import BRUTE_FORCE_MAX

    atoms = jammed_cluster(4, n=BRUTE_FORCE_MAX + 6, law="hertz", polydisperse=True)  # k-d tree pairs
    if walls == "slanted":
        atoms.calc.set(caps={"bottom": {"angle": 10.0, "azimuth": 30.0}, "top": "flat"})
    if walls == "cylinder":
        atoms.calc.set(cylinder_diameter=1.2)
    atoms.set_constraint([*atoms.constraints, FixAtoms(indices=[3])])
    dense = atoms.calc.hessian(atoms)
    sparse = atoms.calc.hessian(atoms, sparse=True)
    atoms.calc.get_forces(atoms)
    assert sparse.nnz <= 9 * (len(atoms) + 2 * len(atoms.calc.results["contact_pairs"]))
    np.testing.assert_allclose(sparse.toarray(), dense, atol=1e-13)
    assert not dense[9:12].any() and not dense[:, 9:12].any()
    x0, h = atoms.positions.copy(), 1e-6
    for a in (0, 5, 31, x0.size - 1):  # a few columns against central differences of the calculator's forces
        out = []
        for sign in (1, -1):
            atoms.positions = x0
            atoms.positions.flat[a] += sign * h
            out.append(atoms.calc.get_forces(atoms).ravel())
        column = -(out[0] - out[1]) / (2 * h)
        column[9:12] = 0.0
        np.testing.assert_allclose(np.asarray(sparse[:, a].todense()).ravel() * (a not in (9, 10, 11)),
                                   column * (a not in (9, 10, 11)), atol=1e-6)
    atoms.positions = x0


def test_caching_and_cell_invalidation():
    atoms = make_system("soft", 5, 0.2, length=4.8, perturbation=0.01)
    calls = []
    original = atoms.calc.compute
    atoms.calc.compute = lambda *a: calls.append(1) or original(*a)
    e1 = atoms.get_potential_energy()
    atoms.get_forces()
    atoms.info["note"] = "info changes do not invalidate"
    atoms.get_potential_energy()
    assert len(calls) == 1
    set_cap_separation(atoms, 4.7)
    e2 = atoms.get_potential_energy()
    assert len(calls) == 2 and e2 > e1
    atoms.positions[0, 0] += 1e-3
    atoms.get_forces()
    assert len(calls) == 3


def test_polydisperse_diameters_change_invalidates():
    atoms = make_chain(3, length=2.9)
    atoms.calc = SoftSpheres()
    e1 = atoms.get_potential_energy()
    atoms.arrays["diameters"] = np.array([1.0, 1.1, 1.0])
    assert atoms.get_potential_energy() > e1


def test_kdtree_and_brute_force_find_the_same_pairs():
    rng = np.random.default_rng(4)
    pos = rng.uniform(0, 6, (5 * BRUTE_FORCE_MAX, 3))
    i, j, vec, dist = candidate_pairs(pos, 1.0)
    ref_i, ref_j = np.triu_indices(len(pos), 1)
    ref_d = np.linalg.norm(pos[ref_j] - pos[ref_i], axis=1)
    keep = ref_d < 1.0
    assert len(i) > 10
    np.testing.assert_array_equal(i, ref_i[keep])
    np.testing.assert_array_equal(j, ref_j[keep])
    np.testing.assert_allclose(dist, ref_d[keep])


def test_trap_constraint_serialises_and_shuffles():
    trap = RadialConfinement(0.4, axis=(1.5, 1.5), indices=[0, 2])
    copy = trap.copy()
    assert copy.todict() == trap.todict()
    atoms = make_chain(3)
    atoms.set_constraint(trap)
    sub = atoms[[2, 1]]
    assert sub.constraints[0].indices.tolist() == [0]
    momenta = np.ones((3, 3))
    trap.adjust_momenta(atoms, momenta)
    assert (momenta == 1).all() and trap.get_removed_dof(atoms) == 0


@pytest.mark.parametrize("kwargs, match", [
    ({"k": -0.1}, "k \\(trap constant"),
    ({"k": float("nan")}, "k \\(trap constant"),
    ({"axis": (0, float("inf"))}, "axis"),
])
def test_trap_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RadialConfinement(**{"k": 0.1, **kwargs})


def test_calculator_bad_input():
    with pytest.raises(ValueError, match="k_b"):
        SoftSpheres(k_b=-1)
    with pytest.raises(ValueError, match="law"):
        SoftSpheres(law="lennard-jones")
    atoms = make_chain(3)
    atoms.calc = SoftSpheres()
    atoms.positions[1, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        atoms.get_forces()
    atoms = make_chain(3)
    atoms.calc = SoftSpheres()
    atoms.positions[1] = atoms.positions[0]
    with pytest.raises(ValueError, match="coincident"):
        atoms.get_forces()
    atoms = make_chain(3)
    atoms.calc = SoftSpheres()
    atoms.cell[2, 2] = 0.0
    with pytest.raises(ValueError, match="cap separation"):
        atoms.get_forces()
    with pytest.raises(ValueError, match="n"):
        make_chain(0)
    with pytest.raises(ValueError, match="length"):
        make_chain(3, length=-1.0)


@pytest.mark.parametrize("law", ["hooke", "hertz"])
def test_dense_and_sparse_pair_paths_agree(law):
    from ase_bubbles.kernels.softspheres import _dense_pairs, _sparse_pairs

    rng = np.random.default_rng(5)
    pos = rng.uniform(0, 2.5, (30, 3))
    radii = rng.uniform(0.4, 0.6, 30)
    dense, sparse = _dense_pairs(pos, radii, 1.3, law), _sparse_pairs(pos, radii, 1.3, law)
    assert len(sparse[3]) > 20
    np.testing.assert_allclose(dense[0], sparse[0], atol=1e-13)
    np.testing.assert_allclose(dense[1], sparse[1], rtol=1e-13)
    np.testing.assert_array_equal(dense[2], sparse[2])
    np.testing.assert_array_equal(dense[3], sparse[3])


@pytest.mark.parametrize("walls", ["flat", "slanted", "cylinder"])
def test_overlap_gradients_give_the_energy_forces_and_their_own_derivative(walls):
    """Hooke's law: Σ k max(0, δ)²/2 over the contacts of ``overlap_gradients`` is the calculator's energy and
    −Σ k max(0, δ) ∇δ its forces; each ∇δ is the central difference of δ; a gap beyond ``reach`` is left out."""
    atoms = jammed_cluster(5, n=10, law="hooke", polydisperse=True)
    atoms.calc.set(k_w=0.7)
    if walls == "slanted":
        atoms.calc.set(caps={"bottom": {"angle": 10.0, "azimuth": 30.0}, "top": "flat"})
    if walls == "cylinder":
        atoms.calc.set(cylinder_diameter=1.2)
    reach = 0.3
    rows, overlaps, stiffness = atoms.calc.overlap_gradients(atoms, reach)
    assert np.all(overlaps > -reach) and np.any(overlaps < 0) and np.any(overlaps > 0)
    assert set(np.unique(stiffness)) == {1.0, 0.7}
    touching = np.maximum(overlaps, 0.0)
    assert 0.5 * stiffness @ touching ** 2 == pytest.approx(atoms.calc.get_potential_energy(atoms), rel=1e-12)
    np.testing.assert_allclose(-np.einsum("m,mnk->nk", stiffness * touching, rows),
                               atoms.get_forces(apply_constraint=False), atol=1e-12)
    for a in (0, 7, atoms.positions.size - 1):
        slope = central_difference(atoms, a, lambda: atoms.calc.overlap_gradients(atoms, reach)[1])
        np.testing.assert_allclose(rows.reshape(len(rows), -1)[:, a], slope, atol=1e-8)
    atoms.calc.set(law="hertz")
    assert atoms.calc.overlap_gradients(atoms, reach) is None
