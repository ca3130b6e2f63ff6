"""TrustRegion (Newton on the energy in a trust region, the contacts in its model) and the branch tangent of the
continuation."""

import numpy as np
import pytest

from ase_bubbles.caps import cap_separation, cell_axis, compress_to
from ase_bubbles.protocol.continuation import Continuation
from ase_bubbles.protocol.default_path import branch_group
from ase_bubbles.protocol.optimize import (PseudoTransient, TrustRegion, contact_model, largest_force, model_step,
                                           model_value, trust_step)
from ase_bubbles.protocol.relaxation import max_force, relax
from ase_bubbles.protocol.settings import SweepSettings
from ase_bubbles.protocol.sweep import sweep
from ase_bubbles.system import make_system


def _near_hard_state():
    """Soft spheres N = 10, k/k_b = 2e-3, swept to L = 9.5 and compressed affinely to 9.4: a buckled,
    near-hard state whose Jacobian spans four decades."""
    atoms = make_system("soft", 10, 2e-3)
    sweep(atoms, to=9.5, step=0.1, fmax=1e-8)
    compress_to(atoms, 9.4)
    return atoms


def test_reaches_the_equilibrium_newton_reaches():
    atoms = _near_hard_state()
    other = atoms.copy()
    other.calc = type(atoms.calc)(**atoms.calc.parameters)
    opt = TrustRegion(atoms, logfile=None)
    assert opt.run(fmax=1e-9, steps=500)
    assert max_force(atoms) < 1e-9
    assert PseudoTransient(other, logfile=None, patience=1000).run(fmax=1e-9, steps=5000)
    # one stable equilibrium: the same energy and the same state up to a rotation about the axis, to what a
    # residual force of 1e-9 leaves open along the softest mode, fmax / λ_min
    softest = np.linalg.eigvalsh(opt.jacobian)[1]  # [0]: the rotation about the axis
    assert atoms.get_potential_energy() == pytest.approx(other.get_potential_energy(), abs=1e-12)
    radius = np.sort(np.linalg.norm(atoms.positions[:, :2] - cell_axis(atoms), axis=1))
    np.testing.assert_allclose(radius, np.sort(np.linalg.norm(other.positions[:, :2] - cell_axis(other), axis=1)),
                               atol=10 * 1e-9 / softest)


def test_the_energy_never_rises():
    """A trust region accepts only steps that lower the energy (the largest force need not fall at every
    step: in near-hard states a step along a soft mode loads a stiff contact at second order)."""
    atoms = _near_hard_state()
    opt = TrustRegion(atoms, logfile=None)
    energies, forces = [], []

    def record():
        energies.append(atoms.get_potential_energy())
        forces.append(max_force(atoms))
    opt.attach(record)
    assert opt.run(fmax=1e-10, steps=500)
    assert np.all(np.diff(energies) <= 1e-15)
    assert forces[-1] < 1e-10


def test_symmetry_is_kept_and_an_unconverged_run_says_so():
    atoms = make_system("soft", 10, 0.4)
    sweep(atoms, to=8.5, step=0.1)  # the buckled chain: a mirror plane and the reversal
    group = branch_group(atoms, 1e-5)
    assert group is not None and group.order > 1
    compress_to(atoms, 8.2)
    length, axis = cap_separation(atoms), cell_axis(atoms)
    start = group.positions(atoms.positions, length, axis)
    atoms.positions = start

    def project(x):
        return group.positions(x, length, axis)
    opt = TrustRegion(atoms, logfile=None, symmetry=project)
    assert not opt.run(fmax=1e-9, steps=1)  # one iteration cannot reach 1e-9 from an affine compression
    assert opt.message and opt.nsteps == 1
    assert opt.run(fmax=1e-9, steps=500)
    np.testing.assert_allclose(project(atoms.positions), atoms.positions, atol=1e-12)


def test_contact_forces_without_an_energy_are_refused():
    with pytest.raises(ValueError, match="gradient of the energy"):
        TrustRegion(make_system("mw", 4, 0.4), logfile=None)


def test_relax_auto_is_the_trust_region_for_soft_spheres():
    atoms = _near_hard_state()
    result = relax(atoms, fmax=1e-8)
    assert result.converged and result.fmax < 1e-8


def test_the_tangent_is_a_better_start_on_a_regular_branch():
    """x + ΔL dx/dL with J dx/dL = ∂F/∂L: its residual force is second order in ΔL, the affine predictor's
    first order — halving ΔL divides the first by about four and the second by about two."""
    atoms = make_system("soft", 10, 0.05)
    continuation = Continuation(atoms, SweepSettings(fmax=1e-10))
    for length in np.arange(10.0, 8.99, -0.1):
        continuation.attempt(float(length))
    state, length = atoms.positions.copy(), cap_separation(atoms)
    residual = {}
    for step in (0.02, 0.01, 0.005):
        start = continuation.tangent_start(length - step)
        assert start is not None
        compress_to(atoms, length - step)
        affine = max_force(atoms)
        atoms.positions = start
        residual[step] = (max_force(atoms), affine)
        atoms.positions = state
        compress_to(atoms, length)
        atoms.positions = state
    assert all(tangent < affine for tangent, affine in residual.values())
    for big, small in ((0.02, 0.01), (0.01, 0.005)):
        assert residual[big][0] / residual[small][0] == pytest.approx(4.0, rel=0.25)
        assert residual[big][1] / residual[small][1] == pytest.approx(2.0, rel=0.25)


def test_largest_force_is_the_ase_criterion():
    forces = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 1.0]])
    assert largest_force(forces) == 5.0


def _kkt(matrix, gradient, p, radius):
    """Moré & Sorensen's characterisation of the global minimiser of g·p + ½ pᵀHp in |p| ≤ Δ: (H + μ)p = −g with
    μ ≥ 0, μ (Δ − |p|) = 0 and H + μ positive semidefinite; returns μ after asserting them."""
    residual = -(gradient + matrix @ p)
    mu = float(residual @ p / (p @ p)) if np.linalg.norm(p) > 0 else 0.0
    np.testing.assert_allclose(matrix @ p + mu * p, -gradient, atol=1e-10 * (1 + np.abs(gradient).max()))
    assert mu >= -1e-12 and np.linalg.norm(p) <= radius * (1 + 1e-10)
    assert mu < 1e-10 or np.linalg.norm(p) == pytest.approx(radius, rel=1e-10)
    assert np.linalg.eigvalsh(matrix + mu * np.eye(len(p)))[0] >= -1e-10
    return mu


@pytest.mark.parametrize("case", ["inside", "boundary", "indefinite", "hard"])
def test_trust_step_is_the_global_minimiser_in_the_ball(case):
    rng = np.random.default_rng(3)
    q = np.linalg.qr(rng.normal(size=(6, 6)))[0]
    values = {"inside": [1.0, 2, 3, 4, 5, 6], "boundary": [1e-3, 2, 3, 4, 5, 6], "indefinite": [-2.0, -1, 0, 1, 2, 3],
              "hard": [-2.0, -1, 0, 1, 2, 3]}[case]
    matrix = q @ np.diag(values) @ q.T
    gradient = q @ rng.normal(size=6) * (0.05 if case == "inside" else 1.0)
    if case == "hard":  # no component along the lowest eigenvector (a saddle's symmetric start)
        gradient -= (q[:, 0] @ gradient) * q[:, 0]
        gradient *= 0.1
    radius = 0.5
    p = trust_step(*np.linalg.eigh(matrix), gradient, radius)
    mu = _kkt(matrix, gradient, p, radius)
    if case == "inside":
        np.testing.assert_allclose(p, -np.linalg.solve(matrix, gradient), atol=1e-12)
        assert mu < 1e-10
    if case == "hard":
        assert mu == pytest.approx(2.0, rel=1e-9) and abs(p @ q[:, 0]) > 0.1


def test_the_model_step_closes_a_gap_and_stops_on_the_contact():
    """One coordinate, a soft spring (k = 1e-3) pulling it with force F = 1e-3 towards a stiff contact
    (k_c = 1) a gap g = 1e-4 away: the minimiser of k p²/2 − F p + k_c max(0, p − g)²/2 is
    p = (F + k_c g)/(k + k_c), on the contact; the Taylor model (no contact) would run to F/k = 1."""
    k, force, stiff, gap = 1e-3, 1e-3, 1.0, 1e-4
    model = contact_model(np.array([-force]), np.array([[k]]), np.array([[1.0]]), np.array([-gap]), np.array([stiff]))
    p, predicted = model_step(*model, 0.5)
    assert p[0] == pytest.approx((force + stiff * gap) / (k + stiff), rel=1e-12)
    assert predicted == pytest.approx(-model_value(p, *model), rel=1e-12) and predicted > 0
    # a touching contact (overlap 1e-4) that a force F = 5e-4 pulls open: E = k p²/2 − F p + k_c max(0, δ − p)²/2,
    # gradient −F − k_c δ and curvature k + k_c at p = 0; the minimiser leaves the contact, p = F/k = 0.5 (the
    # Taylor model's Newton step stops at p = (F + k_c δ)/(k + k_c) ≈ 6e-4, on the contact)
    overlap, pull = 1e-4, 5e-4
    model = contact_model(np.array([-pull - stiff * overlap]), np.array([[k + stiff]]), np.array([[-1.0]]),
                          np.array([overlap]), np.array([stiff]))
    p, _ = model_step(*model, 1.0)
    assert p[0] == pytest.approx(pull / k, rel=1e-9)


def test_the_contact_model_reaches_the_taylor_models_equilibrium():
    """The same equilibrium (energy, free-coordinate radii) with and without the contacts in the model."""
    atoms = _near_hard_state()
    other = atoms.copy()
    other.calc = type(atoms.calc)(**atoms.calc.parameters)
    with_contacts, without = TrustRegion(atoms, logfile=None), TrustRegion(other, logfile=None, contacts=False)
    assert with_contacts.run(fmax=1e-10, steps=500) and without.run(fmax=1e-10, steps=500)
    assert atoms.get_potential_energy() == pytest.approx(other.get_potential_energy(), abs=1e-13)


def test_newton_leaves_the_saddle_it_starts_at():
    """A straight Morse–Witten chain compressed by 10 % is a saddle (the force 4e-7 γD); pseudo-transient Newton
    leaves it along the flow, the force growing 1e4-fold, and converges to a stable buckled state instead of
    stopping after ``patience`` steps (issue 22: FIRE converges there)."""
    atoms = make_system("mw", 10, 0.4)
    compress_to(atoms, 9.0)
    assert max_force(atoms) < 1e-5
    result = relax(atoms, fmax=1e-8)
    assert result.converged and result.fmax < 1e-8
    from ase_bubbles.protocol.stability import lowest_mode

    assert lowest_mode(atoms)[0] > -1e-6
    radial = np.linalg.norm(atoms.positions[:, :2] - cell_axis(atoms), axis=1)
    assert radial.max() > 0.1  # it buckled


@pytest.mark.parametrize("near_hard", [False, True])
def test_carrying_on_to_a_second_tolerance_is_a_fresh_second_run(near_hard):
    """``run(fmax, then=(target, steps))``: the second part is what a new TrustRegion started at the state the
    first part converged to does — the same iterates to the bit, the same count — with no second start
    (the polish of relaxation.polish).  Buckled chains (off the axis: the free basis leaves out the rotation
    about the axis, so it changes from state to state), with the symmetry imposed."""
    if near_hard:
        atoms = _near_hard_state()
    else:
        atoms = make_system("soft", 10, 0.4)
        sweep(atoms, to=8.5, step=0.1)
        compress_to(atoms, 8.4)
    group = branch_group(atoms, 1e-5)
    length, axis = cap_separation(atoms), cell_axis(atoms)
    atoms.positions = group.positions(atoms.positions, length, axis)

    def project(x):
        return group.positions(x, length, axis)
    project.projector = group.projector
    fresh = atoms.copy()
    fresh.calc = type(atoms.calc)(**atoms.calc.parameters)
    first = TrustRegion(fresh, logfile=None, symmetry=project)
    assert first.run(fmax=1e-3, steps=500)
    converged_at, steps = fresh.positions.copy(), first.nsteps
    second = TrustRegion(fresh, logfile=None, symmetry=project)
    assert second.run(fmax=1e-12, steps=50)
    assert second.nsteps > 0  # the first tolerance is not already the second's

    opt = TrustRegion(atoms, logfile=None, symmetry=project)
    assert opt.run(fmax=1e-3, steps=500, then=(1e-12, 50))
    start, before, more, reached = opt.then_result
    assert opt.nsteps == steps and more == second.nsteps and reached
    assert np.array_equal(start, converged_at) and before == max_force(_at(fresh, start))
    assert np.array_equal(atoms.positions, fresh.positions)
    assert largest_force(atoms.get_forces()) < 1e-12


def _at(atoms, positions):
    """A copy of ``atoms`` (its own calculator) at ``positions``."""
    other = atoms.copy()
    other.calc = type(atoms.calc)(**atoms.calc.parameters)
    other.positions = positions
    return other


def test_a_relaxation_polished_in_its_own_run_is_the_relaxation_then_the_polish():
    """relaxation._relax_polished with the polish carried on in the trust region's run: the state and the
    steps of relax() followed by polish() as separate runs."""
    from ase_bubbles.protocol.relaxation import _relax_polished, polish

    atoms = _near_hard_state()
    other = _at(atoms, atoms.positions)
    result = _relax_polished(atoms, 1e-6, "auto", 500, None, None, None, None, {})
    assert result.converged and result.then is not None and result.then[2] > 0
    plain = relax(other, 1e-6, "auto", 500)
    assert plain.converged and plain.then is None
    steps = plain.steps + polish(other, 1e-6)
    assert result.steps == steps
    assert np.array_equal(atoms.positions, other.positions)
