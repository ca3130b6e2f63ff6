"""Stability diagrams: parallel columns, resumable files, executors (processes, threads, dask)."""

import concurrent.futures as cf

import h5py
import numpy as np
import pytest

from ase_bubbles.diagram import diagram, parse_range, read_diagram, run_column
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


def test_default_process_pool(tmp_path):
    result = diagram(ks=[0.25, 0.45], out=str(tmp_path / "p.h5"), workers=2, **SMALL)
    assert result.ks.tolist() == [0.25, 0.45]
    assert all(c.data["converged"].all() for c in result.columns)


def test_dask_distributed_local_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            result = diagram(ks=[0.2, 0.4], out=str(tmp_path / "dask.h5"), executor=client, **SMALL)
    local = run_column({**SMALL, "n": 5, "start": 5.0, "fmax": 1e-6, "seed": 0, "params": {}}, 0.4)
    np.testing.assert_allclose(result.columns[1].data["cap_force"], local.data["cap_force"], rtol=1e-9, atol=1e-12)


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


def test_cycle_decompresses_each_column_and_shows_the_doublet_hysteresis(tmp_path):
    """Soft N = 8, k/k_b = 0.4: the buckling pitchfork is supercritical (no hysteresis: straightening on the way
    back at the analytic L_c of docs/theory.md), the doublet forms at a fold and survives decompression well
    beyond where it formed (a hysteresis loop)."""
    from ase_bubbles.diagram import diagram, hysteresis_lengths, read_diagram

    n, k = 8, 0.4
    lam = 2 + 2 * np.cos(np.pi / n)
    l_c = n - k / (lam + k) * ((n - 1) + 2)
    out = tmp_path / "cycle.h5"
    result = diagram("soft", n, [k], to=6.3, step=0.05, out=str(out), workers=1, transition_tol=0.002,
                     bifurcation_tol=1e-6, cycle=True, executor=_Serial())
    data = read_diagram(str(out)).columns[0].data
    assert set(data) >= {"decompression_length", "decompression_structure", "decompression_cap_force",
                         "decompression_bifurcation_kind", "hysteresis_length"}
    back = data["decompression_length"]
    assert back[0] == pytest.approx(6.3) and back[-1] == pytest.approx(n) and (np.diff(back) > 0).all()
    assert np.allclose(data["decompression_cap_force"][-1], 0.0, atol=1e-6)  # released at L = N
    transitions = dict(zip(zip(data["transition_from"], data["transition_to"]), data["transition_length"]))
    returns = dict(zip(zip(data["decompression_transition_from"], data["decompression_transition_to"]),
                       data["decompression_transition_length"]))
    assert abs(transitions["straight", "buckled"] - l_c) < 0.002
    assert abs(returns["buckled", "straight"] - l_c) < 0.002
    formed, lost = transitions["buckled", "doublet"], returns["doublet", "buckled"]
    assert lost - formed > 0.1
    differ = data["hysteresis_length"]
    assert len(differ) and (differ > formed - 1e-9).all() and (differ < lost + 1e-9).all()
    assert np.array_equal(differ, hysteresis_lengths(data))
    assert result.columns[0].data["bifurcation_kind"][0] == "pitchfork"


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
