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
    assert main(args + ["--no-transitions", "--overwrite"]) == 0
    data, attrs = read_sweep(out)
    assert "transition_length" not in data


@pytest.mark.parametrize("args, word", [
    (["sweep", "--n", "10", "--k", "-1", "--to", "3", "--step", "0.1", "--out", "x.h5"], "--k"),
    (["sweep", "--n", "0", "--k", "0.4", "--to", "3", "--step", "0.1", "--out", "x.h5"], "--n"),
    (["sweep", "--n", "10", "--k", "nan", "--to", "3", "--step", "0.1", "--out", "x.h5"], "--k"),
    (["sweep", "--model", "lj", "--n", "10", "--k", "0.4", "--to", "3", "--step", "0.1", "--out", "x.h5"], "--model"),
    (["sweep", "--n", "10", "--k", "0.4", "--to", "3", "--step", "0.1", "--optimizer", "sgd", "--out", "x.h5"],
     "--optimizer"),
    (["sweep", "--n", "10", "--k", "0.4", "--from", "12", "--to", "3", "--step", "0.1", "--out", "x.h5"], "--from 12"),
    (["diagram", "--n", "10", "--k", "0.4", "--from", "12", "--to", "3", "--step", "0.1", "--out", "x.h5"],
     "--from 12"),
    (["sweep", "--n", "10", "--k", "0.4", "--to", "-3", "--step", "0.1", "--out", "x.h5"], "--to"),
    (["sweep", "--n", "10", "--k", "0.4", "--to", "3", "--step", "0.1", "--transition-tol", "0.01",
      "--no-transitions", "--out", "x.h5"], "--no-transitions"),
    (["sweep", "--n", "10", "--k", "0.4", "--to", "3", "--step", "0.1", "--transition-tol", "0.5", "--out", "x.h5"],
     "transition_tol"),
    (["sweep", "--n", "10", "--k", "0.4", "--to", "3", "--step", "0.1", "--seed", "-1", "--out", "x.h5"], "--seed"),
    (["sweep", "--n", "10", "--k", "0.4", "--to", "3", "--step", "1e-13", "--out", "x.h5"], "number of steps"),
    (["diagram", "--n", "10", "--k", "0:1e6:1e-6", "--to", "3", "--step", "0.1", "--out", "x.h5"], "number of columns"),
    (["diagram", "--n", "10", "--k", "0.4", "--to", "3", "--step", "1e-13", "--out", "x.h5"], "number of steps"),
    (["sweep", "--n", "10", "--k", "0.4", "--to", "3", "--step", "0.1", "--out", "x.h5", "--traj", "x.h5"],
     "--out and --traj name the same file"),
    (["sweep", "--n", "10", "--k", "0.4", "--to", "3", "--step", "0.1", "--out", "x.h5", "--plot", "x.xyz"],
     "--plot 'x.xyz': a picture needs one of the suffixes"),
    (["sweep", "--n", "10", "--k", "0.4", "--to", "3", "--step", "0.1", "--out", "missing/x.h5"], "does not exist"),
    (["sweep", "--n", "10", "--k", "0.4", "--to", "3", "--step", "0.1", "--out", "x.h5", "--plot",
      "/proc/self/x.png"], "cannot write"),
    (["diagram", "--n", "10", "--k", "0.4", "--to", "3", "--step", "0.1", "--out", "x.h5", "--plot", "x.h5"],
     "--out and --plot name the same file"),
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


#: Model-limit refusals of the Morse-Witten model (the audit's reproductions, at small N where the same
#: limit is reached in a second): the parameter each line must name.
MODEL_LIMITS = [
    (["--n", "3", "--k", "5", "--to", "1.2", "--step", "0.1"], "--to 1.2", True),
    (["--n", "1", "--k", "0.4", "--to", "0.5", "--step", "0.05"], "--to 0.5", True),
    (["--n", "3", "--k", "0.4", "--from", "1.5", "--to", "1.2", "--step", "0.1"], "--from 1.5", False),
]


@pytest.mark.parametrize("args, word, steps", MODEL_LIMITS)
def test_model_limit_is_one_line_exit_2_and_the_partial_file_kept(args, word, steps, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "ase_bubbles.cli", "sweep", "--model", "mw", *args, "--out", "s.h5",
                           "--no-progress"], capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("ase-bubbles: error:")]
    assert len(errors) == 1 and errors[0] == proc.stderr.strip().splitlines()[-1]
    assert word in errors[0] and "Morse-Witten" in errors[0] and "incomplete" in errors[0]
    data, attrs = read_sweep(tmp_path / "s.h5")
    assert not attrs["complete"] and (len(data["length"]) > 0) == steps


SOFT = ["sweep", "--model", "soft", "--n", "3", "--k", "0.4", "--to", "2.6", "--step", "0.1", "--no-progress"]


def test_existing_output_kept_without_overwrite_and_never_replaced_by_a_failing_run(tmp_path, capsys):
    good = tmp_path / "good.h5"
    assert main([*SOFT, "--out", str(good)]) == 0
    before = good.read_bytes()
    assert main([*SOFT, "--out", str(good)]) == 2
    assert "exists" in capsys.readouterr().err and good.read_bytes() == before
    # a re-run that stops at the model limit at its first step (no step recorded), even with --overwrite
    mw = ["sweep", "--model", "mw", "--n", "3", "--k", "0.4", "--from", "1.5", "--to", "1.2", "--step", "0.1",
          "--no-progress", "--overwrite", "--out", str(good)]
    assert main(mw) == 2
    assert good.read_bytes() == before and not (tmp_path / "good.partial.h5").exists()
    # one that fails after some steps: the good file stays, the failed run's steps go beside it
    mw = ["sweep", "--model", "mw", "--n", "3", "--k", "5", "--to", "1.2", "--step", "0.1", "--no-progress",
          "--overwrite", "--out", str(good)]
    assert main(mw) == 2
    assert "good.partial.h5" in capsys.readouterr().err and good.read_bytes() == before
    data, attrs = read_sweep(tmp_path / "good.partial.h5")
    assert not attrs["complete"] and len(data["length"]) > 0
    # a finished run replaces it when asked, and the partial file goes
    assert main([*SOFT, "--to", "2.8", "--overwrite", "--out", str(good)]) == 0
    data, attrs = read_sweep(good)
    assert attrs["complete"] and data["length"][-1] == pytest.approx(2.8)
    assert not (tmp_path / "good.partial.h5").exists()


def test_existing_plot_and_traj_refused_without_overwrite(tmp_path, capsys):
    png = tmp_path / "s.png"
    png.write_bytes(b"old")
    assert main([*SOFT, "--out", str(tmp_path / "s.h5"), "--plot", str(png)]) == 2
    assert "--plot" in capsys.readouterr().err and png.read_bytes() == b"old"
    assert not (tmp_path / "s.h5").exists()
    assert main([*SOFT, "--out", str(tmp_path / "s.h5"), "--plot", str(png), "--overwrite"]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_help_lists_the_exit_status():
    proc = run("--help")
    assert proc.returncode == 0 and "exit status" in proc.stdout and "3 diagram" in proc.stdout
