"""Compression sweeps: buckling where the theory puts it, recording, failure handling."""

import glob
import json
import os
import subprocess
import sys
import textwrap
from importlib import resources

import h5py
import numpy as np
import pytest

from ase_bubbles.calculators import SoftSpheres
from ase_bubbles.storage import DATASETS, read_sweep
from ase_bubbles.protocol.sweep import SweepError, sweep, sweep_lengths
from ase_bubbles.system import make_system


def soft_buckling_length(n, k, k_b=1.0, k_w=1.0):
    """docs/theory.md: Soft spheres: L_c = N − F_c[(N−1)/k_b + 2/k_w], F_c = k/(λ_max + k/k_b)."""
    lam = 2 + 2 * np.cos(np.pi / n)
    force = k / (lam + k / k_b)
    return n - force * ((n - 1) / k_b + 2 / k_w)


@pytest.mark.parametrize("k", [0.1, 0.4])
@pytest.mark.parametrize("perturbation", [0.0, 1e-6])
def test_buckling_within_two_steps_of_analytic(k, perturbation):
    n, step = 10, 0.01
    l_c = soft_buckling_length(n, k)
    atoms = make_system("soft", n, k, perturbation=perturbation)
    result = sweep(atoms, to=l_c - 0.05, step=step, optimizer="lbfgs")
    assert result.converged.all()
    buckled = result.max_radial > 1e-4
    first = result.length[np.argmax(buckled)]
    assert buckled.any() and not buckled[0]
    assert abs(first - l_c) <= 2 * step + 1e-9, (first, l_c)
    # beyond onset the straight chain is a saddle: negative curvature was detected and left
    assert (result.lowest_eigenvalue[buckled] > -1e-4).all()


def test_symmetric_chain_without_stability_check_stays_on_the_saddle():
    """The hard case the stability check exists for: an exactly straight chain never buckles."""
    n, k = 10, 0.4
    atoms = make_system("soft", n, k, perturbation=0.0)
    result = sweep(atoms, to=soft_buckling_length(n, k) - 0.2, step=0.05, optimizer="lbfgs", stability=False)
    assert result.max_radial.max() < 1e-12


def test_sweep_files_schema_and_trajectory_round_trip(tmp_path):
    h5, traj = str(tmp_path / "run.h5"), str(tmp_path / "run.traj")
    atoms = make_system("soft", 6, 0.3, perturbation=1e-3, seed=3)
    result = sweep(atoms, to=4.5, step=0.25, optimizer="bfgs", h5=h5, traj=traj)
    data, attrs = read_sweep(h5)
    steps = len(sweep_lengths(6.0, 4.5, 0.25))
    assert set(DATASETS) <= set(data)
    assert data["positions"].shape == (steps, 6, 3) and data["cap_force"].shape == (steps, 2)
    assert data["contacts"].shape == (steps, 6) and data["contacts"].dtype.kind == "i"
    assert data["converged"].dtype == bool and data["converged"].all()
    assert attrs["model"] == "soft" and attrs["n"] == 6 and attrs["k"] == pytest.approx(0.3)
    assert attrs["complete"] and attrs["units_length"].startswith("D")
    assert attrs["param_k_b"] == 1.0 and attrs["param_law"] == "hooke"
    np.testing.assert_allclose(data["length"], result.length)
    # compression increases the cap force (monotone for a soft chain far from transitions at start)
    assert data["cap_force"][1, 0] > data["cap_force"][0, 0]

    def frames_read(hide_package):
        script = textwrap.dedent(f"""
            import json, sys, warnings
            if {hide_package!r}:
                sys.modules["ase_bubbles"] = None   # as if not installed (ASE warns that its plugin fails)
                warnings.simplefilter("ignore")
            from ase.io import read
            frames = read({traj!r}, ":")
            out = [dict(L=f.info["L"], converged=f.info["converged"], e=f.get_potential_energy(),
                        fz=f.get_forces()[:, 2].tolist(), z=f.positions[:, 2].tolist(), k=f.info["k"],
                        cell=f.cell[2, 2], cons=[type(c).__name__ for c in f.constraints]) for f in frames]
            print(json.dumps(out))
        """)
        proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True,
                              cwd=str(tmp_path), env={**os.environ, "PYTHONPATH": ""})
        return json.loads(proc.stdout)

    # a fresh interpreter that imports only ASE: the package's entry point rebuilds the trap
    frames = frames_read(hide_package=False)
    assert len(frames) == steps
    for s, f in enumerate(frames):
        assert f["L"] == pytest.approx(data["length"][s]) == pytest.approx(f["cell"])
        assert f["e"] == pytest.approx(data["energy"][s], rel=1e-12)   # calculator + trap again
        np.testing.assert_allclose(f["z"], data["positions"][s, :, 2])
        # the total forces again: relaxed, so below the tolerance
        assert np.abs(f["fz"]).max() <= data["fmax"][s] + 1e-15
        assert f["cons"] == ["RadialConfinement"] and f["converged"]
    # without the package the file opens all the same, the trap a no-op stand-in and in info
    for s, f in enumerate(frames_read(hide_package=True)):
        assert f["cons"] == ["FixAtoms"] and f["k"] == pytest.approx(0.3)
        np.testing.assert_allclose(f["z"], data["positions"][s, :, 2])


def test_gui_config_draws_true_size():
    path = str(resources.files("ase_bubbles") / "data" / "gui.ini")
    script = textwrap.dedent(f"""
        from pathlib import Path
        from ase.config import Config
        from ase.gui.images import Images
        from ase import Atoms
        images = Images(config=Config.read(Path({path!r})))
        images.initialize([Atoms("X2", positions=[[0, 0, 0], [0, 0, 1]])])
        print(images.covalent_radii[0] * images.atom_scale)
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert float(out.stdout) == pytest.approx(0.5)


class FailingSoftSpheres(SoftSpheres):
    """Soft spheres that raise after a number of force calls (a simulated crash)."""

    def __init__(self, fail_after, **kwargs):
        super().__init__(**kwargs)
        self.fail_after = fail_after
        self.count = 0

    def compute(self, positions, length, details=True):
        self.count += 1
        if self.count > self.fail_after:
            raise KeyboardInterrupt("simulated interrupt")
        return super().compute(positions, length, details)


def test_interrupted_sweep_leaves_valid_partial_files(tmp_path):
    h5, traj = str(tmp_path / "run.h5"), str(tmp_path / "run.traj")
    atoms = make_system("soft", 6, 0.3)
    atoms.calc = FailingSoftSpheres(fail_after=400)
    with pytest.raises(KeyboardInterrupt):
        sweep(atoms, to=3.0, step=0.05, optimizer="bfgs", h5=h5, traj=traj)
    data, attrs = read_sweep(h5)
    assert attrs["complete"] is False or attrs["complete"] == np.False_
    assert 0 < len(data["length"]) < len(sweep_lengths(6, 3, 0.05))
    from ase.io import read

    assert len(read(traj, ":")) == len(data["length"])
    assert not glob.glob(str(tmp_path / ".*tmp"))


def test_unconverged_steps_are_flagged_or_raise(tmp_path):
    # FIRE (fallback BFGS): two steps cannot reach 1e-9 (Newton can, on the piecewise-linear Hooke forces,
    # from the side of the soft mode the branch rule tries)
    atoms = make_system("soft", 6, 0.3, perturbation=1e-3)
    with pytest.warns(RuntimeWarning, match="did not converge"):
        result = sweep(atoms, to=5.0, step=0.5, max_steps=2, refine=1, fmax=1e-9, optimizer="fire")
    assert not result.converged[1:].any()
    assert (result.fmax[1:] > 1e-9).all()

    h5 = str(tmp_path / "fail.h5")
    atoms = make_system("soft", 6, 0.3, perturbation=1e-3)
    with pytest.raises(SweepError, match="did not converge"):
        sweep(atoms, to=5.0, step=0.5, max_steps=2, refine=0, fmax=1e-9, on_failure="raise", h5=h5,
              optimizer="fire")
    with h5py.File(h5) as f:
        assert not f.attrs["complete"]


def test_expansion_sweep_releases_the_chain():
    atoms = make_system("soft", 5, 0.3, length=4.5, perturbation=1e-4)
    result = sweep(atoms, to=5.0, step=0.1, optimizer="lbfgs")
    assert np.all(np.diff(result.length) > 0)
    # released: the caps carry no more than the force tolerance (fmax = 1e-6)
    assert result.cap_force[-1].max() < 1e-6 < result.cap_force[0].min()


@pytest.mark.parametrize("kwargs, match", [
    ({"to": 11.0}, r"to \(final cap separation in D\) must lie in \(0, 10\]"),
    ({"to": -1.0}, r"to \(final"),
    ({"to": 5.0, "start": 10.5}, r"start must lie in \(0, 10\]"),
    ({"to": 5.0, "step": 0.0}, "step"),
    ({"to": 5.0, "step": float("nan")}, "step"),
    ({"to": 5.0, "optimizer": "sgd"}, "optimizer"),
    ({"to": 5.0, "fmax": -1}, "fmax"),
    ({"to": 5.0, "step": 1e-12}, "number of steps"),
    ({"to": 5.0, "traj": "SAME"}, "h5 and traj name the same file"),
])
def test_sweep_bad_input_before_any_work(kwargs, match, tmp_path):
    atoms = make_system("soft", 10, 0.4)
    calls = []
    atoms.calc.compute = lambda *a: calls.append(1)
    h5 = tmp_path / "x.h5"
    if kwargs.get("traj") == "SAME":
        kwargs["traj"] = str(h5)
    with pytest.raises(ValueError, match=match):
        sweep(atoms, **{"step": 0.1, "h5": str(h5), **kwargs})
    assert not calls and not h5.exists()


def test_make_system_bad_input():
    with pytest.raises(ValueError, match="model"):
        make_system("lj", 10, 0.4)
    with pytest.raises(ValueError, match="k"):
        make_system("soft", 10, -0.4)
    with pytest.raises(ValueError, match="n"):
        make_system("soft", 0, 0.4)
    atoms = make_system("soft", 4, 0.4)
    atoms.positions[2, 2] = np.nan
    with pytest.raises(ValueError, match="finite"):
        sweep(atoms, to=3.5, step=0.1)


def test_lowest_mode_leaves_out_the_rotation_about_the_axis():
    """A relaxed buckled chain is a true minimum: its lowest eigenvalue, rotation excluded, is > 0.

    The same state has an exact zero mode (rigid rotation about the axis) that would otherwise be
    the lowest eigenvalue; the straight chain past threshold is a saddle (negative eigenvalue).
    """
    from ase_bubbles.protocol.stability import hessian, lowest_mode

    n, k = 10, 0.4
    atoms = make_system("soft", n, k, perturbation=0.0)
    sweep(atoms, to=soft_buckling_length(n, k) - 0.1, step=0.05, optimizer="lbfgs")
    value, mode = lowest_mode(atoms)
    full = np.linalg.eigvalsh(hessian(atoms))
    # the zero mode (exact at equilibrium; relaxed to fmax here) is gone, the rest is positive
    assert abs(full[0]) < 1e-5 and value > 1e-4
    offset = atoms.positions[:, :2] - atoms.cell.array.diagonal()[:2] / 2
    rotation = np.column_stack([-offset[:, 1], offset[:, 0], np.zeros(n)])
    assert abs(np.vdot(mode, rotation)) < 1e-10
    straight = make_system("soft", n, k, length=soft_buckling_length(n, k) - 0.1, perturbation=0.0)
    straight.positions[:, 2] = (np.arange(n) + 0.5) * straight.cell[2, 2] / n
    assert lowest_mode(straight)[0] < -1e-3


class FailingBelow(SoftSpheres):
    """Soft spheres whose calculation fails below a cap separation (a model that gives up)."""

    def compute(self, positions, length, details=True):
        from ase.calculators.calculator import CalculationFailed

        if length < 5.45:
            raise CalculationFailed("model refuses this geometry")
        return super().compute(positions, length, details)


def test_unevaluable_step_stops_with_sweep_error_and_keeps_the_file(tmp_path):
    h5 = str(tmp_path / "f.h5")
    atoms = make_system("soft", 6, 0.3)
    atoms.calc = FailingBelow()
    with pytest.raises(SweepError, match="no valid state"):
        sweep(atoms, to=5.0, step=0.1, h5=h5, refine=1)
    data, attrs = read_sweep(h5)
    assert not attrs["complete"] and data["length"].min() >= 5.45 and len(data["length"]) == 6


def test_a_stability_test_that_does_not_converge_says_so(monkeypatch):
    """ARPACK without convergence (large systems): the step is flagged, with the reason, never recorded as fine."""
    from scipy.sparse.linalg import ArpackNoConvergence

    import ase_bubbles.protocol.stability as stability

    def no_convergence(*args, **kwargs):
        raise ArpackNoConvergence("ARPACK error -1: No convergence", np.zeros(0), np.zeros((0, 0)))

    monkeypatch.setattr(stability, "DENSE_MAX", 3)  # 4 soft spheres (12 coordinates) take the ARPACK path
    monkeypatch.setattr(stability, "DENSE_FALLBACK_MAX", 3)  # ... and have no dense fallback
    monkeypatch.setattr(stability, "eigs", no_convergence)
    monkeypatch.setattr(stability, "eigsh", no_convergence)
    atoms = make_system("soft", 4, 0.4)
    with pytest.raises(stability.StabilityTestFailed, match="ARPACK"):
        stability.lowest_mode(atoms)
    with pytest.warns(RuntimeWarning, match="ARPACK"):
        result = sweep(atoms, to=3.9, step=0.05, optimizer="fire")
    assert not result.converged.any()


@pytest.mark.parametrize("model", ["soft", "mw"])
def test_stability_ignores_glued_coordinates_and_keeps_the_broken_rotation(model):
    """A bubble glued off the axis: its coordinates cannot move and the rotation is no longer free.

    The lowest eigenvalue must be that of the Jacobian of the total forces on the free coordinates
    (central differences here), rotation included — not a zero from the glued rows, nor a
    projected-out rotation of the free bubbles.
    """
    from ase.optimize import FIRE

    from ase_bubbles.pins import GluedBubbles
    from ase_bubbles.protocol.stability import free_basis, hessian, lowest_mode

    atoms = make_system(model, 6, 0.4, length=5.8, perturbation=1e-2, seed=2)
    glued = atoms.positions[:1] + [0.1, 0.0, 0.0]
    atoms.set_constraint([*atoms.constraints, GluedBubbles([0], glued, length=5.8)])
    atoms.positions[0] = glued[0]
    FIRE(atoms, logfile=None, dt=0.1, maxstep=0.05).run(fmax=1e-9, steps=20000)
    basis = free_basis(atoms, hessian(atoms))
    assert basis.shape == (18, 15)  # three glued coordinates out, the rotation kept (symmetry broken)
    x0, free, h = atoms.positions.copy(), np.arange(3, 18), 1e-6
    jac = np.empty((15, 15))
    for col, a in enumerate(free):
        out = []
        for sign in (1, -1):
            atoms.positions = x0
            atoms.positions.flat[a] += sign * h
            out.append(atoms.get_forces().ravel()[free])
        jac[:, col] = -(out[0] - out[1]) / (2 * h)
    atoms.positions = x0
    expected = np.linalg.eigvals(jac).real.min()
    assert expected > 1e-4  # a true minimum: the free rotation costs energy against the glue
    assert lowest_mode(atoms)[0] == pytest.approx(expected, rel=1e-3, abs=1e-6)


@pytest.mark.parametrize("kwargs, match", [
    ({"fmax": 0.0}, "fmax"), ({"fmax": -1e-6}, "fmax"), ({"fmax": float("nan")}, "fmax"),
    ({"fmax": float("inf")}, "fmax"), ({"max_steps": 0}, "max_steps"), ({"max_steps": -5}, "max_steps"),
    ({"max_steps": 2.5}, "max_steps"),
])
def test_relax_settings_checked_before_any_work(kwargs, match):
    from ase_bubbles.protocol.relaxation import relax

    atoms = make_system("soft", 4, 0.4, length=3.5)
    calls = []
    atoms.calc.compute = lambda *a: calls.append(1)
    with pytest.raises(ValueError, match=match):
        relax(atoms, **kwargs)
    assert not calls


@pytest.mark.parametrize("model, wrong, right", [("soft", "kb", "k_b"), ("mw", "gama", "gamma"),
                                                 ("soft", "Law", "law")])
def test_misspelt_calculator_parameters_refused(model, wrong, right):
    from ase_bubbles.calculators import MODELS

    with pytest.raises(ValueError, match=f"unknown parameter '{wrong}'.*{right}"):
        make_system(model, 4, 0.4, **{wrong: 2})
    with pytest.raises(ValueError, match=f"unknown parameter '{wrong}'"):
        MODELS[model](**{wrong: 2})
    calc = MODELS[model]()
    with pytest.raises(ValueError, match=f"unknown parameter '{wrong}'"):
        calc.set(**{wrong: 2})
    assert wrong not in calc.parameters


def test_an_optimiser_step_to_non_finite_positions_is_rejected():
    """Free fall (constant forces, no curvature) makes BFGS divide by zero; relax() rejects that step."""
    from ase_bubbles.gravity import Gravity
    from ase_bubbles.protocol.relaxation import relax

    atoms = make_system("soft", 3, 0.0, length=6.0)  # gaps: no contact, no trap
    atoms.positions[:, 2] = [1.0, 2.5, 4.0]
    atoms.set_constraint(Gravity(0.02))
    start = atoms.positions.copy()
    result = relax(atoms, 1e-6, "bfgs", 100)
    assert not result.converged and "broke down" in result.reason
    assert np.isfinite(atoms.positions).all() and np.isfinite(result.fmax)
    assert atoms.positions[:, 2].max() <= start[:, 2].max()  # the last finite state, not the start or NaN
    result = relax(atoms, 1e-6, "fire", 20000)  # the fallback then settles the column from there
    assert result.converged
    np.testing.assert_allclose(atoms.calc.results["cap_forces"], [3 * 0.02, 0.0], rtol=1e-4)


def test_until_ends_the_sweep_at_the_first_step_it_accepts():
    """A sweep with ``until`` is the full sweep cut after the first recorded step for which it is True
    (here: the first buckled step of a soft N = 6 chain), and says where it stopped."""
    full = sweep(make_system("soft", 6, 0.4, length=6.0), to=4.5, step=0.1)
    first = list(full.data["structure"]).index("buckled")
    cut = sweep(make_system("soft", 6, 0.4, length=6.0), to=4.5, step=0.1,
                until=lambda rows: rows["structure"][-1] == "buckled")
    assert len(cut.data["length"]) == first + 1
    assert cut.attrs["stopped_at"] == pytest.approx(full.data["length"][first])
    np.testing.assert_array_equal(cut.data["positions"], full.data["positions"][: first + 1])
    assert "stopped_at" not in full.attrs


def test_frames_are_built_when_first_read_and_hold_the_recorded_state(monkeypatch, tmp_path):
    """A sweep that writes no trajectory builds no frame (a diagram column never reads them); read later,
    after the sweep's atoms have moved on, each frame is the state recorded — positions, the totals ASE
    gives (trap included), the step's info — built once; a trajectory file builds and holds them all."""
    import pickle

    from ase.io import read

    from ase_bubbles.protocol.sweep import DeferredFrame
    from ase_bubbles.protocol.relaxation import max_force

    built = []
    build = DeferredFrame.build
    monkeypatch.setattr(DeferredFrame, "build", lambda self: built.append(1) or build(self))
    atoms = make_system("soft", 5, 0.4, length=5.0)
    result = sweep(atoms, to=4.4, step=0.1, fmax=1e-6)
    assert built == [] and len(result.frames) == len(result.length) == 7
    atoms.positions += 0.3
    atoms.set_constraint()
    last = result.frames[-1]
    assert len(built) == 1 and result.frames[-1] is last and len(result.frames[1:3]) == 2 and len(built) == 3
    np.testing.assert_array_equal(last.positions, result.positions[-1])
    assert last.get_potential_energy() == pytest.approx(result.energy[-1], rel=1e-12)  # the trap via its constraint
    assert max_force(last) < 1e-6  # total forces of a relaxed state
    assert last.info["L"] == result.length[-1] and last.info["structure"] == result.structure[-1]
    assert [frame.info["L"] for frame in result.frames] == list(result.length) and len(built) == 7
    assert pickle.loads(pickle.dumps(result)).frames[0].info["L"] == result.length[0]

    built.clear()
    path = tmp_path / "run.traj"
    written = sweep(make_system("soft", 5, 0.4, length=5.0), to=4.4, step=0.1, fmax=1e-6, traj=str(path))
    assert len(built) == 7
    back = read(path, ":")
    assert [frame.info["L"] for frame in back] == list(written.length)
    np.testing.assert_array_equal(back[-1].positions, written.positions[-1])


def test_an_hdf5_output_named_as_another_format_is_refused_before_any_work(tmp_path):
    from ase_bubbles import make_system, sweep

    with pytest.raises(ValueError, match=r"h5 '.*x.png' would be an HDF5 file named as a .png file"):
        sweep(make_system("soft", 3, 0.4), to=2.9, step=0.05, h5=str(tmp_path / "x.png"), progress=False)
    assert not (tmp_path / "x.png").exists()


def test_an_existing_output_is_refused_in_the_callers_words(tmp_path):
    """Python callers are told overwrite=True, the command line --overwrite (test_cli), not both mixed."""
    from ase_bubbles.validation import check_outputs

    (tmp_path / "r.h5").write_bytes(b"")
    with pytest.raises(ValueError, match=r"h5 '.*r.h5' exists: choose another file or pass overwrite=True "
                                         r"\(on the command line: --overwrite\) to replace it"):
        sweep(make_system("soft", 3, 0.4), to=2.9, step=0.05, h5=str(tmp_path / "r.h5"), progress=False)
    with pytest.raises(ValueError, match=r"^--out '.*r.h5' exists: choose another file or pass --overwrite to "
                                         r"replace it$"):
        check_outputs({"--out": str(tmp_path / "r.h5")})
