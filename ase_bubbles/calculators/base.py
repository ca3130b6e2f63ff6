"""What every bubble calculator shares: caps from the cell, walls, checks, extra results.

Besides ``energy``, ``free_energy`` (the same value) and ``forces``, a bubble
calculator leaves in ``results``:

``cap_forces``     (2,) normal force carried by the bottom and top cap (0 if absent),
                   compressive positive;
``contacts``       (N,) int, contacts per bubble, caps and cylinder wall included;
``contact_pairs``  (C, 2) int, the contacts (m, i): i ≥ 0 another bubble; i < 0 a
                   wall (−1 bottom cap, −2 top cap, −3 cylinder; Morse–Witten
                   only — soft spheres list bubble pairs m < i, their wall
                   contacts are counted in ``contacts``);
``wall_force``     only with a cylinder wall: the summed normal force it carries.

All but ``wall_force`` are ``implemented_properties``, so
``calc.get_property('cap_forces', atoms)`` computes them as ASE computes forces.

Walls (:mod:`ase_bubbles.walls`): the parameters ``caps`` (None: flat caps at
z = 0 and z = L = ``atoms.cell[2, 2]``; or slanted/absent ends) and
``cylinder_diameter`` (None: no cylinder; D_c in D, coaxial with the trap axis
at the centre of the cell's xy face).  Absent walls cost nothing.

These extra keys are not stored by ASE's file formats (the sweep records them
itself); the calculator's name (``soft_spheres``, ``morse_witten``: its ASE
registration) and all its parameters are (:meth:`todict`).  Units: lengths in D, forces and energies in the model's unit.
"""

import numpy as np
from ase.calculators.calculator import Calculator, all_changes

from ..caps import cap_separation, cell_axis
from ..stability import forward_difference_jacobian
from ..validation import check_positions
from ..walls import cap_planes, check_caps, check_cylinder_diameter, is_flat

#: Wall parameters every bubble calculator takes (defaults: flat caps, no cylinder).
WALL_PARAMETERS = {"caps": None, "cylinder_diameter": None}


class BubbleCalculator(Calculator):
    """Base class: validates the geometry and dispatches to :meth:`compute`."""

    implemented_properties = ["energy", "free_energy", "forces", "cap_forces", "contacts", "contact_pairs"]
    #: Name under which ASE knows the calculator (``get_calculator_class``), also written to files.
    ase_name = None

    def _get_name(self):
        return self.ase_name or super()._get_name()

    def todict(self, skip_default=False):
        """Every parameter (defaults included), so that a file keeps them even if a default changes."""
        return super().todict(skip_default=skip_default)

    def set(self, **kwargs):
        changed = super().set(**kwargs)
        if changed:
            self.reset()  # ASE only discards results on a geometry change
        return changed

    def _check_walls(self):
        check_caps(self.parameters.get("caps"))
        check_cylinder_diameter(self.parameters.get("cylinder_diameter"))

    def wall_planes(self, atoms):
        """Caps of ``atoms`` present as ``(planes (W, 2, 3), ends (W,))`` in D, or None
        for flat caps at z = 0 and z = L (the kernels' fast path)."""
        caps = self.parameters.get("caps")
        if is_flat(caps):
            return None
        return cap_planes(caps, cap_separation(atoms), cell_axis(atoms))

    def cylinder(self, atoms):
        """``(axis (2,), D_c)`` in D of the cylinder wall around ``atoms``' axis, or None."""
        diameter = self.parameters.get("cylinder_diameter")
        return None if diameter is None else (cell_axis(atoms), float(diameter))

    @staticmethod
    def cap_loads(loads, ends):
        """(2,) bottom/top cap forces from the loads of the caps present."""
        out = np.zeros(2)
        out[ends] = loads
        return out

    def check_state(self, atoms, tol=1e-15):
        # ASE's generic comparison (allclose on every array) costs more than a
        # soft-sphere force call; an exact comparison of what bubbles depend on
        # is equivalent at tol=1e-15 and an order of magnitude cheaper.
        old = self.atoms
        if old is None or len(old) != len(atoms):
            return list(all_changes)
        changes = [name for name, a, b in (
            ("positions", old.positions, atoms.positions),
            ("numbers", old.numbers, atoms.numbers),
            ("cell", old.cell.array, atoms.cell.array),
            ("pbc", old.pbc, atoms.pbc),
        ) if not (a == b).all()]
        d_old, d_new = old.arrays.get("diameters"), atoms.arrays.get("diameters")
        if (d_old is None) != (d_new is None) or d_old is not None and not (d_old == d_new).all():
            changes.append("numbers")  # per-bubble sizes change the system as numbers do
        return changes

    def calculate(self, atoms=None, properties=("energy",), system_changes=all_changes):
        super().calculate(atoms, properties, system_changes)
        if len(self.atoms) < 1:
            raise ValueError("atoms must contain at least one bubble")
        positions = check_positions(self.atoms.positions)
        length = cap_separation(self.atoms)
        energy, forces, cap_forces, contacts, extra = self.compute(positions, length)
        self.results = {
            "energy": energy,
            "free_energy": energy,
            "forces": forces,
            "cap_forces": cap_forces,
            "contacts": contacts,
            **extra,
        }

    def compute(self, positions, length):
        """Return ``(energy, forces, cap_forces, contacts, extra_results)`` for centres in D."""
        raise NotImplementedError

    #: Attributes that :meth:`compute` updates (e.g. a warm start) and that a Jacobian probe restores.
    _probe_restores = ()

    def probe_forces(self, positions, length):
        """Forces (N, 3) at centres ``positions`` (D) and cap separation ``length`` (D), nothing else."""
        return self.compute(positions, length)[1]

    def force_jacobian(self, atoms, step=1e-5):
        """J = −∂F/∂x (3N, 3N) of this calculator's forces (constraints not included), force per D.

        Forward differences with step ``step`` (D) through :meth:`probe_forces` directly: ASE's
        per-call machinery (state check, Atoms copy, constraints) would cost about as much
        as a Morse–Witten solve at N = 10.  The results of the calculation at ``atoms``
        are left in place.
        """
        base = self.get_forces(atoms)
        saved = {name: getattr(self, name) for name in self._probe_restores}
        x0, length = self.atoms.positions.copy(), cap_separation(self.atoms)
        try:
            return forward_difference_jacobian(lambda x: self.probe_forces(x, length), x0, step, f0=base)
        finally:
            self.__dict__.update(saved)
