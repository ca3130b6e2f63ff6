"""What the body-force constraints (trap, gravity) share, written the way ASE's ``Hookean`` is.

A body-force term adds to the forces (``adjust_forces``) and to the potential
energy (``adjust_potential_energy``), removes no degree of freedom, leaves
positions and momenta alone, and is serialisable (``todict``/``copy``).

Files: ASE rebuilds a constraint from its ``todict()`` only if the name is one of
``ase.constraints.__all__``, so :meth:`BodyForce.todict` writes a stand-in ASE
knows, a ``FixAtoms`` that fixes nothing, and the full record under the extra
key ``"ase_bubbles"`` (which ASE ignores)::

    {"name": "FixAtoms", "kwargs": {"indices": []},
     "ase_bubbles": {"name": "RadialConfinement", "kwargs": {"k": 0.4, "axis": [1.5, 1.5], "indices": None}}}

With ase_bubbles importable, :func:`ase_bubbles.plugin.install` (run on import,
and by ASE itself through the package's ``ase.ioformats`` entry point whenever
``ase.io`` or ``ase.db`` is loaded) makes ``ase.constraints.dict2constraint``
rebuild the body force from the record; without the package the file still
opens, with the no-op stand-in, and the record stays in the file (docs/files.md).
Units as in the subclasses.
"""

import numpy as np
from ase.constraints import FixConstraint
from ase.constraints.constraint import slice2enlist


#: Key of the body-force record inside a constraint's ``todict()``.
RECORD_KEY = "ase_bubbles"
#: Body-force classes by name, rebuilt from their file record (filled by subclassing).
REGISTRY = {}


class BodyForce(FixConstraint):
    """Base of a force on the bubbles in ``indices`` (None: all); subclasses give ``parameters()``."""

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        REGISTRY[cls.__name__] = cls

    def __init__(self, indices=None):
        self.indices = None if indices is None else np.asarray(indices, dtype=int)

    def parameters(self):
        """The constructor's keyword arguments other than ``indices`` (JSON-encodable)."""
        raise NotImplementedError

    def selected(self, array):
        """Rows of a per-bubble ``array`` that feel the force."""
        if self.indices is None:
            return array
        self.check_indices(len(array))
        return array[self.indices]

    def check_indices(self, n):
        """Raise ``ValueError`` naming the force and the bubbles if ``indices`` does not fit ``n`` bubbles."""
        if self.indices is not None and self.indices.size and (self.indices.max() >= n or self.indices.min() < -n):
            bad = self.indices[(self.indices >= n) | (self.indices < -n)].tolist()
            raise ValueError(f"{type(self).__name__} indices {bad} out of range for {n} bubbles "
                             f"(allowed: 0 to {n - 1})")

    def add(self, forces, values, columns=slice(None)):
        """Add per-selected-bubble ``values`` to ``forces[:, columns]``."""
        if self.indices is None:
            forces[:, columns] += values
        else:
            np.add.at(forces[:, columns], self.indices, values)

    def adjust_positions(self, atoms, new):
        pass

    def adjust_momenta(self, atoms, momenta):
        pass

    def get_removed_dof(self, atoms):
        return 0

    def index_shuffle(self, atoms, ind):
        old = np.arange(len(atoms)) if self.indices is None else self.indices
        kept = set(old.tolist())
        self.indices = np.array([new for new, o in slice2enlist(ind, len(atoms)) if o in kept], dtype=int)

    def record(self):
        """``{"name": class name, "kwargs": constructor arguments}`` (JSON-encodable)."""
        indices = None if self.indices is None else self.indices.tolist()
        return {"name": type(self).__name__, "kwargs": {**self.parameters(), "indices": indices}}

    def todict(self):
        """ASE's constraint dict: a no-op ``FixAtoms`` stand-in carrying :meth:`record`."""
        return {"name": "FixAtoms", "kwargs": {"indices": []}, RECORD_KEY: self.record()}

    def copy(self):
        return type(self)(**self.record()["kwargs"])

    def __deepcopy__(self, memo):
        # Atoms.copy() deep-copies constraints on every calculator call: keep it cheap.
        new = object.__new__(type(self))
        new.__dict__.update({key: value.copy() if isinstance(value, np.ndarray) else value
                             for key, value in self.__dict__.items()})
        return new

    def __repr__(self):
        args = ", ".join(f"{key}={value!r}" for key, value in self.parameters().items())
        return f"{type(self).__name__}({args})"
