"""ase_bubbles: confined lines of bubbles and soft spheres as an ASE plugin.

Units: lengths in bubble diameters D; forces in k_b·D (soft spheres) or γD
(Morse–Witten); energies in k_b·D² or γD²; the trap strength as the ratio k/k_b
or k/γ.  See :mod:`ase_bubbles.units`.

ASE imports this package while it loads :mod:`ase.io` (the ``ase.ioformats``
entry point, :mod:`ase_bubbles.plugin`): modules imported here import
:mod:`ase.io` only inside functions.
"""

__version__ = "0.1.0"

from .calculators import MorseWitten, SoftSpheres  # noqa: E402  (registers the calculators with ASE)
from .chain import make_chain  # noqa: E402
from .plugin import install as _install  # noqa: E402
from .protocol.relaxation import relax  # noqa: E402
from .protocol.sweep import sweep  # noqa: E402
from .system import make_system  # noqa: E402
from .trap import RadialConfinement  # noqa: E402

_install()  # calculators by name, body forces read back from ASE files (ase_bubbles.plugin)

__all__ = ["MorseWitten", "SoftSpheres", "RadialConfinement", "make_chain", "make_system", "relax", "sweep", "__version__"]
