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
names the parameter it refuses; the allowed ranges (:data:`LIMITS`) are far
wider than any tube experiment and keep every result a finite number.  A trap
ratio outside :data:`RATIO_RANGE`, where the models and the source paper
apply, is computed with a :class:`TrapRatioWarning` that names the input that
looks off by a unit (a surface tension in N/m, a diameter in µm).  Formulas
and worked examples: docs/units.md.
"""

import math
import warnings

from .validation import check_choice, check_number

#: kg/m³ per g/cm³.
G_PER_CM3 = 1000.0
#: m per mm.
MM = 1e-3
#: N/m per mN/m.
MN_PER_M = 1e-3

#: Allowed range of each laboratory input: ``(unit, low, high, low open)``.  Far beyond any tube
#: experiment, and such that every result (k, k/γ or k/k_b, rpm, L/D, the force unit) is a finite number.
LIMITS = {
    "rpm": ("rpm", 0.0, 1e7, False),
    "liquid_density": ("g/cm³", 0.01, 30.0, False),
    "particle_density": ("g/cm³", 0.0, 30.0, False),
    "diameter": ("mm", 1e-6, 1e4, False),
    "volume": ("mm³", 1e-18, 1e12, False),
    "surface_tension": ("mN/m", 1e-3, 1e4, False),
    "stiffness": ("N/m", 1e-6, 1e12, False),
    "length": ("mm", 0.0, 1e6, True),
}
#: What an input is, where its name does not say it.
_WHAT = {"rpm": "rotation rate, ", "stiffness": "k_b, "}

#: Trap ratios where the models and the source paper apply: k/γ from 1e-3 (the weak traps of the
#: stability tests, docs/theory.md; below, the hard-sphere limit) to 1 (the paper's simulations go
#: to 0.8; at k/γ = 5 a Morse–Witten chain of 10 passes the model's limit early in a compression,
#: docs/reliability.md); k/k_b the same from below (the tests' weak traps are soft spheres too) and
#: twice that above, by the paper's mapping k_b = γ/2.  Outside it
#: :func:`trap_ratio` and :func:`rotation_rate` warn (:class:`TrapRatioWarning`).
RATIO_RANGE = {"mw": (1e-3, 1.0), "soft": (1e-3, 2.0)}
_SYMBOL = {"mw": "k/γ", "soft": "k/k_b"}
_MODEL = {"mw": "Morse–Witten", "soft": "soft-sphere"}

#: Typical values of the inputs of a spinning-tube experiment, ``(low, high)`` in the asked unit,
#: and the unit slips that put a value outside them: ``(factor to the asked unit, unit it looks
#: given in)``.  A ratio outside :data:`RATIO_RANGE` names an input outside its typical values
#: that one such factor brings back inside them.
SLIPS = {
    "surface_tension": (10.0, 1000.0, ((1e3, "N/m"), (1e-3, "µN/m"))),
    "diameter": (0.01, 100.0, ((1e-3, "µm"), (1e3, "m"))),
    "volume": (1e-6, 1e6, ((1e-9, "µm³"), (1e3, "cm³"), (1e9, "m³"))),
    "liquid_density": (0.5, 15.0, ((1e-3, "kg/m³"),)),
}


class TrapRatioWarning(UserWarning):
    """A trap ratio outside :data:`RATIO_RANGE`, where the models and the source paper apply."""


def _name(key, names):
    """How messages name the input ``key``: ``names[key]`` (the CLI passes its options), else ``key``."""
    return (names or {}).get(key, key)


def check_input(key, value, names=None):
    """The laboratory input ``key`` (a key of :data:`LIMITS`) as a float, or ``ValueError`` naming it
    (``names[key]`` if given) and its allowed range."""
    unit, low, high, low_open = LIMITS[key]
    return check_number(f"{_name(key, names)} ({_WHAT.get(key, '')}{unit})", value, low=low, high=high,
                        low_open=low_open)


def angular_frequency(rpm, names=None):
    """ω in rad/s of a rotation rate in revolutions per minute (0 to 1e7): ω = 2π rpm / 60."""
    return 2.0 * math.pi * check_input("rpm", rpm, names) / 60.0


def particle_size(diameter=None, volume=None, names=None):
    """``(D in m, V in m³)`` from a diameter in mm (1e-6 to 1e4) or a volume in mm³ (1e-18 to 1e12),
    exactly one of the two."""
    if (diameter is None) == (volume is None):
        raise ValueError(f"give exactly one of {_name('diameter', names)} (mm) and {_name('volume', names)} (mm³)")
    if diameter is not None:
        d = check_input("diameter", diameter, names) * MM
        return d, math.pi * d ** 3 / 6.0
    v = check_input("volume", volume, names) * MM ** 3
    return (6.0 * v / math.pi) ** (1.0 / 3.0), v


def density_difference(liquid_density, particle_density, names=None):
    """Δρ = ρ_l − ρ_p in kg/m³ from densities in g/cm³ (liquid 0.01 to 30, particle 0 to 30); refuses
    Δρ ≤ 0 (no trap: flung outwards)."""
    rho_l = check_input("liquid_density", liquid_density, names)
    rho_p = check_input("particle_density", particle_density, names)
    if rho_p >= rho_l:
        raise ValueError(f"{_name('particle_density', names)} ({rho_p:g} g/cm³) must be below "
                         f"{_name('liquid_density', names)} ({rho_l:g} g/cm³): a particle denser than the liquid "
                         "is flung outwards, there is no trap")
    return (rho_l - rho_p) * G_PER_CM3


def trap_constant(rpm, liquid_density, particle_density, diameter=None, volume=None, names=None):
    """Trap constant k = Δρ V ω² in N/m (rpm; g/cm³; diameter in mm or volume in mm³)."""
    delta = density_difference(liquid_density, particle_density, names)
    _, v = particle_size(diameter, volume, names)
    return delta * v * angular_frequency(rpm, names) ** 2


def _stiffness(model, surface_tension, stiffness, names=None):
    """The reduced force constant in N/m: γ (mw), or k_b (soft: given, or γ/2 from the surface tension)."""
    check_choice("model", model, ("mw", "soft"))
    gamma, k_b = _name("surface_tension", names), _name("stiffness", names)
    if model == "mw":
        if stiffness is not None:
            raise ValueError(f"{k_b} (k_b) is a soft-sphere input: Morse-Witten bubbles take {gamma}")
        if surface_tension is None:
            raise ValueError(f"{gamma} (mN/m) is needed for Morse-Witten bubbles (k/γ)")
        return check_input("surface_tension", surface_tension, names) * MN_PER_M
    if (surface_tension is None) == (stiffness is None):
        raise ValueError(f"soft spheres take exactly one of {k_b} (k_b in N/m) and {gamma} "
                         "(mN/m, mapped as k_b = γ/2)")
    if stiffness is not None:
        return check_input("stiffness", stiffness, names)
    return 0.5 * check_input("surface_tension", surface_tension, names) * MN_PER_M


def _rpm_for(ratio, unit, delta, v):
    """The rpm at which Δρ V ω² / unit is ``ratio``."""
    return math.sqrt(ratio * unit / (delta * v)) * 60.0 / (2.0 * math.pi)


def _ratio(model, rpm, inputs, names):
    """k/γ or k/k_b of the keyword arguments ``inputs`` of :func:`trap_ratio` at ``rpm``, checked, without a
    warning."""
    unit = _stiffness(model, inputs["surface_tension"], inputs["stiffness"], names)
    return trap_constant(rpm, inputs["liquid_density"], inputs["particle_density"], inputs["diameter"],
                         inputs["volume"], names) / unit


def _outside(model, ratio):
    """The start of a :class:`TrapRatioWarning` for a ``ratio`` outside :data:`RATIO_RANGE`, else None."""
    low, high = RATIO_RANGE[model]
    if low <= ratio <= high:
        return None
    beyond = (f"a trap this strong squeezes the chain beyond the {_MODEL[model]} model" if ratio > high else
              "a trap this weak is the hard-sphere limit")
    return (f"{_SYMBOL[model]} = {ratio:.3g} lies outside [{low:g}, {high:g}], the range of the source paper's "
            f"simulations and of this package's tests (ase_bubbles.lab.RATIO_RANGE): {beyond}")


def trap_ratio(model, rpm, liquid_density, particle_density, diameter=None, volume=None,
               surface_tension=None, stiffness=None, names=None):
    """The project's dimensionless trap ratio: k/γ (``model='mw'``) or k/k_b (``'soft'``).

    Parameters
    ----------
    model : {'mw', 'soft'}
    rpm : float
        Rotation rate of the tube (revolutions per minute, 0 to 1e7).
    liquid_density, particle_density : float
        Densities in g/cm³ of the liquid (0.01 to 30) and of the bubble or bead (0 to 30, the lighter).
    diameter, volume : float
        Particle diameter in mm (1e-6 to 1e4), or volume in mm³ (1e-18 to 1e12): exactly one.
    surface_tension : float
        γ in mN/m, 1e-3 to 1e4 (bubbles; for soft spheres it sets k_b = γ/2).
    stiffness : float
        Soft-sphere pair stiffness k_b in N/m, 1e-6 to 1e12 (instead of ``surface_tension``).
    names : dict, optional
        How messages name the inputs (default: these parameter names; the CLI passes its options).

    Inputs outside their range (:data:`LIMITS`) raise ``ValueError``.  A ratio outside
    :data:`RATIO_RANGE` (k/γ in [0.001, 1], k/k_b in [0.001, 2]) is returned with a
    :class:`TrapRatioWarning` that names the inputs that look given in another unit
    (:data:`SLIPS`: a surface tension in N/m, a diameter in µm or m, ...) and the rpm
    that give the range.
    """
    inputs = dict(liquid_density=liquid_density, particle_density=particle_density, diameter=diameter,
                  volume=volume, surface_tension=surface_tension, stiffness=stiffness)
    ratio = _ratio(model, rpm, inputs, names)
    warning = _outside(model, ratio)
    if warning is not None:
        hints = []
        for key, (low, high, slips) in SLIPS.items():
            value = inputs[key]
            if value is None or low <= value <= high:
                continue
            for factor, given_in in slips:
                if low <= value * factor <= high:
                    fixed = _ratio(model, rpm, {**inputs, key: value * factor}, names)
                    hints.append(f"{_name(key, names)} {value:g} looks given in {given_in}, not {LIMITS[key][0]} "
                                 f"({value * factor:g} {LIMITS[key][0]} gives {_SYMBOL[model]} = {fixed:.3g})")
        unit = _stiffness(model, surface_tension, stiffness, names)
        delta = density_difference(liquid_density, particle_density, names)
        v = particle_size(diameter, volume, names)[1]
        low, high = (_rpm_for(bound, unit, delta, v) for bound in RATIO_RANGE[model])
        warnings.warn("; ".join([warning, *(["a unit slip? " + "; ".join(hints)] if hints else []),
                                 f"for these inputs the range is {low:.3g} to {high:.3g} rpm "
                                 f"({_name('rpm', names)} {rpm:g} given)"]), TrapRatioWarning, stacklevel=2)
    return ratio


def rotation_rate(model, ratio, liquid_density, particle_density, diameter=None, volume=None,
                  surface_tension=None, stiffness=None, names=None):
    """The rpm that gives the trap ratio ``ratio`` (k/γ or k/k_b): the inverse of :func:`trap_ratio`.

    ω = sqrt(ratio × γ / (Δρ V)) (γ → k_b for soft spheres); same inputs, units and ``names``.
    ``ratio`` must lie in [0, the ratio at 1e7 rpm] (``ValueError`` otherwise); outside
    :data:`RATIO_RANGE` the rpm comes with a :class:`TrapRatioWarning`.
    """
    unit = _stiffness(model, surface_tension, stiffness, names)
    delta = density_difference(liquid_density, particle_density, names)
    _, v = particle_size(diameter, volume, names)
    most = delta * v * angular_frequency(LIMITS["rpm"][2]) ** 2 / unit
    ratio = check_number(f"{_name('ratio', names)} ({_SYMBOL[model]}; at most {LIMITS['rpm'][2]:g} rpm for these "
                         "inputs)", ratio, low=0.0, high=most)
    warning = _outside(model, ratio)
    if warning is not None:
        warnings.warn(warning, TrapRatioWarning, stacklevel=2)
    return _rpm_for(ratio, unit, delta, v)


def length_in_diameters(length, diameter=None, volume=None, names=None):
    """L/D of a cap separation ``length`` in mm (> 0, at most 1e6), D from the diameter (mm) or volume (mm³)."""
    d, _ = particle_size(diameter, volume, names)
    return check_input("length", length, names) * MM / d


def force_unit(model, diameter=None, volume=None, surface_tension=None, stiffness=None, names=None):
    """The project's force unit in newtons: γD (mw) or k_b·D (soft); multiply a reduced force by it.

    Energies: the unit in joules is this times D (m), ``force_unit(...) * particle_size(...)[0]``.
    """
    d, _ = particle_size(diameter, volume, names)
    return _stiffness(model, surface_tension, stiffness, names) * d
