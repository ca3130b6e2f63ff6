"""BLAS threads: one while the package's commands and sweeps run, unless the user chose them by an
environment variable (checked in fresh interpreters, whose environment decides)."""

import json
import os
import subprocess
import sys

import pytest

from ase_bubbles.threads import THREAD_VARIABLES

PROBE = """
import json, threadpoolctl
import ase_bubbles.protocol.sweep as module
from ase_bubbles.cli import main

def blas():
    return sorted({i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"})

seen = {"before": blas()}
real = module._run
def spy(*args, **kwargs):
    seen.setdefault("in the sweep", blas())
    return real(*args, **kwargs)
module._run = spy
import sys
main(["sweep", "--model", "soft", "--n", "4", "--k", "0.4", "--to", "3.9", "--step", "0.05", "--out", sys.argv[1],
      "--no-progress"])
seen["after"] = blas()
print(json.dumps(seen))
"""


def _probe(tmp_path, **env):
    clean = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES}
    proc = subprocess.run([sys.executable, "-c", PROBE, str(tmp_path / "s.h5")], capture_output=True, text=True,
                          env={**clean, **env}, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_command_runs_with_one_blas_thread_and_restores_the_default(tmp_path):
    seen = _probe(tmp_path)
    if not seen["before"]:
        pytest.skip("no BLAS library that threadpoolctl can limit")
    assert seen["in the sweep"] == [1]
    assert seen["after"] == seen["before"]


def test_threads_the_user_set_are_left_alone(tmp_path):
    seen = _probe(tmp_path, OPENBLAS_NUM_THREADS="2", MKL_NUM_THREADS="2")
    if not seen["before"]:
        pytest.skip("no BLAS library that threadpoolctl can limit")
    assert seen["in the sweep"] == seen["before"] == [2]
