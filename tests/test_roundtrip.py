"""Every file format × (package installed / ASE alone) × (positions, trap, diameters, energy, parameters).

The table of docs/files.md ("Round trips") is this test's expectations.  A polydisperse soft-sphere
chain (Morse–Witten bubbles are equal by construction) with non-default calculator parameters is
written the ordinary ASE ways and read back in a fresh interpreter: with the package (ASE loads it
through its entry point) and in an interpreter that has ASE but not ase_bubbles (the ``ase_alone``
fixture of conftest.py).  Energies are checked against the original system's, whose trap share is
computed here by hand, ½ k Σ |r⊥ − axis|².
"""

import json
import os
import subprocess
import sys

import ase.db
import ase.io
import numpy as np
import pytest

from ase_bubbles import make_system
from ase_bubbles.trap import trap_of

DIAMETERS = [1.0, 1.2, 0.9, 1.1, 1.05]
PARAMS = dict(k_b=2.0, law="hertz")

READ = """
import json, sys
import numpy as np
import ase.db, ase.io
try:
    from ase_bubbles.aseio import restore, stored_calculator
    from ase_bubbles.chain import bubble_diameters
    from ase_bubbles.trap import trap_of
except ImportError:
    restore = None
out = {}
for path in %(paths)r:
    if path.endswith((".json", ".db")):                # a database: the row keeps data and the parameters
        row = ase.db.connect(path).get(id=1)
        atoms = row.toatoms(add_additional_information=True)
        name, params = row.calculator, dict(row.calculator_parameters)
    else:
        atoms = ase.io.read(path, -1)
        name, params = atoms.info.get("model"), json.loads(atoms.info.get("parameters", "{}"))
        if atoms.calc is not None and atoms.calc.parameters:
            name, params = atoms.calc.name, dict(atoms.calc.parameters)
    r = {"positions": atoms.positions.tolist(), "name": name, "parameters": params,
         "energy": atoms.get_potential_energy(), "info_trap": atoms.info.get("trap")}
    if restore is not None:
        restore(atoms)
        trap = trap_of(atoms)
        r["trap"] = None if trap is None else [trap.k, trap.axis.tolist()]
        r["diameters"] = bubble_diameters(atoms).tolist()
        r["energy"] = atoms.get_potential_energy()     # the calculator's share plus the restored trap's
    else:
        data = atoms.info.get("data", {})
        found = atoms.arrays.get("diameters", atoms.info.get("diameters", data.get("diameters")))
        r["diameters"] = None if found is None else np.asarray(found).tolist()
        r["constraints"] = [type(c).__name__ for c in atoms.constraints]
    out[path] = r
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    folder = tmp_path_factory.mktemp("roundtrip")
    atoms = make_system("soft", 5, 0.3, length=4.4, perturbation=0.08, seed=5, diameters=DIAMETERS, **PARAMS)
    atoms.get_forces()
    paths = {}
    for name in ("x.traj", "x.extxyz", "x.json"):
        ase.io.write(str(folder / name), atoms)
        paths[name] = str(folder / name)
    with ase.db.connect(str(folder / "x.db")) as db:          # the database way to keep per-atom data
        db.write(atoms, data={"diameters": atoms.arrays["diameters"]})
    paths["x.db"] = str(folder / "x.db")
    return atoms, folder, paths


def by_hand_trap_energy(atoms):
    trap = trap_of(atoms)
    return 0.5 * trap.k * float(np.sum((atoms.positions[:, :2] - trap.axis) ** 2))


def with_package(folder, paths):
    proc = subprocess.run([sys.executable, "-c", READ % {"paths": list(paths.values())}], capture_output=True,
                          text=True, cwd=str(folder), env={**os.environ})
    assert proc.returncode == 0, proc.stderr
    return {os.path.basename(k): v for k, v in json.loads(proc.stdout).items()}


#: What each format keeps: docs/files.md, "Round trips".
DIAMETERS_KEPT = {"installed": {"x.traj", "x.extxyz", "x.db"}, "alone": {"x.traj", "x.extxyz", "x.db"}}
PARAMETERS_KEPT = {"x.traj", "x.json", "x.db"}


def test_with_the_package_every_format_gives_back_the_system(written):
    atoms, folder, paths = written
    total = atoms.get_potential_energy()
    own = atoms.get_potential_energy(apply_constraint=False)
    assert total - own == pytest.approx(by_hand_trap_energy(atoms), rel=1e-12)   # the trap's share
    assert by_hand_trap_energy(atoms) > 0.1 * abs(own)                           # and a share that shows
    trap = trap_of(atoms)
    for name, r in with_package(folder, paths).items():
        decimals = 1e-8 if name.endswith("extxyz") else 0.0  # extxyz prints 8 decimals
        np.testing.assert_allclose(r["positions"], atoms.positions, atol=decimals, rtol=0, err_msg=name)
        assert r["trap"] == [trap.k, trap.axis.tolist()], name
        assert r["energy"] == pytest.approx(total, rel=1e-7 if decimals else 1e-12), name
        if name in DIAMETERS_KEPT["installed"]:
            assert r["diameters"] == DIAMETERS, name
        else:                                                 # ASE's JSON writer keeps no per-atom extra
            assert r["diameters"] == [1.0] * 5, name
        if name in PARAMETERS_KEPT:
            assert r["name"] == "soft_spheres" and {k: r["parameters"][k] for k in PARAMS} == PARAMS, name


def test_with_ase_alone_every_format_opens_with_the_records(written, ase_alone):
    atoms, folder, paths = written
    own = atoms.get_potential_energy(apply_constraint=False)
    out = json.loads(ase_alone(READ % {"paths": list(paths.values())}, folder))
    record = json.dumps(trap_of(atoms).record())
    for path, r in out.items():
        name = os.path.basename(path)
        decimals = 1e-8 if name.endswith("extxyz") else 0.0
        np.testing.assert_allclose(r["positions"], atoms.positions, atol=decimals, rtol=0, err_msg=name)
        assert r["energy"] == pytest.approx(own, rel=1e-12), name         # the calculator's share only
        assert r["diameters"] == (DIAMETERS if name in DIAMETERS_KEPT["alone"] else None), name
        if name.endswith((".traj", ".extxyz")):
            assert r["info_trap"] == record, name                           # the trap's record, in info
        if name.endswith((".traj", ".json", ".db")):
            assert r["constraints"] == ["FixAtoms"], name                   # the no-op stand-in
        if name in PARAMETERS_KEPT:
            assert r["name"] == "soft_spheres" and {k: r["parameters"][k] for k in PARAMS} == PARAMS, name
