"""The command line: a real sweep, and one-line errors with exit status 2."""

import concurrent.futures as cf
import json
import os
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
    assert main(args + ["--no-transitions", "--overwrite"]) == 0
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
    assert "decompression (label changes between grid steps" in printed and "buckled -> straight" in printed
    assert "labels differ at" in printed


@pytest.mark.parametrize("args, word", [
    (["sweep", "--n", "10", "--k", "0.4", "--to", "3", "--step", "0.1", "--branches", "--branch-depth", "-1",
      "--out", "x.h5"], "--branch-depth"),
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
     "--transition-tol 0.5 must lie in [1e-10, 0.1] D"),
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
    (["sweep", "--n", "10", "--k", "0.4", "--to", "3", "--step", "0.1", "--out", "x.png"],
     "--out 'x.png' would be an HDF5 file named as a .png file: give it the suffix .h5"),
    (["diagram", "--n", "10", "--k", "0.4", "--to", "3", "--step", "0.1", "--out", "x.traj"],
     "--out 'x.traj' would be an HDF5 file named as a .traj file"),
])
def test_bad_arguments_exit_2_with_one_line(args, word, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "ase_bubbles.cli", *args], capture_output=True, text=True,
                          cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0]
    assert not (tmp_path / "x.h5").exists() and not (tmp_path / "x.png").exists()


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
    from ase_bubbles.protocol.diagram import diagram

    out = tmp_path / "d.h5"
    with cf.ThreadPoolExecutor(1) as threads:  # no spawned interpreter to start
        diagram("soft", 4, [0.2, 0.4], to=3.8, step=0.1, out=str(out), executor=threads, optimizer="lbfgs")
    assert main(["plot", str(out), "--out", str(tmp_path / "d.png")]) == 0
    assert "diagram picture" in capsys.readouterr().out
    assert (tmp_path / "d.png").read_bytes()[:4] == b"\x89PNG"
def test_version():
    from ase_bubbles import __version__

    proc = run("--version")
    assert proc.returncode == 0 and proc.stdout.strip() == f"ase-bubbles {__version__}"


def test_every_default_is_shown_in_help():
    """Each option with a value to show (not None, not a flag, not required) names it in --help."""
    import argparse

    from ase_bubbles.cli import build_parser

    parser = build_parser()
    subparsers = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    checked = 0
    for name, sub in subparsers.choices.items():
        text = " ".join(sub.format_help().split())
        for action in sub._actions:
            if (not action.option_strings or action.required or action.default is None
                    or action.default is False or action.default is argparse.SUPPRESS):
                continue
            shown = {str(action.default)} | ({f"{action.default:g}"} if isinstance(action.default, float) else set())
            assert any(f"default: {v})" in text or f"default {v}" in text for v in shown), (name, action.dest)
            checked += 1
    assert checked > 20


@pytest.mark.parametrize("args, word", [
    (["--model", "mw", "--law", "hertz"], "--law"),
    (["--model", "soft", "--forces", "gradient"], "--forces"),
    (["--rpm", "1800", "--k", "0.4", "--density", "0.9", "--diameter", "3", "--stiffness", "1"], "not both"),
    (["--density", "0.9", "--k", "0.4"], "--density"),
    (["--model", "soft", "--rpm", "1800", "--density", "0.9", "--diameter", "3"], "stiffness"),
    (["--model", "soft", "--rpm", "1800", "--density", "1.2", "--diameter", "3", "--stiffness", "1"],
     "flung outwards"),
    (["--model", "soft", "--n", "4"], "--k"),
])
def test_model_options_and_lab_trap_are_checked_before_any_work(args, word, tmp_path):
    base = ["sweep", "--n", "4", "--to", "3.5", "--step", "0.1", "--out", "x.h5"]
    proc = subprocess.run([sys.executable, "-m", "ase_bubbles.cli", *base, *args], capture_output=True,
                          text=True, cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0], proc.stderr
    assert not (tmp_path / "x.h5").exists()


def test_forces_option_reaches_the_calculator(tmp_path):
    out = tmp_path / "g.h5"
    assert main(["sweep", "--model", "mw", "--n", "3", "--k", "0.4", "--to", "2.9", "--step", "0.05",
                 "--forces", "gradient", "--no-transitions", "--out", str(out), "--no-progress"]) == 0
    assert read_sweep(out)[1]["param_forces"] == "gradient"


def test_rpm_gives_the_lab_trap_ratio(tmp_path):
    """The paper's lathe numbers with a bead stiffness of 0.1 N/m: k/k_b = 0.049226 / 0.1 by hand."""
    out = tmp_path / "lab.h5"
    assert main(["sweep", "--model", "soft", "--n", "4", "--rpm", "1800", "--density", "0.900", "--diameter", "3",
                 "--stiffness", "0.1", "--to", "3.8", "--step", "0.1", "--no-transitions", "--out", str(out),
                 "--no-progress"]) == 0
    assert read_sweep(out)[1]["k"] == pytest.approx(0.49226, rel=1e-4)


def test_lab_command_prints_the_conversion():
    proc = run("lab", "--model", "soft", "--rpm", "1800", "--density", "0.9", "--diameter", "3",
               "--stiffness", "0.1", "--length", "40.7")
    assert proc.returncode == 0, proc.stderr
    assert "k = delta rho V omega^2 = 0.049226 N/m" in proc.stdout
    assert "k/k_b = 0.49226" in proc.stdout and "= 13.567 D" in proc.stdout
    back = run("lab", "--model", "soft", "--ratio", "0.49226", "--density", "0.9", "--diameter", "3",
               "--stiffness", "0.1")
    assert "(1800 rpm)" in back.stdout


def test_warnings_are_one_line_naming_L(tmp_path):
    """Two touching bubbles in a stiff trap squeezed to L = 1.4 D pass the MW validity bound."""
    proc = subprocess.run([sys.executable, "-m", "ase_bubbles.cli", "sweep", "--model", "mw", "--n", "2",
                           "--k", "5", "--to", "1.4", "--step", "0.1", "--no-transitions", "--no-progress",
                           "--out", "w.h5"], capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("ase-bubbles: warning: Morse-Witten contact force") and "at L = " in lines[0]
    assert "warnings.warn" not in proc.stderr and ".py:" not in proc.stderr


def test_export_extxyz_reads_back_with_true_sizes(tmp_path):
    import ase.io

    from ase_bubbles.aseio import restore

    out = tmp_path / "r.h5"
    assert main(["sweep", "--model", "soft", "--n", "5", "--k", "0.3", "--to", "4.6", "--step", "0.1",
                 "--no-transitions", "--out", str(out), "--no-progress"]) == 0
    assert main(["export", str(out)]) == 0
    data, attrs = read_sweep(out)
    frames = ase.io.read(str(tmp_path / "r.extxyz"), ":")
    assert len(frames) == len(data["length"])
    for s, frame in enumerate(frames):
        np.testing.assert_allclose(frame.arrays["radius"], 0.5)             # diameter 1 D
        assert frame.info["L"] == pytest.approx(data["length"][s]) == pytest.approx(frame.cell[2, 2])
        assert frame.info["structure"] == data["structure"][s]
        assert frame.info["cap_force_bottom"] == pytest.approx(data["cap_force"][s, 0], rel=1e-9, abs=1e-15)
        assert frame.info["cap_force_top"] == pytest.approx(data["cap_force"][s, 1], rel=1e-9, abs=1e-15)
        np.testing.assert_allclose(frame.positions, data["positions"][s], atol=1e-8)
        restore(frame)                                   # the file holds the calculator's share; + the trap's
        assert frame.get_potential_energy() == pytest.approx(data["energy"][s], rel=1e-7, abs=1e-12)
        assert json.loads(frame.info["trap"])["kwargs"]["k"] == pytest.approx(0.3)
    assert main(["export", str(out), "--out", str(out)]) == 2                  # never over its input


def test_view_builds_the_ase_gui_command(tmp_path, capsys):
    import shlex

    traj = tmp_path / "r.traj"
    assert main(["sweep", "--model", "soft", "--n", "3", "--k", "0.3", "--to", "2.9", "--step", "0.1",
                 "--no-transitions", "--out", str(tmp_path / "r.h5"), "--traj", str(traj), "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["view", str(traj), "--dry-run"]) == 0
    command = shlex.split(capsys.readouterr().out)
    assert command[:4] == [sys.executable, "-m", "ase", "gui"]
    assert "--rotations=90y" in command                                     # side-on: z left to right
    config = command[command.index("--configfile") + 1]
    assert config.endswith("gui.ini") and "covalent_radii = {'X': 0.5}" in open(config).read()
    assert command[-1] == str(traj)
    assert main(["view", str(tmp_path / "missing.traj"), "--dry-run"]) == 2
    (tmp_path / "notes.txt").write_text("not a structure\n")
    assert main(["view", str(tmp_path / "notes.txt"), "--dry-run"]) == 2       # named, not a traceback


def test_diagram_checks_the_model_options_too(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "ase_bubbles.cli", "diagram", "--model", "soft", "--forces",
                           "gradient", "--n", "3", "--k", "0.4", "--to", "2.9", "--step", "0.05", "--out", "d.h5"],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2 and "--forces" in proc.stderr and not (tmp_path / "d.h5").exists()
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


@pytest.mark.parametrize("args, words", [
    (["--rpm", "1e6", "--diameter", "3", "--surface-tension", "35"], ["k/γ = 4.42e+06", "--rpm 1e+06 given"]),
    (["--rpm", "300", "--diameter", "3000", "--surface-tension", "35"], ["--diameter 3000 looks given in µm"]),
    (["--rpm", "300", "--diameter", "3", "--surface-tension", "0.035"],
     ["--surface-tension 0.035 looks given in N/m, not mN/m"]),
])
def test_lab_warns_in_one_line_naming_the_option_that_looks_off(args, words, capsys):
    assert main(["lab", "--density", "0.0012", *args]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ase-bubbles: warning: k/γ = "), err
    assert all(word in err[0] for word in words), err[0]


@pytest.mark.parametrize("args, message", [
    (["--rpm", "1e300"], "--rpm (rotation rate, rpm) must lie in [0, 1e+07], got 1e+300"),
    (["--ratio", "1e300"], "--ratio (k/γ; at most 1e+07 rpm for these inputs) must lie in [0, 4.41529e+08]"),
    (["--rpm", "300", "--length", "1e300"], "--length (mm) must lie in (0, 1e+06], got 1e+300"),
])
def test_lab_refuses_overflowing_inputs_naming_the_option(args, message, capsys):
    assert main(["lab", "--density", "0.0012", "--diameter", "3", "--surface-tension", "35", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"ase-bubbles: error: {message}"), err


SW = ["sweep", "--model", "soft", "--n", "4", "--k", "0.4", "--to", "3.5", "--step", "0.1", "--no-progress"]
DG = ["diagram", "--model", "soft", "--n", "3", "--k", "0.2,0.3", "--to", "2.8", "--step", "0.1", "--no-progress",
      "--workers", "1"]


@pytest.mark.parametrize("args, message", [
    (SW + ["--bifurcations", "--step", "1e-7", "--to", "3.99999"],
     "--step 1e-07 is below the bifurcation bracket 1e-06 D that --bifurcations uses; use --step >= 1e-06"),
    (SW + ["--branches", "--step", "1e-7", "--to", "3.99999"],
     "--step 1e-07 is below the bifurcation bracket 1e-06 D that --branches uses; use --step >= 1e-06"),
    (DG + ["--bifurcations", "--step", "1e-7", "--to", "2.99999"],
     "--step 1e-07 is below the bifurcation bracket 1e-06 D that --bifurcations uses"),
    (SW + ["--transition-tol", "1e-300"], "--transition-tol 1e-300 must lie in [1e-10, 0.1] D"),
    (DG + ["--min-step", "0.2"], "--min-step 0.2 must lie in [1e-10, 0.1] D"),
], ids=["sweep-bifurcations", "sweep-branches", "diagram-bifurcations", "transition-tol", "min-step"])
def test_brackets_against_the_step_name_the_options(args, message, tmp_path, capsys):
    """Issue 20: `SW --bifurcations --step 1e-7` said `bifurcation_tol (D) must lie in (0, 1e-07]`: no such option."""
    assert main(args + ["--out", str(tmp_path / "x.h5")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"ase-bubbles: error: {message}"), err
    assert not (tmp_path / "x.h5").exists()


def test_diagram_transition_bracket_defaults_to_the_step_if_smaller(tmp_path):
    """A diagram with --step below the default bracket 0.002 D ran into `transition_tol` before: as a sweep,
    the bracket is the step then."""
    from ase_bubbles.cli import _transition_tol, build_parser

    args = build_parser().parse_args(DG + ["--step", "0.001", "--out", "x.h5"])
    assert _transition_tol(args) == 0.001
    args = build_parser().parse_args(DG + ["--out", "x.h5"])
    assert _transition_tol(args) == 0.002


def test_export_names_the_file_and_what_it_is(tmp_path, capsys):
    """Issue 20: `export notes.txt`/`zero.h5`/`sweep.traj` said "file signature not found" (h5py's words)."""
    from ase.io import write

    from ase_bubbles import make_chain

    (tmp_path / "notes.txt").write_text("my notes\n")
    (tmp_path / "zero.h5").write_bytes(b"")
    write(tmp_path / "sweep.traj", make_chain(3))
    expected = {"notes.txt": "notes.txt is not an HDF5 file, not a sweep or diagram file (9 bytes)",
                "zero.h5": "zero.h5 is empty (0 bytes), not a sweep or diagram file",
                "sweep.traj": "sweep.traj is an ASE trajectory (open it with ase gui), not a sweep or diagram file"}
    for name, message in expected.items():
        path = tmp_path / name
        assert main(["export", str(path), "--out", str(tmp_path / "x.extxyz")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"ase-bubbles: error: {tmp_path / message}"), err
    assert not (tmp_path / "x.extxyz").exists()


@pytest.mark.parametrize("rotations", ["garbage", "90", "x", "90q", "90y,", "infx"])
def test_view_rotations_are_checked_naming_the_option(rotations, tmp_path, capsys):
    """Issue 20: `view --rotations garbage` said "substring not found" (ase.utils.rotate's index())."""
    (tmp_path / "r.traj").write_bytes(b"")
    assert main(["view", str(tmp_path / "r.traj"), f"--rotations={rotations}", "--dry-run"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"ase-bubbles: error: --rotations {rotations!r} is not an ase gui rotation: give comma-separated "
                   "angles in degrees, each followed by its axis x, y or z (e.g. 90y or -90x,30z)"], err


def test_view_takes_negative_and_several_rotations(tmp_path, capsys):
    import shlex

    from ase.io import write

    from ase_bubbles import make_chain

    write(tmp_path / "r.traj", make_chain(3))
    assert main(["view", str(tmp_path / "r.traj"), "--rotations=-90x,30z", "--dry-run"]) == 0
    assert "--rotations=-90x,30z" in shlex.split(capsys.readouterr().out)   # '=': ase gui's parser takes it


@pytest.mark.skipif(os.name != "posix" or sys.platform == "darwin", reason="X11 systems only")
def test_view_without_a_display_is_one_line_exit_2(tmp_path, monkeypatch, capsys):
    """Issue 20: without $DISPLAY ase gui printed its usage text and a TclError."""
    import subprocess as sp

    from ase.io import write

    from ase_bubbles import make_chain

    write(tmp_path / "r.traj", make_chain(3))
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.setattr(sp, "run", lambda *a, **k: pytest.fail("ase gui was started"))
    assert main(["view", str(tmp_path / "r.traj")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ase-bubbles: error: view needs a display for the ase gui window "
                                               "and $DISPLAY is not set"), err


def test_demo_outdir_that_is_a_file_is_named(tmp_path, capsys):
    """Issue 20: `demo --outdir notes.txt` said `[Errno 17] File exists`."""
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes\n")
    assert main(["demo", "--outdir", str(notes), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"ase-bubbles: error: --outdir {notes} is a file, not a folder"], err
    assert main(["demo", "--outdir", str(notes / "sub"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"ase-bubbles: error: --outdir {notes / 'sub'}: cannot create the "
                                               "folder ("), err   # (Not a directory) on Linux
    assert notes.read_text() == "my notes\n"


def test_branches_text_says_what_a_set_aside_branch_is():
    """A branch whose stored bifurcation index is -1 (a state the default path set aside) is not
    described by the parent's last bifurcation (what index -1 of its list is)."""
    from ase_bubbles.cli import branches_text
    from ase_bubbles.protocol.branches import Branch

    main_path = {"length": np.array([6.0, 5.5, 5.0]), "structure": np.array(["zipper"] * 3, dtype=object),
                 "bifurcation_kind": np.array(["pitchfork", "fold"], dtype=object),
                 "bifurcation_length": np.array([5.75, 5.147807])}
    tree = [Branch(0, -1, -1, 0, 0, main_path),
            Branch(1, 0, 0, +1, 1, {"length": np.array([5.5, 5.0]), "structure": np.array(["doublet", "zipper"])}),
            Branch(2, 0, -1, 0, 1, {"length": np.array([5.0]), "structure": np.array(["2-2-0-A"])})]
    lines = branches_text(tree).splitlines()
    assert lines[0] == "2 branches besides the main path"
    assert lines[1] == "  branch 1: from branch 0's pitchfork at 5.750000 (+mode), L 5.500 -> 5.000: doublet -> zipper"
    assert lines[2] == "  branch 2: set aside by branch 0's default path at L = 5.000000, L 5.000 -> 5.000: 2-2-0-A"


def test_lab_prints_what_the_experiment_defines_without_a_stiffness(capsys):
    """The paper's lathe (hard polypropylene beads: no surface tension): k in N/m and L/D, computed here
    from k = Δρ V ω² with V = πD³/6, and the ratio asked for only with the model's stiffness."""
    import math

    assert main(["lab", "--rpm", "1800", "--density", "0.9", "--diameter", "3", "--length", "40.7"]) == 0
    out = capsys.readouterr().out
    k = (998.0 - 900.0) * math.pi / 6 * 3e-3 ** 3 * (2 * math.pi * 1800 / 60) ** 2
    assert f"k = delta rho V omega^2 = {k:.5g} N/m" in out and f"= {40.7 / 3:.5g} D" in out
    assert "water" in out and "give --surface-tension (mN/m)" in out and "k/gamma =" not in out
    assert main(["lab", "--ratio", "0.4", "--density", "0", "--diameter", "3"]) == 2
    assert "--ratio needs --surface-tension" in capsys.readouterr().err
