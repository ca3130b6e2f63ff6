"""Every stable branch: the tree of sweeps started at the bifurcations (ase_bubbles.protocol.branches)."""

import warnings

import numpy as np
import pytest

from ase_bubbles.protocol.branches import branch_groups, coexistence, follow_branches
from ase_bubbles.calculators.morsewitten import ModelValidityWarning
from ase_bubbles.caps import cell_axis, set_cap_separation
from ase_bubbles.storage import read_sweep, write_hdf5
from ase_bubbles.protocol.sweep import sweep
from ase_bubbles.protocol.symmetry import equivalent_distance, symmetries
from ase_bubbles.system import make_system


def test_the_two_sides_of_the_buckling_pitchfork_are_one_branch_up_to_symmetry(tmp_path):
    """Soft N = 6: pushing the straight chain by ± its critical mode gives mirror images (far apart as
    coordinates, equal up to the rotation by 180° about the axis): the tree keeps the main path only."""
    atoms = make_system("soft", 6, 0.4)
    tree = follow_branches(atoms, to=5.3, step=0.05, depth=1)
    main = tree[0].data
    assert main["bifurcation_kind"][0] == "pitchfork"
    assert len(tree) == 1
    # the identification is by symmetry, not because the two sides coincide
    start = float(main["length"][main["length"] < main["bifurcation_length"][0]][0])
    sides = []
    for side in (+1, -1):
        mode = main["bifurcation_mode"][0] / np.abs(main["bifurcation_mode"][0]).max()
        x = main["bifurcation_upper_positions"][0] + side * 0.01 * mode
        atoms.positions = x
        set_cap_separation(atoms, start)
        sides.append(sweep(atoms, to=start, step=0.05, start=start).data["positions"][0])
    axis = cell_axis(atoms)
    assert np.abs(sides[0] - sides[1]).max() > 0.01
    assert equivalent_distance(sides[0], sides[1], start, axis) < 1e-4
    # stored: an empty branches group and the coexistence of the main path alone
    path = tmp_path / "tree.h5"
    write_hdf5(str(path), {**main, **branch_groups(tree)}, {})
    data, _ = read_sweep(str(path))
    assert data["branches"] == {} and (data["coexisting_count"] <= 1).all()


def test_follow_branches_checks_its_settings_before_any_work():
    atoms = make_system("soft", 4, 0.4)
    calls = []
    atoms.calc.compute = lambda *a: calls.append(1)
    for kwargs, match in (({"depth": -1}, "depth"), ({"width": 0}, "width"), ({"kick": 0.0}, "kick"),
                          ({"same_tol": -1.0}, "same_tol")):
        with pytest.raises(ValueError, match=match):
            follow_branches(atoms, to=3.5, step=0.05, **kwargs)
    assert not calls


def improper(positions, length, axis):
    """Has the state a symmetry with det R = −1 (a mirror, or a rotation combined with the reversal)?"""
    return any(np.linalg.det(op.matrix) < 0 for op, _ in symmetries(positions, length, axis, tol=2e-3))


def test_mw_twisted_zipper_is_a_branch_coexisting_with_the_achiral_zipper():
    """MW N = 10, k/γ = 0.45: the twisted zipper leaves at a pitchfork and coexists with the path's achiral state.

    Where (docs/structures.md, "Where the MW twisted zipper exists"): at k/γ = 0.45 the zipper whose
    ends have turned loses stability at a symmetry-breaking pitchfork (L ≈ 5.456 D); the default
    path keeps the achiral state (ends turned in opposite senses, labelled inhomogeneous, stable),
    and the chiral twisted zipper is a branch of its own until both reach 2-2-0-A near L = 5.15.
    (At k/γ = 0.5 and 0.8 no achiral state stays stable past the pitchfork: the path itself takes
    the twisted zipper and there is nothing to coexist with.)

    At k/γ = 0.45 it is a genuine side of a pitchfork of the path; at k/γ = 0.4 (the next test) it
    is the state the default path set aside below the end-turn fold.

    Checked independently of the tree, at L = 5.40 D: the two states are distinct up to every
    symmetry of the chain (> 0.05 D apart), one has an improper symmetry (achiral) and the other
    none (chiral), and each is a stable equilibrium — kicked by up to 0.05 D per coordinate
    (random, two seeds) and relaxed with BFGS at the same L, it comes back to itself (< 1e-4 D up
    to symmetry) with the lowest eigenvalue of its force Jacobian > 0 (γ per D).
    """
    atoms = make_system("mw", 10, 0.45)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelValidityWarning)
        sweep(atoms, to=5.6, step=0.05)  # the default path down to just above the pitchfork
        tree = follow_branches(atoms, to=5.05, step=0.05, depth=1)
    main = tree[0].data
    pitchforks = main["bifurcation_length"][main["bifurcation_kind"] == "pitchfork"]
    assert np.any((pitchforks > 5.40) & (pitchforks < 5.50)), main["bifurcation_length"]
    _assert_twisted_zipper_coexists(atoms, tree, 5.40)


def _assert_twisted_zipper_coexists(atoms, tree, at):
    """The path (branch 0) holds an achiral state at L = ``at`` (D) and a branch of the tree a twisted
    zipper, distinct up to symmetry, both stable under random kicks; the twisted one rejoins the path in
    2-2-0-A, and ``coexistence`` reports it with the right energy gap."""
    from ase_bubbles.protocol.stability import lowest_mode
    from ase_bubbles.protocol.relaxation import relax
    from ase_bubbles.protocol.transitions import classify_atoms

    main = tree[0].data
    assert len(tree) >= 2
    axis = cell_axis(atoms)
    states = []
    for branch in tree:
        hit = np.flatnonzero(np.abs(branch.data["length"] - at) < 1e-9)
        if hit.size and branch.data["converged"][hit[0]]:
            states.append((branch.index, branch.data["positions"][hit[0]], branch.data["energy"][hit[0]],
                           branch.data["structure"][hit[0]]))
    assert len(states) >= 2
    achiral = [s for s in states if improper(s[1], at, axis)]
    chiral = [s for s in states if not improper(s[1], at, axis)]
    assert [s[0] for s in achiral] == [0]  # the main path keeps the achiral state
    twisted = [s for s in chiral if s[3] == "twisted zipper"]
    assert twisted
    assert equivalent_distance(achiral[0][1], twisted[0][1], at, axis) > 0.05
    # both are stable equilibria, independently of the sweeps that found them
    set_cap_separation(atoms, at)
    for _, x, _, label in (achiral[0], twisted[0]):
        for seed in (1, 2):
            atoms.positions = x + 0.05 * np.random.default_rng(seed).uniform(-1.0, 1.0, x.shape)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ModelValidityWarning)
                assert relax(atoms, fmax=1e-9, optimizer="bfgs").converged
            assert equivalent_distance(atoms.positions, x, at, axis) < 1e-4
            assert classify_atoms(atoms).label == label
            assert lowest_mode(atoms)[0] > 0
    # the twisted branch rejoins the path in 2-2-0-A
    branch = tree[twisted[0][0]]
    assert branch.joined_into >= 0 and branch.data["structure"][-1] == "2-2-0-A"
    # coexistence: the path's energy minus the lowest of the stable states there
    labels, count, gap = coexistence(tree)
    row = np.flatnonzero(np.abs(main["length"] - at) < 1e-9)[0]
    assert gap[row] == pytest.approx(main["energy"][row] - min(e for _, _, e, _ in states), abs=1e-15)
    assert "twisted zipper" in labels[row].split("|")
