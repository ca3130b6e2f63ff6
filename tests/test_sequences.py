"""Sequences of structures in compression sweeps of N = 10 bubbles (source paper §3.3, Table 1, Figure 3).

The paper's protocol: start from a straight chain at L = N, shorten by at most
0.05 D per step, relax, name the structure (homogeneous: every bubble off the
caps in the same environment).  Its statements checked here:

* Morse–Witten (MW), k/γ = 0.4: straight → buckled → doublet → zipper →
  2-2-0-A → 3-2-1 → 2-2-0-B → 4-2-2, with inhomogeneous (white) steps between,
  on the sweep's default path (:mod:`ase_bubbles.protocol.default_path`);
* MW shows no twisted zipper: the compressed zipper turns gradually, from its
  ends, into 2-2-0-A; a twist put into the zipper disappears;
* soft spheres, k/k_b = 0.1 (Table 1's image): the zipper twists before 2-2-0-A.

The classifier's definitions (chirality of a twisted zipper, closed dimers of
the compressed N = 10 four-pillar) are in :mod:`ase_bubbles.structures`.
What these sweeps give, ΔL = 0.05 D, default sweep settings, seed 0 (the
ranges are recorded lengths, D):

MW k/γ = 0.4   straight 9.95–9.30, buckled 9.25–8.60, doublet 8.55–7.45,
               zipper 6.20–5.75, 2-2-0-A 5.10–4.55, 3-2-1 4.30–4.25 and
               4.15 (4.20 inhomogeneous), 2-2-0-B 4.10–3.60, 4-2-2 2.95–2.75
               (one closed dimer in the middle); 5.70–5.15 a non-planar zipper
               whose ends turn in opposite senses; 3.55–3.00 2-2-0-B morphing
               (tilted dimers).
soft k/k_b = 0.1  ... zipper 6.30–5.85, twisted zipper 5.60–5.00 (5.45 has
               one contact open), 2-2-0-A 4.95–...

Not reproduced, and so not tested: the paper's "any twist that we
artificially introduce into the zipper eventually disappears" holds here at
L ≥ 5.5 (tested below) but not at 5.40–5.20, where a chiral twisted zipper
(the soft-sphere one relaxed with MW) is a stable MW equilibrium, of slightly
lower energy than the sweep's achiral state (the sweep's default path keeps the
achiral one: :mod:`ase_bubbles.protocol.default_path`).  Runtime: about 1 min on one core.
"""

import warnings

import numpy as np
import pytest

from ase_bubbles import ideal
from ase_bubbles.calculators.morsewitten import ModelValidityWarning
from ase_bubbles.caps import cell_axis, set_cap_separation
from ase_bubbles.structures import ClassifierParams, classify
from ase_bubbles.protocol.sweep import sweep
from ase_bubbles.protocol.relaxation import stabilise
from ase_bubbles.protocol.transitions import classify_atoms
from ase_bubbles.system import make_system

pytestmark = pytest.mark.slow

#: Source paper §3.3, MW N = 10: the homogeneous structures met on compression, in order.
PAPER_MW_N10 = ["straight", "buckled", "doublet", "zipper", "2-2-0-A", "3-2-1", "2-2-0-B", "4-2-2"]
STEP = 0.05  # D, the paper's largest step
TWIST_TOL = ClassifierParams().twist_tol


def run(model, k, to, optimizer="auto"):
    """Sweep N = 10 from L = 10 to ``to``; the sweep and the classification of every state (calculator contacts)."""
    atoms = make_system(model, 10, k)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelValidityWarning)
        result = sweep(atoms, to=to, step=STEP, optimizer=optimizer)
    assert result.converged.all()
    states = []
    for s, (length, pos) in enumerate(zip(result.length, result.positions)):
        atoms.positions = pos
        set_cap_separation(atoms, length)
        state = classify_atoms(atoms)
        if s > 0:  # at L = N the chain only just touches: no loaded contact, only classify_atoms counts it
            plain = classify(pos, L=length, axis=cell_axis(atoms), contacts=atoms.calc.results["contact_pairs"])
            assert plain.label == state.label
        states.append(state)
    assert [c.label for c in states] == list(result.structure)  # the sweep's own labels agree
    return result, states


@pytest.fixture(scope="module")
def mw():
    # the default path (newton) keeps the paper's achiral branch at the pitchfork near L = 5.45
    # (ase_bubbles.default_path; optimiser independence: tests/test_default_path.py)
    return run("mw", 0.4, 2.75)


@pytest.fixture(scope="module")
def soft():
    return run("soft", 0.1, 4.90)


def lengths_of(result, states, label):
    return [float(L) for L, c in zip(result.length, states) if c.label == label]


def first_appearances(states):
    """Labels other than 'inhomogeneous' in the order they first appear."""
    seen = []
    for c in states:
        if c.label != "inhomogeneous" and c.label not in seen:
            seen.append(c.label)
    return seen


def collapsed(states):
    """Labels with 'inhomogeneous' dropped and repeats merged: the sequence of structures."""
    out = []
    for c in states:
        if c.label != "inhomogeneous" and (not out or out[-1] != c.label):
            out.append(c.label)
    return out


def test_mw_sequence_follows_the_paper(mw):
    result, states = mw
    assert first_appearances(states) == PAPER_MW_N10
    # stronger: no structure comes back once the next one has appeared
    assert collapsed(states) == PAPER_MW_N10
    # the four-pillar: hard spheres need L = 3 (Table A1); the soft MW bubbles reach it only below
    four = lengths_of(result, states, "4-2-2")
    assert len(four) >= 3 and max(four) < 3.0
    for c in states:
        if c.label == "4-2-2":
            assert c.layer_sizes == (2, 2, 2, 2, 2) and c.closed_dimers == 1 and c.cap_bubbles == (2, 2)


def test_mw_has_no_twisted_zipper(mw):
    """Between zipper and 2-2-0-A the MW zipper leaves the plane from its ends without a uniform twist."""
    result, states = mw
    labels = [c.label for c in states]
    assert "twisted zipper" not in labels
    last_zipper = max(s for s, lab in enumerate(labels) if lab == "zipper")
    first_220 = labels.index("2-2-0-A")
    between = states[last_zipper + 1:first_220]
    out_of_plane = [c for c in between if c.planarity > ClassifierParams().planarity_tol]
    assert len(out_of_plane) >= 5  # a gradual transformation, over several steps
    # no uniform twist: never both halves turned the same way by comparable angles (the last state before
    # the jump to 2-2-0-A, on the default path at 5.15, has one half turned by 0.8 rad, the other barely)
    for c in out_of_plane:
        lower, upper = c.half_twists
        uniform = lower * upper > 0 and min(abs(lower), abs(upper)) > max(TWIST_TOL, 0.5 * max(abs(lower), abs(upper)))
        assert not uniform, (c.length, c.half_twists)
    # both ends turned, in opposite senses, on the way to 2-2-0-A
    assert any(c.half_twists[0] * c.half_twists[1] < 0 and min(map(abs, c.half_twists)) > TWIST_TOL
               for c in between[-4:])


def test_soft_spheres_show_a_twisted_zipper(soft):
    result, states = soft
    order = first_appearances(states)
    assert order[:order.index("2-2-0-A") + 1] == ["straight", "buckled", "doublet", "zipper", "twisted zipper",
                                                  "2-2-0-A"]
    twisted = [c for c in states if c.label == "twisted zipper"]
    assert max(c.length for c in twisted) - min(c.length for c in twisted) >= 0.3 - 1e-9
    # one handedness all along the chain and all along the sweep
    signs = {float(np.sign(h)) for c in twisted for h in c.half_twists}
    assert len(signs) == 1


def test_mw_end_turn_is_a_pitchfork(mw):
    """Where the second end of the MW zipper turns (L ≈ 5.45, k/γ = 0.4) the default path keeps the achiral state.

    At 5.50 one end is turned and the lowest eigenvalue is close to zero (the soft mode of the
    pitchfork); at 5.45 the other end has turned in the opposite sense — the paper's achiral route,
    not the twisted zipper that is the other, equally stable branch (tests/test_default_path.py) —
    and the chain reaches 2-2-0-A by L = 5.10.
    """
    result, states = mw
    at = {round(float(L), 2): s for s, L in enumerate(result.length)}
    assert 0 < result.lowest_eigenvalue[at[5.5]] < 1e-3
    lower, upper = states[at[5.5]].half_twists
    assert min(abs(lower), abs(upper)) < TWIST_TOL < max(abs(lower), abs(upper))  # one end turned
    lower, upper = states[at[5.45]].half_twists
    assert min(abs(lower), abs(upper)) > TWIST_TOL and lower * upper < 0  # both, in opposite senses
    assert states[at[5.1]].label == "2-2-0-A"


def test_mw_forgets_an_introduced_twist():
    """MW at L = 5.5: a uniformly twisted zipper relaxes back to a planar one (the paper's §3.3)."""
    L = 5.5
    atoms = make_system("mw", 10, 0.4)
    pos = ideal.twisted_zipper(10, twist=0.2)
    pos[:, 2] = 0.5 + (pos[:, 2] - pos[:, 2].min()) * (L - 1.0) / np.ptp(pos[:, 2])  # fit between the caps
    assert classify(pos, L).label == "twisted zipper"
    set_cap_separation(atoms, L)
    atoms.positions = pos + [*cell_axis(atoms), 0.0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelValidityWarning)
        result, _ = stabilise(atoms, 1e-6, "fire", 20000)
    assert result.converged
    c = classify(atoms.positions, L=L, axis=cell_axis(atoms), contacts=atoms.calc.results["contact_pairs"])
    assert c.label != "twisted zipper"
    assert abs(c.twist) < TWIST_TOL and c.planarity < ClassifierParams().planarity_tol


def test_mw_untwists_the_soft_sphere_twisted_zipper_at_5_5(soft):
    """The soft twisted zipper at L = 5.50, relaxed with MW: only one end stays turned, no twist through the middle.

    (At L = 5.40 the same experiment keeps a chiral twisted zipper: see the module notes.)
    """
    result, states = soft
    s = int(np.argmin(np.abs(result.length - 5.5)))
    assert states[s].label == "twisted zipper"
    atoms = make_system("mw", 10, 0.4)
    set_cap_separation(atoms, 5.5)
    axis = np.array([*cell_axis(atoms), 0.0])
    atoms.positions = result.positions[s] - [*result.attrs["axis"], 0.0] + axis
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelValidityWarning)
        relaxed, _ = stabilise(atoms, 1e-6, "fire", 20000)
    assert relaxed.converged
    c = classify(atoms.positions, L=5.5, axis=cell_axis(atoms), contacts=atoms.calc.results["contact_pairs"])
    assert c.label == "inhomogeneous" and "one half only" in c.description
    assert min(abs(h) for h in c.half_twists) < TWIST_TOL


def test_mw_full_sweep_converges_and_buckles_then_doublet_then_leaves_the_plane(mw):
    """Issue 3's end-to-end run: every step converged, no NaN, the three events in order."""
    result, states = mw
    assert result.converged.all()
    assert np.isfinite(result.energy).all() and np.isfinite(result.positions).all()
    first = {}
    for length, c in zip(result.length, states):
        for key, hit in (("buckled", c.max_transverse > 0.01), ("doublet", (c.bubble_contacts >= 3).any()),
                         ("3d", c.planarity > 0.02)):
            if hit and key not in first:
                first[key] = length
    assert first["buckled"] > first["doublet"] > first["3d"], first
    # the MW chain stays straight well past the hard-sphere buckling at L = N (finite k/γ)
    assert first["buckled"] < 10.0 - 0.3


def test_mw_n12_reaches_330_through_321b(tmp_path):
    """Paper §3.3, N = 12: after 2-2-0-B, 3-3-0 — through a 3-2-1-B window at every k/γ, narrow at small k/γ.

    The paper (and this project's docs before the transitions were complete) saw a direct route
    2-2-0-B → 3-3-0 at small k/γ: at k/γ = 0.1 the 3-2-1-B window is only ≈ 0.02 D wide and lies
    between two recorded steps at ΔL = 0.05, found by the transition refinement
    (:func:`ase_bubbles.protocol.transitions.locate_transitions`).  The two columns run in parallel.
    """
    from ase_bubbles.protocol.diagram import diagram

    result = diagram("mw", 12, [0.1, 0.6], to=3.45, step=STEP, workers=2, out=str(tmp_path / "n12.h5"),
                     transition_tol=0.002)
    widths = {}
    for column in result.columns:
        data = column.data
        assert data["converged"].all()
        chain = [data["transition_from"][0]] + list(data["transition_to"])
        seq = [lab for lab in chain if lab != "inhomogeneous"]
        seq = [lab for i, lab in enumerate(seq) if i == 0 or lab != seq[i - 1]]
        after = seq[len(seq) - 1 - seq[::-1].index("2-2-0-B") + 1:]
        assert after == ["3-2-1-B", "3-3-0"] and "4-2-2" not in seq, (column.k, seq)
        enter = list(data["transition_to"]).index("3-2-1-B")
        leave = len(chain) - 1 - chain[::-1].index("3-2-1-B")  # the transition out of its last stretch
        widths[column.k] = data["transition_length"][enter] - data["transition_length"][leave]
    assert 0.01 < widths[0.1] < 0.05 < 0.1 - 1e-9 <= widths[0.6], widths


@pytest.fixture(scope="module")
def n12_before_the_route():
    """MW N = 12 at k/γ = 0.07 and 0.1: the default path (ΔL = 0.05 D) down to L = 4.5 D, in 2-2-0-B."""
    states = {}
    for k in (0.07, 0.1):
        atoms = make_system("mw", 12, k)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ModelValidityWarning)
            result = sweep(atoms, to=4.5, step=0.05)
        assert result.structure[-1] == "2-2-0-B"
        states[k] = (atoms, result.positions[-1].copy())
    return states


def _route(atoms, positions, step, tol=0.002):
    """The sweep 4.5 → 4.05 D from ``positions`` at ΔL = ``step``, with the transitions located to ``tol``."""
    atoms.positions = positions
    set_cap_separation(atoms, 4.5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelValidityWarning)
        result = sweep(atoms, to=4.05, step=step, transition_tol=tol)
    assert result.converged.all()
    return result, list(zip(result.transition_from, result.transition_to))


@pytest.mark.parametrize("k", [0.07, 0.1])
def test_mw_n12_route_to_330_splits_between_k_008_and_009_at_both_steps(n12_before_the_route, k):
    """Issue 10: where the N = 12 route to 3-3-0 splits, tested at ΔL = 0.05 and 0.01 D.

    The route splits where the 3-2-1-B window after 2-2-0-B closes; docs/structures.md
    ("Morse–Witten, N = 12") finds it between k/γ = 0.08 and 0.09, not at the paper's ≈ 0.3.  This
    test takes one k/γ on either side, away from the band k/γ ≈ 0.0825–0.0875 where the sweep's
    branch after the 2-2-0-B pitchfork at L ≈ 4.39 D (two coexisting stable states) still depends on
    ΔL (documented there), and sweeps only the lengths of the window (4.5 → 4.05 D) from the same
    2-2-0-B state at both ΔL:

    - k/γ = 0.1 (above): both sweeps locate the window inhomogeneous → 3-2-1-B → inhomogeneous and
      its two ends agree to within twice the bracket; at ΔL = 0.01 the window, ≈ 0.02 D wide, also
      holds recorded relaxed 3-2-1-B steps, found by plain sampling — an independent check of the
      coarse sweep's refinement, which has no 3-2-1-B step to start from;
    - k/γ = 0.07 (below): neither sweep records a 3-2-1-B step or locates a 3-2-1-B window (≥ the
      0.002 D bracket), and both leave 2-2-0-B at the same length (within twice the bracket).
    """
    tol = 0.002
    atoms, positions = n12_before_the_route[k]
    (coarse, coarse_pairs), (fine, fine_pairs) = (_route(atoms, positions, step, tol) for step in (0.05, 0.01))
    for result, pairs in ((coarse, coarse_pairs), (fine, fine_pairs)):
        assert pairs[0] == ("2-2-0-B", "inhomogeneous"), pairs
    np.testing.assert_allclose(coarse.transition_length[0], fine.transition_length[0], atol=2 * tol)
    if k > 0.085:
        ends = []
        for result, pairs in ((coarse, coarse_pairs), (fine, fine_pairs)):
            enter = pairs.index(("inhomogeneous", "3-2-1-B"))
            assert pairs[enter + 1] == ("3-2-1-B", "inhomogeneous"), pairs
            ends.append(result.transition_length[[enter, enter + 1]])
        np.testing.assert_allclose(ends[0], ends[1], atol=2 * tol)
        window = fine.length[fine.structure == "3-2-1-B"]
        assert len(window) >= 1 and ends[1][1] - tol <= window.min() <= window.max() <= ends[1][0] + tol
        assert ends[1][0] - ends[1][1] > 5 * tol  # a window, not a glitch at the bracket's scale
    else:
        for result, pairs in ((coarse, coarse_pairs), (fine, fine_pairs)):
            assert "3-2-1-B" not in set(result.structure)
            assert all("3-2-1-B" not in pair for pair in pairs), pairs
