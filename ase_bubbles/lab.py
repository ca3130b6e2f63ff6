"""Experiment units: rpm, mm, g/cm³, mN/m to the project's reduced trap ratio k/γ or k/k_b, and back.

In the spinning liquid-filled tube a bubble or bead of volume V and density
ρ_p, in a liquid of density ρ_l, feels in the co-rotating frame its own
centrifugal force ρ_p V ω² r outwards and the buoyancy of the liquid's
centripetal pressure gradient ρ_l V ω² r inwards (source paper §3): the net
radial force is

    F = −Δρ V ω² r,    Δρ = ρ_l − ρ_p,    so    k = Δρ V ω²   (N/m),

a trap only for particles lighter than the liquid (Δρ > 0).  With lengths in
D and forces in γD (Morse–Witten) the trap force −k r reads
F/(γD) = −(k/γ)(r/D): the reduced trap constant is the dimensionless ratio

    k/γ = Δρ V ω² / γ                 (bubbles, γ the surface tension),
    k/k_b = Δρ V ω² / k_b             (soft spheres, k_b the pair stiffness in N/m),

and the force unit is γD (or k_b·D) in newtons.  The source paper maps bubbles
to soft spheres with k_b = γ/2, so k/k_b = 2 k/γ for the same bubbles.  V is
πD³/6 for a sphere of diameter D; a bubble given by its volume has the
volume-equivalent diameter D = (6V/π)^{1/3}.  ω = 2π rpm / 60.

Inputs in laboratory units: rotation rate in rpm, densities in g/cm³,
diameters and lengths in mm, volumes in mm³, surface tension in mN/m, bead
stiffness in N/m.  Every function checks its inputs before computing and
names the parameter it refuses.  Formulas and worked examples: docs/units.md.
"""

import math

from .validation import check_choice, check_number

#: kg/m³ per g/cm³.
G_PER_CM3 = 1000.0
#: m per mm.
MM = 1e-3
#: N/m per mN/m.
MN_PER_M = 1e-3


def angular_frequency(rpm):
    """ω in rad/s of a rotation rate in revolutions per minute: ω = 2π rpm / 60."""
    return 2.0 * math.pi * check_number("rpm (rotation rate, revolutions per minute)", rpm, low=0.0) / 60.0


def particle_size(diameter=None, volume=None):
    """``(D in m, V in m³)`` from a diameter in mm or a volume in mm³ (exactly one of the two)."""
    if (diameter is None) == (volume is None):
        raise ValueError("give exactly one of diameter (mm) and volume (mm³)")
    if diameter is not None:
        d = check_number("diameter (mm)", diameter, low=0.0, low_open=True) * MM
        return d, math.pi * d ** 3 / 6.0
    v = check_number("volume (mm³)", volume, low=0.0, low_open=True) * MM ** 3
    return (6.0 * v / math.pi) ** (1.0 / 3.0), v


def density_difference(liquid_density, particle_density):
    """Δρ = ρ_l − ρ_p in kg/m³ from densities in g/cm³; refuses Δρ ≤ 0 (no trap: flung outwards)."""
    rho_l = check_number("liquid_density (g/cm³)", liquid_density, low=0.0, low_open=True)
    rho_p = check_number("particle_density (g/cm³)", particle_density, low=0.0)
    if rho_p >= rho_l:
        raise ValueError(f"particle_density ({rho_p:g} g/cm³) must be below liquid_density ({rho_l:g} g/cm³): "
                         "a particle denser than the liquid is flung outwards, there is no trap")
    return (rho_l - rho_p) * G_PER_CM3


def trap_constant(rpm, liquid_density, particle_density, diameter=None, volume=None):
    """Trap constant k = Δρ V ω² in N/m (rpm; g/cm³; diameter in mm or volume in mm³)."""
    delta = density_difference(liquid_density, particle_density)
    _, v = particle_size(diameter, volume)
    return delta * v * angular_frequency(rpm) ** 2


def _stiffness(model, surface_tension, stiffness):
    """The reduced force constant in N/m: γ (mw), or k_b (soft: given, or γ/2 from the surface tension)."""
    check_choice("model", model, ("mw", "soft"))
    if model == "mw":
        if stiffness is not None:
            raise ValueError("stiffness (k_b) is a soft-sphere input: Morse-Witten bubbles take surface_tension")
        if surface_tension is None:
            raise ValueError("surface_tension (mN/m) is needed for Morse-Witten bubbles (k/γ)")
        return check_number("surface_tension (mN/m)", surface_tension, low=0.0, low_open=True) * MN_PER_M
    if (surface_tension is None) == (stiffness is None):
        raise ValueError("soft spheres take exactly one of stiffness (k_b in N/m) and surface_tension "
                         "(mN/m, mapped as k_b = γ/2)")
    if stiffness is not None:
        return check_number("stiffness (k_b, N/m)", stiffness, low=0.0, low_open=True)
    return 0.5 * check_number("surface_tension (mN/m)", surface_tension, low=0.0, low_open=True) * MN_PER_M


def trap_ratio(model, rpm, liquid_density, particle_density, diameter=None, volume=None,
               surface_tension=None, stiffness=None):
    """The project's dimensionless trap ratio: k/γ (``model='mw'``) or k/k_b (``'soft'``).

    Parameters
    ----------
    model : {'mw', 'soft'}
    rpm : float
        Rotation rate of the tube (revolutions per minute, ≥ 0).
    liquid_density, particle_density : float
        Densities in g/cm³ of the liquid and of the bubble or bead (the bead lighter).
    diameter, volume : float
        Particle diameter in mm, or volume in mm³ (exactly one).
    surface_tension : float
        γ in mN/m (bubbles; for soft spheres it sets k_b = γ/2).
    stiffness : float
        Soft-sphere pair stiffness k_b in N/m (instead of ``surface_tension``).
    """
    unit = _stiffness(model, surface_tension, stiffness)
    return trap_constant(rpm, liquid_density, particle_density, diameter, volume) / unit


def rotation_rate(model, ratio, liquid_density, particle_density, diameter=None, volume=None,
                  surface_tension=None, stiffness=None):
    """The rpm that gives the trap ratio ``ratio`` (k/γ or k/k_b, ≥ 0): the inverse of :func:`trap_ratio`.

    ω = sqrt(ratio × γ / (Δρ V)) (γ → k_b for soft spheres); same inputs and units.
    """
    ratio = check_number("ratio (k/γ or k/k_b)", ratio, low=0.0)
    unit = _stiffness(model, surface_tension, stiffness)
    delta = density_difference(liquid_density, particle_density)
    _, v = particle_size(diameter, volume)
    return math.sqrt(ratio * unit / (delta * v)) * 60.0 / (2.0 * math.pi)


def length_in_diameters(length, diameter=None, volume=None):
    """L/D of a cap separation ``length`` in mm, D from the diameter (mm) or volume (mm³)."""
    d, _ = particle_size(diameter, volume)
    return check_number("length (mm)", length, low=0.0, low_open=True) * MM / d


def force_unit(model, diameter=None, volume=None, surface_tension=None, stiffness=None):
    """The project's force unit in newtons: γD (mw) or k_b·D (soft); multiply a reduced force by it.

    Energies: the unit in joules is this times D (m), ``force_unit(...) * particle_size(...)[0]``.
    """
    d, _ = particle_size(diameter, volume)
    return _stiffness(model, surface_tension, stiffness) * d
