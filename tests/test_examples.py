"""The example scripts run as a user runs them (a fresh interpreter each) and write their pictures.

figure3.py uses the diagram's process pool (spawned workers re-import the script); the other
two are single sweeps.  Warnings of unconverged steps fail the run here.
"""

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow
EXAMPLES = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "examples")


@pytest.mark.parametrize("script, args, outputs", [
    ("figure3.py", ["--quick"], ["figure3_n10.png", "figure3_n12.png", "figure3_n10.h5"]),
    ("table1_gallery.py", [], ["table1_gallery.png"]),
    ("bubble_shapes.py", [], ["figure2.png", "bubbles_L3.35.obj"]),
])
def test_example_runs_and_writes_its_files(script, args, outputs, tmp_path):
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONWARNINGS": "error::RuntimeWarning"}
    proc = subprocess.run([sys.executable, os.path.join(EXAMPLES, script), str(tmp_path), *args],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    for name in outputs:
        assert (tmp_path / name).stat().st_size > 0, name
