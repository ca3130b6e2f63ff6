"""A uniform body force on every bubble: gravity (or buoyancy) along a fixed direction.

Each bubble feels F = g ĝ, with energy −g ĝ·Y (zero at the cell origin); in a
vertical column resting on a cap every bubble then carries the weight of
those above it.  Written the way :class:`ase_bubbles.trap.RadialConfinement`
is: a small serialisable constraint that adds to the forces and to the
potential energy.  Morse–Witten bubbles are not deformed by it at the order
of the model (∫G cos θ dΩ = 0): it enters through the force balance only.

Units: g is a force per bubble in the model's force unit (k_b·D or γD);
positions in D.
"""

import numpy as np
from ase.constraints import FixConstraint
from ase.constraints.constraint import slice2enlist

from .validation import check_number


def check_direction(name, direction):
    """A finite unit 3-vector (|d| = 1 within 1e-9) as an array, or ``ValueError`` naming ``name``."""
    d = np.asarray(direction, dtype=float) if np.ndim(direction) == 1 else np.full(0, np.nan)
    if d.shape != (3,) or not np.all(np.isfinite(d)) or abs(float(d @ d) - 1.0) > 1e-9:
        raise ValueError(f"{name} must be a unit vector of three finite numbers, got {direction!r}")
    return d


class Gravity(FixConstraint):
    """Uniform body force g ĝ per bubble, energy −g Σ_i ĝ·Y_i.

    Parameters
    ----------
    g : float
        Force per bubble (≥ 0) in the model's force unit (k_b·D or γD).
    direction : (3,) sequence of float
        Unit vector ĝ of the force (default −z: a column resting on the bottom cap).
    indices : sequence of int, optional
        Bubbles that feel it (default: all).
    """

    def __init__(self, g, direction=(0.0, 0.0, -1.0), indices=None):
        self.g = check_number("g (force per bubble)", g, low=0.0)
        self.direction = check_direction("direction", direction)
        self.indices = None if indices is None else np.asarray(indices, dtype=int)

    def _positions(self, atoms):
        return atoms.positions if self.indices is None else atoms.positions[self.indices]

    def adjust_positions(self, atoms, new):
        pass

    def adjust_momenta(self, atoms, momenta):
        pass

    def adjust_forces(self, atoms, forces):
        if self.indices is None:
            forces += self.g * self.direction
        else:
            np.add.at(forces, self.indices, self.g * self.direction)

    def adjust_potential_energy(self, atoms):
        return -self.g * float(np.sum(self._positions(atoms) @ self.direction))

    def get_removed_dof(self, atoms):
        return 0

    def index_shuffle(self, atoms, ind):
        old = np.arange(len(atoms)) if self.indices is None else self.indices
        kept = set(old.tolist())
        self.indices = np.array([new for new, o in slice2enlist(ind, len(atoms)) if o in kept], dtype=int)

    def todict(self):
        return {
            "name": "Gravity",
            "kwargs": {
                "g": self.g,
                "direction": self.direction.tolist(),
                "indices": None if self.indices is None else self.indices.tolist(),
            },
        }

    def copy(self):
        return Gravity(**self.todict()["kwargs"])

    def __deepcopy__(self, memo):
        # Atoms.copy() deep-copies constraints on every calculator call: keep it cheap.
        new = object.__new__(Gravity)
        new.g, new.direction = self.g, self.direction.copy()
        new.indices = None if self.indices is None else self.indices.copy()
        return new

    def __repr__(self):
        return f"Gravity(g={self.g:g}, direction={self.direction.tolist()})"
