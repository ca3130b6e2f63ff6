"""Bifurcations along a sweep, located by root finding on the lowest eigenvalue of the force Jacobian.

Quasi-static compression is natural-parameter continuation in L.  A state stops
being a stable equilibrium where the eigenvalue of smallest real part, λ(L), of
the force Jacobian J = −∂F/∂x (:func:`ase_bubbles.protocol.stability.hessian`; the
rotation about the axis and fixed coordinates left out,
:func:`ase_bubbles.protocol.stability.free_basis`) reaches zero (docs/theory.md,
"Bifurcations").  The sweep leaves such a state along its unstable mode; here the
point is located exactly:

1. Between every two recorded steps the state of the upper step (the one the path
   comes from) is relaxed at the lower step's L *without* leaving saddles
   (``relax_at``), i.e. on the branch it belongs to.  If that state has
   λ < −``eig_tol``, λ(L) along the branch changes sign in the bracket, and its
   zero is found by :func:`scipy.optimize.brentq` on λ(L) — each trial relaxed
   from the interpolation between the states computed on either side (or, outside
   them, from the nearest on the upper side) — to ``tol`` (D).  If the branch is lost
   inside that bracket (the state with λ < 0 belonged to another branch), the bracket
   holds where the branch ends instead, and that end is bisected as in 2.
2. If instead the branch jumps (the relaxed state lies farther than ``jump_tol``
   from the affinely stretched upper state, after the best rotation about the
   axis), the end of the branch is bisected: a trial belongs to the upper branch
   if it lies closer to the tracked upper state than to the state landed in.

Each event is classified at the located length:

``'pitchfork'``
    the two sides of the final bracket are the same branch (they differ by less
    than :data:`JUMP`) and the critical mode is odd under a symmetry of the state
    (:func:`ase_bubbles.protocol.symmetry.mode_parity` < −½; the symmetry is stored): a
    symmetry-breaking bifurcation, the ± mode branches are images of each other
    when the state keeps that symmetry;
``'complex pair'``
    the branch continues and the critical eigenvalue has an imaginary part (only
    possible for the non-symmetric Jacobian of the paper's contact forces);
``'crossing'``
    the branch continues, the critical eigenvalue is real and its mode even under
    every symmetry of the state (a transcritical-like crossing, e.g. where a contact
    opens or closes and λ jumps);
``'fold'``
    the two sides are different states: the branch ends and the path jumps.  At a
    smooth fold λ → 0 like √(L − L_f) on the upper side; where a contact forms it
    can end at finite λ (the stored eigenvalues show which).

Units: lengths in D, eigenvalues in force per D (k_b or γ).
"""

import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from ase.calculators.calculator import CalculationFailed
from scipy.optimize import brentq

from ..caps import cell_axis
from ..chain import bubble_diameters
from .parameters import CAP_SEPARATION
from .stability import dense_affordable, hessian, lowest_mode, reduced_jacobian
from .symmetry import broken_symmetry, mode_parity, symmetries
from .transitions import classify_atoms
from ..validation import check_number

#: Default accuracy of a located bifurcation (D).
DEFAULT_TOL = 1e-6
#: Default: a relaxed state with λ below −eig_tol (force/D) is a saddle of its branch.
DEFAULT_EIG_TOL = 1e-6
#: Default largest move (D) of the continuation's corrector from its predictor: a larger one
#: means the corrector found another branch, and the continuation step is halved.
DEFAULT_MAX_CORRECTION = 0.01
#: A mode is symmetry breaking if its overlap with its image under a symmetry of the state is below this.
ODD = -0.5
KINDS = ("pitchfork", "fold", "complex pair", "crossing")


@dataclass
class Bifurcation:
    """A located loss of stability: ``kind`` at ``length`` (D), final ``bracket`` (path's upper side first).

    ``eigenvalues`` are the real parts of λ at the two bracket ends (force/D), ``imag``
    the imaginary part at the upper end; ``mode`` the unit critical mode (N, 3) there;
    ``before``/``after`` the structure labels on either side; ``symmetry`` the symmetry
    the mode breaks ('' if none); ``upper``/``lower`` the relaxed states at the bracket ends.
    """

    length: float
    bracket: tuple
    kind: str
    eigenvalues: tuple
    imag: float
    mode: np.ndarray
    before: str
    after: str
    symmetry: str = ""
    upper: np.ndarray = field(default=None, repr=False)
    lower: np.ndarray = field(default=None, repr=False)


def critical_eigenvalue(atoms):
    """Lowest eigenvalue of J at the current state: ``(real part, imaginary part, unit mode (N, 3))``.

    Dense (:func:`~ase_bubbles.protocol.stability.hessian` on the free basis, ``eig``) where
    :func:`~ase_bubbles.protocol.stability.dense_affordable`; beyond, the real part and mode of
    :func:`~ase_bubbles.protocol.stability.lowest_mode` (imaginary part reported as 0).
    """
    if not dense_affordable(atoms):
        value, mode = lowest_mode(atoms)
        return value, 0.0, mode
    basis, matrix = reduced_jacobian(atoms, hessian(atoms))
    values, vectors = scipy.linalg.eig(matrix)
    k = int(np.argmin(values.real))
    vector = vectors[:, k]
    vector = vector.real if np.abs(vector.real).max() >= np.abs(vector.imag).max() else vector.imag
    mode = basis @ vector
    return float(values[k].real), float(abs(values[k].imag)), (mode / np.linalg.norm(mode)).reshape(-1, 3)


def align(a, b, axis):
    """State ``a`` (N, 3) turned about the tube axis to fit ``b`` best (least squares; bubbles keep their indices).

    The rotation is the exact zero mode of the trap and caps, along which a relaxation drifts freely.
    """
    wa = (a[:, 0] - axis[0]) + 1j * (a[:, 1] - axis[1])
    wb = (b[:, 0] - axis[0]) + 1j * (b[:, 1] - axis[1])
    overlap = np.vdot(wa, wb)
    rotated = wa * (overlap / abs(overlap) if abs(overlap) > 0 else 1.0)
    return np.column_stack([rotated.real + axis[0], rotated.imag + axis[1], a[:, 2]])


def aligned_displacement(a, b, axis):
    """Largest centre displacement (D) from state ``a`` to ``b`` after the best rotation about the axis (:func:`align`)."""
    return float(np.sqrt(((align(a, b, axis) - b) ** 2).sum(axis=1)).max())


def branch_corrector(atoms, fmax=1e-8, max_iterations=12, max_correction=np.inf, parameter=CAP_SEPARATION):
    """Newton's method on the forces: the equilibrium of the branch nearest the predictor, stable or a saddle.

    ``correct(target, predicted)`` sets L = ``target`` (D) and the positions to
    ``predicted`` (D), then iterates x ← x + B (Bᵀ J B)⁻¹ Bᵀ F(x) with the force
    Jacobian J (:func:`~ase_bubbles.protocol.stability.hessian`, analytic for soft spheres and
    MW contact forces) on the free coordinates B of
    :func:`~ase_bubbles.protocol.stability.free_basis` (fixed bubbles and the rotation about the
    axis left out, so that the reduced J is regular away from a bifurcation).  This is
    the corrector of natural-parameter continuation: unlike an optimiser — the sweep's
    pseudo-transient Newton steps included, which follow the relaxation flow away from
    a saddle — it stays on the branch, so λ is continuous in L.  Returns True once the
    largest force is ≤ ``fmax`` (force unit); False if that takes more than
    ``max_iterations`` steps, an iteration does not halve the largest force (no
    Newton convergence: not this branch's basin), the state moves farther than
    ``max_correction`` (D) from the predictor, or the calculator fails.  ``parameter``: what ``target``
    is a value of (:mod:`ase_bubbles.protocol.parameters`; default L, or k at fixed L).
    """
    from .optimize import largest_force

    def correct(target, predicted):
        parameter.set(atoms, target)
        x0 = np.array(predicted, dtype=float)
        atoms.positions = x0
        try:
            forces = atoms.get_forces()
            largest = largest_force(forces)
            for iteration in range(max_iterations):
                if largest <= fmax:
                    return True
                basis, matrix = reduced_jacobian(atoms, hessian(atoms))
                step = basis @ np.linalg.solve(matrix, basis.T @ forces.ravel())
                trial = atoms.positions + step.reshape(-1, 3)
                if not np.isfinite(trial).all() or np.sqrt(((trial - x0) ** 2).sum(axis=1)).max() > max_correction:
                    return False
                atoms.positions = trial
                forces = atoms.get_forces()
                previous, largest = largest, largest_force(forces)
                if iteration > 0 and largest > 0.5 * previous and largest > 1e3 * fmax:
                    return False
            return largest <= fmax
        except (CalculationFailed, np.linalg.LinAlgError):
            return False

    return correct


class _Branch:
    """Equilibria of one branch, by natural-parameter continuation in L with step control.

    A trial at L' starts from the secant (or, for the first, affine) predictor of the two
    nearest computed states upstream, and is accepted if the corrector converges within
    ``max_correction`` (D) of the predictor; otherwise the step is halved.
    """

    def __init__(self, atoms, correct, length, positions, direction, max_correction, behind=None,
                 parameter=CAP_SEPARATION):
        self.atoms, self.correct, self.direction, self.parameter = atoms, correct, direction, parameter
        self.axis = cell_axis(atoms)
        self.max_correction = max_correction
        self.start = float(length)
        self.states = {self.start: np.array(positions, dtype=float)}
        if behind is not None:  # an earlier state of the same branch, for the secant predictor
            self.states[float(behind[0])] = align(np.asarray(behind[1], dtype=float), self.states[self.start], self.axis)
        self.values = {}

    def cap(self, length):
        """The cap separation (D) of the state at ``length`` (a value of the parameter): ``length`` itself
        for a sweep in L, the fixed L of the atoms for one in k (the reversal symmetry z → L − z needs it)."""
        return length if self.parameter is CAP_SEPARATION else float(self.atoms.cell[2, 2])

    def _upstream(self, length):
        return sorted((L for L in self.states if (L - length) * self.direction < 0),
                      key=lambda L: abs(L - length))[:2]

    def _between(self, length):
        """Linear interpolation at ``length`` between the nearest computed states on either side, or None:
        within a bracket (the root search) a better predictor than extrapolation from one side."""
        near = self._upstream(length)
        down = [L for L in self.states if (L - length) * self.direction > 0]
        if not near or not down:
            return None
        a, b = near[0], min(down, key=lambda L: abs(L - length))
        w = (length - a) / (b - a)
        return (1.0 - w) * self.states[a] + w * align(self.states[b], self.states[a], self.axis)

    def predict(self, length):
        near = self._upstream(length)
        x = self.states[near[0]].copy()
        if len(near) == 2 and abs(near[0] - near[1]) <= 4 * abs(length - near[0]):
            return x + (x - self.states[near[1]]) * (length - near[0]) / (near[0] - near[1])
        return self.parameter.stretched(x, near[0], length)

    def relax(self, length):
        """Corrected state at ``length`` (D), or None if the branch was not found there.

        Inside a bracket (states known on both sides) the interpolating predictor is tried
        first, then the extrapolating one."""
        for predicted in (self._between(length), self.predict(length)):
            if predicted is None or not self.correct(length, predicted):
                continue
            x = self.atoms.positions.copy()
            if aligned_displacement(x, predicted, self.axis) <= self.max_correction:
                return x
        return None

    def value(self, length):
        length = float(length)
        if length not in self.values:
            self.atoms.positions = self.states[length]
            self.parameter.set(self.atoms, length)
            self.values[length] = critical_eigenvalue(self.atoms)
        return self.values[length]

    def eigenvalue(self, length):
        """λ (real part) on the branch at ``length``: the root-finding function."""
        length = float(length)
        if length not in self.states:
            x = self.relax(length)
            if x is None:
                raise _Lost(length)
            self.states[length] = x
        return self.value(length)[0]

    def follow(self, lo, tol, eig_tol):
        """Continue from the first state towards ``lo``.

        Returns ``('root', a, b)`` where λ first falls below −``eig_tol`` (λ(a) ≥ 0 > λ(b)),
        ``('end', a, b)`` where the branch ends (no state found at b, |a − b| ≤ tol), or None
        (``lo`` reached, or λ fell below −``eig_tol`` without a state with λ ≥ 0 before it).
        """
        L = self.start
        full = h = abs(lo - L)
        previous = self.value(L)[0]
        stable = L if previous >= 0 else None  # the last length with λ ≥ 0: the root's upper bracket end
        streak = 1  # successes since the last failure
        while L != lo:
            t = lo if h >= abs(lo - L) - 1e-12 else L + self.direction * h
            x = self.relax(t)
            if x is None:
                if h <= tol:
                    return "end", L, t
                h, streak = 0.5 * h, 0
                continue
            self.states[t] = x
            current = self.value(t)[0]
            if current < -eig_tol and previous >= -eig_tol:
                return None if stable is None else ("root", stable, t)
            if current >= 0:
                stable = t
            # the step grows back after two successes in a row (so that bisecting where a branch ends
            # does not retry every failed length)
            streak += 1
            L, previous, h = t, current, min(2 * h, full) if streak >= 2 else h
        return None


class _Lost(RuntimeError):
    """The continuation found no state of the branch at this L."""


def _label(atoms, positions, length, params, parameter=CAP_SEPARATION):
    atoms.positions = positions
    parameter.set(atoms, length)
    return classify_atoms(atoms, params).label


def _event(atoms, branch, upper, lower, params, landed=None):
    """The :class:`Bifurcation` of the final bracket ``(upper, lower)`` of ``branch``.

    ``landed``: (length, positions) of the state the path jumped to at a branch end.
    """
    xu = branch.states[upper]
    lu, iu, mode = branch.value(upper)
    if landed is not None:
        L_after, x_after = landed
        after = _label(atoms, x_after, L_after, params, branch.parameter)
        return Bifurcation(0.5 * (upper + lower), (upper, lower), "fold", (lu, critical_eigenvalue(atoms)[0]), iu,
                           mode, _label(atoms, xu, upper, params, branch.parameter), after, "", xu, x_after)
    xl = branch.states[lower]
    ll = branch.value(lower)[0]
    operations = symmetries(xu, branch.cap(upper), branch.axis, diameters=bubble_diameters(atoms))  # found once
    parity, _ = mode_parity(mode, xu, branch.cap(upper), branch.axis, operations=operations)
    symmetry = ""
    if iu > 1e-9 and iu > 1e-6 * abs(lu):
        kind = "complex pair"
    elif parity < ODD:
        kind = "pitchfork"
        symmetry = broken_symmetry(mode, xu, branch.cap(upper), branch.axis, odd=ODD, operations=operations)
    else:
        kind = "crossing"
    return Bifurcation(0.5 * (upper + lower), (upper, lower), kind, (lu, ll), iu, mode,
                       _label(atoms, xu, upper, params, branch.parameter),
                       _label(atoms, xl, lower, params, branch.parameter), symmetry, xu, xl)


#: A branch end is confirmed if the recorded state after it lies farther than this (D) from the
#: stretched last state of the branch, when the check by reverse continuation is inconclusive.
LANDING = 0.05


def _jumped(atoms, correct, branch, end, lo, landed, tol, eig_tol):
    """Did the path really leave the branch that ends at ``end``, or did only the corrector fail (e.g. at a
    contact that opens or closes, where the forces have a kink)?

    The recorded state ``landed`` at ``lo`` is continued back to ``end``: if it arrives at the branch's own
    state there (to 1e-3 D), it is the same branch and there is no fold.
    """
    reverse = _Branch(atoms, correct, lo, landed, -branch.direction, branch.max_correction,
                      parameter=branch.parameter)
    if reverse.follow(end, tol, -np.inf) is None:
        return aligned_displacement(reverse.states[end], branch.states[end], branch.axis) > 1e-3
    stretched = branch.parameter.stretched(branch.states[end], end, lo)
    return aligned_displacement(stretched, landed, branch.axis) > LANDING


def _root(branch, hi, lo, tol):
    """Zero of λ(L) on ``branch`` between ``hi`` (λ ≥ 0, upstream) and ``lo`` (λ < 0): the final bracket."""
    root = brentq(branch.eigenvalue, lo, hi, xtol=0.25 * tol, rtol=4 * np.finfo(float).eps)
    a = min((L for L in branch.values if branch.values[L][0] >= 0 and (L - root) * branch.direction <= 0),
            key=lambda L: abs(L - root), default=hi)
    b = min((L for L in branch.values if branch.values[L][0] < 0 and (L - root) * branch.direction >= 0),
            key=lambda L: abs(L - root), default=lo)
    while abs(a - b) > tol:  # brentq's last iterates need not bracket the root this tightly: bisect
        mid = 0.5 * (a + b)
        a, b = (mid, b) if branch.eigenvalue(mid) >= 0 else (a, mid)
    return a, b


def _search(atoms, correct, branch, hi, lo, recorded, tol, eig_tol, params):
    """One bracket of :func:`locate_bifurcations`: ``(Bifurcation or None, smooth)``; ``smooth`` if the
    recorded state at ``lo`` is the branch's own (so the next bracket may use it for its secant)."""
    if branch.value(hi)[0] < -eig_tol:
        return None, False  # the recorded state itself is a saddle (no stability test): nothing to bracket
    outcome = branch.follow(lo, tol, eig_tol)
    if outcome is None:
        smooth = lo in branch.states and aligned_displacement(branch.states[lo], recorded,
                                                              branch.axis) <= branch.max_correction
        return None, smooth
    what, a, b = outcome
    if what == "end":
        if _jumped(atoms, correct, branch, a, lo, recorded, tol, eig_tol):
            return _event(atoms, branch, a, b, params, landed=(lo, recorded)), False
        return None, False
    try:
        a, b = _root(branch, a, b, tol)
    except ValueError:  # brentq: no sign change left (λ within rounding of zero at the upper end)
        warnings.warn(f"bifurcation between {branch.parameter.name} = {hi:.6g} and {lo:.6g} not located: λ does not "
                      "change sign in the final bracket", RuntimeWarning, stacklevel=3)
        return None, False
    except _Lost as exc:
        # the branch ends inside the bracket, before λ reaches zero on it: locate that end (a fold)
        end = _branch_end(branch, a, exc.args[0], tol)
        if end is not None and _jumped(atoms, correct, branch, end[0], lo, recorded, tol, eig_tol):
            return _event(atoms, branch, *end, params, landed=(lo, recorded)), False
        if end is not None and _stable(atoms, recorded, lo, eig_tol, branch.parameter):
            # the reverse continuation joins the recorded state to the branch: the corrector only failed at
            # a kink of the forces (a contact opening or closing), and λ ≥ 0 at both ends of the branch
            return None, False
        name = branch.parameter.name
        warnings.warn(f"bifurcation between {name} = {hi:.6g} and {lo:.6g} not located: the continuation lost "
                      f"the branch at {name} = {exc.args[0]:.9g}", RuntimeWarning, stacklevel=3)
        return None, False
    return _event(atoms, branch, a, b, params), False


def _stable(atoms, positions, length, eig_tol, parameter=CAP_SEPARATION):
    """Is the state ``positions`` at ``length`` (D; a value of ``parameter``) stable (λ ≥ −``eig_tol``, force per D)?"""
    atoms.positions = positions
    parameter.set(atoms, length)
    return critical_eigenvalue(atoms)[0] >= -eig_tol


def _branch_end(branch, found, lost, tol):
    """Bisect between ``found`` (a length with a state of ``branch``) and ``lost`` (none) to ``tol`` (D):
    the final bracket (last length with a state, first without) of where the branch ends, or None."""
    while abs(found - lost) > tol:
        middle = 0.5 * (found + lost)
        try:
            branch.eigenvalue(middle)
            found = middle
        except _Lost:
            lost = middle
    return (found, lost) if found in branch.states else None


def locate_bifurcations(atoms, lengths, positions, tol=DEFAULT_TOL, eig_tol=DEFAULT_EIG_TOL,
                        max_correction=DEFAULT_MAX_CORRECTION, fmax=1e-8, params=None, parameter=CAP_SEPARATION):
    """Locate every loss of stability between consecutive recorded states of a sweep.

    The branch through each recorded state is continued towards the next recorded
    length (:func:`branch_corrector`, steps halved while the corrector moves the
    state by more than ``max_correction`` from its predictor).  Where its λ falls
    below −``eig_tol`` the zero is found by :func:`scipy.optimize.brentq`; where no
    state of the branch is found within ``tol`` of the last one, the branch ends (a fold).

    Parameters
    ----------
    atoms : ase.Atoms
        Calculator and trap attached; positions and L are overwritten and restored
        to the last recorded state at the end.
    lengths : array (S,)
        Recorded cap separations (D), in the order of the path.
    positions : array (S, N, 3)
        The recorded relaxed states (D).
    tol : float
        Length of the final bracket (D).
    eig_tol : float
        λ < −eig_tol (force/D) marks a saddle.
    max_correction : float
        Largest accepted move (D) of the corrector from its predictor.
    fmax : float
        Force tolerance of the corrector (force unit).
    params : ase_bubbles.structures.ClassifierParams, optional
        Classifier thresholds of the labels.
    parameter : parameter object, optional
        What the path varies (:mod:`ase_bubbles.protocol.parameters`): L (default) or k at fixed L;
        ``lengths``, ``tol`` and the located values are then values of k (force per D), the branch
        continued in k with the predictor of :meth:`~ase_bubbles.protocol.parameters.TrapStiffness.stretched`.

    Returns
    -------
    list of Bifurcation
        In path order.  A root search that loses the branch is skipped with a
        ``RuntimeWarning`` naming the bracket.
    """
    tol = check_number("tol (bifurcation bracket in D)", tol, low=0.0, low_open=True)
    eig_tol = check_number("eig_tol (force/D)", eig_tol, low=0.0)
    max_correction = check_number("max_correction (D)", max_correction, low=0.0, low_open=True)
    lengths = np.asarray(lengths, dtype=float)
    correct = branch_corrector(atoms, fmax, max_correction=2 * max_correction, parameter=parameter)
    found, smooth = [], False
    for s in range(1, len(lengths)):
        hi, lo = float(lengths[s - 1]), float(lengths[s])
        if hi == lo:
            continue
        behind = (lengths[s - 2], positions[s - 2]) if smooth else None
        branch = _Branch(atoms, correct, hi, positions[s - 1], np.sign(lo - hi), max_correction, behind, parameter)
        try:
            event, smooth = _search(atoms, correct, branch, hi, lo, np.asarray(positions[s]), tol, eig_tol, params)
        except CalculationFailed as exc:  # a state of the search the model refuses
            warnings.warn(f"bifurcation search between {parameter.name} = {hi:.6g} and {lo:.6g} abandoned: {exc}",
                          RuntimeWarning, stacklevel=2)
            event, smooth = None, False
        if event is not None:
            found.append(event)
    atoms.positions = np.asarray(positions[-1])
    parameter.set(atoms, float(lengths[-1]))
    return found


def bifurcation_arrays(bifurcations, n):
    """HDF5-ready arrays of a list of :class:`Bifurcation` (N = ``n`` bubbles; lengths in D)."""
    b = bifurcations
    return {
        "bifurcation_length": np.array([x.length for x in b], dtype=float),
        "bifurcation_bracket": np.array([x.bracket for x in b], dtype=float).reshape(-1, 2),
        "bifurcation_kind": np.array([x.kind for x in b], dtype=object),
        "bifurcation_eigenvalue": np.array([x.eigenvalues for x in b], dtype=float).reshape(-1, 2),
        "bifurcation_imag": np.array([x.imag for x in b], dtype=float),
        "bifurcation_mode": np.array([x.mode for x in b], dtype=float).reshape(-1, n, 3),
        "bifurcation_from": np.array([x.before for x in b], dtype=object),
        "bifurcation_to": np.array([x.after for x in b], dtype=object),
        "bifurcation_symmetry": np.array([x.symmetry for x in b], dtype=object),
        "bifurcation_upper_positions": np.array([x.upper for x in b], dtype=float).reshape(-1, n, 3),
        "bifurcation_lower_positions": np.array([x.lower for x in b], dtype=float).reshape(-1, n, 3),
    }


