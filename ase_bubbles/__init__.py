"""ase_bubbles: confined lines of bubbles and soft spheres as an ASE plugin.

Units: lengths in bubble diameters D; forces in k_b·D (soft spheres) or γD
(Morse–Witten); energies in k_b·D² or γD²; the trap strength as the ratio k/k_b
or k/γ.  See :mod:`ase_bubbles.units`.

ASE imports this package while it loads :mod:`ase.io` (the ``ase.ioformats``
entry point, :mod:`ase_bubbles.plugin`) — and :mod:`ase.optimize` loads :mod:`ase.io`, so
this can happen in the middle of ``from ase.optimize import FIRE``: modules imported here
import neither :mod:`ase.io` nor :mod:`ase.optimize` at import time.  Every public name is
imported when first used (``from ase_bubbles import sweep`` as before): the import itself loads
only :mod:`ase_bubbles.plugin`, no scipy and no kernels.

Public names (``__all__``), each documented on the page of the module that defines it:

* :class:`~ase_bubbles.calculators.morsewitten.MorseWitten`,
  :class:`~ase_bubbles.calculators.softspheres.SoftSpheres` — the calculators;
* :class:`~ase_bubbles.trap.RadialConfinement` — the trap, an ASE constraint;
* :func:`~ase_bubbles.chain.make_chain`, :func:`~ase_bubbles.system.make_system` — building a chain;
* :func:`~ase_bubbles.protocol.relaxation.relax` — one relaxation at one L;
* :func:`~ase_bubbles.protocol.sweep.sweep` — a compression sweep; it returns a
  :class:`~ase_bubbles.protocol.sweep.SweepResult` and raises
  :class:`~ase_bubbles.protocol.sweep.SweepError` at a model limit; its grid is
  :func:`~ase_bubbles.protocol.sweep.sweep_lengths`.
"""

__version__ = "0.1.0"

from .plugin import install as _install  # noqa: E402

_install()  # calculators by name, body forces read back from ASE files (ase_bubbles.plugin)

#: Where each public name is defined: imported on first use (module ``__getattr__``, PEP 562), so
#: that ``import ase_bubbles`` (and ``ase-bubbles --version``) loads neither scipy nor the kernels.
_LAZY = {"MorseWitten": "calculators", "SoftSpheres": "calculators", "RadialConfinement": "trap",
         "make_chain": "chain", "make_system": "system", "relax": "protocol.relaxation", "sweep": "protocol.sweep"}


def __getattr__(name):
    if name in _LAZY:
        from importlib import import_module

        value = getattr(import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


__all__ = ["MorseWitten", "SoftSpheres", "RadialConfinement", "make_chain", "make_system", "relax", "sweep", "__version__"]
