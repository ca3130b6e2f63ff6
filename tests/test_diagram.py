"""Stability diagrams: parallel columns, resumable files, executors (processes, threads, dask)."""

import concurrent.futures as cf

import h5py
import numpy as np
import pytest

from ase_bubbles.diagram import Diagram, diagram, parse_range, read_diagram, run_column
from ase_bubbles.sweep import sweep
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
    with pytest.raises(ValueError, match="other settings"):
        diagram(ks=[0.3], out=out, **{**SMALL, "step": 0.2})


class CrashAfterOne(cf.ThreadPoolExecutor):
    """Runs the first column, then the process 'dies' (KeyboardInterrupt) before the second."""

    def __init__(self):
        super().__init__(1)
        self.count = 0

    def submit(self, fn, *args, **kwargs):
        self.count += 1
        if self.count == 1:
            return super().submit(fn, *args, **kwargs)
        future = cf.Future()
        future.set_exception(KeyboardInterrupt())
        return future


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
