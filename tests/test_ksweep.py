"""Sweeps in the trap stiffness k at fixed L (spin-up, spin-down): ase_bubbles.protocol.parameters.

Checked against the analytic soft-sphere buckling threshold k_c(L) (the inverse of the L_c(k) of
tests/test_boundaries.py, derived here again), against sweeps in L through the same points (the
labels on shared grid points, the boundaries located in both directions), for ∂F/∂k by finite
differences, and for independence of round-off.  Units: lengths in D, k the ratio k/k_b or k/γ.
"""

import warnings

import h5py
import numpy as np
import pytest

from ase_bubbles.cli import main
from ase_bubbles.protocol.bifurcations import aligned_displacement
from ase_bubbles.protocol.parameters import TRAP_STIFFNESS, parameter_named
from ase_bubbles.protocol.stability import total_probe
from ase_bubbles.protocol.sweep import sweep
from ase_bubbles.system import make_system
from ase_bubbles.trap import trap_of


def buckling_k(n, length, k_b=1.0, k_w=1.0):
    """Soft spheres (Hooke, unit diameter): the straight chain at L carries the force
    F = (n − L) / ((n − 1)/k_b + 2/k_w) (n − 1 contacts and two cap contacts in series); its transverse
    Hessian k I − (F/d) Λ (d = 1 − F/k_b the centre distance, Λ the path-graph Laplacian of largest
    eigenvalue 2 + 2 cos(π/n)) is singular at k_c = F Λ_max / (1 − F/k_b)."""
    force = (n - length) / ((n - 1) / k_b + 2.0 / k_w)
    return force * (2.0 + 2.0 * np.cos(np.pi / n)) / (1.0 - force / k_b)


def quiet_sweep(atoms, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return sweep(atoms, **kwargs)


@pytest.mark.parametrize("n, length", [(5, 4.6), (4, 3.8)])
def test_spin_down_buckling_is_the_analytic_threshold(n, length):
    atoms = make_system("soft", n, 1.0, length=length)
    result = quiet_sweep(atoms, vary="k", to=0.1, step=0.05, bifurcation_tol=1e-7, transition_tol=1e-3)
    k_c = buckling_k(n, length)
    assert 0.1 < k_c < 1.0
    assert list(result.bifurcation_kind) == ["pitchfork"]
    assert abs(result.bifurcation_k[0] - k_c) < 1e-6
    hi, lo = result.bifurcation_k_bracket[0]
    assert hi > lo and abs(hi - lo) <= 1e-7 * (1 + 1e-9)  # spin-down: the path's upper side is the larger k
    # straight above k_c, buckled below, on the recorded grid
    labels = dict(zip(np.round(result.k, 9), result.structure))
    assert all(lab == "straight" for k, lab in labels.items() if k > k_c)
    assert all(lab == "buckled" for k, lab in labels.items() if k < k_c)
    assert list(result.transition_from) == ["straight"] and list(result.transition_to) == ["buckled"]
    # the label changes where the buckle (amplitude ∝ √(k_c − k)) passes the classifier's threshold: in a
    # bracket of 1e-3 at k_c or just below it
    a, b = result.transition_k_bracket[0]
    assert k_c - 2e-3 <= min(a, b) and max(a, b) <= k_c + 1e-3 and abs(a - b) <= 1e-3
    # every recorded state at the fixed L, each at its own k
    assert np.all(result.length == length)
    assert result.attrs["sweep_parameter"] == "k" and result.attrs["sweep_length"] == length
    assert trap_of(atoms).k == pytest.approx(0.1, abs=1e-12)
    assert [trap_of(f).k for f in result.frames] == pytest.approx(list(result.k), abs=0)


def test_spin_up_straightens_at_the_threshold():
    """The reverse way: a buckled chain straightens where k passes k_c (the supercritical pitchfork's
    buckled branch ends there), located to the transition bracket."""
    n, length = 5, 4.6
    atoms = make_system("soft", n, 0.1, length=length)
    result = quiet_sweep(atoms, vary="k", to=1.0, step=0.05, transition_tol=1e-4)
    k_c = buckling_k(n, length)
    assert result.structure[0] == "buckled" and result.structure[-1] == "straight"
    a, b = result.transition_k_bracket[-1]
    assert result.transition_to[-1] == "straight"
    assert k_c - 2e-3 <= min(a, b) and max(a, b) <= k_c + 1e-4 and abs(a - b) <= 1e-4


def test_trap_force_rate_is_the_finite_difference():
    """∂F/∂k (analytic) equals the central difference of the total forces in k (the trap's force is linear
    in k, so the difference is exact to round-off)."""
    atoms = make_system("mw", 6, 0.3, length=5.0, seed=3)
    atoms.positions[:, :2] += np.random.default_rng(1).normal(scale=0.05, size=(6, 2))
    trap, h = trap_of(atoms), 1e-3
    sides = []
    for k in (0.3 + h, 0.3 - h):
        trap.k = k
        sides.append(total_probe(atoms)(atoms.positions)[1].ravel())
    trap.k = 0.3
    assert np.abs(TRAP_STIFFNESS.force_rate(atoms) - (sides[0] - sides[1]) / (2 * h)).max() < 1e-10


def test_rows_and_columns_agree_soft():
    """Soft N = 5: the label at (L_i, k_j) from a compression at k_j equals the label from a spin-down at
    L_i (no coexistence here); the boundary a column locates at k_j, L_b, is where a row at L_b locates
    k_b = k_j (to the columns' 1e-6 D bracket times dk/dL)."""
    ks = [0.6, 0.4, 0.2]
    lengths = [4.8, 4.6, 4.4]
    columns = {}
    for k in ks:
        atoms = make_system("soft", 5, k, length=5.0)
        columns[k] = quiet_sweep(atoms, to=4.4, step=0.2, bifurcation_tol=1e-6)
    for length in lengths:
        atoms = make_system("soft", 5, 0.6, length=length)
        row = quiet_sweep(atoms, vary="k", to=0.2, step=0.2, bifurcation_tol=1e-7)
        for k in ks:
            column = columns[k]
            i = int(np.argmin(np.abs(column.length - length)))
            j = int(np.argmin(np.abs(row.k - k)))
            assert abs(column.length[i] - length) < 1e-9 and abs(row.k[j] - k) < 1e-9
            assert column.structure[i] == row.structure[j], (length, k)
    # the column's pitchfork at k = 0.4, and a row through it
    column = columns[0.4]
    assert list(column.bifurcation_kind) == ["pitchfork"]
    atoms = make_system("soft", 5, 0.6, length=float(column.bifurcation_length[0]))
    # a step that puts k = 0.4 inside a step, not on the grid (a zero of λ on a recorded state, within
    # eig_tol, is not bracketed)
    row = quiet_sweep(atoms, vary="k", to=0.2, step=0.07, bifurcation_tol=1e-8)
    at = float(column.bifurcation_length[0])
    assert abs(buckling_k(5, at) - 0.4) < 1e-5  # the column's own check: L_b(0.4) is the analytic one
    slope = abs(buckling_k(5, at + 1e-4) - buckling_k(5, at - 1e-4)) / 2e-4  # |dk_c/dL| there
    assert abs(row.bifurcation_k[0] - 0.4) < 1e-6 * slope + 1e-8


@pytest.fixture(scope="module")
def mw_spin():
    """MW N = 8 compressed at k/γ = 0.05 to L = 4.5 and spun up to 0.7 (transitions and bifurcations located)."""
    atoms = make_system("mw", 8, 0.05)
    quiet_sweep(atoms, to=4.5, step=0.05)
    start = atoms.positions.copy()
    result = quiet_sweep(atoms, vary="k", to=0.7, step=0.05, transition_tol=1e-3, bifurcation_tol=1e-6)
    return start, result


def test_mw_rows_and_columns_agree(mw_spin):
    """MW N = 8 at L = 4.5: a compression from straight at each k_j of the spin-up's grid ends in the label
    the spin-up records at k_j (shared grid points of a row and the columns), through the spin-up's
    changes of structure (twisted zipper → inhomogeneous → zipper)."""
    _, row = mw_spin
    assert len(set(row.structure)) >= 3
    for j in [*range(0, 11, 2), 11, 12, 13]:
        atoms = make_system("mw", 8, float(row.k[j]))
        column = quiet_sweep(atoms, to=4.5, step=0.05)
        assert abs(column.length[-1] - 4.5) < 1e-9
        assert column.structure[-1] == row.structure[j], row.k[j]


@pytest.mark.parametrize("n, length, k_to", [(8, 4.5, 0.7), (6, 3.6, 0.6)])
def test_mw_spin_is_round_off_free(n, length, k_to):
    """The start moved by 1e-10 D: the same labels, transitions and bifurcations (N = 8: transitions;
    N = 6 at L = 3.6: a fold)."""
    results = []
    for shift in (0.0, 1e-10):
        atoms = make_system("mw", n, 0.05)
        atoms.positions += shift * np.random.default_rng(7).standard_normal(atoms.positions.shape)
        quiet_sweep(atoms, to=length, step=0.05)
        results.append(quiet_sweep(atoms, vary="k", to=k_to, step=0.05, transition_tol=1e-3, bifurcation_tol=1e-6))
    result, again = results
    assert list(again.structure) == list(result.structure)
    assert list(again.transition_from) == list(result.transition_from)
    assert list(again.transition_to) == list(result.transition_to)
    assert np.abs(again.transition_k - result.transition_k).max(initial=0) <= 1e-3
    assert list(again.bifurcation_kind) == list(result.bifurcation_kind)
    assert np.abs(again.bifurcation_k - result.bifurcation_k).max(initial=0) <= 2e-6
    # something happens on the way: the comparison would be empty otherwise
    assert len(result.transition_k) + len(result.bifurcation_k) > 0


def test_spin_down_retraces_spin_up_labels_or_is_hysteresis(mw_spin):
    """Back down from the spin-up's last state: every state on the way is stable (the stability test
    passed), and where its label differs from the spin-up's at the same k the two states are distinct."""
    _, up = mw_spin
    atoms = make_system("mw", 8, 0.7)
    atoms.set_cell(np.diag([atoms.cell[0, 0], atoms.cell[1, 1], 4.5]))
    atoms.positions = up.positions[-1]
    down = quiet_sweep(atoms, vary="k", to=0.05, step=0.05)
    assert down.converged.all()
    there = {round(float(k), 9): s for s, k in enumerate(up.k)}
    for s, k in enumerate(down.k):
        u = there[round(float(k), 9)]
        if down.structure[s] != up.structure[u]:
            assert aligned_displacement(down.positions[s], up.positions[u], (1.5, 1.5)) > 1e-3


def test_bad_input_before_work(tmp_path):
    atoms = make_system("soft", 5, 0.5, length=4.6)
    with pytest.raises(ValueError, match="to .*trap ratio"):
        sweep(atoms, vary="k", to=0.0, step=0.1)
    with pytest.raises(ValueError, match="to .*trap ratio"):
        sweep(atoms, vary="k", to=-0.2, step=0.1)
    with pytest.raises(ValueError, match="step .*trap ratio"):
        sweep(atoms, vary="k", to=0.2, step=-0.1)
    with pytest.raises(ValueError, match="start .*trap ratio"):
        sweep(atoms, vary="k", to=0.2, step=0.1, start=0.0)
    with pytest.raises(ValueError, match="vary must be 'L'"):
        sweep(atoms, vary="x", to=0.2, step=0.1)
    with pytest.raises(ValueError, match="bifurcation_tol.*in k, at most step = 0.01"):
        sweep(atoms, vary="k", to=0.2, step=0.01, bifurcation_tol=0.1)
    with pytest.raises(ValueError, match="branches"):
        sweep(atoms, vary="k", to=0.2, step=0.1, bifurcation_tol=1e-6, branches={})
    bare = make_system("soft", 5, 0.5, length=4.6)
    bare.set_constraint()
    with pytest.raises(ValueError, match="RadialConfinement"):
        sweep(bare, vary="k", to=0.2, step=0.1)
    assert parameter_named("k") is TRAP_STIFFNESS
    assert trap_of(atoms).k == 0.5 and atoms.cell[2, 2] == 4.6  # nothing moved


def test_cli_vary_k(tmp_path, capsys):
    out = tmp_path / "spin.h5"
    code = main(["sweep", "--model", "soft", "--n", "5", "--vary", "k", "--from", "1.0", "--to", "0.2",
                 "--step", "0.05", "--length", "4.6", "--bifurcations", "--out", str(out), "--plot",
                 str(tmp_path / "spin.png"), "--no-progress"])
    assert code == 0
    text = capsys.readouterr().out
    assert "pitchfork" in text and "straight -> buckled" in text
    with h5py.File(out) as h5:
        assert h5.attrs["sweep_parameter"] == "k"
        assert h5.attrs["sweep_length"] == 4.6
        assert abs(h5["bifurcation_k"][0] - buckling_k(5, 4.6)) < 1e-6
        assert h5["bifurcation_k"].attrs["units"] == "k_b"
        assert np.all(h5["length"][()] == 4.6)
    assert (tmp_path / "spin.png").stat().st_size > 0
    from ase_bubbles.aseio import sweep_frames

    frames = sweep_frames(str(out))
    assert [f.info["k"] for f in frames] == pytest.approx(list(np.linspace(1.0, 0.2, 17)), abs=1e-12)
    for argv, message in ((["--length", "4.6", "--to", "0.2"], "first trap ratio"),
                          (["--from", "1", "--to", "0.2"], "needs --length"),
                          (["--from", "1", "--to", "0.2", "--length", "6"], "must not exceed N")):
        assert main(["sweep", "--model", "soft", "--n", "5", "--vary", "k", "--step", "0.1",
                     "--out", str(tmp_path / "x.h5"), *argv]) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "x.h5").exists()
    for argv, message in ((["--row-step", "0.1"], "need --rows"), (["--rows", "4.6:4.5:0.1"], "--rows"),
                          (["--rows", "6.0"], "rows"), (["--rows", "4.6", "--k", "0.2,0.3,0.5"], "evenly spaced")):
        args = ["diagram", "--model", "soft", "--n", "5", "--k", "0.2:0.4:0.1", "--to", "4.4", "--step", "0.1",
                "--out", str(tmp_path / "y.h5"), "--workers", "1", "--no-progress", *argv]
        if "--k" in argv:
            del args[5:7]
        assert main(args) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "y.h5").exists()


def test_soft_diagram_rows_and_columns(tmp_path):
    """A soft N = 5 diagram with columns (compressions at k_j) and rows (spin-downs at L_i): the same label
    at each of the 15 shared grid points; the columns' pitchforks L_b(k_j) and the rows' k_b(L_i) lie on the
    one analytic buckling curve (k_c(L_b) = k_j, k_b = k_c(L_i)), so the boundary located in either
    direction is the same curve; the rows are stored, read back, and kept by a resume that adds one."""
    from concurrent.futures import ThreadPoolExecutor

    from ase_bubbles.protocol.diagram import diagram, read_diagram, shared_labels

    out = tmp_path / "d.h5"
    common = dict(to=4.4, step=0.1, start=5.0, out=str(out), bifurcation_tol=1e-7, transition_tol=1e-3,
                  row_spin="down")
    ks = [0.2, 0.3, 0.4, 0.5, 0.6]
    with ThreadPoolExecutor(1) as pool:
        result = diagram("soft", 5, ks, rows=[4.8, 4.6, 4.5], executor=pool, **common)
    shared = shared_labels(result)
    assert len(shared) == 15
    assert [(L, k) for L, k, a, b in shared if a != b] == []
    assert {b for *_, b in shared} == {"straight", "buckled"}
    for column in result.columns:
        for length in column.data["bifurcation_length"]:
            assert abs(buckling_k(5, length) - column.k) < 1e-5
    located = 0
    for row in result.rows:
        assert row.data["k"][0] == 0.6 and row.data["k"][-1] == pytest.approx(0.2, abs=1e-12)
        assert np.all(row.data["length"] == row.length)
        for k_b in row.data["bifurcation_k"]:
            assert abs(k_b - buckling_k(5, row.length)) < 1e-6
            located += 1
    assert located == 2  # L = 4.6 and 4.5 (k_c(4.8) < 0.2)
    stored = read_diagram(str(out))
    assert [r.length for r in stored.rows] == [4.5, 4.6, 4.8]
    assert stored.attrs["row_spin"] == "down" and stored.attrs["row_step"] == 0.1
    assert list(stored.rows[1].data["structure"]) == list(result.rows[1].data["structure"])
    with h5py.File(out) as h5:
        assert h5["rows/L=4.6/bifurcation_k"].attrs["units"] == "k_b"
    with ThreadPoolExecutor(1) as pool:
        again = diagram("soft", 5, ks, rows=[4.8, 4.6, 4.5, 4.7], executor=pool, **common)
    assert [r.length for r in again.rows] == [4.5, 4.6, 4.7, 4.8]
    from ase_bubbles.plotting import STRUCTURE_COLOURS, diagram_figure

    dots = [c for c in diagram_figure(again).axes[0].collections if c.get_gid() == "row"]
    assert len(dots) == 4  # one per row, a dot per step in its label's colour
    from matplotlib.colors import to_rgba

    row = again.rows[1]
    assert [tuple(c) for c in dots[1].get_facecolors()] == [to_rgba(STRUCTURE_COLOURS[str(s)])
                                                              for s in row.data["structure"]]
    assert again.rows[1].data["bifurcation_k"] == pytest.approx(result.rows[1].data["bifurcation_k"], abs=0)
    with pytest.raises(ValueError, match="row_step"):
        diagram("soft", 5, ks, rows=[4.8], row_step=0.03, out=str(tmp_path / "e.h5"), to=4.4, step=0.1,
                start=5.0, transition_tol=0.05)
    with pytest.raises(ValueError, match="rows"):
        diagram("soft", 5, ks, rows=[5.5], to=4.4, step=0.1, start=5.0)
    with pytest.raises(ValueError, match="evenly spaced"):
        diagram("soft", 5, [0.2, 0.3, 0.5], rows=[4.6], to=4.4, step=0.1, start=5.0)
    assert not (tmp_path / "e.h5").exists()


def test_mw_diagram_rows_and_columns():
    """A small MW N = 8 diagram (k/γ 0.55–0.65, L 8 → 4.5) with a row spun up at L = 4.5: the same label
    wherever the row and a column share a grid point, across two changes of structure."""
    from concurrent.futures import ThreadPoolExecutor

    from ase_bubbles.protocol.diagram import diagram, shared_labels

    with ThreadPoolExecutor(1) as pool:
        result = diagram("mw", 8, [0.55, 0.6, 0.65], to=4.5, step=0.1, rows=[4.5], transition_tol=1e-3,
                         executor=pool)
    assert not result.failed and not result.failed_rows
    shared = shared_labels(result)
    assert len(shared) == 3
    assert len({b for *_, b in shared}) == 3  # the row crosses two changes of structure
    assert [(L, k, a, b) for L, k, a, b in shared if a != b] == []


def test_adaptive_spin_down_refines_at_the_threshold():
    """Adaptive steps in k (min_step): the step that crosses k_c is undone and halved down to min_step, so
    the recorded grid brackets the analytic threshold within min_step; labels as for fixed steps."""
    atoms = make_system("soft", 5, 1.0, length=4.6)
    result = quiet_sweep(atoms, vary="k", to=0.1, step=0.2, min_step=0.01)
    k_c = buckling_k(5, 4.6)
    k = np.asarray(result.k)
    assert np.all(np.diff(k) < 0) and k[0] == 1.0 and k[-1] == pytest.approx(0.1, abs=1e-12)
    assert np.all(result.length == 4.6)
    change = int(np.flatnonzero(result.structure != result.structure[0])[0])
    assert result.structure[0] == "straight" and result.structure[change] == "buckled"
    assert k[change - 1] - k[change] <= 0.01 + 1e-12  # halved down to min_step where the label changes
    assert k[change] - 2e-3 <= k_c <= k[change - 1] + 1e-12
