"""The paper's iterative Morse–Witten scheme (seed paper §3.2) against analytic
results (docs/theory.md: Analytic results) and the exact contact solve (kernels/contacts.py).

Units: R = 1, forces γR, energies γR², k in γR/R.  Reference values come from
morse_witten's closed forms or from contacts.solve_contacts, never from the
scheme's own internals.
"""

import numpy as np
import pytest

from ase_bubbles.kernels import morse_witten as mw
from ase_bubbles.kernels import paper_scheme as ps

try:
    from ase_bubbles.kernels import contacts as ct
    ct.solve_contacts(np.array([[0.0, 0.0, 0.95], [0.0, 0.0, 2.9]]), ct.cap_walls(3.85))
except Exception as exc:  # the exact solver is developed in parallel
    ct = None
    CT_REASON = f"contacts.solve_contacts unavailable: {exc!r}"
else:
    CT_REASON = ""

THRESHOLD = 1e-8


def perturbed_chain(m, length, seed, amp=0.03):
    """Chain on the axis, evenly spaced between the caps, with random axial shifts."""
    y = ps.straight_chain(m, length)
    y[:, 2] += amp * np.random.default_rng(seed).uniform(-1, 1, m)
    return y


def zigzag(m, length, seed, d=1.97, noise=0.05):
    """Planar zig-zag of centre distance ≈ d from cap to cap, plus 3D noise (R)."""
    z = np.linspace(0.97, length - 0.97, m)
    a = 0.5 * np.sqrt(max(d * d - (z[1] - z[0]) ** 2, 0.0))
    y = np.c_[a * (-1.0) ** np.arange(m), np.zeros(m), z]
    return y + noise * np.random.default_rng(seed).standard_normal(y.shape)


def assert_equilibrium(res):
    assert res.converged, (res.status, res.iterations, res.max_net_force, res.max_mismatch)
    assert res.status == "converged"
    # each bubble's net force, recomputed here from the reported contact forces
    net = -res.k * np.c_[res.centres[:, :2], np.zeros(len(res.centres))]
    for (m, i), fm, fi in zip(res.pairs, res.f_mi, res.f_im):
        if i >= 0:
            u = res.centres[i] - res.centres[m]
            u /= np.linalg.norm(u)
            net[m] -= fm * u
            net[i] += fi * u
        else:
            net[m, 2] += fm if i == -1 else -fm
    assert np.linalg.norm(net, axis=1).max() < THRESHOLD
    np.testing.assert_allclose(net, res.net_forces, atol=1e-12)
    # Newton's third law, to the threshold
    assert np.abs(res.f_mi - res.f_im).max() < THRESHOLD
    assert np.all(res.f_mi > 0) and np.all(res.f_im > 0)
    assert noncontact_gaps(res).min(initial=1.0) >= 0    # no contact left to create
    for a in (res.centres, res.f_mi, res.f_im, res.p, res.net_forces, res.cap_forces):
        assert np.all(np.isfinite(a))


def displacements_from_law(res):
    """x of every contact side from Eq. (1) with the reported forces (mw.indentation)."""
    sides = {}
    for c, ((m, i), fm, fi) in enumerate(zip(res.pairs, res.f_mi, res.f_im)):
        if i >= 0:
            u = res.centres[i] - res.centres[m]
            u /= np.linalg.norm(u)
            sides.setdefault(m, []).append((c, 0, u, fm))
            sides.setdefault(i, []).append((c, 1, -u, fi))
        else:
            sides.setdefault(m, []).append((c, 0, np.array([0, 0, -1.0 if i == -1 else 1.0]), fm))
    x = np.zeros((len(res.pairs), 2))
    for lst in sides.values():
        delta = mw.indentation([s[3] for s in lst], np.array([s[2] for s in lst]))
        for (c, side, _, _), dl in zip(lst, delta):
            x[c, side] = -dl
    return x


def noncontact_gaps(res):
    """Surface gaps along the centre lines (cap normals) of all non-contacts, with
    the bulge −Σ G f of each bubble's contacts (mw.green_cos)."""
    y = res.centres
    sides = {}
    for (m, i), fm, fi in zip(res.pairs, res.f_mi, res.f_im):
        if i >= 0:
            u = (y[i] - y[m]) / np.linalg.norm(y[i] - y[m])
            sides.setdefault(m, []).append((u, fm))
            sides.setdefault(i, []).append((-u, fi))
        else:
            sides.setdefault(m, []).append((np.array([0, 0, -1.0 if i == -1 else 1.0]), fm))

    def bulge(m, v):
        return -sum(mw.green_cos(min(u @ v, 1 - 1e-12)) * f for u, f in sides.get(m, []))

    have = {tuple(p) for p in res.pairs.tolist()}
    gaps = []
    for m in range(len(y)):
        for i in range(m + 1, len(y)):
            if (m, i) not in have:
                d = np.linalg.norm(y[i] - y[m])
                u = (y[i] - y[m]) / d
                gaps.append(d - 2 - bulge(m, u) - bulge(i, -u))
        for i, h, nz in ((-1, y[m, 2], -1.0), (-2, res.length - y[m, 2], 1.0)):
            if (m, i) not in have:
                gaps.append(h - 1 - bulge(m, np.array([0, 0, nz])))
    return np.array(gaps)


# ---------------------------------------------------------------------------
# Eq. (1) inversion


def test_invert_bubble_recovers_forces_of_the_law():
    rng = np.random.default_rng(3)
    for n in (1, 2, 4, 6):
        while True:   # contact directions at least 60° apart
            u = rng.standard_normal((n, 3))
            u /= np.linalg.norm(u, axis=1)[:, None]
            c = u @ u.T
            np.fill_diagonal(c, -1)
            if c.max() < 0.5:
                break
        f = rng.uniform(0.02, 0.5, n)
        x = -mw.indentation(f, u)
        got, resid, ok = ps.invert_bubble(x, u)
        assert ok and resid < 1e-12
        np.testing.assert_allclose(got, f, rtol=1e-9)


def test_invert_bubble_reports_tension_as_negative_force():
    # two antipodal contacts; the second one's displacement lies beyond the bulge
    # of the first: the odd continuation of s gives it a negative force
    u = np.array([[0, 0, 1.0], [0, 0, -1.0]])
    f_true = np.array([0.2, -0.05])
    x = np.sign(f_true) * mw.self_term(np.abs(f_true)) - mw.green_cos(-1.0) * f_true[::-1]
    got, resid, ok = ps.invert_bubble(x, u)
    assert ok
    np.testing.assert_allclose(got, f_true, rtol=1e-9)


# ---------------------------------------------------------------------------
# straight chain: docs/theory.md: Analytic results


@pytest.mark.parametrize("m, l_over_d, k, seed", [(5, 4.7, 0.4, 0), (6, 5.8, 0.1, 1),
                                                  (4, 3.9, 1.0, 2)])
def test_straight_chain_converges_to_analytic_law(m, l_over_d, k, seed):
    length = 2.0 * l_over_d
    res = ps.relax_paper_scheme(perturbed_chain(m, length, seed), length, k)
    assert_equilibrium(res)
    assert res.iterations > 10                       # it did relax
    f_law = float(mw.chain_force(1.0 - l_over_d / m))   # L/D = M[1 − Δ(f)]
    np.testing.assert_allclose(res.cap_forces, f_law, rtol=1e-6)
    np.testing.assert_allclose(res.forces, f_law, rtol=1e-6)
    # inverse direction: the law's length for the solved force
    np.testing.assert_allclose(mw.chain_length(res.cap_forces[0], m), length, rtol=1e-8)
    # contacts: M − 1 bubble pairs along the chain plus the two caps
    expected = [[j, j + 1] for j in range(m - 1)] + [[0, -1], [m - 1, -2]]
    assert res.pairs.tolist() == expected
    # p = 1/2 by symmetry (equal forces on every contact), and on the axis
    np.testing.assert_allclose(res.p[: m - 1], 0.5, atol=1e-7)
    assert np.abs(res.centres[:, :2]).max() < 1e-12
    # the centres follow from the indentation: z_j = (2j + 1)(1 − Δ)
    delta = mw.chain_indentation(f_law)
    np.testing.assert_allclose(res.centres[:, 2], (2 * np.arange(m) + 1) * (1 - delta),
                               atol=1e-6)
    # every side satisfies Eq. (1), and the energy is the chain's (docs/theory.md: Energy, Analytic results)
    x = displacements_from_law(res)
    np.testing.assert_allclose(x[:, 0], res.x_mi, atol=1e-11)
    np.testing.assert_allclose(x[: m - 1, 1], res.x_im[: m - 1], atol=1e-11)
    np.testing.assert_allclose(res.energy, mw.chain_energy(f_law, m), rtol=1e-6)


def test_compression_protocol_moves_only_the_caps():
    m, k = 4, 0.4
    lengths = [8.0, 7.9, 7.8, 7.7]
    res = ps.compress_paper_scheme(m, k, lengths)
    assert len(res) == len(lengths)
    # the touching chain at L = 2M is already in equilibrium without any force
    assert res[0].converged and res[0].iterations == 0 and len(res[0].pairs) == 0
    for r, length in zip(res[1:], lengths[1:]):
        assert_equilibrium(r)
        assert r.iterations > 10
        f_law = float(mw.chain_force(1.0 - length / (2 * m)))
        np.testing.assert_allclose(r.cap_forces, f_law, rtol=1e-6)
    # only the caps move: the step from L = 7.8 to 7.7 starts from the previous
    # centres shifted rigidly by ΔL/2, so the end bubbles feel it first
    prev = res[2]
    y0 = prev.centres.copy()
    y0[:, 2] -= 0.05
    first = ps.relax_paper_scheme(y0, 7.7, k, p0=prev, max_iter=1)
    moved = np.abs(first.centres[:, 2] - y0[:, 2])
    assert moved[0] > 1e-3 and moved[-1] > 1e-3
    np.testing.assert_allclose(moved[1:-1], 0.0, atol=1e-8)


# ---------------------------------------------------------------------------
# off-axis clusters against the exact simultaneous contact solve


def exact_net(y, length, k, warm=None):
    sol = ct.solve_contacts(y, ct.cap_walls(length), warm_start=warm)
    f = sol.centre_forces(mode="contact")
    f[:, :2] -= k * y[:, :2]
    return f, sol


def exact_relax(y, length, k, tol=1e-10, step=0.1, beta=0.9, max_iter=20000):
    """Independent relaxation: damped motion under the exact contact forces."""
    y, v, sol = y.copy(), np.zeros_like(y), None
    for _ in range(max_iter):
        f, sol = exact_net(y, length, k, sol)
        if np.abs(f).max() < tol:
            return y, sol
        if (f * v).sum() < 0:
            v[:] = 0
        v = beta * v + step * f
        y = y + v
    raise AssertionError("exact relaxation did not converge")


def invariants(y):
    """Quantities independent of the free rotation about the axis."""
    d = np.linalg.norm(y[:, None] - y[None], axis=-1)
    return y[:, 2], np.hypot(y[:, 0], y[:, 1]), d


@pytest.mark.skipif(ct is None, reason=CT_REASON)
@pytest.mark.parametrize("m, l_over_d, seed, n_contacts", [(4, 2.6, 0, 7), (4, 2.3, 1, 7)])
def test_cluster_agrees_with_exact_contact_solve(m, l_over_d, seed, n_contacts):
    k, length = 0.4, 2.0 * l_over_d
    y0 = zigzag(m, length, seed)
    res = ps.relax_paper_scheme(y0, length, k)
    assert_equilibrium(res)
    assert np.hypot(*res.centres[:, :2].T).max() > 0.5        # genuinely off axis
    assert len(res.pairs) == n_contacts and res.n_created > 0  # contacts formed on the way
    # the contact points moved: p is not 1/2 everywhere (non-pairwise forces)
    bb = res.pairs[:, 1] >= 0
    assert np.abs(res.p[bb] - 0.5).max() > 1e-3
    assert noncontact_gaps(res).min() > 0          # complementarity: no missed contact

    # same centres, exact solve: same contacts, forces, contact points, cap loads
    f_exact, sol = exact_net(res.centres, length, k)
    assert sol.pairs.tolist() == res.pairs.tolist()
    np.testing.assert_allclose(sol.forces, res.f_mi, atol=1e-7)
    np.testing.assert_allclose(sol.forces, res.f_im, atol=1e-7)
    np.testing.assert_allclose(sol.p, res.p, atol=1e-7)
    np.testing.assert_allclose(sol.wall_loads, res.cap_forces, atol=1e-7)
    assert np.abs(f_exact).max() < 1e-7
    trap = 0.5 * k * (res.centres[:, :2] ** 2).sum()
    np.testing.assert_allclose(sol.energy + trap, res.energy, rtol=1e-7)

    # independent relaxation with the exact solver from the same start
    ye, se = exact_relax(y0, length, k)
    assert se.pairs.tolist() == res.pairs.tolist()
    for a, b in zip(invariants(ye), invariants(res.centres)):
        np.testing.assert_allclose(a, b, atol=1e-6)
    np.testing.assert_allclose(se.forces, res.forces, atol=1e-6)


@pytest.mark.skipif(ct is None, reason=CT_REASON)
def test_contact_check_includes_the_bulge():
    # two bubbles side by side, squeezed by both caps (L = 1.7 R): they swell
    # sideways by ≈ f/4π each, so they touch at a centre distance > 2
    length, k = 1.7, 0.05
    y0 = np.array([[-1.01, 0, 0.85], [1.01, 0, 0.85]])
    one = ps.relax_paper_scheme(y0, length, k, max_iter=1)
    assert np.linalg.norm(one.centres[1] - one.centres[0]) > 2.0
    assert [0, 1] in one.pairs.tolist() and one.n_created == 1
    res = ps.relax_paper_scheme(y0, length, k)
    assert_equilibrium(res)
    assert np.linalg.norm(res.centres[1] - res.centres[0]) > 2.02
    _, sol = exact_net(res.centres, length, k)
    assert sol.pairs.tolist() == res.pairs.tolist()
    np.testing.assert_allclose(sol.forces, res.forces, atol=1e-7)
    # the contact balances the trap: f = k x
    np.testing.assert_allclose(res.forces[0], k * abs(res.centres[0, 0]), atol=1e-8)


# ---------------------------------------------------------------------------
# flags: never NaN, never silently wrong


def test_max_iter_exhaustion_is_flagged():
    length = 9.4
    res = ps.relax_paper_scheme(perturbed_chain(5, length, 0), length, 0.4, max_iter=5)
    assert not res.converged and res.status == "max_iter" and res.iterations == 5
    assert res.max_net_force > THRESHOLD
    for a in (res.centres, res.f_mi, res.f_im, res.p, res.net_forces, res.cap_forces):
        assert np.all(np.isfinite(a))
    assert np.isfinite(res.energy)
    with pytest.raises(ps.PaperSchemeNotConverged):
        res.check()
    # the same run with enough iterations converges, and continuing from the
    # converged result (p0 = result) needs no further iteration
    full = ps.relax_paper_scheme(perturbed_chain(5, length, 0), length, 0.4).check()
    again = ps.relax_paper_scheme(full.centres, length, 0.4, p0=full)
    assert again.converged and again.iterations == 0


def test_overlap_beyond_the_model_is_flagged():
    # end bubbles pushed 0.5 R into the caps: s(f) cannot reach x = −0.5
    y = np.c_[np.zeros(3), np.zeros(3), [0.5, 2.5, 4.5]]
    res = ps.relax_paper_scheme(y, 5.0, 0.4)
    assert not res.converged and res.status in ("inversion_failed", "model_invalid")
    for a in (res.centres, res.f_mi, res.f_im, res.net_forces):
        assert np.all(np.isfinite(a))


def test_unstable_step_is_flagged_not_wrong():
    # a step far beyond the stability limit must end flagged, never "converged"
    length = 9.4
    res = ps.relax_paper_scheme(perturbed_chain(5, length, 0), length, 0.4, step=2.0,
                                max_iter=2000)
    assert not res.converged
    assert np.all(np.isfinite(res.centres)) and np.all(np.isfinite(res.f_mi))


@pytest.mark.parametrize("centres, length, k", [
    (np.array([[0, 0, np.nan]]), 4.0, 0.4),
    (np.array([[0, 0, 1.0], [0, 0, 1.0]]), 4.0, 0.4),      # coincident
    (np.array([[0, 0, 5.0]]), 4.0, 0.4),                    # outside the caps
    (np.array([[0, 0, 1.0]]), -1.0, 0.4),
    (np.array([[0, 0, 1.0]]), 4.0, -0.1),
    (np.zeros((0, 3)), 4.0, 0.4),
])
def test_bad_input_raises(centres, length, k):
    with pytest.raises(ValueError):
        ps.relax_paper_scheme(centres, length, k)
