"""``import ase_bubbles`` and the command line's ``--version``/``--help`` load neither scipy nor the
kernels (PEP 562: every public name imported on first use), and nothing that worked eagerly is lost:
the public names resolve, ASE finds the calculators by name and reads the body forces back (fresh
interpreters: what is imported is the point)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import ase_bubbles

#: Modules a light import must not load: scipy, the kernels, the calculators' and protocol's heavy parts.
HEAVY = ("scipy", "ase_bubbles.kernels", "ase_bubbles.calculators.morsewitten", "ase_bubbles.protocol.sweep",
         "ase.constraints", "ase.io")


def run_python(code):
    """Run ``code`` in a fresh interpreter on this checkout of the package; its stdout as JSON."""
    env = {**os.environ, "PYTHONPATH": str(Path(ase_bubbles.__file__).resolve().parents[1])}
    proc = subprocess.run([sys.executable, "-W", "error", "-c", code], capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.splitlines()[-1])


#: Python expression, in the child: the modules of HEAVY it has loaded.
LOADED = f"sorted(m for m in {HEAVY!r} if m in sys.modules)"


def test_import_loads_no_scipy_and_no_kernels():
    assert run_python(f"import json, sys\nimport ase_bubbles\nprint(json.dumps({LOADED}))") == []


@pytest.mark.parametrize("argv", [["--version"], ["--help"], ["sweep", "--help"], ["diagram", "--help"]])
def test_version_and_help_load_no_scipy_and_no_kernels(argv):
    out = run_python("import contextlib, io, json, sys\n"
                     "from ase_bubbles.cli import main\n"
                     "text = io.StringIO()\n"
                     "with contextlib.redirect_stdout(text):\n"
                     "    try:\n"
                     f"        main({argv!r})\n"
                     "    except SystemExit as exc:\n"
                     "        code = exc.code\n"
                     f"print(json.dumps([code, text.getvalue(), {LOADED}]))")
    code, text, loaded = out
    assert code == 0 and loaded == []
    assert (f"ase-bubbles {ase_bubbles.__version__}" in text) if argv == ["--version"] else ("usage:" in text)


def test_every_public_name_resolves_to_its_defining_module():
    out = run_python("import json, sys\n"
                     "import ase_bubbles\n"
                     "from ase_bubbles import *  # noqa\n"
                     "names = {n: getattr(getattr(ase_bubbles, n), '__module__', None) for n in ase_bubbles.__all__\n"
                     "         if n != '__version__'}\n"
                     "print(json.dumps([names, sorted(set(ase_bubbles.__all__) - set(globals()))]))")
    names, missing = out
    assert missing == []
    assert names == {"MorseWitten": "ase_bubbles.calculators.morsewitten",
                     "SoftSpheres": "ase_bubbles.calculators.softspheres", "RadialConfinement": "ase_bubbles.trap",
                     "make_chain": "ase_bubbles.chain", "make_system": "ase_bubbles.system",
                     "relax": "ase_bubbles.protocol.relaxation", "sweep": "ase_bubbles.protocol.sweep"}
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        ase_bubbles.nothing  # noqa: B018


def test_ase_io_loads_the_plugin_but_not_the_kernels_until_a_calculator_is_asked_for():
    loaded, same, fresh = run_python(
        "import json, sys\n"
        "import ase.io\n"
        "heavy = ('ase_bubbles.kernels', 'ase_bubbles.calculators.morsewitten')\n"
        "before = sorted(m for m in heavy if m in sys.modules)\n"
        "from ase.calculators.calculator import get_calculator_class, names\n"
        "cls = get_calculator_class('morse_witten')\n"
        "from ase_bubbles.calculators import MorseWitten, SoftSpheres\n"
        "same = [cls is MorseWitten, get_calculator_class('soft_spheres') is SoftSpheres,\n"
        "        'morse_witten' in names, 'ase_bubbles.kernels' in sys.modules,\n"
        "        'ase-bubbles' in ase.io.formats.ioformats]\n"
        "from ase.calculators.calculator import register_calculator_class\n"
        "register_calculator_class('another_plugin', dict)   # another package registering after this one\n"
        "print(json.dumps([before, same, get_calculator_class('another_plugin') is dict]))")
    assert loaded == [] and same == [True] * 5 and fresh


def test_body_forces_and_rows_patched_when_ase_loads_them_after_the_package(tmp_path):
    """``import ase_bubbles`` first, ASE's modules later: each is patched right after its own import."""
    db = str(tmp_path / "rows.db")
    wrapped = run_python(
        "import json, sys\n"
        "import ase_bubbles\n"
        "import ase.constraints\n"
        "from ase_bubbles import plugin\n"
        "constraints = ase.constraints.dict2constraint is plugin.dict2constraint\n"
        "from ase_bubbles import RadialConfinement\n"
        "trap = ase.constraints.dict2constraint(RadialConfinement(0.4).todict())\n"
        "import ase.db\n"
        f"ase.db.connect({db!r})\n"
        "from ase.db.row import AtomsRow\n"
        "rows = AtomsRow.constrained_forces.fget is plugin.row_constrained_forces\n"
        "left = [type(f).__name__ for f in sys.meta_path if type(f).__name__ == 'AfterImport']\n"
        "print(json.dumps([constraints, type(trap).__name__, rows, left]))")
    assert wrapped == [True, "RadialConfinement", True, []]   # the finder is gone once every patch is made
