"""The cylindrically symmetric harmonic trap of a spinning liquid-filled tube.

A bubble whose centre sits at distance r_perp from the axis feels the radial
body force F = −k r_perp (buoyancy in the centrifugal field, k = V Δρ ω²; source
paper §3 and :mod:`ase_bubbles.lab`), with energy ½ k r_perp².  Written the way ASE's own
:class:`ase.constraints.Hookean` is: a small serialisable constraint that adds
to the forces and to the potential energy.

Units: k in (force unit)/D — with the project's reduced units this is the
paper's ratio k/k_b (soft spheres, forces in k_b·D) or k/γ (Morse–Witten,
forces in γD); lengths in D.
"""

import numpy as np

from .bodyforce import BodyForce
from .caps import cell_axis
from .validation import check_number


class RadialConfinement(BodyForce):
    """Harmonic radial trap towards an axis parallel to z.

    Parameters
    ----------
    k : float
        Trap constant (≥ 0) in force per D: the paper's k/k_b or k/γ.
    axis : (2,) sequence of float or None
        (x, y) of the axis in D.  None (default): the tube axis of the atoms'
        cell, :func:`ase_bubbles.caps.cell_axis` — the centre of the cell's xy
        face, where :func:`ase_bubbles.chain.make_chain` puts the chain and where
        the calculators put a cylinder wall — read from the cell at every call,
        so the trap stays coaxial with the cell.
    indices : sequence of int, optional
        Bubbles that feel the trap (default: all).
    """

    def __init__(self, k, axis=None, indices=None):
        super().__init__(indices)
        self.k = check_number("k (trap constant, force per D)", k, low=0.0)
        if axis is not None:
            axis = np.asarray(axis, dtype=float)
            if axis.shape != (2,) or not np.all(np.isfinite(axis)):
                raise ValueError(f"axis must be None (the cell's axis) or two finite numbers (x, y) in D, "
                                 f"got {axis!r}")
        self.axis = axis

    def parameters(self):
        return {"k": self.k, "axis": None if self.axis is None else self.axis.tolist()}

    def axis_of(self, atoms):
        """(x, y) of the trap axis in D for ``atoms``: ``axis``, or the cell's axis if it is None."""
        return cell_axis(atoms) if self.axis is None else self.axis

    def _offsets(self, atoms):
        return self.selected(atoms.positions)[:, :2] - self.axis_of(atoms)

    def adjust_forces(self, atoms, forces):
        self.add(forces, -self.k * self._offsets(atoms), slice(0, 2))

    def adjust_potential_energy(self, atoms):
        return 0.5 * self.k * float(np.sum(self._offsets(atoms) ** 2))


def trap_of(atoms):
    """The :class:`RadialConfinement` attached to ``atoms``, or ``None``."""
    for c in atoms.constraints:
        if isinstance(c, RadialConfinement):
            return c
    return None
