"""The Morse–Witten law for a weakly deformed bubble (pure numpy, no ASE).

Units: radius R = 1, forces in γR, lengths (indentations) in R, energies in
γR².  The calculator converts to diameter units (see :mod:`ase_bubbles.units`).

A bubble with point forces f_i at contacts i (directions from its centre) has
surface displacement at contact i (Morse & Witten 1993, Europhys. Lett. 22,
549; Lacasse, Grest & Levine 1996, Phys. Rev. E 54, 5436; docs/theory.md: The displacement law)::

    x_i = s(f_i) − Σ_{j≠i} G(θ_ij) f_j,   s(f) = (f/24π)[5 + 6 ln(f/8π)]
    G(θ) = −(1/4π){1/2 + (4/3)cos θ + cos θ ln[sin²(θ/2)]}

x_i < 0 is an indentation δ_i = −x_i.  The stored energy (docs/theory.md: Energy) is
E = Σ_i (f_i²/8π)[ln(8π/f_i) − 4/3] + ½ Σ_{i≠j} G(θ_ij) f_i f_j.
All f-functions are vectorised and take their limits at f = 0 (never NaN).
"""

import numpy as np
from scipy.special import lambertw

EIGHT_PI = 8.0 * np.pi
#: Force (γR) beyond which s(f) is no longer decreasing: s′(8π e^{−11/6}) = 0.
F_MAX_MONOTONE = EIGHT_PI * np.exp(-11.0 / 6.0)
#: Largest straight-chain indentation Δ(f) = (f/4π) ln(8π/f), reached at f = 8π/e.
DELTA_MAX_CHAIN = 2.0 / np.e
#: Coordination constants C_z of :func:`coordination_indentation` (docs/theory.md: Analytic results).
COORDINATION_CONSTANTS = {2: 0.0, 4: -1.4054651081081642, 6: -2.0,
                          12: -2.8479552951799794}


def flogf(f):
    """f ln(f/8π) with its limit 0 at f = 0 (f ≥ 0, γR)."""
    f = np.asarray(f, dtype=float)
    return f * np.log(np.maximum(f, 1e-300) / EIGHT_PI)


def self_term(f):
    """Self displacement s(f) = (f/24π)[5 + 6 ln(f/8π)] in R, f in γR.

    Morse & Witten 1993; docs/theory.md: The displacement law  s(0) = 0; s < 0 (indentation) for
    f < 8π e^{−5/6}.
    """
    f = np.asarray(f, dtype=float)
    return (5.0 * f + 6.0 * flogf(f)) / (24.0 * np.pi)


def self_term_derivative(f):
    """ds/df = (1/24π)[11 + 6 ln(f/8π)] in R/(γR); −inf at f = 0.

    Negative (stiffening compliance) for f < :data:`F_MAX_MONOTONE`.
    """
    f = np.asarray(f, dtype=float)
    with np.errstate(divide="ignore"):
        return (11.0 + 6.0 * np.log(f / EIGHT_PI)) / (24.0 * np.pi)


def self_potential(f):
    """Ŝ(f) = −∫₀^f s = (f²/8π)[ln(8π/f) − 1/3] in γR², f in γR.

    The per-side self term of the contact potential Φ (docs/theory.md: The contact problem,
    :mod:`ase_bubbles.kernels.contacts`).  Ŝ(0) = 0.
    """
    f = np.asarray(f, dtype=float)
    return -(f * flogf(f) + f * f / 3.0) / EIGHT_PI


def contact_energy(f):
    """Self energy of one contact side (f²/8π)[ln(8π/f) − 4/3] in γR².

    The diagonal term of E_bubble, docs/theory.md: Energy.  Zero at f = 0.
    """
    f = np.asarray(f, dtype=float)
    return -(f * flogf(f) + 4.0 * f * f / 3.0) / EIGHT_PI


def green_cos_open(c):
    """G(c) = −(1/4π){1/2 + c[4/3 + ln((1−c)/2)]} for c = cos θ < 1, unchecked.

    The hot-path form of :func:`green_cos` (no guards; c ≥ 1 gives nan/inf).
    """
    return (0.5 + c * (4.0 / 3.0 + np.log(0.5 - 0.5 * c))) * (-0.25 / np.pi)


def green_cos(c):
    """G as a function of c = cos θ: −(1/4π){1/2 + 4c/3 + c ln[(1−c)/2]}.

    Dimensionless compliance (R per γR).  Uses sin²(θ/2) = (1−c)/2; +inf at
    c = 1 (coincident contacts), G(−1) = 5/24π.  Morse & Witten 1993.
    """
    c = np.asarray(c, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        g = green_cos_open(c)
    return np.where(c >= 1.0, np.inf, g)


def green_cos_derivative(c):
    """dG/dc = −(1/4π){4/3 + ln[(1−c)/2] − c/(1−c)}, c = cos θ.

    Equals −11/24π at c = −1; −inf at c = 1.  Used for the bending forces.
    """
    c = np.asarray(c, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = -(4.0 / 3.0 + np.log(0.5 * (1.0 - c)) - c / (1.0 - c)) / (4.0 * np.pi)
    return np.where(c >= 1.0, -np.inf, d)


def green(theta):
    """G(θ) = −(1/4π){1/2 + (4/3)cos θ + cos θ ln[sin²(θ/2)]}, θ in rad.

    Morse & Witten 1993; docs/theory.md: The displacement law  ∫G dΩ = ∫G cos θ dΩ = 0.
    """
    return green_cos(np.cos(theta))


def _green_minimum():
    from scipy.optimize import brentq
    c = brentq(green_cos_derivative, 0.0, 0.5, xtol=1e-15)
    return float(green_cos(c))


#: min_θ G(θ) ≈ −0.0468 (at cos θ ≈ 0.256): the largest outward bulge per
#: unit force, used to bound where new contacts can appear.
GREEN_MIN = _green_minimum()


def indentation(forces, directions):
    """Indentations δ_i = −x_i = −s(f_i) + Σ_{j≠i} G(θ_ij) f_j of one bubble.

    Parameters
    ----------
    forces : (k,) array, γR
    directions : (k, 3) array of unit vectors from the centre to the contacts

    Returns
    -------
    (k,) array in R (positive = indented).  docs/theory.md: The displacement law.
    """
    f = np.asarray(forces, dtype=float)
    u = np.asarray(directions, dtype=float)
    g = green_cos(np.clip(u @ u.T, -1.0, 1.0))
    np.fill_diagonal(g, 0.0)
    return -self_term(f) + g @ f


def bubble_energy(forces, directions):
    """Stored energy of one bubble in γR² (docs/theory.md: Energy).

    E = Σ_i (f_i²/8π)[ln(8π/f_i) − 4/3] + ½ Σ_{i≠j} G(θ_ij) f_i f_j, with
    forces (k,) in γR and unit contact directions (k, 3).
    """
    f = np.asarray(forces, dtype=float)
    u = np.asarray(directions, dtype=float)
    g = green_cos(np.clip(u @ u.T, -1.0, 1.0))
    np.fill_diagonal(g, 0.0)
    return float(contact_energy(f).sum() + 0.5 * f @ g @ f)


def coordination_indentation(f, c_z):
    """Indentation (f/4π)[ln(8π/f) + C_z] (R) for z symmetric contacts of force f.

    C_z = −5/6 + 4π Σ_{j≠i} G(θ_ij); see :data:`COORDINATION_CONSTANTS`
    (docs/theory.md: Analytic results).  Zero at f = 0.
    """
    f = np.asarray(f, dtype=float)
    return -(flogf(f) - c_z * f) / (4.0 * np.pi)


def coordination_constant(directions):
    """C_z = −5/6 + 4π Σ_{j≠0} G(θ_0j) seen from contact 0 of unit ``directions``."""
    u = np.asarray(directions, dtype=float)
    return float(-5.0 / 6.0 + 4.0 * np.pi * green_cos(np.clip(u[1:] @ u[0], -1, 1)).sum())


def chain_indentation(f):
    """Δ(f) = (f/4π) ln(8π/f) in R: indentation per contact of a bubble with two
    antipodal contacts of force f (γR).  docs/theory.md: Analytic results."""
    return coordination_indentation(f, 0.0)


def chain_force(delta):
    """Inverse of :func:`chain_indentation` on the physical branch f < 8π/e.

    f = −4πΔ / W₋₁(−Δ/2) (Lambert W, lower branch), Δ in R, 0 ≤ Δ ≤ 2/e;
    returns γR, 0 at Δ = 0.
    """
    d = np.asarray(delta, dtype=float)
    if np.any((d < 0) | (d > DELTA_MAX_CHAIN * (1 + 1e-12))):
        raise ValueError("chain indentation must lie in [0, 2/e]")
    d = np.minimum(d, DELTA_MAX_CHAIN)
    z = -0.5 * d
    # scipy returns NaN exactly at the branch point z = −1/e, where W = −1.
    w = np.where(z <= -1.0 / np.e, -1.0, lambertw(np.maximum(z, -1.0 / np.e), k=-1).real)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(d > 0, -4.0 * np.pi * d / w, 0.0)


def chain_length(f, n_bubbles):
    """Cap separation of a straight chain in R: L = 2N[1 − Δ(f)] (L/D = N[1 − Δ])."""
    return 2.0 * n_bubbles * (1.0 - chain_indentation(f))


def chain_energy(f, n_bubbles):
    """Straight-chain energy N (f²/4π)[ln(8π/f) − 1/2] in γR² (docs/theory.md: Analytic results)."""
    f = np.asarray(f, dtype=float)
    return -n_bubbles * (f * flogf(f) + 0.5 * f * f) / (4.0 * np.pi)
