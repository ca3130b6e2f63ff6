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

import json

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


#: ``atoms.info`` key of the trap's record (JSON text), kept by formats that drop constraints (extxyz).
INFO_KEY = "trap"


def record_trap(atoms):
    """Write the attached trap's record into ``atoms.info['trap']`` (JSON text), or remove a stale one.

    The record is ``{"name": "RadialConfinement", "kwargs": {"k": ..., "axis": ..., "indices": ...}}``
    (k in force per D, axis in D).  Formats that keep no constraint, such as
    extxyz, keep it with the rest of ``info``; :func:`restore_trap` attaches it again.
    """
    trap = trap_of(atoms)
    if trap is None:
        atoms.info.pop(INFO_KEY, None)
    else:
        atoms.info[INFO_KEY] = json.dumps(trap.record())
    return trap


def restore_trap(atoms):
    """Attach the trap recorded in ``atoms.info['trap']`` if ``atoms`` has none; return the trap (or None).

    For frames read from formats without constraints (extxyz); files written by
    ASE's own writers (.traj, .json, .db) rebuild the trap themselves.
    """
    trap = trap_of(atoms)
    if trap is not None or INFO_KEY not in atoms.info:
        return trap
    record = atoms.info[INFO_KEY]
    record = json.loads(record) if isinstance(record, str) else record
    if not isinstance(record, dict) or record.get("name") != "RadialConfinement":
        raise ValueError(f"atoms.info[{INFO_KEY!r}] is not a RadialConfinement record: {record!r}")
    trap = RadialConfinement(**record["kwargs"])
    atoms.set_constraint(list(atoms.constraints) + [trap])
    return trap
