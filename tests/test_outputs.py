"""Output files under stress: a full disk or a file size limit, a second writer, files that exist.

The size limit is real (``resource.setrlimit(RLIMIT_FSIZE)`` in a subprocess: every write past it
fails with EFBIG, "File too large", as a full disk fails with ENOSPC); so is the second writer (a
subprocess holding the output's lock).  docs/reliability.md lists each case.
"""

import os
import signal
import subprocess
import sys
import warnings

import h5py
import numpy as np
import pytest

from ase_bubbles.calculators import ModelValidityWarning
from ase_bubbles.caps import cap_separation
from ase_bubbles.cli import main
from ase_bubbles.protocol.diagram import read_diagram
from ase_bubbles.protocol.sweep import sweep
from ase_bubbles.storage import (OutputError, OutputLockedError, atomic_write, lock_path, output_lock,
                                 read_sweep)
from ase_bubbles.system import make_system

posix = pytest.mark.skipif(os.name != "posix", reason="POSIX resource limits and file locks")

SW = ["sweep", "--model", "soft", "--n", "4", "--k", "0.4", "--to", "3.5", "--step", "0.1", "--no-progress"]
DG = ["diagram", "--model", "soft", "--n", "3", "--to", "2.8", "--step", "0.05", "--no-progress", "--workers", "1",
      "--optimizer", "lbfgs"]


def _cli(args, cwd, limit=None):
    """Run ``ase-bubbles args`` in a subprocess, with a file size limit (bytes) if given."""
    def limited():
        if limit is not None:
            import resource

            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "-m", "ase_bubbles.cli", *args], cwd=cwd, capture_output=True,
                          text=True, env=env, preexec_fn=limited, timeout=300)


def _one_error_line(proc):
    lines = proc.stderr.strip().splitlines()
    assert "Traceback" not in proc.stderr and "Segmentation" not in proc.stderr, proc.stderr
    errors = [line for line in lines if line.startswith("ase-bubbles: error:")]
    assert len(errors) == 1, proc.stderr
    return errors[0]


def _temporaries(folder):
    return [name for name in os.listdir(folder) if name.endswith(".tmp") or name.endswith(".lock")]


@posix
@pytest.mark.parametrize("existing", [False, True], ids=["new-file", "existing-file-kept"])
def test_a_sweep_past_the_file_size_limit_ends_with_one_line_and_exit_4(existing, tmp_path):
    out = tmp_path / "u.h5"
    if existing:
        out.write_bytes(b"an older result")
    proc = _cli([*SW, "--n", "6", "--to", "3", "--step", "0.01", "--out", "u.h5", "--overwrite"], tmp_path,
                limit=24 * 1024)
    assert proc.returncode == 4, proc.stderr
    line = _one_error_line(proc)
    assert "cannot write u.h5: File too large" in line and "the run stopped after" in line
    assert ("the old u.h5 kept" in line) == existing
    assert out.exists() == existing and (not existing or out.read_bytes() == b"an older result")
    assert not _temporaries(tmp_path)  # no hidden temporary, no lock file left


@posix
def test_a_scene_past_the_file_size_limit_ends_with_one_line_and_exit_4(tmp_path):
    scene = os.path.join(os.path.dirname(__file__), "..", "examples", "scenes", "gravity_column.toml")
    proc = _cli(["run", os.path.abspath(scene), "--outdir", "sc", "--no-progress"], tmp_path, limit=8 * 1024)
    assert proc.returncode == 4, proc.stderr
    line = _one_error_line(proc)
    assert "cannot write sc/gravity_column" in line and "File too large" in line
    # the HDF5 file is written last: never marked complete while the trajectory or a picture is missing
    assert not (tmp_path / "sc" / "gravity_column.h5").exists()
    assert not _temporaries(tmp_path / "sc")


@posix
def test_a_diagram_past_the_file_size_limit_keeps_a_resumable_file(tmp_path):
    ks = ["--k", "0.2,0.3,0.4,0.5"]
    # sizes of the files of one and two columns, to put the limit between two and three
    sizes = []
    for i, k in enumerate(("0.2", "0.2,0.3")):
        assert _cli([*DG, "--k", k, "--out", f"s{i}.h5"], tmp_path).returncode == 0
        sizes.append(os.path.getsize(tmp_path / f"s{i}.h5"))
    limit = sizes[1] + (sizes[1] - sizes[0]) // 2
    proc = _cli([*DG, *ks, "--out", "d.h5"], tmp_path, limit=limit)
    assert proc.returncode == 4, proc.stderr
    line = _one_error_line(proc)
    assert "cannot write d.h5: File too large" in line and "resume" in line
    kept = read_diagram(str(tmp_path / "d.h5"))
    assert [c.k for c in kept.columns] == [0.2, 0.3] and not kept.attrs["complete"]
    # without the limit the same command resumes and finishes; the file equals an uninterrupted run's
    assert _cli([*DG, *ks, "--out", "d.h5"], tmp_path).returncode == 0
    assert _cli([*DG, *ks, "--out", "whole.h5"], tmp_path).returncode == 0
    assert (tmp_path / "d.h5").read_bytes() == (tmp_path / "whole.h5").read_bytes()


def _small_sweep(**kwargs):
    return sweep(make_system("soft", 4, 0.4), to=3.6, step=0.1, optimizer="lbfgs", transition_tol=None, **kwargs)


def test_a_picture_that_cannot_be_written_leaves_the_hdf5_file_incomplete(tmp_path):
    h5 = str(tmp_path / "r.h5")

    def full_disk(data, attrs, path):
        raise OutputError(path, "No space left on device")

    with pytest.raises(OutputError) as info:
        _small_sweep(h5=h5, pictures=[(str(tmp_path / "r.png"), full_disk)], checkpoint_seconds=1e-9)
    assert f"cannot write {tmp_path / 'r.png'}: No space left on device" in str(info.value)
    data, attrs = read_sweep(h5)  # the last checkpoint: every step, not complete
    assert not attrs["complete"] and len(data["length"]) == 5
    assert f"{h5} holds 5 steps, complete = False" in str(info.value)


def test_write_errors_name_the_users_file_not_the_temporary(tmp_path):
    missing = str(tmp_path / "no-such-folder" / "x.extxyz")
    with pytest.raises(OutputError, match=r"cannot write .*no-such-folder/x.extxyz: No such file") as info:
        with atomic_write(missing):
            pass
    assert ".tmp" not in str(info.value)
    with pytest.raises(OutputError, match=r"cannot write .*y.png: No space left on device"):
        with atomic_write(str(tmp_path / "y.png")):
            raise OSError(28, "No space left on device")
    assert not os.listdir(tmp_path)


_HOLDER = """
import sys, time
from ase_bubbles.storage import output_lock
with output_lock(sys.argv[1]):
    print("locked", flush=True)
    sys.stdin.read()
"""


@pytest.fixture
def held(tmp_path):
    """A second process holding the lock of ``tmp_path/run.h5``: yields (path, pid)."""
    path = str(tmp_path / "run.h5")
    proc = subprocess.Popen([sys.executable, "-c", _HOLDER, path], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().strip() == "locked"
    yield path, proc
    proc.kill()
    proc.wait()


@posix
def test_a_second_writer_refuses_at_once_naming_the_file_and_the_process(held, tmp_path):
    path, proc = held
    with pytest.raises(OutputLockedError, match=rf"{path} is being written by another run \(process {proc.pid} "):
        _small_sweep(h5=path)
    assert not os.path.exists(path)
    from ase_bubbles.protocol.diagram import diagram

    with pytest.raises(OutputLockedError, match=str(proc.pid)):
        diagram("soft", 3, [0.2], to=2.9, step=0.05, out=path, workers=1)
    (tmp_path / "s.h5").write_bytes(b"")
    for args in (["export", str(tmp_path / "s.h5"), "--out", path], [*SW, "--out", path],
                 ["diagram", *DG[1:], "--k", "0.2", "--out", path]):
        proc_cli = _cli(args, tmp_path)
        assert proc_cli.returncode == 2 and "is being written by another run" in _one_error_line(proc_cli)


@posix
def test_a_killed_writers_lock_does_not_block(held):
    path, proc = held
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert os.path.exists(lock_path(path))  # left behind by the kill, but the kernel dropped the lock
    result = _small_sweep(h5=path)
    assert read_sweep(path)[1]["complete"] and len(result.length) == 5
    assert not os.path.exists(lock_path(path))


def test_the_lock_is_reentrant_and_removed_at_the_end(tmp_path):
    path = str(tmp_path / "a.h5")
    with output_lock(path, None, path):
        with output_lock(path):
            assert os.path.exists(lock_path(path))
        assert os.path.exists(lock_path(path))
    assert not os.path.exists(lock_path(path))


def test_sweep_refuses_an_existing_file_without_overwrite(tmp_path):
    h5 = tmp_path / "r.h5"
    h5.write_bytes(b"precious")
    with pytest.raises(ValueError, match="r.h5' exists.*overwrite"):
        _small_sweep(h5=str(h5))
    assert h5.read_bytes() == b"precious"
    _small_sweep(h5=str(h5), overwrite=True)
    assert read_sweep(str(h5))[1]["complete"]


@pytest.fixture(scope="module")
def sweep_file(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("exported") / "sweep.h5")
    _small_sweep(h5=path)
    return path


@pytest.mark.parametrize("case", ["default-extxyz", "hdf5-out", "picture"])
def test_export_and_plot_never_replace_a_file_without_overwrite(case, sweep_file, tmp_path, capsys):
    folder = os.path.dirname(sweep_file)
    target = {"default-extxyz": os.path.join(folder, "sweep.extxyz"), "hdf5-out": str(tmp_path / "keep.h5"),
              "picture": str(tmp_path / "precious.png")}[case]
    with open(target, "wb") as f:
        f.write(b"the user's file")
    args = (["plot", sweep_file, "--out", target] if case == "picture" else
            ["export", sweep_file] + ([] if case == "default-extxyz" else ["--out", target]))
    assert main(args) == 2
    err = capsys.readouterr().err
    assert f"--out {target!r} exists" in err and "--overwrite" in err
    with open(target, "rb") as f:
        assert f.read() == b"the user's file"
    assert main([*args, "--overwrite"]) == 0
    with open(target, "rb") as f:
        assert f.read() != b"the user's file"
    os.unlink(target)


@pytest.mark.parametrize("command", ["plot", "export"])
def test_an_output_that_is_the_input_is_named_before_any_work(command, sweep_file, capsys):
    assert main([command, sweep_file, "--out", sweep_file, "--overwrite"]) == 2
    assert "is the input file" in capsys.readouterr().err
    assert read_sweep(sweep_file)[1]["complete"]  # untouched


@pytest.fixture(scope="module")
def above_the_pitchfork():
    """MW N = 10, k/γ = 0.45 on the default path at L = 5.6 D, just above a pitchfork whose branch is
    a state of its own (tests/test_branches.py): ``(L, positions)``."""
    atoms = make_system("mw", 10, 0.45)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelValidityWarning)
        sweep(atoms, to=5.6, step=0.05)
    return cap_separation(atoms), atoms.positions.copy()


def _tree_sweep(out, traj, start, **kwargs):
    atoms = make_system("mw", 10, 0.45, length=start[0])
    atoms.positions = start[1]
    kwargs = {"branches": {}, **kwargs}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelValidityWarning)
        return sweep(atoms, to=5.05, step=0.05, bifurcation_tol=1e-6, h5=out, traj=traj, **kwargs)


def _assert_same_record(a, b, where=""):
    """Two stored records equal: labels, counts and flags exactly, numbers to round-off (the resumed tree
    starts from a fresh calculator, the uninterrupted one from the main path's last state)."""
    assert sorted(a) == sorted(b), where
    for key in a:
        if isinstance(a[key], dict):
            _assert_same_record(a[key], b[key], f"{where}/{key}")
        elif np.asarray(a[key]).dtype.kind == "f":
            np.testing.assert_allclose(a[key], b[key], rtol=1e-9, atol=1e-10, err_msg=f"{where}/{key}")
        else:
            assert np.array_equal(a[key], b[key]), f"{where}/{key}"


def test_an_interrupted_branch_tree_is_incomplete_and_the_same_command_builds_it(above_the_pitchfork, tmp_path,
                                                                                 monkeypatch):
    import ase_bubbles.protocol.sweep as sweep_module

    out, traj = str(tmp_path / "tree.h5"), str(tmp_path / "tree.traj")

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep_module, "branch_tree", interrupted)
    with pytest.raises(KeyboardInterrupt):
        _tree_sweep(out, traj, above_the_pitchfork)
    data, attrs = read_sweep(out)
    assert not attrs["complete"] and "branches" not in data and len(data["length"]) == 12
    assert attrs["kind"] == "sweep" and attrs["branch_depth"] == 1 and attrs["main_path_complete"]
    monkeypatch.undo()
    # the same call again: no --overwrite needed, the main path is read, the tree built from it
    resumed = _tree_sweep(out, traj, above_the_pitchfork)
    assert resumed.resumed and len(resumed.frames) == 12 and len(resumed.tree) == 2
    data, attrs = read_sweep(out)
    assert attrs["complete"] and attrs["kind"] == "sweep" and "coexisting_count" in data
    assert len(data.get("branches", {})) == len(resumed.tree) - 1
    with h5py.File(out) as h5:
        assert h5.attrs["kind"] == "sweep" and h5.attrs["branch_width"] == 8
    # ... and equals an uninterrupted run's file
    whole = _tree_sweep(str(tmp_path / "whole.h5"), str(tmp_path / "whole.traj"), above_the_pitchfork)
    assert not whole.resumed
    _assert_same_record(read_sweep(str(tmp_path / "whole.h5"))[0], data)
    # a complete file is not resumed: it is replaced only with overwrite
    with pytest.raises(ValueError, match="exists"):
        _tree_sweep(out, traj, above_the_pitchfork)
    # nor is an interrupted one of other settings
    monkeypatch.setattr(sweep_module, "branch_tree", interrupted)
    with pytest.raises(KeyboardInterrupt):
        _tree_sweep(out, traj, above_the_pitchfork, overwrite=True)
    monkeypatch.undo()
    with pytest.raises(ValueError, match="exists"):
        _tree_sweep(out, traj, above_the_pitchfork, branches={"width": 2})


def test_the_cli_resumes_an_interrupted_branch_tree_and_its_file_has_its_kind(tmp_path, capsys, monkeypatch):
    import ase_bubbles.protocol.sweep as sweep_module

    out = str(tmp_path / "t.h5")

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep_module, "branch_tree", interrupted)
    assert main([*SW, "--branches", "--out", out]) == 130
    assert not read_sweep(out)[1]["complete"]
    monkeypatch.undo()
    capsys.readouterr()
    assert main([*SW, "--branches", "--out", out]) == 0  # the same command, no --overwrite
    assert "the main path (6 steps) of the interrupted run read" in capsys.readouterr().out
    with h5py.File(out) as h5:
        assert h5.attrs["kind"] == "sweep" and h5.attrs["complete"] and "coexisting_count" in h5
    assert main([*SW, "--branches", "--out", out]) == 2  # complete now: kept without --overwrite
    assert "exists" in capsys.readouterr().err


def test_sweep_branches_needs_the_bifurcations(tmp_path):
    with pytest.raises(ValueError, match="branches needs bifurcation_tol"):
        sweep(make_system("soft", 4, 0.4), to=3.5, step=0.1, branches={"depth": 1})
    with pytest.raises(ValueError, match="branches takes 'depth' and 'width'"):
        sweep(make_system("soft", 4, 0.4), to=3.5, step=0.1, bifurcation_tol=1e-6, branches={"dpeth": 1})
