"""Sweep files as ASE frames (the 'ase-bubbles' read format), and what ase gui is given to draw them."""

import ast
import configparser

import ase.io
import h5py
import numpy as np
import pytest

from ase_bubbles import make_chain, make_system, sweep
from ase_bubbles.aseio import gui_command, sweep_frames
from ase_bubbles.storage import read_sweep
from ase_bubbles.trap import trap_of


@pytest.fixture(scope="module")
def soft_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("aseio")
    atoms = make_system("soft", 5, 0.3, perturbation=0.01, seed=3)
    sweep(atoms, to=4.0, step=0.2, h5=str(folder / "r.h5"), traj=str(folder / "r.traj"), progress=False,
          transition_tol=None)
    return folder


def test_ase_reads_a_sweep_file_as_frames_with_the_trap(soft_run):
    data, attrs = read_sweep(soft_run / "r.h5")
    frames = ase.io.read(str(soft_run / "r.h5"), ":")        # found by extension through the entry point
    assert len(frames) == len(data["length"])
    for s, atoms in enumerate(frames):
        np.testing.assert_array_equal(atoms.positions, data["positions"][s])
        assert atoms.cell[2, 2] == data["length"][s] == atoms.info["L"]
        assert atoms.info["structure"] == data["structure"][s]
        trap = trap_of(atoms)
        assert trap.k == attrs["k"] and trap.axis.tolist() == list(attrs["axis"])
        # the single-point energy plus the trap's is the stored total
        assert atoms.get_potential_energy() == pytest.approx(data["energy"][s], rel=1e-12, abs=1e-15)
    # and the same states as the sweep's own trajectory
    traj = ase.io.read(str(soft_run / "r.traj"), ":")
    for a, b in zip(frames, traj):
        np.testing.assert_allclose(a.positions, b.positions)
        assert a.get_potential_energy() == pytest.approx(b.get_potential_energy(), rel=1e-12, abs=1e-15)
    last = ase.io.read(str(soft_run / "r.h5"), -1)
    np.testing.assert_array_equal(last.positions, data["positions"][-1])
    assert len(ase.io.read(str(soft_run / "r.h5") + "@1:3")) == 2


def test_a_file_that_is_no_sweep_is_named(tmp_path):
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("columns", data=np.arange(3))
    with pytest.raises(ValueError, match="other.h5 is an HDF5 file but not an ase_bubbles sweep or diagram "
                                         r"\(no 'kind' attribute; it holds: columns\)"):
        sweep_frames(str(path))


def test_gui_draws_each_size_as_its_own_element(tmp_path):
    """Polydisperse spheres: one element per diameter, each with radius d/2 in the config."""
    diameters = np.array([1.0, 1.2, 1.0, 0.8])
    atoms = make_chain(4, diameters=diameters)
    path = tmp_path / "poly.extxyz"                           # extxyz keeps arrays['diameters']
    ase.io.write(str(path), atoms)
    command = gui_command(str(path), str(tmp_path))
    parser = configparser.ConfigParser()
    parser.read(command[command.index("--configfile") + 1])
    radii = ast.literal_eval(parser["gui"]["covalent_radii"])
    assert float(parser["gui"]["radii_scale"]) == 1.0
    copy = ase.io.read(command[-1])
    drawn = np.array([radii[symbol] for symbol in copy.get_chemical_symbols()])
    np.testing.assert_allclose(drawn, diameters / 2)          # every bubble at its true size
    assert len(set(copy.get_chemical_symbols())) == 3
    np.testing.assert_allclose(copy.positions, atoms.positions)


@pytest.mark.parametrize("name", ["r.h5", "r.traj"])
def test_ase_gui_accepts_the_command_in_terminal_mode(soft_run, name, tmp_path):
    """The command `ase-bubbles view` runs, with ase gui's terminal mode (-t, no window): its
    options, config and the file are accepted, and it reads the energies the sweep stored."""
    import os
    import subprocess

    command = gui_command(str(soft_run / name), str(tmp_path)) + ["-t", "-g", "i,e"]
    proc = subprocess.run(command, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": ""})
    assert proc.returncode == 0, proc.stderr
    energies = [float(line.split()[1]) for line in proc.stdout.strip().splitlines()]
    np.testing.assert_allclose(energies, read_sweep(soft_run / "r.h5")[0]["energy"], rtol=1e-9, atol=1e-15)


def test_mw_sweep_frames_rebuild_their_calculator(tmp_path):
    """HDF5 attributes come back as plain values: the frames' parameters rebuild the calculator,
    which gives the stored total energy again (with the trap) and writes to extxyz."""
    import json

    from ase.calculators.calculator import get_calculator_class

    from ase_bubbles.aseio import write_extxyz

    atoms = make_system("mw", 3, 0.4, forces="gradient")
    sweep(atoms, to=2.85, step=0.05, h5=str(tmp_path / "m.h5"), progress=False, transition_tol=None)
    data, _ = read_sweep(tmp_path / "m.h5")
    frames = sweep_frames(str(tmp_path / "m.h5"))
    for s, frame in enumerate(frames):
        params = json.loads(frame.info["parameters"])
        assert params["forces"] == "gradient" and isinstance(params["max_iter"], int)
        frame.calc = get_calculator_class("morse_witten")(**params)
        assert frame.get_potential_energy() == pytest.approx(data["energy"][s], rel=1e-9, abs=1e-14)
    write_extxyz(str(tmp_path / "m.extxyz"), sweep_frames(str(tmp_path / "m.h5")))
    assert len(ase.io.read(str(tmp_path / "m.extxyz"), ":")) == len(frames)


def test_both_extxyz_routes_store_the_calculators_energy_and_restore_the_total(soft_run, tmp_path):
    """`ase-bubbles export` and `ase.io.write` of the sweep's trajectory write the same extxyz: the
    calculator's energy (the stored total minus ½ k Σ r⊥², computed here by hand), the trap's
    record; `restore` then gives the sweep file's total again.  Empty texts (the notation of an
    unnamed structure) are left out, so that ASE's reader does not take the next key as their text."""
    from ase_bubbles.aseio import restore, write_extxyz

    data, attrs = read_sweep(soft_run / "r.h5")
    write_extxyz(str(tmp_path / "export.extxyz"), sweep_frames(str(soft_run / "r.h5")))
    ase.io.write(str(tmp_path / "written.extxyz"), ase.io.read(str(soft_run / "r.traj"), ":"))
    assert "" in set(data["notation"])                           # a step with no notation is among them
    for route in ("export", "written"):
        frames = ase.io.read(str(tmp_path / f"{route}.extxyz"), ":")
        assert len(frames) == len(data["length"])
        for s, frame in enumerate(frames):
            offsets = data["positions"][s][:, :2] - np.asarray(attrs["axis"])
            trap_energy = 0.5 * attrs["k"] * float(np.sum(offsets ** 2))
            assert frame.calc.results["energy"] == pytest.approx(data["energy"][s] - trap_energy, rel=1e-7,
                                                                 abs=1e-12), (route, s)
            assert frame.info["converged"] is True and frame.info["structure"] == data["structure"][s]
            assert frame.info.get("notation", "") == data["notation"][s], (route, s)
            restore(frame)
            assert frame.get_potential_energy() == pytest.approx(data["energy"][s], rel=1e-7, abs=1e-12), (route, s)


def test_ase_db_lists_the_trap_rows_with_a_true_fmax_or_none(soft_run, tmp_path):
    """`ase db` reads only the columns it shows: without the positions the trap's force is not known,
    and the row says nan (not the trap about bubbles all at the origin); a full row gives the relaxed
    state's fmax, and a query uses the value stored when the row was written."""
    import os
    import shutil
    import subprocess
    import sys

    import ase.db

    data, _ = read_sweep(soft_run / "r.h5")
    path = tmp_path / "rt.db"
    with ase.db.connect(str(path)) as db:
        for frame in ase.io.read(str(soft_run / "r.traj"), ":"):
            db.write(frame, L=frame.info["L"])
    with ase.db.connect(str(path)) as db:
        fmax = [db.get(id=i + 1).fmax for i in range(len(data["length"]))]
    np.testing.assert_allclose(fmax, data["fmax"], rtol=1e-6, atol=1e-12)   # the sweep's own residuals
    assert max(fmax) < 1e-6
    ase_cli = shutil.which("ase", path=os.path.dirname(sys.executable))
    if ase_cli is None:
        pytest.skip("no ase command beside this interpreter")
    for columns in ([], ["-c", "id,energy,fmax,L"]):
        proc = subprocess.run([ase_cli, "db", str(path), "--limit", "0", *columns], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        header, *rows = [line.split("|") for line in proc.stdout.splitlines() if "|" in line]
        column = [cell.strip() for cell in header].index("fmax")
        assert len(rows) == len(fmax) and {row[column].strip() for row in rows} == {"nan"}, proc.stdout
    proc = subprocess.run([ase_cli, "db", str(path), "fmax<1e-6", "--count"], capture_output=True, text=True)
    assert proc.stdout.split()[0] == str(len(fmax)), proc.stdout + proc.stderr


def test_a_polydisperse_trajectory_frame_gives_the_calculator_its_diameters(tmp_path):
    """.traj keeps no per-atom array of a package but keeps info: the diameters' record rides there,
    the calculator reads it, `restore` makes it the per-atom array again."""
    from ase_bubbles.aseio import restore
    from ase_bubbles.calculators import SoftSpheres

    atoms = make_system("soft", 4, 0.3, length=3.5, perturbation=0.05, diameters=[1.0, 1.3, 0.8, 1.1])
    energy = atoms.get_potential_energy()
    ase.io.write(str(tmp_path / "p.traj"), atoms)
    back = ase.io.read(str(tmp_path / "p.traj"))
    assert "diameters" not in back.arrays
    back.calc = SoftSpheres()
    assert back.get_potential_energy() == pytest.approx(energy, rel=1e-12)   # read from the record
    np.testing.assert_array_equal(restore(back).arrays["diameters"], [1.0, 1.3, 0.8, 1.1])
    sliced = ase.io.read(str(tmp_path / "p.traj"))[1:]        # the record no longer fits: said, not guessed
    sliced.calc = SoftSpheres()
    with pytest.raises(ValueError, match=r"atoms.info\['diameters'\] holds 4 diameters for 3 bubbles"):
        sliced.get_potential_energy()
