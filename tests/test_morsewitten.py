"""Morse–Witten calculator: analytic chain law, invariants, hard cases."""

import warnings

import numpy as np
import pytest
from ase.calculators.calculator import CalculationFailed, get_calculator_class
from ase.calculators.fd import calculate_numerical_forces

from ase_bubbles.calculators import ModelValidityWarning, MorseWitten
from ase_bubbles.caps import cell_axis, set_cap_separation
from ase_bubbles.chain import make_chain
from ase_bubbles.kernels.morse_witten import EIGHT_PI, chain_force
from ase_bubbles.protocol.sweep import sweep
from ase_bubbles.protocol.relaxation import relax
from ase_bubbles.system import make_system
from ase_bubbles.trap import RadialConfinement


def chain(n, length, **params):
    atoms = make_chain(n, length=length)
    atoms.positions[:, 2] = (np.arange(n) + 0.5) * length / n  # symmetric: every contact equal
    atoms.calc = MorseWitten(**params)
    return atoms


def analytic_chain(n, length):
    """docs/theory.md: Analytic results in R units: L/D = N[1 − Δ(f)], E = N (f²/4π)[ln(8π/f) − 1/2]; then to D units."""
    f = float(chain_force(1.0 - length / n))
    energy = n * f**2 / (4 * np.pi) * (np.log(EIGHT_PI / f) - 0.5)
    return 0.5 * f, 0.25 * energy


@pytest.mark.parametrize("n, length", [(2, 1.97), (5, 4.9), (10, 9.5), (10, 8.0), (31, 30.2)])
@pytest.mark.parametrize("mode", ["contact", "gradient"])
def test_straight_chain_against_analytic_law(n, length, mode):
    atoms = chain(n, length, forces=mode)
    force, energy = analytic_chain(n, length)
    res = atoms.calc.results if atoms.get_potential_energy() is not None else None
    np.testing.assert_allclose(res["cap_forces"], [force, force], rtol=1e-9)
    np.testing.assert_allclose(atoms.get_potential_energy(), energy, rtol=1e-9)
    np.testing.assert_allclose(res["contact_forces"], force, rtol=1e-9)
    assert (res["contacts"] == 2).all()
    np.testing.assert_allclose(atoms.get_forces(), 0.0, atol=1e-9 * force)
    np.testing.assert_allclose(atoms.calc.contact_geometry()["p"][res["contact_pairs"][:, 1] >= 0], 0.5, atol=1e-12)


def test_cap_force_is_minus_dE_dL():
    n, length, h = 6, 5.8, 1e-6
    e = [chain(n, length + s * h).get_potential_energy() for s in (1, -1)]
    force, _ = analytic_chain(n, length)
    np.testing.assert_allclose(-(e[0] - e[1]) / (2 * h), force, rtol=1e-7)


def squeezed_cluster(seed, mode="gradient", k=0.4, n=6):
    """A perturbed, squeezed zig-zag (contacts i±1 and i±2) with the trap, not at equilibrium."""
    rng = np.random.default_rng(seed)
    dz, amp = 0.485, 0.4
    length = 1.0 + (n - 1) * dz - 0.03
    atoms = make_chain(n, length=length)
    atoms.positions[:, 2] = 0.49 + dz * np.arange(n)
    atoms.positions[:, 0] += amp * (-1) ** np.arange(n)
    atoms.positions += rng.normal(0, 0.01, (n, 3))
    atoms.calc = MorseWitten(forces=mode)
    atoms.set_constraint(RadialConfinement(k, axis=cell_axis(atoms)))
    return atoms


def numeric_forces(atoms):
    """−∇E by ASE's central differences (trap included, as in atoms.get_potential_energy())."""
    return calculate_numerical_forces(atoms, eps=1e-6)


@pytest.mark.parametrize("seed", [0, 1])
def test_gradient_mode_is_the_exact_gradient(seed):
    atoms = squeezed_cluster(seed)
    forces = atoms.get_forces()
    assert atoms.calc.results["contacts"].sum() > 2 * len(atoms)  # branched contacts
    np.testing.assert_allclose(forces, numeric_forces(atoms), atol=2e-7)


def test_contact_mode_differs_by_the_bending_term_only():
    """'contact' misses the many-body bending term, O(f²) against O(f) forces."""
    atoms = squeezed_cluster(0, mode="contact")
    contact = atoms.get_forces()
    numeric = numeric_forces(atoms)
    atoms.calc.set(forces="gradient")
    gradient = atoms.get_forces()
    f_max = atoms.calc.results["max_contact_force"] / 0.5  # γR
    diff = np.abs(contact - numeric).max()
    assert 0 < diff < 0.5 * f_max**2          # bending ~ (11/48π)·f²·angle, in γD
    assert diff > 100 * np.abs(gradient - numeric).max()


def test_third_law_and_force_balance():
    atoms = squeezed_cluster(2, mode="contact")
    atoms.set_constraint()
    res = atoms.calc.results if atoms.get_forces() is not None else None
    total = atoms.get_forces().sum(axis=0)
    np.testing.assert_allclose(total, [0, 0, res["cap_forces"][0] - res["cap_forces"][1]], atol=1e-12)
    geo = atoms.calc.contact_geometry()
    pairs, forces, pts = res["contact_pairs"], res["contact_forces"], geo["points"]
    bb = pairs[:, 1] >= 0
    y = atoms.positions
    # the contact point lies on the centre line at p
    p = geo["p"][bb]
    np.testing.assert_allclose(pts[bb], p[:, None] * y[pairs[bb, 0]] + (1 - p[:, None]) * y[pairs[bb, 1]],
                               atol=1e-12)
    # the paper's displacements of the two sides add up to the centre distance (R units)
    x = geo["offsets"][bb]
    d = np.linalg.norm(y[pairs[bb, 0]] - y[pairs[bb, 1]], axis=1) / 0.5
    np.testing.assert_allclose(x.sum(axis=1), d - 2, atol=1e-10)
    assert (forces > 0).all()


def relaxed_buckled(mode="contact"):
    atoms = make_system("mw", 8, 0.4, perturbation=1e-3, seed=2, forces=mode)
    sweep(atoms, to=6.4, step=0.1, optimizer="lbfgs")
    assert relax(atoms, fmax=1e-10, optimizer="bfgs", max_steps=3000).converged
    return atoms


def test_every_bubble_in_equilibrium_and_invariances():
    atoms = relaxed_buckled()
    e0, f0 = atoms.get_potential_energy(), atoms.get_forces()
    assert np.abs(f0).max() < 1e-9 and atoms.calc.results["contacts"].max() >= 3
    axis = cell_axis(atoms)
    # rotation about the axis
    for angle in (0.7, 2.1):
        rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        other = atoms.copy()
        other.calc = MorseWitten()
        other.positions[:, :2] = (atoms.positions[:, :2] - axis) @ rot.T + axis
        np.testing.assert_allclose(other.get_potential_energy(), e0, rtol=1e-12)
        np.testing.assert_allclose(other.get_forces()[:, :2], f0[:, :2] @ rot.T, atol=1e-12)
    # reflection z -> L - z, x -> -x, and relabelling
    other = atoms.copy()
    other.calc = MorseWitten()
    other.positions[:, 2] = atoms.cell[2, 2] - atoms.positions[:, 2]
    other.positions[:, 0] = 2 * axis[0] - atoms.positions[:, 0]
    perm = np.random.default_rng(0).permutation(len(atoms))
    other = other[perm]
    other.calc = MorseWitten()
    np.testing.assert_allclose(other.get_potential_energy(), e0, rtol=1e-12)
    np.testing.assert_allclose(np.sort(other.calc.results["cap_forces"]), np.sort(atoms.calc.results["cap_forces"]),
                               rtol=1e-10)
    np.testing.assert_array_equal(np.sort(other.calc.results["contacts"]), np.sort(atoms.calc.results["contacts"]))


def test_warm_start_and_reset_do_not_change_results():
    atoms = relaxed_buckled()
    warm = atoms.get_forces().copy()
    rng = np.random.default_rng(3)
    atoms.positions += 1e-3 * rng.normal(size=atoms.positions.shape)
    f_warm = atoms.get_forces()
    calc = atoms.calc
    calc.reset()
    assert calc._solution is None
    f_cold = atoms.get_forces()
    np.testing.assert_allclose(f_warm, f_cold, atol=1e-13)
    assert not np.allclose(warm, f_cold)


def test_hard_cases_raise_clear_errors():
    # NaN input
    atoms = chain(4, 3.9)
    atoms.positions[1, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        atoms.get_forces()
    # coincident centres
    atoms = chain(4, 3.9)
    atoms.positions[2] = atoms.positions[1]
    with pytest.raises(ValueError, match="coincident"):
        atoms.get_forces()
    # two neighbours crowding one side of a bubble: facets too close, no unique solution
    atoms = make_chain(3, length=4.0)
    a = np.radians(10)
    atoms.positions = [[1.5, 1.5, 1.0], [1.5 + 0.95 * np.sin(a), 1.5, 1 + 0.95 * np.cos(a)],
                       [1.5 - 0.95 * np.sin(a), 1.5, 1 + 0.95 * np.cos(a)]]
    atoms.calc = MorseWitten()
    with pytest.raises(CalculationFailed, match="deg apart|not positive definite"):
        atoms.get_forces()
    # forces beyond the model: a far too short chain
    atoms = chain(4, 2.0)
    with pytest.raises(CalculationFailed, match="too large"):
        atoms.get_forces()
    # polydisperse bubbles are not Morse-Witten's equal bubbles
    atoms = chain(3, 2.9)
    atoms.arrays["diameters"] = np.array([1.0, 1.2, 1.0])
    with pytest.raises(ValueError, match="diameters"):
        atoms.get_forces()


def test_validity_warns_or_raises():
    atoms = chain(6, 5.1, max_force=0.1)  # f ≈ 0.3 γD
    with pytest.warns(ModelValidityWarning, match="max_force"):
        atoms.get_forces()
    atoms = chain(6, 5.1, max_force=0.1, validity="raise")
    with pytest.raises(CalculationFailed, match="max_valid_force"):
        atoms.get_forces()
    atoms = chain(6, 5.1, max_force=0.1, validity="ignore")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        atoms.get_forces()


def test_gamma_scales_forces_and_energy():
    a1, a2 = chain(5, 4.8), chain(5, 4.8, gamma=2.5)
    np.testing.assert_allclose(a2.get_potential_energy(), 2.5 * a1.get_potential_energy(), rtol=1e-12)
    np.testing.assert_allclose(a2.calc.results["cap_forces"], 2.5 * a1.calc.results["cap_forces"], rtol=1e-12)


@pytest.mark.parametrize("kwargs, word", [({"gamma": 0}, "gamma"), ({"forces": "pairwise"}, "forces"),
                                           ({"validity": "maybe"}, "validity"), ({"max_force": 5.0}, "max_force"),
                                           ({"tol": -1}, "tol")])
def test_bad_parameters(kwargs, word):
    with pytest.raises(ValueError, match=word):
        MorseWitten(**kwargs)


def test_registered_with_ase():
    assert get_calculator_class("morse_witten") is MorseWitten


def test_exactly_straight_mw_chain_buckles_past_threshold():
    """No perturbation at all: the stability test must still take the chain off the saddle."""
    atoms = make_system("mw", 10, 0.4, perturbation=0.0)
    result = sweep(atoms, to=9.0, step=0.05)
    assert result.converged.all()
    assert result.max_radial[0] == 0.0 and result.max_radial[-1] > 0.05
    assert list(result.structure).count("buckled") >= 2


@pytest.mark.parametrize("k", [1e-3, 5.0])
def test_tiny_and_strong_traps_stay_finite_and_converged(k):
    """k/γ → 0 (near the hard-sphere limit, buckling at once) and a strong trap (long straight chain)."""
    atoms = make_system("mw", 6, k)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelValidityWarning)
        result = sweep(atoms, to=5.0, step=0.1)
    assert result.converged.all() and np.isfinite(result.energy).all()
    buckled = result.length[result.max_radial > 0.01]
    if k < 0.01:
        assert buckled.max() > 5.8  # buckles almost at once, as hard spheres do
    else:
        assert len(buckled) == 0 or buckled.max() < 5.6


def test_contact_set_does_not_chatter_near_a_forming_contact():
    """Tiny steps across the formation of the doublet's extra contacts: the contact number changes once."""
    atoms = make_system("mw", 8, 0.4)
    coarse = sweep(atoms, to=6.0, step=0.1)
    changes = np.flatnonzero(np.diff(coarse.contacts.max(axis=1)) > 0)
    s = changes[np.flatnonzero(coarse.contacts.max(axis=1)[changes] == 2)[0]]  # 2 -> 3 contacts
    atoms.positions = coarse.positions[s]
    set_cap_separation(atoms, coarse.length[s])
    fine = sweep(atoms, to=coarse.length[s + 1], step=0.005)
    most = fine.contacts.max(axis=1)
    assert (np.diff(most) >= 0).all() and most[0] == 2 and most[-1] >= 3


def test_sweep_warns_about_a_recorded_state_only():
    """The validity warning names a recorded step and that step's own largest contact force."""
    import re

    atoms = make_system("mw", 4, 0.4, max_force=0.05)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = sweep(atoms, to=3.2, step=0.1, transition_tol=None)
    messages = [str(w.message) for w in caught if issubclass(w.category, ModelValidityWarning)]
    assert len(messages) == 1
    found = re.search(r"force ([0-9.e+-]+) γD in the recorded state at L = ([0-9.]+) D", messages[0])
    force, length = float(found.group(1)), float(found.group(2))
    step = int(np.flatnonzero(np.isclose(result.length, length))[0])
    largest = []
    for s in range(step + 1):  # an independent evaluation of each recorded state, from its positions
        probe = make_chain(4, length=result.length[s])
        probe.positions = result.positions[s]
        probe.calc = MorseWitten(validity="ignore")
        probe.get_forces()
        largest.append(probe.calc.results["max_contact_force"])
    assert largest[-1] == pytest.approx(force, rel=2e-3)
    assert largest[-1] > 0.05 and max(largest[:-1]) <= 0.05  # the first recorded state beyond max_force
