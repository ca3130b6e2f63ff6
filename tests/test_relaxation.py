"""Relaxation at one L: the relative stability criterion, the fallback chain, the settings object."""

import warnings

import numpy as np
import pytest
from ase.calculators.calculator import CalculationFailed

from ase_bubbles.caps import set_cap_separation
from ase_bubbles.protocol.relaxation import (RESOLVED_LENGTH, FALLBACK_OPTIMIZER, relax, relax_with_fallback, stabilise,
                                    stability_threshold, stiffness_scale)
from ase_bubbles.protocol.settings import SweepSettings, check_setting
from ase_bubbles.protocol.stability import hessian, lowest_mode
from ase_bubbles.protocol.sweep import sweep
from ase_bubbles.system import make_system


@pytest.mark.parametrize("k_b", [1.0, 2.5])
def test_stiffness_scale_of_a_compressed_straight_chain_is_two_contacts(k_b):
    """Hooke spheres on a compressed straight chain: every bubble has two axial springs (k_b each; the caps
    act with k_w = k_b), so the largest diagonal element of J is 2 k_b, and the trap adds only k transversally."""
    atoms = make_system("soft", 5, 0.4, perturbation=0.0, k_b=k_b)
    atoms.positions[:, 2] *= 4.9 / 5.0
    set_cap_separation(atoms, 4.9)
    assert stiffness_scale(atoms, hessian(atoms)) == pytest.approx(2 * k_b, rel=1e-12)
    # the estimate without a Jacobian (large systems) is a Rayleigh quotient: ≤ the largest eigenvalue 4 k_b
    estimate = stiffness_scale(atoms)
    assert 0.4 <= estimate <= 4 * k_b + 1e-6
    assert stability_threshold(atoms, 1e-3, hessian(atoms)) == pytest.approx(-2e-3 * k_b)
    # the force-tolerance floor: an unstable mode weaker than fmax / (10 D) cannot be left at that tolerance
    assert stability_threshold(atoms, 1e-9, hessian(atoms), fmax=1e-4) == pytest.approx(-1e-4 / RESOLVED_LENGTH)


def test_stabilise_leaves_a_saddle_weaker_than_the_old_absolute_tolerance():
    """A straight soft chain just past buckling in a weak trap: Re λ_min ≈ −3e-5 > −1e-4 (the old absolute
    tolerance passed it); the relative criterion leaves it and the chain buckles."""
    n, k = 10, 0.001
    atoms = make_system("soft", n, k, perturbation=0.0)
    # physics.md §2 threshold L_c = N − F_c (N + 1), F_c = k / (λ_max + k), λ_max = 2 + 2 cos(π/N)
    force = k / (2 + 2 * np.cos(np.pi / n) + k)
    length = n - force * (n + 1) - 1e-4  # λ_min ≈ −0.36 (L_c − L): about −4e-5
    atoms.positions[:, 2] *= length / n
    set_cap_separation(atoms, length)
    assert relax(atoms, 1e-9, "bfgs", 5000).converged  # relaxed along the axis, still exactly straight
    value, _ = lowest_mode(atoms)
    assert -1e-4 < value < -1e-6
    result, after = stabilise(atoms, 1e-7, "bfgs", 5000)
    assert result.converged and after >= stability_threshold(atoms, fmax=1e-7, jacobian=hessian(atoms))
    assert np.linalg.norm(atoms.positions[:, :2] - atoms.cell.diagonal()[:2] / 2, axis=1).max() > 1e-3


def _kick_finds_lower_state(atoms, length, positions, energy, amplitude=0.05):
    """Push ± ``amplitude`` D along the lowest mode and relax: True if a state lower by > 1e-7 is found."""
    for sign in (1, -1):
        atoms.positions = positions
        set_cap_separation(atoms, length)
        _, mode = lowest_mode(atoms)
        atoms.positions = positions + sign * amplitude * mode / np.abs(mode).max()
        result, _ = stabilise(atoms, 1e-6, "newton", 5000)
        if result.converged and atoms.get_potential_energy() < energy - 1e-7:
            return True
    return False


@pytest.mark.slow
@pytest.mark.parametrize("model", ["mw", "soft"])
def test_weak_traps_record_no_saddle_as_stable(model):
    """Issue 10 item 5: k = 1e-3, N = 10, ΔL = 0.05 (the old absolute eig_tol = 1e-4 recorded dozens of
    saddles in 10 → 5.5).  Every recorded step: converged, Re λ_min above the threshold of its own state,
    and (sampled) a push along the lowest mode finds no lower state."""
    atoms = make_system(model, 10, 0.001)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = sweep(atoms, to=5.5, step=0.05)
    assert result.converged.all()
    for s, (length, positions) in enumerate(zip(result.length, result.positions)):
        atoms.positions = positions
        set_cap_separation(atoms, length)
        assert result.lowest_eigenvalue[s] >= stability_threshold(atoms, jacobian=hessian(atoms), fmax=1e-6)
    for s in range(2, len(result.length), 8):
        assert not _kick_finds_lower_state(atoms, result.length[s], result.positions[s], result.energy[s]), \
            result.length[s]


def test_relax_with_fallback_turns_a_failed_calculation_into_an_unconverged_result(monkeypatch):
    atoms = make_system("mw", 4, 0.4, length=3.9)

    def refuse(*args, **kwargs):
        raise CalculationFailed("model refuses this geometry")

    monkeypatch.setattr(atoms.calc, "calculate", refuse)
    result, value = relax_with_fallback(atoms, SweepSettings(optimizer="newton"))
    assert not result.converged and np.isnan(value) and result.fmax == np.inf
    assert result.reason.startswith("newton: calculation failed") and f"{FALLBACK_OPTIMIZER['newton']}:" in result.reason


@pytest.mark.parametrize("name, value, word", [
    ("fmax", 0.0, "fmax"), ("fmax", float("nan"), "fmax"), ("optimizer", "sgd", "optimizer"),
    ("max_steps", 0, "max_steps"), ("max_steps", 2.5, "max_steps"), ("stability", 1, "stability"),
    ("stability_tol", -1e-6, "stability_tol"), ("stability_tol", 0.5, "stability_tol"),
    ("symmetry_tol", -1.0, "symmetry_tol"), ("symmetry_tol", 0.5, "symmetry_tol"), ("refine", -1, "refine"), ("on_failure", "ignore", "on_failure"),
    ("transition_tol", 0.0, "transition_tol"), ("min_step", -0.1, "min_step"), ("options", [1], "options")])
def test_settings_refuse_bad_values_naming_the_parameter(name, value, word):
    with pytest.raises(ValueError, match=word):
        SweepSettings(**{name: value})
    with pytest.raises(ValueError, match=word):
        check_setting(name, value)


def test_settings_check_lengths_against_the_step_and_reach_the_run_attributes():
    settings = SweepSettings(transition_tol=0.01, min_step=0.02, stability_tol=1e-5)
    assert settings.check_step(0.05) == 0.05
    with pytest.raises(ValueError, match=r"transition_tol \(D\) must lie in \[1e-10, 0.005\]"):
        settings.check_step(0.005)
    with pytest.raises(ValueError, match="unknown sweep setting 'eig_tol'"):
        check_setting("eig_tol", 1e-4)
    with pytest.raises(ValueError, match="stability_tol"):
        sweep(make_system("soft", 4, 0.4), to=3.8, step=0.1, stability_tol=2.0)
    result = sweep(make_system("soft", 4, 0.4), to=3.8, step=0.1, settings=settings.replace(transition_tol=None,
                                                                                             min_step=None))
    assert result.attrs["sweep_stability_tol"] == 1e-5 and result.attrs["sweep_symmetry_tol"] == settings.symmetry_tol
    # explicit keywords override the settings object
    assert sweep(make_system("soft", 4, 0.4), to=3.9, step=0.1, settings=settings.replace(min_step=None),
                 fmax=1e-7, transition_tol=0.05).attrs["sweep_fmax"] == 1e-7


def test_patience_hands_over_a_stalled_optimiser():
    """relax(patience=p): an ASE optimiser whose largest force has not halved in p steps stops
    unconverged and says so; without patience the same run converges (so the stop is the patience's)."""
    def start():
        atoms = make_system("soft", 6, 0.4, length=5.5, seed=2)
        atoms.positions[:, :2] += 0.05 * np.random.default_rng(4).standard_normal((6, 2))
        return atoms

    free = start()
    assert relax(free, fmax=1e-8, optimizer="fire", max_steps=20000).converged
    impatient = start()
    result = relax(impatient, fmax=1e-8, optimizer="fire", max_steps=20000, patience=3)
    assert not result.converged and "did not halve in 3 steps" in result.reason and result.steps < 200


def test_the_settings_know_every_optimiser_and_no_other():
    """The settings list the optimiser names without importing the optimisers (the import-order fix); they
    must be the keys of the optimisers' table, and 'auto'."""
    from ase_bubbles.protocol.relaxation import OPTIMIZERS
    from ase_bubbles.protocol.settings import OPTIMIZER_CHOICES

    assert set(OPTIMIZER_CHOICES) == set(OPTIMIZERS) | {"auto"}
