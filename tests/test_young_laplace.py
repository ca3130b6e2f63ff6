"""Tests of the exact Young–Laplace reference for a bubble between two plates.

Units R = 1, forces in γR, energies in γR² (docs/theory.md).  The published
comparison with Morse–Witten is docs/theory.md: Energy, Validity.
"""

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ase_bubbles import young_laplace as yl
from ase_bubbles.kernels.morse_witten import bubble_energy, chain_energy, chain_indentation, green
from ase_bubbles.young_laplace import (F_MAX, H_MIN, PlatesSolution, YoungLaplaceError,
                                       mw_indentation_error, plates_solution, profile)

FOUR_PI_3 = 4.0 * np.pi / 3.0
# A spread of plate positions, from barely touching to a flat pancake.
H_VALUES = [1.0 - 1e-9, 0.9999, 0.99, 0.97, 0.9, 0.75, 0.5, 0.3, 0.1, 0.01]


@pytest.fixture(scope="module")
def solutions():
    return [plates_solution(h=h) for h in H_VALUES]


# --------------------------------------------------------------------------
# limits


@pytest.mark.parametrize("kw", [{"h": 1.0}, {"force": 0.0}])
def test_free_sphere(kw):
    s = plates_solution(**kw)
    assert (s.h, s.indentation, s.force, s.facet_radius, s.alpha) == (1.0, 0.0, 0.0, 0.0, 0.0)
    assert s.pressure == 2.0 and s.equator_radius == 1.0
    assert s.area == pytest.approx(4.0 * np.pi, rel=1e-15) and s.energy == 0.0
    assert s.volume == pytest.approx(FOUR_PI_3, rel=1e-15)


def test_small_force_limit_is_the_sphere_and_mw():
    forces = np.array([1e-10, 1e-8, 1e-6, 1e-4, 1e-2])
    sols = [plates_solution(force=f) for f in forces]
    p = np.array([s.pressure for s in sols])
    a = np.array([s.facet_radius for s in sols])
    # Δp → 2 with Δp − 2 ≈ f/2π, and the facet a² → f/2π (shapes.py uses this)
    np.testing.assert_allclose((p - 2.0) * 2.0 * np.pi / forces, 1.0, atol=3 * forces.max())
    np.testing.assert_allclose(2.0 * np.pi * a**2 / forces, 1.0, atol=forces.max())
    # MW is asymptotically exact: the relative error vanishes like ~0.2 f
    eps = mw_indentation_error(forces)
    assert np.all(eps > 0)
    np.testing.assert_allclose(eps / forces, 0.22, atol=0.03)
    # and so is the MW energy (order f² ln f), to ~0.27 f; E itself carries a
    # relative round-off ~1e-15/f (it is O(f²) out of O(f) terms)
    e = np.array([s.energy for s in sols])
    assert np.all(np.abs(chain_energy(forces, 1) / e - 1) < 0.3 * forces + 1e-15 / forces)


def test_pancake_limit():
    # h → 0: a flat disc of radius a with V ≈ 2π a² h and a half-torus rim.
    s = plates_solution(h=1e-3)
    assert s.equator_radius - s.facet_radius == pytest.approx(s.h, rel=0.01)
    assert s.pressure * s.h == pytest.approx(1.0, rel=0.02)  # Δp ≈ γ/h
    assert 2 * np.pi * s.facet_radius**2 * s.h == pytest.approx(FOUR_PI_3, rel=0.05)


# --------------------------------------------------------------------------
# invariants


def test_volume_conserved(solutions):
    for s in solutions:
        assert abs(s.volume - FOUR_PI_3) < 1e-10


def test_force_balance_two_routes(solutions):
    # facet: f = π a² Δp; mid-plane cut: f = π r_eq² Δp − 2π r_eq γ
    for s in solutions:
        assert s.force == pytest.approx(np.pi * s.facet_radius**2 * s.pressure, rel=1e-14)
        assert s.force_midplane == pytest.approx(s.force, rel=1e-9, abs=1e-11)
        # the same with the closed-form equator radius
        mid = np.pi * s.equator_radius**2 * s.pressure - 2 * np.pi * s.equator_radius
        assert mid == pytest.approx(s.force, rel=1e-12, abs=1e-14)


def test_virial_identity(solutions):
    # scaling of A(V, h): 3VΔp − 2fh = 2A, i.e. E = 2π(Δp − 2) − f h
    for s in solutions:
        assert 2 * np.pi * (s.pressure - 2) - s.force * s.h == pytest.approx(
            s.energy, rel=1e-11, abs=1e-13)


def test_energy_is_the_work_of_the_plates():
    # two plates each advancing by dδ: dE = 2 f dδ (δ = 1 − h); 5-point stencil
    for h in [0.999, 0.97, 0.8, 0.5, 0.2, 0.05]:
        d = 1e-3 * min(h, 1 - h)
        e = [plates_solution(h=h + k * d).energy for k in (-2, -1, 1, 2)]
        de_dh = (e[0] - 8 * e[1] + 8 * e[2] - e[3]) / (12 * d)
        assert -de_dh == pytest.approx(2 * plates_solution(h=h).force, rel=1e-8)


def test_monotone_in_indentation(solutions):
    hs = [s.h for s in solutions]
    assert np.all(np.diff(hs) < 0)
    for name in ["force", "pressure", "facet_radius", "equator_radius", "area", "energy", "alpha"]:
        v = [getattr(s, name) for s in solutions]
        assert np.all(np.diff(v) > 0), name
    for s in solutions:
        assert 0 < s.facet_radius < s.equator_radius and s.equator_radius >= 1.0 > s.h
        assert s.indentation == 1.0 - s.h


def test_inverse_round_trip(solutions):
    for s in solutions:
        t = plates_solution(force=s.force)
        assert t.h == pytest.approx(s.h, rel=1e-12, abs=1e-13)
        assert t.pressure == pytest.approx(s.pressure, rel=1e-12)
        assert t.energy == pytest.approx(s.energy, rel=1e-9, abs=1e-15)
    assert plates_solution(force=0.26).force == pytest.approx(0.26, rel=1e-14)


def test_never_nan_over_the_whole_range():
    hs = np.concatenate([1.0 - np.logspace(-15, -1, 8), np.linspace(0.85, 0.05, 6),
                         [1.0001 * H_MIN]])
    fs = np.concatenate([[1e-300, 1e-20], np.logspace(-12, 7, 10), [0.999 * F_MAX]])
    sols = [plates_solution(h=h) for h in hs] + [plates_solution(force=f) for f in fs]
    for s in sols:
        values = np.array(dataclasses.astuple(s))
        assert np.all(np.isfinite(values)), s
        assert s.energy >= 0.0 and 0.0 <= s.alpha < 1.0


# --------------------------------------------------------------------------
# the independent shooting solution (solve_ivp + optimize.root on (a, Δp))


@pytest.mark.parametrize("kw", [{"h": 0.97}, {"h": 0.7}, {"force": 0.26}])
def test_shooting_agrees_with_quadrature(kw):
    q = plates_solution(**kw)
    s = plates_solution(**kw, method="shooting")
    for name in ["h", "force", "pressure", "facet_radius", "equator_radius", "area"]:
        assert getattr(s, name) == pytest.approx(getattr(q, name), rel=1e-9), name
    assert s.energy == pytest.approx(q.energy, rel=1e-8)
    assert abs(s.volume - FOUR_PI_3) < 1e-10


def test_bad_shooting_parameters_raise():
    for a, p in [(0.0, 2.0), (0.5, -1.0), (np.nan, 2.0), (0.5, np.inf)]:
        with pytest.raises(YoungLaplaceError):
            yl._integrate(a, p, 0.9)


class _Stalled:
    def __init__(self, x0):
        self.x, self.success, self.message = np.asarray(x0, float), False, "stalled"


def test_unconverged_root_solves_raise(monkeypatch):
    monkeypatch.setattr(yl, "root", lambda fun, x0, **kw: _Stalled(np.asarray(x0) + 0.3))
    with pytest.raises(YoungLaplaceError, match="did not converge"):
        plates_solution(h=0.9, method="shooting")
    with pytest.raises(YoungLaplaceError, match="did not converge"):
        plates_solution(force=0.5, method="shooting")

    def no_brentq(f, a, b, **kw):
        raise RuntimeError("Failed to converge after 400 iterations")
    monkeypatch.setattr(yl, "brentq", no_brentq)
    with pytest.raises(YoungLaplaceError, match="failed"):
        plates_solution(h=0.9)


# --------------------------------------------------------------------------
# the published comparison with Morse–Witten (docs/theory.md: Energy, Validity)

# (f, stated over-prediction %, tolerance: half a unit of the last stated digit)
PUBLISHED = [(0.016, 0.3, 0.05), (0.063, 1.2, 0.05), (0.26, 4.3, 0.05), (0.59, 8.8, 0.05),
             (1.1, 14.0, 0.5)]


@pytest.mark.parametrize("f, stated, tol", PUBLISHED)
def test_mw_indentation_error_published(f, stated, tol):
    assert 100 * mw_indentation_error(f) == pytest.approx(stated, abs=tol)


def test_mw_indentation_error_values():
    # more digits, as computed here (regression), and the definition
    forces = np.array([p[0] for p in PUBLISHED])
    eps = mw_indentation_error(forces)
    np.testing.assert_allclose(
        eps, [0.0031243808740, 0.011643033366, 0.043258067131, 0.087900495948, 0.14366525220],
        rtol=1e-9)
    exact = np.array([plates_solution(force=f).indentation for f in forces])
    np.testing.assert_allclose(eps, chain_indentation(forces) / exact - 1, rtol=1e-12)
    assert isinstance(mw_indentation_error(0.1), float) and mw_indentation_error(0.0) == 0.0
    assert mw_indentation_error(np.zeros((2, 3))).shape == (2, 3)


def test_mw_energy_two_antipodal_contacts():
    f = 0.063
    # docs/theory.md: Energy with two antipodal contacts: 2 (f²/8π)[ln(8π/f) − 4/3] + G(π) f²
    e_mw = 2 * f**2 / (8 * np.pi) * (np.log(8 * np.pi / f) - 4 / 3) + green(np.pi) * f**2
    assert green(np.pi) == pytest.approx(5 / (24 * np.pi), rel=1e-14)
    assert e_mw == pytest.approx(f**2 / (4 * np.pi) * (np.log(8 * np.pi / f) - 0.5), rel=1e-14)
    assert e_mw == pytest.approx(bubble_energy([f, f], [[0, 0, 1], [0, 0, -1]]), rel=1e-14)
    assert e_mw == pytest.approx(float(chain_energy(f, 1)), rel=1e-14)
    exact = plates_solution(force=f).energy
    assert 100 * (e_mw / exact - 1) == pytest.approx(1.6, abs=0.05)  # published: 1.6 %


# --------------------------------------------------------------------------
# profile


def test_profile_matches_an_independent_ode():
    s = plates_solution(force=1.1)
    n = 81  # odd: the equator is a sample
    r, z = profile(s, n=n)
    assert r.shape == z.shape == (n + 2,)
    assert (r[0], z[0], r[-1], z[-1]) == (0.0, s.h, 0.0, -s.h)
    assert r[1] == pytest.approx(s.facet_radius, rel=1e-14) and z[1] == s.h
    np.testing.assert_allclose(r[1:-1], r[1:-1][::-1], rtol=1e-14)
    np.testing.assert_allclose(z[1:-1], -z[1:-1][::-1], atol=1e-14)
    assert r[n // 2 + 1] == pytest.approx(s.equator_radius, rel=1e-14)
    assert abs(z[n // 2 + 1]) < 1e-13

    # Young–Laplace in the tangent angle (not the module's arc-length form):
    # dr/dψ = cos ψ/κ, dz/dψ = −sin ψ/κ, κ = Δp − sin ψ / r.
    def rhs(psi, y):
        kappa = s.pressure - np.sin(psi) / y[0]
        return [np.cos(psi) / kappa, -np.sin(psi) / kappa, np.pi * y[0] ** 2 * np.sin(psi) / kappa]

    psi = np.linspace(0.0, np.pi, n)[: n // 2 + 1]
    sol = solve_ivp(rhs, (0.0, np.pi / 2), [s.facet_radius, s.h, 0.0], t_eval=psi,
                    method="DOP853", rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(sol.y[0], r[1: n // 2 + 2], rtol=1e-10)
    np.testing.assert_allclose(sol.y[1], z[1: n // 2 + 2], atol=1e-10)
    assert 2 * sol.y[2, -1] == pytest.approx(FOUR_PI_3, rel=1e-10)


def test_profile_encloses_the_volume():
    s = plates_solution(h=0.6)
    r, z = profile(s, n=4001)
    volume = -np.sum(0.5 * np.pi * (r[1:] ** 2 + r[:-1] ** 2) * np.diff(z))
    assert volume == pytest.approx(FOUR_PI_3, rel=1e-5)


def test_profile_of_the_sphere_and_options():
    r, z = profile(plates_solution(h=1.0), n=5)
    np.testing.assert_allclose(r, [0, np.sqrt(0.5), 1, np.sqrt(0.5), 0], atol=1e-15)
    np.testing.assert_allclose(z, [1, np.sqrt(0.5), 0, -np.sqrt(0.5), -1], atol=1e-15)
    r, z = profile(plates_solution(h=0.9), n=10, facets=False)
    assert r.shape == (10,) and r[0] > 0
    with pytest.raises(ValueError):
        profile(plates_solution(h=0.9), n=1)


# --------------------------------------------------------------------------
# API and validation


def test_solution_is_frozen():
    s = plates_solution(h=0.9)
    assert isinstance(s, PlatesSolution)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.h = 0.5


@pytest.mark.parametrize("kw", [
    {}, {"h": 0.9, "force": 0.1},
    {"h": 1.0 + 1e-12}, {"h": H_MIN}, {"h": 0.0}, {"h": -0.5}, {"h": np.nan}, {"h": np.inf},
    {"h": "x"}, {"force": -1e-12}, {"force": np.nan}, {"force": np.inf}, {"force": 1.01 * F_MAX},
    {"h": 0.9, "method": "magic"},
])
def test_bad_input_raises_value_error(kw):
    with pytest.raises(ValueError):
        plates_solution(**kw)


def test_mw_indentation_error_rejects_bad_forces():
    for bad in [-0.1, np.nan, [0.1, -1.0]]:
        with pytest.raises(ValueError):
            mw_indentation_error(bad)
