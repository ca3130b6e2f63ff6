"""The Morse–Witten law against the analytic facts of docs/theory.md: The displacement law, Energy, Analytic results.

Units: R = 1, forces γR, energies γR².
"""

import warnings

import numpy as np
import pytest
from scipy.integrate import quad

from ase_bubbles.kernels import morse_witten as mw

PI = np.pi


def _fd(fun, x, h):
    return (fun(x + h) - fun(x - h)) / (2 * h)


# --- G -------------------------------------------------------------------

def test_green_conserves_volume_and_has_no_dipole():
    # ∫G dΩ = 2π ∫ G(θ) sin θ dθ; the log singularity at θ = 0 is integrable
    vol = quad(lambda t: mw.green(t) * np.sin(t), 0, PI, limit=200)[0]
    dip = quad(lambda t: mw.green(t) * np.cos(t) * np.sin(t), 0, PI, limit=200)[0]
    assert abs(vol) < 1e-10
    assert abs(dip) < 1e-10


def test_green_special_values():
    assert mw.green(PI) == pytest.approx(5 / (24 * PI), rel=1e-14)
    assert mw.green(PI / 2) == pytest.approx(-1 / (8 * PI), rel=1e-14)
    h = 1e-4
    # G′(π) = 0: the one-sided slope vanishes like G″(π) h / 2
    assert abs((mw.green(PI) - mw.green(PI - h)) / h) < h
    g2 = (mw.green(PI - h) - 2 * mw.green(PI) + mw.green(PI + h)) / h**2
    assert g2 == pytest.approx(-11 / (24 * PI), rel=1e-6)
    assert mw.green_cos(1.0) == np.inf           # coincident contacts
    assert mw.green(1e-8) > mw.green(1e-4) > 1.0  # log divergence at θ → 0


def test_green_cos_derivative_matches_finite_differences():
    c = np.linspace(-0.999, 0.99, 41)
    h = 1e-6
    assert np.allclose(mw.green_cos_derivative(c), _fd(mw.green_cos, c, h), atol=1e-8)
    assert mw.green_cos_derivative(-1.0) == pytest.approx(-11 / (24 * PI), rel=1e-14)


def test_green_minimum():
    c = np.linspace(-1, 0.999, 200001)
    assert mw.GREEN_MIN == pytest.approx(mw.green_cos(c).min(), abs=1e-10)
    assert mw.GREEN_MIN == pytest.approx(-0.0468, abs=1e-4)


# --- self term --------------------------------------------------------------

def test_self_term_monotone_only_below_f_max():
    assert mw.F_MAX_MONOTONE == pytest.approx(8 * PI * np.exp(-11 / 6), rel=1e-15)
    assert mw.F_MAX_MONOTONE == pytest.approx(4.018, abs=1e-3)
    assert abs(mw.self_term_derivative(mw.F_MAX_MONOTONE)) < 1e-15
    f = np.array([0.99, 1.01]) * mw.F_MAX_MONOTONE
    lo, hi = mw.self_term_derivative(f)
    assert lo < 0 < hi
    # the sign change seen in s itself, not in the code's derivative
    grid = np.linspace(1e-3, 8.0, 8001)
    ds = np.diff(mw.self_term(grid))
    turn = grid[np.argmax(ds > 0)]
    assert turn == pytest.approx(mw.F_MAX_MONOTONE, abs=2e-3)


def test_self_term_derivative_and_potential_by_finite_differences():
    f = np.linspace(0.01, 3.0, 30)
    h = 1e-6
    assert np.allclose(mw.self_term_derivative(f), _fd(mw.self_term, f, h), atol=1e-7)
    assert np.allclose(_fd(mw.self_potential, f, h), -mw.self_term(f), atol=1e-8)
    # closed forms of the paper's s and the energy term, written out again
    s = (f / (24 * PI)) * (5 + 6 * np.log(f / (8 * PI)))
    e = (f**2 / (8 * PI)) * (np.log(8 * PI / f) - 4 / 3)
    assert np.allclose(mw.self_term(f), s, rtol=1e-14)
    assert np.allclose(mw.contact_energy(f), e, rtol=1e-13)


def test_zero_force_limits_are_finite():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for fun in (mw.self_term, mw.self_potential, mw.contact_energy, mw.chain_indentation,
                    mw.flogf):
            assert fun(0.0) == 0.0
            assert np.all(fun(np.array([0.0, 0.0])) == 0.0)
        assert mw.chain_energy(0.0, 5) == 0.0
        assert mw.coordination_indentation(0.0, -2.0) == 0.0
        assert mw.chain_force(0.0) == 0.0
        assert mw.self_term_derivative(0.0) == -np.inf
        assert mw.bubble_energy([0.0, 0.0], [[0, 0, 1], [0, 0, -1]]) == 0.0
        assert np.all(mw.indentation([0.0, 0.0], [[0, 0, 1], [0, 0, -1]]) == 0.0)


# --- coordination ------------------------------------------------------------

def _icosahedron():
    p = (1 + 5**0.5) / 2
    v = np.array([[0, s1, s2 * p] for s1 in (1, -1) for s2 in (1, -1)], float)
    v = np.concatenate([v, np.roll(v, 1, axis=1), np.roll(v, 2, axis=1)])
    return v / np.linalg.norm(v, axis=1)[:, None]


SYMMETRIC = {
    2: np.array([[0, 0, 1], [0, 0, -1]], float),
    4: np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float) / 3**0.5,
    6: np.concatenate([np.eye(3), -np.eye(3)]),
    12: _icosahedron(),
}
# docs/theory.md: Analytic results: C_2 = 0, C_6 = −2 exactly, C_4 ≈ −1.4055, C_12 ≈ −2.848
PHYSICS_C = {2: (0.0, 1e-13), 4: (-1.4055, 5e-5), 6: (-2.0, 1e-13), 12: (-2.848, 5e-4)}


@pytest.mark.parametrize("z", sorted(SYMMETRIC))
@pytest.mark.parametrize("f", [0.01, 0.1, 0.5])
def test_coordination_indentation(z, f):
    u = SYMMETRIC[z]
    c_ref, tol = PHYSICS_C[z]
    delta = mw.indentation(np.full(z, f), u)
    assert np.allclose(delta, delta[0], rtol=1e-13)          # symmetric
    expect = (f / (4 * PI)) * (np.log(8 * PI / f) + c_ref)
    assert delta[0] == pytest.approx(expect, abs=tol * f / (4 * PI) + 1e-15)
    assert mw.coordination_constant(u) == pytest.approx(c_ref, abs=tol)
    assert mw.coordination_indentation(f, mw.COORDINATION_CONSTANTS[z]) == \
        pytest.approx(delta[0], rel=1e-12)


# --- energy ------------------------------------------------------------------

@pytest.mark.parametrize("seed", range(5))
def test_energy_is_work_of_the_forces(seed):
    """dE = Σ f dδ on random 5-contact bubbles (docs/theory.md: Energy)."""
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((5, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    f = rng.uniform(0.02, 0.5, 5)
    df = 1e-6 * rng.standard_normal(5)
    de = mw.bubble_energy(f + df, u) - mw.bubble_energy(f - df, u)
    work = f @ (mw.indentation(f + df, u) - mw.indentation(f - df, u))
    assert de == pytest.approx(work, rel=1e-8, abs=1e-16)


def test_bubble_energy_formula():
    u = SYMMETRIC[4]
    f = np.array([0.1, 0.2, 0.3, 0.4])
    g = mw.green_cos(np.clip(u @ u.T, -1, 1))
    off = sum(g[i, j] * f[i] * f[j] for i in range(4) for j in range(4) if i != j)
    direct = sum(fi**2 / (8 * PI) * (np.log(8 * PI / fi) - 4 / 3) for fi in f) + off / 2
    assert mw.bubble_energy(f, u) == pytest.approx(direct, rel=1e-13)


# --- straight chain helpers ------------------------------------------------------

def test_chain_inverse_and_limits():
    f = np.geomspace(1e-6, 8 * PI / np.e, 50)
    assert np.allclose(mw.chain_force(mw.chain_indentation(f)), f, rtol=1e-11)
    assert mw.chain_force(2 / np.e) == pytest.approx(8 * PI / np.e, rel=1e-12)
    with pytest.raises(ValueError):
        mw.chain_force(0.8)
    with pytest.raises(ValueError):
        mw.chain_force(-0.1)


def test_chain_energy_and_length_formulae():
    f, n = 0.37, 7
    delta = (f / (4 * PI)) * np.log(8 * PI / f)
    assert mw.chain_length(f, n) == pytest.approx(2 * n * (1 - delta), rel=1e-14)
    # a chain bubble: two antipodal contacts of force f
    e1 = mw.bubble_energy([f, f], SYMMETRIC[2])
    assert mw.chain_energy(f, n) == pytest.approx(n * e1, rel=1e-13)
    assert mw.chain_energy(f, n) == pytest.approx(
        n * f**2 / (4 * PI) * (np.log(8 * PI / f) - 0.5), rel=1e-13)


@pytest.mark.parametrize("f", [0.02, 0.3, 1.0])
def test_chain_de_dl_is_minus_f(f):
    n, h = 5, 1e-6
    de = _fd(lambda x: mw.chain_energy(x, n), f, h)
    dl = _fd(lambda x: mw.chain_length(x, n), f, h)
    assert de / dl == pytest.approx(-f, rel=1e-7)
