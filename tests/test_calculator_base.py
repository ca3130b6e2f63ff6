"""The calculators' fast path (``BubbleCalculator.probe``, ``stability.total_probe``) against ASE's ordinary calls.

The reference for every probe is a fresh calculator (no warm start, no cached
candidate contacts) asked through ASE at the same positions, so a stale cache
or a wrong invalidation shows up as a difference.  Units: lengths in D, forces
in k_b·D or γD.
"""

import numpy as np
import pytest
from ase.constraints import FixAtoms

from ase_bubbles.calculators import MorseWitten, SoftSpheres
from ase_bubbles.ideal import boerdijk_coxeter
from ase_bubbles.protocol.stability import total_probe
from ase_bubbles.system import make_system


def helix(model):
    """The squeezed 3-2-1 helix (26 contacts for MW) with its calculator and trap."""
    pos = boerdijk_coxeter(10, compression=0.99)
    atoms = make_system(model, 10, 0.4, length=pos[:, 2].max() + 0.49)
    atoms.positions[:] = pos + np.r_[atoms.cell[0, 0] / 2, atoms.cell[1, 1] / 2, 0.0]
    return atoms


def fresh(atoms, x, length=None):
    """Energy and forces of the calculator alone (no constraints) from a new calculator at
    positions x and cap separation ``length`` (D; default that of ``atoms``)."""
    probe_atoms = atoms.copy()
    if length is not None:
        probe_atoms.cell[2, 2] = length
    probe_atoms.positions = x
    probe_atoms.calc = type(atoms.calc)(**atoms.calc.parameters)
    return (probe_atoms.get_potential_energy(apply_constraint=False),
            probe_atoms.get_forces(apply_constraint=False))


def assert_same(got, expect, scale):
    assert got[0] == pytest.approx(expect[0], rel=1e-10, abs=1e-12 * scale)
    np.testing.assert_allclose(got[1], expect[1], rtol=0, atol=1e-10 * scale)


def geometries(atoms, seed=0):
    """Nearby geometries and farther ones (0.05 D kicks) that load and unload contacts."""
    rng = np.random.default_rng(seed)
    x0 = atoms.positions.copy()
    return [x0 + 1e-7 * rng.standard_normal(x0.shape) for _ in range(3)] + \
           [x0 + 0.05 * rng.standard_normal(x0.shape) for _ in range(3)]


@pytest.mark.parametrize("model", ["mw", "soft"])
def test_probe_equals_a_fresh_ordinary_call(model):
    atoms = helix(model)
    calc = atoms.calc
    atoms.get_forces()
    scale = np.abs(atoms.get_forces(apply_constraint=False)).max()
    for x in geometries(atoms):
        expect = fresh(atoms, x)
        assert_same(calc.probe(x), expect, scale)
        assert_same((0.0, calc.probe_forces(x)), (0.0, expect[1]), scale)
        atoms.positions = x  # and the ordinary call of the same calculator after the probes
        assert_same((atoms.get_potential_energy(apply_constraint=False), atoms.get_forces(apply_constraint=False)),
                    expect, scale)


def test_mw_probe_follows_contacts_that_open_close_and_leave_the_candidates():
    """A bubble pulled away from its neighbour along the chain axis: the contact unloads (the
    candidate set stays), then leaves the candidates (new index arrays), then comes back."""
    atoms = make_system("mw", 4, 0.4, length=3.9, perturbation=0.0)
    calc = atoms.calc
    atoms.get_forces()
    x0 = atoms.positions.copy()
    start = x0[3, 2] - x0[2, 2]
    topologies, loaded = [], []
    for gap in (start, 1.02, 1.2, 1.3, 1.02, start):  # centre distance of bubbles 2, 3 (D); cutoff 1.25 D
        x = x0.copy()
        x[3, 2] = x0[2, 2] + gap
        length = x[3, 2] + 0.49  # the top cap follows: bubble 3 stays squeezed against it
        assert_same(calc.probe(x, length), fresh(atoms, x, length), 1.0)
        sol = calc._warm
        pair = (sol.pairs == [2, 3]).all(axis=1)
        topologies.append(sol.geometry.topology)
        loaded.append(bool(sol.forces[pair].sum() > 0) if pair.any() else None)
    assert loaded == [True, False, False, None, False, True]
    assert topologies[1] is topologies[0] and topologies[2] is topologies[0]   # unloaded: same candidates
    assert topologies[3] is not topologies[2] and topologies[4] is not topologies[3]


def test_soft_probe_follows_an_overlap_that_appears_and_vanishes():
    atoms = make_system("soft", 3, 0.4, length=2.9, perturbation=0.0)
    atoms.get_forces()
    x0 = atoms.positions.copy()
    for gap in (0.95, 1.05, 0.98, 1.2, 0.9):
        x = x0.copy()
        x[2, 2] = x0[1, 2] + gap
        expect = fresh(atoms, x)
        assert_same(atoms.calc.probe(x), expect, 1.0)
        touching = np.abs(expect[1][2, 2]) > 0
        assert touching == (gap < 1.0 or x[2, 2] > 2.9 - 0.5)


@pytest.mark.parametrize("model", ["mw", "soft"])
def test_probes_leave_the_calculated_state_alone(model):
    atoms = helix(model)
    calc = atoms.calc
    forces, energy = atoms.get_forces(), atoms.get_potential_energy()
    jacobian = calc.force_jacobian(atoms) if model == "mw" else calc.hessian(atoms)
    results = {key: np.copy(value) for key, value in calc.results.items()}
    for x in geometries(atoms, seed=3):
        calc.probe(x)
    assert set(calc.results) == set(results)
    for key, value in results.items():
        assert np.array_equal(calc.results[key], value), key
    assert np.array_equal(atoms.get_forces(), forces) and atoms.get_potential_energy() == energy
    again = calc.force_jacobian(atoms) if model == "mw" else calc.hessian(atoms)
    np.testing.assert_allclose(again, jacobian, rtol=0, atol=1e-9 * np.abs(jacobian).max())


@pytest.mark.parametrize("model", ["mw", "soft"])
def test_probe_refuses_non_finite_positions(model):
    atoms = helix(model)
    atoms.get_forces()
    x = atoms.positions.copy()
    x[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"bubbles \[3\]"):
        atoms.calc.probe(x)


def test_probe_needs_a_calculation_first():
    with pytest.raises(RuntimeError, match="previous calculation"):
        MorseWitten().probe(np.zeros((2, 3)))
    with pytest.raises(RuntimeError, match="previous calculation"):
        SoftSpheres().probe(np.zeros((2, 3)))


@pytest.mark.parametrize("model", ["mw", "soft"])
def test_total_probe_is_what_ase_gives_with_the_constraints(model):
    """Calculator + trap + a fixed bubble through the fast path = ASE's get_potential_energy/get_forces."""
    atoms = helix(model)
    atoms.set_constraint(list(atoms.constraints) + [FixAtoms(indices=[0])])  # last: ASE applies them in order
    x0 = atoms.positions.copy()
    probe = total_probe(atoms)
    for x in geometries(atoms, seed=5):
        energy, forces = probe(x)
        assert np.array_equal(atoms.positions, x0)
        other = atoms.copy()
        other.calc = type(atoms.calc)(**atoms.calc.parameters)
        other.positions = x
        assert energy == pytest.approx(other.get_potential_energy(), rel=1e-10)
        np.testing.assert_allclose(forces, other.get_forces(), rtol=0, atol=1e-10)
        assert np.all(forces[0] == 0)


def test_total_probe_of_another_calculator_uses_ase():
    from ase.calculators.lj import LennardJones

    atoms = helix("soft")
    atoms.calc = LennardJones(sigma=1.0, rc=3.0)
    x = atoms.positions + 0.01
    expect = atoms.copy()
    expect.calc = LennardJones(sigma=1.0, rc=3.0)
    expect.positions = x
    energy, forces = total_probe(atoms)(x)
    assert energy == pytest.approx(expect.get_potential_energy())
    np.testing.assert_allclose(forces, expect.get_forces())


def test_probe_ready_only_where_the_probe_needs_no_calculation_first():
    """Soft spheres (a stateless probe) after the sweep's affine predictor: ready, and ``total_probe`` there
    gives ASE's ordinary energy and forces to the bit without a calculation in between; not ready after a
    change the probe reads from the last calculation (diameters, the axis, L with slanted caps), and never
    for Morse–Witten, whose probe continues from its last solve."""
    from ase_bubbles.caps import cap_separation, compress_to

    atoms = helix("soft")
    atoms.get_forces()
    compress_to(atoms, cap_separation(atoms) - 0.01)
    calc = atoms.calc
    assert calc.probe_ready(atoms)
    kept = calc.atoms.positions.copy()
    energy, forces = total_probe(atoms)(atoms.positions)
    assert np.array_equal(calc.atoms.positions, kept)  # no ordinary calculation happened
    other = atoms.copy()
    other.calc = SoftSpheres(**calc.parameters)
    assert energy == other.get_potential_energy() and np.array_equal(forces, other.get_forces())

    resized = atoms.copy()
    resized.set_array("diameters", np.full(len(atoms), 1.05))
    moved = atoms.copy()
    moved.cell[0, 0] += 0.5  # the trap axis sits at the cell's xy centre
    assert not calc.probe_ready(resized) and not calc.probe_ready(moved)
    slanted = helix("soft")
    slanted.calc = SoftSpheres(caps={"bottom": "flat", "top": {"angle": 5.0, "azimuth": 0.0}})
    slanted.get_forces()
    slanted.positions[0, 0] += 1e-3
    assert slanted.calc.probe_ready(slanted)
    compress_to(slanted, cap_separation(slanted) - 0.01)  # the slanted cap's plane moves with L
    assert not slanted.calc.probe_ready(slanted)
    mw = helix("mw")
    mw.get_forces()
    mw.positions[0, 0] += 1e-3
    assert not mw.calc.probe_ready(mw)
