"""The sweep's default path: symmetry kept, canonical modes, the flow's side, one answer on every machine."""

import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ase_bubbles import ideal
from ase_bubbles.calculators.morsewitten import ModelValidityWarning
from ase_bubbles.caps import cell_axis, compress_to, set_cap_separation
from ase_bubbles.protocol.default_path import (branch_group, chirality, impose_symmetry, leave_direction,
                                               symmetric_system)
from ase_bubbles.protocol.relaxation import relax
from ase_bubbles.protocol.stability import hessian, lowest_mode, total_probe
from ase_bubbles.protocol.sweep import sweep
from ase_bubbles.protocol.symmetry import group_of
from ase_bubbles.protocol.transitions import classify_atoms
from ase_bubbles.system import make_system


def _rotation(angle, axis):
    c, s = np.cos(angle), np.sin(angle)
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + s * k + (1 - c) * k @ k


def test_chirality_is_a_pseudoscalar():
    """χ of a helix: unchanged by any rotation and by the reversal i → N−1−i, reversed by a mirror; zero for planar
    chains; for a helix of pitch angle α per bubble, each term is the same, so χ equals one term's normalised value."""
    n, turn, rise = 9, 2 * np.pi / 5, 0.4
    t = np.arange(n)
    helix = np.column_stack([0.5 * np.cos(turn * t), 0.5 * np.sin(turn * t), rise * t])
    chi = chirality(helix)
    b = np.diff(helix, axis=0)
    one = np.dot(b[0], np.cross(b[1], b[2])) / np.prod(np.linalg.norm(b[:3], axis=1))
    assert chi == pytest.approx(one, rel=1e-12) and chi > 0
    rotated = helix @ _rotation(0.7, [0.3, -1.0, 2.0]).T + [1.0, 2.0, 3.0]
    assert chirality(rotated) == pytest.approx(chi, rel=1e-12)
    assert chirality(helix[::-1]) == pytest.approx(chi, rel=1e-12)
    assert chirality(helix * [1, -1, 1]) == pytest.approx(-chi, rel=1e-12)
    for label in ("zipper", "doublet"):
        assert abs(chirality(ideal.build(label, 10))) < 1e-12
    assert chirality(ideal.twisted_zipper(10, twist=0.2)) != pytest.approx(0.0, abs=1e-3)


def _straight(n=6):
    pos = ideal.straight_chain(n)
    return pos, float(pos[:, 2].max() + 0.5)


def test_a_symmetry_breaking_mode_gives_the_canonical_image_whatever_the_eigensolver_returns():
    """The straight chain's buckling modes are a degenerate pair (zig-zag in x, in y), each odd under the
    half turn: every vector of the pair, either sign, gives the same direction to leave along, and the
    decision names the symmetry lost; the group kept is the mode's stabiliser (a subgroup: closed)."""
    pos, length = _straight()
    group = group_of(pos, length, (0.0, 0.0))
    zigzag = (-1.0) ** np.arange(6)
    directions = []
    for angle in (0.0, 0.4, 1.3, np.pi / 2, 2.9):
        v = np.zeros_like(pos)
        v[:, 0], v[:, 1] = np.cos(angle) * zigzag, np.sin(angle) * zigzag
        for sign in (1, -1):
            direction, kept, decision = leave_direction(sign * v, group, pos, pos, length, -1e-3)
            directions.append(direction)
            assert decision.kind == "symmetry broken" and "rotation 180°" in decision.detail
            assert decision.margin > 1e-3
            assert kept.order < group.order and kept.contains(kept)
            for matrix, perm in zip(kept.matrices, kept.perms):  # the direction is even under what is kept
                image = np.empty_like(direction)
                image[perm] = direction @ matrix.T
                assert np.allclose(image, direction, atol=1e-12)
    assert np.abs(np.array(directions) - directions[0]).max() < 1e-12


def test_an_even_mode_is_left_on_the_predictors_side():
    """A mode even under the state's symmetry (the axial breathing of the straight chain): its two sides are
    different states, and the state is left on the side where the relaxation came from; with the predictor on
    the saddle's stable manifold (no component along the mode) the canonical side, recorded as a tie."""
    pos, length = _straight()
    group = group_of(pos, length, (0.0, 0.0))
    breathing = np.zeros_like(pos)
    breathing[:, 2] = np.linspace(-1, 1, 6) ** 3
    for sign in (1, -1):
        predictor = pos + sign * 0.01 * breathing
        direction, kept, decision = leave_direction(breathing, group, predictor, pos, length, -1e-3)
        assert decision.kind == "side of the predictor" and kept.order == group.order
        assert np.sign(np.vdot(direction, breathing)) == sign
    direction, _, decision = leave_direction(-breathing, group, pos, pos, length, -1e-3)
    assert decision.kind == "canonical side"
    assert np.allclose(leave_direction(breathing, group, pos, pos, length, -1e-3)[0], direction)


def test_symmetry_is_imposed_only_where_the_system_has_it():
    """The trap and flat caps: the chain's group; gravity, glued bubbles or slanted caps break it: nothing imposed."""
    from ase_bubbles.gravity import Gravity

    atoms = make_system("soft", 6, 0.4)
    assert symmetric_system(atoms) and branch_group(atoms).order > 1
    assert branch_group(atoms, 0.0) is None
    atoms.set_constraint([*atoms.constraints, Gravity(0.1)])
    assert not symmetric_system(atoms) and branch_group(atoms) is None
    slanted = make_system("soft", 6, 0.4, caps={"bottom": {"angle": 5.0, "azimuth": 0.0}, "top": "flat"})
    assert not symmetric_system(slanted)


@pytest.mark.slow
def test_a_symmetric_branch_stays_symmetric_to_round_off_until_its_pitchfork():
    """MW N = 10, k/γ = 0.4: every recorded state of the straight chain lies on the axis to 1e-13 D, every state of
    the planar buckled chain and the doublet keeps its mirror plane to 1e-12 D (found at that tolerance), and the
    recorded decisions are the pitchforks that break them — each within a step of a located bifurcation."""
    atoms = make_system("mw", 10, 0.4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelValidityWarning)
        result = sweep(atoms, to=7.5, step=0.05, bifurcation_tol=1e-6)
    axis = cell_axis(atoms)
    for length, x, label in zip(result.length, result.positions, result.structure):
        if label == "straight":
            assert np.abs(x[:, :2] - axis).max() < 1e-13
        elif label in ("buckled", "doublet"):
            names = group_of(x, length, axis, tol=1e-12).names
            assert any(n.startswith("mirror") and "reversal" not in n for n in names), (length, names)
    decisions = result.data["decision_length"]
    assert set(result.data["decision_kind"]) == {"symmetry broken"}
    for at in decisions:
        assert np.min(np.abs(result.data["bifurcation_length"] - at)) < 0.05 + 1e-9, (at, result.bifurcation_length)


def _flow_outcome(atoms, predictor):
    """The state the overdamped flow ẋ = F reaches from ``predictor``, integrated here independently of the
    package's own flow (Radau, tight tolerances, then Newton to 1e-10 with no symmetry imposed)."""
    probe = total_probe(atoms)

    def jacobian(t, y):
        atoms.positions = y.reshape(-1, 3)
        return -hessian(atoms)
    path = solve_ivp(lambda t, y: probe(y.reshape(-1, 3))[1].ravel(), (0.0, 2e4), predictor.ravel(),
                     method="Radau", jac=jacobian, rtol=1e-8, atol=1e-11)
    atoms.positions = path.y[:, -1].reshape(-1, 3)
    assert relax(atoms, fmax=1e-10, optimizer="newton").converged
    return classify_atoms(atoms).label, atoms.positions.copy()


@pytest.mark.slow
def test_at_the_end_turn_fold_the_path_lands_where_the_flow_does():
    """MW N = 10, k/γ = 0.4: the zipper's second end turns at a fold (L = 5.4777 D); from the predictor at
    L = 5.45 two stable states are reachable — the achiral state with the ends turned in opposite senses and
    the chiral twisted zipper.  Newton from a stale Jacobian lands in the twisted one; the default path keeps
    the state the relaxation flow reaches (integrated here independently), the achiral one, as the paper's
    route has it."""
    atoms = make_system("mw", 10, 0.4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelValidityWarning)
        result = sweep(atoms, to=5.45, step=0.05)
        path_label = result.structure[-1]
        atoms.positions = result.positions[-2]
        set_cap_separation(atoms, 5.5)
        compress_to(atoms, 5.45)
        label, x = _flow_outcome(atoms, atoms.positions.copy())
    assert label == path_label == "inhomogeneous"
    assert abs(chirality(x)) < 1e-6 and abs(chirality(result.positions[-1])) < 1e-6
    axis = cell_axis(atoms)
    from ase_bubbles.protocol.symmetry import equivalent_distance

    assert equivalent_distance(x, result.positions[-1], 5.45, axis) < 1e-5


def _homogeneous_sequence(labels):
    out = []
    for label in labels:
        if label != "inhomogeneous" and (not out or out[-1] != label):
            out.append(label)
    return out


@pytest.fixture(scope="module")
def before_end_turn():
    """MW N = 10, k/γ = 0.4 swept (default settings) to L = 5.60, above the zipper's second end turn."""
    atoms = make_system("mw", 10, 0.4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelValidityWarning)
        result = sweep(atoms, to=5.6, step=0.05)
    return atoms, result.positions[-1].copy()


@pytest.mark.slow
def test_default_path_is_the_same_for_every_optimizer_and_step(before_end_turn):
    """From L = 5.60 to 4.00 (the end turn at 5.48, the 2-2-0-A jump near 5.15 and the 3-2-1 → 2-2-0-B change
    near 4.1) newton, FIRE and BFGS record the same labels at ΔL = 0.05 and at 0.02, and the homogeneous
    structures are the paper's: 2-2-0-A, 3-2-1, 2-2-0-B."""
    atoms, positions = before_end_turn
    sequences = []
    for step in (0.05, 0.02):
        runs = {}
        for name in ("newton", "fire", "bfgs"):
            atoms.positions = positions
            set_cap_separation(atoms, 5.6)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ModelValidityWarning)
                runs[name] = sweep(atoms, to=4.0, step=step, optimizer=name)
        for name, result in runs.items():
            assert result.converged.all(), name
            assert list(result.structure) == list(runs["newton"].structure), (step, name)
            np.testing.assert_allclose(result.energy, runs["newton"].energy, rtol=0, atol=1e-9)
        sequences.append(_homogeneous_sequence(runs["newton"].structure))
    assert sequences[0] == sequences[1] == ["2-2-0-A", "3-2-1", "2-2-0-B"], sequences


@pytest.mark.slow
def test_the_soft_sphere_open_case_at_4_05_is_the_same_for_every_optimizer():
    """Soft N = 10, k/k_b = 0.4, L = 4.05 (docs/structures.md's former open case: the path depended on the
    optimiser): newton, FIRE, BFGS and LBFGS record the same labels from 4.30 to 3.90."""
    atoms = make_system("soft", 10, 0.4)
    sweep(atoms, to=4.3, step=0.05)
    start = atoms.positions.copy()
    labels = {}
    for name in ("newton", "fire", "bfgs", "lbfgs"):
        atoms.positions = start
        set_cap_separation(atoms, 4.3)
        result = sweep(atoms, to=3.9, step=0.05, optimizer=name)
        assert result.converged.all(), name
        labels[name] = list(result.structure)
    assert all(value == labels["newton"] for value in labels.values()), labels


_HARNESS = """
import json, sys, warnings
import numpy as np
warnings.simplefilter("ignore")
from ase_bubbles import make_system, sweep
model, n, k, to, step, seed = json.loads(sys.argv[1])
atoms = make_system(model, n, k)
if seed is not None:
    atoms.positions += 1e-10 * np.random.default_rng(seed).standard_normal(atoms.positions.shape)
r = sweep(atoms, to=to, step=step, transition_tol=0.002)
print(json.dumps({"labels": [str(s) for s in r.structure], "transitions": r.data["transition_length"].tolist()}))
"""


def _openblas():
    """Is numpy's BLAS OpenBLAS (whose kernel ``OPENBLAS_CORETYPE`` selects)?"""
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return "openblas" in json.dumps(np.show_config(mode="dicts")).lower()
    return any(info.get("internal_api") == "openblas" for info in threadpool_info())


def _harness_run(case, seed=None, kernel=None):
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    if kernel is not None:
        env["OPENBLAS_CORETYPE"] = kernel
    done = subprocess.run([sys.executable, "-c", _HARNESS, json.dumps([*case, seed])], env=env, capture_output=True,
                          text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.slow
@pytest.mark.parametrize("case", [("soft", 10, 0.1, 4.9, 0.05), ("mw", 10, 0.05, 3.8, 0.05)],
                         ids=["soft-k0.1", "mw-k0.05"])
def test_the_path_does_not_move_with_round_off(case):
    """The perturbation harness: the sweep repeated with its start moved by 1e-10 D (two seeds) and, where the
    BLAS is OpenBLAS, under two other kernels, records the same label at every step and the same transitions
    (to their 0.002 D tolerance) as the plain run.  (These two cases changed labels with the kernel before the
    default path's rules; benchmarks/reproducibility.py runs the full list and both diagrams.)"""
    reference = _harness_run(case)
    runs = [_harness_run(case, seed=seed) for seed in (1, 2)]
    if _openblas():
        runs += [_harness_run(case, kernel=kernel) for kernel in ("SandyBridge", "Prescott")]
    for run in runs:
        assert run["labels"] == reference["labels"]
        assert len(run["transitions"]) == len(reference["transitions"])
        assert np.allclose(run["transitions"], reference["transitions"], atol=0.002 + 1e-12)
