"""Boundaries as curves in (L, k): ase_bubbles.protocol.boundaries.

Checked against the analytic soft-sphere buckling threshold (derived here, not read from the
code), against single-column sweeps at trap ratios off the curve's points, and for
independence of round-off.  Units: lengths in D, k the ratio k/k_b or k/γ.
"""

import warnings

import numpy as np
import pytest

from ase_bubbles.protocol.boundaries import (BoundaryError, StepControl, boundary_arrays, boundary_curves,
                                             column_check, continue_boundary, continue_contact_event, write_csv)
from ase_bubbles.protocol.sweep import sweep
from ase_bubbles.system import make_system


def buckling_length(n, k, k_b=1.0, k_w=1.0):
    """Soft spheres (Hooke, unit diameter): the straight chain under contact force F has transverse
    Hessian k I − (F/d) Λ, d = 1 − F/k_b the centre distance and Λ the path-graph Laplacian of
    largest eigenvalue 2 + 2 cos(π/n); it loses definiteness at k = (F/d) Λ_max, i.e.
    F = k / (Λ_max + k/k_b); the chain's length is n − F (n − 1)/k_b − 2 F/k_w."""
    lam = 2.0 + 2.0 * np.cos(np.pi / n)
    force = k / (lam + k / k_b)
    return n - force * (n - 1) / k_b - 2.0 * force / k_w


def located(model, n, k, start, to, step=0.05):
    """A single-column sweep with bifurcations located to 1e-6 D: (lengths, kinds, states, modes, brackets)."""
    atoms = make_system(model, n, k, length=start)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = sweep(atoms, to=to, step=step, bifurcation_tol=1e-6)
    return atoms, result


@pytest.fixture(scope="module")
def soft_curve():
    atoms, result = located("soft", 5, 0.3, 4.8, 4.3)
    assert list(result.bifurcation_kind) == ["pitchfork"]
    curve = continue_boundary(atoms, result.bifurcation_upper_positions[0], result.bifurcation_mode[0],
                              result.bifurcation_bracket[0][0], 0.3, (0.01, 2.0))
    return atoms, result, curve


def test_soft_buckling_curve_is_the_analytic_threshold(soft_curve):
    _, result, curve = soft_curve
    assert curve.kind == "pitchfork"
    assert [e.name for e in curve.ends] == ["k range", "k range"]
    assert curve.ks.min() == pytest.approx(0.01, abs=1e-14) and curve.ks.max() == pytest.approx(2.0, abs=1e-14)
    assert len(curve.ks) > 20
    assert np.abs(curve.lengths - buckling_length(5, curve.ks)).max() < 1e-8
    for k in (0.01, 0.0173, 0.5, 1.37, 2.0):  # between the points too
        assert curve.at(k)[0] == pytest.approx(buckling_length(5, k), abs=1e-8)
    # the curve passes through the column's located pitchfork to its 1e-6 D bracket
    assert abs(curve.at(0.3)[0] - result.bifurcation_length[0]) < 1e-6
    # the critical mode is the zig-zag under a half-sine, (−1)^i sin(π (i + ½)/N), in one transverse plane
    i = np.arange(5)
    zigzag = (-1.0) ** i * np.sin(np.pi * (i + 0.5) / 5)
    mode = curve.modes[len(curve.ks) // 2]
    transverse = mode[:, :2]
    direction = transverse[np.argmax(np.abs(transverse).sum(axis=1))]
    amplitude = transverse @ (direction / np.linalg.norm(direction))
    assert abs(abs(amplitude @ zigzag) / np.linalg.norm(zigzag) - 1) < 1e-8
    # a stability boundary: every other eigenvalue positive along it
    assert curve.second.min() > 0 or np.abs(curve.second).min() < 1e-12  # the y zig-zag is the degenerate partner


def test_round_off_does_not_move_the_curve(soft_curve):
    atoms, result, curve = soft_curve
    start = result.bifurcation_upper_positions[0] + 1e-10 * np.random.default_rng(1).standard_normal((5, 3))
    again = continue_boundary(atoms, start, result.bifurcation_mode[0], result.bifurcation_bracket[0][0], 0.3,
                              (0.01, 2.0))
    for k in (0.02, 0.3, 1.1):
        assert abs(again.at(k)[0] - curve.at(k)[0]) < 1e-12


def test_soft_between_columns():
    """A curve started at k = 0.3 against single-column sweeps at trap ratios not on any grid."""
    atoms, result = located("soft", 4, 0.3, 3.9, 3.5)
    curve = continue_boundary(atoms, result.bifurcation_upper_positions[0], result.bifurcation_mode[0],
                              result.bifurcation_bracket[0][0], 0.3, (0.1, 0.9))
    for k in (0.137, 0.6183):
        _, other = located("soft", 4, k, 3.95, 3.1)
        assert abs(curve.at(k)[0] - other.bifurcation_length[0]) < 1e-5


@pytest.fixture(scope="module")
def mw_column():
    return located("mw", 6, 0.4, 5.7, 4.65)


def test_mw_pitchfork_and_fold_between_columns(mw_column):
    atoms, result = mw_column
    assert list(result.bifurcation_kind) == ["pitchfork", "fold"]
    curves = [continue_boundary(atoms, result.bifurcation_upper_positions[i], result.bifurcation_mode[i],
                                result.bifurcation_bracket[i][0], 0.4, (0.25, 0.55)) for i in range(2)]
    assert [c.kind for c in curves] == ["pitchfork", "fold"]
    for curve, L in zip(curves, result.bifurcation_length):
        assert [e.name for e in curve.ends] == ["k range", "k range"]
        assert abs(curve.at(0.4)[0] - L) < 1e-6  # through the starting column's located bifurcation
        assert (curve.second > 0).all()  # a stability boundary: the critical eigenvalue is the only zero
    for k in (0.2871, 0.5093):
        _, other = located("mw", 6, k, 5.8, 4.6)
        kinds = list(other.bifurcation_kind)
        assert kinds[:2] == ["pitchfork", "fold"]
        for curve, L in zip(curves, other.bifurcation_length[:2]):
            assert abs(curve.at(k)[0] - L) < 1e-5


def test_mw_straight_threshold_is_the_straight_chain_zero():
    """Independent of the sweep: the MW pitchfork curve's state is the evenly spaced straight chain (an
    equilibrium by symmetry) whose lowest transverse eigenvalue vanishes there."""
    from ase_bubbles.caps import set_cap_separation
    from ase_bubbles.protocol.bifurcations import critical_eigenvalue

    atoms, result = located("mw", 6, 0.4, 5.7, 5.5)
    curve = continue_boundary(atoms, result.bifurcation_upper_positions[0], result.bifurcation_mode[0],
                              result.bifurcation_bracket[0][0], 0.4, (0.35, 0.45))
    for k in (0.36, 0.44):
        L = curve.at(k)[0]
        probe = make_system("mw", 6, k, length=L, perturbation=0.0)
        values = []
        for length in (L + 1e-6, L - 1e-6):
            set_cap_separation(probe, length)
            probe.positions[:, 2] = length * (np.arange(6) + 0.5) / 6
            values.append(critical_eigenvalue(probe)[0])
        assert values[0] > 0 > values[1]


def test_start_errors():
    atoms = make_system("soft", 4, 0.3)
    x, mode = atoms.positions.copy(), np.zeros((4, 3))
    with pytest.raises(ValueError, match="k_range"):
        continue_boundary(atoms, x, mode, 3.8, 0.3, (0.5, 0.1))
    with pytest.raises(ValueError, match="k of the start"):
        continue_boundary(atoms, x, mode, 3.8, 0.3, (0.4, 0.9))
    mode[:, 0] = (-1.0) ** np.arange(4)
    with pytest.raises(BoundaryError, match="did not converge"):
        continue_boundary(atoms, x, mode, 3.99, 0.3, (0.1, 0.9), control=StepControl())


def test_arrays_and_csv(soft_curve, tmp_path):
    _, _, curve = soft_curve
    data = boundary_arrays([curve])
    assert data["boundary_length"].shape == data["boundary_k"].shape == (len(curve.ks),)
    assert list(data["boundary_end_name"]) == ["k range", "k range"]
    path = tmp_path / "b.csv"
    write_csv(path, data)
    rows = path.read_text().splitlines()
    assert rows[0].startswith("curve,kind,L_D,k") and len(rows) == len(curve.ks) + 1
    L, k = (float(v) for v in rows[1].split(",")[2:4])
    assert L == pytest.approx(buckling_length(5, k), abs=1e-8)


def test_cli_diagram_boundaries(tmp_path, capsys):
    """`ase-bubbles diagram --bifurcations --boundaries`: the curves in the file, the CSV, the plot; the
    soft buckling curve between the two columns is the analytic one."""
    from ase_bubbles.cli import main
    from ase_bubbles.protocol.boundaries import read_boundaries
    from ase_bubbles.protocol.diagram import read_diagram

    out, csv, png = tmp_path / "d.h5", tmp_path / "b.csv", tmp_path / "d.png"
    assert main(["diagram", "--model", "soft", "--n", "4", "--k", "0.2,0.45", "--from", "3.9", "--to", "3.3",
                 "--step", "0.05", "--bifurcations", "--boundaries", "--boundaries-csv", str(csv),
                 "--out", str(out), "--plot", str(png), "--workers", "1", "--no-progress"]) == 0
    assert "boundary curves" in capsys.readouterr().out
    data = read_boundaries(out)
    assert list(data["boundary_kind"]) == ["pitchfork"]
    assert np.abs(data["boundary_length"] - buckling_length(4, data["boundary_k"])).max() < 1e-8
    assert data["boundary_k"].min() == pytest.approx(0.2) and data["boundary_k"].max() == pytest.approx(0.45)
    assert len(read_diagram(out).columns) == 2  # the diagram itself is intact
    assert csv.read_text().count("\n") == len(data["boundary_k"]) + 1 and png.stat().st_size > 0
    # the same diagram again without --boundaries: nothing to compute, the file (its curves) untouched
    before = out.read_bytes()
    assert main(["diagram", "--model", "soft", "--n", "4", "--k", "0.2,0.45", "--from", "3.9", "--to", "3.3",
                 "--step", "0.05", "--bifurcations", "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    assert out.read_bytes() == before and "boundary_k" in read_boundaries(out)
    # a column more: the curves were traced from the old columns, so they go (docs/files.md)
    assert main(["diagram", "--model", "soft", "--n", "4", "--k", "0.2,0.3,0.45", "--from", "3.9", "--to", "3.3",
                 "--step", "0.05", "--bifurcations", "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    assert read_boundaries(out) == {} and len(read_diagram(out).columns) == 3


def test_cli_boundaries_need_bifurcations(tmp_path):
    from ase_bubbles.cli import main

    assert main(["diagram", "--model", "soft", "--n", "4", "--k", "0.2", "--to", "3.3", "--step", "0.05",
                 "--boundaries", "--out", str(tmp_path / "d.h5"), "--no-progress"]) != 0


# -- contact events and the whole-diagram check ---------------------------------------------------------------------

#: A recorded equilibrium of the N = 10 MW compression at k/γ = 0.4, L = 4.25 D (structure 3-2-1, positions in D,
#: rounded to 1e-12 D): the start of a short sweep that meets the column's fold at L ≈ 4.2044 D, where a contact
#: opens and the state loses stability at a finite eigenvalue.
N10_K04_L425 = np.array([
    [1.337278447751, 1.274547784865, 0.461484577894], [1.025500768982, 1.657413429777, 1.295587121473],
    [1.923344865378, 1.781781755857, 0.974563279737], [1.696453408565, 1.049927381982, 1.58741073687],
    [1.033397146688, 1.361432008239, 2.249026359301], [1.712996913669, 1.950419848473, 1.932194820317],
    [1.935378649198, 1.222320684624, 2.545438203695], [1.456479599856, 1.969670064131, 2.89973817804],
    [1.210137299719, 1.093064989426, 3.189294535726], [1.669032900194, 1.639422052627, 3.78962178203]])


def loaded_pairs(atoms):
    atoms.get_forces()
    return {tuple(int(v) for v in p) for p in atoms.calc.results["contact_pairs"]}


@pytest.fixture(scope="module")
def mw_contact_curve():
    atoms = make_system("mw", 10, 0.4, length=4.25)
    atoms.positions = N10_K04_L425
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = sweep(atoms, to=4.15, step=0.05, bifurcation_tol=1e-6)
    assert list(result.bifurcation_kind) == ["fold"]
    upper, length = result.bifurcation_upper_positions[0], result.bifurcation_bracket[0][0]
    curve = continue_contact_event(atoms, upper, length, 0.4, (0.23, 0.42))
    return atoms, result, curve


def test_mw_contact_fold_is_a_contact_event(mw_contact_curve):
    """The column's fold at finite λ: no fold of the augmented system there, but a contact-event curve
    through it, on which every state is an equilibrium with the contact exactly at its switch."""
    from ase_bubbles.caps import set_cap_separation

    from ase_bubbles.trap import trap_of

    atoms, result, curve = mw_contact_curve
    assert result.bifurcation_eigenvalue[0][0] > 1e-3  # λ of the upper state: finite, not a smooth fold
    with pytest.raises(BoundaryError):
        continue_boundary(atoms, result.bifurcation_upper_positions[0], result.bifurcation_mode[0],
                          result.bifurcation_bracket[0][0], 0.4, (0.3, 0.45))
    assert curve.kind == "contact"
    assert abs(curve.at(0.4)[0] - result.bifurcation_length[0]) < 1e-6  # through the column's located fold
    m, i = curve.pair
    probe = make_system("mw", 10, 0.4, length=4.25)
    for x, L, k in zip(curve.states, curve.lengths, curve.ks):
        set_cap_separation(probe, L)
        trap_of(probe).k = k * probe.calc.parameters["gamma"]
        probe.positions = x
        assert np.abs(probe.get_forces()).max() < 1e-8  # F = 0 (γD)
        sol = probe.calc._solution
        c = np.flatnonzero((sol.pairs[:, 0] == m) & (sol.pairs[:, 1] == i))[0]
        assert sol.forces[c] < 1e-9 and abs(sol.gaps[c]) < 1e-9  # the contact on the verge: f = gap = 0
    # a continuous curve: neighbouring points close in (L, k) and in the state
    steps = np.hypot(np.diff(curve.lengths), np.diff(curve.ks))
    assert steps.max() <= 0.05 + 1e-12
    assert np.sqrt(((np.diff(curve.states, axis=0)) ** 2).sum(axis=2)).max() < 0.05


def test_mw_contact_event_either_side(mw_contact_curve):
    """Where the event is a change of structure without loss of stability (k/γ below the point where
    it becomes a fold), relaxations just above and below the curve are equilibria whose contact sets
    differ by the curve's contact; at k/γ = 0.4 the state below does not stay on the branch."""
    from ase_bubbles.caps import set_cap_separation
    from ase_bubbles.caps import cell_axis
    from ase_bubbles.protocol.bifurcations import aligned_displacement
    from ase_bubbles.protocol.relaxation import relax
    from ase_bubbles.trap import trap_of

    atoms, _, curve = mw_contact_curve
    turn = [e for e in curve.events if e.name == "contact becomes a transition"]
    assert len(turn) == 1 and 0.2 < turn[0].k < 0.4
    for k, both_stable in ((0.5 * (turn[0].k + curve.ks.min()), True), (0.4, False)):
        L = curve.at(k)[0]
        j = int(np.argmin(np.abs(curve.ks - k) + np.abs(curve.lengths - L)))
        trap_of(atoms).k = k * atoms.calc.parameters["gamma"]
        sides = []
        for length in (L + 2e-3, L - 2e-3):
            set_cap_separation(atoms, length)
            atoms.positions = curve.states[j]
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                relax(atoms, fmax=1e-9)
            assert np.abs(atoms.get_forces()).max() <= 1e-8
            sides.append((loaded_pairs(atoms), atoms.positions.copy()))
        if both_stable:
            changed = sides[0][0] ^ sides[1][0]
            assert curve.pair in changed
            assert aligned_displacement(sides[0][1], sides[1][1], cell_axis(atoms)) < 0.01
        else:  # a fold: below the curve the path leaves the branch
            assert aligned_displacement(sides[0][1], sides[1][1], cell_axis(atoms)) > 0.02


@pytest.mark.parametrize("model, n, ks, start, to", [("mw", 6, [0.3, 0.5], 5.8, 4.6),
                                                     ("soft", 4, [0.2, 0.3, 0.45], 3.9, 3.3)])
def test_every_sampled_column(tmp_path, model, n, ks, start, to):
    """Over a whole small diagram: at every column the curves pass through that column's located folds and
    pitchforks to their 1e-6 D bracket (a curve of the same kind) and through its transitions to the
    transition tolerance (each is a contact event or a fold's or pitchfork's change of structure);
    ``curve.matches`` records the columns each curve was checked against."""
    from ase_bubbles.protocol.boundaries import CONTACT_MATCH
    from ase_bubbles.protocol.diagram import diagram

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = diagram(model, n, ks, start=start, to=to, step=0.05, transition_tol=0.002, bifurcation_tol=1e-6,
                         out=str(tmp_path / "d.h5"), workers=1, progress=False)
        curves = boundary_curves(result)
    rows = column_check(curves, result)
    bifurcations = [r for r in rows if r[1] != "transition"]
    transitions = [r for r in rows if r[1] == "transition"]
    assert len(bifurcations) >= len(ks) and len(transitions) >= len(ks)
    assert {r[0] for r in rows} == set(ks)  # every column
    for k, what, length, kind, distance in bifurcations:
        assert kind == what and distance <= 1e-6, (k, what, length, kind, distance)
    for k, what, length, kind, distance in transitions:
        assert distance <= CONTACT_MATCH, (k, what, length, kind, distance)
    for curve in curves:
        assert len(curve.matches) >= len(ks) and all(abs(a - b) <= CONTACT_MATCH for _, a, b in curve.matches)
        assert {e.name for e in curve.ends} == {"k range"}


def test_contact_curve_round_off(mw_contact_curve):
    """A contact-event curve from a start perturbed by 1e-10 D is the same curve, far below the tolerances."""
    atoms, result, curve = mw_contact_curve
    start = result.bifurcation_upper_positions[0] + 1e-10 * np.random.default_rng(2).standard_normal((10, 3))
    again = continue_contact_event(atoms, start, result.bifurcation_bracket[0][0], 0.4, (0.36, 0.42))
    assert again.pair == curve.pair
    for k in (0.37, 0.4, 0.415):
        assert abs(again.at(k)[0] - curve.at(k)[0]) < 1e-10


def test_a_start_on_a_traced_curve_is_recognised(soft_curve, mw_contact_curve):
    """A start solved at a point of a traced curve lies on it (the same curve is not traced twice); a start of
    another contact, or of the curve's own critical mode rotated out of it, does not."""
    from ase_bubbles.protocol.boundaries import _boundary_start, _contact_start, _traced

    atoms, result, curve = soft_curve
    j = len(curve.ks) // 3  # a point between the start and the end, at its own k
    system, y0, _ = _boundary_start(atoms, curve.states[j], curve.modes[j], curve.lengths[j], curve.ks[j],
                                    (0.01, 2.0), 2000)
    assert abs(y0[-2] - buckling_length(5, curve.ks[j])) < 1e-8
    assert _traced([curve], system, y0) is curve
    # the partner zig-zag in the other transverse plane (x, y -> -y, x): the same threshold, another mode
    mode = curve.modes[j]
    other = np.stack([-mode[:, 1], mode[:, 0], mode[:, 2]], axis=1)
    assert abs((other * mode).sum()) < 1e-8
    system, y0, _ = _boundary_start(atoms, curve.states[j], other, curve.lengths[j], curve.ks[j], (0.01, 2.0), 2000)
    assert abs(y0[-2] - buckling_length(5, curve.ks[j])) < 1e-8
    assert _traced([curve], system, y0) is None

    atoms, result, contact = mw_contact_curve
    j = len(contact.ks) // 2
    system, y0, _ = _contact_start(atoms, contact.states[j], contact.lengths[j], contact.ks[j], (0.23, 0.42),
                                   contact.pair, 2000)
    assert _traced([contact], system, y0) is contact
    system.pair = (contact.pair[0], contact.pair[1] + 1)
    assert _traced([contact], system, y0) is None


def test_no_boundary_traced_twice():
    """Over a small MW diagram whose neighbouring columns share their contact events: no two curves of the
    same kind and contact coincide (each shared event traced once, the other columns matched to it)."""
    from ase_bubbles.protocol.boundaries import _same
    from ase_bubbles.protocol.diagram import diagram

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = diagram("mw", 6, [0.3, 0.35, 0.4], start=5.8, to=4.6, step=0.05, transition_tol=0.002,
                         bifurcation_tol=1e-6, workers=1, progress=False)
        curves = boundary_curves(result)
    assert curves
    for a in curves:
        for b in curves:
            if a is not b and a.kind == b.kind and a.pair == b.pair:
                assert not _same(a, b), (a.kind, a.pair, a.start, b.start)
