"""PseudoTransient: Newton steps on the forces, globalised so that they follow the relaxation flow."""

import numpy as np
import pytest
from ase.optimize import FIRE

from ase_bubbles.caps import cell_axis, compress_to
from ase_bubbles.protocol.optimize import PseudoTransient
from ase_bubbles.protocol.stability import lowest_mode
from ase_bubbles.protocol.sweep import sweep
from ase_bubbles.protocol.relaxation import max_force, resolve_optimizer
from ase_bubbles.system import make_system
from test_sweep import soft_buckling_length


def _invariants(atoms):
    """Rotation-invariant description of a state: energy, cap forces, sorted (radius, z)."""
    radial = np.linalg.norm(atoms.positions[:, :2] - cell_axis(atoms), axis=1)
    order = np.argsort(atoms.positions[:, 2])
    return atoms.get_potential_energy(), atoms.calc.results["cap_forces"], radial[order], atoms.positions[order, 2]


def _fire(atoms, fmax):
    FIRE(atoms, logfile=None, dt=0.1, dtmax=0.5, maxstep=0.05).run(fmax=fmax, steps=20000)


@pytest.mark.parametrize("model,k,length", [("soft", 0.4, 8.0), ("mw", 0.4, 8.0), ("mw", 0.1, 6.0)])
def test_reaches_the_minimum_fire_reaches(model, k, length):
    atoms = make_system(model, 10, k)
    sweep(atoms, to=length, step=0.1, fmax=1e-3, optimizer="bfgs")  # a state on the compression path
    atoms.positions[:, :2] += 1e-3 * np.random.default_rng(1).standard_normal((10, 2))
    start = atoms.positions.copy()
    reference = atoms.copy()
    reference.calc = type(atoms.calc)(**atoms.calc.parameters)
    _fire(reference, 1e-9)
    opt = PseudoTransient(atoms, logfile=None)
    assert opt.run(fmax=1e-9, steps=200)
    assert max_force(atoms) <= 1e-9
    ours, theirs = _invariants(atoms), _invariants(reference)
    assert ours[0] == pytest.approx(theirs[0], abs=1e-10)
    for a, b in zip(ours[1:], theirs[1:]):
        np.testing.assert_allclose(a, b, atol=1e-6)
    assert not np.allclose(start, atoms.positions)


def test_converges_quadratically_with_an_exact_jacobian():
    """Soft spheres (analytic Hessian), N = 10, k/k_b = 0.4, L = 8.0 D, from a coarse (fmax 1e-2) FIRE state.

    Newton's method with the exact Jacobian J = −∂F/∂x converges quadratically, and the
    standard bound says by how much: with e_k = x_k − x* (D, 2-norm over all 3N coordinates)
    and M a Lipschitz constant of J along the segment from x* to x_k,

        |e_{k+1}| ≤ ‖J(x_k)⁻¹‖ · M/2 · |e_k|²,

    from e_{k+1} = J(x_k)⁻¹ ∫₀¹ [J(x_k) − J(x* + t e_k)] e_k dt.  For soft spheres J is the
    symmetric Hessian, so ‖J(x_k)⁻¹‖ = 1/λ_min on the free coordinates (the rotation about
    the axis is an exact zero mode and is left out, as the Newton step leaves it out), and M is
    estimated independently of the iteration by the secant ‖J(x_k) − J(x*)‖₂ / |e_k|
    (no contact opens or closes on the way: J is smooth along the segment).

    Why not the residual ratios e_{k+1}/e_k² of the largest force, as this test did before
    (it is an xfail no more): the state has a soft mode (λ_min ≈ 5e-3 k_b), and the force residual mixes stiff and soft components whose Newton
    constants differ by 10⁴, so its ratios are not a constant; its last value sits at the
    round-off floor (≈ 1e-14 k_b·D in force, ≈ 1e-14/λ_min ≈ 2e-12 D in position), where no
    ratio means anything.  The bound is checked only for steps whose error is above 1e-10 D.

    The optimiser's default chord mode (J reused while it predicts the forces, so the convergence is
    linear once J is kept) is checked for converging with few Jacobians; the bound is checked with a fresh Jacobian
    at every step (``model_tol`` below the smallest relative miss), which is Newton's method.
    """
    from ase_bubbles.protocol.stability import free_basis, hessian

    atoms = make_system("soft", 10, 0.4)
    sweep(atoms, to=8.0, step=0.1)  # x*: every recorded state is polished to the round-off floor
    # a coarse start: x* moved by 5e-3 D along the stiff modes (λ > 0.1 k_b), where J stays positive definite
    values, vectors = np.linalg.eigh(hessian(atoms))
    stiff = vectors[:, values > 0.1]
    atoms.positions += (5e-3 * stiff @ np.cos(np.arange(stiff.shape[1]))).reshape(-1, 3) / np.sqrt(stiff.shape[1])
    start = atoms.positions.copy()
    chord = PseudoTransient(atoms, logfile=None, tau=1e9)
    assert chord.run(fmax=1e-12, steps=50)
    assert chord.nsteps <= 20 and chord.jacobian_evaluations <= 3  # linear convergence while J is kept
    # Newton proper: one analytic Jacobian per step
    atoms.positions = start
    iterates, contacts = [], []
    opt = PseudoTransient(atoms, logfile=None, tau=1e9, model_tol=1e-15)

    def record():
        iterates.append(atoms.positions.copy())
        contacts.append(len(atoms.calc.results["contact_pairs"]))

    opt.attach(record)
    assert opt.run(fmax=1e-12, steps=50)
    assert opt.nsteps <= 6 and opt.jacobian_evaluations == opt.nsteps
    assert len(set(contacts)) == 1  # no contact changes: J is smooth along the iteration
    PseudoTransient(atoms, logfile=None, tau=1e9, model_tol=1e-15).run(fmax=1e-14, steps=3)  # x* to the floor
    x_star, j_star = atoms.positions.copy(), hessian(atoms)
    errors = [np.linalg.norm(x - x_star) for x in iterates]
    checked = 0
    for k in range(len(iterates) - 1):
        if errors[k + 1] < 1e-10:  # at the round-off floor
            break
        atoms.positions = iterates[k]
        jac = hessian(atoms)
        basis = free_basis(atoms, jac)
        lowest = np.linalg.eigvalsh(basis.T @ jac @ basis).min()
        lipschitz = np.linalg.norm(jac - j_star, 2) / errors[k]
        assert errors[k + 1] <= lipschitz / (2 * lowest) * errors[k] ** 2, (k, errors)
        checked += 1
    assert checked >= 2, errors
    # and superlinear: each step gains more than the one before
    ratios = np.array(errors[1:checked + 1]) / np.array(errors[:checked])
    assert np.all(np.diff(ratios) < 0) and ratios[-1] < 1e-2, errors


def test_follows_the_flow_off_a_saddle_instead_of_onto_it():
    """Past the buckling threshold, a slightly bent straight chain is next to a saddle.

    Plain Newton would remove the bend (it solves F = 0 and the straight chain is the
    nearest root); with 1/τ kept above twice the unstable eigenvalue the steps amplify the
    bend as the relaxation dynamics does, and end at the buckled minimum.
    """
    n, k = 10, 0.4
    length = soft_buckling_length(n, k) - 0.2
    atoms = make_system("soft", n, k, length=length, perturbation=0.0)
    atoms.positions[:, 2] = (np.arange(n) + 0.5) * length / n
    _fire(atoms, 1e-10)  # the straight saddle
    assert lowest_mode(atoms)[0] < -1e-3
    bend = (-1.0) ** np.arange(n) * np.sin(np.pi * (np.arange(n) + 0.5) / n)
    atoms.positions[:, 0] += 1e-4 * bend
    opt = PseudoTransient(atoms, logfile=None, tau=1e9)
    assert opt.run(fmax=1e-9, steps=500)
    radial = np.linalg.norm(atoms.positions[:, :2] - cell_axis(atoms), axis=1)
    assert radial.max() > 0.05
    assert lowest_mode(atoms)[0] > 0


def test_newton_and_lbfgs_follow_the_same_continuation():
    """Soft spheres N = 10, k/k_b = 0.4, L = 10 → 3 D, ΔL = 0.05 D, with the default path's side choice off.

    What must agree, and why: while the followed equilibrium is stable (lowest eigenvalue λ > 0)
    it is a regular point of F(x; L) = 0, so by the implicit function theorem the branch x(L) is
    locally unique; every optimiser that converges from the same predictor in its basin reaches the
    same state (same labels, energies equal to the force tolerance), and the losses of stability
    (zeros of λ(L) along the branch, located by root finding to 1e-6 D) are properties of the
    branch, not of the optimiser.  Beyond a fold the state a relaxation jumps to is decided by
    the dynamics, not by the statics; here (the folds at L ≈ 8.418, 5.167, 4.030 D) newton and LBFGS
    land in the same state, and so do FIRE and BFGS (checked by hand, 2026-12-20), which the test
    records as observed rather than derived.

    The default path's rules (:mod:`ase_bubbles.protocol.default_path`) hold this without a
    switch: the branch keeps its symmetry, saddles and structural events are decided by the
    relaxation flow, and every state is polished to the round-off floor by Newton steps — so
    past the supercritical pitchfork of 3-2-1 at L = 4.0955 D both keep the continuation that
    every optimiser reaches from the predictor at 4.05 (the former rule's 0.02 D kick made
    newton prefer 2-2-0-B there and LBFGS not).
    """
    tol = 0.002
    runs = {}
    for name in ("newton", "lbfgs"):
        atoms = make_system("soft", 10, 0.4)
        runs[name] = sweep(atoms, to=3.0, step=0.05, optimizer=name, transition_tol=tol, bifurcation_tol=1e-6)
        assert runs[name].converged.all()
    a, b = runs["newton"], runs["lbfgs"]
    assert list(a.structure) == list(b.structure)
    np.testing.assert_allclose(a.energy, b.energy, rtol=0, atol=1e-8)
    assert list(a.transition_from) == list(b.transition_from)
    assert list(a.transition_to) == list(b.transition_to)
    np.testing.assert_allclose(a.transition_length, b.transition_length, atol=2 * tol)
    assert list(a.data["bifurcation_kind"]) == list(b.data["bifurcation_kind"])
    np.testing.assert_allclose(a.data["bifurcation_length"], b.data["bifurcation_length"], atol=2e-6)
    # the first loss of stability is the buckling pitchfork, at the analytic threshold of the straight chain
    assert a.data["bifurcation_kind"][0] == "pitchfork"
    assert a.data["bifurcation_length"][0] == pytest.approx(soft_buckling_length(10, 0.4), abs=1e-5)
    assert "fold" in list(a.data["bifurcation_kind"])  # and the path does jump


def test_auto_is_newton_for_dense_or_analytic_jacobians_and_fire_beyond():
    # the trust region on the energy where it exists with a dense analytic Hessian (soft spheres, N <= 50)
    assert resolve_optimizer("auto", make_system("soft", 10, 0.4)) == "trust"
    assert resolve_optimizer("auto", make_system("mw", 10, 0.4)) == "newton"  # contact forces: no energy gradient
    assert resolve_optimizer("auto", make_system("soft", 201, 0.4)) == "newton"  # sparse analytic Hessian
    assert resolve_optimizer("auto", make_system("mw", 201, 0.4)) == "newton"  # sparse analytic Jacobian
    # exact-gradient MW forces have no analytic Jacobian: 3N force calls per Jacobian beyond FD_DENSE_MAX
    assert resolve_optimizer("auto", make_system("mw", 201, 0.4, forces="gradient")) == "fire"
    assert resolve_optimizer("bfgs", make_system("soft", 10, 0.4)) == "bfgs"
    atoms = make_system("soft", 4, 0.4)
    assert sweep(atoms, to=3.9, step=0.05).attrs["sweep_optimizer"] == "trust"


@pytest.mark.parametrize("kwargs,match", [
    ({"tau": 0.0}, "tau"), ({"tau_max": -1.0}, "tau_max"), ({"fd_step": 0.0}, "fd_step"),
    ({"model_tol": 1.0}, "model_tol"), ({"patience": 0}, "patience"), ({"maxstep": -0.1}, "maxstep"),
    ({"jacobian": np.eye(3)}, "jacobian"),
])
def test_bad_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PseudoTransient(make_system("soft", 4, 0.4), logfile=None, **kwargs)


def test_a_run_without_progress_stops_unconverged():
    """With a tiny pseudo-time step the force cannot halve within ``patience`` steps: the run stops, says so."""
    atoms = make_system("soft", 10, 0.4, length=9.5)
    before = max_force(atoms)
    opt = PseudoTransient(atoms, logfile=None, tau=1e-4, patience=3)
    assert not opt.run(fmax=1e-9, steps=1000)
    assert opt.stalled and opt.nsteps == 3
    assert 0.5 * before < max_force(atoms) <= before
    # patience counts within a run: a second run takes its own three steps before it gives up
    assert not opt.run(fmax=1e-9, steps=1000)
    assert opt.stalled and opt.nsteps == 6


def test_relax_takes_auto_and_refuses_unknown_optimisers():
    from ase_bubbles.protocol.relaxation import relax

    atoms = make_system("soft", 10, 0.4, length=9.5)
    result = relax(atoms, fmax=1e-9)  # 'auto' = newton at N = 10
    assert result.converged and result.steps < 50
    with pytest.raises(ValueError, match="optimizer"):
        relax(atoms, optimizer="sd")


def test_default_sweep_converges_where_a_stalled_newton_run_needs_rescue():
    """MW N = 12, k/γ = 0.75, L 12 → 4.7: Newton stalls at a few steps (contact kinks, flat modes);
    the BFGS fallback finishes them — with FIRE as the fallback the step at L = 4.8 stayed unconverged."""
    import warnings

    from ase_bubbles.protocol.relaxation import FALLBACK_OPTIMIZER

    assert FALLBACK_OPTIMIZER["newton"] == "bfgs"
    atoms = make_system("mw", 12, 0.75)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = sweep(atoms, to=4.7, step=0.05)
    assert result.attrs["sweep_optimizer"] == "newton" and result.converged.all()


@pytest.mark.parametrize("model", ["soft", "mw"])
def test_newton_with_the_sparse_jacobian_relaxes_a_long_chain(model):
    """N = 300 (900 coordinates, the sparse path): a perturbed chain at L = 0.97 N relaxes in a few
    Newton steps to the straight chain, whose cap force is the analytic one — soft spheres
    (k_w = k_b): F = (N − L)/(N + 1); Morse–Witten: L/D = N[1 − Δ(f)], F = f/2 γD."""
    from ase_bubbles.kernels.jacobian import SparseJacobian
    from ase_bubbles.kernels.morse_witten import chain_force

    n = 300
    length = 0.97 * n
    atoms = make_system(model, n, 0.4, length=length, perturbation=0.02, seed=4)
    opt = PseudoTransient(atoms, logfile=None)
    assert opt.run(fmax=1e-9, steps=60)
    assert isinstance(opt.jacobian, SparseJacobian) and 1 <= opt.nsteps <= 30
    offset = atoms.positions[:, :2] - atoms.cell.diagonal()[:2] / 2
    assert np.abs(offset).max() < 1e-6  # back on the axis
    expected = (n - length) / (n + 1) if model == "soft" else 0.5 * float(chain_force(1.0 - length / n))
    np.testing.assert_allclose(atoms.calc.results["cap_forces"], [expected, expected], rtol=1e-6)


def test_lowest_for_shift_gives_the_negative_part_of_the_lowest_eigenvalue():
    """min(0, result) = min(0, Re λ_min) for any real matrix: 0 when the symmetric part is positive
    definite (then Re λ ≥ λ_min of it > 0, the numerical range), the exact value otherwise."""
    from ase_bubbles.protocol.optimize import _lowest_for_shift

    rng = np.random.default_rng(0)
    for size in (1, 2, 5, 29):
        for shift in (-3.0, -0.1, 0.0, 0.1, 3.0, 30.0):
            a = rng.standard_normal((size, size)) + shift * np.eye(size)
            exact = np.linalg.eigvals(a).real.min()
            assert min(0.0, _lowest_for_shift(a)) == pytest.approx(min(0.0, exact), abs=1e-12)


def test_without_a_logfile_the_optimiser_writes_no_log_and_with_one_it_does(monkeypatch):
    """logfile=None: ASE's log (which would format a line for os.devnull) is never called; with a
    logfile, ASE's lines are written: a header, the start and every step."""
    import io

    from ase.optimize.optimize import Optimizer

    buffer = io.StringIO()
    opt = PseudoTransient(make_system("mw", 4, 0.4, length=3.8), logfile=buffer)
    opt.run(fmax=1e-6, steps=50)
    assert len(buffer.getvalue().splitlines()) == opt.nsteps + 2
    calls = []
    monkeypatch.setattr(Optimizer, "log", lambda self, *args, **kwargs: calls.append(1))
    silent = PseudoTransient(make_system("mw", 4, 0.4, length=3.8), logfile=None)
    silent.run(fmax=1e-6, steps=50)
    assert calls == [] and silent.nsteps > 0


@pytest.mark.parametrize("model", ["mw", "soft"])
def test_probe_run_takes_the_steps_of_the_ordinary_run(model):
    """probe=True evaluates the steps by the calculator's fast path: the same steps (count and states to
    round-off) as ASE's loop, and the calculator left holding the final state; with an observer
    attached the ordinary loop runs and sees every step."""
    def start():
        atoms = make_system(model, 8, 0.4, length=7.2, seed=3)
        atoms.positions[:, :2] += 0.05 * np.random.default_rng(1).standard_normal((8, 2))  # off the axis
        return atoms

    def relaxed(**kwargs):
        atoms = start()
        opt = PseudoTransient(atoms, logfile=None, **kwargs)
        return atoms, opt, opt.run(fmax=1e-8, steps=200)

    fast_atoms, fast, fast_converged = relaxed(probe=True)
    plain_atoms, plain, plain_converged = relaxed()
    assert fast_converged and plain_converged and fast.nsteps == plain.nsteps > 2
    np.testing.assert_allclose(fast_atoms.positions, plain_atoms.positions, rtol=0, atol=1e-10)
    assert fast_atoms.calc.check_state(fast_atoms) == []  # results are those of the final state
    np.testing.assert_allclose(fast_atoms.get_forces(), plain_atoms.get_forces(), rtol=0, atol=1e-12)
    if model == "soft":  # from an affinely compressed relaxed state the start forces are a probe too: bit for bit
        compress_to(fast_atoms, 7.1)
        compress_to(plain_atoms, 7.1)
        assert fast_atoms.calc.probe_ready(fast_atoms)
        fast, plain = PseudoTransient(fast_atoms, logfile=None, probe=True), PseudoTransient(plain_atoms, logfile=None)
        assert fast.run(fmax=1e-8, steps=200) and plain.run(fmax=1e-8, steps=200)
        assert fast.nsteps == plain.nsteps > 0 and np.array_equal(fast_atoms.positions, plain_atoms.positions)
    atoms = start()
    opt = PseudoTransient(atoms, logfile=None, probe=True)
    seen = []
    opt.attach(lambda: seen.append(1))
    assert opt.run(fmax=1e-8, steps=200) and len(seen) == opt.nsteps + 1  # the start and every step
