"""Relaxation at one cap separation: the protocol layer's single step.

Everything a sweep, a scene or a branch search does at one L lives here:

* :data:`OPTIMIZERS` — the ASE optimisers with settings for the project's
  reduced units, and :func:`resolve_optimizer` ('auto');
* :func:`relax` — one optimiser run, returning a :class:`RelaxResult`;
* :func:`stabilise` — relax, then test the state with the force Jacobian's
  lowest eigenvalue and leave saddles along their unstable mode
  (:func:`leave_saddle`), with the stability criterion of
  :func:`stability_threshold` (relative to the system's own stiffness);
* :func:`relax_with_fallback` — the one call the protocols use: the chosen
  optimiser, then its fallbacks (:func:`fallback_chain`) from the same start, a
  ``CalculationFailed`` (an optimiser step into a geometry the contact model
  refuses) turned into an unconverged result.

The settings of all of this are one :class:`ase_bubbles.protocol.settings.SweepSettings`.

Stability criterion
-------------------
A relaxed state is stable when the lowest real part of the eigenvalues of the
force Jacobian J = −∂F/∂x (rotation about the axis and glued coordinates left
out, :func:`ase_bubbles.protocol.stability.lowest_mode`) satisfies

    Re λ_min ≥ −max(ε s, fmax / ℓ),     s = max_a J_aa,  ℓ = 10 D,

where s, the largest diagonal element of J, is the stiffness of the stiffest
bubble coordinate — its trap constant k plus the stiffness of its contacts —
and ε is ``stability_tol`` (default :data:`DEFAULT_STABILITY_TOL`).  A relative
tolerance makes the test independent of the units and of the trap: an absolute
one (1e-4 force/D) passes, at k = 1e-3, saddles whose unstable eigenvalue is a
tenth of the trap constant.  The floor fmax / ℓ is what a relaxation to
residual force fmax can resolve (:func:`stability_threshold`).  See
docs/theory.md ("Stability criterion").

Units: lengths in D, forces in k_b·D or γD, eigenvalues and stiffnesses in
force per D.
"""

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from ase.calculators.calculator import CalculationFailed
from ase.optimize import BFGS, FIRE, LBFGS
from scipy.integrate import BDF
from scipy.optimize import brentq

from ..caps import cap_separation, cell_axis
from .default_path import impose_symmetry, leave_direction
from .optimize import Halving, PseudoTransient, TrustRegion, largest_force
from .settings import (DEFAULT_FMAX, DEFAULT_MAX_KICKS, DEFAULT_MAX_STEPS, DEFAULT_OPTIMIZER, DEFAULT_STABILITY_TOL,
                       MIN_FMAX, check_options, check_setting)
from .stability import (_total_forces, analytic_jacobian, dense_affordable, hessian, lowest_mode, stability_jacobian,
                        total_probe)

#: ASE optimisers with settings for reduced units (stiffness ~1 force/D, lengths ~1 D),
#: not ASE's eV/Å defaults (BFGS alpha=70, maxstep=0.2 Å).
OPTIMIZERS = {
    "fire": (FIRE, {"dt": 0.1, "dtmax": 0.5, "maxstep": 0.05}),
    "bfgs": (BFGS, {"alpha": 1.0, "maxstep": 0.05}),
    "lbfgs": (LBFGS, {"alpha": 1.0, "maxstep": 0.05, "memory": 20}),
    "newton": (PseudoTransient, {"maxstep": 0.05}),
    "trust": (TrustRegion, {"maxstep": 0.05}),
}

#: Optimiser tried when the chosen one fails on a step.  FIRE needs no curvature
#: estimate, so it copes with the non-convex stretches near transitions where
#: ASE's LBFGS and BFGS (no line search) can wander off; BFGS's curvature model
#: finishes the slow, nearly flat relaxations where FIRE runs out of steps, and
#: is the better rescue of a Newton run that stalled (measured: MW N = 12,
#: k/γ = 0.75, L 12 → 3.35 — with FIRE as newton's fallback one step stays
#: unconverged after 20 689 optimiser steps, with BFGS all converge, 1596 steps
#: in all).
FALLBACK_OPTIMIZER = {"fire": "bfgs", "bfgs": "fire", "lbfgs": "fire", "newton": "bfgs", "trust": "newton"}


#: Beyond this many coordinates (N = 200) BFGS is no fallback (a dense (3N)² inverse Hessian,
#: O(N³) per step): :func:`fallback_chain` leaves it out, so that a long column stays O(N).
BFGS_MAX = 600
#: Steps without halving the largest force after which BFGS or L-BFGS, when not the last of the
#: fallback chain, hands over to the next (:func:`relax_with_fallback`; BFGS converged in ≤ 150 steps
#: wherever it took over from Newton in the MW N = 10 diagram, and once spent 5000 without converging).
FALLBACK_PATIENCE = 300


def fallback_chain(name, atoms=None):
    """``name`` and its fallbacks in turn (:data:`FALLBACK_OPTIMIZER`), each once: (trust →) newton → bfgs → fire.

    The third try matters under gravity: a free fall stalls Newton and gives BFGS a zero
    curvature, while FIRE settles it.  With ``atoms`` beyond :data:`BFGS_MAX` coordinates
    BFGS is left out.
    """
    chain = [name]
    while FALLBACK_OPTIMIZER[chain[-1]] not in chain:
        chain.append(FALLBACK_OPTIMIZER[chain[-1]])
    if atoms is not None and atoms.positions.size > BFGS_MAX:
        chain = [opt for opt in chain if opt != "bfgs"] or ["fire"]
    return chain

def resolve_optimizer(name, atoms):
    """The optimiser ``'auto'`` stands for: 'trust' or 'newton' wherever the force Jacobian is cheap, else 'fire'.

    'trust' (:class:`ase_bubbles.protocol.optimize.TrustRegion`, Newton on the energy in a trust
    region) where the forces are the gradient of an energy with an analytic Hessian (a calculator
    with ``hessian``: soft spheres) and the dense Hessian is affordable
    (:func:`~ase_bubbles.protocol.stability.dense_affordable`, N ≤ 50).  Elsewhere 'newton'
    (:class:`ase_bubbles.protocol.optimize.PseudoTransient`), which needs the force Jacobian but no
    energy (Morse–Witten contact forces are not a gradient), and which the stability test
    computes anyway: sparse at any N where it is analytic (soft spheres; Morse–Witten contact
    forces with only the trap and gravity as constraints), so newton is used at every size there.  A
    forward-difference Jacobian is dense up to
    :data:`ase_bubbles.protocol.stability.FD_DENSE_MAX` coordinates (N = 200); beyond, it
    would cost 3N force calls that nothing else shares, and FIRE is used.
    """
    if name != "auto":
        return name
    if hasattr(atoms.calc, "hessian") and dense_affordable(atoms):
        return "trust"
    return "newton" if dense_affordable(atoms) or analytic_jacobian(atoms) else "fire"


@dataclass
class RelaxResult:
    """Outcome of one relaxation: converged flag, optimiser steps, largest residual force (force unit).

    ``group`` is the symmetry group imposed on the final state
    (:class:`~ase_bubbles.protocol.symmetry.Group`; None where none was), ``decisions`` the
    choices the default path made on the way (:class:`~ase_bubbles.protocol.default_path.Decision`).
    """

    converged: bool
    steps: int
    fmax: float
    reason: str = ""
    group: object = None
    decisions: list = field(default_factory=list)
    then: tuple = None  #: 'trust' with ``then``: the trust region's ``then_result`` (:func:`relax`)


def max_force(atoms):
    """Largest total force (trap included) on any bubble, in the force unit."""
    return largest_force(atoms.get_forces())


def relax(atoms, fmax=DEFAULT_FMAX, optimizer=DEFAULT_OPTIMIZER, max_steps=DEFAULT_MAX_STEPS, memo=None,
          observer=None, patience=None, symmetry=None, then=None, **options):
    """Relax ``atoms`` with an ASE optimiser set for reduced units.

    Parameters
    ----------
    fmax : float
        Force tolerance (k_b·D or γD).
    optimizer : {'auto', 'trust', 'newton', 'fire', 'bfgs', 'lbfgs'}
        ASE optimiser ('trust': :class:`ase_bubbles.protocol.optimize.TrustRegion`;
        'newton': :class:`ase_bubbles.protocol.optimize.PseudoTransient`;
        'auto': :func:`resolve_optimizer`).
    max_steps : int
        Optimiser steps allowed.
    memo : dict, optional
        Holds the force Jacobian last computed (key ``'jacobian'``, force per D):
        'newton' starts from it and leaves its own there.
    observer : callable, optional
        Called as ``observer(atoms)`` after every optimiser step (e.g. to
        advance a progress bar).
    patience : int, optional
        Stop unconverged once the largest force has not halved in this many steps (ASE's
        optimisers; 'newton' has its own ``patience``): a fallback that is not the last
        one hands over instead of spending ``max_steps`` (:func:`relax_with_fallback`).
    symmetry : ase_bubbles.protocol.symmetry.Group, optional
        Imposed on every iterate: the positions are projected onto the group's symmetric states
        after each optimiser step (:meth:`~ase_bubbles.protocol.symmetry.Group.positions`), so a
        symmetric start stays symmetric to round-off instead of drifting.
    then : (float, int), optional
        'trust' only: once converged, carry on to this force (force unit) in at most this many more
        iterations as a fresh run would (:meth:`~ase_bubbles.protocol.optimize.TrustRegion.run`);
        its outcome is the result's ``then``.
    **options :
        Overrides of the optimiser's settings (e.g. ``maxstep`` in D, ``alpha``
        in force/D for BFGS).

    Returns
    -------
    RelaxResult
    """
    fmax, max_steps = check_setting("fmax", fmax), check_setting("max_steps", max_steps)
    check_setting("optimizer", optimizer)
    if options:
        check_options(resolve_optimizer(optimizer, atoms), options)
    cls, defaults = OPTIMIZERS[resolve_optimizer(optimizer, atoms)]
    extra = {}
    newton = cls in (PseudoTransient, TrustRegion)
    if cls is PseudoTransient and memo is not None and memo.get("jacobian") is not None:
        if getattr(memo["jacobian"], "shape", None) == (atoms.positions.size,) * 2:
            extra["jacobian"] = memo["jacobian"]
    # with nothing to observe the steps, Newton evaluates its steps by the calculator's fast path
    fast = cls is PseudoTransient and observer is None and options.get("trajectory") is None
    if fast:
        extra["probe"] = True
    project = None
    if symmetry is not None and symmetry.order > 1:
        length, axis = cap_separation(atoms), cell_axis(atoms)

        def project(x):
            return symmetry.positions(x, length, axis)
        project.projector = symmetry.projector  # its linear part, for the optimizers' symmetric basis
        if newton:
            extra["symmetry"] = project
    opt = cls(atoms, logfile=None, **{**defaults, **options, **extra})
    if project is not None and not newton:
        opt.attach(lambda: atoms.set_positions(project(atoms.positions)))
    if observer is not None:
        opt.attach(observer, 1, atoms)
    last = atoms.positions.copy()  # the last finite state, restored if a step leaves the reals
    if not fast:  # (the fast path keeps its own: opt.last_finite)
        opt.attach(lambda: last.__setitem__(Ellipsis, atoms.positions) if np.isfinite(atoms.positions).all()
                   else None)
    stalled = []
    if patience is not None and not newton:
        halving = Halving(patience)

        def watch():
            if halving.stalled(opt.nsteps, max_force(atoms), fmax):
                stalled.append(opt.nsteps)
                opt.max_steps = opt.nsteps  # ends ASE's run loop, unconverged
        opt.attach(watch)
    try:
        with np.errstate(divide="ignore", invalid="ignore"):  # a non-finite step is caught below
            converged = bool(opt.run(fmax=fmax, steps=max_steps, then=then) if then is not None
                             else opt.run(fmax=fmax, steps=max_steps))
    except ValueError as exc:  # numpy's LinAlgError included
        if not isinstance(exc, np.linalg.LinAlgError) and np.isfinite(atoms.positions).all():
            raise
        # e.g. BFGS's curvature update divides by zero after a step that changed no force (free
        # fall): the next step is NaN, or the NaN curvature fails to diagonalise.  Reject it, so
        # that the caller's fallback starts from the last state the calculator evaluated.
        atoms.positions = opt.last_finite if fast and opt.last_finite is not None else last
        return RelaxResult(False, int(opt.nsteps), max_force(atoms),
                           f"the optimiser ({optimizer}) broke down: a non-finite step or curvature model")
    if cls is PseudoTransient and memo is not None:
        memo["jacobian"] = opt.jacobian
    reason = "" if converged else (f"stalled: the largest force did not halve in {patience} steps" if stalled
                                   else getattr(opt, "message", "") or "fmax not reached")
    return RelaxResult(converged, int(opt.nsteps), max_force(atoms), reason, then=getattr(opt, "then_result", None))


def leave_saddle(atoms, mode, largest=0.5, eigenvalue=None):
    """Move along an unstable ``mode`` to where the force along it vanishes again.

    Along the mode the force projection g(a) = F(x + a v)·v grows from zero
    (negative curvature) and turns back once the structure has formed; its
    root (scipy's brentq) is the new state's amplitude, found whatever the
    curvature — a fixed kick would be too small for a barely unstable mode
    and too large for a strongly unstable one.  ``largest`` is the largest
    amplitude tried (D, on the bubble that moves most).  With the mode's
    ``eigenvalue`` λ < 0 (force per D) given, the search starts where the
    mode's own pull |λ| a |v|² is twice the residual force g(0) along it: closer
    in, the root found would be the relaxation's residual, not the structure.
    """
    x0 = atoms.positions.copy()
    v = mode / np.abs(mode).max()
    probe = total_probe(atoms)  # the calculator's fast path: no ASE state check or copy per trial

    def g(a):
        return float(np.vdot(probe(x0 + a * v)[1], v))

    lo = 1e-4
    if eigenvalue is not None and eigenvalue < 0:
        lo = min(max(lo, 2.0 * abs(g(0.0)) / (-eigenvalue * float(np.vdot(v, v)))), 0.5 * largest)
    hi = max(2e-3, 2.0 * lo)
    while g(hi) > 0 and hi < largest:
        lo, hi = hi, 2 * hi
    if g(hi) > 0:
        atoms.positions = x0 + hi * v
        return
    if g(lo) < 0:  # the restoring force starts at once: the smallest amplitude tried
        atoms.positions = x0 + lo * v
        return
    atoms.positions = x0 + brentq(g, lo, hi, xtol=1e-6) * v


#: Start of :func:`descend` (D, on the bubble that moves most) from a saddle along its unstable mode.
DESCENT_START = 1e-2
#: :func:`descend` runs for at least this many e-foldings of the unstable mode (t ≥ 4/|λ|): from
#: :data:`DESCENT_START` the deviation would grow e⁴ ≈ 55-fold, to half a diameter, past the new state
#: of any branch the saddle is on.
DESCENT_FOLDINGS = 4.0
#: Relative accuracy of the integration of the relaxation flow (:func:`flow`).
FLOW_RTOL = 1e-3
#: Newton steps allowed to a :func:`polish`.
POLISH_STEPS = 50
#: The polish after a flow converges to this fraction of the relaxation's force tolerance (1e-12 at the
#: default fmax: the round-off floor of the forces, so that the state kept is the equilibrium itself
#: however soft its softest mode — at a given residual force the position is uncertain by force/λ_min).
POLISH = 1e-6
#: Longest flow integrated (time, D per force unit; unit mobility); the flow stops earlier when settled.
FLOW_HORIZON = 1e12


def flow(atoms, until_force, not_before=0.0, symmetry=None, fmax=None):
    """Relax along the overdamped flow ẋ = F(x) (unit mobility: time in D per force unit), in place.

    Integrated by SciPy's variable-order BDF (:class:`scipy.integrate.BDF`, the force Jacobian
    :func:`~ase_bubbles.protocol.stability.hessian` as its Jacobian, relative accuracy
    :data:`FLOW_RTOL`) from the current positions until, after a step, the largest force is below
    ``until_force`` (force unit), but not before the time ``not_before``.  ``symmetry``, a
    :class:`~ase_bubbles.protocol.symmetry.Group`, is kept along the way (the forces are averaged
    over it).  Where two stable states are both reachable, the flow — the experiment's viscous
    relaxation — decides which one the bubbles reach, not an optimiser's step
    (:mod:`ase_bubbles.protocol.default_path`).  Dense systems
    (:func:`~ase_bubbles.protocol.stability.dense_affordable`).

    The integrator's adaptive steps make its end point reproducible only to about its accuracy (a
    step accepted or rejected can go either way at round-off); given the relaxation's ``fmax``
    (force unit), :func:`polish` then takes the end point to the equilibrium it approaches, the same
    to round-off on every machine.  Returns the number of force calls.
    """
    probe = total_probe(atoms)
    length, axis = cap_separation(atoms), cell_axis(atoms)

    def forces(t, y):
        if not np.isfinite(y).all():
            return np.full(y.size, np.nan)
        try:
            f = probe(y.reshape(-1, 3))[1]
        except CalculationFailed:  # a trial point of the integrator the model refuses: the step is rejected
            return np.full(y.size, np.nan)
        return (f if symmetry is None else symmetry.vectors(f)).ravel()

    def jacobian(t, y):
        atoms.positions = y.reshape(-1, 3)
        return -hessian(atoms)

    start = atoms.positions.ravel().copy()
    path = BDF(forces, 0.0, start, max(FLOW_HORIZON, 5.0 * not_before), jac=jacobian, rtol=FLOW_RTOL,
               atol=FLOW_RTOL * 1e-3)
    while path.status == "running":
        path.step()
        if path.t >= not_before and largest_force(forces(path.t, path.y).reshape(-1, 3)) < until_force:
            break
    end = path.y.reshape(-1, 3)
    if not np.isfinite(end).all():
        end = start.reshape(-1, 3)
    atoms.positions = end if symmetry is None else symmetry.positions(end, length, axis)
    if fmax is not None:
        polish(atoms, fmax, symmetry=symmetry, flow_end=True)
    return int(path.nfev)


def polish(atoms, fmax, symmetry=None, flow_end=False, trusted=None):
    """Newton steps from a relaxed state to :data:`POLISH` × ``fmax`` (force unit): the equilibrium itself.

    A relaxation stops at the first iterate below its force tolerance; along a soft mode (λ_min
    small) that iterate is uncertain by fmax/λ_min, which two machines, or two optimisers, fill
    differently.  A few more Newton steps (quadratic convergence) take it to the round-off floor
    of the forces, so that the state kept is the same to round-off whatever the path to it.  The
    steps are the trust region's where the forces are the gradient of an energy with an analytic
    Hessian (:func:`resolve_optimizer` gives 'trust': in near-hard states fmax/λ_min reaches 0.1 D,
    farther than the quadratic model holds), finished by :class:`~ase_bubbles.protocol.optimize.PseudoTransient`
    where the energy's round-off stops it (its changes, |F|²/λ, fall below the energy's last digit
    before the forces reach the target); 'newton' (PseudoTransient) alone elsewhere, and with
    ``flow_end`` (the end point of :func:`flow`, not yet converged: its first steps, implicit-Euler
    steps of the same flow, carry it on to the state the flow reaches).  Only
    where the dense Jacobian is affordable (:func:`~ase_bubbles.protocol.stability.dense_affordable`;
    long columns keep their corrector's state, as they keep its path); the state is kept as it was
    if the steps do not lower the largest force.  ``trusted``: the trust region's part already run
    by the relaxation itself (``RelaxResult.then``), the atoms at its end;
    the rest is as here.  Returns the steps taken.
    """
    if not dense_affordable(atoms):
        return 0
    names, result = ("trust", "newton") if _polishes_by_trust(atoms, flow_end) else ("newton",), None
    if trusted is not None and trusted[2] is not None:
        reached, before, steps, converged = trusted
        names = () if converged else ("newton",)
    else:
        reached, before, steps = atoms.positions.copy(), max_force(atoms), 0
        if before <= _polish_target(fmax):
            return 0
    try:
        for name in names:
            result = relax(atoms, _polish_target(fmax), name, POLISH_STEPS, None, symmetry=symmetry)
            steps += result.steps
            if result.converged:
                break
    except (CalculationFailed, ValueError):  # numpy's LinAlgError included
        atoms.positions = reached
        return steps
    if (max_force(atoms) if result is None else result.fmax) > before:
        atoms.positions = reached
    return steps


def _polish_target(fmax):
    """The force (force unit) :func:`polish` takes a state relaxed to ``fmax`` to: :data:`POLISH` × ``fmax``."""
    return max(POLISH * fmax, MIN_FMAX)


def _polishes_by_trust(atoms, flow_end=False):
    """Does :func:`polish` start with the trust region here (the dense Hessian affordable, 'auto' → 'trust')?"""
    return not flow_end and dense_affordable(atoms) and resolve_optimizer("auto", atoms) == "trust"


def _polish_in_run(atoms, fmax, optimizer, options):
    """The ``then`` of :func:`relax` that does :func:`polish`'s trust-region part in the relaxation's own
    run — where both are the trust region with its default settings (no ``options``) — else None."""
    if options or resolve_optimizer(optimizer, atoms) != "trust" or not _polishes_by_trust(atoms):
        return None
    return _polish_target(fmax), POLISH_STEPS


def descend(atoms, direction, eigenvalue, fmax, symmetry=None):
    """Leave a saddle by the relaxation flow from x* + δ v (:func:`flow`): the state the bubbles reach.

    From the saddle x* (the current positions) displaced by δ = :data:`DESCENT_START` D along
    ``direction``, for at least :data:`DESCENT_FOLDINGS`/|λ| (``eigenvalue`` λ < 0, force per D)
    and until the largest force is below 100 fmax (force unit, well inside the new state's basin),
    then polished to the equilibrium (:func:`polish`).  Unlike a kick to the root of the force
    along the mode (:func:`leave_saddle`) it follows the flow however flat the landscape: a saddle
    with |λ| of a few 1e-6 force/D, whose pull stays below fmax across 0.2 D, is left to the
    stable state the flow reaches.
    """
    atoms.positions = atoms.positions + DESCENT_START * direction / np.abs(direction).max()
    flow(atoms, 1e2 * fmax, DESCENT_FOLDINGS / abs(eigenvalue), symmetry, fmax)


def stiffness_scale(atoms, jacobian=None):
    """s = max_a J_aa: the stiffness of the stiffest bubble coordinate (force per D), trap and contacts.

    ``jacobian`` is J = −∂F/∂x at the current positions (dense or scipy sparse)
    if known.  Without it, or for a long column's factored Jacobian
    (:class:`ase_bubbles.kernels.jacobian.SparseJacobian`, whose diagonal costs
    O(N·C)), s is estimated
    as the larger of the trap constant and the Rayleigh quotient |v·J v| / |v|²
    of a probe v: a uniform axial stretch (z components from −1 to 1 along
    the chain), which loads every axial contact (central differences of the
    forces, 2 force calls).  1 if the system has no
    stiffness at all (no trap, no contact).
    """
    if jacobian is not None and (isinstance(jacobian, np.ndarray) or sp.issparse(jacobian)):
        diagonal = jacobian.diagonal()
        scale = float(np.max(diagonal)) if np.size(diagonal) else 0.0
    else:
        from ..trap import trap_of

        trap = trap_of(atoms)
        x0 = atoms.positions.copy()
        v = np.zeros_like(x0)
        v[:, 2] = np.linspace(-1.0, 1.0, len(atoms))
        v /= np.linalg.norm(v)
        h = 1e-5
        jv = (_total_forces(atoms, x0 - h * v) - _total_forces(atoms, x0 + h * v)) / (2 * h)
        scale = max(0.0 if trap is None else trap.k, abs(float(np.vdot(v.ravel(), jv))))
    return scale if scale > 0 else 1.0


#: Length (D) over which a relaxation must be able to feel an unstable mode: the floor of the
#: stability threshold is fmax / RESOLVED_LENGTH (:func:`stability_threshold`).
RESOLVED_LENGTH = 10.0


def stability_threshold(atoms, stability_tol=DEFAULT_STABILITY_TOL, jacobian=None, fmax=0.0):
    """The eigenvalue (force per D) below which a state is a saddle: −max(ε s, fmax / ℓ).

    ε is ``stability_tol``, s the :func:`stiffness_scale`, ℓ =
    :data:`RESOLVED_LENGTH` = 10 D (the length of the paper's N = 10 chain).  The
    second term is the resolution of a relaxation to residual force ``fmax``
    (force unit): an unstable mode with |λ| < fmax / ℓ pulls with less than fmax
    even 10 D from the saddle, so a relaxation at that tolerance cannot tell it
    from a flat direction (at fmax = 1e-3 the floor is 1e-4 force/D; at the
    default 1e-6 it is 1e-7, below ε s).
    """
    return saddle_limit(stiffness_scale(atoms, jacobian), stability_tol, fmax)


def saddle_limit(scale, stability_tol=DEFAULT_STABILITY_TOL, fmax=0.0):
    """:func:`stability_threshold` for a known stiffness scale s: −max(ε s, fmax / ℓ) (force per D)."""
    return -max(stability_tol * scale, fmax / RESOLVED_LENGTH)


def stabilise(atoms, fmax, optimizer, max_steps, stability_tol=DEFAULT_STABILITY_TOL, max_kicks=DEFAULT_MAX_KICKS,
              memo=None, observer=None, patience=None, symmetry_tol=0.0, start=None, **options):
    """Relax, then leave saddles along their unstable mode until the state is stable.

    Stable: Re λ_min ≥ :func:`stability_threshold` (−max(``stability_tol`` × the
    stiffness scale, ``fmax`` / 10 D); see the module doc).  Each saddle is left by
    :func:`leave_saddle` along the direction of the default path's rule
    (:func:`ase_bubbles.protocol.default_path.leave_direction`) and relaxed again, at most
    ``max_kicks`` times.  With ``symmetry_tol`` > 0 (D) the symmetry group of the start
    (:func:`ase_bubbles.protocol.default_path.branch_group`) is imposed on every relaxation,
    and shrinks to the stabiliser of a symmetry-breaking mode where the state leaves a saddle
    along one.  ``memo`` (see :func:`relax`) receives the Jacobian of the stability test
    (``'jacobian'``) and the final state's ``'lowest'`` = (positions bytes, eigenvalue, mode
    (N, 3), stiffness scale).  ``observer`` is passed on to :func:`relax`.

    The current positions are the step's predictor: the symmetry group is found there, and a
    saddle is left on its side (:func:`~ase_bubbles.protocol.default_path.leave_direction`).
    ``start`` (N, 3) (D), if given, is where the first relaxation starts instead (projected onto
    the predictor's group): a better guess of the same state, e.g. the branch tangent's
    (:meth:`ase_bubbles.protocol.continuation.Continuation.tangent_start`), which changes where
    the optimiser starts and not what the default path's rules see.

    Returns
    -------
    (RelaxResult, float)
        The result (not converged if a saddle remains; its ``group`` the symmetry imposed on the
        final state and ``decisions`` the saddles left) and the lowest eigenvalue (force per D;
        NaN if the relaxation did not converge before any test).
    """
    memo = {} if memo is None else memo
    group = impose_symmetry(atoms, symmetry_tol)
    predictor = atoms.positions.copy()
    _start_at(atoms, start, group)
    decisions = []
    result = _relax_polished(atoms, fmax, optimizer, max_steps, memo, observer, patience, group, options)
    steps, value = result.steps, float("nan")
    for attempt in range(max_kicks + 1):
        if not result.converged:
            return RelaxResult(False, steps, result.fmax, result.reason or "fmax not reached", group,
                               decisions), value
        jacobian = stability_jacobian(atoms)
        value, mode = lowest_mode(atoms, jacobian=jacobian)
        memo["jacobian"] = jacobian
        scale = stiffness_scale(atoms, jacobian)
        memo["lowest"] = (atoms.positions.tobytes(), value, mode, scale)
        if value >= saddle_limit(scale, stability_tol, fmax):
            return RelaxResult(True, steps, result.fmax, "", group, decisions), value
        if attempt == max_kicks:
            break
        direction, kept, decision = leave_direction(mode, group, predictor, atoms.positions, cap_separation(atoms),
                                                    value)
        decisions.append(decision)
        group = kept if group is not None else None
        if dense_affordable(atoms):
            descend(atoms, direction, value, fmax, group)
        else:  # a long column: the kick (one force call per trial), not a stiff integration in 3N dimensions
            leave_saddle(atoms, direction, eigenvalue=value)
        predictor = atoms.positions.copy()  # the next relaxation's start: the side a saddle it finds is left on
        result = _relax_polished(atoms, fmax, optimizer, max_steps, memo, observer, patience, group, options)
        steps += result.steps
    return RelaxResult(False, steps, result.fmax, f"still a saddle (lowest eigenvalue {value:.3g})", group,
                       decisions), value


def _start_at(atoms, start, group):
    """Move ``atoms`` to ``start`` (N, 3) (D; None: stay), made symmetric under ``group`` (None: none imposed)."""
    if start is not None:
        atoms.positions = start if group is None else group.positions(start, cap_separation(atoms), cell_axis(atoms))


def _relax_polished(atoms, fmax, optimizer, max_steps, memo, observer, patience, group, options):
    """:func:`relax`, then :func:`polish` where it converged (steps of both counted)."""
    then = _polish_in_run(atoms, fmax, optimizer, options)
    result = relax(atoms, fmax, optimizer, max_steps, memo, observer, patience, group, then=then, **options)
    if result.converged:
        result.steps += polish(atoms, fmax, group, trusted=result.then)
        result.fmax = max_force(atoms)
    return result


def relax_once(atoms, settings, name=None, memo=None, observer=None, patience=None, start=None):
    """One relaxation at the current L with optimiser ``name`` (default the settings' own), saddles left.

    ``settings`` is a :class:`ase_bubbles.protocol.settings.SweepSettings`; its
    optimiser ``options`` apply only to its own optimiser.  A
    ``CalculationFailed`` during the run is returned as an unconverged result
    (steps 0, residual force inf).  Returns ``(RelaxResult, lowest eigenvalue)``
    (NaN without the stability test).  ``start``: where the relaxation starts, the current positions
    being the predictor (:func:`stabilise`).
    """
    first = resolve_optimizer(settings.optimizer, atoms)
    name = first if name is None else name
    options = dict(settings.options) if name == first else {}
    try:
        if settings.stability:
            return stabilise(atoms, settings.fmax, name, settings.max_steps, settings.stability_tol,
                             settings.max_kicks, memo=memo, observer=observer, patience=patience,
                             symmetry_tol=settings.symmetry_tol, start=start, **options)
        group = impose_symmetry(atoms, settings.symmetry_tol)
        _start_at(atoms, start, group)
        result = _relax_polished(atoms, settings.fmax, name, settings.max_steps, memo, observer, patience, group,
                                 options)
        result.group = group
        return result, float("nan")
    except CalculationFailed as exc:  # e.g. an optimiser step into a geometry the contact model refuses
        return RelaxResult(False, 0, float("inf"), f"calculation failed: {exc}"), float("nan")


def relax_with_fallback(atoms, settings, memo=None, observer=None, start=None, chain=None):
    """Relax at the current L: the settings' optimiser, then its fallbacks (:func:`fallback_chain`) from the same start.

    Parameters
    ----------
    atoms : ase.Atoms
        With calculator; relaxed in place (left at the last attempt's state).
    settings : ase_bubbles.protocol.settings.SweepSettings
        fmax, optimizer, max_steps, stability, stability_tol, max_kicks, options.
    memo : dict, optional
        Jacobian carried between 'newton' relaxations (see :func:`relax`).
    observer : callable, optional
        Called as ``observer(atoms)`` after every optimiser step (see :func:`relax`).
    start : ndarray (N, 3), optional
        Where each attempt starts (D); the current positions stay the predictor (:func:`stabilise`).
    chain : sequence of str, optional
        The optimisers tried in turn (default: :func:`fallback_chain` of the settings' optimiser).

    Returns
    -------
    (RelaxResult, float)
        Converged only if one of the optimisers converged (and, with the
        stability test, ended on a stable state); steps of every attempt
        counted.  The lowest eigenvalue is NaN without the stability test.
    """
    saved = atoms.positions.copy()
    spent, reasons = 0, []
    chain = list(fallback_chain(resolve_optimizer(settings.optimizer, atoms), atoms) if chain is None else chain)
    for position, name in enumerate(chain):
        atoms.positions = saved
        # a quasi-Newton fallback that is not the last hands over once it stalls (FALLBACK_PATIENCE steps
        # without halving the largest force) instead of spending max_steps; FIRE's dynamics need not
        # lower the force for long stretches (a column falling under gravity), so it keeps them all
        patience = FALLBACK_PATIENCE if position < len(chain) - 1 and name in ("bfgs", "lbfgs") else None
        result, value = relax_once(atoms, settings, name, memo, observer, patience, start)
        result.steps += spent
        if result.converged:
            return result, value
        spent = result.steps
        reasons.append(f"{name}: {result.reason}")
    result.reason = "; ".join(reasons)
    return result, value
