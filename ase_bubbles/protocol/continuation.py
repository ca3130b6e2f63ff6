"""Natural-parameter continuation in L (or k): one relaxed state per value, its state kept in the open.

:class:`Continuation` holds what the continuation knows of the branch it is on — the
force Jacobian the next Newton relaxation starts from and the lowest mode of the last
relaxed state (``memo``), the Jacobians of earlier relaxed states for the bisections that
restart from them (``known``) — and moves the chain from one cap separation to the next:

* **predictor**: the previous state stretched affinely in z (:func:`ase_bubbles.caps.compress_to`) — what
  the default path's rules see (the symmetry group is found there, saddles are left on its side, the
  referee's flow starts there) — and, as the corrector's start, the branch tangent
  (:meth:`Continuation.tangent_start`) where the last relaxed state's Jacobian is known; where the
  corrector from the tangent changes the structure label or the contact numbers, it is run again
  from the affine predictor (by pseudo-transient Newton where the step's corrector is the trust region,
  :attr:`Continuation.event_chain`), so that every structural event is refereed as before;
* **corrector**: a relaxation with the sweep's optimiser and its fallbacks, saddles left and the
  branch's symmetry kept by the default path's rules (:func:`ase_bubbles.protocol.relaxation.relax_with_fallback`,
  :mod:`ase_bubbles.protocol.default_path`);
* **referee**: where the corrector changes the structure label or the contact numbers (a fold
  may lie inside the step, and an optimiser can hop into another basin than the bubbles reach),
  the relaxation flow from the same predictor decides (:func:`ase_bubbles.protocol.relaxation.flow`,
  until the forces have fallen a hundredfold, then the corrector again from there) — so every
  optimiser records the path of the viscous dynamics;
* **step control**: a step that does not converge is retried in 2, 4, ... sub-steps
  (``refine`` levels, :meth:`Continuation.attempt`).

The sweep (:func:`ase_bubbles.protocol.sweep.sweep`) drives it over the lengths and records each
state; the transitions' bisection drives it between recorded states.

Units: lengths in D, forces in k_b·D or γD.
"""

import warnings

import numpy as np
from ase.calculators.calculator import CalculationFailed

from ..calculators import ModelValidityWarning
from .default_path import Decision, branch_group
from .parameters import CAP_SEPARATION
from .optimize import largest_force
from .relaxation import RelaxResult, fallback_chain, flow, max_force, relax_with_fallback
from .stability import dense_affordable, reduced_jacobian, total_probe
from .transitions import classify_atoms

#: States whose centres differ by less than this (D) are one state (the referee's record).
SAME_STATE = 1e-6
#: Largest move of any bubble (D) that :meth:`Continuation.tangent_start` predicts for one step; a larger
#: one (a fold, where dx/dL diverges) is no prediction, and the affine predictor is used.
TANGENT_MAX = 0.25
#: Up to this many coordinates (N = 30) the continuation keeps the Jacobian of every relaxed state
#: (≤ 65 kB each) for the bisection trials that restart from them; beyond, only the latest.
KEEP_JACOBIANS_MAX = 90


class Continuation:
    """The corrector of a sweep at one cap separation after another (module doc).

    Parameters
    ----------
    atoms : ase.Atoms
        The chain, calculator and trap attached; moved in place from state to state.
    settings : ase_bubbles.protocol.settings.SweepSettings
        The relaxation and step-control settings (its optimiser already resolved from 'auto').
    parameter : parameter object, optional
        What the continuation varies (:mod:`ase_bubbles.protocol.parameters`): the cap separation L
        (default, :data:`~ase_bubbles.protocol.parameters.CAP_SEPARATION`) or the trap stiffness k
        (:data:`~ase_bubbles.protocol.parameters.TRAP_STIFFNESS`).  Targets are values of it (L in D, k in
        force per D).

    Attributes
    ----------
    memo : dict
        ``'jacobian'``: the force Jacobian the next Newton relaxation starts from; ``'lowest'``: the
        last stability test (positions bytes, eigenvalue, mode, stiffness scale).
    known : dict or None
        Positions bytes of relaxed states → their ``memo`` entries (systems up to
        :data:`KEEP_JACOBIANS_MAX` coordinates).
    referee : bool
        Whether structural events are decided by the relaxation flow (dense systems,
        :func:`~ase_bubbles.protocol.stability.dense_affordable`; a long column keeps its corrector's result).
    event_chain : list of str or None
        The optimisers of the corrections at a structural event (from the affine predictor, and after the
        referee's flow) where the sweep's optimiser is 'trust', whose steps jump to lower energy wherever the
        quadratic model allows: 'newton' first (:class:`~ase_bubbles.protocol.optimize.PseudoTransient`, whose
        first steps are implicit-Euler steps of the relaxation flow), then the trust region, then newton's
        own fallbacks; None: the sweep's own chain.
    """

    def __init__(self, atoms, settings, parameter=CAP_SEPARATION):
        self.atoms, self.settings, self.parameter = atoms, settings, parameter
        self.memo = {}
        self.known = {} if atoms.positions.size <= KEEP_JACOBIANS_MAX else None
        self.referee = dense_affordable(atoms)
        # structural events are corrected by pseudo-transient Newton where the step's corrector is the trust region
        self.event_chain = None
        if settings.optimizer == "trust":
            self.event_chain = ["newton", "trust"] + [name for name in fallback_chain("newton", atoms)
                                                      if name != "newton"]

    def signature(self):
        """Structure label and contact numbers of the current state (None where the calculator cannot
        evaluate it: a state at the model's limit, left by a step that failed)."""
        try:
            return classify_atoms(self.atoms, self.settings.classifier_params).label, \
                tuple(self.atoms.calc.results["contacts"])
        except CalculationFailed:
            return None

    def _corrector(self, start=None, event=False):
        """Relax at the current L (:func:`relax_with_fallback`) from ``start`` (None: the current positions,
        the predictor); ``event``: with :attr:`event_chain`. Trial states are not recorded, so their
        model-validity warnings are silenced: the recorder warns about the recorded state."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ModelValidityWarning)
            return relax_with_fallback(self.atoms, self.settings, self.memo, start=start,
                                       chain=self.event_chain if event else None)

    def tangent_start(self, target):
        """The branch tangent's guess of the state at ``target`` (a value of the parameter), x + Δp dx/dp, or None.

        At the relaxed state x(p), F(x, p) = 0; along the branch F(x + dx, p + dp) = 0, so to first order

            J dx/dp = ∂F/∂p,    J = −∂F/∂x,

        solved with the state's own Jacobian (the stability test's, in ``memo``: dense systems only,
        :func:`~ase_bubbles.protocol.stability.dense_affordable`) on the free coordinates
        (:func:`~ase_bubbles.protocol.stability.reduced_jacobian`, rotation about the axis left out);
        ∂F/∂p from the parameter (:mod:`ase_bubbles.protocol.parameters`: for L a central difference in
        the cap position, the positions held; for k analytic).  The affine predictor keeps each bubble's
        place between the caps; the tangent also moves the chain as the branch does (a buckle deepening,
        a zipper sliding), so the corrector starts nearer.  None (the affine predictor is used) where the
        Jacobian is not this state's, is singular, or the tangent moves a bubble by more than
        :data:`TANGENT_MAX` D (near a fold, where dx/dp diverges); :meth:`relax_at` also keeps the affine
        predictor where the tangent's start has the larger largest force.  Units: lengths in D.
        """
        atoms, memo = self.atoms, self.memo
        jacobian, lowest = memo.get("jacobian"), memo.get("lowest")
        if (not isinstance(jacobian, np.ndarray) or lowest is None or lowest[0] != atoms.positions.tobytes()
                or not self.referee):  # the chain's size does not change: dense_affordable once, at the start
            return None
        here, x = self.parameter.value(atoms), atoms.positions.copy()
        try:
            rate = self.parameter.force_rate(atoms, total_probe)
        except CalculationFailed:
            return None
        basis, reduced = reduced_jacobian(atoms, jacobian)
        try:
            rate = basis @ np.linalg.solve(reduced, basis.T @ rate)
        except np.linalg.LinAlgError:
            return None
        move = (target - here) * rate.reshape(-1, 3)
        if not np.isfinite(move).all() or np.sqrt((move ** 2).sum(axis=1).max()) > TANGENT_MAX:
            return None
        return x + move

    def _better_start(self, start):
        """``start`` if its largest force is below that of the predictor (the current positions), else None
        (a tangent that overshoots, as near a fold, is no better guess than the affine predictor)."""
        if start is None:
            return None
        try:
            probe = total_probe(self.atoms)
            here, there = probe(self.atoms.positions)[1], probe(start)[1]
        except CalculationFailed:  # the corrector meets it at the predictor, as before
            return None
        return start if largest_force(there) < largest_force(here) else None

    def _key(self):
        """The current state's key in :attr:`known`: its positions, and (sweeps in k) the parameter's value
        (a straight chain has the same positions at every k, not the same Jacobian)."""
        key = self.atoms.positions.tobytes()
        return key if self.parameter is CAP_SEPARATION else (key, self.parameter.value(self.atoms))

    def relax_at(self, target, referee=True, tangent=True):
        """Move the parameter (the cap: L in D; or k) to ``target`` from the current state and relax there:
        ``(RelaxResult, λ_min)``.
        ``referee``: False to keep the corrector's state even at a structural event.  ``tangent``: False to
        start the corrector at the affine predictor (:meth:`tangent_start` not tried)."""
        atoms, parameter = self.atoms, self.parameter
        key = self._key()
        if self.known is not None and key in self.known:
            self.memo["jacobian"], self.memo["lowest"] = self.known[key]
        referee = referee and self.referee and target != parameter.value(atoms)
        before = self.signature() if referee else None
        with warnings.catch_warnings():  # trial states, as in the corrector: the recorder warns
            warnings.simplefilter("ignore", ModelValidityWarning)
            start = self.tangent_start(target) if tangent and target != parameter.value(atoms) else None
            parameter.predict(atoms, target)
            start = self._better_start(start)
        predictor, memo_start = atoms.positions.copy(), dict(self.memo)
        outcome = self._corrector(start)
        if referee and before is not None and outcome[0].converged and self.signature() != before:
            if start is not None or self.event_chain is not None:
                # a structural event: the default path's corrector (pseudo-transient Newton, whose first steps
                # follow the relaxation flow) starts at the predictor, and the state it reaches is what the
                # referee's decision compares with, so it is run from there
                spent = outcome[0].steps
                atoms.positions, self.memo = predictor, dict(memo_start)
                outcome = self._corrector(event=True)
                outcome[0].steps += spent
            if outcome[0].converged and self.signature() != before:
                outcome = self._referee(predictor, memo_start, outcome)
        if self.known is not None and self.memo.get("jacobian") is not None:
            self.known[self._key()] = (self.memo["jacobian"], self.memo.get("lowest"))
        if parameter is not CAP_SEPARATION:  # the default path's decisions at this value of k, not at L
            for decision in outcome[0].decisions:
                decision.length = float(target)
        return outcome

    def _referee(self, predictor, memo_start, outcome):
        """The state the relaxation flow reaches from ``predictor``, corrected; ``outcome`` (the corrector's
        own, whose state the chain is in) where the flow or its correction fails.  Where the flow's state
        differs from the corrector's (by more than :data:`SAME_STATE` D), the result carries the
        ``'decided by the flow'`` :class:`~ase_bubbles.protocol.default_path.Decision`."""
        atoms = self.atoms
        kept, memo_kept = atoms.positions.copy(), self.memo
        atoms.positions = predictor
        group = branch_group(atoms, self.settings.symmetry_tol)
        try:
            flow(atoms, max(1e-2 * max_force(atoms), self.settings.fmax), symmetry=group, fmax=self.settings.fmax)
        except (CalculationFailed, np.linalg.LinAlgError, ValueError):
            atoms.positions = kept
            return outcome
        self.memo = dict(memo_start)
        # the flow stops in its slow phase, where two basins may meet: it is finished by pseudo-transient Newton
        # steps (implicit-Euler steps of the same flow), not by a trust region's jumps to lower energy
        decided = self._corrector(event=True)
        if not decided[0].converged:
            atoms.positions, self.memo = kept, memo_kept
            return outcome
        decided[0].steps += outcome[0].steps
        moved = float(np.abs(atoms.positions - kept).max())
        if moved > SAME_STATE:
            decided[0].decisions.append(Decision(self.parameter.value(atoms), "decided by the flow",
                                                 f"{moved:.3g} D from the corrector's state", 1.0, decided[1]))
        return decided

    def attempt(self, target, level=0, referee=True, tangent=True):
        """:meth:`relax_at` ``target``; if it does not converge, from the same state in two halves, each
        refined likewise, down to ``settings.refine`` levels.  The result describes the state at ``target``
        (steps and default-path decisions of every part counted); ``referee`` and ``tangent`` as for
        :meth:`relax_at`."""
        atoms = self.atoms
        saved_positions, saved_length = atoms.positions.copy(), self.parameter.value(atoms)
        result, value = self.relax_at(target, referee, tangent)
        if result.converged or level >= self.settings.refine or saved_length == target:
            return result, value
        atoms.positions = saved_positions
        self.parameter.set(atoms, saved_length)
        first, _ = self.attempt(0.5 * (saved_length + target), level + 1, referee, tangent)
        second, value = self.attempt(target, level + 1, referee, tangent)
        return RelaxResult(second.converged, first.steps + second.steps + result.steps, second.fmax, second.reason,
                           second.group, first.decisions + second.decisions), value
