"""An ASE optimiser that uses the force Jacobian: Newton steps globalised by pseudo-transient continuation.

The force Jacobian J = −∂F/∂x (:func:`ase_bubbles.protocol.stability.hessian`) is cheap
here: analytic for soft spheres and for Morse–Witten contact forces (implicit
differentiation of the contact solve, about one force call), forward
differences (3N force calls) otherwise; the sweep computes it anyway for its
stability test.  With it, each step is one implicit-Euler step of the
relaxation dynamics ẋ = F(x) with a pseudo-time step τ,

    (J + I/τ) Δx = F(x),

(pseudo-transient continuation: Kelley & Keyes, SIAM J. Numer. Anal. 35, 508
(1998)).  τ grows as the forces fall (switched evolution relaxation,
τ ← τ |F_old| / |F_new|), so the first steps follow the relaxation flow and the
last ones are Newton steps, which converge quadratically: a relaxation that
takes FIRE a hundred steps takes a few here.  Where J has unstable modes
(eigenvalue with negative real part, −λ) 1/τ is kept above 2λ: along such a
mode the step then grows the deviation as the flow does, instead of jumping
to the saddle as plain Newton would.  λ is that of the displacements the run can
make: with a ``symmetry`` imposed, J is reduced to the symmetric ones (an unstable
mode that breaks the symmetry, the projection removes anyway, sets no shift).

J is kept from step to step (the chord method: one force call per step) while
it predicts the forces after a step, F − J Δx, to within ``model_tol`` |F|, and
while it has no unstable mode; recomputed otherwise (an unstable J's shift 2λ damps
every step it serves, so it must be the current state's, not that of a transient
iterate long left behind).  Newton's method can cycle where the forces are not
smooth (contacts forming and breaking between iterates); a run whose largest
force has not halved in ``patience`` steps stops unconverged (``stalled``), so
that the caller can hand the state to another optimiser (the sweep's fallback, BFGS).
Long columns: beyond :data:`ase_bubbles.protocol.stability.DENSE_MAX` coordinates an
analytic J is sparse (:class:`ase_bubbles.kernels.jacobian.SparseJacobian`) and
each solve is one sparse LU (SuperLU) of the bordered matrix of J + I/τ, with the
rotation about the axis held by a penalty instead of the projection (its zero
mode would make the solve singular): a step costs O(N).
Units: lengths in D, forces in the model's unit, τ in D per force unit.
"""

import numpy as np
from ase.optimize.optimize import DEFAULT_MAX_STEPS, Optimizer

from ..kernels import dense
from ..kernels.jacobian import SparseJacobian
from .stability import (free_basis, free_coordinates, hessian, reduced_jacobian, rotation_penalty, sparse_lowest_mode,
                        stability_jacobian, total_probe)


class PseudoTransient(Optimizer):
    """Newton–Raphson on the forces with the force Jacobian and pseudo-transient continuation.

    Parameters
    ----------
    atoms : ase.Atoms
        With a calculator; constraints (the trap, fixed bubbles) act through
        ``atoms.get_forces`` as for any ASE optimiser.
    maxstep : float
        Largest displacement of any bubble per step (D).
    tau : float
        First pseudo-time step (D per force unit); 1/τ should be small against
        the stiff modes and comparable to the soft ones.
    tau_max : float
        Largest pseudo-time step (D per force unit); 1/τ_max regularises the
        solve along exact zero modes other than the rotation about the axis.
    model_tol : float
        The Jacobian is recomputed after a step whose forces differ from its
        linear prediction by more than ``model_tol`` times the forces before
        the step (0 < model_tol < 1).
    jacobian : ndarray or SparseJacobian (3N, 3N), optional
        A Jacobian to start from (force per D), e.g. the previous step's of a
        sweep; computed at the first step if not given
        (:func:`ase_bubbles.protocol.stability.stability_jacobian`: dense for small systems,
        sparse for long columns with an analytic Jacobian).
    fd_step : float
        Forward-difference step of the Jacobian (D).
    patience : int
        Steps allowed without halving the largest force before the run stops
        unconverged.
    symmetry : callable, optional
        ``symmetry(positions)`` → the symmetric state nearest ``positions`` (N, 3) (D): applied after
        every step, so that a relaxation started in a symmetric state stays in it
        (:meth:`ase_bubbles.protocol.symmetry.Group.positions`); dense Jacobians are reduced to
        the symmetric displacements (:func:`symmetric_basis`).
    probe : bool
        :meth:`run` evaluates the forces after each step by the calculator's fast path
        (:func:`ase_bubbles.protocol.stability.total_probe`: no ASE state check, ``Atoms`` copy or
        results per step) when nothing observes the steps (no ``attach``, no trajectory);
        the final state gets an ordinary call.  The sweep's relaxations use it.
    **kwargs :
        ``logfile``, ``trajectory``, ... of :class:`ase.optimize.optimize.Optimizer`.
    """

    defaults = {**Optimizer.defaults, "maxstep": 0.05}

    def __init__(self, atoms, maxstep=None, tau=1e4, tau_max=1e9, model_tol=0.5, jacobian=None,
                 fd_step=1e-5, patience=30, probe=False, symmetry=None, **kwargs):
        for name, value in (("tau (D per force unit)", tau), ("tau_max (D per force unit)", tau_max),
                            ("fd_step (D)", fd_step)):
            if not value > 0:
                raise ValueError(f"{name} must be > 0, got {value!r}")
        if int(patience) != patience or patience < 1:
            raise ValueError(f"patience must be an integer >= 1, got {patience!r}")
        if not 0 < model_tol < 1:
            raise ValueError(f"model_tol must lie in (0, 1), got {model_tol!r}")
        super().__init__(atoms, **kwargs)
        self._silent = "logfile" in kwargs and kwargs["logfile"] is None  # ASE then writes to os.devnull
        self.maxstep = self.defaults["maxstep"] if maxstep is None else float(maxstep)
        if not self.maxstep > 0:
            raise ValueError(f"maxstep (D) must be > 0, got {maxstep!r}")
        self.tau, self.tau_max, self.model_tol, self.fd_step = float(tau), float(tau_max), model_tol, fd_step
        n3 = 3 * len(atoms)
        shape = getattr(jacobian, "shape", np.shape(jacobian))
        if jacobian is not None and shape != (n3, n3):
            raise ValueError(f"jacobian must have shape ({n3}, {n3}), got {shape}")
        if jacobian is not None and not isinstance(jacobian, SparseJacobian):
            jacobian = np.asarray(jacobian, dtype=float)
        self.jacobian = jacobian
        self.jacobian_evaluations = 0
        self.patience = int(patience)
        self.probe = bool(probe)
        self.symmetry = symmetry
        self.last_finite = None
        self.stalled = False
        self._halving = Halving(self.patience)
        self._reduced = self._factor = self._last = self._projection = None

    def initialize(self):
        self._reduced = self._factor = self._last = None

    def _reduce(self):
        """J on the free coordinates (:func:`ase_bubbles.protocol.stability.free_basis`) and its lowest real part
        (0 where none is negative, :func:`_lowest_for_shift`)."""
        if isinstance(self.jacobian, SparseJacobian):
            free, rotation = free_coordinates(self.atoms, self.jacobian)
            if self.jacobian.lowest is None:
                sparse_lowest_mode(self.atoms, self.jacobian)
            self._reduced = (free, rotation, float(self.jacobian.lowest))
        else:
            basis, reduced = reduced_jacobian(self.atoms, self.jacobian)
            if self.symmetry is not None:  # the symmetric displacements only: the iterates stay symmetric
                if self._projection is None:
                    self._projection = projection_matrix(self.symmetry, self.atoms.positions)
                basis = symmetric_basis(basis, self._projection)
                reduced = basis.T @ self.jacobian @ basis
            self._reduced = (basis, reduced, _lowest_for_shift(reduced))
        self._factor = None

    def _factorise(self):
        """LU of the reduced J + I/τ: a solver of the Newton step dx = (J + I/τ)⁻¹ F."""
        coordinates, reduced, lowest = self._reduced
        # along an unstable mode (Re λ < 0) keep 1/τ > 2|λ| so that the step follows the flow
        shift = max(1.0 / self.tau, -2.0 * lowest, 1.0 / self.tau_max)
        if isinstance(self.jacobian, SparseJacobian):
            free, rotation = coordinates, reduced
            n3 = self.jacobian.shape[0]
            jac = self.jacobian.restrict(free) if len(free) < n3 else self.jacobian
            vectors = None if rotation is None else rotation[:, None]
            solve = jac.shifted_solver(shift, vectors, rotation_penalty(jac) if rotation is not None else 1.0)

            def step(forces):
                dx = np.zeros(n3)
                dx[free] = solve(forces[free])
                return dx
        else:
            basis = coordinates
            lu = dense.lu_factor(reduced + shift * np.eye(len(reduced)))

            def step(forces):
                return basis @ dense.lu_solve(lu, basis.T @ forces)
        self._factor = (step, self.tau)

    def step(self, forces=None):
        forces = self.atoms.get_forces() if forces is None else forces
        dx = self._newton_step(forces)
        self.atoms.set_positions(self._moved(dx))
        # patience: ASE counts this step after the call returns; its forces are cached for ASE's own check
        self._patience(largest_force(self.atoms.get_forces()))

    def _moved(self, dx):
        """The positions after the step ``dx`` (3N,), made symmetric where a ``symmetry`` is imposed."""
        moved = self.atoms.get_positions() + dx.reshape(-1, 3)
        return moved if self.symmetry is None else self.symmetry(moved)

    def _newton_step(self, forces):
        """The displacement (3N,) of one step from the state with ``forces`` (N, 3): τ update, Jacobian
        refresh where its linear model fails, the shifted solve and the ``maxstep`` clip."""
        largest = largest_force(forces)
        if self._halving.best is None:
            self._halving.stalled(self.nsteps, largest)  # the run's first force: where patience starts
        if self._last is not None:
            previous, old_forces, dx = self._last
            self.tau = min(self.tau_max, self.tau * previous / max(largest, 1e-300))  # switched evolution relaxation
            miss = (old_forces - forces).ravel() - self.jacobian @ dx  # −ΔF against the model's J Δx
            if np.linalg.norm(miss) > self.model_tol * np.linalg.norm(old_forces):
                self.jacobian = None  # the model no longer describes the forces: recompute it
            elif self._reduced is not None and self._reduced[2] < 0:
                # an unstable J sets the shift (2|λ|) of every step it serves: it must be this state's
                self.jacobian = None
        if self.jacobian is None:
            self.jacobian = stability_jacobian(self.atoms, self.fd_step)
            if self.jacobian is None:  # a long column without an analytic Jacobian
                self.jacobian = hessian(self.atoms, self.fd_step, sparse=True)
            self.jacobian_evaluations += 1
            self._reduced = None
            if not self.atoms.calc.check_state(self.atoms):
                # the Jacobian calculated this state (Morse–Witten: and moved its warm start): take the forces
                # the ordinary run loop would see; otherwise the ones given are this state's already
                forces = self.atoms.get_forces()
        if self._reduced is None:
            self._reduce()
        if self._factor is None or self._factor[1] != self.tau:
            self._factorise()
        dx = self._factor[0](forces.ravel())
        longest = np.sqrt((dx.reshape(-1, 3) ** 2).sum(axis=1).max())
        if longest > self.maxstep:
            dx *= self.maxstep / longest
        self._last = (largest, forces.copy(), dx)
        return dx

    def _patience(self, new):
        """Stop unconverged (``stalled``) once the largest force, ``new`` after this step, has not
        halved in ``patience`` steps."""
        done = self.nsteps + 1
        if self._halving.stalled(done, new, getattr(self, "fmax", 0.0)):
            self.stalled = True
            self.max_steps = done  # ends the run loop after this step, unconverged

    def log(self, gradient=None):
        """ASE's log line; nothing with ``logfile=None`` (ASE's own ``log`` then evaluates the energy
        and the clock at every step and writes the line to ``os.devnull``)."""
        if not self._silent:
            super().log(gradient)

    def irun(self, fmax=0.05, steps=DEFAULT_MAX_STEPS):
        self._halving, self.stalled = Halving(self.patience), False  # patience counts within one run
        return super().irun(fmax=fmax, steps=steps)

    def run(self, fmax=0.05, steps=DEFAULT_MAX_STEPS):
        self._halving, self.stalled = Halving(self.patience), False
        if self.probe and not self.observers and self.trajectory is None:
            return self._probe_run(fmax, steps)
        return super().run(fmax=fmax, steps=steps)

    def _probe_run(self, fmax, steps):
        """ASE's run loop (convergence: every bubble's force below ``fmax``; at most ``steps`` steps) with
        the forces after each step from the calculator's fast path (:func:`~ase_bubbles.protocol.stability.total_probe`,
        the same forces to round-off) instead of an ordinary ASE call; used with ``probe=True`` when
        no observer or trajectory would see the steps (the first state too, where the calculator's probe needs
        no ordinary call first: ``probe_ready``).  The last state gets an ordinary call, so the
        calculator's results and ASE's cache hold it as after :meth:`run`.  A non-finite step raises
        ``ValueError`` (the last finite state is :attr:`last_finite`)."""
        self.fmax = fmax
        self.max_steps = self.nsteps + steps
        probe = total_probe(self.atoms)
        calc = self.atoms.calc
        if getattr(calc, "probe", None) is not None and calc.check_state(self.atoms):  # no results here yet
            forces = probe(self.atoms.positions)[1]
        else:
            forces = self.atoms.get_forces()
        self.last_finite = self.atoms.positions.copy()
        converged = largest_force(forces) < fmax
        while not converged and self.nsteps < self.max_steps:
            dx = self._newton_step(forces)
            self.atoms.set_positions(self._moved(dx))
            if not np.isfinite(self.atoms.positions).all():
                raise ValueError("PseudoTransient: a non-finite step")
            self.last_finite = self.atoms.positions.copy()
            forces = probe(self.atoms.positions)[1]
            largest = largest_force(forces)
            self._patience(largest)
            self.nsteps += 1
            converged = largest < fmax
        self.atoms.get_forces()
        return converged


def projection_matrix(symmetry, positions):
    """The linear part P (3N, 3N) of an affine symmetry projection ``symmetry`` (positions (N, 3) →
    the nearest symmetric state, D): the group's own projector where the callable carries one
    (``symmetry.projector()``, :meth:`ase_bubbles.protocol.symmetry.Group.projector`), else column by
    column at ``positions``: P v = s(x + v) − s(x)."""
    projector = getattr(symmetry, "projector", None)
    if projector is not None:
        return projector()
    x = np.asarray(positions, dtype=float)
    centre = symmetry(x)
    n3 = x.size
    matrix = np.empty((n3, n3))
    for column in range(n3):
        unit = np.zeros(n3)
        unit[column] = 1.0
        matrix[:, column] = (symmetry(x + unit.reshape(x.shape)) - centre).ravel()
    return matrix


def symmetric_basis(basis, projection):
    """Orthonormal basis of the displacements in span(``basis``) (3N, F) that ``projection`` (3N, 3N, a
    group average: an orthogonal projector that maps the span to itself) keeps: the eigenvectors of
    Bᵀ P B with eigenvalue 1.  ``basis`` itself where ``projection`` is None."""
    if projection is None:
        return basis
    projected = basis.T @ projection @ basis
    values, vectors = np.linalg.eigh(0.5 * (projected + projected.T))
    return basis @ vectors[:, values > 0.5]


class Halving:
    """Patience with an optimiser: stalled once the largest force has not halved in ``patience`` steps."""

    def __init__(self, patience):
        self.patience = int(patience)
        self.best = None  # (largest force, step) where the force last halved

    def stalled(self, step, largest, fmax=0.0):
        """Record the largest force (force unit) after optimiser step ``step``; True once it has not
        halved since ``patience`` steps ago and is still above ``fmax``."""
        if self.best is None or largest <= 0.5 * self.best[0]:
            self.best = (largest, step)
            return False
        return step - self.best[1] >= self.patience and largest > fmax


def _lowest_for_shift(matrix):
    """The lowest real part of the eigenvalues of ``matrix``, or 0.0 when a Cholesky factorisation of
    its symmetric part shows that it is not negative: Re λ ≥ λ_min((A + Aᵀ)/2) for every eigenvalue
    (the numerical range), and the shift of :meth:`PseudoTransient._factorise` only needs the
    negative part — a factorisation instead of a non-symmetric eigenvalue problem at every new J."""
    try:
        np.linalg.cholesky(0.5 * (matrix + matrix.T))
        return 0.0
    except np.linalg.LinAlgError:
        return float(np.linalg.eigvals(matrix).real.min())


def largest_force(forces):
    """Largest force (N, 3) on any bubble (force unit): ASE's fmax criterion."""
    return float(np.sqrt((forces ** 2).sum(axis=1).max()))


class TrustRegion(Optimizer):
    """Newton's method on the energy, globalised by a trust region: SciPy's ``trust-exact``.

    For systems whose forces are the gradient of their energy E (soft spheres; Morse–Witten
    with ``forces='gradient'``) with an analytic Hessian H = −∂F/∂x
    (:func:`ase_bubbles.protocol.stability.hessian`).  Each iteration minimises the model

        m(p) = E − F·p + ½ pᵀ H p   subject to   |p| ≤ Δ

    exactly (Moré & Sorensen; :func:`scipy.optimize.minimize`, ``method='trust-exact'``) and
    accepts the step where the energy falls by at least a fraction of what the model predicts;
    Δ grows after good steps and shrinks after bad ones.  Unlike a pseudo-time shift set by the
    softest or most unstable mode (:class:`PseudoTransient`), Δ is set by how far the quadratic
    model holds, which in near-hard states (contact stiffness k_b ≫ trap k: a spectrum spanning
    four to six decades) is the distance over which contacts stay put; a step that would close
    or open a contact the model does not see raises the energy and is refused instead of taken.
    Near the solution the Newton step lies inside Δ and the convergence is quadratic.

    The coordinates are those of :func:`~ase_bubbles.protocol.stability.free_basis` at the start
    (glued bubbles and the rotation about the axis left out) and, with ``symmetry`` given, only
    the symmetric ones: x = x₀ + B y with B (3N, F) orthonormal, so every iterate is symmetric
    and the trust region is the same ball in D in any basis.  A trial state the calculator
    refuses (``CalculationFailed``, e.g. a Morse–Witten overlap beyond the model) counts as
    infinite energy and is rejected.  Convergence: every bubble's force below ``fmax`` (ASE's
    criterion); a run that ends otherwise (``steps`` reached, or the trust region shrunk to
    round-off) is unconverged with :attr:`message` saying why.

    Parameters
    ----------
    atoms : ase.Atoms
        With a calculator whose forces are the gradient of its energy, and the constraints
        (trap, gravity) that :func:`~ase_bubbles.protocol.stability.total_probe` applies.
    maxstep : float
        First trust radius Δ₀ (D, |p| over all coordinates).
    max_radius : float
        Largest trust radius (D).
    symmetry : callable, optional
        ``symmetry(positions)`` → the symmetric state nearest ``positions`` (N, 3) (D), an affine
        projection (:meth:`ase_bubbles.protocol.symmetry.Group.positions`): its linear part spans
        the coordinates searched.
    jacobian : ignored
        Taken for the interface of :class:`PseudoTransient` (the Hessian is recomputed at every
        accepted iterate); :attr:`jacobian` holds the last one (force per D).
    **kwargs :
        ``logfile``, ``trajectory``, ... of :class:`ase.optimize.optimize.Optimizer`.

    Units: lengths in D, forces in the model's force unit, energies in its energy unit.
    """

    defaults = {**Optimizer.defaults, "maxstep": 0.05}

    def __init__(self, atoms, maxstep=None, max_radius=1.0, symmetry=None, jacobian=None, **kwargs):
        if getattr(atoms.calc, "parameters", {}).get("forces") == "contact":
            raise ValueError("TrustRegion needs forces that are the gradient of the energy: Morse-Witten contact "
                             "forces are not (use optimizer='newton', or forces='gradient')")
        super().__init__(atoms, **kwargs)
        self.maxstep = self.defaults["maxstep"] if maxstep is None else float(maxstep)
        self.max_radius = float(max_radius)
        if not 0 < self.maxstep <= self.max_radius:
            raise ValueError(f"maxstep (D) must lie in (0, max_radius = {self.max_radius:g}], got {maxstep!r}")
        self.symmetry = symmetry
        self.jacobian = None
        self.message = ""

    def step(self, forces=None):
        raise NotImplementedError("TrustRegion runs SciPy's trust-exact as a whole: use run()")

    def _basis(self):
        """B (3N, F): orthonormal free (and, with ``symmetry``, symmetric) displacements."""
        atoms = self.atoms
        self.jacobian = hessian(atoms)
        projection = None if self.symmetry is None else projection_matrix(self.symmetry, atoms.positions)
        return symmetric_basis(free_basis(atoms, self.jacobian), projection)

    def run(self, fmax=0.05, steps=DEFAULT_MAX_STEPS):
        from scipy.optimize import minimize
        from ase.calculators.calculator import CalculationFailed

        self.fmax = fmax
        atoms = self.atoms
        x0 = atoms.positions.ravel().copy()
        basis = self._basis()
        probe = total_probe(atoms)
        cache = {}

        def evaluate(y):
            key = y.tobytes()
            if key not in cache:
                cache.clear()
                try:
                    energy, forces = probe((x0 + basis @ y).reshape(-1, 3))
                except CalculationFailed:
                    energy, forces = np.inf, None
                if not np.isfinite(energy) or forces is None or not np.isfinite(forces).all():
                    energy, forces = np.inf, None
                cache[key] = (energy, forces)
            return cache[key]

        def gradient(y):
            forces = evaluate(y)[1]
            return np.full(basis.shape[1], np.nan) if forces is None else -(basis.T @ forces.ravel())

        def curvature(y):
            atoms.positions = (x0 + basis @ y).reshape(-1, 3)
            self.jacobian = hessian(atoms)
            reduced = basis.T @ self.jacobian @ basis
            return 0.5 * (reduced + reduced.T)

        # the start is evaluated as any optimiser's first state: a calculator that refuses it raises here
        cache[np.zeros(basis.shape[1]).tobytes()] = probe(atoms.positions)
        done = {"converged": largest_force(evaluate(np.zeros(basis.shape[1]))[1]) < fmax}

        def watch(intermediate_result):
            self.nsteps += 1
            atoms.positions = (x0 + basis @ intermediate_result.x).reshape(-1, 3)
            self.call_observers()
            forces = evaluate(intermediate_result.x)[1]
            if forces is not None and largest_force(forces) < fmax:
                done["converged"] = True
                raise StopIteration

        y = np.zeros(basis.shape[1])
        if not done["converged"] and basis.shape[1]:
            with np.errstate(invalid="ignore", over="ignore"):
                result = minimize(lambda v: evaluate(v)[0], y, jac=gradient, hess=curvature, method="trust-exact",
                                  callback=watch, options={"gtol": 0.0, "maxiter": int(steps),
                                                           "initial_trust_radius": self.maxstep,
                                                           "max_trust_radius": self.max_radius})
            y = result.x
            self.message = "" if done["converged"] else f"trust-exact: {result.message}"
        atoms.positions = (x0 + basis @ y).reshape(-1, 3)
        return bool(done["converged"]) and largest_force(atoms.get_forces()) < fmax
