"""Exact reference: a bubble squeezed between two parallel plates (Young–Laplace).

A gravity-free bubble of fixed volume V = (4/3)πR³ and surface tension γ is
squeezed between two flat, frictionless plates at z = ±h from its centre.  The
bubble wets nothing (contact angle 180°): the free surface meets each plate
tangentially, along the rim of a flat circular facet of radius a.  Between the
rims the surface is axisymmetric with constant mean curvature, Young–Laplace

    Δp = γ (1/R₁ + 1/R₂),

a segment of a Delaunay unduloid.  This module gives the exact solution to
machine precision; it is the reference against which the Morse–Witten (MW)
law is judged (docs/theory.md: Validity).

Units: R = 1 (lengths in R), forces in γR, pressures in γ/R, areas in R²,
energies in γR² — as in the MW literature (docs/theory.md).  Convert to the
package's diameter units (D = 2R) with :mod:`ase_bubbles.units` if needed.

Meridian equations
------------------
Arc length s runs from the upper rim (r = a, z = h) down to the equator; ψ is
the angle of the tangent below the outward horizontal (ψ = 0 at the rim,
ψ = π/2 at the equator, where the surface is vertical)::

    dr/ds = cos ψ,   dz/ds = −sin ψ,   dψ/ds = Δp/γ − sin ψ / r,

whose two terms are the principal curvatures 1/R₁ = dψ/ds (meridian) and
1/R₂ = sin ψ / r (parallel).  The vertical force balance on the part of the
bubble above a horizontal cut at radius r is a first integral::

    f = π r² Δp − 2π r γ sin ψ                                        (1)

(pressure on the cut, surface tension pulling along the tangent).  At the rim
(ψ = 0) it is the facet route f = π a² Δp — the tension there is tangent to
the plate and has no normal component; at the equator (ψ = π/2) it is the
mid-plane route f = π r_eq² Δp − 2π r_eq γ.  Solving (1) for r at given ψ
gives the meridian in closed form.  With the shape parameter α = a / r_eq
and lengths scaled by r_eq (Δp r_eq/γ = 2/(1 − α²) from the equator)::

    r(ψ) / r_eq = [(1 − α²) sin ψ + sqrt((1 − α²)² sin²ψ + 4α²)] / 2
    κ(ψ) r_eq = r_eq dψ/ds = (1 + α² r_eq² / r²) / (1 − α²)   (≥ 1/(1−α²) > 0)

so the meridian is a graph over ψ ∈ [0, π/2] and the half-height, the volume
and the area are smooth quadratures (incomplete elliptic integrals)::

    h = ∫ sin ψ / κ dψ,   V = 2π ∫ r² sin ψ / κ dψ,
    A = 2π a² + 4π ∫ r / κ dψ.

They are evaluated by Gauss–Legendre quadrature on panels graded towards the
rim (the integrands have a branch point at ψ = ±i asinh[2α/(1 − α²)], which
approaches the real axis as α → 0), exact to ~1e-15.  For α < 1/2 they are
written as deficits from the sphere (1 − h, 1 − 3V/4π, A − 4π computed with
no cancellation), so δ and E keep their relative precision as f → 0.  Fixing
V = 4π/3 sets the scale; one scalar root in α (brentq) then matches a
prescribed h or f.

Independently, :func:`plates_solution` integrates the full second-order ODE
above (no first integral) with :func:`scipy.integrate.solve_ivp` from the
facet rim with the solution's a and Δp, and reports the volume it encloses
and the mid-plane force it gives: these are the ``volume`` and
``force_midplane`` checks.  ``method="shooting"`` solves the whole problem
that way — two unknowns (a, Δp), with conditions (i) ψ = π/2 exactly at z = 0
and (ii) V = 4π/3, by :func:`scipy.optimize.root`.

Energy: E = γ (A − 4πR²), the surface energy above the free sphere.  The work
done by the two plates, each advancing by dδ (δ = 1 − h per plate), is
dE = 2 f dδ.  Scaling gives a virial identity: A(V, h) is homogeneous of
degree 2 in (V^{1/3}, h) with ∂A/∂V = Δp/γ and ∂A/∂h = −2f/γ, so
3V Δp − 2 f h = 2γA, i.e. (units R, γ) E = 2π(Δp − 2) − f h exactly.

Limits: f → 0 is the sphere (a → 0, Δp → 2, a² → f/2π).  Morse–Witten for two
antipodal contacts (docs/theory.md: Analytic results) gives δ_MW(f) = (f/4π) ln(8π/f) per contact
and E_MW = (f²/4π)[ln(8π/f) − 1/2].  MW over-predicts the indentation at
given force (:func:`mw_indentation_error`): 0.31 % at f = 0.016, 1.16 % at
0.063, 4.33 % at 0.26, 8.79 % at 0.59, 14.4 % at 1.1; and E_MW exceeds the
exact energy by 1.64 % at f = 0.063 (docs/theory.md: Energy, Validity).
"""

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, root

from .kernels.morse_witten import DELTA_MAX_CHAIN, chain_force, chain_indentation

__all__ = [
    "PlatesSolution",
    "YoungLaplaceError",
    "plates_solution",
    "profile",
    "mw_indentation_error",
    "H_MIN",
    "F_MAX",
    "ALPHA_MAX",
]

#: Bubble volume in R³.
VOLUME = 4.0 * np.pi / 3.0
#: Largest shape parameter α = a / r_eq supported (the pancake limit is α → 1).
ALPHA_MAX = 1.0 - 1e-6

_GL_X, _GL_W = np.polynomial.legendre.leggauss(20)


class YoungLaplaceError(RuntimeError):
    """A root solve or the meridian integration failed to converge."""


@dataclass(frozen=True)
class PlatesSolution:
    """Exact shape of a bubble (V = 4πR³/3) between two plates at z = ±h.

    Units: lengths in R, forces in γR, pressure in γ/R, areas in R²,
    energies in γR².

    Attributes
    ----------
    h : float
        Centre-to-plate distance (half the plate separation), R.
    indentation : float
        δ = 1 − h, per plate, R.
    force : float
        Normal force on each plate, f = π a² Δp (facet route), γR.
    pressure : float
        Laplace pressure Δp = γ(1/R₁ + 1/R₂), γ/R (2 for the free sphere).
    facet_radius : float
        Radius a of the flat contact disc on each plate, R.
    equator_radius : float
        Radius r_eq of the mid-plane section (where the surface is vertical), R.
    area : float
        Total surface area A, facets included, R².
    energy : float
        Surface energy E = γ(A − 4πR²) ≥ 0, γR²; dE/dδ = 2f.  E = O(f²) is
        what remains of O(f) terms, so its relative round-off is ~1e-15/f.
    volume : float
        Volume enclosed by the meridian integrated as an ODE (solve_ivp, no
        first integral) from the rim with (a, Δp): a check, 4π/3 to ~1e-12.
    force_midplane : float
        f from the mid-plane cut, Δp π r_eq² − 2π r_eq γ, with r_eq from the
        same ODE integration: a check, equal to ``force`` to ~1e-11
        relative (~1e-12 γR absolute as f → 0).
    alpha : float
        Shape parameter a / r_eq ∈ [0, 1); 0 is the sphere.
    """

    h: float
    indentation: float
    force: float
    pressure: float
    facet_radius: float
    equator_radius: float
    area: float
    energy: float
    volume: float
    force_midplane: float
    alpha: float


# --------------------------------------------------------------------------
# closed-form meridian (units r_eq = 1) and its quadratures


def _nodes(alpha, upper=0.5 * np.pi):
    """Gauss–Legendre nodes and weights on [0, upper], graded towards ψ = 0.

    Panels [0, d], [d, 2d], [2d, 4d], … with d = asinh(2α/(1 − α²)), the
    distance of the integrands' branch point from the real axis; each panel
    sees it at ≥ its own length, so 20 nodes per panel give ~1e-16.
    """
    # Below ~1e-19 the rim layer no longer shows in double precision (α² ≪ ε²).
    d = max(np.arcsinh(2.0 * alpha / (1.0 - alpha * alpha)), upper * 2.0**-64)
    edges = [0.0]
    b = d
    while b < upper:
        edges.append(b)
        b *= 2.0
    edges.append(upper)
    edges = np.asarray(edges)
    lo, hi = edges[:-1], edges[1:]
    half = 0.5 * (hi - lo)
    psi = (0.5 * (hi + lo))[:, None] + half[:, None] * _GL_X
    w = half[:, None] * _GL_W
    return psi.ravel(), w.ravel()


def _meridian(alpha, psi):
    """r(ψ) and 1/κ(ψ) in units of r_eq (Δp r_eq / γ = 2/(1 − α²))."""
    one = 1.0 - alpha * alpha
    s = np.sin(psi)
    b = one * s
    r = 0.5 * (b + np.sqrt(b * b + 4.0 * alpha * alpha))
    if alpha == 0.0:  # the sphere: r = sin ψ, κ = 1 (avoid 0/0 at the pole)
        return r, np.ones_like(r)
    r2 = r * r
    inv_kappa = one * r2 / (r2 + alpha * alpha)
    return r, inv_kappa


#: Below this shape parameter the deficit form of :func:`_scaled` is used.
_ALPHA_DEFICIT = 0.5


def _scaled(alpha):
    """Half-height, volume and area of the bubble with r_eq = 1, shape α.

    Returns (η, ν, ΔA, H, V, A) with H = 1 − η, V = (4π/3)(1 − ν),
    A = 4π + ΔA.  The deficits are computed directly, so small forces lose
    no digits; with ε = α² and the quadratic (1 − ε) r sin ψ = r² − ε of (1)::

        1 − 1/κ      = ε (1 + r²) / (r² + ε)
        r²/κ − sin²ψ = [ε(r⁴ − 3r⁶) + ε²(3r⁶ + r²) − ε³(r⁶ + 1)] / [(1−ε)² r² (r² + ε)]
        r/κ − sin ψ  = ε [ε(r⁴ + 1) − 2r⁴] / [(1 − ε) r (r² + ε)]

    (using ∫ sin ψ = 1, ∫ sin³ψ = 2/3 over [0, π/2]).  Near the pancake limit
    α → 1 (ν → 1) the direct integrals H, V, A are the accurate ones.
    """
    psi, w = _nodes(alpha)
    r, ik = _meridian(alpha, psi)
    s = np.sin(psi)
    if alpha >= _ALPHA_DEFICIT:
        height = w @ (s * ik)
        volume = 2.0 * np.pi * (w @ (r * r * s * ik))
        area = 2.0 * np.pi * alpha * alpha + 4.0 * np.pi * (w @ (r * ik))
        return 1.0 - height, 1.0 - volume / VOLUME, area - 4.0 * np.pi, height, volume, area
    e = alpha * alpha
    r2 = r * r
    r4 = r2 * r2
    r6 = r4 * r2
    eta = w @ (s * e * (1.0 + r2) / (r2 + e))
    dv = (e * (r4 - 3.0 * r6) + e * e * (3.0 * r6 + r2) - e ** 3 * (r6 + 1.0)) / (
        (1.0 - e) ** 2 * r2 * (r2 + e))
    nu = -1.5 * (w @ (s * dv))
    da = e * (e * (r4 + 1.0) - 2.0 * r4) / ((1.0 - e) * r * (r2 + e))
    d_area = 2.0 * np.pi * e + 4.0 * np.pi * (w @ da)
    return eta, nu, d_area, 1.0 - eta, VOLUME * (1.0 - nu), 4.0 * np.pi + d_area


def _physical(alpha):
    """(δ, a, Δp, r_eq, f, E) at V = 4π/3 for shape parameter α (units R, γ)."""
    eta, nu, d_area, height, volume, area = _scaled(alpha)
    if alpha >= _ALPHA_DEFICIT:
        lam = (VOLUME / volume) ** (1.0 / 3.0)
        delta = 1.0 - lam * height
        energy = lam * lam * area - 4.0 * np.pi
    else:
        log_v = np.log1p(-nu)
        mu = np.expm1(-log_v / 3.0)  # r_eq − 1 = (V_scaled / V)^(−1/3) − 1
        lam = 1.0 + mu
        delta = eta - mu * (1.0 - eta)  # 1 − λ(1 − η)
        energy = 4.0 * np.pi * np.expm1(-2.0 * log_v / 3.0) + lam * lam * d_area
    one = 1.0 - alpha * alpha
    pressure = 2.0 / (one * lam)
    force = 2.0 * np.pi * alpha * alpha * lam / one
    # E ≥ 0 exactly (the sphere has the least area); clip round-off at f → 0.
    return delta, alpha * lam, pressure, lam, force, max(energy, 0.0)


def _force_of_alpha(alpha):
    return _physical(alpha)[4]


def _delta_of_alpha(alpha):
    return _physical(alpha)[0]


#: Smallest half-separation supported (at α = :data:`ALPHA_MAX`), R.
H_MIN = float(1.0 - _delta_of_alpha(ALPHA_MAX))
#: Largest force per plate supported (at α = :data:`ALPHA_MAX`), γR.
F_MAX = float(_force_of_alpha(ALPHA_MAX))


def _brentq(fun, lo, hi, what):
    try:
        x, info = brentq(fun, lo, hi, xtol=1e-300, rtol=4.0 * np.finfo(float).eps,
                         maxiter=400, full_output=True)
    except (ValueError, RuntimeError) as exc:
        raise YoungLaplaceError(f"root solve for {what} failed: {exc}") from exc
    if not info.converged:  # pragma: no cover
        raise YoungLaplaceError(f"root solve for {what} did not converge ({info.flag})")
    return x


def _alpha_for_delta(delta):
    if delta == 0.0:
        return 0.0
    return _brentq(lambda a: _delta_of_alpha(a) - delta, 0.0, ALPHA_MAX, f"δ = {delta}")


def _alpha_for_force(f):
    if f == 0.0:
        return 0.0
    # f ≈ 2πα² for small α; f(α) is increasing, so bracket near the guess.
    hi = min(ALPHA_MAX, 2.0 * np.sqrt(f / (2.0 * np.pi)))
    if _force_of_alpha(hi) < f:
        hi = ALPHA_MAX
    return _brentq(lambda a: _force_of_alpha(a) - f, 0.0, hi, f"f = {f}")


# --------------------------------------------------------------------------
# the full ODE, integrated by solve_ivp (independent of the first integral)


def _rhs(pressure):
    def rhs(s, y):
        r, z, psi, v, a = y
        sp, cp = np.sin(psi), np.cos(psi)
        return [cp, -sp, pressure - sp / r, np.pi * r * r * sp, 2.0 * np.pi * r]
    return rhs


def _equator_event(s, y):
    return y[2] - 0.5 * np.pi


_equator_event.terminal = True
_equator_event.direction = 1.0


def _integrate(a, pressure, h):
    """Integrate the meridian ODE from the rim (a, h, ψ = 0) to ψ = π/2.

    State (r, z, ψ, V_half, A_side); DOP853, rtol 1e-12, terminal event at
    ψ = π/2.  Returns (z_eq, r_eq, V, A, sol) with V and A those of the whole
    bubble (both halves, facets included).  Raises :class:`YoungLaplaceError`
    for invalid (a, Δp) or if the tangent never turns vertical.
    """
    if not (a > 0.0 and pressure > 0.0 and np.isfinite(a) and np.isfinite(pressure)):
        raise YoungLaplaceError(f"bad shooting parameters a = {a}, Δp = {pressure}")
    # By (1), sin ψ / r ≤ Δp/2, so dψ/ds ≥ Δp/2 and ψ reaches π/2 within
    # s = π/Δp; 4π/Δp is ample.
    s_max = 4.0 * np.pi / pressure
    sol = solve_ivp(_rhs(pressure), (0.0, s_max), [a, h, 0.0, 0.0, 0.0], method="DOP853",
                    rtol=1e-12, atol=1e-14, events=_equator_event)
    if sol.status != 1 or len(sol.t_events[0]) == 0:
        raise YoungLaplaceError(
            f"meridian from a = {a:.6g}, Δp = {pressure:.6g} never turns vertical "
            f"({sol.message})")
    r_eq, z_eq, _, v_half, a_half = sol.y_events[0][0]
    return z_eq, r_eq, 2.0 * v_half, 2.0 * (a_half + np.pi * a * a), sol


def _checks(a, pressure, h):
    """(V, f_midplane) of the shape shot from the rim with (a, Δp)."""
    if a == 0.0:  # the sphere: nothing to integrate (r = 0 is singular)
        return VOLUME, 0.0
    _, r_eq, volume, _, _ = _integrate(a, pressure, h)
    return volume, pressure * np.pi * r_eq * r_eq - 2.0 * np.pi * r_eq


def _shoot_h(h):
    """Two-unknown shooting on (a, Δp) at given h (``method="shooting"``)."""
    if h == 1.0:
        return 0.0, 2.0
    # Independent start: the MW facet a² ≈ f/2π with f from δ_MW(f) = 1 − h
    # where MW applies; a chopped-sphere facet otherwise.
    delta = 1.0 - h
    if delta < 0.5 * DELTA_MAX_CHAIN:
        f0 = float(chain_force(delta))
        x0 = np.log([np.sqrt(f0 / (2.0 * np.pi)), 2.0])
    else:
        x0 = np.log([np.sqrt(1.0 - h * h), 1.0 / h])

    def residual(x):
        a, p = np.exp(x)
        try:
            z_eq, _, volume, _, _ = _integrate(a, p, h)
        except YoungLaplaceError:
            return [1e3, 1e3]
        return [z_eq / h, volume / VOLUME - 1.0]

    sol = root(residual, x0, method="hybr", options={"xtol": 1e-13})
    res = np.abs(residual(sol.x))
    # hybr may report "no progress" once at round-off; the residual decides.
    if res.max() > 1e-10:
        raise YoungLaplaceError(f"shooting at h = {h} did not converge: {sol.message} "
                                f"(residuals {res})")
    a, p = np.exp(sol.x)
    return a, p


def _shoot_force(f):
    """One-unknown shooting at given f: Δp = f/πa², V(a) = 4π/3 fixes a; h = drop."""
    if f == 0.0:
        return 0.0, 2.0, 1.0

    def residual(x):
        a = np.exp(x[0])
        try:
            z_eq, _, volume, _, _ = _integrate(a, f / (np.pi * a * a), 0.0)
        except YoungLaplaceError:
            return [1e3]
        return [volume / VOLUME - 1.0]

    x0 = [0.5 * np.log(f / (2.0 * np.pi))] if f < 1.0 else [np.log(np.sqrt(f / (2.0 * np.pi)) + 0.1)]
    sol = root(residual, x0, method="hybr", options={"xtol": 1e-13})
    res = abs(residual(sol.x)[0])
    if res > 1e-10:
        raise YoungLaplaceError(f"shooting at f = {f} did not converge: {sol.message} "
                                f"(residual {res})")
    a = float(np.exp(sol.x[0]))
    p = f / (np.pi * a * a)
    z_eq = _integrate(a, p, 0.0)[0]
    return a, p, -z_eq


# --------------------------------------------------------------------------
# public API


def _check_scalar(x, name):
    try:
        x = float(x)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real number, got {x!r}") from exc
    if not np.isfinite(x):
        raise ValueError(f"{name} must be finite, got {x}")
    return x


def _check_force(force):
    force = _check_scalar(force, "force")
    if not (0.0 <= force <= F_MAX):
        raise ValueError(f"force must lie in [0, F_MAX] = [0, {F_MAX:.4g}] (units of γR), "
                         f"got {force}")
    return force


def plates_solution(h=None, force=None, *, method="quadrature"):
    """Exact Young–Laplace shape of a bubble squeezed between two plates.

    A bubble of volume 4πR³/3 between frictionless plates at z = ±h (contact
    angle 180°, gravity-free); see the module docstring for the equations.
    Give exactly one of ``h`` and ``force``.

    Parameters
    ----------
    h : float, optional
        Centre-to-plate distance in R, in (:data:`H_MIN`, 1].  h = 1 is the
        free sphere.  Indentation per plate δ = 1 − h.
    force : float, optional
        Normal force on each plate in γR, in [0, :data:`F_MAX`].
    method : {"quadrature", "shooting"}
        "quadrature" (default): closed-form meridian from the first integral
        f = π r² Δp − 2π r γ sin ψ, quadratures to ~1e-15, one brentq root in
        α = a/r_eq.  "shooting": integrate the Young–Laplace ODE
        dψ/ds = Δp/γ − sin ψ/r from the facet rim with solve_ivp and solve
        for (a, Δp) with scipy.optimize.root: an independent route, ~10×
        slower, accurate to ~1e-10 (its energy A − 4π to ~1e-13 γR²
        absolute); it starts from the MW law and converges over the tested
        range 1e-6 ≤ δ ≤ 0.99.

    Returns
    -------
    PlatesSolution
        Lengths in R, force in γR, pressure in γ/R, area in R², energy
        E = γ(A − 4πR²) in γR².  ``volume`` and ``force_midplane`` are
        independent checks from the ODE integration.

    Raises
    ------
    ValueError
        Both or neither of h, force given; non-finite input; h ∉ (H_MIN, 1];
        force < 0 or > F_MAX; unknown method.
    YoungLaplaceError
        A root solve or the ODE integration did not converge.

    Examples
    --------
    >>> s = plates_solution(force=0.063)
    >>> print(f"{s.indentation:.6f} {s.pressure:.6f} {s.facet_radius:.6f}")
    0.029679 2.010001 0.099884
    """
    if (h is None) == (force is None):
        raise ValueError("give exactly one of h (centre-to-plate distance) and force")
    if method not in ("quadrature", "shooting"):
        raise ValueError(f"method must be 'quadrature' or 'shooting', got {method!r}")
    if h is not None:
        h = _check_scalar(h, "h")
        if not (H_MIN < h <= 1.0):
            raise ValueError(f"h must lie in (H_MIN, 1] = ({H_MIN:.3g}, 1] (units of R), got {h}")
    else:
        force = _check_force(force)

    if method == "quadrature":
        alpha = _alpha_for_delta(1.0 - h) if h is not None else _alpha_for_force(force)
        delta, a, p, r_eq, f, energy = _physical(alpha)
        if h is not None:
            delta = 1.0 - h  # exact by construction; avoid a round-off echo
        elif force == 0.0:
            f = 0.0
        hh = 1.0 - delta
    else:
        if h is not None:
            a, p = _shoot_h(h)
            hh = h
        else:
            a, p, hh = _shoot_force(force)
        if a == 0.0:
            r_eq, area, f = 1.0, 4.0 * np.pi, 0.0
        else:
            _, r_eq, _, area, _ = _integrate(a, p, hh)
            f = np.pi * a * a * p
        alpha = a / r_eq
        delta, energy = 1.0 - hh, area - 4.0 * np.pi

    volume, f_mid = _checks(a, p, hh)
    values = (hh, delta, f, p, a, r_eq, 4.0 * np.pi + energy, energy, volume, f_mid, alpha)
    if not np.all(np.isfinite(values)):  # pragma: no cover - defensive
        raise YoungLaplaceError(f"non-finite solution {values}")
    return PlatesSolution(*(float(v) for v in values))


def profile(solution, n=200, facets=True):
    """Meridian (r, z) of a :class:`PlatesSolution`, for plotting.

    Parameters
    ----------
    solution : PlatesSolution
    n : int
        Number of points on the free surface, from the upper rim (a, h) over
        the equator (r_eq, 0) to the lower rim (a, −h), uniform in the
        tangent angle ψ ∈ [0, π] (n ≥ 2).
    facets : bool
        If true (default) and a > 0, prepend (0, h) and append (0, −h), so
        the curve runs along the upper facet, the free surface and the lower
        facet.

    Returns
    -------
    r, z : ndarray
        In R, n + 2 points with the facets (n without, or for the sphere).
        Closed form r(ψ); z(ψ) = h − ∫₀^ψ sin ψ'/κ dψ' by quadrature.
    """
    n = int(n)
    if n < 2:
        raise ValueError(f"n must be at least 2, got {n}")
    alpha, lam, h = solution.alpha, solution.equator_radius, solution.h
    psi = np.linspace(0.0, np.pi, n)
    mirror = psi > 0.5 * np.pi
    half = np.where(mirror, np.pi - psi, psi)
    r, _ = _meridian(alpha, half)
    drop = np.empty(n)
    for k, u in enumerate(half):
        if u == 0.0:
            drop[k] = 0.0
            continue
        x, w = _nodes(alpha, u)
        _, ik = _meridian(alpha, x)
        drop[k] = w @ (np.sin(x) * ik)
    z = h - lam * drop
    z[mirror] = -z[mirror]
    r = lam * r
    if facets and solution.facet_radius > 0.0:
        r = np.concatenate([[0.0], r, [0.0]])
        z = np.concatenate([[h], z, [-h]])
    return r, z


def mw_indentation_error(forces):
    """Relative over-prediction of the indentation by Morse–Witten at given force.

    ε(f) = δ_MW(f) / δ_exact(f) − 1, with δ_MW(f) = (f/4π) ln(8π/f), the MW
    indentation per contact of a bubble with two antipodal contacts
    (docs/theory.md: Analytic results), and δ_exact = 1 − h the exact Young–Laplace indentation
    per plate at the same force (:func:`plates_solution`).  ε(0) = 0 (MW is
    exact to leading order); ε ≈ 0.3 %, 1.2 %, 4.3 %, 8.8 %, 14 % at
    f = 0.016, 0.063, 0.26, 0.59, 1.1 (docs/theory.md: Validity).

    Parameters
    ----------
    forces : float or array_like
        Forces per plate in γR, each in [0, :data:`F_MAX`].  (δ_MW itself is
        monotone only for f < 8π/e ≈ 9.2.)

    Returns
    -------
    float or ndarray
        Dimensionless, same shape as ``forces``.
    """
    f = np.asarray(forces, dtype=float)
    out = np.empty(f.shape)
    for idx, fk in np.ndenumerate(f):
        if fk == 0.0:
            out[idx] = 0.0
            continue
        exact = _delta_of_alpha(_alpha_for_force(_check_force(fk)))
        out[idx] = float(chain_indentation(fk)) / exact - 1.0
    return float(out) if out.ndim == 0 else out
