"""The command line: a real sweep, and one-line errors with exit status 2."""

import subprocess
import sys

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


def test_sweep_bifurcations_and_branches_are_stored_and_printed(tmp_path, capsys):
    import numpy as np

    n, k = 6, 0.3
    lam = 2 + 2 * np.cos(np.pi / n)
    l_c = n - k / (lam + k) * ((n - 1) + 2)  # docs/theory.md, soft spheres k_b = k_w = 1
    out = tmp_path / "b.h5"
    assert main(["sweep", "--model", "soft", "--n", str(n), "--k", str(k), "--to", "5.3", "--step", "0.05",
                 "--branches", "--out", str(out), "--no-progress"]) == 0
    data, attrs = read_sweep(out)
    assert data["bifurcation_kind"][0] == "pitchfork" and abs(data["bifurcation_length"][0] - l_c) < 1e-6
    assert "branches" in data and attrs["branch_depth"] == 1
    printed = capsys.readouterr().out
    assert f"{data['bifurcation_length'][0]:.6f}: pitchfork (straight -> straight)" in printed
    assert "0 branches besides the main path" in printed


def test_diagram_cycle_prints_the_decompression(tmp_path, capsys):
    out = tmp_path / "c.h5"
    assert main(["diagram", "--model", "soft", "--n", "6", "--k", "0.3", "--to", "5", "--step", "0.1", "--cycle",
                 "--workers", "1", "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "decompression: " in printed and "buckled -> straight" in printed and "labels differ at" in printed


@pytest.mark.parametrize("args, word", [
    (["sweep", "--n", "10", "--k", "0.4", "--to", "3", "--step", "0.1", "--branches", "--branch-depth", "-1",
      "--out", "x.h5"], "--branch-depth"),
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
