"""The sweep's default path at bifurcations: chirality index, the choice rule, optimiser independence."""

import warnings

import numpy as np
import pytest

from ase_bubbles import ideal
from ase_bubbles.calculators.morsewitten import ModelValidityWarning
from ase_bubbles.caps import set_cap_separation
from ase_bubbles.protocol.default_path import CHIRALITY_TOL, chirality, near_bifurcation, preferred, relax_both_sides
from ase_bubbles.protocol.relaxation import relax_with_fallback
from ase_bubbles.protocol.settings import SweepSettings
from ase_bubbles.protocol.stability import lowest_mode
from ase_bubbles.structures import ClassifierParams
from ase_bubbles.protocol.sweep import sweep
from ase_bubbles.system import make_system
from ase_bubbles.protocol.transitions import classify_atoms


def _rotation(angle, axis):
    c, s = np.cos(angle), np.sin(angle)
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + s * k + (1 - c) * k @ k


def test_chirality_is_a_pseudoscalar():
    """χ of a helix: unchanged by any rotation and by the reversal i → N−1−i, reversed by a mirror; zero for planar
    chains; for a helix of pitch angle α per bubble, each term is the same, so χ equals one term's normalised value."""
    n, turn, rise = 9, 2 * np.pi / 5, 0.4
    t = np.arange(n)
    helix = np.column_stack([0.5 * np.cos(turn * t), 0.5 * np.sin(turn * t), rise * t])
    chi = chirality(helix)
    b = np.diff(helix, axis=0)
    one = np.dot(b[0], np.cross(b[1], b[2])) / np.prod(np.linalg.norm(b[:3], axis=1))
    assert chi == pytest.approx(one, rel=1e-12) and chi > 0
    rotated = helix @ _rotation(0.7, [0.3, -1.0, 2.0]).T + [1.0, 2.0, 3.0]
    assert chirality(rotated) == pytest.approx(chi, rel=1e-12)
    assert chirality(helix[::-1]) == pytest.approx(chi, rel=1e-12)
    assert chirality(helix * [1, -1, 1]) == pytest.approx(-chi, rel=1e-12)
    for label in ("zipper", "doublet"):
        assert abs(chirality(ideal.build(label, 10))) < 1e-12
    assert chirality(ideal.twisted_zipper(10, twist=0.2)) != pytest.approx(0.0, abs=1e-3)


def test_choice_rule():
    """Achiral beats chiral whatever the energy; equally chiral: the lower energy; equal: the + side (first)."""
    assert preferred([(0.07, 1.0), (0.0, 2.0)]) == 1
    assert preferred([(0.0, 2.0), (-0.07, 1.0)]) == 0
    assert preferred([(0.07, 1.0), (-0.07, 0.5)]) == 1
    assert preferred([(0.07, 1.0), (0.07 - 0.5 * CHIRALITY_TOL, 1.0 - 1e-12)]) == 0
    assert preferred([(0.0, 1.0), (0.0, 1.0)]) == 0
    assert near_bifurcation(1e-4, 1.0, 2e-4) and not near_bifurcation(1e-3, 1.0, 2e-4)
    assert near_bifurcation(1e-3, 1.0, 2e-4, trend=-2e-3) and not near_bifurcation(1e-4, 1.0, 0.0)


@pytest.fixture(scope="module")
def before_end_turn():
    """MW N = 10, k/γ = 0.4 swept (default settings) to L = 5.60, above the zipper's second end turn."""
    atoms = make_system("mw", 10, 0.4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelValidityWarning)
        result = sweep(atoms, to=5.6, step=0.05)
    return atoms, result.positions[-1].copy()


def _sweep_from(atoms, positions, optimizer, step, to=4.0):
    atoms.positions = positions
    set_cap_separation(atoms, 5.6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelValidityWarning)
        return sweep(atoms, to=to, step=step, optimizer=optimizer)


def _homogeneous_sequence(labels):
    out = []
    for label in labels:
        if label != "inhomogeneous" and (not out or out[-1] != label):
            out.append(label)
    return out


@pytest.mark.slow
def test_default_path_is_the_same_for_every_optimizer_and_step(before_end_turn):
    """Issue 10 item 3: from L = 5.60 to 4.00 (the end turn at 5.45, where Newton used to take the twisted branch,
    the 2-2-0-A jump near 5.15 and the 3-2-1 → 2-2-0-B change near 4.1) newton, FIRE and BFGS record the same labels
    at ΔL = 0.05 and at 0.02, and the homogeneous structures are the paper's: 2-2-0-A, 3-2-1, 2-2-0-B."""
    atoms, positions = before_end_turn
    sequences = []
    for step in (0.05, 0.02):
        runs = {name: _sweep_from(atoms, positions, name, step) for name in ("newton", "fire", "bfgs")}
        for name, result in runs.items():
            assert result.converged.all(), name
            assert list(result.structure) == list(runs["newton"].structure), (step, name)
            np.testing.assert_allclose(result.energy, runs["newton"].energy, rtol=0, atol=1e-6)
        sequences.append(_homogeneous_sequence(runs["newton"].structure))
    assert sequences[0] == sequences[1] == ["2-2-0-A", "3-2-1", "2-2-0-B"], sequences


def test_end_turn_keeps_the_achiral_zipper_though_the_twisted_one_is_stable(before_end_turn):
    """At the end turn (5.50 → 5.45) both sides of the soft mode give stable states: the chiral twisted zipper and
    the achiral zipper with its ends turned in opposite senses.  The sweep keeps the achiral one."""
    atoms, positions = before_end_turn
    result = _sweep_from(atoms, positions, "newton", 0.05, to=5.45)
    assert [round(float(x), 2) for x in result.length] == [5.6, 5.55, 5.5, 5.45]
    kept = classify_atoms(atoms)
    lower, upper = kept.half_twists
    assert lower * upper < 0 and abs(chirality(atoms.positions)) < CHIRALITY_TOL  # achiral
    # both sides, by hand, from the recorded 5.50 state
    atoms.positions = result.positions[2]
    set_cap_separation(atoms, 5.5)
    value, mode = lowest_mode(atoms)
    assert 0 < value < 2e-4 * 10  # soft: the trigger of the rule (branch_tol × s, s ≈ 6.6)
    outcomes = {}
    for sign in (1, -1):
        atoms.positions = result.positions[2]
        set_cap_separation(atoms, 5.5)
        atoms.positions[:, 2] *= 5.45 / 5.5
        set_cap_separation(atoms, 5.45)
        relaxed = relax_both_sides(atoms, sign * mode, lambda: relax_with_fallback(atoms, SweepSettings()))
        assert relaxed is not None
        outcomes[sign] = classify_atoms(atoms)
    # whichever sign the mode comes with, the rule keeps the same (achiral) state
    assert outcomes[1].label == outcomes[-1].label == kept.label
    twist = ClassifierParams().twist_tol
    # and the other side is a genuine stable twisted zipper (both ends turned the same way)
    atoms.positions = result.positions[2]
    set_cap_separation(atoms, 5.5)
    atoms.positions[:, 2] *= 5.45 / 5.5
    set_cap_separation(atoms, 5.45)
    v = mode / mode.ravel()[np.argmax(np.abs(mode))]
    chiral = None
    for sign in (1, -1):
        start = atoms.positions.copy()
        atoms.positions = start + sign * 0.02 * v
        outcome, lowest = relax_with_fallback(atoms, SweepSettings())
        state = classify_atoms(atoms)
        if outcome.converged and state.label == "twisted zipper":
            chiral = (state, lowest)
        atoms.positions = start
    assert chiral is not None and chiral[1] > 0
    assert min(abs(h) for h in chiral[0].half_twists) > twist and np.prod(chiral[0].half_twists) > 0
