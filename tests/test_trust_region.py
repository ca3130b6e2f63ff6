"""TrustRegion (Newton on the energy in SciPy's trust-exact) and the branch tangent of the continuation."""

import numpy as np
import pytest

from ase_bubbles.caps import cap_separation, cell_axis, compress_to
from ase_bubbles.protocol.continuation import Continuation
from ase_bubbles.protocol.default_path import branch_group
from ase_bubbles.protocol.optimize import PseudoTransient, TrustRegion, largest_force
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
