"""The radial trap: its axis, and its round trip through every ASE file path.

Each file is read back in a fresh interpreter that imports only ASE (the
package's entry point must do the rest), and once more with the package
hidden, as on a machine without it.  The re-read system, its calculator
rebuilt from the stored name and parameters, must give the original energy
and forces: the trap (k, axis) and every calculator parameter were kept.
"""

import json
import os
import sqlite3
import subprocess
import sys

import ase.db
import ase.io
import numpy as np
import pytest
from ase.optimize import BFGS

from ase_bubbles import RadialConfinement, make_chain, make_system
from ase_bubbles.caps import cell_axis
from ase_bubbles.trap import record_trap, restore_trap, trap_of

# non-default parameters everywhere, so that a parameter dropped on the way shows
SYSTEMS = {
    "soft": dict(model="soft", n=4, k=0.3, length=3.7, seed=2, perturbation=0.05, k_b=2.0, law="hertz"),
    "mw": dict(model="mw", n=4, k=0.4, length=3.8, seed=2, perturbation=0.05, gamma=1.5, forces="gradient"),
}


def build(name):
    params = dict(SYSTEMS[name])
    return make_system(params.pop("model"), params.pop("n"), params.pop("k"), **params)


def write_traj(atoms, path):
    ase.io.write(path, atoms)


def write_bfgs(atoms, path):
    BFGS(atoms, trajectory=path, logfile=None).run(fmax=1e-12, steps=2)


def write_json(atoms, path):
    ase.io.write(path, atoms)


def write_db(atoms, path):
    ase.db.connect(path).write(atoms)


WRITERS = {"x.traj": write_traj, "opt.traj": write_bfgs, "x.json": write_json, "x.db": write_db}

READ_BACK = """
import json, sys, warnings
if {hide!r}:
    sys.modules["ase_bubbles"] = None   # as if the package were not installed
    warnings.simplefilter("ignore")     # (ASE warns that the package's io-format plugin fails to load)
import ase.db, ase.io
from ase.calculators.calculator import get_calculator_class
result = {{}}
for path in {paths!r}:
    atoms = ase.io.read(path, -1)
    out = {{"constraints": [type(c).__name__ for c in atoms.constraints],
            "trap": [dict(k=c.k, axis=c.axis.tolist()) for c in atoms.constraints if hasattr(c, "k")],
            "fixed": [len(c.index) for c in atoms.constraints if hasattr(c, "index")],
            "info_trap": atoms.info.get("trap"),
            "loaded": "ase_bubbles" in sys.modules and bool(sys.modules["ase_bubbles"])}}
    if path.endswith((".db", ".json")):
        row = ase.db.connect(path).get(id=1)
        name, params = row.calculator, row.calculator_parameters
    else:
        name, params = atoms.calc.name, atoms.calc.parameters
    out["calculator"] = [name, dict(params)]
    if not {hide!r}:
        atoms.calc = get_calculator_class(name)(**params)
        out["energy"] = atoms.get_potential_energy()
        out["forces"] = atoms.get_forces().tolist()
        out["positions"] = atoms.positions.tolist()
    result[path] = out
print(json.dumps(result))
"""


def write_all(folder, model):
    """Write a fresh system of ``model`` through every path; return the atoms and the file paths."""
    atoms = build(model)
    paths = []
    for filename, writer in WRITERS.items():
        path = folder / filename
        writer(atoms, str(path))
        paths.append(path)
    return atoms, paths


def read_back(paths, hide=False):
    """Read ``paths`` in a fresh interpreter (only ASE imported; the package hidden if ``hide``)."""
    script = READ_BACK.format(paths=[str(p) for p in paths], hide=hide)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          cwd=str(paths[0].parent), env={**os.environ, "PYTHONPATH": ""})
    assert proc.returncode == 0, proc.stderr
    return {os.path.basename(k): v for k, v in json.loads(proc.stdout).items()}


@pytest.mark.parametrize("model", sorted(SYSTEMS))
def test_file_round_trip_keeps_trap_and_calculator(tmp_path, model):
    atoms, paths = write_all(tmp_path, model)
    trap = trap_of(atoms)
    assert trap.k > 0 and np.abs(atoms.positions[:, :2] - trap.axis).max() > 1e-3   # the trap acts
    for filename, out in read_back(paths).items():
        assert out["loaded"], filename                        # ASE loaded the package by itself
        assert out["constraints"] == ["RadialConfinement"], filename
        assert out["trap"] == [{"k": trap.k, "axis": trap.axis.tolist()}], filename
        name, params = out["calculator"]
        assert name == {"soft": "soft_spheres", "mw": "morse_witten"}[model]
        assert params == dict(atoms.calc.parameters), filename   # every parameter, defaults included
        # the same physics: calculator + trap of the re-read system against the original's
        atoms.positions = out["positions"]                     # (BFGS moved them)
        np.testing.assert_allclose(out["energy"], atoms.get_potential_energy(), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(out["forces"], atoms.get_forces(), rtol=1e-10, atol=1e-13)


def test_without_the_package_the_file_opens_and_records_the_trap(tmp_path):
    atoms, paths = write_all(tmp_path, "mw")
    record = trap_of(atoms).record()
    for filename, out in read_back(paths, hide=True).items():
        assert not out["loaded"]
        assert out["constraints"] == ["FixAtoms"] and out["fixed"] == [0], filename   # fixes nothing
        assert out["calculator"][0] == "morse_witten" and out["calculator"][1]["gamma"] == 1.5
        path = tmp_path / filename
        if path.suffix == ".traj":
            assert json.loads(out["info_trap"]) == record     # in info as well
            from ase.io.jsonio import decode
            from ase.io.trajectory import Trajectory

            with Trajectory(str(path)) as traj:               # what a reader without the package finds
                stored = decode(traj.constraints)
        elif path.suffix == ".json":
            stored = next(iter(json.loads(path.read_text()).values()))["constraints"]
            stored = stored if isinstance(stored, list) else json.loads(stored)
        else:
            with sqlite3.connect(str(path)) as db:
                stored = json.loads(db.execute("select constraints from systems").fetchone()[0])
        assert [c["ase_bubbles"] for c in stored] == [record], filename


def test_extxyz_keeps_the_trap_in_info(tmp_path):
    atoms = build("soft")
    path = tmp_path / "x.extxyz"
    ase.io.write(str(path), atoms)
    back = ase.io.read(str(path))
    assert back.constraints == []                             # extxyz has no place for it ...
    trap = restore_trap(back)                                 # ... but info does
    assert trap.k == trap_of(atoms).k and trap.axis.tolist() == trap_of(atoms).axis.tolist()
    back.calc = atoms.calc
    np.testing.assert_allclose(back.get_forces(), atoms.get_forces(), atol=1e-7)  # extxyz: 8 decimals
    assert restore_trap(back) is trap                         # idempotent


def test_record_follows_the_constraint():
    atoms = build("soft")
    atoms.set_constraint(RadialConfinement(0.7, axis=(1.0, 2.0)))
    record_trap(atoms)
    assert json.loads(atoms.info["trap"])["kwargs"] == {"k": 0.7, "axis": [1.0, 2.0], "indices": None}
    atoms.set_constraint()
    record_trap(atoms)
    assert "trap" not in atoms.info


def test_default_axis_is_the_cells_and_follows_it():
    atoms = make_chain(3, length=3.0, perturbation=0.1, seed=4, width=5.0)
    trap = RadialConfinement(0.5)
    atoms.set_constraint(trap)
    forces = np.zeros((3, 3))
    trap.adjust_forces(atoms, forces)
    offsets = atoms.positions[:, :2] - (2.5, 2.5)             # centre of the 5 D x 5 D face, not (0, 0)
    np.testing.assert_allclose(forces[:, :2], -0.5 * offsets)
    np.testing.assert_allclose(trap.adjust_potential_energy(atoms), 0.25 * np.sum(offsets ** 2))
    cell = atoms.cell.array.copy()
    cell[:2, :2] *= 2.0                                       # a wider cell moves the axis with it
    atoms.set_cell(cell)
    np.testing.assert_allclose(trap.axis_of(atoms), cell_axis(atoms))
    assert trap.copy().axis is None and trap.todict()["ase_bubbles"]["kwargs"]["axis"] is None


def test_stand_in_is_a_noop_for_ase():
    """What ASE builds without the package changes nothing: no force, no energy, no fixed atom."""
    from ase.constraints import dict2constraint as ase_dict2constraint

    import ase_bubbles.plugin as plugin

    atoms = build("soft")
    stand_in = plugin._ase_dict2constraint(trap_of(atoms).todict())
    assert type(stand_in).__name__ == "FixAtoms" and len(stand_in.index) == 0
    assert stand_in.get_removed_dof(atoms) == 0
    assert isinstance(ase_dict2constraint(trap_of(atoms).todict()), RadialConfinement)   # installed


def test_script_snippet_in_files_doc():
    """The todict layout shown in docs/files.md and ase_bubbles.bodyforce is the real one."""
    d = RadialConfinement(0.4, axis=(1.5, 1.5)).todict()
    assert d == {"name": "FixAtoms", "kwargs": {"indices": []},
                 "ase_bubbles": {"name": "RadialConfinement",
                                 "kwargs": {"k": 0.4, "axis": [1.5, 1.5], "indices": None}}}


def test_trajectory_append_mode_opens_a_file_with_the_trap(tmp_path):
    """Trajectory(path, 'a') reads the header's constraints back before it appends."""
    from ase.io.trajectory import Trajectory

    atoms = build("mw")
    path = str(tmp_path / "a.traj")
    with Trajectory(path, "w") as traj:
        traj.write(atoms)
    with Trajectory(path, "a") as traj:
        traj.write(atoms)
    frames = ase.io.read(path, ":")
    assert len(frames) == 2 and all(trap_of(f).k == trap_of(atoms).k for f in frames)


def test_every_body_force_comes_back_with_its_parameters(tmp_path):
    """Trap with a subset of bubbles, gravity along a tilted direction, glued bubbles: one .traj."""
    from ase_bubbles.gravity import Gravity
    from ase_bubbles.pins import GluedBubbles

    atoms = build("soft")
    glue = GluedBubbles([3], atoms.positions[[3]], top=[True], length=atoms.cell[2, 2])
    atoms.set_constraint([RadialConfinement(0.25, axis=(1.4, 1.6), indices=[0, 2]),
                          Gravity(0.02, direction=[0.0, 0.6, -0.8]), glue])
    path = str(tmp_path / "all.traj")
    ase.io.write(path, atoms)
    back = ase.io.read(path)
    assert [type(c).__name__ for c in back.constraints] == ["RadialConfinement", "Gravity", "FixAtoms"]
    assert [c.todict() for c in back.constraints[:2]] == [c.todict() for c in atoms.constraints[:2]]
    assert back.constraints[2].index.tolist() == [3]          # glued: a plain FixAtoms in files
    back.calc = atoms.calc
    np.testing.assert_allclose(back.get_forces(), atoms.get_forces(), atol=1e-14)
    np.testing.assert_allclose(back.get_potential_energy(), atoms.get_potential_energy(), rtol=1e-14)
