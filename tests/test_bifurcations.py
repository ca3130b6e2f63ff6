"""Bifurcations located by root finding on the lowest eigenvalue (docs/theory.md, "Bifurcations")."""

import warnings

import numpy as np
import pytest
from scipy.optimize import brentq

from ase_bubbles.protocol.bifurcations import (KINDS, aligned_displacement, branch_corrector, critical_eigenvalue,
                                      locate_bifurcations)
from ase_bubbles.calculators.morsewitten import ModelValidityWarning
from ase_bubbles.caps import cell_axis, set_cap_separation
from ase_bubbles.protocol.stability import lowest_mode
from ase_bubbles.protocol.sweep import sweep
from ase_bubbles.system import make_system


def soft_buckling_length(n, k, k_b=1.0, k_w=1.0):
    """docs/theory.md: L_c = N D − F_c[(N−1)/k_b + 2/k_w], F_c = k D/(λ_max + k/k_b), λ_max = 2 + 2cos(π/N)."""
    lam = 2 + 2 * np.cos(np.pi / n)
    force = k / (lam + k / k_b)
    return n - force * ((n - 1) / k_b + 2 / k_w)


@pytest.mark.parametrize("n, k, k_w", [(10, 0.4, 1.0), (6, 0.1, 1.0), (7, 0.2, 3.0), (10, 0.001, 1.0)])
def test_soft_straight_chain_buckles_at_the_analytic_threshold(n, k, k_w):
    l_c = soft_buckling_length(n, k, k_w=k_w)
    atoms = make_system("soft", n, k, k_w=k_w)
    result = sweep(atoms, start=min(l_c + 0.08, n), to=l_c - 0.07, step=0.05, bifurcation_tol=1e-6)
    assert list(result.bifurcation_kind) == ["pitchfork"]
    (upper, lower), = result.bifurcation_bracket
    assert upper > l_c - 1e-6 and lower < l_c + 1e-6 and upper - lower <= 1e-6
    assert abs(result.bifurcation_length[0] - l_c) <= 1e-6
    assert result.bifurcation_from[0] == "straight"
    # the mode is the path Laplacian's top eigenvector, (−1)^i sin(π(i + ½)/N), along one transverse
    # direction; the eigenvalue crosses zero continuously
    mode = result.bifurcation_mode[0]
    direction = mode[np.argmax(np.linalg.norm(mode[:, :2], axis=1)), :2]
    zigzag = (-1.0) ** np.arange(n) * np.sin(np.pi * (np.arange(n) + 0.5) / n)
    overlap = np.dot(mode[:, :2] @ direction, zigzag) / np.linalg.norm(direction) / np.linalg.norm(zigzag)
    assert abs(overlap) > 1 - 1e-6
    assert np.abs(result.bifurcation_eigenvalue[0]).max() < 1e-5


def straight_chain_eigenvalue(atoms, length):
    """λ of the exactly straight, evenly spaced chain at L (an equilibrium by symmetry): no relaxation."""
    n = len(atoms)
    set_cap_separation(atoms, length)
    atoms.positions[:, :2] = cell_axis(atoms)
    atoms.positions[:, 2] = (np.arange(n) + 0.5) * length / n
    return lowest_mode(atoms)[0]


@pytest.mark.parametrize("forces", ["contact", "gradient"])
def test_mw_buckling_threshold_is_the_zero_of_the_straight_chain_eigenvalue(forces):
    n, k = 6, 0.4
    atoms = make_system("mw", n, k, forces=forces)
    probe = make_system("mw", n, k, forces=forces, perturbation=0.0)
    threshold = brentq(lambda L: straight_chain_eigenvalue(probe, L), 5.3, 5.9, xtol=1e-10)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelValidityWarning)
        result = sweep(atoms, start=threshold + 0.06, to=threshold - 0.06, step=0.05, bifurcation_tol=1e-6)
    assert list(result.bifurcation_kind) == ["pitchfork"]
    assert abs(result.bifurcation_length[0] - threshold) <= 1e-6


def test_bifurcations_of_a_mw_sweep_are_classified_and_sit_at_zeros_of_the_eigenvalue():
    """MW N = 8: every event is bracketed to 1e-6 D; pitchforks have λ → 0 on both sides and an odd mode."""
    atoms = make_system("mw", 8, 0.4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelValidityWarning)
        result = sweep(atoms, to=5.0, step=0.05, bifurcation_tol=1e-6)
    kinds = list(result.bifurcation_kind)
    assert kinds and set(kinds) <= set(KINDS)
    assert kinds[0] == "pitchfork" and result.bifurcation_from[0] == "straight"
    brackets = result.bifurcation_bracket
    assert (np.abs(brackets[:, 0] - brackets[:, 1]) <= 1e-6).all()
    # between recorded steps, in path order
    assert (np.diff(result.bifurcation_length) <= 0).all()
    for kind, (up, low), symmetry in zip(kinds, result.bifurcation_eigenvalue, result.bifurcation_symmetry):
        if kind == "pitchfork":
            assert up >= 0 > low and symmetry
        if kind == "fold":
            assert up >= 0


def test_branch_corrector_stays_on_a_saddle_that_an_optimiser_leaves():
    """The exactly straight chain past threshold is an equilibrium; the corrector keeps it (λ < 0)."""
    n, k = 10, 0.4
    l_c = soft_buckling_length(n, k)
    atoms = make_system("soft", n, k, perturbation=0.0, length=l_c + 0.01)
    predicted = atoms.positions.copy()
    predicted[:, 2] *= (l_c - 0.02) / (l_c + 0.01)
    predicted[:, 0] += 1e-3 * np.sin(np.arange(n))  # off the branch, inside its basin
    assert branch_corrector(atoms, fmax=1e-10)(l_c - 0.02, predicted)
    assert np.abs(atoms.positions[:, :2] - cell_axis(atoms)).max() < 1e-9
    value, imag, _ = critical_eigenvalue(atoms)
    assert value < 0 and imag == 0


def test_aligned_displacement_ignores_the_rotation_about_the_axis():
    atoms = make_system("soft", 5, 0.4, perturbation=0.05, seed=3)
    axis = cell_axis(atoms)
    a = atoms.positions.copy()
    turn = 0.9
    w = (a[:, 0] - axis[0]) + 1j * (a[:, 1] - axis[1])
    b = a.copy()
    b[:, 0], b[:, 1] = (w * np.exp(1j * turn)).real + axis[0], (w * np.exp(1j * turn)).imag + axis[1]
    assert aligned_displacement(a, b, axis) < 1e-12
    b[2, 2] += 0.01
    assert abs(aligned_displacement(a, b, axis) - 0.01) < 1e-12


def test_bad_bifurcation_settings_are_refused_before_any_work():
    atoms = make_system("soft", 4, 0.4)
    with pytest.raises(ValueError, match="bifurcation_tol"):
        sweep(atoms, to=3.5, step=0.05, bifurcation_tol=0.0)
    with pytest.raises(ValueError, match="tol"):
        locate_bifurcations(atoms, [4.0, 3.9], np.zeros((2, 4, 3)), tol=-1)


def _sweep_with_every_bracket_located(k, to):
    """The datasets of the MW N = 10 sweep at k/γ = ``k`` from L = 10 to ``to`` (D), ΔL = 0.05, with
    bifurcations to 1e-6 D, asserting that no bracket warned "not located"."""
    atoms = make_system("mw", 10, k, length=10.0, seed=0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = sweep(atoms, to=to, step=0.05, bifurcation_tol=1e-6)
    assert not [w for w in caught if "not located" in str(w.message)]
    return result.data


def test_root_search_keeps_the_branch_next_to_a_fold():
    """MW N = 10, k/γ = 0.3: a pitchfork at L ≈ 5.380 lies 0.1 D below a fold (5.480): the root
    search inside its bracket must stay on the branch (it starts from the interpolation between the
    bracket's states), so it is located — λ changes sign across a bracket of ≤ 1e-6 D — and no
    bracket of the sweep is left with a "not located" warning."""
    data = _sweep_with_every_bracket_located(0.3, to=5.3)
    inside = [(b, e) for b, e in zip(data["bifurcation_bracket"], data["bifurcation_eigenvalue"])
              if 5.35 < b[0] < 5.40]
    assert len(inside) == 1
    (upper, lower), (above, below) = inside[0]
    assert 0 < upper - lower <= 1e-6 * (1 + 1e-9) and above >= 0 > below


def test_a_lost_corrector_inside_a_root_bracket_is_a_fold_or_a_kink_never_unlocated():
    """MW N = 10, k/γ = 0.35: the state recorded at L = 8.25 lies 2e-4 D past a pitchfork (8.2502), and
    between 8.25 and 8.20 the continuation's corrector loses its branch at L ≈ 8.24957.  Either the branch
    ends there (a fold, located by bisection to ≤ 1e-6 D, the path leaving it) or the corrector only
    failed at a kink of the forces: the reverse continuation from the recorded state at 8.20 joins the
    branch and λ ≥ 0 at both ends — then the bracket holds no loss of stability.  Both are decided and
    stored or dropped without a "not located" warning; here it is the kink (the reverse continuation
    arrives within 1e-3 D of the branch's own state)."""
    data = _sweep_with_every_bracket_located(0.35, to=8.1)
    inside = [(tuple(b), kind) for b, kind in zip(data["bifurcation_bracket"], data["bifurcation_kind"])
              if 8.2 < b[1] < 8.25]
    assert inside == []
    s = int(np.argmin(np.abs(data["length"] - 8.2)))
    assert data["lowest_eigenvalue"][s] > 0 and data["lowest_eigenvalue"][s - 1] > 0


