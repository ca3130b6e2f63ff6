"""A uniform body force on every bubble: gravity (or buoyancy) along a fixed direction.

Each bubble feels F = g ĝ, with energy −g ĝ·Y (zero at the cell origin); in a
vertical column resting on a cap every bubble then carries the weight of
those above it.  Written the way :class:`ase_bubbles.trap.RadialConfinement`
is: a small serialisable constraint that adds to the forces and to the
potential energy.  Morse–Witten bubbles are not deformed by it at the order
of the model (∫G cos θ dΩ = 0): it enters through the force balance only.

Units: g is a force per bubble in the model's force unit (k_b·D or γD),
0 ≤ g ≤ :data:`MAX_G` = 1; positions in D.
"""

import numbers

import numpy as np

from .bodyforce import BodyForce
from .validation import check_number


#: Largest gravity force per bubble (k_b·D or γD).  One unit overlaps two soft spheres by a whole
#: diameter (f = k_b δ) and is half the largest contact force a Morse–Witten bubble holds at all
#: (8π e^{−11/6} γR ≈ 2.0 γD, docs/theory.md: Validity): a bubble under more is no bubble of these models.
MAX_G = 1.0


def check_g(name, g):
    """g as a float: a finite force per bubble in [0, :data:`MAX_G`] (k_b·D or γD), or ``ValueError``
    naming ``name``."""
    try:
        return check_number(f"{name} (force per bubble, k_b*D or gamma*D)", g, low=0.0, high=MAX_G)
    except ValueError as exc:
        if isinstance(g, bool) or not isinstance(g, numbers.Real):
            raise
        raise ValueError(f"{exc}: one unit already overlaps two soft spheres by a whole diameter and is half the "
                         "largest contact force a Morse-Witten bubble holds (2.0 gamma*D)") from None


def check_direction(name, direction):
    """A finite unit 3-vector (|d| = 1 within 1e-9) as an array, or ``ValueError`` naming ``name``."""
    d = np.asarray(direction, dtype=float) if np.ndim(direction) == 1 else np.full(0, np.nan)
    if d.shape != (3,) or not np.all(np.isfinite(d)) or abs(float(d @ d) - 1.0) > 1e-9:
        raise ValueError(f"{name} must be a unit vector of three finite numbers, got {direction!r}")
    return d


class Gravity(BodyForce):
    """Uniform body force g ĝ per bubble, energy −g Σ_i ĝ·Y_i.

    Parameters
    ----------
    g : float
        Force per bubble in the model's force unit (k_b·D or γD), in [0, :data:`MAX_G`] = [0, 1]:
        one unit overlaps two soft spheres by a whole diameter and is half the largest contact force
        of a Morse–Witten bubble.
    direction : (3,) sequence of float
        Unit vector ĝ of the force (default −z: a column resting on the bottom cap).
    indices : sequence of int, optional
        Bubbles that feel it (default: all).
    """

    def __init__(self, g, direction=(0.0, 0.0, -1.0), indices=None):
        super().__init__(indices)
        self.g = check_g("g", g)
        self.direction = check_direction("direction", direction)

    def parameters(self):
        return {"g": self.g, "direction": self.direction.tolist()}

    def adjust_forces(self, atoms, forces):
        self.add(forces, self.g * self.direction)

    def adjust_potential_energy(self, atoms):
        return -self.g * float(np.sum(self.selected(atoms.positions) @ self.direction))
