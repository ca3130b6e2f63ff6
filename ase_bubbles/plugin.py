"""ase_bubbles as an ASE plugin: calculators by name, constraints read back from files, a file format.

ASE (3.23 to 3.30) has no registry for third-party constraints and none that
loads calculators by itself, but it does load the ``ase.ioformats`` entry
points of every installed package whenever :mod:`ase.io` (and so ``ase gui``,
``ase.io.read``, :mod:`ase.db`) is imported.  ase_bubbles declares one there —
:data:`sweep_format`, a genuine reader of its sweep HDF5 files
(``ase gui run.h5``) — and loading it imports the package, whose import runs
:func:`install`:

- the calculators are registered with ASE under ``soft_spheres`` and
  ``morse_witten`` (``get_calculator_class('morse_witten')``);
- ``ase.constraints.dict2constraint`` is wrapped so that the record a body force
  (:class:`~ase_bubbles.trap.RadialConfinement`, :class:`~ase_bubbles.gravity.Gravity`)
  writes into its constraint dict is rebuilt; every other dict goes to ASE's own
  function unchanged (:mod:`ase_bubbles.bodyforce` describes the record).

``import ase_bubbles`` runs :func:`install` too.  The ``ase.plugins`` entry
point (:data:`__ase_plugins__`) lists the calculators in ``ase info --plugins``
(ASE's experimental plugin system of 3.29+, ``ase._4.plugins``).
"""

import ase.constraints
from ase.utils.plugins import ExternalIOFormat

from .bodyforce import RECORD_KEY, REGISTRY

#: The sweep HDF5 file as an ASE format: ``ase.io.read('run.h5', ':')``, ``ase gui run.h5``
#: (frames as :func:`ase_bubbles.aseio.sweep_frames` builds them; read only).
sweep_format = ExternalIOFormat(desc="ase_bubbles sweep (HDF5)", code="+S", module="ase_bubbles.aseio",
                                ext="h5")


def dict2constraint(dct):
    """ASE's ``dict2constraint``, also rebuilding the body forces of ase_bubbles from their record."""
    record = dct.get(RECORD_KEY) if isinstance(dct, dict) else None
    if record is not None and record.get("name") in REGISTRY:
        return REGISTRY[record["name"]](**record["kwargs"])
    return _ase_dict2constraint(dct)


_ase_dict2constraint = ase.constraints.dict2constraint


def install():
    """Register the calculators and let ASE read the body forces back (idempotent)."""
    global _ase_dict2constraint
    from . import gravity, trap  # noqa: F401  (fill the body-force registry)
    from .calculators import register

    register()
    current = ase.constraints.dict2constraint
    if current is not dict2constraint:
        _ase_dict2constraint = current
        ase.constraints.dict2constraint = dict2constraint


def _plugins():
    try:
        from ase._4.plugins.plugin import CalculatorPlugin
    except ImportError:  # ASE before 3.29: no plugin listing
        return set()
    citation = "Compression of a line of spheres or bubbles in a transverse confining potential"
    return {CalculatorPlugin(name, citation=citation, implementation=f"ase_bubbles.calculators.{cls}")
            for name, cls in (("soft_spheres", "SoftSpheres"), ("morse_witten", "MorseWitten"))}


__ase_plugins__ = _plugins()
