"""Boundaries of a stability diagram as curves in (L, k): two-parameter continuation of folds and pitchforks.

A column of a diagram locates where a state loses stability at one trap strength k
(:mod:`ase_bubbles.protocol.bifurcations`).  Here that point is followed through the
(L, k) plane by pseudo-arclength continuation of the augmented (Moore–Spence) system

    F(x; L, k) = 0,      J(x; L, k) v = 0,      ⟨w0, w⟩ = 1,

F the total forces (calculator, caps, trap −k r_⊥), J = −∂F/∂x their Jacobian
(:func:`ase_bubbles.protocol.stability.hessian`), x the centres (D), v the critical mode
(docs/theory.md, "Boundaries as curves").  The unknowns are reduced by the state's
symmetry (:class:`ase_bubbles.protocol.symmetry.Group` G of the starting state and the
stabiliser H ⊂ G of its critical mode):

* x = c(L) + S a, S an orthonormal basis of Fix(G) (the displacements every g ∈ G leaves
  unchanged), c(L) the point (axis, L/2) of every bubble, about which G acts;
* v = T w, T an orthonormal basis of Fix(H) ∩ Fix(G)^⊥ for a pitchfork (the mode is odd
  under some g ∈ G) and T = S for a fold (the mode is even under G);
* the rotation about the axis, where it lies in either space, is removed from it.

J commutes with G (equivariance), so it maps each of these spaces into itself; in them
the kernel of J is simple at a generic fold or pitchfork and the augmented system is
regular — in the full space a pitchfork's symmetric branch has a zero eigenvalue that
is no fold of it, and the system would be singular.

Derivatives (the residual itself is always exact: forces and the analytic J):

* ∂F/∂k = −u r_⊥ (the trap per unit ratio k, u = k_b or γ: analytic);
* ∂F/∂L at fixed x: central difference of the forces in L with step :data:`LENGTH_STEP`
  (the caps enter F piecewise smoothly; the O(h²) truncation error is ~1e-10 relative);
* ∂(J v)/∂x = d/dε J(x + ε v) by the symmetry of second derivatives of F, one central
  difference of the analytic J along v (step :data:`MODE_STEP` D: truncation ~1e-8,
  the J's own round-off ~1e-10/1e-4 = 1e-6 relative); ∂J/∂L likewise (step
  :data:`LENGTH_STEP`), ∂J/∂k = u diag(1, 1, 0) analytic.

These enter only the Newton matrix: its errors slow the corrector, never move the curve.

Structure: the pure numerics of the continuation (:class:`StepControl`, :class:`ArcState`,
:func:`unit_tangent`, :func:`correct`, :func:`solve_fixed`) act on any ``problem`` with
``residual(y)`` and ``jacobian(y)``; :class:`AugmentedSystem` is the physics;
:func:`continue_boundary` and :func:`boundary_curves` are the drivers.  A curve stops
(:class:`EndPoint`) where Newton fails, where its kind changes (another eigenvalue of J
crosses zero: a fold and a pitchfork meet, or two pitchforks; the fold's quadratic
coefficient vanishes: a cusp) or at the requested k range.

Units: lengths in D, k the ratio k/k_b or k/γ, forces in k_b·D or γD, eigenvalues in
force per D.
"""

import warnings
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.linalg
from ase.calculators.calculator import CalculationFailed
from ase.constraints import FixAtoms
from scipy.optimize import brentq

from ..caps import cap_separation, cell_axis, set_cap_separation
from ..chain import bubble_diameters
from ..trap import trap_of
from ..validation import check_int, check_number
from .parameters import TRAP_STIFFNESS
from .stability import analytic_jacobian, dense_affordable, hessian, reduced_jacobian
from .symmetry import group_of

#: Central-difference step (D) of ∂F/∂L and ∂J/∂L at fixed centres.
LENGTH_STEP = 1e-5
#: Central-difference step (D) of d/dε J(x + ε v), the derivative of J v in x.
MODE_STEP = 1e-4
#: Newton on the augmented system has converged when its step is below this (D, and relative for w).
NEWTON_XTOL = 1e-11
#: ... and its residual below this times the force scale of J (force; the analytic J's round-off).
NEWTON_FTOL = 1e-9
#: Weight of the state and mode coordinates in the arclength (per coordinate, over their number):
#: ds is mostly a distance in the (L, k) plane, L in D and k as the ratio.
STATE_WEIGHT = 0.1
#: Events (end points, contact switches) are located to this arclength.
EVENT_TOL = 1e-9
#: An eigenvalue other than the critical one counts as crossing zero where its real part changes sign
#: beyond this fraction of J's size (the critical one is zero to ~1e-12 of it on the curve).
EIGEN_TOL = 1e-9
KINDS = ("pitchfork", "fold")


class BoundaryError(RuntimeError):
    """A boundary cannot be started (no regular augmented system, the start does not converge)."""


# --------------------------------------------------------------------------------------------------
# Pure numerics: pseudo-arclength continuation of G(y) = 0, G: R^(n+1) -> R^n, with explicit state.
# --------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class StepControl:
    """Step length of the continuation: ``ds`` (arclength), its bounds, and the Newton iterations aimed at.

    After a converged corrector the step is scaled by (target/iterations), at most ``growth`` and
    at least ½ (the BifurcationKit/AUTO rule that keeps the Newton iterations per point about
    constant); after a failure it is halved.  A curve that cannot make progress stops (named end
    point, :func:`trace`) when the step falls below ``ds_min``, after ``max_halvings`` consecutive
    failed correctors (the step cut 2^max_halvings-fold), after ``max_crawl`` consecutive accepted
    steps shorter than ``ds_crawl`` (a curve that crawls into a kink), or after ``max_failures``
    failed correctors in all (a curve that keeps failing at kinks: its budget).
    """

    ds: float = 0.02
    ds_min: float = 1e-6
    ds_max: float = 0.05
    target_iterations: int = 3
    max_iterations: int = 10
    growth: float = 1.6
    max_halvings: int = 8
    max_failures: int = 30
    ds_crawl: float = 1e-4
    max_crawl: int = 20

    def succeeded(self, iterations):
        factor = min(self.growth, max(0.5, self.target_iterations / max(iterations, 1)))
        return replace(self, ds=float(min(self.ds_max, max(self.ds_min, self.ds * factor))))

    def failed(self):
        """The halved step, or None below ``ds_min``."""
        ds = 0.5 * self.ds
        return None if ds < self.ds_min else replace(self, ds=ds)


@dataclass(frozen=True)
class ArcState:
    """One accepted point of the continuation: ``y`` (n+1,), its unit ``tangent`` (in the weighted norm),
    the step control to use next, the problem's ``monitor`` at y (test functions), and the failed
    correctors since the last accepted point (``halvings``) and along the whole curve (``failures``)."""

    y: np.ndarray
    tangent: np.ndarray
    control: StepControl
    monitor: object = None
    halvings: int = 0
    failures: int = 0
    crawl: int = 0


def unit_tangent(jacobian, previous, weight):
    """The tangent t of the solution curve: G_y t = 0, ⟨previous, t⟩_W = 1, normalised in the W-norm.

    Solved as the bordered square system [G_y; previousᵀ W] t = [0; 1] (scipy.linalg.solve);
    its orientation follows ``previous``.
    """
    matrix = np.vstack([jacobian, (previous * weight)[None, :]])
    rhs = np.zeros(matrix.shape[0])
    rhs[-1] = 1.0
    t = scipy.linalg.solve(matrix, rhs)
    return t / np.sqrt(t @ (weight * t))


def correct(problem, predicted, tangent, weight, anchor, ds, max_iterations, max_move):
    """Newton's method on [G(y); ⟨tangent, y − anchor⟩_W − ds] = 0 from ``predicted``.

    Returns ``(y, iterations)``, or ``(None, reason)`` if it does not converge in ``max_iterations``
    (step ≤ :data:`NEWTON_XTOL` and residual ≤ ``problem.ftol``), the step grows (no contraction),
    y moves farther than ``max_move`` (weighted norm) from the predictor, or the model fails.
    """
    y = np.array(predicted, dtype=float)
    previous = np.inf
    for iteration in range(1, max_iterations + 1):
        try:
            g, gy = problem.linearise(y)
        except (CalculationFailed, np.linalg.LinAlgError, ValueError) as exc:
            return None, f"model failed ({exc})"
        rhs = np.append(g, tangent @ (weight * (y - anchor)) - ds)
        matrix = np.vstack([gy, (tangent * weight)[None, :]])
        try:
            step = scipy.linalg.solve(matrix, -rhs)
        except (np.linalg.LinAlgError, ValueError) as exc:
            return None, f"singular Newton matrix ({exc})"
        y = y + step
        size = float(np.abs(step).max())
        if not np.isfinite(y).all():
            return None, "non-finite Newton step"
        if np.sqrt((y - predicted) @ (weight * (y - predicted))) > max_move:
            return None, "the corrector left the curve"
        if size <= NEWTON_XTOL * max(1.0, float(np.abs(y).max())):
            try:
                if np.abs(problem.residual(y)).max() <= problem.ftol:
                    return y, iteration
            except CalculationFailed as exc:
                return None, f"model failed ({exc})"
        if iteration > 2 and size > 0.5 * previous:
            return None, "Newton does not contract"
        previous = size
    return None, f"no convergence in {max_iterations} Newton iterations"


def solve_fixed(problem, guess, index, value, max_iterations=24):
    """Newton on G(y) = 0 with the coordinate ``index`` of y held at ``value``: y, or None if it fails.

    The square system of a natural-parameter solve (e.g. the curve at a given k).
    """
    y = np.array(guess, dtype=float)
    y[index] = value
    keep = np.arange(len(y)) != index
    previous = np.inf
    for iteration in range(1, max_iterations + 1):
        try:
            g, gy = problem.linearise(y)
            step = scipy.linalg.solve(gy[:, keep], -g)
        except (CalculationFailed, np.linalg.LinAlgError, ValueError):
            return None
        y[keep] += step
        size = float(np.abs(step).max())
        if not np.isfinite(y).all():
            return None
        if size <= NEWTON_XTOL * max(1.0, float(np.abs(y).max())):
            try:
                return y if np.abs(problem.residual(y)).max() <= problem.ftol else None
            except CalculationFailed:
                return None
        if iteration > 4 and size > 0.9 * previous and previous < 1e-3:
            return None
        previous = size
    return None


# --------------------------------------------------------------------------------------------------
# The physics: the symmetry-reduced augmented system of a fold or pitchfork.
# --------------------------------------------------------------------------------------------------

def _basis(projector, remove=None):
    """Orthonormal basis of the range of a projector, with the unit vector ``remove`` projected out."""
    if remove is not None:
        projector = projector - np.outer(remove, remove @ projector)
    basis = scipy.linalg.orth(projector, rcond=1e-8)
    return basis


def _symmetrised_mode(group, mode):
    """The critical mode with the largest stabiliser in the span of its orbit.

    A degenerate critical pair (the x and y zig-zags of a straight chain) is an eigenspace, not a
    vector, and any direction in it is critical; for the augmented system to be regular the mode is
    made even under as many elements as possible: v → (v + g v)/|v + g v| whenever that enlarges
    the stabiliser (for the straight chain, the mirror through the mode's plane).
    """
    v = np.asarray(mode, dtype=float)
    v = v / np.linalg.norm(v)
    best = group.stabiliser(v)
    improved = True
    while improved:
        improved = False
        for image in group.images(v):
            u = v + image
            size = np.linalg.norm(u)
            if size < 0.5:
                continue
            candidate = u / size
            stab = group.stabiliser(candidate)
            if stab.order > best.order:
                v, best, improved = candidate, stab, True
                break
    return v, best


@dataclass
class Monitor:
    """Test functions at a point of a curve.

    ``second`` the real part of the eigenvalue of J (free coordinates) with the smallest real part
    once the critical one (the nearest to zero; none on a contact-event curve) is left out,
    ``second_imag`` its imaginary part, ``second_even`` whether its mode is even under the state's
    group; ``quadratic`` the fold's normal-form coefficient ψᵀ F_xx[v, v] on Fix(G) (0 for a
    pitchfork, whose coefficient vanishes by symmetry, and a contact event); ``contacts`` the loaded
    contact pairs (a contact-event curve's own pair left out); ``label`` the structure of the state;
    ``other`` (contact events only) J's lowest eigenvalue on the other side of the event.
    """

    second: float
    second_imag: float
    second_even: bool
    quadratic: float
    contacts: tuple
    label: str = ""
    second_mode: np.ndarray = field(default=None, repr=False)
    other: float = np.nan


def contact_function(atoms, pair):
    """The free gap φ (D) of the contact ``pair`` = (m, i) at the atoms' state (i < 0: cap −1 − i).

    φ > 0 is the surface gap of an open contact, φ < 0 the indentation of a closed one, and φ
    passes through zero continuously where the contact opens or closes.  Soft spheres: the centre
    distance minus the radii, φ = |x_m − x_i| − (d_m + d_i)/2 (caps: z_m − d_m/2, L − z_m − d_m/2).
    Morse–Witten (:meth:`ase_bubbles.calculators.morsewitten.MorseWitten.free_gaps`): the gap along
    the centre line with the contact's own force left out, φ = gap_c + n_c s(f_c), equal to the
    gap where f_c = 0 and to the indentation n_c s(f_c) < 0 of the contact's own self term where
    f_c > 0 (docs/theory.md, "Contact events").  ``nan`` if the pair is no candidate contact.
    """
    m, i = (int(v) for v in pair)
    free_gaps = getattr(atoms.calc, "free_gaps", None)
    if free_gaps is not None:
        pairs, phi = free_gaps(atoms)
        hit = np.flatnonzero((pairs[:, 0] == m) & (pairs[:, 1] == i))
        return float(phi[hit[0]]) if hit.size else np.nan
    x, d = atoms.positions, bubble_diameters(atoms)
    if i >= 0:
        return float(np.linalg.norm(x[m] - x[i]) - 0.5 * (d[m] + d[i]))
    return float((x[m, 2] if i == -1 else cap_separation(atoms) - x[m, 2]) - 0.5 * d[m])


def candidate_pairs(atoms):
    """Every pair (m, i) whose :func:`contact_function` is defined at the atoms' state (MW: the contact
    solve's candidates; soft spheres: all bubble pairs and bubble–cap pairs), (C, 2) int."""
    free_gaps = getattr(atoms.calc, "free_gaps", None)
    if free_gaps is not None:
        return np.asarray(free_gaps(atoms)[0], dtype=int)
    n = len(atoms)
    m, i = np.triu_indices(n, 1)
    caps = np.repeat(np.arange(n), 2), np.tile([-1, -2], n)
    return np.concatenate([np.stack([m, i], axis=1), np.stack(caps, axis=1)]).astype(int)


class _ReducedSystem:
    """What the boundary problems share: the model, the trap, and the state's symmetry reduction
    x = c(L) + S a (S an orthonormal basis of Fix(G), the rotation about the axis removed).

    ``atoms`` needs an analytic dense J (soft spheres, MW contact forces, 3N ≤ 150) and a radial
    trap on every bubble; ``positions`` (N, 3, D) fixes the group G at cap separation ``length`` (D).
    """

    kind = ""
    pair = None

    def __init__(self, atoms, positions, length):
        if not analytic_jacobian(atoms) or not dense_affordable(atoms):
            raise ValueError("boundaries need an analytic, dense force Jacobian: soft spheres or Morse–Witten "
                             f"contact forces, 3N <= 150 (N = {len(atoms)} given)")
        if any(isinstance(c, FixAtoms) for c in atoms.constraints):
            raise ValueError("boundaries: fixed bubbles (FixAtoms) are not supported")
        trap = trap_of(atoms)
        if trap is None or trap.indices is not None:
            raise ValueError("boundaries need a radial trap acting on every bubble (make_system)")
        self.atoms, self.trap = atoms, trap
        self.n = len(atoms)
        params = atoms.calc.parameters
        self.unit = float(params.get("k_b", params.get("gamma", 1.0)))
        self.axis = cell_axis(atoms)
        x = np.asarray(positions, dtype=float)
        self.group = group_of(x, float(length), self.axis, diameters=bubble_diameters(atoms))
        rotation = np.zeros((self.n, 3))
        offset = x[:, :2] - self.axis
        rotation[:, 0], rotation[:, 1] = -offset[:, 1], offset[:, 0]
        rotation = rotation.ravel()
        self.rotation = None if np.linalg.norm(rotation) < 1e-8 else rotation / np.linalg.norm(rotation)
        self.S = _basis(self.group.projector(), self.rotation)
        self.m = self.S.shape[1]
        self._cache = {}

    def centre(self, length):
        c = np.empty((self.n, 3))
        c[:, :2] = self.axis
        c[:, 2] = 0.5 * length
        return c

    def _set(self, x, length, k):
        check_number("L (cap separation on a boundary, D)", length, low=0.0, low_open=True)
        check_number("k (trap ratio on a boundary)", k, low=0.0)
        set_cap_separation(self.atoms, length)
        self.trap.k = k * self.unit
        self.atoms.positions = x

    def _forces(self, x, length, k):
        self._set(x, length, k)
        return self.atoms.get_forces().ravel()

    def _jacobian(self, x, length, k):
        self._set(x, length, k)
        return np.array(hessian(self.atoms))

    def _reduced(self, jacobian):
        return reduced_jacobian(self.atoms, jacobian)[1]

    def _force_rows(self, x, length, k, jac):
        """The force block of G_y: (Sᵀ ∂F/∂a, Sᵀ ∂F/∂L at fixed a, Sᵀ ∂F/∂k) and F_L, dz = dx/dL."""
        dz = np.zeros((self.n, 3))
        dz[:, 2] = 0.5  # dx/dL at fixed a: the centre c(L) moves with L/2
        dz = dz.ravel()
        h = LENGTH_STEP
        f_l = (self._forces(x, length + h, k) - self._forces(x, length - h, k)) / (2 * h)
        f_k = self.unit * TRAP_STIFFNESS.force_rate(self.atoms)  # the atoms hold x (set by _forces)
        return -self.S.T @ jac @ self.S, self.S.T @ (f_l - jac @ dz), self.S.T @ f_k, dz

    def weight(self):
        """Weights of the arclength's inner product: the state (and mode) coordinates share
        :data:`STATE_WEIGHT`, L (D) and k (ratio) weigh 1 each."""
        w = np.full(self.size, STATE_WEIGHT / (self.size - 2))
        w[-2:] = 1.0
        return w

    def contacts(self, y):
        """The loaded contact pairs at y (sorted tuples; the curve's own ``pair`` left out): the cheap
        test of a contact switch (one force call)."""
        from .transitions import calculator_contacts

        x, _, length, k = self.unpack(y)
        self._set(x, length, k)
        self.atoms.get_forces()
        pairs = calculator_contacts(self.atoms)
        found = () if pairs is None else tuple(sorted(map(tuple, np.asarray(pairs, dtype=int).reshape(-1, 2))))
        return tuple(p for p in found if p != self.pair)

    def _spectrum(self, jac, vectors=True):
        """Eigenvalues of the free-coordinate J, the critical ones (``degeneracy`` nearest zero) left out:
        (index of the smallest real part among the rest, values, vectors or None, basis)."""
        basis, matrix = reduced_jacobian(self.atoms, jac)
        if vectors:
            values, vecs = scipy.linalg.eig(matrix)
        else:
            values, vecs = scipy.linalg.eigvals(matrix), None
        rest = np.argsort(np.abs(values))[self.degeneracy:]
        return rest[int(np.argmin(values[rest].real))], values, vecs, basis

    def second_value(self, y):
        """The cheap test function of event location: the monitor's ``second`` over the scale of J
        (one Jacobian and its eigenvalues: no eigenvectors, no labels)."""
        x, _, length, k = self.unpack(y)
        jac = self._jacobian(x, length, k)
        index, values, _, _ = self._spectrum(jac, vectors=False)
        return float(values[index].real) / self.scale

    def _quadratic(self, y, jac, kmat):
        return 0.0

    def other_value(self, y):
        return np.nan

    def quadratic(self, y):
        """The fold's normal-form coefficient at y (0 for other kinds): the cheap test of a cusp."""
        self.linearise(y)
        return self._quadratic(y, *self._last)

    def monitor(self, y, params=None):
        """The :class:`Monitor` at y (a converged point)."""
        from .transitions import classify_atoms

        self.linearise(y)
        jac, kmat = self._last
        x, _, length, k = self.unpack(y)
        self._set(x, length, k)
        index, values, vectors, basis = self._spectrum(jac)
        mode2 = basis @ vectors[:, index]
        mode2 = (mode2.real if np.abs(mode2.real).max() >= np.abs(mode2.imag).max() else mode2.imag).reshape(-1, 3)
        even = bool(np.all(self.group.overlaps(mode2) > 0.5))
        quadratic = self._quadratic(y, jac, kmat)
        contacts = self.contacts(y)
        try:
            label = classify_atoms(self.atoms, params).label
        except Exception:  # the label is information, never a reason to stop a curve
            label = ""
        return Monitor(float(values[index].real), float(abs(values[index].imag)), even, quadratic, contacts, label,
                       mode2 / np.linalg.norm(mode2), self.other_value(y))


class AugmentedSystem(_ReducedSystem):
    """F(x; L, k) = 0, J v = 0, ⟨w0, w⟩ = 1 on the symmetry-reduced coordinates (module docstring).

    Unknowns y = (a (m), w (p), L, k): x = c(L) + S a, v = T w.  Equations (m + p + 1):
    Sᵀ F(x) (force), Tᵀ J(x) T w (force per D), ⟨w0, w⟩ − 1.

    Parameters
    ----------
    atoms : ase.Atoms
        With the model's calculator (analytic J: soft spheres, MW contact forces) and a
        :class:`~ase_bubbles.trap.RadialConfinement`; positions, L and the trap's k are overwritten.
    positions : array (N, 3)
        A state at or near the fold or pitchfork (D).
    mode : array (N, 3)
        Its critical mode.
    length, k : float
        L (D) and the trap ratio of that state.
    """

    def __init__(self, atoms, positions, mode, length, k):
        super().__init__(atoms, positions, length)
        x = np.asarray(positions, dtype=float)
        length = float(length)
        group = self.group
        v, stabiliser = _symmetrised_mode(group, mode)
        self.stabiliser = stabiliser
        self.kind = "fold" if stabiliser.order == group.order else "pitchfork"
        self.T = self.S if self.kind == "fold" else _basis(stabiliser.projector() - group.projector(), self.rotation)
        self.p = self.T.shape[1]
        if self.p == 0:
            raise BoundaryError("the critical mode has no component outside the rotation about the axis")
        w = self.T.T @ v.ravel()
        if np.linalg.norm(w) < 0.5:
            raise BoundaryError(f"the critical mode lies outside its symmetry subspace (|T^T v| = "
                                f"{np.linalg.norm(w):.3g}): not a simple {self.kind}")
        self.w0 = w / (w @ w)
        scale = np.abs(np.linalg.eigvals(self._reduced(self._jacobian(x, length, k)))).max()
        self.scale = float(scale)
        self.ftol = NEWTON_FTOL * max(self.scale, 1.0)
        self.broken = tuple(name for name in group.names if name not in stabiliser.names)
        orbit = group.images(v).reshape(group.order, -1)
        singular = np.linalg.svd(orbit, compute_uv=False)
        self.degeneracy = int(np.count_nonzero(singular > 1e-6 * singular[0]))

    @property
    def size(self):
        return self.m + self.p + 2

    def pack(self, positions, mode, length, k):
        """y from a state (N, 3), a mode (N, 3), L (D) and k: the projections on S and T."""
        a = self.S.T @ (np.asarray(positions, dtype=float) - self.centre(length)).ravel()
        w = self.T.T @ np.asarray(mode, dtype=float).ravel()
        return np.concatenate([a, w / (self.w0 @ w), [length, k]])

    def unpack(self, y):
        """(positions (N, 3), mode (N, 3), L, k) of y."""
        a, w = y[:self.m], y[self.m:self.m + self.p]
        length, k = float(y[-2]), float(y[-1])
        x = self.centre(length) + (self.S @ a).reshape(-1, 3)
        return x, (self.T @ w).reshape(-1, 3), length, k

    # -- the problem ----------------------------------------------------------------------------
    def residual(self, y):
        x, v, length, k = self.unpack(y)
        forces = self._forces(x, length, k)
        jv = self._jacobian(x, length, k) @ v.ravel()
        return np.concatenate([self.S.T @ forces, self.T.T @ jv, [self.w0 @ y[self.m:self.m + self.p] - 1.0]])

    def linearise(self, y):
        """(G(y), G_y(y)): the residual and its Jacobian (m + p + 1, m + p + 2)."""
        key = y.tobytes()
        if key in self._cache:
            return self._cache[key]
        x, v, length, k = self.unpack(y)
        vv = v.ravel()
        forces = self._forces(x, length, k)
        jac = self._jacobian(x, length, k)
        h = LENGTH_STEP
        j_l = (self._jacobian(x, length + h, k) - self._jacobian(x, length - h, k)) / (2 * h)
        e = MODE_STEP / max(np.linalg.norm(vv), 1e-300)
        dv = (e * vv).reshape(-1, 3)
        kmat = (self._jacobian(x + dv, length, k) - self._jacobian(x - dv, length, k)) / (2 * e)  # d/dε J(x+εv)
        f_a, f_l, f_k, dz = self._force_rows(x, length, k, jac)
        j_k = np.zeros((self.n, 3))
        j_k[:, :2] = self.unit
        m, p = self.m, self.p
        g = np.concatenate([self.S.T @ forces, self.T.T @ (jac @ vv), [self.w0 @ y[m:m + p] - 1.0]])
        gy = np.zeros((m + p + 1, m + p + 2))
        gy[:m, :m], gy[:m, -2], gy[:m, -1] = f_a, f_l, f_k
        gy[m:m + p, :m] = self.T.T @ kmat @ self.S
        gy[m:m + p, m:m + p] = self.T.T @ jac @ self.T
        gy[m:m + p, -2] = self.T.T @ (j_l @ vv + kmat @ dz)
        gy[m:m + p, -1] = self.T.T @ (j_k.ravel() * vv)
        gy[-1, m:m + p] = self.w0
        self._cache = {key: (g, gy)}
        self._last = (jac, kmat)
        return g, gy

    def _quadratic(self, y, jac, kmat):
        if self.kind != "fold":
            return 0.0
        x, v, _, _ = self.unpack(y)
        _, _, vt = np.linalg.svd((self.S.T @ jac @ self.S).T)
        psi = vt[-1]
        w = self.S.T @ v.ravel()
        psi = psi if psi @ w >= 0 else -psi
        return float(psi @ (self.S.T @ (kmat @ v.ravel())))


#: Central-difference step (D) of the contact function's gradient in the state coordinates.
GAP_STEP = 1e-6
#: A contact event's two sides: the state moved along ∇φ to the free gap ±SIDE_GAP (D); the curve itself
#: lies on its stable side at φ = ±SIDE_GAP.
SIDE_GAP = 1e-9


class ContactEventSystem(_ReducedSystem):
    """F(x; L, k) = 0, φ_c(x; L) = ±ε on Fix(G): the states where the contact ``pair`` opens or closes.

    Unknowns y = (a (m), L, k), x = c(L) + S a; equations (m + 1): Sᵀ F(x) (force) and
    u (φ_c(x) − σ ε) (:func:`contact_function`, times the force scale u of J so that one tolerance
    serves both), σ = ``stable_side`` and ε = :data:`SIDE_GAP`: the event displaced by 1e-9 D into
    its stable side, where F is smooth and Newton converges quadratically (at φ = 0 itself J
    depends on round-off, see :meth:`linearise`).  The pair's images under G open or close with it (by symmetry), so one condition
    suffices.  ∂φ/∂a and ∂φ/∂L are forward differences (steps :data:`GAP_STEP`, :data:`LENGTH_STEP`);
    the rest as :class:`AugmentedSystem`.  The monitor's ``second`` is J's lowest eigenvalue
    (a stable structure change while > 0).

    Parameters
    ----------
    atoms : ase.Atoms
        As :class:`AugmentedSystem`.
    positions : array (N, 3)
        A state at or near the contact event (D).
    pair : (int, int)
        The contact (m, i), i < 0 a cap (−1 bottom, −2 top).
    length, k : float
        L (D) and the trap ratio of that state.
    """

    kind = "contact"
    degeneracy = 0
    stable_side = 1

    def __init__(self, atoms, positions, pair, length, k):
        super().__init__(atoms, positions, length)
        self.pair = (int(pair[0]), int(pair[1]))
        self.broken = ()
        x = np.asarray(positions, dtype=float)
        self.scale = float(np.abs(np.linalg.eigvals(self._reduced(self._jacobian(x, float(length), k)))).max())
        self.ftol = NEWTON_FTOL * max(self.scale, 1.0)

    @property
    def size(self):
        return self.m + 2

    def pack(self, positions, mode, length, k):
        a = self.S.T @ (np.asarray(positions, dtype=float) - self.centre(length)).ravel()
        return np.concatenate([a, [length, k]])

    def unpack(self, y):
        """(positions (N, 3), None, L, k) of y."""
        length, k = float(y[-2]), float(y[-1])
        return self.centre(length) + (self.S @ y[:self.m]).reshape(-1, 3), None, length, k

    def _phi(self, x, length, k):
        self._set(x, length, k)
        phi = contact_function(self.atoms, self.pair)
        if not np.isfinite(phi):
            raise CalculationFailed(f"the contact {self.pair} left the contact solve's candidates")
        return self.scale * (phi - self.stable_side * SIDE_GAP)

    def residual(self, y):
        x, _, length, k = self.unpack(y)
        return np.append(self.S.T @ self._forces(x, length, k), self._phi(x, length, k))

    def _gradient(self, x, length, k, phi):
        """u ∇φ in the state coordinates a (m,) and at fixed a in L: forward differences from ``phi`` = u φ(x)
        (steps :data:`GAP_STEP`, :data:`LENGTH_STEP`; their O(step) error only slows Newton)."""
        grad = np.empty(self.m)
        for j in range(self.m):
            grad[j] = (self._phi(x + (GAP_STEP * self.S[:, j]).reshape(-1, 3), length, k) - phi) / GAP_STEP
        h = LENGTH_STEP
        dx = np.zeros((self.n, 3))
        dx[:, 2] = 0.5 * h  # L at fixed a: the centre moves with L/2
        return grad, (self._phi(x + dx, length + h, k) - phi) / h

    def side(self, y, sign):
        """The state moved off the event along ∇φ to the free gap φ = ``sign`` :data:`SIDE_GAP` (D): the
        contact open (+1) or closed (−1), for J on that side."""
        x, _, length, k = self.unpack(y)
        grad = self.linearise(y)[1][self.m, :self.m]
        phi = self._phi(x, length, k) / self.scale + self.stable_side * SIDE_GAP
        t = self.scale * (sign * SIDE_GAP - phi) / (grad @ grad)
        return x + (t * (self.S @ grad)).reshape(-1, 3)

    def linearise(self, y):
        """(G(y), G_y(y)): the residual and its Jacobian (m + 1, m + 2).

        J in the force rows (and the monitor's) is taken on the stable side of the event, at
        φ = σ ε (:meth:`side`; on the curve, the state itself): the MW contact stiffness 1/(2|s'(f)|)
        jumps from 0 to ~0.2 γ over forces 0 to 1e-12 γD, so J at φ = 0 depends on round-off.
        """
        key = y.tobytes()
        if key in self._cache:
            return self._cache[key]
        x, _, length, k = self.unpack(y)
        forces = self._forces(x, length, k)
        phi = self._phi(x, length, k)
        grad, grad_l = self._gradient(x, length, k, phi)
        t = -phi / (grad @ grad)  # (zero on the curve: J at the state itself)
        jac = self._jacobian(x + (t * (self.S @ grad)).reshape(-1, 3), length, k)
        f_a, f_l, f_k, _ = self._force_rows(x, length, k, jac)
        m = self.m
        gy = np.zeros((m + 1, m + 2))
        gy[:m, :m], gy[:m, -2], gy[:m, -1] = f_a, f_l, f_k
        gy[m, :m], gy[m, -2] = grad, grad_l
        g = np.append(self.S.T @ forces, phi)
        self._cache = {key: (g, gy)}
        self._last = (jac, None)
        return g, gy

    def side_value(self, y, sign):
        """J's lowest eigenvalue (force/D) on one side of the event (:meth:`side`)."""
        x, _, length, k = self.unpack(y)
        index, values, _, _ = self._spectrum(self._jacobian(self.side(y, sign), length, k), vectors=False)
        return float(values[index].real)

    def other_value(self, y):
        """J's lowest eigenvalue on the other side of the event: negative where crossing the event
        destabilises the state (a fold inside the stiffness's log layer, the path jumps), positive
        where the structure changes without loss of stability."""
        return self.side_value(y, -self.stable_side)

    def second_value(self, y):
        """The cheap test function: J's lowest eigenvalue on the stable side over the scale of J."""
        self.linearise(y)
        x, _, length, k = self.unpack(y)
        self._set(x, length, k)
        index, values, _, _ = self._spectrum(self._last[0], vectors=False)
        return float(values[index].real) / self.scale


# --------------------------------------------------------------------------------------------------
# Curves and their end points.
# --------------------------------------------------------------------------------------------------

@dataclass
class EndPoint:
    """Where a curve stops or changes: ``name``, (``length`` D, ``k``), and what was found there.

    Names: 'k range' (the requested k bound), 'newton failed' (no point at the k bound), 'model failed',
    'contact kink' (the corrector stalls where a contact switches and cannot cross: ``pair`` that
    contact, the boundary goes on as its contact event), 'step too small' (stalled, no contact
    changes; ``detail`` Newton's reason), 'failure budget' (too many failed correctors),
    'cusp' (a fold's quadratic coefficient vanishes), '<kind> meets fold' / '<kind> meets pitchfork' /
    '<kind> meets complex pair' (a second eigenvalue of J reaches zero: a codimension-2 point where
    the curve's kind changes; <kind> 'contact' where a contact event's stable side loses stability),
    'max points'.  Events along a curve, not ends: 'contact switch' (a change of the contact set: a
    kink of the curve), 'contact becomes a fold' / 'contact becomes a transition' (the stability of
    a contact event's other side changes).
    """

    name: str
    length: float
    k: float
    detail: str = ""
    state: np.ndarray = field(default=None, repr=False)
    mode: np.ndarray = field(default=None, repr=False)  # the second critical mode at a codimension-2 point
    pair: tuple = None  # the contact that switches at a 'contact kink'


@dataclass
class BoundaryCurve:
    """A boundary in (L, k): ``kind`` ('fold', 'pitchfork' or 'contact'), the points in order of arclength.

    ``lengths`` (M,) in D and ``ks`` (M,) the trap ratios; ``states`` (M, N, 3) the critical states,
    ``modes`` (M, N, 3) their unit critical modes (None for a contact event); ``second`` (M,) the
    next eigenvalue (a stability boundary where > 0; for a contact event J's lowest one: a change of
    structure without loss of stability where > 0); ``pair`` the contact (m, i) of a contact event; ``labels`` the critical state's structure per point; ``before``/``after``
    the structures on either side (from the column it started on); ``broken`` the symmetry the
    mode breaks (pitchfork); ``ends`` the two ends (low arclength first), ``events`` the contact
    switches; ``start`` (L, k) of the column's bifurcation it was started from.
    """

    kind: str
    lengths: np.ndarray
    ks: np.ndarray
    states: np.ndarray
    modes: np.ndarray
    second: np.ndarray
    labels: list
    ends: list
    events: list = field(default_factory=list)
    before: str = ""
    after: str = ""
    broken: tuple = ()
    start: tuple = (np.nan, np.nan)
    system: object = field(default=None, repr=False)
    ys: np.ndarray = field(default=None, repr=False)
    pair: tuple = None

    def at(self, k):
        """L (D) of the curve at trap ratio ``k``: every crossing, solved exactly (Newton at fixed k
        from the interpolation of the two points around it).  Raises ``ValueError`` if ``k`` lies
        outside the curve, :class:`BoundaryError` if Newton fails there."""
        k = check_number("k (trap ratio)", k, low=float(self.ks.min()), high=float(self.ks.max()))
        found = []
        for i in range(len(self.ks) - 1):
            a, b = self.ks[i], self.ks[i + 1]
            if not (min(a, b) <= k <= max(a, b)) or a == b:
                continue
            t = (k - a) / (b - a)
            guess = (1 - t) * self.ys[i] + t * self.ys[i + 1]
            y = solve_fixed(self.system, guess, self.system.size - 1, k)
            if y is None:
                raise BoundaryError(f"Newton at fixed k = {k:g} did not converge on the {self.kind} curve")
            if not any(abs(y[-2] - L) < 1e-9 for L in found):
                found.append(float(y[-2]))
        return np.array(found)


def _locate(problem, state, weight, control, function, ds_hi):
    """Root s ∈ (0, ds_hi) of ``function(y(s))`` along the step from ``state`` (brentq on s), or of a
    boolean change (bisection) if ``function`` returns bools: y at the root.  ``function`` is one of
    the problem's cheap tests (:meth:`~_ReducedSystem.second_value`, ``quadratic``, ``contacts``)."""
    cache = {}

    def point(s):
        if s not in cache:
            y, _ = correct(problem, state.y + s * state.tangent, state.tangent, weight, state.y, s,
                           control.max_iterations, max(4 * s, 1e-6))
            if y is None:
                raise BoundaryError(f"the corrector failed at s = {s:g} while locating an event")
            cache[s] = y
        return cache[s]

    f0 = function(state.y)
    if isinstance(f0, (bool, np.bool_)):
        lo, hi = 0.0, ds_hi
        while hi - lo > EVENT_TOL * 1e3:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if function(point(mid)) == f0 else (lo, mid)
        return point(hi)
    root = brentq(lambda s: f0 if s == 0 else function(point(s)), 0.0, ds_hi, xtol=EVENT_TOL)
    return point(root) if root > 0 else state.y


#: Where the corrector stalls, the contacts are probed ahead on the tangent at these fractions of ``ds_max``.
PROBES = (0.002, 0.02, 0.2)
#: Jumps (arclength, as multiples of the distance to the contact change) tried across a contact kink.
JUMPS = (1.0, 2.0, 4.0)


def _contact_change(before, after):
    gained, lost = sorted(set(after) - set(before)), sorted(set(before) - set(after))
    return gained, lost, f"gained {gained}, lost {lost}"


def _stalled(problem, state, weight, info):
    """What to do where the corrector keeps failing from ``state``: ``((y, ds), None)`` a point across a
    contact kink (the contact set on the predictor changes, and a corrector with a jump beyond it
    converges there), or ``(None, EndPoint)``: 'contact kink' (the contacts change on the predictor
    but no jump converges; ``pair`` the contact that switches, for a contact-event curve from here)
    or 'step too small' (no contact changes: a genuine failure of Newton, ``detail`` its reason)."""
    ctl = state.control
    first = ctl.ds * 2.0 ** state.halvings  # the step that failed first
    here = state.monitor.contacts
    x = problem.unpack(state.y)
    ahead = here
    for s in sorted({first, *(f * ctl.ds_max for f in PROBES)}):  # the contacts ahead on the tangent
        try:
            ahead = problem.contacts(state.y + s * state.tangent)
        except CalculationFailed:
            continue
        if ahead != here:
            first = max(first, s)
            break
    if ahead == here:
        return None, EndPoint("step too small", x[2], x[3], f"{state.halvings} halvings to ds = {ctl.ds:.3g}: {info}",
                              x[0])
    gained, lost, text = _contact_change(here, ahead)
    for factor in JUMPS:
        s = factor * first
        y, _ = correct(problem, state.y + s * state.tangent, state.tangent, weight, state.y, s, 2 * ctl.max_iterations,
                       max(0.5 * s, 1e-6))
        if y is not None and problem.contacts(y) != here:
            return (y, s), None
    pair = (gained + lost)[0]
    return None, EndPoint("contact kink", x[2], x[3], f"{text} ahead; no corrector across it ({info})", x[0],
                          pair=tuple(int(v) for v in pair))


def trace(problem, y0, direction, k_range, control=None, max_points=2000, params=None):
    """Pseudo-arclength continuation of ``problem`` from the point ``y0`` with k increasing
    (``direction`` +1) or decreasing (−1), to the first end.

    Returns ``(points [y, ...], monitors, end EndPoint, events [EndPoint, ...])``, the points
    starting with ``y0``.  The loop's state is an :class:`ArcState` (point, tangent, step control,
    monitor, failure counts): predictor y + ds t, corrector :func:`correct`, step control
    :meth:`StepControl.succeeded` / :meth:`StepControl.failed`.  A curve that cannot make progress
    (the step below ``ds_min``, ``max_halvings`` consecutive failures) is passed to :func:`_stalled`:
    it jumps across a contact kink or ends there ('contact kink', 'step too small'); after
    ``max_failures`` failures in all it ends ('failure budget').  Events are located with the
    problem's cheap tests, the full monitor computed only at accepted points.
    """
    control = StepControl() if control is None else control
    weight = problem.weight()
    k_lo, k_hi = k_range
    _, gy = problem.linearise(y0)
    guess = np.zeros(problem.size)
    guess[-1] = direction
    tangent = unit_tangent(gy, guess, weight)
    if tangent[-1] * direction < 0:
        tangent = -tangent
    state = ArcState(np.array(y0, dtype=float), tangent, control, problem.monitor(y0, params))
    points, monitors, events = [state.y], [state.monitor], []
    start_second = state.monitor.second
    while len(points) < max_points:
        ctl = state.control
        taken = ctl.ds
        y, info = correct(problem, state.y + ctl.ds * state.tangent, state.tangent, weight, state.y, ctl.ds,
                          ctl.max_iterations, max(0.5 * ctl.ds, 1e-6))
        if y is None:
            x = problem.unpack(state.y)
            if state.failures + 1 > ctl.max_failures:
                return points, monitors, EndPoint("failure budget", x[2], x[3],
                                                  f"{ctl.max_failures} failed correctors: {info}", x[0]), events
            halved = ctl.failed()
            if halved is not None and state.halvings + 1 < ctl.max_halvings:
                state = replace(state, control=halved, halvings=state.halvings + 1, failures=state.failures + 1)
                continue
            jump, end = _stalled(problem, state, weight, info)
            if end is not None:
                return points, monitors, end, events
            (y, taken), info = jump, ctl.target_iterations
            ctl = replace(ctl, ds=ctl.ds * 2.0 ** state.halvings)
            state = replace(state, failures=state.failures + 1)
        # the k range: the end point solved exactly at the bound
        bound = k_hi if y[-1] > k_hi else (k_lo if y[-1] < k_lo else None)
        if bound is not None:
            t = (bound - state.y[-1]) / (y[-1] - state.y[-1])
            end = solve_fixed(problem, state.y + t * (y - state.y), problem.size - 1, bound)
            if end is None:
                return points, monitors, EndPoint("newton failed", *problem.unpack(state.y)[2:],
                                                  f"no point at the k bound {bound:g}"), events
            points.append(end)
            monitors.append(problem.monitor(end, params))
            return points, monitors, EndPoint("k range", float(end[-2]), float(end[-1])), events
        try:
            mon = problem.monitor(y, params)
        except CalculationFailed as exc:
            return points, monitors, EndPoint("model failed", *problem.unpack(state.y)[2:], str(exc)), events
        # a second eigenvalue crossing zero: the curve's kind changes there
        if np.sign(mon.second) != np.sign(state.monitor.second) and \
                max(abs(mon.second), abs(state.monitor.second)) > EIGEN_TOL * problem.scale:
            try:
                at = _locate(problem, state, weight, ctl, problem.second_value, taken)
            except BoundaryError:
                at = y  # the corrector fails inside the step (a kink): the accepted end of the step
            here = problem.monitor(at, params)
            other = "complex pair" if mon.second_imag > 1e-9 * problem.scale else (
                "fold" if mon.second_even else "pitchfork")
            points.append(at)
            monitors.append(here)
            detail = (f"second eigenvalue {start_second:.3g} at the start"
                      f" -> 0 here (mode {'even' if mon.second_even else 'odd'} under the state's symmetry)")
            return points, monitors, EndPoint(f"{problem.kind} meets {other}", float(at[-2]), float(at[-1]),
                                              detail, problem.unpack(at)[0], here.second_mode), events
        if problem.kind == "fold" and np.sign(mon.quadratic) != np.sign(state.monitor.quadratic):
            at = _locate(problem, state, weight, ctl, problem.quadratic, taken)
            points.append(at)
            monitors.append(problem.monitor(at, params))
            return points, monitors, EndPoint("cusp", float(at[-2]), float(at[-1]),
                                              "the fold's quadratic coefficient vanishes"), events
        if problem.kind == "contact" and np.sign(mon.other) != np.sign(state.monitor.other):
            # the other side's stability changes: the event turns from a change of structure into a fold
            # (the path jumps) or back; the curve itself goes on
            try:
                at = _locate(problem, state, weight, ctl, lambda z: problem.other_value(z) / problem.scale, taken)
            except (BoundaryError, ValueError):
                at = y
            name = "becomes a fold" if mon.other < 0 else "becomes a transition"
            events.append(EndPoint(f"contact {name}", float(at[-2]), float(at[-1]),
                                   f"J's lowest eigenvalue across the event {state.monitor.other:.3g} -> "
                                   f"{mon.other:.3g}"))
        if mon.contacts != state.monitor.contacts:
            before = state.monitor.contacts
            try:
                at = _locate(problem, state, weight, ctl, lambda z: problem.contacts(z) == before, taken)
            except BoundaryError:
                at = y
            events.append(EndPoint("contact switch", float(at[-2]), float(at[-1]),
                                   _contact_change(before, problem.contacts(at))[2]))
        _, gy = problem.linearise(y)
        tangent = unit_tangent(gy, state.tangent, weight)
        crawl = state.crawl + 1 if taken < ctl.ds_crawl else 0
        state = ArcState(y, tangent, ctl.succeeded(info), mon, 0, state.failures, crawl)
        points.append(y)
        monitors.append(mon)
        if crawl > ctl.max_crawl:
            jump, end = _stalled(problem, state, weight, f"{crawl} steps shorter than {ctl.ds_crawl:g}")
            if end is not None:
                return points, monitors, end, events
            y, taken = jump
            _, gy = problem.linearise(y)
            state = ArcState(y, unit_tangent(gy, state.tangent, weight), replace(ctl, ds=taken), problem.monitor(y, params),
                             0, state.failures)
            events.append(EndPoint("contact switch", float(y[-2]), float(y[-1]),
                                   "jumped across: " + _contact_change(monitors[-1].contacts, state.monitor.contacts)[2]))
            points.append(y)
            monitors.append(state.monitor)
    x = problem.unpack(state.y)
    return points, monitors, EndPoint("max points", x[2], x[3]), events


def _start_arguments(k, length, k_range, max_points):
    """The checked start of a curve: ``(k, length (D), (k_lo, k_hi))``, before any work."""
    k = check_number("k (trap ratio of the start)", k, low=0.0)
    length = check_number("length (L of the start, D)", length, low=0.0, low_open=True)
    k_lo = check_number("k_range[0] (trap ratio)", k_range[0], low=0.0)
    k_hi = check_number("k_range[1] (trap ratio)", k_range[1], low=k_lo, low_open=True)
    if not k_lo <= k <= k_hi:
        raise ValueError(f"k of the start must lie in k_range [{k_lo:g}, {k_hi:g}], got {k:g}")
    check_int("max_points", max_points, low=2)
    return k, length, (k_lo, k_hi)


def continue_boundary(atoms, positions, mode, length, k, k_range, control=None, max_points=2000, params=None,
                      before="", after=""):
    """Trace the fold or pitchfork through a state in both directions of k, within ``k_range``.

    Parameters
    ----------
    atoms : ase.Atoms
        The system (:func:`ase_bubbles.system.make_system`); its positions, L and k are overwritten.
    positions, mode : array (N, 3)
        A state at (or within the corrector's reach of) the bifurcation and its critical mode.
    length, k : float
        Its L (D) and trap ratio; k is held fixed while the start is solved.
    k_range : (float, float)
        The curve stops at these trap ratios (k_min < k_max, k_min ≤ k ≤ k_max).

    Returns
    -------
    BoundaryCurve

    Raises
    ------
    BoundaryError
        If the augmented system at the start has no solution near the given state.
    """
    system, y0, k_range = _boundary_start(atoms, positions, mode, length, k, k_range, max_points)
    return _both_ways(system, y0, float(y0[-1]), k_range, control, max_points, params, before, after)


def _boundary_start(atoms, positions, mode, length, k, k_range, max_points):
    """The solved start of :func:`continue_boundary`: ``(AugmentedSystem, y0, (k_lo, k_hi))``."""
    k, length, (k_lo, k_hi) = _start_arguments(k, length, k_range, max_points)
    system = AugmentedSystem(atoms, positions, mode, length, k)
    x = system.group.positions(positions, length, system.axis)
    y0 = solve_fixed(system, system.pack(x, mode, length, k), system.size - 1, k)
    if y0 is None:
        raise BoundaryError(f"the {system.kind} near L = {length:.9g} D, k = {k:g} did not converge "
                            "(augmented system at fixed k)")
    return system, y0, (k_lo, k_hi)


def _traced(curves, system, y0):
    """The curve of ``curves`` that a solved start ``y0`` of ``system`` already lies on — the same kind,
    contact pair and broken symmetry, passing within :data:`SAME_CURVE` (D) of it at its k — or None:
    the start is not traced again (a boundary that several columns' events share)."""
    length, k = float(y0[-2]), float(y0[-1])
    for curve in curves:
        if curve.kind != system.kind or curve.pair != system.pair or tuple(curve.broken) != tuple(system.broken):
            continue
        if not curve.ks.min() <= k <= curve.ks.max() or not _near(curve, k, length):
            continue
        try:
            found = curve.at(k)
        except BoundaryError:
            continue
        if not (found.size and np.abs(found - length).min() <= SAME_CURVE):
            continue
        if curve.modes is not None:  # and the same critical mode (two modes are critical where curves cross)
            nearest = int(np.argmin(np.abs(curve.ks - k) + np.abs(curve.lengths - length)))
            mode = system.unpack(y0)[1].ravel()
            if abs(curve.modes[nearest].ravel() @ mode) < SAME_MODE * np.linalg.norm(mode):
                continue
        return curve
    return None


#: A start lies on a fold or pitchfork curve only if its critical mode overlaps the curve's at the nearest
#: point by more than this (the two critical modes where two curves cross are orthogonal).
SAME_MODE = 0.7


def _contact_control(control=None):
    """The step control of a contact-event curve: ``control``, default :data:`CONTACT_ITERATIONS` per point."""
    return StepControl(target_iterations=CONTACT_ITERATIONS, max_iterations=16) if control is None else control


def _both_ways(system, y0, k, k_range, control, max_points, params, before, after):
    """The :class:`BoundaryCurve` of ``system`` through its solved point ``y0`` (at trap ratio k): both
    directions of k traced to their ends, the points in order of arclength."""
    halves = []
    for direction in (-1, 1):
        if (direction < 0 and k <= k_range[0]) or (direction > 0 and k >= k_range[1]):
            x0 = system.unpack(y0)
            halves.append(([y0], [system.monitor(y0, params)], EndPoint("k range", x0[2], x0[3]), []))
            continue
        halves.append(trace(system, y0, direction, k_range, control, max_points, params))
    (down, mdown, end_down, ev_down), (up, mup, end_up, ev_up) = halves
    ys = np.array(down[::-1] + up[1:])
    monitors = mdown[::-1] + mup[1:]
    unpacked = [system.unpack(y) for y in ys]
    states = np.array([u[0] for u in unpacked])
    modes = None if system.kind == "contact" else np.array([u[1] / np.linalg.norm(u[1]) for u in unpacked])
    return BoundaryCurve(system.kind, ys[:, -2].copy(), ys[:, -1].copy(), states, modes,
                         np.array([m.second for m in monitors]), [m.label for m in monitors], [end_down, end_up],
                         ev_down[::-1] + ev_up, before, after, system.broken, (float(y0[-2]), float(y0[-1])),
                         system, ys, pair=system.pair)


#: Newton iterations aimed at per point on a contact-event curve: a corrector whose iterates cross the
#: contact's log layer (where the stiffness changes) converges only linearly there.
CONTACT_ITERATIONS = 6
#: A contact-event curve starts only from a state whose nearest contact event lies within this free gap (D).
CONTACT_REACH = 1e-3


def nearest_contact(atoms, positions, length):
    """The candidate contact (m, i) with the smallest |φ| (:func:`contact_function`, D) at the state
    ``positions`` (D) at cap separation ``length`` (D): ``(pair, φ)``."""
    set_cap_separation(atoms, length)
    atoms.positions = positions
    atoms.get_forces()
    pairs = candidate_pairs(atoms)
    phi = np.array([contact_function(atoms, p) for p in pairs])
    best = int(np.nanargmin(np.abs(phi)))
    return (int(pairs[best, 0]), int(pairs[best, 1])), float(phi[best])


def continue_contact_event(atoms, positions, length, k, k_range, pair=None, control=None, max_points=2000,
                           params=None, before="", after=""):
    """Trace the states where a contact opens or closes (F = 0, φ_c = 0: :class:`ContactEventSystem`)
    through a state near such an event, in both directions of k within ``k_range``.

    Parameters
    ----------
    atoms : ase.Atoms
        The system (:func:`ase_bubbles.system.make_system`); its positions, L and k are overwritten.
    positions : array (N, 3)
        An equilibrium at (or near) the event (D).
    length, k : float
        Its L (D) and trap ratio; k is held fixed while the start is solved.
    k_range : (float, float)
        The curve stops at these trap ratios.
    pair : (int, int), optional
        The contact (m, i) (i < 0: a cap); default the candidate with the smallest free gap |φ|,
        which must lie within :data:`CONTACT_REACH` D.

    Returns
    -------
    BoundaryCurve
        Of kind 'contact', ``pair`` the contact.

    Raises
    ------
    BoundaryError
        If no contact event lies within reach or the start does not converge.
    """
    system, y0, k_range = _contact_start(atoms, positions, length, k, k_range, pair, max_points)
    return _both_ways(system, y0, float(y0[-1]), k_range, _contact_control(control), max_points, params, before,
                      after)


def _contact_start(atoms, positions, length, k, k_range, pair, max_points):
    """The solved start of :func:`continue_contact_event`: ``(ContactEventSystem, y0, (k_lo, k_hi))``."""
    k, length, (k_lo, k_hi) = _start_arguments(k, length, k_range, max_points)
    positions = np.asarray(positions, dtype=float)
    if pair is None:
        pair, phi = nearest_contact(atoms, positions, length)
        if not abs(phi) <= CONTACT_REACH:
            raise BoundaryError(f"no contact event within {CONTACT_REACH:g} D of the state at L = {length:.9g} D, "
                                f"k = {k:g} (nearest: {pair}, free gap {phi:.3g} D)")
    system = ContactEventSystem(atoms, positions, pair, length, k)
    x = system.group.positions(positions, length, system.axis)
    y0 = None
    for side in (1, -1):  # the stable side: where J's lowest eigenvalue is the larger
        system.stable_side, system._cache = side, {}
        y0 = solve_fixed(system, system.pack(x, None, length, k) if y0 is None else y0, system.size - 1, k)
        if y0 is None:
            raise BoundaryError(f"the contact event of {tuple(pair)} near L = {length:.9g} D, k = {k:g} did not "
                                "converge (F = 0, φ = 0 at fixed k)")
        if system.side_value(y0, 1) >= system.side_value(y0, -1):
            system.stable_side, system._cache = 1, {}
            break
    return system, y0, (k_lo, k_hi)


# --------------------------------------------------------------------------------------------------
# Drivers: the boundaries of a diagram, storage, export.
# --------------------------------------------------------------------------------------------------

#: A column's bifurcation lies on a curve already traced if the curve passes within this (D) of it.
SAME_CURVE = 1e-5
#: A column's fold or transition lies on a contact-event curve if the curve passes within this (D) of it:
#: the column's bracket (:data:`~ase_bubbles.protocol.diagram` transition tolerance 0.002 D) — the fold of a
#: contact lies inside the contact's log layer beyond the event, below any bracket.
CONTACT_MATCH = 2e-3
#: At most this many curves per diagram (restarts at codimension-2 points included).
MAX_CURVES = 256


def _system_of(attrs, k, length):
    from ..system import make_system

    params = {key[len("param_"):]: value for key, value in attrs.items() if key.startswith("param_")}
    return make_system(str(attrs["model"]), int(attrs["n"]), k, length=length, seed=int(attrs.get("seed", 0)),
                       **params)


def column_start(atoms, column, index, tol=1e-6):
    """The state at bifurcation ``index`` of a diagram ``column``: ``(Bifurcation, located L)``.

    A column stores the recorded steps and the bifurcations' brackets and modes, not the states at
    the brackets: the bracket is located again between the two recorded steps around it
    (:func:`ase_bubbles.protocol.bifurcations.locate_bifurcations`, to ``tol`` D), and the event
    nearest the stored length is returned.  :class:`BoundaryError` if it is not found again within
    :data:`SAME_CURVE` of the stored length.
    """
    from .bifurcations import locate_bifurcations

    data = column.data
    lengths, positions = np.asarray(data["length"], dtype=float), np.asarray(data["positions"], dtype=float)
    upper, lower = (float(v) for v in data["bifurcation_bracket"][index])
    stored = float(data["bifurcation_length"][index])
    s = next((i for i in range(1, len(lengths)) if lengths[i - 1] >= upper - 1e-12 and lengths[i] <= lower + 1e-12),
             None)
    if s is None:
        raise BoundaryError(f"column k = {column.k:g}: no recorded steps around the bifurcation at L = {stored:.9g} D")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        events = locate_bifurcations(atoms, lengths[s - 1:s + 1], positions[s - 1:s + 1], tol=tol)
    near = [e for e in events if abs(e.length - stored) <= SAME_CURVE]
    if not near:
        raise BoundaryError(f"column k = {column.k:g}: the bifurcation at L = {stored:.9g} D was not located again "
                            f"between the recorded steps {lengths[s - 1]:.6g} and {lengths[s]:.6g} D")
    return min(near, key=lambda e: abs(e.length - stored))


def transition_start(atoms, column, index):
    """The state on the near side of transition ``index`` of a diagram ``column`` and the contact that
    switches there: ``(positions (N, 3), L (D), pair)``, or None if the transition is no contact event
    of one branch (the branch is lost inside the bracket: a fold's jump; or no single contact changes).

    The recorded step above the transition (then the one below) is continued along its branch
    (:func:`ase_bubbles.protocol.bifurcations.branch_corrector`) to both ends of the transition's
    bracket, and their contact sets compared.
    """
    from .bifurcations import DEFAULT_MAX_CORRECTION, _Branch, _Lost, branch_corrector
    from .transitions import calculator_contacts

    data = column.data
    lengths, positions = np.asarray(data["length"], dtype=float), np.asarray(data["positions"], dtype=float)
    upper, lower = (float(v) for v in data["transition_bracket"][index])
    s = next((i for i in range(1, len(lengths)) if lengths[i - 1] >= upper - 1e-12 and lengths[i] <= lower + 1e-12),
             None)
    if s is None:
        return None
    correct = branch_corrector(atoms, 1e-8, max_correction=2 * DEFAULT_MAX_CORRECTION)
    # the branch of the step above (a contact event on the path's branch), else of the step below (one on
    # the branch the path landed on, e.g. a contact that forms on a buckled branch just after its pitchfork)
    for near, ends in ((s - 1, (upper, lower)), (s, (lower, upper))):
        branch = _Branch(atoms, correct, lengths[near], positions[near], np.sign(ends[1] - ends[0]),
                         DEFAULT_MAX_CORRECTION)
        sets = []
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                for length in ends:
                    branch.eigenvalue(length)
                    atoms.positions = branch.states[length]
                    set_cap_separation(atoms, length)
                    atoms.get_forces()
                    pairs = calculator_contacts(atoms)
                    sets.append(set() if pairs is None else
                                set(map(tuple, np.asarray(pairs, dtype=int).reshape(-1, 2))))
        except (_Lost, CalculationFailed):
            continue
        changed = sorted(sets[0] ^ sets[1])
        if changed:
            return branch.states[ends[0]], ends[0], tuple(int(v) for v in changed[0])
    return None


def boundary_curves(source, k_range=None, kinds=KINDS, control=None, max_points=2000, restart=True,
                    transitions=True):
    """Every fold and pitchfork of a diagram as a curve in (L, k).

    Each column's bifurcations of ``kinds`` are taken in order of k; one that lies on a curve
    already traced (the curve, solved at the column's k, within :data:`SAME_CURVE` D of it) is
    only recorded as a match, any other starts a new curve (:func:`continue_boundary`, both
    directions of k) — unless its start, solved at the column's k, lies on a curve already traced
    (the same kind, contact pair, broken symmetry and critical mode: a contact event that several
    columns' folds, pitchforks or transitions share), which is then only recorded as a match.  With ``restart``, a curve that ends where a second eigenvalue reaches zero
    (a fold meeting a pitchfork, two pitchforks) starts a curve of the new critical mode there.

    Parameters
    ----------
    source : Diagram or str
        A diagram (:func:`ase_bubbles.protocol.diagram.read_diagram`) or its HDF5 file, computed
        with bifurcations (``bifurcation_tol``).
    k_range : (float, float), optional
        Trap ratios where the curves stop (default: the diagram's first and last column).
    kinds : tuple of str
        Of 'pitchfork', 'fold'.
    control : StepControl, optional
        Step control of the continuation.
    transitions : bool
        Also start a contact-event curve from each column's transition that no curve passes
        through to :data:`CONTACT_MATCH` and that is a contact event of one branch
        (:func:`transition_start`).

    Returns
    -------
    list of BoundaryCurve
        Each with ``matches``: the (k, located L, curve L) of the columns' bifurcations and
        transitions it passes through (:func:`column_check` checks every column).
    """
    from .diagram import Diagram, read_diagram

    diagram = source if isinstance(source, Diagram) else read_diagram(source)
    attrs = diagram.attrs
    kinds = tuple(kinds)
    bad = [kind for kind in kinds if kind not in KINDS]
    if bad:
        raise ValueError(f"kinds must be among {KINDS}, got {bad}")
    if attrs.get("sweep_bifurcation_tol") is None:
        raise ValueError("boundary_curves: the diagram has no bifurcations (compute it with bifurcation_tol, "
                         "`ase-bubbles diagram --bifurcations`)")
    if not diagram.columns:
        raise ValueError("boundary_curves: the diagram has no finished column")
    ks = diagram.ks
    if k_range is None:
        k_range = (float(ks.min()), float(ks.max()))
    k_lo = check_number("k_range[0] (trap ratio)", k_range[0], low=0.0)
    k_hi = check_number("k_range[1] (trap ratio)", k_range[1], low=k_lo, low_open=True)
    curves = []
    for column in diagram.columns:
        if not k_lo <= column.k <= k_hi:
            continue
        data = column.data
        for index, kind in enumerate(np.asarray(data.get("bifurcation_kind", []), dtype=str)):
            if kind not in kinds:
                continue
            stored = float(data["bifurcation_length"][index])
            if _match(curves, kind, column.k, stored) or (
                    kind == "fold" and _match(curves, "contact", column.k, stored, CONTACT_MATCH)):
                continue
            if len(curves) >= MAX_CURVES:
                warnings.warn(f"boundary_curves: more than {MAX_CURVES} curves; the rest not traced", RuntimeWarning,
                              stacklevel=2)
                return curves
            atoms = _system_of(attrs, column.k, stored)
            sides = dict(before=str(data["bifurcation_from"][index]), after=str(data["bifurcation_to"][index]))
            try:
                event = column_start(atoms, column, index)
                curve = _start(curves, atoms, event, column.k, (k_lo, k_hi), control, max_points, sides)
            except (BoundaryError, CalculationFailed, ValueError) as exc:
                warnings.warn(f"boundary from the {kind} at L = {stored:.9g} D, k = {column.k:g} not traced: {exc}",
                              RuntimeWarning, stacklevel=2)
                continue
            if any(c is curve for c in curves):  # the event's start lies on a curve already traced
                _match([curve], curve.kind, column.k, stored, CONTACT_MATCH if curve.kind == "contact" else SAME_CURVE)
                continue
            curve.matches = []
            curves.append(curve)
            if _match(curves, curve.kind, column.k, stored, CONTACT_MATCH if curve.kind == "contact" else SAME_CURVE):
                pass
            elif not _match(curves, kind, column.k, stored):
                warnings.warn(f"the {kind} curve started at L = {stored:.9g} D, k = {column.k:g} does not pass "
                              f"through it to {SAME_CURVE:g} D", RuntimeWarning, stacklevel=2)
            if restart:
                _restart(curves, atoms, (k_lo, k_hi), control, max_points)
        if transitions:
            _transition_curves(curves, attrs, column, (k_lo, k_hi), max_points, restart, control)
    return curves


def _transition_curves(curves, attrs, column, k_range, max_points, restart, control):
    """Contact-event curves from the transitions of ``column`` that no curve passes through."""
    data = column.data
    for index, stored in enumerate(np.asarray(data.get("transition_length", []), dtype=float)):
        if any(_match(curves, kind, column.k, stored, CONTACT_MATCH) for kind in ("contact",) + KINDS):
            continue
        if len(curves) >= MAX_CURVES:
            return
        atoms = _system_of(attrs, column.k, stored)
        start = transition_start(atoms, column, index)
        if start is None:
            continue
        sides = dict(before=str(data["transition_from"][index]), after=str(data["transition_to"][index]))
        try:
            system, y0, _ = _contact_start(atoms, start[0], start[1], column.k, k_range, start[2], max_points)
            known = _traced(curves, system, y0)
            if known is not None:  # the transition's contact event lies on a curve already traced
                _match([known], "contact", column.k, stored, CONTACT_MATCH)
                continue
            curve = _both_ways(system, y0, column.k, k_range, _contact_control(), max_points, None, **sides)
        except (BoundaryError, CalculationFailed, ValueError) as exc:
            warnings.warn(f"contact event from the transition at L = {stored:.9g} D, k = {column.k:g} not traced: "
                          f"{exc}", RuntimeWarning, stacklevel=3)
            continue
        curve.matches = []
        curves.append(curve)
        _match(curves, "contact", column.k, stored, CONTACT_MATCH)
        if restart:
            _restart(curves, atoms, k_range, control, max_points)


def column_check(curves, source, k_range=None):
    """The "every sampled column" check: for each column's fold, pitchfork and transition in the curves'
    k range, the nearest curve point at that k.

    Returns a list of ``(k, what, L located (D), kind of the nearest curve, |L_curve − L| (D))``,
    ``what`` 'fold', 'pitchfork' or 'transition', the distance ``inf`` where no curve spans that k.
    A column's fold or pitchfork should lie on a curve of its kind to its bracket (1e-6 D) or, a fold
    where a contact opens or closes, on a contact-event curve to :data:`CONTACT_MATCH`; a transition
    on some curve to :data:`CONTACT_MATCH` if it is a contact event or a fold's jump.
    """
    from .diagram import Diagram, read_diagram

    diagram = source if isinstance(source, Diagram) else read_diagram(source)
    if k_range is None:
        k_range = (float(diagram.ks.min()), float(diagram.ks.max()))
    rows = []
    for column in diagram.columns:
        if not k_range[0] <= column.k <= k_range[1]:
            continue
        data = column.data
        events = [(str(kind), float(L)) for kind, L in zip(data.get("bifurcation_kind", []),
                                                            data.get("bifurcation_length", []))
                  if str(kind) in KINDS]
        events += [("transition", float(L)) for L in data.get("transition_length", [])]
        for what, length in events:
            best = (None, np.inf)
            for curve in curves:
                if not curve.ks.min() <= column.k <= curve.ks.max() or not _near(curve, column.k, length):
                    continue
                try:
                    found = curve.at(column.k)
                except BoundaryError:
                    continue
                if found.size and np.abs(found - length).min() < best[1]:
                    best = (curve.kind, float(np.abs(found - length).min()))
            rows.append((float(column.k), what, length) + best)
    return rows


def _start(curves, atoms, event, k, k_range, control, max_points, sides):
    """The curve through a column's located fold or pitchfork ``event``: the fold or pitchfork itself
    (:func:`continue_boundary`) if its augmented system has a solution there that passes through the
    event, else — a loss of stability where a contact opens or closes, at finite λ — the contact event
    (:func:`continue_contact_event`) if one lies within :data:`CONTACT_REACH` of the upper state.  A
    solved start that lies on one of ``curves`` (:func:`_traced`) returns that curve, not traced again."""
    try:
        system, y0, k_range = _boundary_start(atoms, event.upper, event.mode, event.bracket[0], k, k_range,
                                              max_points)
        known = _traced(curves, system, y0) if abs(float(y0[-2]) - event.length) <= SAME_CURVE else None
        if known is not None:
            return known
        curve = _both_ways(system, y0, k, k_range, control, max_points, None, **sides)
        found = curve.at(k)
        if found.size and np.abs(found - event.length).min() <= SAME_CURVE:
            return curve
        failure = BoundaryError(f"the {curve.kind} curve does not pass through the event")
    except BoundaryError as exc:
        failure = exc
    try:
        system, y0, k_range = _contact_start(atoms, event.upper, event.bracket[0], k, k_range, None, max_points)
    except BoundaryError as exc:
        raise BoundaryError(f"{failure}; and no contact event: {exc}") from exc
    return _traced(curves, system, y0) or _both_ways(system, y0, k, k_range, _contact_control(), max_points, None,
                                                     **sides)


def _match(curves, kind, k, length, tol=SAME_CURVE):
    """Record and return True if one of ``curves`` of ``kind`` passes through (k, length) to ``tol`` (D)."""
    for curve in curves:
        if curve.kind != kind or not curve.ks.min() <= k <= curve.ks.max():
            continue
        if not _near(curve, k, length):
            continue
        try:
            found = curve.at(k)
        except BoundaryError:
            continue
        if found.size and np.abs(found - length).min() <= tol:
            curve.matches.append((float(k), float(length), float(found[np.argmin(np.abs(found - length))])))
            return True
    return False


#: A point farther than this (D) from the chords of a curve's points is not tested exactly (curves are
#: traced with steps ≤ 0.05 in (L, k), whose chords lie within ~1e-3 D of the curve).
NEAR = 0.02


def _near(curve, k, length):
    """Is (k, length) within :data:`NEAR` of the polyline of the curve's points at this k?"""
    for i in range(len(curve.ks) - 1):
        a, b = curve.ks[i], curve.ks[i + 1]
        if a != b and min(a, b) <= k <= max(a, b):
            t = (k - a) / (b - a)
            if abs((1 - t) * curve.lengths[i] + t * curve.lengths[i + 1] - length) <= NEAR:
                return True
    return False


#: A fold or pitchfork that leaves a contact-event curve at a codimension-2 end is started this far
#: (in k) beyond it, off the contact's kink.
RESTART_STEP = 1e-3


def _restart(curves, atoms, k_range, control, max_points):
    """Start the curve of the new critical mode at each codimension-2 end not yet restarted."""
    queue = [curves[-1]]
    while queue and len(curves) < MAX_CURVES:
        curve = queue.pop()
        for end in curve.ends:
            if (end.mode is None and end.pair is None) or getattr(end, "restarted", False):
                continue
            end.restarted = True
            try:
                if end.pair is not None:  # a contact kink: the contact event from here
                    system, y0, _ = _contact_start(atoms, end.state, end.length, end.k, k_range, end.pair, max_points)
                    step = _contact_control()
                else:
                    k = end.k
                    if curve.kind == "contact":  # the fold leaves the contact line beyond the end: start it there
                        k = float(np.clip(k + RESTART_STEP * (1 if end is curve.ends[1] else -1), *k_range))
                    system, y0, _ = _boundary_start(atoms, end.state, end.mode, end.length, k, k_range, max_points)
                    step = control
                if _traced(curves, system, y0) is not None:
                    continue
                new = _both_ways(system, y0, float(y0[-1]), k_range, step, max_points, None, "", "")
            except (BoundaryError, CalculationFailed, ValueError) as exc:
                end.detail += f"; no curve restarted ({exc})"
                continue
            if any(c.kind == new.kind and _same(c, new) for c in curves):
                continue
            new.matches = []
            for other in new.ends:  # the end this curve starts from is the codimension-2 point: not restarted
                if abs(other.length - end.length) < SAME_CURVE and abs(other.k - end.k) < SAME_CURVE:
                    other.restarted = True
            curves.append(new)
            queue.append(new)


def _same(a, b):
    """Do curves a and b coincide (b's middle point lies on a)?"""
    i = len(b.ks) // 2
    k = float(b.ks[i])
    if not a.ks.min() <= k <= a.ks.max() or not _near(a, k, float(b.lengths[i])):
        return False
    try:
        found = a.at(k)
    except BoundaryError:
        return False
    return bool(found.size) and float(np.abs(found - b.lengths[i]).min()) <= SAME_CURVE


def boundary_arrays(curves):
    """HDF5-ready datasets of a list of curves (docs/files.md, ``boundary_*``): the points of all
    curves concatenated (``boundary_length`` D, ``boundary_k``, ``boundary_curve`` the curve index,
    ``boundary_second`` force/D, ``boundary_label``), one row per curve (``boundary_kind``,
    ``boundary_from``, ``boundary_to``, ``boundary_symmetry``, ``boundary_pair`` the contact 'm,i' of a
    contact event, ``boundary_start`` (L, k)), one per end
    point (``boundary_end_curve``, ``boundary_end_name``, ``boundary_end_length``, ``boundary_end_k``,
    ``boundary_end_detail``) and per contact switch (``boundary_switch_*``)."""
    def rows(items, index):
        return [(index, e) for e in items]
    ends = [x for i, c in enumerate(curves) for x in rows(c.ends, i)]
    switches = [x for i, c in enumerate(curves) for x in rows(c.events, i)]
    out = {
        "boundary_length": np.concatenate([c.lengths for c in curves]) if curves else np.zeros(0),
        "boundary_k": np.concatenate([c.ks for c in curves]) if curves else np.zeros(0),
        "boundary_curve": np.concatenate([np.full(len(c.ks), i) for i, c in enumerate(curves)]).astype(int)
        if curves else np.zeros(0, dtype=int),
        "boundary_second": np.concatenate([c.second for c in curves]) if curves else np.zeros(0),
        "boundary_label": np.array([lab for c in curves for lab in c.labels], dtype=object),
        "boundary_kind": np.array([c.kind for c in curves], dtype=object),
        "boundary_from": np.array([c.before for c in curves], dtype=object),
        "boundary_to": np.array([c.after for c in curves], dtype=object),
        "boundary_symmetry": np.array(["; ".join(c.broken) for c in curves], dtype=object),
        "boundary_pair": np.array(["" if c.pair is None else f"{c.pair[0]},{c.pair[1]}" for c in curves],
                                  dtype=object),
        "boundary_start": np.array([c.start for c in curves], dtype=float).reshape(-1, 2),
    }
    for prefix, items in (("boundary_end_", ends), ("boundary_switch_", switches)):
        out.update({
            prefix + "curve": np.array([i for i, _ in items], dtype=int),
            prefix + "name": np.array([e.name for _, e in items], dtype=object),
            prefix + "length": np.array([e.length for _, e in items], dtype=float),
            prefix + "k": np.array([e.k for _, e in items], dtype=float),
            prefix + "detail": np.array([e.detail for _, e in items], dtype=object),
        })
    return out


def write_boundaries(path, curves):
    """Store the curves in the diagram file ``path`` as its ``boundaries`` group (replaced if present),
    written atomically with the rest of the file (:func:`ase_bubbles.storage.hdf5_output`)."""
    import h5py

    from ..storage import hdf5_output, output_lock, write_group

    # rewrite the whole file: copy every object but an old boundaries group, then add the new one
    with output_lock(path), h5py.File(path, "r") as src, hdf5_output(path) as dst:
        model = str(src.attrs["model"])
        for key, value in src.attrs.items():
            dst.attrs[key] = value
        for name in src:
            if name != "boundaries":
                src.copy(name, dst)
        group = dst.create_group("boundaries")
        write_group(group, boundary_arrays(curves), {"count": len(curves)}, model=model)


def read_boundaries(path):
    """The ``boundary_*`` datasets of a diagram file (empty dict if it has none)."""
    import h5py

    from ..storage import read_group

    with h5py.File(path, "r") as h5:
        if "boundaries" not in h5:
            return {}
        return read_group(h5["boundaries"])[0]


def write_csv(path, data):
    """The points of ``boundary_arrays`` (or :func:`read_boundaries`) as a CSV table: curve, kind, L (D),
    k, second eigenvalue (force/D), label, from, to; written atomically, the file locked meanwhile."""
    import csv

    from ..storage import atomic_write, output_lock

    with output_lock(path), atomic_write(path) as tmp, open(tmp, "w", newline="") as handle:
        out = csv.writer(handle)
        out.writerow(["curve", "kind", "L_D", "k", "second_eigenvalue", "label", "from", "to"])
        for i, L, k, s, lab in zip(data["boundary_curve"], data["boundary_length"], data["boundary_k"],
                                   data["boundary_second"], data["boundary_label"]):
            out.writerow([int(i), data["boundary_kind"][i], repr(float(L)), repr(float(k)), repr(float(s)), lab,
                          data["boundary_from"][i], data["boundary_to"][i]])
