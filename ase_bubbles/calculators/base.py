"""What every bubble calculator shares: caps from the cell, walls, checks, extra results.

Besides ``energy``, ``free_energy`` (the same value) and ``forces``, a bubble
calculator leaves in ``results``:

- ``cap_forces``: (2,) normal force carried by the bottom and top cap (0 if
  absent), compressive positive;
- ``contacts``: (N,) int, contacts per bubble, caps and cylinder wall included;
- ``contact_pairs``: (C, 2) int, the contacts (m, i): i ≥ 0 another bubble;
  i < 0 a wall (−1 bottom cap, −2 top cap, −3 cylinder; Morse–Witten only —
  soft spheres list bubble pairs m < i, their wall contacts are counted in
  ``contacts``);
- ``wall_force``: only with a cylinder wall, the summed normal force it carries.

All but ``wall_force`` are ``implemented_properties``, so
``calc.get_property('cap_forces', atoms)`` computes them as ASE computes forces.

Walls (:mod:`ase_bubbles.walls`): the parameters ``caps`` (None: flat caps at
z = 0 and z = L = ``atoms.cell[2, 2]``; or slanted/absent ends) and
``cylinder_diameter`` (None: no cylinder; D_c in D, wider than the largest
bubble, coaxial with the trap axis at the centre of the cell's xy face).  Absent walls cost nothing.

These extra keys are not stored by ASE's file formats (the sweep records them
itself); the calculator's name (``soft_spheres``, ``morse_witten``: its ASE
registration) and all its parameters are (:meth:`todict`).  Units: lengths in D, forces and energies in the model's unit.
"""

import math

import numpy as np
from ase.calculators.calculator import Calculator, all_changes

from ..caps import cap_separation, cell_axis
from ..chain import bubble_diameters
from ..kernels.jacobian import SparseJacobian, forward_difference_jacobian
from ..validation import check_parameter_names, check_positions
from ..walls import cap_planes, check_caps, check_cylinder_diameter, is_flat

#: Wall parameters every bubble calculator takes (defaults: flat caps, no cylinder).
WALL_PARAMETERS = {"caps": None, "cylinder_diameter": None}


class BubbleCalculator(Calculator):
    """Base class: validates the geometry and dispatches to :meth:`compute`."""

    _cylinder = None  # (the checked cylinder of self.atoms,), None before the check (BubbleCalculator.cylinder)

    implemented_properties = ["energy", "free_energy", "forces", "cap_forces", "contacts", "contact_pairs"]
    #: Name under which ASE knows the calculator (``get_calculator_class``), also written to files.
    ase_name = None
    #: Does :meth:`probe` depend only on its arguments, the parameters and the last calculation's
    #: diameters and walls — no solver state carried from call to call (Morse–Witten's warm start is one)?
    stateless_probe = False

    def _get_name(self):
        return self.ase_name or super()._get_name()

    def todict(self, skip_default=False):
        """Every parameter (defaults included), so that a file keeps them even if a default changes."""
        return super().todict(skip_default=skip_default)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # ASE's get_property copies the atoms before calculate() copies them again; with
        # use_cache off it leaves the one copy to calculate().  The state comparison that
        # use_cache switches is check_state below, which ignores the flag.
        self.use_cache = False

    def set(self, **kwargs):
        check_parameter_names(type(self).__name__, kwargs, self.default_parameters)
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
        """``(axis (2,), D_c)`` in D of the cylinder wall around ``atoms``' axis, or None.

        Raises ``ValueError`` if the cylinder is not wider than the largest bubble of ``atoms``.
        For the calculated atoms (``self.atoms``: every force call and probe) it is checked once per
        system — again after a change of the parameters, the diameters or the cell
        (:meth:`calculate`), not on every force call.
        """
        if atoms is self.atoms and self._cylinder is not None:
            return self._cylinder[0]
        diameter = self.parameters.get("cylinder_diameter")
        if diameter is None:
            found = None
        else:
            check_cylinder_diameter(diameter, largest=bubble_diameters(atoms).max())
            axis = cell_axis(atoms)
            axis.flags.writeable = False  # shared by every call until the system changes
            found = axis, float(diameter)
        if atoms is self.atoms:
            self._cylinder = (found,)
        return found

    def reset(self):
        super().reset()
        self._cylinder = None  # checked again at the next calculation

    @staticmethod
    def cap_loads(loads, ends):
        """(2,) bottom/top cap forces from the loads of the caps present."""
        out = np.zeros(2)
        out[ends] = loads
        return out

    def check_state(self, atoms, tol=1e-15):
        # ASE's generic comparison (allclose on every array) costs more than a
        # soft-sphere force call; an exact comparison of what bubbles depend on
        # is equivalent at tol=1e-15.  Bytes, not elementwise ==: ASE asks on every
        # get_* call, cached or not, and a byte comparison costs a tenth of a
        # numpy one (it only differs for −0.0 against 0.0: a harmless recalculation).
        old = self.atoms
        if old is None or len(old) != len(atoms):
            return list(all_changes)
        changes = [name for name, a, b in (
            ("positions", old.positions, atoms.positions),
            ("numbers", old.numbers, atoms.numbers),
            ("cell", old.cell.array, atoms.cell.array),
            ("pbc", old.pbc, atoms.pbc),
        ) if a.dtype != b.dtype or a.tobytes() != b.tobytes()]
        d_old, d_new = old.arrays.get("diameters"), atoms.arrays.get("diameters")
        if (d_old is None) != (d_new is None) or d_old is not None and not np.array_equal(d_old, d_new):
            changes.append("numbers")  # per-bubble sizes change the system as numbers do
        return changes

    def calculate(self, atoms=None, properties=("energy",), system_changes=all_changes):
        # What ASE's Calculator.calculate does (keep a copy of the state), without its
        # working-directory check (no files here) and without a second Atoms.copy:
        # use_cache=False (__init__) stops get_property from making one too.
        if atoms is not None:
            self.atoms = atoms.copy()
        if any(change != "positions" for change in system_changes):
            self._cylinder = None  # diameters ("numbers") or cell changed: check the wall again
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

    def compute(self, positions, length, details=True):
        """Return ``(energy, forces, cap_forces, contacts, extra_results)`` for centres in D and
        cap separation ``length`` (D); with ``details=False`` only ``(energy, forces)`` (:meth:`probe`)."""
        raise NotImplementedError

    def probe(self, positions, length=None):
        """Energy and forces of this calculator at centres ``positions`` (N, 3) in D: the fast path.

        Pure arrays in and out, for code that evaluates many nearby geometries
        of one system (Jacobian probes, line searches, eigensolver products):
        no state check, no ``Atoms`` copy, no constraints (add the trap
        yourself, or use :func:`ase_bubbles.protocol.stability.total_probe`), nothing
        stored in ``results``.
        It runs the same kernel with the same caches (Morse–Witten: warm start
        and candidate contacts) as an ordinary ``get_forces``, so it returns
        what ``get_potential_energy(apply_constraint=False)`` and
        ``get_forces(apply_constraint=False)`` would at these positions, to
        round-off.  Everything else (cell, diameters, walls) is that of the
        last ordinary calculation; ``length`` is the cap separation L (D),
        default that of the last calculation.

        Returns ``(energy, forces)`` in the model's units (energy unit, force unit).
        """
        if self.atoms is None:
            raise RuntimeError("probe needs a previous calculation (get_forces) for the cell, "
                               "diameters and walls")
        if length is None:
            length = cap_separation(self.atoms)
        positions = np.asarray(positions, dtype=float)
        if not math.isfinite(positions.sum()):
            check_positions(positions)  # raises, naming the bubbles
        return self.compute(positions, length, details=False)

    def probe_ready(self, atoms):
        """Does :meth:`probe` at ``atoms``' positions and cap separation give what an ordinary calculation
        would, without one first?  Only for a :attr:`stateless_probe` whose last calculation differs from
        ``atoms`` at most in the positions and, with flat caps, in L (``cell[2, 2]``, passed to the probe):
        the sweep's affine predictor (:func:`ase_bubbles.caps.compress_to`)."""
        if not self.stateless_probe or self.atoms is None:
            return False
        changes = self.check_state(atoms)
        if "cell" in changes:
            old, new = self.atoms.cell.array, atoms.cell.array
            if not is_flat(self.parameters.get("caps")) or old.ravel()[:8].tobytes() != new.ravel()[:8].tobytes():
                return False
        return set(changes) <= {"positions", "cell"}

    def probe_forces(self, positions, length=None):
        """Forces (N, 3) of :meth:`probe` at centres ``positions`` and cap separation ``length`` (D)."""
        return self.probe(positions, length)[1]

    def force_jacobian(self, atoms, step=1e-5, sparse=False):
        """J = −∂F/∂x (3N, 3N) of this calculator's forces (constraints not included), force per D.

        Forward differences with step ``step`` (D) through :meth:`probe_forces` directly: ASE's
        per-call machinery (state check, Atoms copy, constraints) would cost about as much
        as a Morse–Witten solve at N = 10.  The results of the calculation at ``atoms``
        are left in place.  ``sparse=True`` returns the same matrix as a
        :class:`ase_bubbles.kernels.jacobian.SparseJacobian` (3N force calls and a dense
        intermediate: no cheaper at large N; the analytic Jacobians are).
        """
        base = self.get_forces(atoms)
        x0, length = self.atoms.positions.copy(), cap_separation(self.atoms)
        jac = forward_difference_jacobian(lambda x: self.probe_forces(x, length), x0, step, f0=base)
        return SparseJacobian(jac) if sparse else jac
