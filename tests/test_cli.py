"""The command line: a real sweep, and one-line errors with exit status 2."""

import concurrent.futures as cf
import subprocess
import sys

import numpy as np
import pytest

from ase_bubbles.cli import main
from ase_bubbles.storage import read_sweep


def run(*args):
    return subprocess.run([sys.executable, "-m", "ase_bubbles.cli", *args], capture_output=True, text=True)


def test_sweep_command_writes_files(tmp_path):
    out, traj, png = tmp_path / "r.h5", tmp_path / "r.traj", tmp_path / "r.png"
    code = main(["sweep", "--model", "soft", "--n", "6", "--k", "0.3", "--to", "5", "--step", "0.25",
                 "--optimizer", "lbfgs", "--out", str(out), "--traj", str(traj), "--plot", str(png),
                 "--no-progress"])
    assert code == 0
    data, attrs = read_sweep(out)
    assert len(data["length"]) == 5 and attrs["complete"]
    assert traj.stat().st_size > 0 and png.read_bytes()[:4] == b"\x89PNG"


def test_sweep_command_locates_transitions_unless_told_not_to(tmp_path, capsys):
    out = tmp_path / "t.h5"
    args = ["sweep", "--model", "soft", "--n", "6", "--k", "0.3", "--to", "5", "--step", "0.1", "--out", str(out),
            "--no-progress"]
    assert main(args) == 0
    data, attrs = read_sweep(out)
    assert attrs["sweep_transition_tol"] == 0.002  # the default bracket
    first = list(data["transition_from"]).index("straight")
    assert data["transition_to"][first] == "buckled"
    assert f"{data['transition_length'][first]:.3f}: straight -> buckled" in capsys.readouterr().out
    assert main(args + ["--no-transitions"]) == 0
    data, attrs = read_sweep(out)
    assert "transition_length" not in data


@pytest.mark.parametrize("args, word", [
    (["sweep", "--n", "10", "--k", "-1", "--to", "3", "--step", "0.1", "--out", "x.h5"], "--k"),
    (["sweep", "--n", "0", "--k", "0.4", "--to", "3", "--step", "0.1", "--out", "x.h5"], "--n"),
    (["sweep", "--n", "10", "--k", "nan", "--to", "3", "--step", "0.1", "--out", "x.h5"], "--k"),
    (["sweep", "--model", "lj", "--n", "10", "--k", "0.4", "--to", "3", "--step", "0.1", "--out", "x.h5"], "--model"),
    (["sweep", "--n", "10", "--k", "0.4", "--to", "3", "--step", "0.1", "--optimizer", "sgd", "--out", "x.h5"],
     "--optimizer"),
    (["sweep", "--n", "10", "--k", "0.4", "--from", "12", "--to", "3", "--step", "0.1", "--out", "x.h5"], "start"),
    (["sweep", "--n", "10", "--k", "0.4", "--to", "-3", "--step", "0.1", "--out", "x.h5"], "--to"),
    (["sweep", "--n", "10", "--k", "0.4", "--to", "3", "--step", "0.1", "--transition-tol", "0.01",
      "--no-transitions", "--out", "x.h5"], "--no-transitions"),
    (["sweep", "--n", "10", "--k", "0.4", "--to", "3", "--step", "0.1", "--transition-tol", "0.5", "--out", "x.h5"],
     "transition_tol"),
])
def test_bad_arguments_exit_2_with_one_line(args, word, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "ase_bubbles.cli", *args], capture_output=True, text=True,
                          cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0]
    assert not (tmp_path / "x.h5").exists()


def test_help_names_units():
    proc = run("sweep", "--help")
    assert proc.returncode == 0 and "L/D" in proc.stdout and "k/k_b" in proc.stdout


def _plot_inputs(tmp_path):
    """Files that ``ase-bubbles plot`` must name and refuse, and the words it must say."""
    import h5py

    empty = tmp_path / "empty.h5"
    empty.write_bytes(b"")
    text = tmp_path / "notes.h5"
    text.write_text("not hdf5\n")
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as h5:
        h5["temperature"] = [1.0, 2.0]
    blank = tmp_path / "blank.h5"
    h5py.File(blank, "w").close()
    zero = tmp_path / "zero.h5"
    with h5py.File(zero, "w") as h5:  # a sweep interrupted before its first step
        h5.attrs.update({"kind": "sweep", "schema_version": 2, "model": "soft", "n": 4, "complete": False})
        h5["length"] = np.zeros(0)
    return [(empty, "empty"), (text, "not an HDF5 file"), (foreign, "holds: temperature"), (blank, "holds: nothing"),
            (zero, "no recorded step"), (tmp_path / "missing.h5", "no such file")]


def test_plot_refuses_what_is_not_a_sweep_or_diagram_with_one_line(tmp_path, capsys):
    for path, words in _plot_inputs(tmp_path):
        assert main(["plot", str(path), "--out", str(tmp_path / "x.png")]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and words in lines[0] and str(path) in lines[0], lines
        assert not (tmp_path / "x.png").exists()
    # the whole program, as a user runs it: exit status 2, one line, no traceback
    proc = run("plot", str(tmp_path / "foreign.h5"), "--out", str(tmp_path / "x.png"))
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


def test_plot_detects_a_diagram_file(tmp_path, capsys):
    from ase_bubbles.diagram import diagram

    out = tmp_path / "d.h5"
    with cf.ThreadPoolExecutor(1) as threads:  # no spawned interpreter to start
        diagram("soft", 4, [0.2, 0.4], to=3.8, step=0.1, out=str(out), executor=threads, optimizer="lbfgs")
    assert main(["plot", str(out), "--out", str(tmp_path / "d.png")]) == 0
    assert "diagram picture" in capsys.readouterr().out
    assert (tmp_path / "d.png").read_bytes()[:4] == b"\x89PNG"
