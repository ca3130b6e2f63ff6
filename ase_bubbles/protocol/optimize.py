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
that the caller can hand the state to another optimiser (the sweep's fallback, BFGS);
a step under an unstable Jacobian whose force is the run's largest so far (leaving a saddle along the flow) restarts
that count.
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
from ..recent import Recent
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
        self._halving, self._record = Halving(self.patience), 0.0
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
        halved in ``patience`` steps.  A run that starts at a saddle leaves it along the flow, the force
        growing under an unstable Jacobian (from 1e-6 to 0.1 γD from an affinely compressed straight
        Morse–Witten chain): a step served by an unstable Jacobian whose force is the largest of the run
        restarts the count from there."""
        done = self.nsteps + 1
        unstable = self._reduced is not None and self._reduced[2] < 0
        if unstable and new > self._record:
            self._halving = Halving(self.patience)
            self._halving.stalled(done, new)
        self._record = max(self._record, new)
        if self._halving.stalled(done, new, getattr(self, "fmax", 0.0)):
            self.stalled = True
            self.max_steps = done  # ends the run loop after this step, unconverged

    def log(self, gradient=None):
        """ASE's log line; nothing with ``logfile=None`` (ASE's own ``log`` then evaluates the energy
        and the clock at every step and writes the line to ``os.devnull``)."""
        if not self._silent:
            super().log(gradient)

    def irun(self, fmax=0.05, steps=DEFAULT_MAX_STEPS):
        self._halving, self.stalled, self._record = Halving(self.patience), False, 0.0  # within one run
        return super().irun(fmax=fmax, steps=steps)

    def run(self, fmax=0.05, steps=DEFAULT_MAX_STEPS):
        self._halving, self.stalled, self._record = Halving(self.patience), False, 0.0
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
    units = np.eye(n3).reshape((n3,) + x.shape)
    matrix = np.empty((n3, n3))
    for column in range(n3):
        matrix[:, column] = (symmetry(x + units[column]) - centre).ravel()
    return matrix


def symmetric_basis(basis, projection):
    """Orthonormal basis of the displacements in span(``basis``) (3N, F) that ``projection`` (3N, 3N, a
    group average: an orthogonal projector that maps the span to itself) keeps: the eigenvectors of
    Bᵀ P B with eigenvalue 1.  ``basis`` itself where ``projection`` is None."""
    if projection is None:
        return basis
    # the layouts too: they set BLAS's summation order in BᵀPB (see free_basis)
    key = tuple((a.dtype.str, a.shape, a.strides, a.tobytes()) for a in (basis, projection))
    return _SYMMETRIC.get(key, lambda: _symmetric_basis(basis, projection))


#: The last few :func:`symmetric_basis` results, under the exact bytes of their inputs: a relaxation,
#: its polish and the relaxation after a saddle ask for the same basis and projector (the on-axis
#: chain's free basis does not change with the state), so a value found is the one a fresh one gives.
_SYMMETRIC = Recent(4)


def _symmetric_basis(basis, projection):
    """:func:`symmetric_basis` computed (read-only)."""
    projected = basis.T @ projection @ basis
    values, vectors = np.linalg.eigh(0.5 * (projected + projected.T))
    out = basis @ vectors[:, values > 0.5]
    out.setflags(write=False)
    return out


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
    """Newton's method on the energy in a trust region, the contacts' kinks in the model.

    For systems whose forces are the gradient of their energy E (soft spheres; Morse–Witten
    with ``forces='gradient'``) with an analytic Hessian H = −∂F/∂x
    (:func:`ase_bubbles.protocol.stability.hessian`).  Each iteration minimises a model m(p) of
    E(x + p) − E(x) in the ball |p| ≤ Δ and accepts the step where the energy falls by at least
    0.15 of what the model predicts (ρ > 0.15); Δ grows ×2 after good steps that reach it
    (ρ > 0.75) and shrinks ×1/4 after poor ones (ρ < 1/4) — the rules of SciPy's ``trust-exact``
    (Moré & Sorensen, SIAM J. Sci. Stat. Comput. 4, 553 (1983); Nocedal & Wright, *Numerical
    Optimization*, §4.3).

    The model.  With Hooke's law (soft spheres, a calculator with ``overlap_gradients``) the energy
    of a contact of stiffness k and overlap δ is k max(0, δ)²/2: smooth except where a contact opens
    or closes, and in near-hard states (k_b ≫ trap k) contacts open and close within one step.
    Its quadratic Taylor model sees only the contacts touching at x: a step along a soft mode
    runs into a contact a gap of 1e-5 D away, the energy rises k_b/k-fold more than predicted,
    the step is refused and Δ shrinks by orders of magnitude (measured: soft spheres N = 10,
    k/k_b = 1e-4, 88 iterations for one 0.1 D continuation step, most of them spent regaining Δ).
    Here every contact within √2 Δ of touching (all those a step inside the ball can close) enters
    with its first-order overlap:

        m(p) = g_r·p + ½ pᵀ H_r p + Σ_c ½ k_c [max(0, δ_c + ∇δ_c·p)² − max(0, δ_c)²],

    g_r, H_r the gradient and Hessian without the touching contacts' k δ ∇δ and k ∇δ ∇δᵀ (their
    geometric part, k δ ∇²δ, stays).  m is piecewise quadratic; it is minimised in the ball by
    iterating on the set of contacts the step closes (a primal-dual active set: solve with the
    set, recompute which δ_c + ∇δ_c·p > 0, until the set repeats; Hintermüller, Ito & Kunisch,
    SIAM J. Optim. 13, 865 (2003)), each solve the exact ball-constrained quadratic step
    (:func:`trust_step`).  Where no contact is within reach (or with Hertz's law, whose energy has
    no kink, or another calculator) m is the Taylor model and the method is Moré–Sorensen's.

    The coordinates are those of :func:`~ase_bubbles.protocol.stability.free_basis` at the start
    (glued bubbles and the rotation about the axis left out) and, with ``symmetry`` given, only
    the symmetric ones: x = x₀ + B y with B (3N, F) orthonormal, so every iterate is symmetric
    and the trust region is the same ball in D in any basis.  A trial state the calculator
    refuses (``CalculationFailed``, e.g. a Morse–Witten overlap beyond the model) counts as
    infinite energy and is rejected.  Where the predicted change is below the energy's round-off
    (|m| < 64 ε |E|), the energy cannot judge a step: it is accepted if it lowers the largest force.
    Each iteration (accepted or not) is one step.  Convergence: every bubble's force below ``fmax``
    (ASE's criterion); a run that ends otherwise (``steps`` reached, or Δ shrunk to round-off) is
    unconverged with :attr:`message` saying why.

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
        accepted iterate); :attr:`jacobian` is the one at the current positions (force per D).
    contacts : bool
        Put the contacts within reach into the model (above); False: the Taylor model alone.
    **kwargs :
        ``logfile``, ``trajectory``, ... of :class:`ase.optimize.optimize.Optimizer`.

    Units: lengths in D, forces in the model's force unit, energies in its energy unit.
    """

    defaults = {**Optimizer.defaults, "maxstep": 0.05}

    def __init__(self, atoms, maxstep=None, max_radius=1.0, symmetry=None, jacobian=None, contacts=True, **kwargs):
        if getattr(atoms.calc, "parameters", {}).get("forces") == "contact":
            raise ValueError("TrustRegion needs forces that are the gradient of the energy: Morse-Witten contact "
                             "forces are not (use optimizer='newton', or forces='gradient')")
        super().__init__(atoms, **kwargs)
        self.maxstep = self.defaults["maxstep"] if maxstep is None else float(maxstep)
        self.max_radius = float(max_radius)
        if not 0 < self.maxstep <= self.max_radius:
            raise ValueError(f"maxstep (D) must lie in (0, max_radius = {self.max_radius:g}], got {maxstep!r}")
        self.symmetry = symmetry
        self.contacts = bool(contacts)
        self._jacobian = None
        self.message = ""

    @property
    def jacobian(self):
        """The Hessian (3N, 3N) at the current positions (force per D), computed on demand."""
        if self._jacobian is None:
            self._jacobian = hessian(self.atoms)
        return self._jacobian

    def step(self, forces=None):
        raise NotImplementedError("TrustRegion keeps its trust radius and model between iterations: use run()")

    def _basis(self):
        """B (3N, F): orthonormal free (and, with ``symmetry``, symmetric) displacements."""
        atoms = self.atoms
        self._jacobian = hessian(atoms)
        projection = None if self.symmetry is None else projection_matrix(self.symmetry, atoms.positions)
        return symmetric_basis(free_basis(atoms, self.jacobian), projection)

    def _model(self, basis, forces, radius):
        """The model at the current positions in the coordinates y: (g_r (F,), H_r (F, F), rows (M, F),
        overlaps (M,), stiffness (M,)) (:func:`contact_model`), the contacts within √2 ``radius`` (D)."""
        reduced = basis.T @ self.jacobian @ basis
        gradient = -(basis.T @ forces.ravel())
        found = None
        if self.contacts and hasattr(self.atoms.calc, "overlap_gradients"):
            found = self.atoms.calc.overlap_gradients(self.atoms, np.sqrt(2.0) * radius)
        if found is None:
            found = (np.zeros((0, basis.shape[0])), np.zeros(0), np.zeros(0))
        rows, overlaps, stiffness = found
        return contact_model(gradient, 0.5 * (reduced + reduced.T), rows.reshape(len(overlaps), basis.shape[0]) @ basis, overlaps,
                             stiffness)

    def run(self, fmax=0.05, steps=DEFAULT_MAX_STEPS, then=None):
        """Iterate until every bubble's force is below ``fmax`` (force unit), at most ``steps`` iterations.

        ``then`` = (target, steps): once converged, carry on as a fresh run from the converged state
        would — its basis and Hessian there, the default first radius ``defaults['maxstep']`` (D) —
        to the force ``target`` (force unit) within that many more iterations (the polish of :func:`ase_bubbles.protocol.relaxation.polish`
        in the same run, without a second start: the converged state's forces are already known and
        equal to the calculator's).  Its outcome is ``then_result`` = (the converged state's
        positions (N, 3), its largest force, iterations, converged) — iterations None where the second
        part raised (the atoms are back at the converged state) — and None where it was not needed
        (already below ``target``) or the first part did not converge; :attr:`nsteps` counts the
        first part only.  Returns whether the first part converged.
        """
        self.fmax, self.then_result = fmax, None
        atoms = self.atoms
        probe = total_probe(atoms)
        # the start is evaluated as any optimiser's first state: a calculator that refuses it raises here
        energy, forces = probe(atoms.positions)
        self.message = ""
        converged, energy, forces = self._iterate(probe, energy, forces, fmax, steps, self.maxstep, True)
        if not converged and not self.message:
            self.message = f"fmax not reached in {steps} steps"
        if not converged or then is None:
            return bool(converged) and largest_force(atoms.get_forces()) < fmax
        target, more = then
        before = largest_force(forces)
        if before <= target:
            return True
        from ase.calculators.calculator import CalculationFailed

        first, message, start = self.nsteps, self.message, atoms.positions.copy()
        try:
            reached = self._iterate(probe, energy, forces, target, more, self.defaults["maxstep"], False)[0]
            reached = bool(reached) and largest_force(atoms.get_forces()) < target
            self.then_result = (start, before, self.nsteps - first, reached)
        except (CalculationFailed, ValueError):  # numpy's LinAlgError included: the caller runs it anew
            atoms.positions = start
            self.then_result = (start, before, None, False)
        self.nsteps, self.message = first, message
        return True

    def _iterate(self, probe, energy, forces, fmax, steps, radius, observe):
        """The trust-region iterations from the current positions (their ``energy`` and ``forces``) in the
        basis there, first radius ``radius`` (D); observers called after each if ``observe``.  Leaves the
        atoms at the last accepted iterate; returns (converged, its energy, its forces)."""
        atoms = self.atoms
        x0 = atoms.positions.ravel().copy()
        basis = self._basis()
        y, model = np.zeros(basis.shape[1]), None
        converged, last = largest_force(forces) < fmax, self.nsteps + steps  # at most ``steps`` in this run
        while not converged and basis.shape[1] and self.nsteps < last:
            if model is None:  # at a new iterate (the atoms are there): its Hessian (the start's is _basis's), contacts
                model = self._model(basis, forces, radius)
            p, predicted = model_step(*model, radius)
            trial_energy, trial_forces = _finite_probe(probe, (x0 + basis @ (y + p)).reshape(-1, 3))
            self.nsteps += 1
            ratio = step_ratio(energy, trial_energy, predicted, forces, trial_forces)
            if ratio < 0.25:
                radius *= 0.25
            elif ratio > 0.75 and np.linalg.norm(p) >= 0.99 * radius:
                radius = min(2.0 * radius, self.max_radius)
            if ratio > 0.15:
                y, energy, forces, model, self._jacobian = y + p, trial_energy, trial_forces, None, None
            _placed(atoms, x0 + basis @ y)
            if observe:
                self.call_observers()
            converged = largest_force(forces) < fmax
            if not converged and radius < RADIUS_FLOOR:
                self.message = f"the trust radius shrank below {RADIUS_FLOOR:g} D (round-off)"
                break
        _placed(atoms, x0 + basis @ y)
        return converged, energy, forces


#: Smallest trust radius (D) before :class:`TrustRegion` stops: steps below it are round-off in positions ~1–100 D.
RADIUS_FLOOR = 1e-13
#: Active sets tried per :func:`model_step` (the set of contacts a step closes) before the last step is kept.
MAX_ACTIVE_SETS = 20


def contact_model(gradient, hessian_matrix, rows, overlaps, stiffness):
    """The piecewise quadratic model of :class:`TrustRegion`, split into its smooth part and its contacts.

    ``gradient`` g (F,) and ``hessian_matrix`` H (F, F) of the energy (force and force per D), ``rows``
    ∇δ_c (M, F), ``overlaps`` δ_c (M,) (D), ``stiffness`` k_c (M,) (force per D).  Returns (g_r, H_r,
    rows, overlaps, stiffness) with the touching contacts' (δ_c > 0) k δ ∇δ and k ∇δ ∇δᵀ taken out of
    g and H, so that m(p) = g_r·p + ½ pᵀ H_r p + Σ_c ½ k_c [max(0, δ_c + ∇δ_c·p)² − max(0, δ_c)²].
    """
    on = overlaps > 0
    loaded = rows[on] * stiffness[on, None]
    return (gradient - loaded.T @ overlaps[on], hessian_matrix - loaded.T @ rows[on], rows, overlaps, stiffness)


def model_value(p, gradient, hessian_matrix, rows, overlaps, stiffness):
    """m(p) of :func:`contact_model`'s model (energy unit) at the step ``p`` (F,) (D)."""
    touching = np.maximum(overlaps, 0.0)
    closed = np.maximum(overlaps + rows @ p, 0.0)
    return float(gradient @ p + 0.5 * p @ hessian_matrix @ p + 0.5 * stiffness @ (closed ** 2 - touching ** 2))


def model_step(gradient, hessian_matrix, rows, overlaps, stiffness, radius):
    """The step p (F,) (D) minimising :func:`contact_model`'s model in |p| ≤ ``radius`` (D), and −m(p).

    The primal-dual active set: with A the contacts taken as closed (first the touching ones), the
    model is the quadratic g_r + Σ_A k δ ∇δ, H_r + Σ_A k ∇δ ∇δᵀ, minimised in the ball by
    :func:`trust_step`; A becomes the contacts with δ + ∇δ·p > 0, until it repeats (at most
    :data:`MAX_ACTIVE_SETS` sets: the last step is kept, and −m(p) is the true model's either way).
    """
    active = overlaps > 0
    for _ in range(MAX_ACTIVE_SETS):
        loaded = rows[active] * stiffness[active, None]
        matrix = hessian_matrix + loaded.T @ rows[active]
        values, vectors = np.linalg.eigh(0.5 * (matrix + matrix.T))
        p = trust_step(values, vectors, gradient + loaded.T @ overlaps[active], radius)
        closed = overlaps + rows @ p > 0
        if np.array_equal(closed, active):
            break
        active = closed
    return p, -model_value(p, gradient, hessian_matrix, rows, overlaps, stiffness)


def trust_step(values, vectors, gradient, radius):
    """argmin g·p + ½ pᵀ H p over |p| ≤ Δ, with H = V diag(λ) Vᵀ (``values`` ascending, ``vectors``).

    Moré & Sorensen (1983): the Newton step where H is positive definite and the step lies inside;
    else p(μ) = −(H + μ)⁻¹ g with μ > max(0, −λ₁) the root of 1/|p(μ)| = 1/Δ (scipy's ``brentq``),
    or, in the hard case (g without a component along the lowest eigenvectors, e.g. at a saddle),
    μ = −λ₁ and the rest of the ball along the lowest eigenvector.  ``gradient`` in force units,
    ``radius`` Δ in D; λ in force per D.
    """
    from scipy.optimize import brentq

    along = vectors.T @ gradient
    if values[0] > 0:
        newton = along / values
        if np.linalg.norm(newton) <= radius:
            return -(vectors @ newton)
    low = max(0.0, -float(values[0]))
    size = float(np.linalg.norm(gradient))
    scale = max(float(np.abs(values).max()), size / radius, np.finfo(float).tiny)
    start = low + 1e-15 * scale

    def excess(mu):
        return 1.0 / radius - 1.0 / max(float(np.linalg.norm(along / (values + mu))), np.finfo(float).tiny)

    if excess(start) > 0:  # |p(μ)| > Δ just above the pole: the root lies to the right
        end = low + size / radius + 1e-15 * scale  # every λ + μ ≥ |g|/Δ there, so |p| ≤ Δ
        mu = end if excess(end) > 0 else brentq(excess, start, end, xtol=1e-15 * scale, rtol=1e-12)
        return -(vectors @ (along / (values + mu)))
    # the hard case: the ball's boundary is not reached with μ > −λ₁; move along the lowest eigenvector
    rest = values - values[0] > 1e-12 * scale
    p = -(vectors[:, rest] @ (along[rest] / (values[rest] + low)))
    if values[0] > 0:
        return p
    return p + np.sqrt(max(radius ** 2 - float(p @ p), 0.0)) * vectors[:, 0]


def step_ratio(energy, trial_energy, predicted, forces, trial_forces):
    """ρ = actual / predicted fall of the energy for a trust-region step (energies in the model's unit).

    Below the energy's round-off (``predicted`` < 64 ε |E|) the energy cannot judge the step: ρ = 1 if
    it lowers the largest force (``forces`` → ``trial_forces``, (N, 3)) without raising the energy beyond
    that round-off, else 0.  A refused trial (``trial_forces`` None, infinite energy) gets −inf.
    """
    if trial_forces is None:
        return -np.inf
    noise = 64 * np.finfo(float).eps * max(abs(energy), abs(trial_energy))
    if predicted <= noise:
        lower = largest_force(trial_forces) < largest_force(forces) and trial_energy <= energy + noise
        return 1.0 if lower else 0.0
    return (energy - trial_energy) / predicted


def _placed(atoms, x):
    """``atoms`` moved to the positions ``x`` (3N,) (D)."""
    atoms.positions = x.reshape(-1, 3)
    return atoms


def _finite_probe(probe, positions):
    """``probe(positions)`` → (energy, forces (N, 3)); (inf, None) where the calculator refuses the state
    (``CalculationFailed``) or returns non-finite values: a trial state the trust region must reject."""
    from ase.calculators.calculator import CalculationFailed

    try:
        energy, forces = probe(positions)
    except CalculationFailed:
        return np.inf, None
    if not np.isfinite(energy) or forces is None or not np.isfinite(forces).all():
        return np.inf, None
    return energy, forces
