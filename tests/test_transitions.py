"""Structure labels along sweeps, and bisected transitions whose brackets really contain them."""

import warnings

import numpy as np
import pytest

from ase_bubbles.caps import set_cap_separation
from ase_bubbles.storage import read_sweep
from ase_bubbles.protocol.sweep import sweep
from ase_bubbles.protocol.relaxation import stabilise
from ase_bubbles.system import make_system
from ase_bubbles.protocol.transitions import classify_atoms

from test_sweep import soft_buckling_length


@pytest.fixture(scope="module")
def soft_run(tmp_path_factory):
    h5 = str(tmp_path_factory.mktemp("tr") / "run.h5")
    atoms = make_system("soft", 8, 0.4)
    result = sweep(atoms, to=6.0, step=0.1, optimizer="lbfgs", transition_tol=0.004, h5=h5)
    return atoms, result, h5


def test_every_step_is_labelled_and_stored(soft_run):
    _, result, h5 = soft_run
    data, _ = read_sweep(h5)
    assert list(data["structure"]) == list(result.structure)
    # (at L = N the spheres only just touch: zero overlap, no contact yet)
    assert data["structure"][1] == "straight" and "buckled" in set(data["structure"])
    assert len(data["transition_length"]) >= 2
    first = list(data["transition_from"]).index("straight")
    assert data["transition_to"][first] == "buckled"


def test_brackets_are_short_and_sit_between_the_recorded_steps(soft_run):
    _, result, _ = soft_run
    labels, lengths = list(result.structure), result.length
    changes = [s for s in range(1, len(labels)) if labels[s] != labels[s - 1]]
    assert len(changes) == len(result.transition_length)
    for s, (hi, lo), where in zip(changes, result.transition_bracket, result.transition_length):
        assert lengths[s] <= lo < hi <= lengths[s - 1]
        assert hi - lo <= 0.004 + 1e-12 and lo <= where <= hi


def test_brackets_really_contain_the_transition(soft_run):
    """Relax at each bracket end from the upstream state: the labels are the recorded ones."""
    atoms, result, _ = soft_run
    lengths = result.length
    for (hi, lo), before, after in zip(result.transition_bracket, result.transition_from, result.transition_to):
        s = np.flatnonzero(lengths >= hi - 1e-12)[-1]  # last recorded state above the bracket
        atoms.positions = result.positions[s]
        set_cap_separation(atoms, lengths[s])
        for target, expected in ((hi, before), (lo, after)):
            atoms.positions[:, 2] *= target / atoms.cell[2, 2]
            set_cap_separation(atoms, target)
            result_ = stabilise(atoms, 1e-7, "bfgs", 5000)[0]  # the sweep's own relaxation: saddles left
            assert result_.converged
            label = classify_atoms(atoms).label
            assert label == expected, (target, label, expected)
    # the buckling onset lies just below the analytic threshold of docs/theory.md: Soft spheres
    onset = result.transition_length[list(result.transition_from).index("straight")]
    assert soft_buckling_length(8, 0.4) - 0.06 < onset <= soft_buckling_length(8, 0.4) + 0.004


def test_all_transitions_of_a_plain_run_are_reproduced(soft_run):
    _, result, _ = soft_run
    assert result.transition_reproduced.dtype == bool and result.transition_reproduced.all()


def test_a_transition_the_upper_state_never_reaches_is_flagged():
    """A recorded lower label that no relaxation from the upper state gives: reported as a branch choice."""
    from ase_bubbles.protocol.transitions import locate_transitions

    atoms = make_system("soft", 6, 0.4, perturbation=0.0)
    upper = atoms.positions.copy()
    before = classify_atoms(atoms).label
    contacts = atoms.calc.get_property("contacts", atoms)

    def relax_at(target):  # keeps the straight chain straight: the upper branch all the way down
        atoms.positions[:, 2] *= target / atoms.cell[2, 2]
        set_cap_separation(atoms, target)
        return True

    lower = upper * [1.0, 1.0, 5.9 / 6.0]
    found = locate_transitions(atoms, [6.0, 5.9], [upper, lower], [before, "buckled"], [contacts, contacts],
                               relax_at, 0.01)
    assert len(found) == 1
    (t,) = found
    assert not t.reproduced and t.before == before and t.after == "buckled"
    assert t.length == 5.9 and t.bracket[1] == 5.9 and t.bracket[0] - 5.9 <= 0.01


def test_transition_tol_is_checked():
    atoms = make_system("soft", 5, 0.4)
    with pytest.raises(ValueError, match="transition_tol"):
        sweep(atoms, to=4.0, step=0.1, transition_tol=0.5)


def test_adaptive_steps_find_the_fixed_step_sequence_and_transitions():
    """Adaptive stepping (0.2 → 0.0125 D) against a fine fixed-step sweep (0.0125 D), soft N = 8."""
    fine = sweep(make_system("soft", 8, 0.4), to=5.5, step=0.0125, optimizer="lbfgs", transition_tol=0.002)
    adaptive = sweep(make_system("soft", 8, 0.4), to=5.5, step=0.2, min_step=0.0125, optimizer="lbfgs",
                     transition_tol=0.002)
    assert len(adaptive.length) < 0.5 * len(fine.length)
    dedupe = lambda labels: [lab for i, lab in enumerate(labels) if i == 0 or lab != labels[i - 1]]
    assert dedupe(list(adaptive.structure)) == dedupe(list(fine.structure))
    np.testing.assert_allclose(adaptive.transition_length, fine.transition_length, atol=0.002 + 1e-9)
    steps = -np.diff(adaptive.length)
    assert steps.max() <= 0.2 + 1e-9 and steps.min() >= 0.0125 - 1e-9


def _assert_chain_consistent_with_the_steps(result, tol):
    """The transitions chain from the first step's label to the last's, every bracket is ≤ tol, and every
    recorded step carries the label the chain gives at its L."""
    labels, lengths = list(result.structure), result.length
    before, after = list(result.transition_from), list(result.transition_to)
    assert before[:1] == labels[:1] and after[-1:] == labels[-1:]
    assert all(a == b for a, b in zip(after[:-1], before[1:])), list(zip(before, after))
    brackets = result.transition_bracket
    # located to tol, except where the refinement left the sweep's branch (reproduced False: the lower end
    # is then the recorded step)
    ok = result.transition_reproduced
    assert (brackets[ok, 0] - brackets[ok, 1] <= tol + 1e-12).all() and (np.diff(brackets[:, 1]) <= 0).all()
    assert np.isin(brackets[~ok, 1], lengths).all()
    for length, label in zip(lengths, labels):
        passed = [t for t in range(len(before)) if brackets[t, 1] >= length - 1e-12]
        assert label == (after[passed[-1]] if passed else labels[0]), (length, label)


@pytest.mark.slow
@pytest.mark.parametrize("model, k, to", [("soft", 0.4, 3.3), ("mw", 0.75, 5.2)])
def test_transition_lists_are_chains(model, k, to):
    """Issue 10 item 2: soft N = 10 (inhomogeneous at 4.07, 2-2-0-B at 4.03: the bisection met a third label) and
    MW k/γ = 0.75 (zipper → twisted zipper listed though 5.35 was inhomogeneous)."""
    result = sweep(make_system(model, 10, k), to=to, step=0.05, transition_tol=0.002)
    assert result.converged.all()
    _assert_chain_consistent_with_the_steps(result, 0.002)


@pytest.mark.slow
def test_window_hidden_inside_an_inhomogeneous_stretch_is_found():
    """Issue 10 item 1: MW N = 12, k/γ = 0.1.  At ΔL = 0.05 the steps at 4.20 and 4.15 are both inhomogeneous; a
    3-2-1-B window lies between (4.197 → 4.177 in the issue).  Found from the contacts that change across the step,
    and checked against a fine sweep (ΔL = 0.005) from the same state."""
    atoms = make_system("mw", 12, 0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        approach = sweep(atoms, to=4.35, step=0.05)
        start = approach.positions[-1].copy()
        coarse = sweep(atoms, to=4.1, step=0.05, transition_tol=0.002)
        atoms.positions = start
        set_cap_separation(atoms, 4.35)
        fine = sweep(atoms, to=4.1, step=0.005)
    assert approach.structure[-1] == "2-2-0-B" and "3-2-1-B" not in set(coarse.structure)
    window = fine.length[fine.structure == "3-2-1-B"]
    assert len(window) >= 3
    pairs = list(zip(coarse.transition_from, coarse.transition_to))
    enter, leave = pairs.index(("inhomogeneous", "3-2-1-B")), pairs.index(("3-2-1-B", "inhomogeneous"))
    assert leave == enter + 1
    # each located end lies within the fine sweep's resolution of the fine sweep's first / last 3-2-1-B step
    assert window.max() - 0.002 <= coarse.transition_length[enter] <= window.max() + 0.005 + 0.002
    assert window.min() - 0.005 - 0.002 <= coarse.transition_length[leave] <= window.min() + 0.002
    assert abs(coarse.transition_length[enter] - 4.197) < 0.005 and abs(coarse.transition_length[leave] - 4.177) < 0.005
    _assert_chain_consistent_with_the_steps(coarse, 0.002)
