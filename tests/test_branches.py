"""Every stable branch: the tree of sweeps started at the bifurcations (ase_bubbles.branches)."""

import warnings

import numpy as np
import pytest

from ase_bubbles.branches import branch_groups, coexistence, follow_branches
from ase_bubbles.calculators.morsewitten import ModelValidityWarning
from ase_bubbles.caps import cell_axis, set_cap_separation
from ase_bubbles.storage import read_sweep, write_hdf5
from ase_bubbles.sweep import sweep
from ase_bubbles.symmetry import equivalent_distance, symmetries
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


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="open: since the default-path rule (issue 10 part 1) the ±0.01–0.1 D pushes "
                   "along the critical mode of the end-turn fold at L = 5.4777 both relax to the achiral state, so the "
                   "tree no longer reaches the twisted zipper here (it did before that rule; docs/structures.md)")
def test_mw_zipper_end_turn_has_a_chiral_and_an_achiral_branch():
    """MW N = 10, k/γ = 0.4 (the paper's Table 1 run): where the zipper's second end turns (L ≈ 5.45) the path
    jumps to one of two stable states — a chiral twisted zipper and an achiral one with the ends turned in opposite
    senses. Both are followed; they coexist as distinct states (not related by any symmetry of the chain) until
    they merge in 2-2-0-A."""
    atoms = make_system("mw", 10, 0.4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelValidityWarning)
        tree = follow_branches(atoms, to=5.05, step=0.05, depth=1)
    assert len(tree) >= 2
    axis = cell_axis(atoms)
    at = 5.40
    states = []
    for branch in tree:
        hit = np.flatnonzero(np.abs(branch.data["length"] - at) < 1e-9)
        if hit.size and branch.data["converged"][hit[0]]:
            states.append((branch, branch.data["positions"][hit[0]], branch.data["energy"][hit[0]]))
    assert len(states) >= 2
    chirality = {improper(x, at, axis) for _, x, _ in states}
    assert chirality == {True, False}
    (_, a, _), (_, b, _) = states[:2]
    assert equivalent_distance(a, b, at, axis) > 0.05
    joined = [branch for branch in tree[1:] if branch.joined_into >= 0]
    assert joined and all(branch.data["structure"][-1] == "2-2-0-A" for branch in joined)
    # the measurement: at L = 5.40 the twisted (chiral) state lies ≈ 4.5e-6 γD² below the achiral one
    chiral = [e for _, x, e in states if not improper(x, at, axis)]
    achiral = [e for _, x, e in states if improper(x, at, axis)]
    assert 0 < min(achiral) - min(chiral) < 1e-4
    labels, count, gap = coexistence(tree)
    main = np.flatnonzero(np.abs(tree[0].data["length"] - at) < 1e-9)[0]
    assert gap[main] == pytest.approx(tree[0].data["energy"][main] - min(e for _, _, e in states), abs=1e-15)
