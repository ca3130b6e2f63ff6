"""Morse–Witten bubbles between two caps (flat or slanted) and in a cylinder, as an ASE calculator."""

import warnings

import numpy as np
from ase.calculators.calculator import CalculationFailed

from ..chain import bubble_diameters
from ..kernels import contacts as ct
from ..kernels import morse_witten as mw
from ..kernels.morse_witten import F_MAX_MONOTONE
from ..units import ENERGY_R_TO_D, FORCE_R_TO_D, RADIUS
from ..validation import check_choice, check_int, check_number
from .base import WALL_PARAMETERS, BubbleCalculator


_BOTH_CAPS = np.arange(2)
_BOTH_CAPS.flags.writeable = False


class MorseWittenFailed(CalculationFailed):
    """The contact problem has no trustworthy solution at this geometry.

    Raised for two loaded contacts of one bubble too close together (the
    point-force picture fails, the solution is not unique), forces beyond the
    model (f ≥ 8π e^{−11/6} γR, or above ``max_force`` with
    ``validity='raise'``) and a Newton solve that did not converge.  The kernel
    exception is chained (``__cause__``) and carries the partial solution.
    """


class ModelValidityWarning(UserWarning):
    """Contact forces above ``max_force``: the Morse–Witten law is inaccurate there."""


class MorseWitten(BubbleCalculator):
    """Equal-volume Morse–Witten bubbles with hard caps at z = 0 and z = L (default flat).

    Every contact c carries one force f_c ≥ 0 (Newton's third law built in),
    found by the exact simultaneous solve of :mod:`ase_bubbles.kernels.contacts`:
    the surface displacements of the corrected Morse–Witten law

        x_m(c) = s(f_c) − Σ_{c' ≠ c on m} G(θ_cc') f_c',   s(f) = (f/24π)[5 + 6 ln(f/8π)]

    (units R, γR; docs/theory.md: The displacement law) of the two sides of a contact add up to the
    centre distance, with the complementarity f ≥ 0, gap ≥ 0, f·gap = 0.  The
    energy is the stored surface energy of docs/theory.md: Energy.  L is read from
    ``atoms.cell[2, 2]``.

    Parameters
    ----------
    gamma : float
        Surface tension (> 0) in units of the reference γ (default 1, so that
        forces read in γD and energies in γD²).
    forces : {'contact', 'gradient'}
        'contact' (default, the source paper's definition): the sum of the
        contact forces on each centre, along the centre lines.  'gradient': the
        exact −∇E, which adds a small many-body bending term (tilting two
        antipodal contacts by ε costs (11/48π) f² ε², docs/theory.md: Energy).  The two
        agree at straight and symmetric configurations and to leading order in
        f elsewhere; 'gradient' makes ASE's line searches exact.
    validity : {'warn', 'raise', 'ignore'}
        What to do when a contact force exceeds ``max_force`` ('warn': a
        :class:`ModelValidityWarning` once per calculator until :meth:`reset`;
        ``results['max_contact_force']`` always has the value).
    max_force : float
        Largest contact force (γD) where the model is trusted.  Default 0.3 γD
        (0.6 γR): against an exact Young–Laplace solution MW over-predicts the
        indentation by 8.8 % at 0.59 γR and 14 % at 1.1 γR (docs/theory.md: Validity).
        Beyond 8π e^{−11/6} γR ≈ 2.0 γD the law itself is not monotone and the
        calculator always refuses.
    tol : float
        Relative KKT tolerance of the contact solve.
    max_iter : int
        Newton steps of the contact solve.
    min_angle : float
        Smallest angle (rad) between two loaded contacts of one bubble; closer
        facets make the solution non-unique (:class:`MorseWittenFailed`).
    caps : dict or None
        None: flat caps.  ``{'bottom': spec, 'top': spec}`` with spec 'flat',
        'none' (absent) or ``{'angle': α, 'azimuth': φ}`` in degrees
        (:mod:`ase_bubbles.walls`).  A slanted cap is a plane like any other in
        the contact solve: its contact direction is its normal, its geometry
        x = h/R − 1 with h the centre-to-plane distance.
    cylinder_diameter : float or None
        Diameter D_c (D) of a hard cylinder wall coaxial with the trap axis, wider
        than the largest bubble (a narrower one is refused: by ``make_system``
        before any work, else at the first calculation);
        None: no wall.  For each bubble the wall is its tangent plane at the
        bubble's azimuth (contact direction radial, h = D_c/2 − r_perp), in the
        same exact solve (:func:`ase_bubbles.kernels.contacts.cylinder_walls`).

    Body forces (trap, gravity) do not deform a bubble at the order of the
    model (∫G cos θ dΩ = 0): they enter through the centres' force balance only.

    State: the contact solution of the last solve, at whatever geometry
    (an ordinary call or a :meth:`probe`), is the warm start of the next one:
    its candidate contacts and their index arrays (reused while the candidate
    set is unchanged) and its forces.  The solution of the last ordinary call
    is kept apart, for the force Jacobian and :meth:`contact_geometry`.  Both
    are cleared by :meth:`reset`.  The contact problem is convex, so results
    do not depend on call history: the warm start changes the cost only.

    Extra results (γD, D): ``contact_pairs`` (C, 2) of loaded contacts (m, i),
    i < 0 a wall (−1: bottom cap, −2: top cap, −3: cylinder); ``contact_forces`` (C,);
    ``max_contact_force``; ``solver_iterations``.  The contact points and the
    surface displacements of the same contacts are computed on demand by
    :meth:`contact_geometry`.

    Units: lengths in D, forces in γD, energies in γD².
    """

    implemented_properties = BubbleCalculator.implemented_properties + ["contact_forces", "max_contact_force"]
    ase_name = "morse_witten"
    default_parameters = {"gamma": 1.0, "forces": "contact", "validity": "warn", "max_force": 0.3,
                          "tol": 1e-12, "max_iter": 50, "min_angle": float(np.pi / 6), **WALL_PARAMETERS}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._check_parameters()
        self._solution = self._warm = None
        self._walls = (None, None)
        self._warned = False

    def set(self, **kwargs):
        changed = super().set(**kwargs)
        self._check_parameters()
        return changed

    def reset(self):
        super().reset()
        self._solution = self._warm = None
        self._walls = (None, None)
        self._warned = False

    def _check_parameters(self):
        p = self.parameters
        check_number("gamma (surface tension, γ units)", p.gamma, low=0.0, low_open=True)
        check_choice("forces", p.forces, ("contact", "gradient"))
        check_choice("validity", p.validity, ("warn", "raise", "ignore"))
        check_number("max_force (γD)", p.max_force, low=0.0, high=F_MAX_MONOTONE * FORCE_R_TO_D, low_open=True)
        check_number("tol", p.tol, low=0.0, high=1e-3, low_open=True)
        check_int("max_iter", p.max_iter, low=1)
        check_number("min_angle (rad)", p.min_angle, low=0.0, high=np.pi / 2)
        self._check_walls()

    def _solve(self, positions, length):
        """The exact contact solve at centres ``positions`` (D); returns the solution and the walls used."""
        p = self.parameters
        limit = p.max_force / FORCE_R_TO_D if p.validity == "raise" else None
        centres = positions / RADIUS
        planes = self.wall_planes(self.atoms)
        if planes is None:
            if self._walls[0] != length:  # validated once per cap separation, not on every call
                self._walls = (length, ct.Walls(ct.cap_walls(length / RADIUS)))
            walls, ends = self._walls[1], _BOTH_CAPS
        else:
            walls, ends = np.stack([planes[0][:, 0] / RADIUS, planes[0][:, 1]], axis=1), planes[1]
        cylinder = self.cylinder(self.atoms)
        bubble_walls = None if cylinder is None else ct.cylinder_walls(
            centres, 0.5 * cylinder[1] / RADIUS, cylinder[0] / RADIUS, turn=True)  # the Jacobian needs the turn
        try:
            sol = ct.solve_contacts(centres, walls, warm_start=self._warm, bubble_walls=bubble_walls,
                                    tol=p.tol, max_iter=p.max_iter, min_angle=p.min_angle, max_valid_force=limit)
        except ct.ContactSolveError as exc:
            raise MorseWittenFailed(f"Morse-Witten contact solve failed at L = {length:.6g} D: {exc}") from exc
        self._warm = sol
        return sol, ends, planes, cylinder

    def _validity_message(self, f_max, where=""):
        p = self.parameters
        return (f"Morse-Witten contact force {f_max:.3g} γD{' ' + where if where else ''} exceeds max_force = "
                f"{p.max_force:g} γD: the model over-predicts indentations there (docs/theory.md: Validity)")

    def validity_warning(self, where=""):
        """The model-validity message for the last calculated state, or None if it is within ``max_force``
        (or ``validity`` is not 'warn'); ``where`` names the state in the message."""
        p = self.parameters
        f_max = self.results.get("max_contact_force")
        if p.validity != "warn" or f_max is None or not f_max > p.max_force * p.gamma:
            return None
        return self._validity_message(f_max, where)

    def _centre_forces(self, sol):
        """Forces (N, 3) on the centres in γD of a contact solution."""
        return sol.centre_forces(self.parameters.forces) * (FORCE_R_TO_D * self.parameters.gamma)

    @property
    def analytic_jacobian(self):
        """True if :meth:`force_jacobian` is analytic (contact forces)."""
        return self.parameters.forces == "contact"

    def force_jacobian(self, atoms, step=1e-5, sparse=False):
        """J = −∂F/∂x (3N, 3N) of the Morse–Witten forces, γD per D (constraints not included).

        Contact forces: analytic, by implicit differentiation of the contact problem
        (:meth:`ase_bubbles.kernels.contacts.ContactSolution.centre_force_jacobian`), dense or,
        with ``sparse=True``, as the sparse factors of its Schur complement
        (:class:`ase_bubbles.kernels.jacobian.SparseJacobian`, O(N) memory);
        gradient forces: forward differences with step ``step`` (D).
        """
        if self.parameters.forces != "contact":
            return super().force_jacobian(atoms, step, sparse)
        self.get_forces(atoms)
        scale = -FORCE_R_TO_D * self.parameters.gamma / RADIUS
        jac = self._solution.centre_force_jacobian(sparse=sparse)
        return jac.scaled(scale) if sparse else scale * jac

    def compute(self, positions, length, details=True):
        p = self.parameters
        if not details:  # a probe: the solve and the forces only (diameters checked by the last ordinary call)
            sol = self._solve(positions, length)[0]
            return float(sol.energy * ENERGY_R_TO_D * p.gamma), self._centre_forces(sol)
        if not np.all(bubble_diameters(self.atoms) == 1.0):
            raise ValueError("MorseWitten models equal bubbles: atoms.arrays['diameters'] must all be 1 (D)")
        sol, ends, planes, cylinder = self._solve(positions, length)
        self._solution = sol
        loaded = sol.forces > 0
        force_d = sol.forces * (FORCE_R_TO_D * p.gamma)
        f_max = float(force_d.max(initial=0.0))
        if p.validity == "warn" and f_max > p.max_force * p.gamma and not self._warned:
            self._warned = True  # once per calculator (until reset), not on every force call
            warnings.warn(self._validity_message(f_max, f"at L = {length:.6g} D"), ModelValidityWarning,
                          stacklevel=2)
        pairs = sol.pairs[loaded]
        n = len(positions)
        contacts = np.bincount(pairs[:, 0], minlength=n) + np.bincount(pairs[pairs[:, 1] >= 0, 1], minlength=n)
        loads = sol.wall_loads * (FORCE_R_TO_D * p.gamma)
        cap_forces = self.cap_loads(loads[: len(ends)], ends)
        extra = {
            "contact_pairs": pairs,
            "contact_forces": force_d[loaded],
            "max_contact_force": f_max,
            "solver_iterations": sol.iterations,
        }
        if planes is not None or cylinder is not None:
            # kernel wall numbers (caps present, then the cylinder) -> −1 bottom, −2 top, −3 cylinder
            label = np.append(ends, 2)
            wall = pairs[:, 1] < 0
            pairs = pairs.copy()
            pairs[wall, 1] = -1 - label[-1 - pairs[wall, 1]]
            extra["contact_pairs"] = pairs
        if cylinder is not None:
            extra["wall_force"] = float(loads[len(ends)])
        forces = self._centre_forces(sol)
        return float(sol.energy * ENERGY_R_TO_D * p.gamma), forces, cap_forces, contacts, extra

    def free_gaps(self, atoms=None):
        """Every candidate contact's free gap: ``(pairs (C, 2), φ (C,) in D)`` of the last calculation.

        φ_c = gap_c + n_c s(f_c): the surface gap along the centre line with the contact's own self
        term left out (n_c = 2 sides, 1 for a cap; s the self displacement, docs/theory.md: The
        displacement law) — the gap where the contact is open (f_c = 0), the indentation of its own
        self term where it is closed (gap_c = 0), continuous where it opens or closes (docs/theory.md,
        "Contact events").  Pairs in the kernel's numbering (i < 0: wall −1 − i, −1 the bottom cap,
        −2 the top cap when only the caps are walls).
        """
        if atoms is not None:
            self.get_property("forces", atoms)
        sol = self._solution
        if sol is None:
            raise RuntimeError("free_gaps: no calculation yet")
        sides = np.where(sol.pairs[:, 1] >= 0, 2.0, 1.0)
        return sol.pairs, (sol.gaps + sides * mw.self_term(sol.forces)) * RADIUS

    def contact_geometry(self, atoms=None):
        """Contact points and displacements of the loaded contacts of the last calculation.

        Returns a dict: ``points`` (C, 3) in D; ``p`` (C,) the paper's parameter
        (point = p Y_m + (1 − p) Y_i; for a cap Y_i is the foot on the cap);
        ``offsets`` (C, 2) the surface displacements x_m(c), x_i(c) in R
        (negative: indented; column 1 is 0 for a cap); ``directions`` (C, 3)
        unit vectors from Y_m towards the contact.  In the order of
        ``results['contact_pairs']``.
        """
        if atoms is not None:
            self.get_property("forces", atoms)
        sol = self._solution
        if sol is None:
            raise RuntimeError("no Morse-Witten calculation yet: call get_forces first")
        loaded = sol.forces > 0
        return {"points": sol.points[loaded] * RADIUS, "p": sol.p[loaded], "offsets": sol.x[loaded],
                "directions": sol.geometry.direction[loaded]}
