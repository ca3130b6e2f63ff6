"""The exact Morse–Witten contact solve against analytic results (docs/theory.md: The contact problem to Hard cases).

Units: R = 1, forces γR, energies γR².  Reference values are computed here from
the law (morse_witten) or closed forms, never from the solver's own internals.
"""

import time

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st
from scipy.special import lambertw

from ase_bubbles.kernels import compiled
from ase_bubbles.kernels import contacts as ct
from ase_bubbles.kernels import morse_witten as mw

PI = np.pi


def straight_chain(m, f):
    """Centres and cap separation (R) of an m-bubble chain carrying force f."""
    delta = (f / (4 * PI)) * np.log(8 * PI / f)
    z = (1 - delta) * (2 * np.arange(m) + 1)
    return np.c_[np.zeros(m), np.zeros(m), z], 2 * m * (1 - delta)


def pairwise_min(y):
    d = np.linalg.norm(y[:, None] - y[None], axis=-1)
    return d[np.triu_indices(len(y), 1)].min()


def random_cluster(seed, m, d_min=1.8):
    """Compressed, buckled line of m bubbles between caps (R units), centre
    distances ≥ d_min (rejection sampling)."""
    rng = np.random.default_rng(seed)
    while True:
        a = rng.uniform(0.6, 0.97)
        y = np.c_[rng.normal(scale=0.6, size=(m, 2)), a * (2 * np.arange(m) + 1)]
        y[:, 2] += rng.uniform(-0.05, 0.05, m)
        length = y[:, 2].max() + rng.uniform(0.92, 1.0)
        y[:, 2] = np.maximum(y[:, 2], rng.uniform(0.92, 1.0))
        if m < 2 or pairwise_min(y) >= d_min:
            return y, length


def independent_gaps(sol, y, walls):
    """Surface gaps along every centre line (all pairs, not only candidates),
    from mw.self_term / mw.green_cos and the solved forces."""
    walls = np.asarray(walls, float)
    contacts = {}          # bubble -> list of (direction, force, key)
    for (m, i), f, u in zip(sol.pairs, sol.forces, sol.geometry.direction):
        contacts.setdefault(m, []).append((u, f, (m, i)))
        if i >= 0:
            contacts.setdefault(i, []).append((-u, f, (m, i)))

    def x(m, u, key):       # displacement of bubble m in direction u
        out = 0.0
        for v, f, k in contacts.get(m, []):
            out += mw.self_term(f) if k == key else -mw.green_cos(min(u @ v, 1 - 1e-12)) * f
        return out

    gaps = {}
    for m in range(len(y)):
        for i in range(m + 1, len(y)):
            d = y[i] - y[m]
            r = np.linalg.norm(d)
            gaps[(m, i)] = r - 2 - x(m, d / r, (m, i)) - x(i, -d / r, (m, i))
        for w, (p, n) in enumerate(walls):
            gaps[(m, -1 - w)] = (y[m] - p) @ n - 1 - x(m, -n, (m, -1 - w))
    return gaps


def energy_by_bubble(sol, n_bubbles):
    """Σ_m E_bubble from mw.bubble_energy (docs/theory.md: Energy), bubble by bubble."""
    total = 0.0
    for m in range(n_bubbles):
        f, u = [], []
        for (a, b), fc, dc in zip(sol.pairs, sol.forces, sol.geometry.direction):
            if a == m:
                f.append(fc), u.append(dc)
            elif b == m:
                f.append(fc), u.append(-dc)
        if f:
            total += mw.bubble_energy(np.array(f), np.array(u))
    return total


def solve_or_skip(y, walls, **kw):
    try:
        return ct.solve_contacts(y, walls, **kw)
    except (ct.IllPosedContactsError, ct.ModelValidityError):
        assume(False)


# --- straight chain (docs/theory.md: Analytic results) -------------------------------------------

@pytest.mark.parametrize("m", [1, 2, 5, 12])
@pytest.mark.parametrize("f", [1e-6, 0.01, 0.2, 1.0])     # 1e-6: towards hard spheres
def test_straight_chain_forces_energy_points(m, f):
    y, length = straight_chain(m, f)
    sol = ct.solve_contacts(y, ct.cap_walls(length))
    loaded = sol.forces > 0
    assert loaded.sum() == m + 1
    assert np.allclose(sol.forces[loaded], f, rtol=1e-9)
    assert sol.energy == pytest.approx(m * f**2 / (4 * PI) * (np.log(8 * PI / f) - 0.5), rel=1e-9)
    assert sol.bubble_energies.sum() == pytest.approx(sol.energy, rel=1e-12)
    assert np.allclose(sol.wall_loads, f, rtol=1e-9)
    for mode in ("contact", "gradient"):
        assert np.abs(sol.centre_forces(mode)).max() < 1e-12   # balanced
    bb = sol.pairs[:, 1] >= 0
    assert np.allclose(sol.p[bb], 0.5, atol=1e-12)
    wall_pts = sol.points[~bb][:, 2]
    assert np.allclose(np.sort(wall_pts), [0.0, length], atol=1e-12)


@pytest.mark.parametrize("m", [3, 10])
@pytest.mark.parametrize("l_over_d", [0.99, 0.93, 0.85])
def test_straight_chain_force_from_length(m, l_over_d):
    """L/D = M[1 − Δ(f)]  ⇒  f = −4πΔ/W₋₁(−Δ/2)."""
    length = 2 * m * l_over_d                      # R units: L_R = 2 L/D
    delta = 1 - l_over_d
    f_ref = float(-4 * PI * delta / lambertw(-delta / 2, -1).real)
    y = np.c_[np.zeros(m), np.zeros(m), length / (2 * m) * (2 * np.arange(m) + 1)]
    sol = ct.solve_contacts(y, ct.cap_walls(length))
    assert np.allclose(sol.forces[sol.forces > 0], f_ref, rtol=1e-9)
    assert sol.energy == pytest.approx(mw.chain_energy(f_ref, m), rel=1e-9)

    def e_relaxed(l):  # equally spaced centres are the equilibrium by symmetry
        yy = np.c_[np.zeros(m), np.zeros(m), l / (2 * m) * (2 * np.arange(m) + 1)]
        return ct.solve_contacts(yy, ct.cap_walls(l)).energy

    h = 1e-5
    assert (e_relaxed(length + h) - e_relaxed(length - h)) / (2 * h) == \
        pytest.approx(-f_ref, rel=1e-7)

    def e_fixed(l):    # only the top cap moves: dE/dL = −(its load)
        return ct.solve_contacts(y, ct.cap_walls(l)).energy

    assert (e_fixed(length + h) - e_fixed(length - h)) / (2 * h) == \
        pytest.approx(-sol.wall_loads[1], rel=1e-7)


def test_long_chain_uses_band_path_and_scales_linearly():
    f = 0.2
    times = {}
    for m in (250, 1000):
        y, length = straight_chain(m, f)
        sol = ct.solve_contacts(y + 1e-3 * np.sin(np.arange(m))[:, None] * [0, 0, 1],
                                ct.cap_walls(length))
        assert sol.converged
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            sol = ct.solve_contacts(y, ct.cap_walls(length), warm_start=sol)
            best = min(best, time.perf_counter() - t0)
        times[m] = best
        assert np.allclose(sol.forces[sol.forces > 0], f, rtol=1e-9)
        assert sol.energy == pytest.approx(mw.chain_energy(f, m), rel=1e-9)
    assert times[1000] / times[250] < 10          # linear: 4, quadratic: 16


# --- coordination (docs/theory.md: Analytic results) and bending (Energy) ------------------------------

def _icosahedron():
    p = (1 + 5**0.5) / 2
    v = np.array([[0, s1, s2 * p] for s1 in (1, -1) for s2 in (1, -1)], float)
    v = np.concatenate([v, np.roll(v, 1, axis=1), np.roll(v, 2, axis=1)])
    return v / np.linalg.norm(v, axis=1)[:, None]


def walls_towards(u, h):
    """Walls at distance h from the origin, touched in directions u."""
    return np.stack([h * u, -u], axis=1)


@pytest.mark.parametrize("z, u, c_z, tol", [
    (2, np.array([[0, 0, 1.0], [0, 0, -1]]), 0.0, 1e-12),
    (4, np.array([[1, 1, 1.0], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / 3**0.5, -1.4055, 5e-5),
    (6, np.concatenate([np.eye(3), -np.eye(3)]), -2.0, 1e-12),
    (12, _icosahedron(), -2.848, 5e-4),
])
@pytest.mark.parametrize("h", [0.995, 0.97])  # δ_max(z = 12) ≈ 0.043
def test_coordination_indentation_from_the_solver(z, u, c_z, tol, h):
    sol = ct.solve_contacts(np.zeros((1, 3)), walls_towards(u, h))
    f = sol.forces
    assert len(f) == z and np.allclose(f, f[0], rtol=1e-10)
    expect = (f[0] / (4 * PI)) * (np.log(8 * PI / f[0]) + c_z)
    assert 1 - h == pytest.approx(expect, abs=tol * f[0] / (4 * PI) + 1e-13)
    assert np.abs(sol.centre_forces("gradient")).max() < 1e-12


@pytest.mark.parametrize("eps", [0.01, 0.02, 0.04])
def test_tilting_two_antipodal_contacts_costs_11_over_48pi(eps):
    """At fixed indentation, tilting two antipodal contacts by ε costs (11/48π) f² ε²."""
    h = 0.95

    def energy(e):
        n1 = np.array([np.sin(e / 2), 0, np.cos(e / 2)])
        n2 = np.array([np.sin(e / 2), 0, -np.cos(e / 2)])
        sol = ct.solve_contacts(np.zeros((1, 3)), np.stack([[-h * n1, n1], [-h * n2, n2]]))
        return sol.energy, sol.forces[0]

    e0, f0 = energy(0.0)
    e1, _ = energy(eps)
    assert e1 - e0 == pytest.approx(11 / (48 * PI) * f0**2 * eps**2, rel=2 * eps**2 + 1e-6)


@pytest.mark.parametrize("y_shift", [1e-3, 3e-3])
def test_bending_force_on_a_displaced_middle_bubble(y_shift):
    """Contact and gradient forces differ by the bending term: for a 3-chain with
    the middle bubble shifted sideways by y (tilts ε = y/d at the three bubbles,
    2ε at the middle one) ΔE = (11/48π) f² (1 + 4 + 1) ε², so the extra force on
    the middle bubble is −(11/4π) f² y/d²."""
    f = 0.3
    y, length = straight_chain(3, f)
    y[1, 1] += y_shift
    sol = ct.solve_contacts(y, ct.cap_walls(length))
    d = np.linalg.norm(y[1] - y[0])
    fc = sol.forces[(sol.pairs[:, 0] == 0) & (sol.pairs[:, 1] == 1)][0]
    bend = sol.centre_forces("gradient") - sol.centre_forces("contact")
    assert bend[1, 1] == pytest.approx(-11 / (4 * PI) * fc**2 * y_shift / d**2, rel=1e-4)
    assert np.abs(bend.sum(axis=0)).max() < 1e-14     # internal: no net force


# --- energy, gradient and KKT on random geometries --------------------------------

@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31), m=st.integers(2, 6))
def test_kkt_and_energy_identity_random(seed, m):
    y, length = random_cluster(seed, m)
    walls = ct.cap_walls(length)
    sol = solve_or_skip(y, walls)
    tol = 1e-12
    assert sol.converged and sol.residual <= tol * sol.forces.max(initial=0) + ct.ROUNDOFF
    assert np.all(sol.forces >= 0)
    gaps = independent_gaps(sol, y, walls)
    for (m_, i), f, g in zip(sol.pairs, sol.forces, sol.gaps):
        assert gaps[(m_, i)] == pytest.approx(g, abs=1e-12)
    # complementarity, and no contact missed outside the candidate list
    assert min(gaps.values()) >= -tol
    assert np.all(np.abs(sol.forces * sol.gaps) <= 1e-12)
    # E = −Φ* equals the stored energy of docs/theory.md: Energy
    assert sol.energy == pytest.approx(energy_by_bubble(sol, m), rel=1e-10, abs=1e-14)
    assert sol.bubble_energies.sum() == pytest.approx(sol.energy, rel=1e-10, abs=1e-14)
    # contact points: on both surfaces, at the paper's p
    for c in np.flatnonzero((sol.forces > 0) & (sol.pairs[:, 1] >= 0)):
        a, b = sol.pairs[c]
        pt = sol.p[c] * y[a] + (1 - sol.p[c]) * y[b]
        assert np.allclose(pt, sol.points[c], atol=1e-12)
        assert np.linalg.norm(pt - y[a]) == pytest.approx(1 + sol.x[c, 0], abs=1e-12)
        assert np.linalg.norm(pt - y[b]) == pytest.approx(1 + sol.x[c, 1], abs=1e-11)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31), m=st.integers(2, 5))
def test_gradient_forces_are_minus_dE_random(seed, m):
    y, length = random_cluster(seed, m)
    walls = ct.Walls(ct.cap_walls(length))
    sol = solve_or_skip(y, walls)
    assume(np.count_nonzero(sol.forces) >= 2)
    f_grad = sol.centre_forces("gradient")
    h = 1e-6
    fd = np.zeros_like(y)
    for k in range(m):
        for j in range(3):
            yp, ym = y.copy(), y.copy()
            yp[k, j] += h
            ym[k, j] -= h
            fd[k, j] = -(ct.solve_contacts(yp, walls, warm_start=sol).energy
                         - ct.solve_contacts(ym, walls, warm_start=sol).energy) / (2 * h)
    scale = max(1.0, np.abs(f_grad).max())
    assert np.abs(fd - f_grad).max() <= 2e-6 * scale
    # the bending term is a small correction of O(G′ f²)
    diff = np.abs(sol.centre_forces("contact") - f_grad).max()
    assert diff <= 11 / (24 * PI) * 2 * sol.forces.max() ** 2 * 10


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), m=st.integers(2, 6), angle=st.floats(0, 2 * PI),
       perm_seed=st.integers(0, 2**31))
def test_invariances_and_newtons_third_law(seed, m, angle, perm_seed):
    y, length = random_cluster(seed, m)
    walls = ct.cap_walls(length)
    sol = solve_or_skip(y, walls)
    ref = {tuple(p): f for p, f in zip(sol.pairs.tolist(), sol.forces)}
    loads = sol.wall_loads
    for mode in ("contact", "gradient"):
        fm = sol.centre_forces(mode)
        # internal forces cancel: the total is what the caps push (along ±z)
        assert np.allclose(fm.sum(axis=0), [0, 0, loads[0] - loads[1]], atol=1e-12)
        assert abs(np.cross(y, fm).sum(axis=0)[2]) < 1e-12       # no torque about z

    def same(sol2, relabel=None, rotate=None):
        assert sol2.energy == pytest.approx(sol.energy, rel=1e-11, abs=1e-15)
        got = {}
        for (a, b), f in zip(sol2.pairs.tolist(), sol2.forces):
            if relabel is not None:
                a = relabel[a]
                b = relabel[b] if b >= 0 else b
            got[(min(a, b), max(a, b)) if b >= 0 else (a, b)] = f
        for key, f in ref.items():
            assert got.get(key, 0.0) == pytest.approx(f, abs=1e-11)
        fg = sol2.centre_forces("gradient")
        if relabel is not None:
            fg = fg[np.argsort(relabel)]
        if rotate is not None:
            fg = fg @ rotate
        assert np.allclose(fg, sol.centre_forces("gradient"), atol=1e-11)

    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    same(ct.solve_contacts(y @ rot.T + [3.0, -1.0, 0], walls), rotate=rot)
    refl = np.diag([-1.0, 1, 1])
    same(ct.solve_contacts(y @ refl, walls), rotate=refl)
    perm = np.random.default_rng(perm_seed).permutation(m)   # new bubble k = old perm[k]
    same(ct.solve_contacts(y[perm], walls), relabel=perm)


def test_warm_start_gives_the_cold_answer():
    y, length = random_cluster(3, 8)
    walls = ct.cap_walls(length)
    sol0 = ct.solve_contacts(y, walls)
    y2 = y + 0.01 * np.random.default_rng(0).standard_normal(y.shape)
    cold = ct.solve_contacts(y2, walls)
    starts = [sol0, {tuple(p): f for p, f in zip(sol0.pairs.tolist(), sol0.forces)},
              (sol0.pairs, sol0.forces), (sol0.pairs[:2], 5 * sol0.forces[:2])]
    for start in starts:
        warm = ct.solve_contacts(y2, walls, warm_start=start)
        assert warm.converged
        assert np.array_equal(warm.pairs, cold.pairs)
        assert np.allclose(warm.forces, cold.forces, atol=1e-12)
        assert warm.energy == pytest.approx(cold.energy, rel=1e-12)
    assert ct.solve_contacts(y2, walls, warm_start=sol0).iterations <= cold.iterations


def test_kdtree_candidates_match_brute_force():
    rng = np.random.default_rng(5)
    y = rng.uniform(0, 14, size=(300, 3))
    y = y[[k for k in range(len(y)) if np.linalg.norm(y[:k] - y[k], axis=1).min(initial=9) > 1]]
    geo = ct.find_contacts(y, ct.cap_walls(14.0))
    d = np.linalg.norm(y[:, None] - y[None], axis=-1)
    i, j = np.nonzero(np.triu(d < 2.5, 1))
    walls = [(m, -1) for m in np.flatnonzero(y[:, 2] < 1.25)] + \
            [(m, -2) for m in np.flatnonzero(14 - y[:, 2] < 1.25)]
    expect = sorted(list(zip(i.tolist(), j.tolist())) + walls)
    assert len(y) > 128
    assert sorted(map(tuple, geo.pairs.tolist())) == expect


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_band_and_dense_paths_agree(seed):
    y, length = random_cluster(seed, 9)
    walls = ct.cap_walls(length)
    dense = ct.solve_contacts(y, walls)
    band = ct.solve_contacts(y, walls, band_threshold=0)
    assert (band.forces == 0).any()           # bound contacts pinned in the band
    assert np.allclose(dense.forces, band.forces, atol=1e-12)
    assert np.allclose(dense.centre_forces("gradient"), band.centre_forces("gradient"),
                       atol=1e-12)
    # the ill-posed wedge is caught on the band path too
    u = np.array([[np.sin(5e-4), 0, -np.cos(5e-4)], [-np.sin(5e-4), 0, -np.cos(5e-4)]])
    with pytest.raises(ct.IllPosedContactsError):
        ct.solve_contacts(np.zeros((1, 3)), walls_towards(u, 0.97), min_angle=0.0,
                          band_threshold=0)


# --- contacts that appear and vanish (docs/theory.md: The contact problem, Hard cases) ---------------------------

def side_by_side(d, length=1.8):
    """Two bubbles squeezed by the caps, centres d apart sideways."""
    y = np.array([[0, 0, length / 2], [d, 0, length / 2]])
    return y, ct.cap_walls(length)


def bulge_threshold(length=1.8):
    """Each squeezed bubble bulges at its equator by −2G(π/2) f = f/4π, with f from
    the antipodal inverse Δ = 1 − L/2: the side contact exists for d < 2 + f/2π."""
    delta = 1 - length / 2
    f = float(-4 * PI * delta / lambertw(-delta / 2, -1).real)
    return 2 + 2 * f / (4 * PI)


def side_force(sol):
    return sol.forces[(sol.pairs[:, 0] == 0) & (sol.pairs[:, 1] == 1)].sum()


@pytest.mark.parametrize("cutoff", [2.5, 2.0])
def test_bulge_makes_contact_beyond_2r(cutoff):
    d_star = bulge_threshold()
    assert d_star > 2.04
    y, walls = side_by_side(2.03)
    sol = ct.solve_contacts(y, walls, cutoff=cutoff)   # 2.0 < d: widened internally
    assert side_force(sol) > 1e-3
    assert sol.converged
    # the paper's force: f along the centre line, equal and opposite
    fc = sol.centre_forces("contact")
    assert np.allclose(fc[:, 0], [-side_force(sol), side_force(sol)], atol=1e-14)
    assert np.allclose(fc[:, 1:], 0, atol=1e-14)
    gaps = independent_gaps(sol, y, walls)
    assert min(gaps.values()) >= -1e-12


def test_vanishing_contact_is_continuous_and_finite():
    d_star = bulge_threshold()
    ds = d_star + np.array([-1e-3, -1e-5, -1e-8, -1e-11, 0.0, 1e-11, 1e-8, 1e-5])
    forces, grads = [], []
    for d in ds:
        y, walls = side_by_side(d)
        sol = ct.solve_contacts(y, walls)
        assert sol.converged and np.all(np.isfinite(sol.forces))
        forces.append(side_force(sol))
        grads.append(sol.centre_forces("gradient")[1, 0])
        assert np.all(np.isfinite(sol.centre_forces("gradient")))
    forces = np.array(forces)
    assert np.all(np.diff(forces) <= 1e-15) and forces[0] > 0
    assert np.all(forces[ds > d_star + 1e-9] == 0)
    assert np.all(forces[ds < d_star] < 1e-2)
    assert abs(forces[3]) < 1e-9        # → 0 at the threshold, at the log rate
    assert np.ptp(grads[2:]) < 1e-6     # E is C¹ across the switch


def test_zero_contacts_and_single_bubble():
    sol = ct.solve_contacts(np.array([[0, 0, 5.0], [10, 0, 5]]), ct.cap_walls(10.0))
    assert len(sol.forces) == 0 and sol.energy == 0.0 and sol.converged
    assert np.all(sol.centre_forces("gradient") == 0)
    assert np.all(sol.wall_loads == 0)


# --- hard cases: errors, not garbage (docs/theory.md: Hard cases) -------------------------------------

def test_close_contacts_on_one_bubble_are_ill_posed():
    def wedge(angle):
        u = np.array([[np.sin(angle / 2), 0, -np.cos(angle / 2)],
                      [-np.sin(angle / 2), 0, -np.cos(angle / 2)]])
        return walls_towards(u, 0.97)

    ct.solve_contacts(np.zeros((1, 3)), wedge(np.radians(60)))     # fine
    with pytest.raises(ct.IllPosedContactsError) as err:
        ct.solve_contacts(np.zeros((1, 3)), wedge(np.radians(20)))
    assert err.value.result is not None and np.all(np.isfinite(err.value.result.forces))
    # without the angle guard the Hessian test catches it (G → +∞ as θ → 0)
    with pytest.raises(ct.IllPosedContactsError):
        ct.solve_contacts(np.zeros((1, 3)), wedge(1e-3), min_angle=0.0)
    # bubbles, not walls: two neighbours crowding the same side of bubble 0
    a = np.radians(10)
    y = np.array([[0, 0, 0], [1.9 * np.sin(a), 0, 1.9 * np.cos(a)],
                  [-1.9 * np.sin(a), 0, 1.9 * np.cos(a)]])
    with pytest.raises(ct.IllPosedContactsError):
        ct.solve_contacts(y)


def test_forces_beyond_the_model_are_refused():
    one_wall = lambda o: np.array([[[0, 0, -(1 - o)], [0, 0, 1.0]]])
    # a lone wall contact: −s(f) = o; the largest o the model can carry is F_MAX/4π
    sol = ct.solve_contacts(np.zeros((1, 3)), one_wall(0.3))
    f = sol.forces[0]
    assert -(f / (24 * PI)) * (5 + 6 * np.log(f / (8 * PI))) == pytest.approx(0.3, rel=1e-12)
    assert f < mw.F_MAX_MONOTONE
    for o in (mw.F_MAX_MONOTONE / (4 * PI) + 0.01, 0.5, 1.5):
        with pytest.raises(ct.ModelValidityError) as err:
            ct.solve_contacts(np.zeros((1, 3)), one_wall(o))
        assert np.all(np.isfinite(err.value.result.forces))
    # the calculator's hook
    y, length = straight_chain(4, 0.5)
    with pytest.raises(ct.ModelValidityError) as err:
        ct.solve_contacts(y, ct.cap_walls(length), max_valid_force=0.4)
    assert np.allclose(err.value.result.forces, 0.5, rtol=1e-9)
    assert ct.solve_contacts(y, ct.cap_walls(length), max_valid_force=None).converged


def test_not_converged_is_reported():
    y, length = random_cluster(3, 6)
    with pytest.raises(ct.NotConvergedError) as err:
        ct.solve_contacts(y, ct.cap_walls(length), max_iter=0)
    assert err.value.result.residual > 1e-12


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_input_raises_value_error(bad):
    y, length = straight_chain(3, 0.1)
    y[1, 0] = bad
    with pytest.raises(ValueError):
        ct.solve_contacts(y, ct.cap_walls(length))
    walls = ct.cap_walls(length)
    walls[1, 0, 2] = bad
    with pytest.raises(ValueError):
        ct.solve_contacts(straight_chain(3, 0.1)[0], walls)


def test_malformed_input_raises_value_error():
    y, length = straight_chain(3, 0.1)
    with pytest.raises(ValueError):                       # coincident centres
        ct.solve_contacts(np.concatenate([y, y[:1]]), ct.cap_walls(length))
    with pytest.raises(ValueError):                       # not a unit normal
        ct.solve_contacts(y, [[[0, 0, 0], [0, 0, 2.0]]])
    with pytest.raises(ValueError):
        ct.solve_contacts(y[:, :2], ct.cap_walls(length))
    with pytest.raises(ValueError):
        ct.solve_contacts(y, ct.cap_walls(length)).centre_forces("virial")


def test_inactive_bubbles_take_no_part():
    y, length = straight_chain(4, 0.2)
    sol = ct.solve_contacts(y, ct.cap_walls(length), active=[True, True, False, True])
    assert not np.any(sol.pairs == 2)
    assert np.all(sol.centre_forces()[2] == 0)


@pytest.mark.parametrize("active", [None, [True, True, True, True, False, True]])
def test_reused_candidate_arrays_match_a_fresh_search_and_renew_when_the_set_changes(active):
    """The candidate topology of a previous call is reused while the candidate set is unchanged
    and replaced when a pair or a wall crosses its cutoff; either way the geometry is the fresh one."""
    y, length = straight_chain(6, 0.2)
    y[:, 0] = 0.3 * (-1.0) ** np.arange(6)  # zig-zag: the i, i+2 pairs are near the 2.5 R cutoff
    walls = ct.cap_walls(length)
    first = ct.find_contacts(y, walls, active=active)

    def agree(geo, fresh):
        assert np.array_equal(geo.pairs, fresh.pairs)
        for name in ("distance", "direction", "overlap", "cpl_cos", "cpl_green"):
            assert np.array_equal(getattr(geo, name), getattr(fresh, name)), name

    nudged = y + 1e-6 * np.random.default_rng(1).standard_normal(y.shape)
    reused = ct.find_contacts(nudged, walls, active=active, topology=first.topology)
    assert reused.topology is first.topology
    agree(reused, ct.find_contacts(nudged, walls, active=active))
    d02 = np.linalg.norm(y[2] - y[0])
    for moved in (y[:, 2] * [1, 1, 1 + (2.5 + 0.05 - d02) / y[2, 2], 1, 1, 1],   # pair (0, 2) leaves
                  y[:, 2] + [0.5, 0, 0, 0, 0, 0]):                            # bubble 0 leaves the cap
        z = y.copy()
        z[:, 2] = moved
        renewed = ct.find_contacts(z, walls, active=active, topology=first.topology)
        assert renewed.topology is not first.topology
        agree(renewed, ct.find_contacts(z, walls, active=active))


needs_numba = pytest.mark.skipif(not compiled.AVAILABLE, reason="numba not installed (the 'fast' extra)")


@needs_numba
@pytest.mark.parametrize("seed", range(6))
def test_compiled_path_agrees_with_the_numpy_reference(seed):
    """Cold and warm solves along a path whose contacts load, unload and leave the candidates:
    the compiled geometry and Newton give the numpy solution to round-off."""
    m = 4 + seed
    y, length = random_cluster(seed, m)
    walls = ct.Walls(ct.cap_walls(length))
    rng = np.random.default_rng(seed)
    ref = fast = None
    for step in range(8):
        ref = ct.solve_contacts(y, walls, warm_start=ref, compiled_newton=False)
        fast = ct.solve_contacts(y, walls, warm_start=fast, compiled_newton=True)
        assert fast.converged and np.array_equal(fast.pairs, ref.pairs)
        scale = max(ref.forces.max(initial=0.0), 1e-300)
        np.testing.assert_allclose(fast.forces, ref.forces, rtol=0, atol=1e-11 * scale)
        np.testing.assert_allclose(fast.gaps, ref.gaps, rtol=0, atol=1e-11)
        assert fast.energy == pytest.approx(ref.energy, rel=1e-10, abs=1e-15)
        np.testing.assert_allclose(fast.centre_forces(), ref.centre_forces(), rtol=0, atol=1e-11 * scale)
        kick = 1e-6 if step % 2 else 0.03
        y = y + kick * rng.standard_normal(y.shape)
        y[:, 2] = np.clip(y[:, 2], 0.9, length - 0.9)


@needs_numba
@pytest.mark.parametrize("seed", range(6))
def test_compiled_centre_jacobian_agrees_with_the_numpy_reference(seed):
    """The dense contact-mode Jacobian from the compiled loops equals the numpy factors' A − Dᵀ H⁻¹ B
    to round-off, on clusters with loaded, unloaded and wall contacts (the numpy one is checked against
    finite differences in tests/test_mw_jacobian.py)."""
    m = 4 + seed
    y, length = random_cluster(seed, m)
    walls = ct.Walls(ct.cap_walls(length))
    rng = np.random.default_rng(seed)
    for step in range(4):
        sol = ct.solve_contacts(y, walls, compiled_newton=False)
        ref = sol.centre_force_jacobian(compiled_kernel=False)
        fast = sol.centre_force_jacobian(compiled_kernel=True)
        assert fast.shape == (3 * m, 3 * m)
        np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-12 * max(np.abs(ref).max(), 1.0))
        y = y + 0.03 * rng.standard_normal(y.shape)
        y[:, 2] = np.clip(y[:, 2], 0.9, length - 0.9)


def test_compiled_jacobian_request_without_numba_is_an_error(monkeypatch):
    sol = ct.solve_contacts(np.array([[0.0, 0.0, 0.95]]), ct.cap_walls(1.9))
    monkeypatch.setattr(compiled, "AVAILABLE", False)
    with pytest.raises(ValueError, match="numba"):
        sol.centre_force_jacobian(compiled_kernel=True)
    assert sol.centre_force_jacobian().shape == (3, 3)  # default: numpy


@needs_numba
def test_compiled_geometry_notices_a_changed_candidate_set():
    y, length = straight_chain(4, 0.2)
    walls = ct.Walls(ct.cap_walls(length))
    first = ct.solve_contacts(y, walls, compiled_newton=True)
    far = y.copy()
    far[3, 0] += 1.8  # bubble 3 leaves its neighbour's cutoff (2.5 R), still on the top cap
    for start in (first, None):
        got = ct.solve_contacts(far, walls, warm_start=start, compiled_newton=True)
        expect = ct.solve_contacts(far, walls, compiled_newton=False)
        assert np.array_equal(got.pairs, expect.pairs)
        assert not any((p == [2, 3]).all() for p in got.pairs)
        np.testing.assert_allclose(got.forces, expect.forces, rtol=0, atol=1e-13)
    with pytest.raises(ValueError, match="finite"):
        ct.solve_contacts(np.where(np.arange(12).reshape(4, 3) == 4, np.nan, y), walls, warm_start=first,
                          compiled_newton=True)


@needs_numba
def test_compiled_path_refuses_what_the_numpy_path_refuses():
    a = np.radians(10)
    y = np.array([[0, 0, 0], [1.9 * np.sin(a), 0, 1.9 * np.cos(a)], [-1.9 * np.sin(a), 0, 1.9 * np.cos(a)]])
    with pytest.raises(ct.IllPosedContactsError):
        ct.solve_contacts(y, compiled_newton=True)
    y, length = straight_chain(3, 0.2)
    with pytest.raises(ct.NotConvergedError):
        ct.solve_contacts(y, ct.cap_walls(length - 0.2), max_iter=1, compiled_newton=True)


def test_compiled_request_without_numba_is_an_error(monkeypatch):
    monkeypatch.setattr(compiled, "AVAILABLE", False)
    with pytest.raises(ValueError, match="numba"):
        ct.solve_contacts(np.zeros((1, 3)), compiled_newton=True)
    assert ct.solve_contacts(np.array([[0.0, 0.0, 0.95]]), ct.cap_walls(1.9)).converged  # default: numpy
