"""ase_bubbles as an ASE plugin: found by ASE without an explicit import (fresh interpreters)."""

import os
import shutil
import subprocess
import sys

import pytest


def test_entry_points_are_installed():
    from importlib.metadata import entry_points

    names = {ep.name for ep in entry_points(group="ase.ioformats")} | {ep.name for ep in entry_points(group="ase.plugins")}
    assert {"ase-bubbles", "ase_bubbles"} <= names, (
        "the package's ASE entry points are missing: they are registered when the package is installed "
        "(re-run pip install -e . after pulling a change of pyproject.toml)")


def run_python(code):
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": ""})
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_ase_io_loads_the_package_cleanly_and_registers_the_calculators():
    out = run_python(
        "import sys, warnings\n"
        "warnings.simplefilter('error')  # ASE turns a failing plugin load into a warning: make it fail\n"
        "import ase.io\n"
        "from ase.calculators.calculator import get_calculator_class\n"
        "print(get_calculator_class('morse_witten').__name__, get_calculator_class('soft_spheres').__name__)\n"
        "print('ase-bubbles' in ase.io.formats.ioformats)\n")
    assert out.split() == ["MorseWitten", "SoftSpheres", "True"]


def test_importing_ase_optimize_first_loads_the_plugin_and_reads_sweep_files(tmp_path):
    """The README's "by hand" order (``from ase.optimize import FIRE`` before any ase_bubbles import):
    ase.optimize loads ase.io, which loads the plugin in the middle of ase.optimize's own import; the
    package's import must not need ase.optimize then (the protocol is imported on first use), so no
    "Failed to register external IO format" warning, and ase.io reads a sweep file."""
    out = run_python(
        "import warnings\n"
        "warnings.simplefilter('error')\n"
        "from ase.optimize import FIRE\n"
        "import ase.io\n"
        "from ase_bubbles import make_system, sweep\n"
        f"sweep(make_system('soft', 3, 0.4), to=2.9, step=0.05, h5={str(tmp_path / 'r.h5')!r})\n"
        f"print(len(ase.io.read({str(tmp_path / 'r.h5')!r}, ':')))\n")
    assert out.split() == ["3"]


def test_ase_info_lists_the_calculators():
    ase_cli = shutil.which("ase", path=os.path.dirname(sys.executable))
    if ase_cli is None:
        pytest.skip("no ase command beside this interpreter")
    proc = subprocess.run([ase_cli, "info", "--plugins"], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": ""})
    assert proc.returncode == 0, proc.stderr
    section = proc.stdout[proc.stdout.index("ase_bubbles"):]
    assert "morse_witten" in section and "soft_spheres" in section


def test_install_is_idempotent():
    import ase.constraints

    from ase_bubbles import plugin

    plugin.install()
    plugin.install()
    assert ase.constraints.dict2constraint is plugin.dict2constraint
    assert plugin._ase_dict2constraint is not plugin.dict2constraint   # never wraps itself
