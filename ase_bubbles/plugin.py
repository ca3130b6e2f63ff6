"""ase_bubbles as an ASE plugin: calculators by name, constraints read back from files, a file format.

ASE (3.23 to 3.30) has no registry for third-party constraints and none that
loads calculators by itself, but it does load the ``ase.ioformats`` entry
points of every installed package whenever :mod:`ase.io` (and so ``ase gui``,
``ase.io.read``, :mod:`ase.db`) is imported.  ase_bubbles declares one there —
:data:`sweep_format`, a genuine reader of its sweep HDF5 files
(``ase gui run.h5``) — and loading it imports the package, whose import runs
:func:`install`:

- the calculators are registered with ASE under ``soft_spheres`` and
  ``morse_witten`` (``get_calculator_class('morse_witten')``), each class imported at its first
  look-up (:class:`LazyCalculators`), so that loading ``ase.io`` imports neither the kernels nor
  scipy for this package;
- ``ase.constraints.dict2constraint`` is wrapped so that the record a body force
  (:class:`~ase_bubbles.trap.RadialConfinement`, :class:`~ase_bubbles.gravity.Gravity`)
  writes into its constraint dict is rebuilt; every other dict goes to ASE's own
  function unchanged (:mod:`ase_bubbles.bodyforce` describes the record);
- ``ase.db.row.AtomsRow.constrained_forces`` (what a row's ``fmax`` is computed from) is wrapped
  so that a row read without its positions — ``ase db`` lists rows from the columns it shows, and
  the trap's force depends on the positions — gives NaN forces (fmax ``nan``: not known from the
  columns read) instead of the trap taken about bubbles all at the origin; a full row
  (``db.get(id=...)``) gives ASE's own answer, the trap included (:func:`row_constrained_forces`).

Each of the three changes an ASE module; :func:`install` makes it at once if that module is
loaded, else right after the module's own import (:class:`AfterImport`) — so ``import ase_bubbles``
imports none of them (``ase.constraints`` loads scipy) and stays fast (``ase-bubbles --version``).

``import ase_bubbles`` runs :func:`install` too.  The ``ase.plugins`` entry
point (``__ase_plugins__``, built on first access) lists the calculators in ``ase info --plugins``
(ASE's experimental plugin system of 3.29+, ``ase._4.plugins``).
"""

import sys

from ase.utils.plugins import ExternalIOFormat

#: The sweep HDF5 file as an ASE format: ``ase.io.read('run.h5', ':')``, ``ase gui run.h5``
#: (frames as :func:`ase_bubbles.aseio.sweep_frames` builds them; read only).
sweep_format = ExternalIOFormat(desc="ase_bubbles sweep (HDF5)", code="+S", module="ase_bubbles.aseio",
                                ext="h5")

#: The calculators' ASE names and where their classes are (imported at the first look-up).
CALCULATOR_CLASSES = {"soft_spheres": "ase_bubbles.calculators.softspheres:SoftSpheres",
                      "morse_witten": "ase_bubbles.calculators.morsewitten:MorseWitten"}


def dict2constraint(dct):
    """ASE's ``dict2constraint``, also rebuilding the body forces of ase_bubbles from their record."""
    from . import gravity, trap  # noqa: F401  (fill the body-force registry)
    from .bodyforce import RECORD_KEY, REGISTRY

    record = dct.get(RECORD_KEY) if isinstance(dct, dict) else None
    if record is not None and record.get("name") in REGISTRY:
        return REGISTRY[record["name"]](**record["kwargs"])
    return _ase_dict2constraint(dct)


_ase_dict2constraint = None


def row_constrained_forces(row):
    """``AtomsRow.constrained_forces`` (force unit) that needs the positions only where they were read.

    A row with a position-dependent body force (the trap) and no ``positions`` column read
    (``ase db FILE`` and ``ase db FILE -c id,energy,fmax`` read only the columns they show) gets
    NaN forces: its true fmax cannot be computed from what was read.  Every other row: ASE's own
    property (the calculator's stored forces plus every constraint's ``adjust_forces``).
    """
    import numpy as np

    from .trap import RadialConfinement

    if row._constrained_forces is None and row.get("positions") is None and row.get("forces") is not None \
            and any(isinstance(c, RadialConfinement) for c in row.constraints):
        row._constrained_forces = np.full(np.shape(row.forces), np.nan)
    return _ase_constrained_forces(row)


_ase_constrained_forces = None


class LazyCalculators(dict):
    """ASE's ``external_calculators`` (name → class), the calculators of ase_bubbles imported at
    their first look-up (``name in``, ``[name]``: what ``get_calculator_class`` uses)."""

    def __contains__(self, name):
        return dict.__contains__(self, name) or name in CALCULATOR_CLASSES

    def __missing__(self, name):
        if name not in CALCULATOR_CLASSES:
            raise KeyError(name)
        from importlib import import_module

        module, cls = CALCULATOR_CLASSES[name].split(":")
        value = self[name] = getattr(import_module(module), cls)
        return value


def _register_calculators(module):
    """Let ``ase.calculators.calculator`` find the calculators by name (idempotent; never ASE's own names)."""
    if not hasattr(module, "register_calculator_class"):  # defined right after external_calculators
        return False
    if not isinstance(module.external_calculators, LazyCalculators):
        module.external_calculators = LazyCalculators(module.external_calculators)
    for name in CALCULATOR_CLASSES:
        if name not in module.names:
            module.names.append(name)
    module.names.sort()
    return True


def _wrap_dict2constraint(module):
    """Wrap ``ase.constraints.dict2constraint`` (its last definition: False before it exists)."""
    global _ase_dict2constraint
    if not hasattr(module, "dict2constraint"):
        return False
    if module.dict2constraint is not dict2constraint:
        _ase_dict2constraint = module.dict2constraint
        module.dict2constraint = dict2constraint
    return True


def _guard_rows(module):
    """Wrap ``AtomsRow.constrained_forces``; False while ``ase.db.row`` is being imported (circular:
    ase.db.row imports ase.io, which loads this package)."""
    global _ase_constrained_forces
    row_class = getattr(module, "AtomsRow", None)
    if row_class is None or not hasattr(module, "row2dct"):  # the module's last definition
        return False
    prop = row_class.constrained_forces
    if prop.fget is not row_constrained_forces:
        _ase_constrained_forces = prop.fget
        row_class.constrained_forces = property(row_constrained_forces, doc=prop.__doc__)
    return True


#: What :func:`install` changes in ASE, by module: each function takes the module and returns
#: whether it could (False: the module is not complete yet).
PATCHES = {"ase.calculators.calculator": _register_calculators, "ase.constraints": _wrap_dict2constraint,
           "ase.db.row": _guard_rows}


class _PatchingLoader:
    """The loader of a module of :data:`PATCHES`: the module's own loader, then the patch."""

    def __init__(self, loader, finder):
        self.loader, self.finder = loader, finder

    def create_module(self, spec):
        return self.loader.create_module(spec)

    def exec_module(self, module):
        self.loader.exec_module(module)
        self.finder.apply(module.__name__)

    def __getattr__(self, name):  # get_source, is_package, ... of the module's own loader
        return getattr(self.loader, name)


class AfterImport:
    """A meta-path finder that finds no module itself: it applies the :data:`PATCHES` still pending
    once their modules are complete — right after the module's own import, or (a module caught half
    imported, ``ase.db.row`` importing ``ase.io``) at the next import after it is complete — and
    removes itself when none is left."""

    def __init__(self, pending):
        self.pending = set(pending)

    def apply(self, name):
        if PATCHES[name](sys.modules[name]):
            self.pending.discard(name)
        if not self.pending:
            sys.meta_path[:] = [finder for finder in sys.meta_path if finder is not self]

    def find_spec(self, name, path=None, target=None):
        for ready in [n for n in self.pending if n in sys.modules]:
            self.apply(ready)
        if name not in self.pending:
            return None
        for finder in sys.meta_path:
            if finder is not self and hasattr(finder, "find_spec"):
                spec = finder.find_spec(name, path, target)
                if spec is not None:
                    if hasattr(spec.loader, "exec_module"):
                        spec.loader = _PatchingLoader(spec.loader, self)
                    return spec
        return None


def install():
    """Register the calculators, let ASE read the body forces back, guard database rows (idempotent):
    in each ASE module now if it is loaded, else once it is (:class:`AfterImport`)."""
    pending = set()
    for name, patch in PATCHES.items():
        if name not in sys.modules or not patch(sys.modules[name]):  # not loaded, or caught half imported
            pending.add(name)
    finder = next((f for f in sys.meta_path if isinstance(f, AfterImport)), None)
    if finder is not None:
        finder.pending = pending
        if not pending:
            sys.meta_path.remove(finder)
    elif pending:
        sys.meta_path.insert(0, AfterImport(pending))


def _plugins():
    try:
        from ase._4.plugins.plugin import CalculatorPlugin
    except ImportError:  # ASE before 3.29: no plugin listing
        return set()
    citation = "Compression of a line of spheres or bubbles in a transverse confining potential"
    return {CalculatorPlugin(name, citation=citation, implementation=f"ase_bubbles.calculators.{path.split(':')[1]}")
            for name, path in CALCULATOR_CLASSES.items()}


def __getattr__(name):
    if name == "__ase_plugins__":  # ase._4.plugins imports scipy: built when ASE asks (ase info --plugins)
        value = globals()[name] = _plugins()
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
