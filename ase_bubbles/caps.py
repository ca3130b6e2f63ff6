"""The two flat hard caps at z = 0 and z = L, kept in the cell.

L lives in ``atoms.cell[2, 2]`` so that changing it invalidates a calculator's
results automatically (ASE compares cells, not ``info``).  The trap axis sits at
the centre of the cell's xy face so that ``ase gui`` draws the chain inside its
box.  Units: lengths in D.
"""

import numpy as np

from .validation import check_number


def cap_separation(atoms):
    """Cap separation L = ``atoms.cell[2, 2]`` in D, checked to be finite and > 0."""
    return check_number("L (atoms.cell[2, 2], cap separation in D)", atoms.cell[2, 2], low=0.0, low_open=True)


def set_cap_separation(atoms, length):
    """Move the upper cap to z = ``length`` (D), keeping the cell orthorhombic."""
    length = check_number("length (cap separation in D)", length, low=0.0, low_open=True)
    cell = np.array(atoms.cell)
    cell[2] = [0.0, 0.0, length]
    atoms.set_cell(cell, scale_atoms=False)


def compress_to(atoms, length):
    """Move the upper cap to z = ``length`` (D) and scale every centre's z by the same factor.

    The affine map z → z L_new/L_old keeps each bubble's place between the caps,
    so a compressed chain does not start with its top bubbles pushed into the cap:
    the sweep's predictor of the next step, and the way to change L by hand
    before :func:`ase_bubbles.protocol.sweep.relax`.  (:func:`set_cap_separation` moves
    the cap alone.)
    """
    old = cap_separation(atoms)
    length = check_number("length (cap separation in D)", length, low=0.0, low_open=True)
    atoms.positions[:, 2] *= length / old
    set_cap_separation(atoms, length)


def cell_axis(atoms):
    """(x, y) of the tube axis in D: the centre of the cell's xy face."""
    cell = np.array(atoms.cell)
    return 0.5 * (cell[0, :2] + cell[1, :2])
