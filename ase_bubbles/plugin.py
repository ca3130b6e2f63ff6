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
  function unchanged (:mod:`ase_bubbles.bodyforce` describes the record);
- ``ase.db.row.AtomsRow.constrained_forces`` (what a row's ``fmax`` is computed from) is wrapped
  so that a row read without its positions — ``ase db`` lists rows from the columns it shows, and
  the trap's force depends on the positions — gives NaN forces (fmax ``nan``: not known from the
  columns read) instead of the trap taken about bubbles all at the origin; a full row
  (``db.get(id=...)``) gives ASE's own answer, the trap included (:func:`row_constrained_forces`).

``import ase_bubbles`` runs :func:`install` too.  The ``ase.plugins`` entry
point (:data:`__ase_plugins__`) lists the calculators in ``ase info --plugins``
(ASE's experimental plugin system of 3.29+, ``ase._4.plugins``).
"""

import sys

import ase.constraints
import numpy as np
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


def row_constrained_forces(row):
    """``AtomsRow.constrained_forces`` (force unit) that needs the positions only where they were read.

    A row with a position-dependent body force (the trap) and no ``positions`` column read
    (``ase db FILE`` and ``ase db FILE -c id,energy,fmax`` read only the columns they show) gets
    NaN forces: its true fmax cannot be computed from what was read.  Every other row: ASE's own
    property (the calculator's stored forces plus every constraint's ``adjust_forces``).
    """
    from .trap import RadialConfinement

    if row._constrained_forces is None and row.get("positions") is None and row.get("forces") is not None \
            and any(isinstance(c, RadialConfinement) for c in row.constraints):
        row._constrained_forces = np.full(np.shape(row.forces), np.nan)
    return _ase_constrained_forces(row)


_ase_constrained_forces = None


def install():
    """Register the calculators, let ASE read the body forces back, guard database rows (idempotent)."""
    global _ase_dict2constraint
    from . import gravity, trap  # noqa: F401  (fill the body-force registry)
    from .calculators import register

    register()
    current = ase.constraints.dict2constraint
    if current is not dict2constraint:
        _ase_dict2constraint = current
        ase.constraints.dict2constraint = dict2constraint
    if not _guard_rows():
        # ase.db.row is being imported (it imports ase.io, which loads this package): guard its rows
        # at the first import after it is complete — a database backend, imported by ase.db.connect
        # before any row exists.
        if not any(isinstance(finder, _RowGuard) for finder in sys.meta_path):
            sys.meta_path.insert(0, _RowGuard())


def _guard_rows():
    """Wrap ``AtomsRow.constrained_forces`` if ``ase.db.row`` can be imported whole; False while it is
    being imported (circular: ase.db.row imports ase.io, which loads this package)."""
    global _ase_constrained_forces
    module = sys.modules.get("ase.db.row")
    if module is None:
        import ase.db.row as module  # 2 ms
    row_class = getattr(module, "AtomsRow", None)
    if row_class is None or not hasattr(module, "row2dct"):  # the module's last definition
        return False
    prop = row_class.constrained_forces
    if prop.fget is not row_constrained_forces:
        _ase_constrained_forces = prop.fget
        row_class.constrained_forces = property(row_constrained_forces, doc=prop.__doc__)
    return True


class _RowGuard:
    """A finder that finds nothing: on the first import after ``ase.db.row`` is complete it wraps
    the rows (:func:`_guard_rows`) and removes itself."""

    def find_spec(self, name, path=None, target=None):
        module = sys.modules.get("ase.db.row")
        if module is not None and hasattr(module, "row2dct"):
            sys.meta_path[:] = [finder for finder in sys.meta_path if finder is not self]
            _guard_rows()
        return None


def _plugins():
    try:
        from ase._4.plugins.plugin import CalculatorPlugin
    except ImportError:  # ASE before 3.29: no plugin listing
        return set()
    citation = "Compression of a line of spheres or bubbles in a transverse confining potential"
    return {CalculatorPlugin(name, citation=citation, implementation=f"ase_bubbles.calculators.{cls}")
            for name, cls in (("soft_spheres", "SoftSpheres"), ("morse_witten", "MorseWitten"))}


__ase_plugins__ = _plugins()
