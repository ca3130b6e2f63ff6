"""Reliability under kills and interrupts: real subprocesses, real signals (Linux /proc used to find them).

What is tried here and what must happen is tabulated in docs/reliability.md.
"""

import os
import signal
import subprocess
import sys
import time

import h5py
import pytest

from ase_bubbles.protocol.diagram import read_diagram
from ase_bubbles.storage import atomic_write, write_hdf5

linux = pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="needs Linux /proc")

#: A diagram whose two columns keep two workers busy for a few seconds each (MW N = 10).
DIAGRAM = ["diagram", "--model", "mw", "--n", "10", "--k", "0.3,0.4", "--to", "3", "--step", "0.05",
           "--workers", "2", "--no-progress"]


def _state(pid):
    """The /proc state letter of ``pid`` ('Z' zombie), or None if there is no such process."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return None


def _alive(pid):
    return _state(pid) not in (None, "Z", "X")


def _children(pid):
    """Pids of the living processes whose parent is ``pid``."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] not in "ZX":
                out.append(int(entry))
    return out


def _wait_for(condition, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.1)
    pytest.fail(f"timed out after {timeout} s waiting for {what}")


#: Two short columns (soft N = 5): shorter than the workers' start-up, so still running at a SIGINT sent then.
SHORT = ["diagram", "--model", "soft", "--n", "5", "--k", "0.3,0.4", "--to", "3.6", "--step", "0.1",
         "--optimizer", "lbfgs", "--transition-tol", "0.01", "--workers", "2", "--no-progress"]


def _start_diagram(out, tmp_path, new_session=False, args=DIAGRAM):
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    # SIGINT at its default in the child, as in a terminal: a test run started in the background by a
    # non-interactive shell inherits SIGINT ignored, and Python then installs no KeyboardInterrupt
    proc = subprocess.Popen([sys.executable, "-m", "ase_bubbles.cli", *args, "--out", str(out)], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True,
                            start_new_session=new_session,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    # the two workers and the resource tracker are children; wait until both workers run
    _wait_for(lambda: len(_children(proc.pid)) >= 3, 60, "the worker processes")
    return proc


@linux
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_workers_exit_when_the_parent_is_killed(sig, tmp_path):
    proc = _start_diagram(tmp_path / "d.h5", tmp_path)
    time.sleep(1.5)  # the workers are past their start-up and inside a column
    helpers = _children(proc.pid)
    assert len(helpers) >= 3
    proc.send_signal(sig)
    proc.wait(timeout=30)
    _wait_for(lambda: not any(_alive(pid) for pid in helpers), 20, f"the orphans {helpers} to exit")
    # nobody holds the caller's output pipes any more: reading them ends
    _, err = proc.stdout.read(), proc.stderr.read()
    proc.stdout.close(), proc.stderr.close()
    if sig == signal.SIGKILL:  # a shell shows 137 (128 + 9); nothing of the parent ran
        assert proc.returncode == -signal.SIGKILL
    else:  # SIGTERM: the workers stopped, the pool closed by the parent, the finished columns saved
        assert proc.returncode == 143, err
        assert err.strip().splitlines() == [
            f"ase-bubbles: terminated (SIGTERM); {tmp_path / 'd.h5'} holds every finished column: run the same "
            "command again to resume"]  # no "leaked semaphore objects" warning of the resource tracker, no traceback
        stored = read_diagram(str(tmp_path / "d.h5"))
        assert not stored.attrs["complete"] and all(c.data["converged"].all() for c in stored.columns)
        assert not [name for name in os.listdir(tmp_path) if name.endswith(".tmp")]


@linux
@pytest.mark.parametrize("group", [False, True], ids=["parent", "process-group"])
def test_sigint_saves_the_columns_that_finish_during_the_shutdown_wait(group, tmp_path):
    out = tmp_path / "d.h5"
    proc = _start_diagram(out, tmp_path, new_session=group, args=SHORT)
    time.sleep(0.5)  # the workers start up (> 1 s): both columns are queued to them, none has finished
    if group:  # Ctrl-C in a terminal: the whole process group; the workers leave it to the parent
        os.killpg(proc.pid, signal.SIGINT)
    else:
        proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    stored = read_diagram(str(out))
    assert stored.ks.tolist() == [0.3, 0.4]  # both columns were running: both are kept
    assert not stored.attrs["complete"]
    assert all(c.data["converged"].all() for c in stored.columns)
    assert not [name for name in os.listdir(tmp_path) if name.endswith(".tmp")]


#: Eight short columns on two workers.
MANY = [*SHORT[:6], "0.3:1.0:0.1", *SHORT[7:]]


@linux
@pytest.mark.parametrize("group", [False, True], ids=["parent", "process-group"])
def test_sigint_cancels_the_columns_not_started_and_waits_for_the_running_ones_only(group, tmp_path):
    """Issue 20 ("Ctrl-C"): with two workers a Ctrl-C "waited for the 5 running columns" and computed five:
    the process pool had moved three more into its call queue, where they count as running and can no
    longer be cancelled.  The pool now holds one column per worker: two run, the others are cancelled.
    The workers are stopped (SIGSTOP) while the signal is sent, so that no column can finish in between:
    the count does not depend on timing."""
    out = tmp_path / "d.h5"
    proc = _start_diagram(out, tmp_path, new_session=group, args=MANY)
    time.sleep(0.5)
    workers = [pid for pid in _children(proc.pid) if "resource_tracker" not in _command(pid)]
    assert len(workers) == 2
    for pid in workers:
        os.kill(pid, signal.SIGSTOP)
    time.sleep(1.0)  # the parent saves any column whose result was sent before the stop
    before = len(read_diagram(str(out)).columns)
    assert before <= 6  # columns are left to cancel
    if group:
        os.killpg(proc.pid, signal.SIGINT)
    else:
        proc.send_signal(signal.SIGINT)
    time.sleep(0.5)
    for pid in workers:
        os.kill(pid, signal.SIGCONT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert "waiting for the 2 running columns to finish" in err and "Traceback" not in err and "leaked" not in err
    stored = read_diagram(str(out))
    assert len(stored.columns) == before + 2 and not stored.attrs["complete"]  # `workers` after the signal
    assert all(c.data["converged"].all() for c in stored.columns)


def _command(pid):
    with open(f"/proc/{pid}/cmdline", "rb") as f:
        return f.read().replace(b"\0", b" ").decode()


_SCRIPT = """
import sys
from ase_bubbles.protocol.diagram import diagram

if __name__ == "__main__":
    diagram("mw", 10, [0.3, 0.4], to=3, step=0.05, workers=2, out=sys.argv[1])  # as DIAGRAM
"""


@linux
@pytest.mark.parametrize("how", ["cli-process-group", "cli-during-spawn", "python-script"])
def test_sigterm_stops_the_diagram_cleanly(how, tmp_path):
    """SIGTERM of the whole process group (`timeout`, systemd, Slurm send it so), of the parent as soon as
    its first worker exists (the second may be being spawned), and of a script calling diagram(): exit
    status 143, the finished columns saved, the pool closed by the parent (no leaked semaphores reported by
    the resource tracker), no traceback, no process left."""
    out = tmp_path / "d.h5"
    if how == "python-script":
        script = tmp_path / "run.py"
        script.write_text(_SCRIPT)
        proc = subprocess.Popen([sys.executable, str(script), str(out)], cwd=tmp_path, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        _wait_for(lambda: len(_children(proc.pid)) >= 3, 60, "the worker processes")
    elif how == "cli-during-spawn":
        proc = subprocess.Popen([sys.executable, "-m", "ase_bubbles.cli", *DIAGRAM, "--out", str(out)],
                                cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        _wait_for(lambda: len(_children(proc.pid)) >= 2, 60, "the resource tracker and a worker")
    else:
        proc = _start_diagram(out, tmp_path, new_session=True)
    if how != "cli-during-spawn":
        time.sleep(0.5)  # the workers start up: no column finishes for seconds (not waited for by a SIGTERM)
    helpers = _children(proc.pid)
    if how == "cli-process-group":
        os.killpg(proc.pid, signal.SIGTERM)
    else:
        proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "leaked" not in err and "Traceback" not in err
    if how.startswith("cli"):
        assert err.startswith("ase-bubbles: terminated (SIGTERM)")
    else:
        assert err == ""
    _wait_for(lambda: not any(_alive(pid) for pid in helpers), 20, f"the helpers {helpers} to exit")
    stored = read_diagram(str(out))
    assert not stored.attrs["complete"] and all(c.data["converged"].all() for c in stored.columns)


_PARENT = """
import multiprocessing, sys, time
from ase_bubbles.protocol.workers import exit_with_parent

def child(parent_pid):
    exit_with_parent(parent_pid, poll=0.2, kernel=False)  # the portable watchdog alone
    time.sleep(600)

if __name__ == "__main__":
    import os
    process = multiprocessing.get_context("spawn").Process(target=child, args=(os.getpid(),))
    process.start()
    print(process.pid, flush=True)
    time.sleep(600)
"""


@linux
def test_the_watchdog_thread_alone_ends_an_orphan(tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(_PARENT)
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True, cwd=tmp_path)
    child = int(proc.stdout.readline())
    _wait_for(lambda: _alive(child), 30, "the child")
    time.sleep(2.0)  # past its start-up: the watchdog runs
    proc.kill()
    proc.wait(timeout=30)
    _wait_for(lambda: not _alive(child), 20, "the orphaned child to exit")
    proc.stdout.close()


_KILLED_WRITER = """
import os, signal, sys
from ase_bubbles.storage import atomic_write
with atomic_write(sys.argv[1]) as tmp:
    with open(tmp, "w") as f:
        f.write("half a file")
    os.kill(os.getpid(), signal.SIGKILL)
"""


@pytest.mark.skipif(os.name != "posix", reason="POSIX process probe")
def test_sigkill_during_a_write_leaves_no_stale_temporary(tmp_path):
    path = tmp_path / "run.h5"
    write_hdf5(str(path), {"length": [1.0]}, {"complete": True})
    before = path.read_bytes()
    code = subprocess.run([sys.executable, "-c", _KILLED_WRITER, str(path)]).returncode
    assert code == -signal.SIGKILL
    stale = [name for name in os.listdir(tmp_path) if name.endswith(".tmp")]
    assert len(stale) == 1 and path.read_bytes() == before  # killed mid-write: the old file is intact
    write_hdf5(str(path), {"length": [1.0, 2.0]}, {"complete": True})  # the next write cleans up
    assert not [name for name in os.listdir(tmp_path) if name.endswith(".tmp")]
    with h5py.File(path) as h5:
        assert h5["length"].shape == (2,)


def test_a_live_writers_temporary_is_left_alone(tmp_path):
    path = tmp_path / "run.h5"
    with atomic_write(str(path)) as tmp:
        with open(tmp, "w") as f:
            f.write("in progress")
        write_hdf5(str(path), {"length": [1.0]}, {})  # another write of the same file meanwhile
        assert os.path.exists(tmp)


@pytest.mark.parametrize("call, words", [
    (lambda: _soft_sweep(maxstp=0.1), ["maxstp", "trust", "maxstep"]),
    (lambda: _soft_sweep(checkpoint_seconds=-1), ["checkpoint_seconds", "(0, inf)"]),
    (lambda: _soft_sweep(checkpoint_seconds=float("nan")), ["checkpoint_seconds"]),
    (lambda: _soft_sweep(until="x"), ["until", "callable"]),
    (lambda: _soft_sweep(fmax=1e-300), ["fmax", "1e-14"]),
    (lambda: _soft_sweep(transition_tol=1e-300), ["transition_tol", "1e-10"]),
    (lambda: _soft_sweep(trap_indices=[99]), ["RadialConfinement", "[99]", "4 bubbles"]),
    (lambda: _soft_sweep(cylinder_diameter=0.5),
     ["cylinder_diameter (D_c in D, wider than the largest bubble) must lie in (1, inf), got 0.5"]),
    (lambda: _soft_sweep(gravity=1e300), ["g (force per bubble, k_b*D or gamma*D) must lie in [0, 1], got 1e+300"]),
], ids=["optimiser-option", "checkpoint-negative", "checkpoint-nan", "until", "fmax-floor", "transition-tol-floor",
        "trap-indices", "cylinder-narrower-than-a-bubble", "gravity-beyond-the-models"])
def test_silently_accepted_or_late_failing_inputs_are_refused_before_any_work(call, words, monkeypatch):
    """Issue 20 ("silently ignored or accepted"): each refused with a ValueError naming the parameter and the
    allowed range or names, before the first relaxation (which would fail the test here)."""
    from ase_bubbles.protocol import continuation

    def no_work(*args, **kwargs):
        raise AssertionError("a relaxation ran before the input was checked")
    monkeypatch.setattr(continuation.Continuation, "attempt", no_work)
    with pytest.raises(ValueError) as info:
        call()
    assert all(word in str(info.value) for word in words), str(info.value)


def _soft_sweep(trap_indices=None, cylinder_diameter=None, gravity=None, **options):
    from ase_bubbles import RadialConfinement, make_system, sweep
    from ase_bubbles.gravity import Gravity

    atoms = make_system("soft", 4, 0.4, cylinder_diameter=cylinder_diameter)
    if trap_indices is not None:
        atoms.set_constraint(RadialConfinement(0.4, indices=trap_indices))
    if gravity is not None:
        atoms.set_constraint([*atoms.constraints, Gravity(gravity)])
    return sweep(atoms, to=3.5, step=0.1, **options)


def test_a_calculator_refuses_a_cylinder_narrower_than_its_largest_bubble():
    """The wall lives in the calculator: set on a chain by hand, it is refused at the first calculation."""
    from ase_bubbles import make_chain
    from ase_bubbles.calculators import MorseWitten, SoftSpheres

    for calc in (SoftSpheres(cylinder_diameter=1.5), MorseWitten(cylinder_diameter=1.0)):
        atoms = make_chain(3, diameters=[1.0, 2.0, 1.0] if isinstance(calc, SoftSpheres) else None)
        atoms.calc = calc
        with pytest.raises(ValueError, match=r"cylinder_diameter .* must lie in \((2|1), inf\)"):
            atoms.get_forces()


@pytest.mark.parametrize("model", ["soft", "mw"])
def test_the_cylinder_is_checked_once_per_system_and_again_after_a_change(model, monkeypatch):
    """Force calls that move the bubbles reuse the checked wall; new diameters, a new cell or a new
    ``cylinder_diameter`` are checked again, with the same error."""
    import numpy as np

    from ase_bubbles import make_system
    from ase_bubbles.calculators import base

    calls = []   # checks against the bubbles (the parameter alone is checked by set())
    check = base.check_cylinder_diameter
    monkeypatch.setattr(base, "check_cylinder_diameter",
                        lambda *a, **k: ("largest" in k and calls.append(k)) or check(*a, **k))
    atoms = make_system(model, 3, 0.4, length=2.9, cylinder_diameter=1.5)
    calc, start = atoms.calc, len(calls)
    for step in range(4):
        atoms.positions[:, 0] += 0.01 * (-1) ** step
        atoms.get_forces()
        calc.probe(atoms.positions + 0.001)
    assert len(calls) - start == 1            # once for the first calculation; moves and probes reuse it
    atoms.set_cell(atoms.cell.array * [[1.1], [1.1], [1.0]])
    atoms.get_forces()
    assert len(calls) - start == 2            # the cell moves the axis: checked again
    if model == "soft":                       # Morse–Witten bubbles are monodisperse
        atoms.arrays["diameters"] = np.array([1.0, 1.6, 1.0])
        with pytest.raises(ValueError, match=r"cylinder_diameter .* must lie in \(1.6, inf\), got 1.5"):
            atoms.get_forces()
        atoms.arrays["diameters"] = np.ones(3)
    calc.set(cylinder_diameter=0.9)
    with pytest.raises(ValueError, match=r"cylinder_diameter .* must lie in \(1, inf\), got 0.9"):
        atoms.get_forces()


def test_a_trap_on_missing_bubbles_names_them_in_get_forces_too():
    from ase_bubbles import RadialConfinement, make_system

    atoms = make_system("soft", 4, 0.4)
    atoms.set_constraint(RadialConfinement(0.4, indices=[1, 99]))
    with pytest.raises(ValueError, match=r"RadialConfinement indices \[99\] out of range for 4 bubbles"):
        atoms.get_forces()


def test_relax_names_the_optimiser_options_it_takes():
    from ase_bubbles import make_system, relax

    with pytest.raises(ValueError, match="'maxstp' not taken by the 'bfgs' optimiser.*alpha"):
        relax(make_system("soft", 4, 0.4), optimizer="bfgs", maxstp=0.1)


def test_read_diagram_of_a_text_file_names_the_file(tmp_path):
    from ase_bubbles.protocol.diagram import read_diagram

    notes = tmp_path / "notes.txt"
    notes.write_text("not a diagram")
    with pytest.raises(ValueError, match="notes.txt is not an HDF5 file"):
        read_diagram(str(notes))


@pytest.mark.parametrize("flag", ["--branch-depth", "--branch-width"])
def test_branch_options_without_branches_are_refused(flag, tmp_path, capsys):
    from ase_bubbles.cli import main

    with pytest.raises(SystemExit) as info:
        main(["sweep", "--model", "soft", "--n", "4", "--k", "0.4", "--to", "3.5", "--step", "0.1", "--no-progress",
              flag, "2", "--out", str(tmp_path / "s.h5")])
    assert info.value.code == 2 and f"{flag} needs --branches" in capsys.readouterr().err
    assert not (tmp_path / "s.h5").exists()


@pytest.mark.skipif(os.name != "posix", reason="needs a pseudo-terminal")
def test_a_hundred_thousand_bubbles_show_progress_before_the_first_step(tmp_path):
    """N = 100 000 (a scene; 6 s a step): the progress bar is drawn on the terminal before the first
    step is done — 0/5 — not only once the work is over.  The run is killed after that line."""
    import fcntl
    import pty
    import select
    import struct
    import termios

    scene = tmp_path / "big.toml"
    scene.write_text('name = "big"\n[bubbles]\nn = 100000\nmodel = "soft"\n[confinement]\ntrap = 0.4\n'
                     '[protocol]\nkind = "compress"\nto = 99999.8\nstep = 0.05\n[outputs]\nh5 = "{name}.h5"\n')
    pid, fd = pty.fork()
    if pid == 0:  # the child: a terminal 120 columns wide, as a user's
        os.chdir(tmp_path)
        os.environ.update(OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
        os.execv(sys.executable, [sys.executable, "-m", "ase_bubbles.cli", "run", str(scene)])
    fcntl.ioctl(fd, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))
    seen = b""
    try:
        deadline = time.monotonic() + 120
        while b"step/s" not in seen and b"/5 [" not in seen and time.monotonic() < deadline:
            ready, _, _ = select.select([fd], [], [], 1.0)
            if ready:
                try:
                    seen += os.read(fd, 4096)
                except OSError:
                    break
    finally:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        os.close(fd)
    first = seen.replace(b"\r", b"\n").decode(errors="replace").strip().splitlines()
    bars = [line for line in first if "/5 [" in line]
    assert bars, seen
    assert "0/5 [" in bars[0] and "soft N=100000" in bars[0]
