"""Stability diagrams: parallel columns, resumable files, executors (processes, threads, dask)."""

import concurrent.futures as cf

import h5py
import numpy as np
import pytest

from ase_bubbles.protocol.diagram import Diagram, diagram, parse_range, read_diagram, run_column
from ase_bubbles.protocol.settings import SweepSettings
from ase_bubbles.protocol.sweep import sweep
from ase_bubbles.system import make_system

SMALL = dict(model="soft", n=5, to=3.6, step=0.1, optimizer="lbfgs", transition_tol=0.01)


def test_parse_range():
    np.testing.assert_allclose(parse_range("0.02:0.8:0.04"), 0.02 + 0.04 * np.arange(20))
    np.testing.assert_allclose(parse_range("0.1,0.4"), [0.1, 0.4])
    for bad in ("0.1:0.05:0.01", "a:b", "0.1:0.5:0", "nan"):
        with pytest.raises(ValueError, match="k"):
            parse_range(bad)


def test_columns_equal_single_sweeps_and_file_round_trip(tmp_path):
    out = str(tmp_path / "d.h5")
    with cf.ThreadPoolExecutor(2) as pool:
        result = diagram(ks=[0.2, 0.5], out=out, executor=pool, **SMALL)
    assert result.ks.tolist() == [0.2, 0.5]
    atoms = make_system("soft", 5, 0.5)
    single = sweep(atoms, to=3.6, step=0.1, optimizer="lbfgs", transition_tol=0.01)
    np.testing.assert_allclose(result.columns[1].data["cap_force"], single.cap_force, rtol=1e-9, atol=1e-12)
    assert list(result.columns[1].data["structure"]) == list(single.structure)
    stored = read_diagram(out)
    assert stored.attrs["complete"] and stored.attrs["model"] == "soft" and stored.attrs["n"] == 5
    assert stored.ks.tolist() == [0.2, 0.5]
    np.testing.assert_allclose(stored.columns[0].data["transition_length"],
                               result.columns[0].data["transition_length"])


class CountingExecutor(cf.ThreadPoolExecutor):
    def __init__(self):
        super().__init__(1)
        self.submitted = []

    def submit(self, fn, *args, **kwargs):
        self.submitted.append(args[1])
        return super().submit(fn, *args, **kwargs)


def test_resume_skips_finished_columns(tmp_path):
    out = str(tmp_path / "d.h5")
    with CountingExecutor() as first:
        diagram(ks=[0.3], out=out, executor=first, **SMALL)
    with CountingExecutor() as second:
        result = diagram(ks=[0.3, 0.6], out=out, executor=second, **SMALL)
    assert second.submitted == [0.6]
    assert result.ks.tolist() == [0.3, 0.6]
    with pytest.raises(ValueError, match="made with --step 0.1"):
        diagram(ks=[0.3], out=out, **{**SMALL, "step": 0.2})


class SecondFails(cf.ThreadPoolExecutor):
    """Runs the first column; the second ends with ``exc`` before it runs (a kill, a lost worker)."""

    def __init__(self, exc):
        super().__init__(1)
        self.exc, self.count = exc, 0

    def submit(self, fn, *args, **kwargs):
        self.count += 1
        if self.count != 2:
            return super().submit(fn, *args, **kwargs)
        future = cf.Future()
        future.set_exception(self.exc)
        return future


def CrashAfterOne():
    """The process 'dies' (KeyboardInterrupt) after the first column."""
    return SecondFails(KeyboardInterrupt())


def test_killed_run_keeps_finished_columns(tmp_path):
    out = str(tmp_path / "d.h5")
    with pytest.raises(KeyboardInterrupt):
        with CrashAfterOne() as pool:
            diagram(ks=[0.3, 0.6], out=out, executor=pool, **SMALL)
    with h5py.File(out) as h5:  # a valid file with what finished
        assert not h5.attrs["complete"]
        kept = len(h5["columns"])
    assert kept in (0, 1)
    with CountingExecutor() as again:
        result = diagram(ks=[0.3, 0.6], out=out, executor=again, **SMALL)
    assert len(again.submitted) == 2 - kept
    assert result.ks.tolist() == [0.3, 0.6] and read_diagram(out).attrs["complete"]


@pytest.mark.parametrize("kwargs, word", [({"ks": [-0.1]}, "ks"), ({"ks": [float("nan")]}, "ks"),
                                           ({"ks": [0.1], "model": "lj"}, "model"), ({"ks": [0.1], "n": 0}, "n"),
                                           ({"ks": [0.1], "to": 6.0}, "to"), ({"ks": [0.1], "law": "x"}, "law")])
def test_bad_input_before_any_work(kwargs, word, tmp_path):
    out = tmp_path / "bad.h5"
    with pytest.raises(ValueError, match=word):
        diagram(out=str(out), **{**SMALL, **kwargs})
    assert not out.exists()


def test_cli_diagram_writes_file_and_figure(tmp_path):
    from ase_bubbles.cli import main

    out, png = tmp_path / "d.h5", tmp_path / "d.png"
    code = main(["diagram", "--model", "soft", "--n", "5", "--k", "0.2,0.5", "--to", "3.6", "--step", "0.1",
                 "--transition-tol", "0.01", "--optimizer", "lbfgs", "--workers", "2", "--out", str(out),
                 "--plot", str(png), "--no-progress"])
    assert code == 0 and png.read_bytes()[:4] == b"\x89PNG"
    assert read_diagram(str(out)).ks.tolist() == [0.2, 0.5]


#: MW N = 3 to L = 1.2 D: at k/γ = 5 the chain stays straight and a contact force passes the model's
#: limit (the law stops being monotone) near L = 1.8 D; at k/γ = 0.4 it buckles and reaches the end.
FAILING = dict(model="mw", n=3, to=1.2, step=0.1, transition_tol=None)


def test_a_failing_column_is_stored_with_its_reason_and_the_others_saved(tmp_path):
    out = str(tmp_path / "d.h5")
    with CountingExecutor() as pool:
        result = diagram(ks=[0.4, 5.0], out=out, executor=pool, **FAILING)
    assert result.ks.tolist() == [0.4] and [c.k for c in result.failed] == [5.0]
    bad = result.failed[0]
    assert "Morse-Witten" in bad.reason and "too large" in bad.reason
    # the steps before the failure are kept: all straight, the chain shorter than N
    assert 0 < len(bad.data["length"]) and (bad.data["length"] < 3.0 + 1e-12).all()
    assert set(bad.data["structure"]) == {"straight"}
    good = result.columns[0]
    assert good.data["converged"].all() and good.data["length"][-1] == pytest.approx(1.2)
    stored = read_diagram(out)
    assert not stored.attrs["complete"] and stored.attrs["failed_ks"] == [5.0]
    assert stored.ks.tolist() == [0.4] and stored.failed[0].reason == bad.reason
    np.testing.assert_array_equal(stored.failed[0].data["length"], bad.data["length"])
    with CountingExecutor() as again:  # a resume computes only the failed column again
        result = diagram(ks=[0.4, 5.0], out=out, executor=again, **FAILING)
    assert again.submitted == [5.0] and [c.k for c in result.failed] == [5.0]


def test_an_executor_error_fails_that_column_only(tmp_path):
    out = str(tmp_path / "d.h5")
    with SecondFails(OSError("connection to the worker lost")) as pool:
        result = diagram(ks=[0.3, 0.6], out=out, executor=pool, **SMALL)
    assert result.ks.tolist() == [0.3] and result.failed[0].k == 0.6
    assert "connection to the worker lost" in result.failed[0].reason
    assert read_diagram(out).failed[0].k == 0.6


def test_resumed_diagram_is_byte_identical_to_an_uninterrupted_one(tmp_path):
    whole, resumed = tmp_path / "whole.h5", tmp_path / "resumed.h5"
    with CountingExecutor() as pool:
        diagram(ks=[0.3, 0.6], out=str(whole), executor=pool, **SMALL)
    with pytest.raises(KeyboardInterrupt):
        with CrashAfterOne() as pool:
            diagram(ks=[0.3, 0.6], out=str(resumed), executor=pool, **SMALL)
    assert len(read_diagram(str(resumed)).columns) == 1
    with CountingExecutor() as pool:
        diagram(ks=[0.3, 0.6], out=str(resumed), executor=pool, **SMALL)
    assert pool.submitted == [0.6]
    assert whole.read_bytes() == resumed.read_bytes()


def test_output_that_is_not_a_diagram_is_named_so_and_kept(tmp_path):
    from ase_bubbles.storage import write_hdf5

    out = tmp_path / "sweep.h5"
    write_hdf5(str(out), {"length": [1.0]}, {"model": "soft"})
    before = out.read_bytes()
    with pytest.raises(ValueError, match="not a diagram file"):
        diagram(ks=[0.3], out=str(out), **SMALL)
    text = tmp_path / "notes.h5"
    text.write_text("not HDF5 at all")
    with pytest.raises(ValueError, match="not a diagram file"):
        diagram(ks=[0.3], out=str(text), **SMALL)
    assert out.read_bytes() == before and text.read_text() == "not HDF5 at all"
    with CountingExecutor() as pool:  # replaced only when asked
        result = diagram(ks=[0.3], out=str(out), executor=pool, overwrite=True, **SMALL)
    assert read_diagram(str(out)).ks.tolist() == [0.3] == result.ks.tolist()


def test_other_settings_replaced_only_with_overwrite(tmp_path):
    out = str(tmp_path / "d.h5")
    with CountingExecutor() as pool:
        diagram(ks=[0.3], out=out, executor=pool, **SMALL)
    with pytest.raises(ValueError, match=r"made with --step 0.1 \(this run: --step 0.2\)"):
        diagram(ks=[0.3], out=out, **{**SMALL, "step": 0.2})
    with CountingExecutor() as pool:
        diagram(ks=[0.3], out=out, executor=pool, overwrite=True, **{**SMALL, "step": 0.2})
    assert read_diagram(out).attrs["sweep_step"] == 0.2 and pool.submitted == [0.3]


@pytest.mark.parametrize("kwargs, word", [
    ({"ks": [0.1], "kb": 2.0}, "unknown parameter 'kb'.*k_b"),
    ({"ks": np.linspace(0, 1, 10_001)}, "number of columns"),
    ({"ks": [0.1], "step": 1e-9}, "number of steps"),
    ({"ks": [0.1], "seed": -1}, "seed"),
    ({"ks": [0.1], "out": "/nonexistent-folder/d.h5"}, "does not exist"),
])
def test_more_bad_input_before_any_work(kwargs, word, tmp_path):
    kwargs = {"out": str(tmp_path / "bad.h5"), **SMALL, **kwargs}
    with pytest.raises(ValueError, match=word):
        diagram(**kwargs)
    assert not (tmp_path / "bad.h5").exists()


def test_parse_range_bounds_the_number_of_columns():
    with pytest.raises(ValueError, match="number of columns"):
        parse_range("0:1e6:1e-6")


def test_a_dead_worker_is_reported_and_the_finished_columns_kept(tmp_path):
    """A process pool whose worker dies (here: a crash at once) gives DiagramError, not a traceback chain."""
    from concurrent.futures.process import BrokenProcessPool

    from ase_bubbles.protocol.diagram import DiagramError

    class Broken(cf.ThreadPoolExecutor):
        def submit(self, fn, *args, **kwargs):
            future = cf.Future()
            future.set_exception(BrokenProcessPool("A process in the process pool was terminated abruptly"))
            return future

    out = tmp_path / "d.h5"
    with pytest.raises(DiagramError, match="__main__"):
        with Broken(1) as pool:
            diagram(ks=[0.3], out=str(out), executor=pool, **SMALL)
    assert not read_diagram(str(out)).attrs["complete"]


def test_cli_diagram_with_a_failing_column_exits_3_and_resumes(tmp_path, capsys):
    from ase_bubbles.cli import main

    out = tmp_path / "d.h5"
    args = ["diagram", "--model", "mw", "--n", "3", "--k", "0.4,5", "--to", "1.2", "--step", "0.1",
            "--workers", "1", "--out", str(out), "--no-progress"]
    assert main(args) == 3
    text = capsys.readouterr().out
    assert "FAILED" in text and "run the same command again" in text
    assert read_diagram(str(out)).ks.tolist() == [0.4]
    assert main(args) == 3  # the resume retries the failed column (the model limit is the same)


def test_cli_diagram_whose_every_column_fails_exits_3_without_a_picture(tmp_path):
    from ase_bubbles.cli import main

    out, png = tmp_path / "d.h5", tmp_path / "d.png"
    assert main(["diagram", "--model", "mw", "--n", "3", "--k", "5", "--to", "1.2", "--step", "0.1", "--workers", "1",
                 "--out", str(out), "--plot", str(png), "--no-progress"]) == 3
    assert not png.exists() and read_diagram(str(out)).ks.tolist() == [] and len(read_diagram(str(out)).failed) == 1
def test_cycle_decompresses_each_column_and_shows_the_doublet_hysteresis(tmp_path):
    """Soft N = 8, k/k_b = 0.4: the buckling pitchfork is supercritical (no hysteresis: straightening on the way
    back at the analytic L_c of docs/theory.md), the doublet forms at a fold and survives decompression well
    beyond where it formed (a hysteresis loop).  The column's decompression records labels on the grid; the
    exact straightening is located by a decompression sweep from the column's most compressed state."""
    from ase_bubbles.protocol.diagram import diagram, hysteresis_lengths, read_diagram

    n, k = 8, 0.4
    lam = 2 + 2 * np.cos(np.pi / n)
    l_c = n - k / (lam + k) * ((n - 1) + 2)
    out = tmp_path / "cycle.h5"
    result = diagram("soft", n, [k], to=6.3, step=0.05, out=str(out), workers=1, transition_tol=0.002,
                     bifurcation_tol=1e-6, cycle=True, executor=_Serial())
    data = read_diagram(str(out)).columns[0].data
    assert set(data) >= {"decompression_length", "decompression_structure", "decompression_cap_force",
                         "hysteresis_length"}
    assert not any(key.startswith(("decompression_transition", "decompression_bifurcation")) for key in data)
    back = data["decompression_length"]
    assert back[0] == pytest.approx(6.3) and back[-1] == pytest.approx(n) and (np.diff(back) > 0).all()
    assert np.allclose(data["decompression_cap_force"][-1], 0.0, atol=1e-6)  # released at L = N
    transitions = dict(zip(zip(data["transition_from"], data["transition_to"]), data["transition_length"]))
    assert abs(transitions["straight", "buckled"] - l_c) < 0.002
    labels = dict(zip(np.round(back, 9), data["decompression_structure"]))
    # on the grid: straight again just above L_c, buckled just below (the pitchfork is reversible)
    above, below = back[back > l_c].min(), back[back < l_c].max()
    assert labels[round(above, 9)] == "straight" and labels[round(below, 9)] == "buckled"
    formed = transitions["buckled", "doublet"]
    lost = min(L for L, label in zip(back, data["decompression_structure"]) if L > formed and label == "buckled")
    assert lost - formed > 0.1  # the doublet survives decompression well beyond where it formed
    differ = data["hysteresis_length"]
    assert len(differ) and (differ > formed - 1e-9).all() and (differ < lost + 1e-9).all()
    assert np.array_equal(differ, hysteresis_lengths(data))
    assert result.columns[0].data["bifurcation_kind"][0] == "pitchfork"
    # the exact return: a decompression sweep with transitions from the column's most compressed state
    atoms = make_system("soft", n, k, length=6.3)
    atoms.positions = data["positions"][-1]
    returns = sweep(atoms, to=float(n), step=0.05, transition_tol=0.002)
    located = dict(zip(zip(returns.data["transition_from"], returns.data["transition_to"]),
                       returns.data["transition_length"]))
    assert abs(located["buckled", "straight"] - l_c) < 0.002


class _Serial:
    """A concurrent.futures-like executor that runs in this process (fast tests)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def submit(self, fn, *args):
        import concurrent.futures as cf

        future = cf.Future()
        future.set_result(fn(*args))
        return future
def _assert_same_columns(a, b):
    """Two diagrams hold the same columns with array-equal datasets (bit for bit, text equal)."""
    assert a.ks.tolist() == b.ks.tolist()
    for ca, cb in zip(a.columns, b.columns):
        assert set(ca.data) == set(cb.data)
        for key in ca.data:
            np.testing.assert_array_equal(ca.data[key], cb.data[key], err_msg=f"k = {ca.k}, {key}")


def test_many_columns_on_a_dask_local_cluster_equal_the_process_pool(tmp_path):
    """Six columns at N = 6 on a two-worker LocalCluster (worker processes), on the default
    process pool and (one of them) in this process: array-equal datasets, as the run of
    docs/structures.md asserts at 200 columns."""
    distributed = pytest.importorskip("distributed")
    settings = dict(model="soft", n=6, to=4.5, step=0.1, transition_tol=0.01)
    ks = np.round(np.linspace(0.1, 0.6, 6), 12)
    pool = diagram(ks=ks, out=str(tmp_path / "pool.h5"), workers=2, **settings)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            dask = diagram(ks=ks, out=str(tmp_path / "dask.h5"), executor=client, **settings)
            assert len(client.scheduler_info()["workers"]) == 2
    assert len(pool.columns) == 6 and all(c.data["converged"].all() for c in pool.columns)
    assert len({tuple(c.data["structure"]) for c in pool.columns}) > 1  # the columns differ from each other
    _assert_same_columns(pool, dask)
    here = run_column({**settings, "start": 6.0, "fmax": 1e-6, "optimizer": "auto", "seed": 0, "params": {}}, ks[2])
    _assert_same_columns(Diagram({}, [here]), Diagram({}, [dask.columns[2]]))
    _assert_same_columns(read_diagram(str(tmp_path / "pool.h5")), read_diagram(str(tmp_path / "dask.h5")))


def test_the_decompression_does_not_depend_on_whether_branches_are_followed():
    """MW N = 5, k/γ = 0.4: the cycle runs before the branch tree, from the compression's last state, so
    its datasets are the same (bit for bit) with and without branches."""
    from ase_bubbles.protocol.diagram import DECOMPRESSION, run_column
    from ase_bubbles.protocol.settings import SweepSettings

    settings = dict(model="mw", n=5, start=5.0, to=3.9, step=0.1, seed=0, params={}, cycle=True,
                    sweep=SweepSettings(transition_tol=0.01, bifurcation_tol=1e-5))
    plain = run_column(settings, 0.4).data
    tree = run_column({**settings, "branches": {"depth": 1, "width": 8}}, 0.4).data
    back = [key for key in plain if key.startswith(DECOMPRESSION)]
    assert back and "branches" in tree
    for key in back + ["hysteresis_length"]:
        assert np.array_equal(plain[key], tree[key]), key


#: The issue's DG: soft N = 3, L 3 -> 2.8 D, three steps per column (fast, in this process).
TINY = dict(model="soft", n=3, to=2.8, step=0.1)


@pytest.mark.parametrize("made, given, words", [
    ({"cycle": True}, {}, "made with --cycle (this run: no --cycle): give --cycle to resume it"),
    ({}, {"cycle": True}, "made with no --cycle (this run: --cycle): leave out --cycle to resume it"),
    ({"branches": {"depth": 1, "width": 8}, "bifurcation_tol": 1e-6}, {},
     "made with --branches --branch-depth 1 --branch-width 8 (this run: no --branches): give --branches "
     "--branch-depth 1 --branch-width 8 to resume it"),
    ({"branches": {"depth": 1, "width": 8}, "bifurcation_tol": 1e-6},
     {"branches": {"depth": 2, "width": 8}, "bifurcation_tol": 1e-6}, "--branch-depth 1 --branch-width 8 (this run: "
     "--branches --branch-depth 2 --branch-width 8)"),
    ({"bifurcation_tol": 1e-6}, {}, "made with --bifurcations (bifurcation_tol 1e-06) (this run: no --bifurcations)"),
    ({"law": "hertz"}, {}, "made with --law hertz (this run: no --law): give --law hertz to resume it"),
    ({}, {"step": 0.05}, "made with --step 0.1 (this run: --step 0.05): give --step 0.1 to resume it"),
    ({}, {"settings": SweepSettings(max_kicks=2)}, "made with max_kicks=6 (this run: max_kicks=2)"),
], ids=["cycle-left-off", "cycle-added", "branches-left-off", "branch-depth", "bifurcations-left-off",
        "law-left-off", "step", "python-only-setting"])
def test_a_resume_with_other_settings_is_refused_naming_the_options(made, given, words, tmp_path):
    """Issue 20 ("Resume"): every stored setting is compared, those the file has and this run lacks too
    (a resume that left --cycle off computed new columns without decompression and dropped the attribute)."""
    out = tmp_path / "cyc.h5"
    diagram(ks=[0.2, 0.3], out=str(out), executor=_Serial(), **TINY, **made)
    before = out.read_bytes()
    with CountingExecutor() as pool, pytest.raises(ValueError) as info:
        diagram(ks=[0.2, 0.3, 0.4], out=str(out), executor=pool, **{**TINY, **given})
    assert f"{out} holds a diagram " in str(info.value) and words in str(info.value), str(info.value)
    assert "or --overwrite (overwrite=True) to replace it" in str(info.value)
    assert pool.submitted == [] and out.read_bytes() == before


def _damage(path, how):
    """Damage the column k=0.3 of the diagram file ``path`` by hand (with h5py, as a user might)."""
    with h5py.File(path, "a") as h5:
        column = h5["columns/k=0.3"]

        def replace(name, value):
            del column[name]
            column[name] = value

        if how == "positions-deleted":
            del column["positions"]
        elif how == "length-cut":
            replace("length", column["length"][:2])
        elif how == "structure-integers":
            replace("structure", np.arange(len(column["length"])))
        elif how == "k-changed":
            column.attrs["k"] = 0.35
        elif how == "k-deleted":
            del column.attrs["k"]
        elif how == "energy-unreadable":  # its values in an external file that is not there
            shape = column["energy"].shape
            del column["energy"]
            column.create_dataset("energy", shape, float, external=[(str(path) + ".missing", 0, 8 * shape[0])])
        elif how == "positions-shape":
            replace("positions", column["positions"][:, :2])
        elif how == "every-row-cut":  # consistent, but the sweep stops short of --to
            for name in ("length", "structure", "notation", "cap_force", "contacts", "converged", "energy",
                         "positions", "local_structure", "local_notation"):
                replace(name, column[name][:2])


@pytest.mark.parametrize("how, words", [
    ("positions-deleted", "no positions dataset"),
    ("length-cut", "length has 2 rows but cap_force, contacts, converged, energy and 5 more have 3; "
                   "length runs from 3 to 2.9 D, not from 3 to 2.8 D"),
    ("structure-integers", "structure holds int64 values, not text labels"),
    ("k-changed", "its k attribute is 0.35, not the 0.3 of its name"),
    ("k-deleted", "no k attribute"),
    ("positions-shape", "positions has shape (3, 2, 3), not (3, 3, 3)"),
    ("energy-unreadable", "it cannot be read: "),
    ("every-row-cut", "length runs from 3 to 2.9 D, not from 3 to 2.8 D"),
])
def test_a_damaged_column_is_computed_again_with_a_warning_naming_it(how, words, tmp_path):
    """Issue 20 ("Resume"): a hand-damaged column was resumed as if intact and the file said complete.
    Now the resume names the file, the column and what is wrong, computes that column again (equal to an
    undamaged run's: the whole file byte for byte) and only then marks the file complete."""
    from ase_bubbles.protocol.diagram import DamagedColumnWarning

    whole, damaged = tmp_path / "whole.h5", tmp_path / "damaged.h5"
    diagram(ks=[0.2, 0.3], out=str(whole), executor=_Serial(), **TINY)
    damaged.write_bytes(whole.read_bytes())
    _damage(damaged, how)
    with CountingExecutor() as pool, pytest.warns(DamagedColumnWarning) as caught:
        result = diagram(ks=[0.2, 0.3], out=str(damaged), executor=pool, **TINY)
    [message] = [str(w.message) for w in caught if w.category is DamagedColumnWarning]
    head, tail = f"{damaged}: column k=0.3 is damaged (", "); computing it again"
    assert message.startswith(head + words) and message.endswith(tail), message
    if how != "energy-unreadable":  # that one ends with HDF5's own words
        assert message == head + words + tail
    assert pool.submitted == [0.3] and result.ks.tolist() == [0.2, 0.3]
    assert read_diagram(str(damaged)).attrs["complete"]
    assert damaged.read_bytes() == whole.read_bytes()


class _Interrupted(cf.ThreadPoolExecutor):
    """Every column ends with a KeyboardInterrupt before it runs."""

    def submit(self, fn, *args, **kwargs):
        future = cf.Future()
        future.set_exception(KeyboardInterrupt())
        return future


def test_a_damaged_column_not_computed_again_leaves_the_file_incomplete(tmp_path):
    """An interrupted resume drops the damaged column (out of the file, still among its ks) and marks the
    file incomplete; the next resume computes it.  A damaged column is computed again even where the resume
    does not name its k (an intact one would be kept)."""
    from ase_bubbles.protocol.diagram import DamagedColumnWarning

    whole, damaged = tmp_path / "whole.h5", tmp_path / "damaged.h5"
    diagram(ks=[0.2, 0.3], out=str(whole), executor=_Serial(), **TINY)
    damaged.write_bytes(whole.read_bytes())
    _damage(damaged, "positions-deleted")
    with pytest.warns(DamagedColumnWarning), pytest.raises(KeyboardInterrupt), _Interrupted(1) as pool:
        diagram(ks=[0.2, 0.3], out=str(damaged), executor=pool, **TINY)
    stored = read_diagram(str(damaged))
    assert not stored.attrs["complete"] and stored.ks.tolist() == [0.2] and stored.attrs["ks"].tolist() == [0.2, 0.3]
    with CountingExecutor() as pool:
        diagram(ks=[0.2, 0.3], out=str(damaged), executor=pool, **TINY)
    assert pool.submitted == [0.3] and damaged.read_bytes() == whole.read_bytes()
    _damage(damaged, "k-changed")
    with CountingExecutor() as pool, pytest.warns(DamagedColumnWarning, match="column k=0.3 is damaged"):
        result = diagram(ks=[0.2], out=str(damaged), executor=pool, **TINY)
    assert pool.submitted == [0.3] and result.ks.tolist() == [0.2]
    assert damaged.read_bytes() == whole.read_bytes()


def _add_branch(path, k, damage=False):
    """Give column ``k`` of ``path`` a branch laid out as :func:`branch_groups` writes one (the main path's
    datasets and the branch scalars); with ``damage``, positions of one bubble too few."""
    from ase_bubbles.protocol.branches import BRANCH_DATASETS
    from ase_bubbles.storage import write_group

    with h5py.File(path, "a") as h5:
        column = h5[f"columns/k={k:g}"]
        branch = {name: column[name][()] for name in BRANCH_DATASETS if name in column}
        branch.update({name: column[name][()] for name in column if name.startswith("bifurcation_")})
        if damage:
            branch["positions"] = branch["positions"][:, 1:]
        scalars = {"parent": 0, "bifurcation": 0, "side": 1, "depth": 1, "joined_into": -1, "joined_at": np.nan}
        write_group(column["branches"].create_group("1"), {**branch, **scalars}, {}, model="soft")


def test_intact_files_of_every_layout_resume_without_a_warning(tmp_path):
    """What :func:`column_datasets` requires is what :func:`run_column` writes, with and without
    transitions, bifurcations, the decompression and branches; a branch tree is checked too."""
    import warnings

    from ase_bubbles.protocol.diagram import DamagedColumnWarning, column_datasets

    layouts = {"plain": dict(transition_tol=None),
               "all": dict(transition_tol=0.01, bifurcation_tol=1e-6, cycle=True,
                           branches={"depth": 1, "width": 8})}
    for name, options in layouts.items():
        out = tmp_path / f"{name}.h5"
        diagram(ks=[0.2, 0.3], out=str(out), executor=_Serial(), **TINY, **options)
        stored = read_diagram(str(out))
        for column in stored.columns:
            assert sorted(column.data) == sorted(column_datasets(stored.attrs)), name
        if name == "all":
            _add_branch(out, 0.3)
        with CountingExecutor() as pool, warnings.catch_warnings():
            warnings.simplefilter("error", DamagedColumnWarning)
            diagram(ks=[0.2, 0.3], out=str(out), executor=pool, **TINY, **options)
        assert pool.submitted == [] and read_diagram(str(out)).attrs["complete"]
    _add_branch(tmp_path / "all.h5", 0.2, damage=True)
    with CountingExecutor() as pool, pytest.warns(DamagedColumnWarning, match=r"column k=0.2 is damaged "
                                                  r"\(branches/1/positions has shape \(3, 2, 3\), not \(3, 3, 3\)\)"):
        diagram(ks=[0.2, 0.3], out=str(tmp_path / "all.h5"), executor=pool, **TINY, **layouts["all"])
    assert pool.submitted == [0.2]


def test_cli_names_a_damaged_column_in_one_warning_line(tmp_path, capsys):
    from ase_bubbles.cli import main

    out = tmp_path / "d.h5"
    args = ["diagram", "--model", "soft", "--n", "3", "--k", "0.2,0.3", "--to", "2.8", "--step", "0.1",
            "--no-progress", "--workers", "1", "--out", str(out)]
    assert main(args) == 0
    _damage(out, "structure-integers")
    capsys.readouterr()
    assert main(args) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"ase-bubbles: warning: {out}: column k=0.3 is damaged (structure holds int64 values, not "
                   "text labels); computing it again"]
    assert read_diagram(str(out)).attrs["complete"]
