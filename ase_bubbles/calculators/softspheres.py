"""Soft spheres (Durian's bubble model) between two flat caps, as an ASE calculator."""

from ..chain import bubble_diameters
from ..caps import cap_separation
from ..kernels.softspheres import LAWS, soft_sphere_forces, soft_sphere_hessian
from ..validation import check_choice, check_number, check_positions
from .base import BubbleCalculator


class SoftSpheres(BubbleCalculator):
    """Harmonic or Hertzian soft spheres with hard-ish caps at z = 0 and z = L.

    Energy (physics.md §2; source paper §3.1)::

        E = Σ_pairs V(δ_ij; k_b) + Σ_i V(δ_iw; k_w),   δ_ij = (d_i + d_j)/2 − |Y_i − Y_j|

    with V = k δ²/2 (``law='hooke'``) or (2/5) k δ^{5/2} (``law='hertz'``).  The
    radial trap is a constraint (:class:`ase_bubbles.trap.RadialConfinement`).
    L is read from ``atoms.cell[2, 2]``; diameters from ``atoms.info['diameters']``
    (default 1).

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

    Units: lengths in D, forces in k_b·D, energies in k_b·D² (Hooke).
    """

    default_parameters = {"k_b": 1.0, "k_w": None, "law": "hooke"}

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

    def compute(self, positions, length):
        p = self.parameters
        k_w = p.k_b if p.k_w is None else p.k_w
        energy, forces, cap_forces, contacts, pairs = soft_sphere_forces(
            positions, bubble_diameters(self.atoms), length, p.k_b, k_w, p.law
        )
        return float(energy), forces, cap_forces, contacts, {"pairs": pairs}

    def hessian(self, atoms):
        """Analytic Hessian (3N, 3N) of the calculator's energy (trap excluded), force per D."""
        p = self.parameters
        return soft_sphere_hessian(
            check_positions(atoms.positions), bubble_diameters(atoms), cap_separation(atoms),
            p.k_b, p.k_b if p.k_w is None else p.k_w, p.law,
        )
