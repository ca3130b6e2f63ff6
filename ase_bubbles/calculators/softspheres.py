"""Soft spheres (Durian's bubble model) between two caps, as an ASE calculator."""

import numpy as np
import scipy.sparse as sp
from ase.constraints import FixAtoms

from ..chain import bubble_diameters
from ..caps import cap_separation
from ..kernels.jacobian import block_matrix
from ..kernels.softspheres import (LAWS, cylinder_hessian, cylinder_overlaps, overlap_gradients, soft_sphere_forces,
                                   soft_sphere_hessian)
from ..validation import check_choice, check_number, check_positions
from .base import WALL_PARAMETERS, BubbleCalculator


class SoftSpheres(BubbleCalculator):
    """Harmonic or Hertzian soft spheres with hard-ish caps at z = 0 and z = L.

    Energy (docs/theory.md: Soft spheres; source paper §3.1)::

        E = Σ_pairs V(δ_ij; k_b) + Σ_i V(δ_iw; k_w),   δ_ij = (d_i + d_j)/2 − |Y_i − Y_j|

    with V = k δ²/2 (``law='hooke'``) or (2/5) k δ^{5/2} (``law='hertz'``).  The
    radial trap is a constraint (:class:`ase_bubbles.trap.RadialConfinement`).
    L is read from ``atoms.cell[2, 2]``; diameters from ``atoms.arrays['diameters']``
    (default 1).  Wall overlaps: flat cap d/2 − z or z + d/2 − L; slanted cap
    d/2 − (Y − P)·n (P the pivot on the axis, n the inward normal); cylinder
    r_perp + d/2 − D_c/2; all with stiffness k_w.

    Parameters
    ----------
    k_b : float
        Pair stiffness (> 0).  The project's force unit is k_b·D, so the default
        1.0 means "the reference stiffness"; the paper maps bubbles with k_b = γ/2.
    k_w : float or None
        Cap stiffness (> 0); ``None`` means equal to ``k_b``.  The source paper
        does not give it; k_w = k_b makes a cap act like a mirror-image sphere at
        half the overlap.
    law : {'hooke', 'hertz'}
        Overlap law.
    caps : dict or None
        None: flat caps.  ``{'bottom': spec, 'top': spec}`` with spec 'flat',
        'none' (absent) or ``{'angle': α, 'azimuth': φ}`` in degrees: tilted by
        α about the point where the axis meets the cell's cap, the inward normal
        leaning towards φ (:mod:`ase_bubbles.walls`).
    cylinder_diameter : float or None
        Diameter D_c (D) of a hard cylinder wall coaxial with the trap axis, wider
        than the largest bubble (a narrower one is refused: by ``make_system``
        before any work, else at the first calculation);
        None: no wall (and no wall search).

    Units: lengths in D, forces in k_b·D, energies in k_b·D² (Hooke).
    """

    ase_name = "soft_spheres"
    stateless_probe = True
    default_parameters = {"k_b": 1.0, "k_w": None, "law": "hooke", **WALL_PARAMETERS}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._check_parameters()

    def set(self, **kwargs):
        changed = super().set(**kwargs)
        self._check_parameters()
        return changed

    def _check_parameters(self):
        p = self.parameters
        check_number("k_b (pair stiffness, k_b units)", p.k_b, low=0.0, low_open=True)
        if p.k_w is not None:
            check_number("k_w (cap stiffness, k_b units)", p.k_w, low=0.0, low_open=True)
        check_choice("law", p.law, LAWS)
        self._check_walls()

    def compute(self, positions, length, details=True):
        p = self.parameters
        k_w = p.k_b if p.k_w is None else p.k_w
        diameters = bubble_diameters(self.atoms)
        walls = self.wall_planes(self.atoms)
        cylinder = self.cylinder(self.atoms)
        terms = soft_sphere_forces(positions, diameters, length, p.k_b, k_w, p.law,
                                   planes=None if walls is None else walls[0], details=details)
        if not details:
            energy, forces = terms
            if cylinder is not None:
                e_c, f_c = cylinder_overlaps(positions, 0.5 * diameters, *cylinder, k_w, p.law)[:2]
                energy, forces = energy + e_c, forces + f_c
            return float(energy), forces
        energy, forces, cap_forces, contacts, pairs = terms
        extra = {"contact_pairs": pairs}
        if walls is not None:
            cap_forces = self.cap_loads(cap_forces, walls[1])
        if cylinder is not None:
            e_c, f_c, load, c_c = cylinder_overlaps(positions, 0.5 * diameters, *cylinder, k_w, p.law)
            energy, forces, contacts = energy + e_c, forces + f_c, contacts + c_c
            extra["wall_force"] = load
        return float(energy), forces, cap_forces, contacts, extra

    def overlap_gradients(self, atoms, reach):
        """The contacts within ``reach`` (D) of touching: ``(rows (M, N, 3), overlaps (M,) in D, stiffness (M,)
        in force per D)`` (:func:`ase_bubbles.kernels.softspheres.overlap_gradients`), for Hooke's law; None
        for Hertz's (whose energy has no kink at contact).  Pinned coordinates have zero rows, as in
        :meth:`hessian`."""
        p = self.parameters
        if p.law != "hooke":
            return None
        k_w = p.k_b if p.k_w is None else p.k_w
        positions, diameters, length = check_positions(atoms.positions), bubble_diameters(atoms), cap_separation(atoms)
        walls = self.wall_planes(atoms)
        rows, overlaps, stiffness = overlap_gradients(positions, diameters, length, reach, p.k_b, k_w,
                                                      None if walls is None else walls[0], self.cylinder(atoms))
        fixed = [c.index for c in atoms.constraints if isinstance(c, FixAtoms)]
        if fixed:
            rows[:, np.concatenate(fixed)] = 0.0
        return rows, overlaps, stiffness

    def hessian(self, atoms, sparse=False):
        """Analytic Hessian (3N, 3N) of the calculator's energy (trap excluded), force per D.

        ``sparse=False``: a dense array; ``sparse=True``: a CSR matrix with one 3×3 block per
        touching pair and per sphere (O(N) memory, for long columns).
        Coordinates held by :class:`ase.constraints.FixAtoms` (pinned bubbles)
        are not degrees of freedom: their rows and columns are zero.
        """
        p = self.parameters
        k_w = p.k_b if p.k_w is None else p.k_w
        positions, diameters, length = check_positions(atoms.positions), bubble_diameters(atoms), cap_separation(atoms)
        walls = self.wall_planes(atoms)
        hess = soft_sphere_hessian(positions, diameters, length, p.k_b, k_w, p.law,
                                   planes=None if walls is None else walls[0], sparse=sparse)
        n = len(positions)
        cylinder = self.cylinder(atoms)
        if cylinder is not None:
            blocks = cylinder_hessian(positions, 0.5 * diameters, *cylinder, k_w, p.law)
            hess = hess + block_matrix(np.arange(n), np.arange(n), blocks, n, sparse)
        fixed = [c.index for c in atoms.constraints if isinstance(c, FixAtoms)]
        if fixed:
            keep = np.ones(3 * n)
            keep[(3 * np.concatenate(fixed)[:, None] + np.arange(3)).ravel()] = 0.0
            hess = (sp.diags(keep) @ hess @ sp.diags(keep)).tocsr() if sparse else keep[:, None] * hess * keep
        return hess
