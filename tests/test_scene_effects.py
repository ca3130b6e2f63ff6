"""Each effect of a scene alone against an analytic case, and energy–force consistency of every term.

Units: lengths in D, forces in k_b·D (soft) or γD (MW); MW kernel values in R and γR.
"""

import math

import numpy as np
import pytest
from ase.calculators.fd import calculate_numerical_forces

from ase_bubbles.caps import cell_axis
from ase_bubbles.calculators import MorseWitten, SoftSpheres
from ase_bubbles.chain import make_chain
from ase_bubbles.gravity import Gravity
from ase_bubbles.ideal import BC_RADIUS, BC_RISE, boerdijk_coxeter
from ase_bubbles.kernels import contacts as ct
from ase_bubbles.kernels import morse_witten as mw
from ase_bubbles.kernels import softspheres as ks
from ase_bubbles.pins import GluedBubbles
from ase_bubbles.protocol.stability import hessian
from ase_bubbles.protocol.relaxation import relax
from ase_bubbles.trap import RadialConfinement
from ase_bubbles.walls import cap_normal

SLANT = {"bottom": {"angle": 20.0, "azimuth": 35.0}, "top": {"angle": 12.0, "azimuth": 200.0}}


def single(calc, position, length=6.0, constraints=()):
    """One bubble at ``position`` (relative to the axis, z from the bottom cap)."""
    atoms = make_chain(1, length=length)
    atoms.positions[0] = [*(cell_axis(atoms) + position[:2]), position[2]]
    atoms.calc = calc
    atoms.set_constraint(list(constraints))
    return atoms


@pytest.mark.parametrize("model", ["soft", "mw"])
def test_bubble_on_a_slanted_cap_relaxes_to_the_analytic_equilibrium(model):
    # gravity g along −z and a trap k hold one bubble on a cap tilted by α towards φ:
    # f n + g(0, 0, −1) − k r = 0  =>  f = g / cos α,  r = (f sin α / k)(cos φ, sin φ)
    alpha, phi, g, k = 20.0, 35.0, 0.02, 0.3
    caps = {"bottom": {"angle": alpha, "azimuth": phi}, "top": "none"}
    calc = SoftSpheres(caps=caps) if model == "soft" else MorseWitten(caps=caps, forces="gradient", validity="ignore")
    atoms = single(calc, [0.0, 0.0, 0.45])      # touching: BFGS needs curvature in every direction
    atoms.set_constraint([RadialConfinement(k, cell_axis(atoms)), Gravity(g)])
    assert relax(atoms, fmax=1e-10, optimizer="bfgs", max_steps=2000).converged
    n = cap_normal("bottom", alpha, phi)
    f = g / n[2]
    r = f * math.sqrt(1 - n[2] ** 2) / k * np.array([math.cos(math.radians(phi)), math.sin(math.radians(phi))])
    # distance from the cap: soft d/2 − f/k_w; MW h = R(1 + s(f)) with f in γR = 2 f(γD)
    h = 0.5 - f if model == "soft" else 0.5 * (1.0 + float(mw.self_term(2 * f)))
    y = atoms.positions[0] - [*cell_axis(atoms), 0.0]
    np.testing.assert_allclose(y[:2], r, atol=1e-8)
    np.testing.assert_allclose(y @ n, h, atol=1e-8)
    np.testing.assert_allclose(atoms.calc.results["cap_forces"], [f, 0.0], rtol=1e-7, atol=1e-12)
    assert atoms.calc.results["contacts"].tolist() == [1]


@pytest.mark.parametrize("model", ["soft", "mw"])
def test_cap_force_is_normal_to_a_slanted_cap_and_obeys_the_contact_law(model):
    alpha, phi, h = 25.0, -60.0, 0.47          # centre-to-plane distance h in D
    n = cap_normal("top", alpha, phi)
    calc = (SoftSpheres(k_w=2.0, caps={"top": {"angle": alpha, "azimuth": phi}}) if model == "soft"
            else MorseWitten(caps={"top": {"angle": alpha, "azimuth": phi}}))
    length = 4.0
    atoms = single(calc, [0.3, -0.2, 0.0], length=length)
    pivot = np.array([*cell_axis(atoms), length])
    atoms.positions[0] += (h - (atoms.positions[0] - pivot) @ n) * n   # put it at distance h
    force = atoms.get_forces()[0]
    magnitude = atoms.calc.results["cap_forces"][1]
    np.testing.assert_allclose(force, magnitude * n, atol=1e-13)
    if model == "soft":
        assert magnitude == pytest.approx(2.0 * (0.5 - h), rel=1e-12)
    else:  # one wall contact: −s(f) = o = 1 − h in R units, f in γR
        f_r = 2.0 * magnitude
        assert -mw.self_term(f_r) == pytest.approx(1.0 - 2.0 * h, rel=1e-9)
        assert atoms.calc.results["contact_pairs"].tolist() == [[0, -2]]


def test_mw_bubble_against_the_cylinder_obeys_the_single_contact_law():
    d_c, r = 1.3, 0.2                          # wall distance D_c/2 − r = 0.45 D
    atoms = single(MorseWitten(cylinder_diameter=d_c), [r * math.cos(1.0), r * math.sin(1.0), 3.0])
    force = atoms.get_forces()[0]
    res = atoms.calc.results
    f_r = 2.0 * res["wall_force"]
    assert f_r > 0 and -mw.self_term(f_r) == pytest.approx(1.0 - 2.0 * (0.5 * d_c - r), rel=1e-9)
    np.testing.assert_allclose(force, -res["wall_force"] * np.array([math.cos(1.0), math.sin(1.0), 0]), atol=1e-13)
    assert res["contacts"].tolist() == [1] and res["contact_pairs"].tolist() == [[0, -3]]
    np.testing.assert_array_equal(res["cap_forces"], [0.0, 0.0])


def test_soft_sphere_cylinder_overlap_is_radial():
    d_c, r = 1.6, 0.45
    atoms = single(SoftSpheres(k_w=3.0, cylinder_diameter=d_c), [0.0, -r, 3.0])
    delta = r + 0.5 - 0.5 * d_c
    np.testing.assert_allclose(atoms.get_forces()[0], [0.0, 3.0 * delta, 0.0], atol=1e-14)
    assert atoms.get_potential_energy() == pytest.approx(1.5 * delta**2, rel=1e-12)
    assert atoms.calc.results["wall_force"] == pytest.approx(3.0 * delta)


def test_trap_and_gravity_energy_and_forces():
    k, g = 0.7, 0.05
    direction = np.array([0.6, 0.0, -0.8])
    atoms = make_chain(3, length=9.0, perturbation=0.3, seed=2)   # spaced: no overlaps
    atoms.calc = SoftSpheres()
    axis = cell_axis(atoms)
    atoms.set_constraint([RadialConfinement(k, axis), Gravity(g, direction)])
    rel = atoms.positions[:, :2] - axis
    expected_energy = 0.5 * k * (rel**2).sum() - g * (atoms.positions @ direction).sum()
    expected = np.zeros((3, 3))
    expected[:, :2] = -k * rel
    expected += g * direction
    assert atoms.calc.get_potential_energy(atoms) == 0.0
    assert atoms.get_potential_energy() == pytest.approx(expected_energy, rel=1e-13)
    np.testing.assert_allclose(atoms.get_forces(), expected, atol=1e-14)


def test_vertical_column_carries_the_weight_above():
    # exactly straight column on the bottom cap (top cap absent), gravity −z:
    # pair (i, i+1) overlaps by (N − 1 − i) g / k_b, the cap by N g / k_w
    n, g, k_w = 6, 0.01, 2.0
    atoms = make_chain(n, length=n - 0.1)      # overlapping start (the top cap is absent)
    atoms.calc = SoftSpheres(k_w=k_w, caps={"top": "none"})
    atoms.set_constraint([RadialConfinement(0.5, cell_axis(atoms)), Gravity(g)])
    assert relax(atoms, fmax=1e-12, optimizer="bfgs", max_steps=500).converged
    z = atoms.positions[:, 2]
    np.testing.assert_allclose(1.0 - np.diff(z), g * np.arange(n - 1, 0, -1), atol=1e-10)
    assert 0.5 - z[0] == pytest.approx(n * g / k_w, abs=1e-10)
    np.testing.assert_allclose(atoms.calc.results["cap_forces"], [n * g, 0.0], atol=1e-10)


def test_ideal_three_spiral_fits_exactly_inside_its_cylinder():
    # Boerdijk–Coxeter helix: centre radius 3√3/10, so it fills D_c/d = 1 + 2·3√3/10 = 2.0392
    d_c = 1.0 + 2.0 * BC_RADIUS
    assert d_c == pytest.approx(2.039, abs=3e-4)
    pos = boerdijk_coxeter(20, ends="helix")
    r = np.linalg.norm(pos[:, :2], axis=1)
    np.testing.assert_allclose(r + 0.5, 0.5 * d_c, atol=1e-12)
    e, _, load, contacts = ks.cylinder_overlaps(pos, np.full(20, 0.5), np.zeros(2), d_c + 1e-9)
    assert e == 0.0 and load == 0.0 and contacts.sum() == 0
    assert ks.cylinder_overlaps(pos, np.full(20, 0.5), np.zeros(2), d_c - 1e-6)[3].sum() == 20


def test_soft_spheres_in_a_cylinder_of_2039_return_to_the_three_spiral():
    # a perturbed 3-2-1 helix squeezed slightly by the caps in a hard cylinder D_c/d = 2.039,
    # no trap: it relaxes back to the densest packing, spacing 1/√10 per sphere, touching
    # the wall and its neighbours i±1, i±2, i±3
    n, d_c = 18, 2.039
    pos = boerdijk_coxeter(n, ends="helix")
    length = pos[:, 2].max() + 0.5 - 0.01
    atoms = make_chain(n, length=length)
    atoms.positions = pos + [*cell_axis(atoms), 0.0]
    atoms.positions += np.random.default_rng(3).normal(0, 0.02, (n, 3))
    atoms.calc = SoftSpheres(k_b=1.0, cylinder_diameter=d_c)
    assert relax(atoms, fmax=1e-9, optimizer="bfgs", max_steps=4000).converged
    z = np.sort(atoms.positions[:, 2])
    np.testing.assert_allclose(np.diff(z)[3:-3], BC_RISE, atol=3e-3)
    r = np.linalg.norm(atoms.positions[:, :2] - cell_axis(atoms), axis=1)
    middle = np.argsort(atoms.positions[:, 2])[3:-3]
    assert np.all(r[middle] + 0.5 > 0.5 * d_c)                       # every middle sphere on the wall
    pairs = atoms.calc.results["contact_pairs"]
    order = np.argsort(np.argsort(atoms.positions[:, 2]))
    gaps = np.sort(np.abs(order[pairs[:, 0]] - order[pairs[:, 1]]))
    assert set(gaps.tolist()) == {1, 2, 3}


def loaded_cluster(calc, seed=0, n=6):
    atoms = make_chain(n, length=0.9 * n, perturbation=0.15, seed=seed)
    atoms.calc = calc
    atoms.set_constraint([RadialConfinement(0.4, cell_axis(atoms)), Gravity(0.03, [0.0, 0.6, -0.8])])
    return atoms


@pytest.mark.parametrize("law", ["hooke", "hertz"])
def test_soft_energy_force_and_hessian_consistency_of_every_wall_term(law):
    atoms = loaded_cluster(SoftSpheres(law=law, k_w=1.5, caps=SLANT, cylinder_diameter=1.25))
    forces = atoms.get_forces()
    res = atoms.calc.results
    assert res["cap_forces"].min() > 0 and res["wall_force"] > 0     # every term is loaded
    np.testing.assert_allclose(forces, calculate_numerical_forces(atoms, eps=1e-6), atol=1e-7)
    analytic = hessian(atoms)
    x0 = atoms.positions.copy()
    numeric = np.empty_like(analytic)
    for a in range(x0.size):
        dx = np.zeros(x0.size)
        dx[a] = 1e-6
        atoms.positions = x0 + dx.reshape(x0.shape)
        fp = atoms.get_forces().ravel()
        atoms.positions = x0 - dx.reshape(x0.shape)
        numeric[:, a] = (atoms.get_forces().ravel() - fp) / 2e-6
    atoms.positions = x0
    np.testing.assert_allclose(analytic, numeric, atol=2e-6)


def test_mw_gradient_forces_are_the_exact_gradient_with_slanted_caps_and_cylinder():
    atoms = loaded_cluster(MorseWitten(forces="gradient", caps=SLANT, cylinder_diameter=1.3,
                                       validity="ignore"), seed=4)
    forces = atoms.get_forces()
    res = atoms.calc.results
    walls = set(res["contact_pairs"][res["contact_pairs"][:, 1] < 0, 1].tolist())
    assert walls == {-1, -2, -3}                                       # both caps and the wall touched
    np.testing.assert_allclose(forces, calculate_numerical_forces(atoms, eps=1e-6), atol=1e-7)


@pytest.mark.parametrize("model", ["soft", "mw"])
def test_force_balance_with_slanted_caps(model):
    # Σ calculator forces = F_bottom n_bottom + F_top n_top (caps carry normal forces only)
    calc = SoftSpheres(caps=SLANT) if model == "soft" else MorseWitten(caps=SLANT, validity="ignore")
    atoms = loaded_cluster(calc, seed=5)
    atoms.set_constraint()
    total = atoms.get_forces().sum(axis=0)
    f_b, f_t = atoms.calc.results["cap_forces"]
    assert min(f_b, f_t) > 0
    expected = f_b * cap_normal("bottom", 20.0, 35.0) + f_t * cap_normal("top", 12.0, 200.0)
    np.testing.assert_allclose(total, expected, atol=1e-12)


def test_cylinder_per_bubble_planes_enter_the_exact_solve_like_fixed_planes():
    # a bubble's tangent plane given as a fixed wall gives the same forces as the cylinder
    y = np.array([[0.85, 0.5, 1.2], [-0.7, -0.7, 2.75]])
    bw = ct.cylinder_walls(y, 1.95)
    caps = ct.cap_walls(3.7)
    sol = ct.solve_contacts(y, caps, bubble_walls=bw)
    tangent = np.stack([bw.normals[0] * bw.offsets[0][:, None], bw.normals[0]], axis=1)
    fixed = ct.solve_contacts(y, np.concatenate([caps, tangent]))
    np.testing.assert_allclose(sol.centre_forces(), fixed.centre_forces(), atol=1e-14)
    assert sol.wall_loads[2] == pytest.approx(fixed.wall_loads[2:].sum(), rel=1e-13)
    assert sol.forces.max() > 0.05


def test_glued_bubbles_are_not_degrees_of_freedom_and_follow_their_cap():
    atoms = make_chain(5, length=4.8, perturbation=0.05, seed=1)
    atoms.calc = SoftSpheres()
    glue = GluedBubbles([0, 4], atoms.positions[[0, 4]], top=[False, True], length=4.8)
    atoms.set_constraint([RadialConfinement(0.4, cell_axis(atoms)), glue])
    assert np.all(atoms.get_forces()[[0, 4]] == 0.0)
    h = atoms.calc.hessian(atoms).reshape(5, 3, 5, 3)
    assert np.abs(h).max() > 0.1
    assert np.all(h[[0, 4]] == 0.0) and np.all(h[:, :, [0, 4]] == 0.0)
    atoms.cell[2, 2] = 4.5
    new = atoms.positions + 0.1
    atoms.set_positions(new)
    np.testing.assert_allclose(atoms.positions[0], glue.anchors[0])
    np.testing.assert_allclose(atoms.positions[4], glue.anchors[1] - [0, 0, 0.3])
    np.testing.assert_allclose(atoms.positions[1:4], new[1:4])
    assert glue.todict()["name"] == "FixAtoms"                            # readable back by ASE
    shuffled = atoms[[4, 2, 0]]
    moved = shuffled.constraints[-1]
    assert moved.index.tolist() == [0, 2] and moved.top.tolist() == [True, False]


def test_absent_effects_cost_nothing(monkeypatch):
    # no cylinder: the cylinder term is never evaluated; flat caps: no plane search; MW: no per-bubble walls
    def boom(*args, **kwargs):
        raise AssertionError("an absent effect was computed")

    monkeypatch.setattr("ase_bubbles.calculators.softspheres.cylinder_overlaps", boom)
    monkeypatch.setattr(ks, "plane_overlaps", boom)
    atoms = loaded_cluster(SoftSpheres())
    atoms.get_forces()
    seen = []
    solve = ct.solve_contacts
    monkeypatch.setattr(ct, "solve_contacts", lambda *a, **kw: seen.append(kw["bubble_walls"]) or solve(*a, **kw))
    atoms = loaded_cluster(MorseWitten(validity="ignore"))
    atoms.get_forces()
    assert seen == [None]


def test_contact_solve_from_a_warm_start_whose_contacts_all_open():
    # a chain that has just come apart (e.g. a column folding freely in a cylinder): every
    # contact is sent to its bound f = 0 in the first Newton step, leaving nothing to solve
    y = np.zeros((3, 3))
    y[:, 2] = [1.001, 3.0012, 5.0014]
    sol = ct.solve_contacts(y, ct.cap_walls(6.003), warm_start={(0, 1): 1e-4, (1, 2): 1e-4})
    assert sol.converged and np.all(sol.forces == 0.0) and sol.energy == 0.0
