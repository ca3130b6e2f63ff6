"""HDF5 conventions shared by sweep and diagram files, and the recognition of a file's kind."""

import concurrent.futures as cf
import json

import h5py
import numpy as np
import pytest

from ase_bubbles.protocol.diagram import diagram, read_diagram
from ase_bubbles.storage import (DATASETS, SCHEMA_VERSION, SweepRecorder, dataset_units, file_kind, read_sweep,
                                 write_group)
from ase_bubbles.protocol.sweep import sweep
from ase_bubbles.system import make_system

SMALL_DIAGRAM = dict(model="soft", n=4, to=3.7, step=0.1, optimizer="lbfgs", transition_tol=0.02, fmax=1e-7)


@pytest.fixture(scope="module")
def sweep_files(tmp_path_factory):
    """A short soft and a short Morse–Witten sweep file, with located transitions."""
    folder = tmp_path_factory.mktemp("sweeps")
    paths = {}
    for model, n, to in (("soft", 5, 4.0), ("mw", 4, 3.6)):
        atoms = make_system(model, n, 0.4)
        paths[model] = str(folder / f"{model}.h5")
        sweep(atoms, to=to, step=0.1, h5=paths[model], transition_tol=0.02)
        paths[model + "_atoms"] = atoms
    return paths


@pytest.mark.parametrize("model, force, energy, stiffness", [("soft", "k_b*D", "k_b*D^2", "k_b"),
                                                              ("mw", "gamma*D", "gamma*D^2", "gamma")])
def test_every_sweep_dataset_carries_its_unit(sweep_files, model, force, energy, stiffness):
    expected = {"length": "D", "positions": "D", "max_radial": "D", "transition_length": "D",
                "transition_bracket": "D", "cap_force": force, "fmax": force, "energy": energy,
                "lowest_eigenvalue": stiffness, "contacts": "1", "converged": "1", "optimizer_steps": "1",
                "structure": "1", "notation": "1", "transition_from": "1", "transition_to": "1",
                "transition_reproduced": "1"}
    with h5py.File(sweep_files[model]) as h5:
        assert h5.attrs["kind"] == "sweep" and h5.attrs["schema_version"] == 3 == SCHEMA_VERSION
        assert set(expected) <= set(h5)  # the transitions were located, so every kind of dataset is there
        for name, item in h5.items():
            assert "units" in item.attrs, name
        for name, unit in expected.items():
            assert h5[name].attrs["units"] == unit, name


def test_axis_is_a_numeric_attribute_and_diameters_a_dataset(sweep_files):
    atoms = sweep_files["soft_atoms"]
    with h5py.File(sweep_files["soft"]) as h5:
        axis, diameters = h5.attrs["axis"], h5["diameters"][()]
        assert axis.dtype.kind == "f" and diameters.dtype.kind == "f" and "diameters" not in h5.attrs
        assert h5["diameters"].attrs["units"] == "D"
    # the axis is the centre of the cell's xy face, where make_chain puts the chain
    np.testing.assert_allclose(axis, [atoms.cell[0, 0] / 2, atoms.cell[1, 1] / 2])
    np.testing.assert_allclose(diameters, np.ones(5))
    data, attrs = read_sweep(sweep_files["soft"])
    np.testing.assert_allclose(attrs["axis"], axis)
    np.testing.assert_allclose(attrs["diameters"], diameters)  # read back where schema 2 kept it
    assert "diameters" not in data
    assert isinstance(attrs["optimizer_options"], dict)  # dicts stay JSON text, read back as dicts


def test_diagram_uses_the_sweep_attribute_names_and_units(tmp_path):
    out = str(tmp_path / "d.h5")
    with cf.ThreadPoolExecutor(1) as threads:  # no spawned interpreter to start
        diagram(ks=[0.2, 0.5], out=out, executor=threads, **SMALL_DIAGRAM)
    with h5py.File(out) as h5:
        attrs = dict(h5.attrs)
        assert attrs["kind"] == "diagram" and attrs["schema_version"] == SCHEMA_VERSION
        assert "schema" not in attrs and "fmax" not in attrs and "step" not in attrs
        assert attrs["sweep_fmax"] == 1e-7 and attrs["sweep_step"] == 0.1 and attrs["sweep_to"] == 3.7
        assert attrs["sweep_optimizer"] == "lbfgs" and attrs["sweep_transition_tol"] == 0.02
        assert attrs["units_force"] == "k_b*D"
        np.testing.assert_allclose(h5["ks"][()], [0.2, 0.5])
        for column in h5["columns"].values():
            assert column["length"].attrs["units"] == "D" and column["cap_force"].attrs["units"] == "k_b*D"
            assert all("units" in item.attrs for item in column.values())
    # resuming with the same settings works on the new names (numeric ks compared as arrays)
    result = diagram(ks=[0.2, 0.5], out=out, **SMALL_DIAGRAM)  # nothing left to compute
    assert result.ks.tolist() == [0.2, 0.5]
    with pytest.raises(ValueError, match="--step 0.1 \\(this run: --step 0.05\\)"):
        diagram(ks=[0.2], out=out, workers=1, **{**SMALL_DIAGRAM, "step": 0.05})


def test_schema_1_diagram_files_are_still_read(tmp_path):
    path = tmp_path / "old.h5"
    with h5py.File(path, "w") as h5:  # the layout written before schema 2
        h5.attrs.update({"model": "soft", "n": 4, "start": 4.0, "to": 3.7, "step": 0.1, "fmax": 1e-6,
                         "optimizer": "auto", "transition_tol": "null", "seed": 0, "min_step": "null",
                         "schema": "diagram-1", "ks": json.dumps([0.3]), "complete": True})
        column = h5.create_group("columns/k=0.3")
        column.attrs["k"] = 0.3
        column["length"] = [4.0, 3.9, 3.8, 3.7]
        column["structure"] = np.array(["straight"] * 4, dtype=h5py.string_dtype())
    assert file_kind(str(path)) == "diagram"
    old = read_diagram(str(path))
    assert old.attrs["sweep_fmax"] == 1e-6 and old.attrs["sweep_step"] == 0.1 and old.attrs["kind"] == "diagram"
    assert old.attrs["sweep_transition_tol"] is None and "fmax" not in old.attrs
    assert old.ks.tolist() == [0.3] and list(old.columns[0].data["structure"]) == ["straight"] * 4


def test_a_dataset_without_a_unit_is_refused(tmp_path):
    # the same quantity of another sweep (a prefix) has the quantity's unit
    assert dataset_units("decompression_cap_force", "mw") == "gamma*D"
    assert dataset_units("decompression_transition_length", "soft") == "D"
    with pytest.raises(ValueError, match="'mystery'.*DATASET_UNITS"):
        dataset_units("mystery", "mw")
    with h5py.File(tmp_path / "x.h5", "w") as h5, pytest.raises(ValueError, match="mystery"):
        write_group(h5, {"mystery": [1.0]}, {"model": "mw"})


def test_file_kind_of_ase_bubbles_files(sweep_files, tmp_path):
    assert file_kind(sweep_files["mw"]) == "sweep"
    old = tmp_path / "old_sweep.h5"  # schema 1 sweep: no 'kind', axis as JSON text
    with h5py.File(old, "w") as h5:
        h5.attrs.update({"schema_version": 1, "model": "soft", "n": 2, "axis": "[1.5, 1.5]"})
        h5["length"] = [2.0, 1.9]
    assert file_kind(str(old)) == "sweep"
    assert read_sweep(str(old))[1]["axis"] == [1.5, 1.5]


def _foreign(path):
    with h5py.File(path, "w") as h5:
        h5["temperature"] = np.arange(3.0)
        h5.create_group("run1")


def _zero_rows(path):
    atoms = make_system("soft", 3, 0.4)
    data = {"length": np.zeros(0), "structure": np.array([], dtype=object)}
    with h5py.File(path, "w") as h5:
        write_group(h5, data, {"kind": "sweep", "model": "soft", "n": len(atoms), "schema_version": 2,
                               "complete": False})


def _no_columns(path):
    with h5py.File(path, "w") as h5:
        h5.attrs.update({"kind": "diagram", "schema_version": 2, "model": "mw", "n": 10})
        h5.create_group("columns")


@pytest.mark.parametrize("make, words", [
    (lambda p: p.write_bytes(b""), r"empty \(0 bytes\)"),
    (lambda p: p.write_text("L,force\n1,2\n"), "not an HDF5 file"),
    (lambda p: h5py.File(p, "w").close(), "not an ase_bubbles sweep or diagram .*holds: nothing"),
    (_foreign, "not an ase_bubbles sweep or diagram .*holds: run1, temperature"),
    (_zero_rows, "a sweep with no recorded step"),
    (_no_columns, "a diagram with no finished column"),
])
def test_file_kind_names_what_a_file_is(tmp_path, make, words):
    path = tmp_path / "f.h5"
    make(path)
    with pytest.raises(ValueError, match=words):
        file_kind(str(path))


def test_file_kind_names_a_trajectory_and_a_missing_file(tmp_path):
    from pathlib import Path

    traj = Path(__file__).parent / "data" / "mw_n6_k0.4.traj"
    with pytest.raises(ValueError, match="an ASE trajectory"):
        file_kind(str(traj))
    with pytest.raises(FileNotFoundError, match="no such file"):
        file_kind(str(tmp_path / "missing.h5"))
    with pytest.raises(ValueError, match="folder"):
        file_kind(str(tmp_path))


def test_a_schema_2_sweep_with_diameters_as_an_attribute_is_still_read(tmp_path):
    path = str(tmp_path / "old.h5")
    with h5py.File(path, "w") as h5:  # schema 2: diameters a root attribute
        h5.attrs.update({"kind": "sweep", "schema_version": 2, "model": "soft", "n": 2, "k": 0.1,
                         "diameters": np.array([1.0, 0.8]), "axis": np.array([1.5, 1.5])})
        h5["length"] = [1.8]
        h5["positions"] = np.array([[[1.5, 1.5, 0.5], [1.5, 1.5, 1.4]]])
    data, attrs = read_sweep(path)
    np.testing.assert_allclose(attrs["diameters"], [1.0, 0.8])
    assert file_kind(path) == "sweep"


def test_ten_thousand_bubbles_and_ten_thousand_columns_fit_in_a_file(tmp_path):
    # HDF5 limits an attribute to 64 KiB: 10 000 diameters (80 kB) broke the write before schema 3
    from ase_bubbles.protocol.diagram import Column, write_diagram

    n = 10_000
    recorder = SweepRecorder(str(tmp_path / "big.h5"), None, {"model": "soft", "n": n,
                                                             "diameters": np.linspace(0.9, 1.1, n)})
    row = {key: 0.0 for key in DATASETS}
    row.update(positions=np.zeros((n, 3)), cap_force=np.zeros(2), contacts=np.zeros(n, int), converged=True,
               structure="inhomogeneous", notation="", local_structure=[""] * n, local_notation=[""] * n)
    recorder.append(row, None)
    recorder.write(complete=True)
    data, attrs = read_sweep(str(tmp_path / "big.h5"))
    assert data["positions"].shape == (1, n, 3) and attrs["complete"]
    np.testing.assert_allclose(attrs["diameters"], np.linspace(0.9, 1.1, n))
    # a diagram's per-column metadata: 10 000 requested and failed trap ratios
    ks = np.linspace(0.0, 1.0, 10_000)
    columns = [Column(float(k), {"length": np.array([3.0])}) for k in ks[:3]]
    write_diagram(str(tmp_path / "d.h5"), {"kind": "diagram", "model": "soft", "ks": ks.tolist(),
                                           "failed_ks": ks[3:].tolist()}, columns)
    stored = read_diagram(str(tmp_path / "d.h5"))
    np.testing.assert_allclose(stored.attrs["ks"], ks)
    assert len(stored.attrs["failed_ks"]) == 9_997 and len(stored.columns) == 3
