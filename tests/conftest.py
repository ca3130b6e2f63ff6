import os
import subprocess
import sys
import sysconfig

import pytest

# Tiny dense linear algebra is much slower with several BLAS threads on 2 cores (set before numpy loads).
for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")


@pytest.fixture(scope="session")
def ase_alone(tmp_path_factory):
    """Run Python code in an interpreter that has ASE and its dependencies but not ase_bubbles.

    A folder of links to every entry of this interpreter's site-packages except the package's own
    (its sources, its ``.dist-info`` with the entry points, the editable-install finder and every
    ``.pth``), used as the only third-party path of ``python -I -S`` (no site processing, no
    PYTHONPATH, no current directory): as on a machine where only ASE is installed.  Returns
    ``run(code, cwd) -> stdout``; the code fails the test if it fails.
    """
    site = sysconfig.get_paths()["purelib"]
    farm = tmp_path_factory.mktemp("ase_alone")
    for entry in os.listdir(site):
        if entry.startswith(("ase_bubbles", "__editable__")) or entry.endswith(".pth"):
            continue
        os.symlink(os.path.join(site, entry), farm / entry)

    def run(code, cwd):
        prologue = (f"import sys; sys.path.append({str(farm)!r})\n"
                    "import importlib.util, importlib.metadata\n"
                    "assert importlib.util.find_spec('ase_bubbles') is None\n"
                    "assert not [e for e in importlib.metadata.entry_points(group='ase.ioformats') "
                    "if e.value.startswith('ase_bubbles')]\n")
        proc = subprocess.run([sys.executable, "-I", "-S", "-c", prologue + code], capture_output=True, text=True,
                              cwd=str(cwd))
        assert proc.returncode == 0, proc.stderr
        return proc.stdout

    return run
