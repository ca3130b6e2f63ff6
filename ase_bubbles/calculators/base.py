"""What every bubble calculator shares: caps from the cell, checks, extra results.

Besides ``energy``, ``free_energy`` (the same value) and ``forces``, a bubble
calculator leaves in ``results``:

``cap_forces``  (2,) force carried by the caps at z = 0 and z = L, compressive positive;
``contacts``    (N,) int, contacts per bubble, caps included.

These extra keys are not stored by ASE's file formats (the sweep records them
itself).  Units: lengths in D, forces and energies in the model's unit.
"""

from ase.calculators.calculator import Calculator, all_changes

from ..caps import cap_separation
from ..validation import check_positions


class BubbleCalculator(Calculator):
    """Base class: validates the geometry and dispatches to :meth:`compute`."""

    implemented_properties = ["energy", "free_energy", "forces"]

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
