"""What the body-force constraints (trap, gravity) share, written the way ASE's ``Hookean`` is.

A body-force term adds to the forces (``adjust_forces``) and to the potential
energy (``adjust_potential_energy``), removes no degree of freedom, leaves
positions and momenta alone, and is serialisable (``todict``/``copy``).  ASE
cannot rebuild a third-party constraint from a file, so sweeps write frames
without it (see :mod:`ase_bubbles.storage`).  Units as in the subclasses.
"""

import numpy as np
from ase.constraints import FixConstraint
from ase.constraints.constraint import slice2enlist


class BodyForce(FixConstraint):
    """Base of a force on the bubbles in ``indices`` (None: all); subclasses give ``parameters()``."""

    def __init__(self, indices=None):
        self.indices = None if indices is None else np.asarray(indices, dtype=int)

    def parameters(self):
        """The constructor's keyword arguments other than ``indices`` (JSON-encodable)."""
        raise NotImplementedError

    def selected(self, array):
        """Rows of a per-bubble ``array`` that feel the force."""
        return array if self.indices is None else array[self.indices]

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

    def todict(self):
        indices = None if self.indices is None else self.indices.tolist()
        return {"name": type(self).__name__, "kwargs": {**self.parameters(), "indices": indices}}

    def copy(self):
        return type(self)(**self.todict()["kwargs"])

    def __deepcopy__(self, memo):
        # Atoms.copy() deep-copies constraints on every calculator call: keep it cheap.
        new = object.__new__(type(self))
        new.__dict__.update({key: value.copy() if isinstance(value, np.ndarray) else value
                             for key, value in self.__dict__.items()})
        return new

    def __repr__(self):
        args = ", ".join(f"{key}={value!r}" for key, value in self.parameters().items())
        return f"{type(self).__name__}({args})"
