"""The control parameters a sweep continues in: the cap separation L, or the trap stiffness k.

Quasi-static compression is natural-parameter continuation in L at fixed k; spinning the tube
up or down is the same in k at fixed L (the rotating-tube packings of Lee, Gizynski & Grzybowski,
Adv. Mater. 29, 1704274 (2017), interconverted by accelerating or decelerating the fluid).  The
continuation (:class:`ase_bubbles.protocol.continuation.Continuation`), the transitions' bisection
(:func:`ase_bubbles.protocol.transitions.locate_transitions`) and the bifurcation search
(:func:`ase_bubbles.protocol.bifurcations.locate_bifurcations`) see the parameter only through one of
these objects:

* ``value(atoms)`` and ``set(atoms, p)``: read and set it (L: the upper cap, ``atoms.cell[2, 2]``;
  k: the attached :class:`~ase_bubbles.trap.RadialConfinement`'s ``k``);
* ``stretched(positions, p_old, p_new)``: the affine predictor, where a step starts (L: every
  centre's z scaled by L_new/L_old, :func:`ase_bubbles.caps.compress_to`; k: the positions
  unchanged — the trap changes under the bubbles, which then relax, as in the experiment);
* ``force_rate(atoms)``: ∂F/∂p of the total forces at fixed positions, the right-hand side of the
  branch tangent J dx/dp = ∂F/∂p (J = −∂F/∂x).  For k it is analytic: F_trap = −k (x − x_a, y − y_a, 0)
  per trapped bubble (docs/theory.md), so ∂F/∂k = −(x − x_a, y − y_a, 0); for L a central difference
  of the cap position (δ = :data:`RATE_DELTA` D), the positions held.

Units: L in D; k the trap constant in force per D (:class:`~ase_bubbles.trap.RadialConfinement`: the ratio
k/k_b or k/γ times the model's stiffness, so the ratio itself with the default k_b = γ = 1); ∂F/∂L in
force per D, ∂F/∂k in D.
"""

import numpy as np

from ..caps import cap_separation, set_cap_separation
from ..trap import trap_of
from ..validation import check_number

#: Cap displacement (D) of the central difference ∂F/∂L (:meth:`CapSeparation.force_rate`).
RATE_DELTA = 1e-6


class CapSeparation:
    """L, the separation of the caps (D): compression (L falling) and expansion."""

    name = "L"
    #: Name of the per-step dataset and of the located events' values (``transition_length``, ...).
    dataset = "length"

    def value(self, atoms):
        return cap_separation(atoms)

    def set(self, atoms, value):
        set_cap_separation(atoms, value)

    def stretched(self, positions, old, new):
        """The affine predictor at L = ``new`` of ``positions`` at ``old`` (D): z scaled by new/old."""
        x = np.array(positions, dtype=float)
        x[:, 2] *= new / old
        return x

    def predict(self, atoms, value):
        """Move the cap to ``value`` and the centres to the affine predictor (:func:`ase_bubbles.caps.compress_to`)."""
        from ..caps import compress_to

        compress_to(atoms, value)

    def force_rate(self, atoms, probe):
        """∂F/∂L (3N,) at the current positions by a central difference of the cap, ±:data:`RATE_DELTA` D;
        ``probe`` is ``stability.total_probe``.  Leaves L and the positions as they were."""
        length, x = cap_separation(atoms), atoms.positions.copy()
        try:
            sides = []
            for side in (length + RATE_DELTA, length - RATE_DELTA):
                set_cap_separation(atoms, side)
                sides.append(probe(atoms)(x)[1].ravel())
        finally:
            set_cap_separation(atoms, length)
            atoms.positions = x
        return (sides[0] - sides[1]) / (2 * RATE_DELTA)


class TrapStiffness:
    """k, the trap constant (force per D: the ratio k/k_b or k/γ): spin-up (k rising) and spin-down."""

    name = "k"
    dataset = "k"

    @staticmethod
    def trap(atoms):
        trap = trap_of(atoms)
        if trap is None:
            raise ValueError("a sweep in k needs a RadialConfinement attached to atoms (the trap whose k it varies)")
        return trap

    def value(self, atoms):
        return float(self.trap(atoms).k)

    def set(self, atoms, value):
        # the trap acts as a constraint, applied after the calculator at every call: no cached result to reset
        self.trap(atoms).k = check_number("k (trap constant, force per D)", value, low=0.0, low_open=True)

    def check(self, name, value):
        """``value`` checked as a trap constant (force per D, > 0: a sweep in k needs a trap to hold the chain)."""
        return check_number(f"{name} (trap ratio k/k_b or k/gamma, > 0)", value, low=0.0, low_open=True)

    def stretched(self, positions, old, new):
        """The predictor at k = ``new`` of ``positions`` at ``old``: the same positions (a copy)."""
        return np.array(positions, dtype=float)

    def predict(self, atoms, value):
        """Set k to ``value``; the bubbles stay where they are."""
        self.set(atoms, value)

    def force_rate(self, atoms, probe=None):
        """∂F/∂k (3N,) = −(x − x_a, y − y_a, 0) on the trapped bubbles, 0 elsewhere (D): analytic."""
        trap = self.trap(atoms)
        rate = np.zeros((len(atoms), 3))
        offsets = atoms.positions[:, :2] - trap.axis_of(atoms)
        index = slice(None) if trap.indices is None else trap.indices
        rate[index, :2] = -offsets[index]
        return rate.ravel()


CAP_SEPARATION = CapSeparation()
TRAP_STIFFNESS = TrapStiffness()
#: The parameters by name (``sweep(vary=...)``, ``ase-bubbles sweep --vary``).
PARAMETERS = {"L": CAP_SEPARATION, "k": TRAP_STIFFNESS}


def parameter_named(name):
    """The parameter object of ``name`` ('L' or 'k'); a ValueError naming the allowed ones otherwise."""
    if isinstance(name, (CapSeparation, TrapStiffness)):
        return name
    if name not in PARAMETERS:
        raise ValueError(f"vary must be 'L' (cap separation, D) or 'k' (trap ratio k/k_b or k/gamma), got {name!r}")
    return PARAMETERS[name]


def renamed(arrays, parameter):
    """The datasets ``arrays`` of located events named for ``parameter``: as they are for L
    (``transition_length``, ``transition_bracket``, ...); for k ``*_length`` → ``*_k`` and ``*_bracket`` →
    ``*_k_bracket`` (values in k/k_b or k/γ)."""
    if parameter.name == "L":
        return arrays
    out = {}
    for key, value in arrays.items():
        if key.endswith("_length"):
            key = key[: -len("length")] + parameter.dataset
        elif key.endswith("_bracket"):
            key = key[: -len("bracket")] + parameter.dataset + "_bracket"
        out[key] = value
    return out

