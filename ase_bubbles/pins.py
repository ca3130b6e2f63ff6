"""Bubbles glued to the caps: ASE's FixAtoms, with the fixed points riding on their cap.

The source paper's outlook (§4): end spheres glued slightly off-centre onto
the stoppers as a template for strained or chiral structures.  A glued
bubble carries no force of its own (its force is zero, like any atom held
by :class:`ase.constraints.FixAtoms`) and is not a degree of freedom.  A
sweep moves the upper cap: a bubble glued to the top cap keeps its height
below it (z − L fixed), one glued to the bottom cap stays where it is.  The
sweep's affine predictor moves every centre; the next optimiser step puts the
glued ones back on their anchors.

Written to files as a plain ``FixAtoms`` (ASE can read it back); the anchors
are a run-time rule recorded with the scene.  Units: positions in D.
"""

import numpy as np
from ase.constraints import FixAtoms
from ase.constraints.constraint import slice2enlist


class GluedBubbles(FixAtoms):
    """FixAtoms whose fixed positions follow their cap as L = ``atoms.cell[2, 2]`` changes.

    Parameters
    ----------
    indices : sequence of int
        Glued bubbles (≥ 0, no duplicates).
    positions : (P, 3) array
        Their positions in D (cell coordinates) at the cap separation ``length``.
    top : (P,) sequence of bool, optional
        Glued to the top cap (moves with L) rather than the bottom one (default all False).
    length : float
        Cap separation L in D at which ``positions`` hold.
    """

    def __init__(self, indices, positions, top=None, length=0.0):
        super().__init__(indices=np.asarray(indices, dtype=int))
        self.anchors = np.array(positions, dtype=float).reshape(len(self.index), 3)
        self.top = np.zeros(len(self.index), bool) if top is None else np.array(top, dtype=bool)
        self.length = float(length)

    def targets(self, atoms):
        """(P, 3) positions in D the glued bubbles must have at ``atoms``' cap separation."""
        pos = self.anchors.copy()
        pos[self.top, 2] += atoms.cell[2, 2] - self.length
        return pos

    def adjust_positions(self, atoms, new):
        new[self.index] = self.targets(atoms)

    def index_shuffle(self, atoms, ind):
        where = {old: k for k, old in enumerate(self.index.tolist())}
        kept = [(new, where[old]) for new, old in slice2enlist(ind, len(atoms)) if old in where]
        if not kept:
            raise IndexError("All indices in GluedBubbles not part of slice")
        self.index = np.array([new for new, _ in kept], dtype=int)
        order = [k for _, k in kept]
        self.anchors, self.top = self.anchors[order], self.top[order]

    def copy(self):
        return GluedBubbles(self.index.copy(), self.anchors, self.top, self.length)

    def __deepcopy__(self, memo):
        # Atoms.copy() deep-copies constraints on every calculator call: keep it cheap.
        new = object.__new__(GluedBubbles)
        new.index, new.anchors, new.top = self.index.copy(), self.anchors.copy(), self.top.copy()
        new.length = self.length
        return new

    def __repr__(self):
        return f"GluedBubbles(indices={self.index.tolist()}, top={self.top.tolist()})"
