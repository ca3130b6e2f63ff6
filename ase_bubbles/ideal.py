"""Ideal hard-sphere line structures (docs/structures.md: Naming a structure), built from their geometry.

Units: lengths in bubble diameters D.  Every builder returns the centres of N
spheres of diameter D at exact contact (touching distance 1) as an (N, 3) array
on the z axis (x = y = 0; the caller shifts), sorted by z (ties within a layer
in the builder's order), with the lower cap at z = 0: the lowest sphere is at
z = 1/2 and the structure just touches an upper cap at :func:`ideal_length`.

``compression`` (default 1) scales every coordinate about the origin, i.e. it
builds the same packing of spheres of diameter ``compression`` D: touching
pairs then overlap by (1 − compression) D and the end spheres overlap the caps
at z = 0 and z = compression · L by (1 − compression) D / 2.  It is the cheap
stand-in for a relaxed soft configuration (1–3 % is typical).

``as_atoms=True`` returns an :class:`ase.Atoms` in the project's conventions
instead (:func:`ase_bubbles.chain.make_chain`): cell diag(w, w, L) with the
cap separation L in ``cell[2, 2]``, the axis at the centre of the xy face
(positions shifted by (w/2, w/2)), and ``info['structure']``.

Structures (docs/structures.md: Naming a structure; source paper Table 1 and Appendix 1)
----------------------------------------------------------------------------------------
=================  ===========================================================
straight (1-1-0)   z_i = 1/2 + i on the axis.
buckled            zig-zag x_i = (−1)^i A sin(π(i + ½)/N) (the buckling mode,
                   docs/theory.md: Soft spheres), consecutive spheres touching.
doublet            straight chain with one planar rhombus of 4 spheres
                   i..i+3 (two equilateral triangles; i, i+3 on the axis).
zipper (2-1-1)     x = ±√3/4, spacing 1/2: i touches i±1 and i±2; optionally
                   with the end spheres on the axis (the paper's simulations)
                   and a twist τ per sphere (twisted zipper).
2-2-0 (A, B)       dimers at radius 1/2 rotated 90°, layer gap 1/√2; A: one
                   extra sphere on the axis at each end, B: all in dimers.
3-2-1              Boerdijk–Coxeter helix, radius 3√3/10, rise 1/√10, twist
                   arccos(−2/3): i touches i±1, i±2, i±3; three choices of
                   end spheres (uniform, one or two on each end edge).
4-2-2              dimers at radius √(3/8) rotated 90°, layer gap 1/2: layers
                   ±1 (both spheres) and ±2 (the one above) touch.
3-3-0              triangles of side 1 (radius 1/√3) rotated 60°, layer gap
                   √(2/3).
=================  ===========================================================
"""

import math
from functools import partial

import numpy as np

from .kernels.neighbours import candidate_pairs
from .validation import check_choice, check_int, check_number

SQRT3 = math.sqrt(3.0)
#: Boerdijk–Coxeter helix (D): centre radius, rise per sphere, twist per sphere (rad).
BC_RADIUS = 3.0 * SQRT3 / 10.0
BC_RISE = 1.0 / math.sqrt(10.0)
BC_TWIST = math.acos(-2.0 / 3.0)
#: Default twist per sphere (rad) of :func:`twisted_zipper`.
DEFAULT_TWIST = 0.25
#: Default zig-zag amplitude (D) of :func:`buckled_chain`.
DEFAULT_AMPLITUDE = 0.2
#: Pair distance (D) below which a built packing is rejected as overlapping.
_HARD_TOL = 1e-9


def ideal_length(positions, compression=1.0):
    """Cap separation L (D) at which a built structure touches both caps: max z + compression/2."""
    return float(np.max(np.asarray(positions)[:, 2]) + 0.5 * compression)


def _finish(pos, name, compression, as_atoms):
    """Check the packing is hard (no overlap, inside the caps), scale, convert."""
    pos = np.asarray(pos, dtype=float)
    compression = check_number("compression (contact distance in D)", compression, low=0.0, low_open=True)
    i, j, _, dist = candidate_pairs(pos, 1.0 - _HARD_TOL)
    if len(dist):
        k = np.argmin(dist)
        raise ValueError(f"{name}: spheres {i[k]} and {j[k]} would overlap (distance {dist[k]:.4f} D); "
                         "reduce the amplitude or twist")
    pos = pos[np.argsort(pos[:, 2], kind="stable")] * compression
    if not as_atoms:
        return pos
    from ase import Atoms

    from .chain import DEFAULT_WIDTH

    length = ideal_length(pos, compression)
    atoms = Atoms(["X"] * len(pos), positions=pos + [0.5 * DEFAULT_WIDTH, 0.5 * DEFAULT_WIDTH, 0.0],
                  cell=np.diag([DEFAULT_WIDTH, DEFAULT_WIDTH, length]), pbc=False)
    atoms.info["structure"] = name
    atoms.info["compression"] = compression
    return atoms


def _ring(radius, angles, z):
    """Spheres at ``radius`` (D) and ``angles`` (rad) around the axis, at heights ``z`` (D)."""
    angles = np.asarray(angles, dtype=float)
    return np.column_stack([radius * np.cos(angles), radius * np.sin(angles), np.broadcast_to(z, angles.shape)])


def _layers(n, per_layer, radius, gap, rotation, z0=0.5):
    """``n`` spheres in layers of ``per_layer`` at ``radius`` (D), layer gap ``gap`` (D),
    each layer rotated by ``rotation`` (rad); the last layer may be incomplete."""
    k = np.arange(n) // per_layer
    p = np.arange(n) % per_layer
    return _ring(radius, k * rotation + p * 2.0 * np.pi / per_layer, z0 + k * gap)


def straight_chain(N, compression=1.0, as_atoms=False):
    """Straight chain (1-1-0): N touching spheres on the axis, z_i = 1/2 + i (D); L = N."""
    N = check_int("N (number of bubbles)", N, low=1)
    return _finish(_ring(0.0, np.zeros(N), 0.5 + np.arange(N)), "straight", compression, as_atoms)


def buckled_chain(N, amplitude=DEFAULT_AMPLITUDE, compression=1.0, as_atoms=False):
    """Buckled chain: planar zig-zag under a half-sine envelope, consecutive spheres touching.

    x_i = (−1)^i A sin(π(i + ½)/N), y_i = 0, z_{i+1} − z_i = √(1 − (x_{i+1} − x_i)²),
    the buckling mode of the straight chain (docs/theory.md: Soft spheres).  Only i, i±1 touch
    if A < √3/4 (at A = √3/4 the middle spheres i, i+2 touch: a doublet).

    Parameters
    ----------
    N : int
        Number of spheres (≥ 1).
    amplitude : float
        Envelope amplitude A in D, 0 ≤ A < 1/2.
    compression, as_atoms :
        See the module notes.
    """
    N = check_int("N (number of bubbles)", N, low=1)
    a = check_number("amplitude (D)", amplitude, low=0.0, high=0.5, high_open=True)
    i = np.arange(N)
    x = (-1.0) ** i * a * np.sin(np.pi * (i + 0.5) / N)
    z = 0.5 + np.concatenate([[0.0], np.cumsum(np.sqrt(1.0 - np.diff(x) ** 2))])
    return _finish(np.column_stack([x, np.zeros(N), z]), "buckled", compression, as_atoms)


def doublet(N, first=None, compression=1.0, as_atoms=False):
    """Doublet: straight chain with one planar rhombus of four touching spheres.

    Spheres ``first`` .. ``first + 3`` form two equilateral triangles sharing
    the edge (first+1, first+2), which is transverse (x = ±1/2): contacts i±1
    plus (first, first+2) and (first+1, first+3).  L = 1 + √3 + (N − 4) (D).

    Parameters
    ----------
    N : int
        Number of spheres (≥ 4).
    first : int, optional
        Index of the lowest rhombus sphere, 0 ≤ first ≤ N − 4 (default: centred, (N − 4)//2).
    """
    N = check_int("N (number of bubbles)", N, low=4)
    first = (N - 4) // 2 if first is None else check_int("first (rhombus start)", first, low=0)
    if first > N - 4:
        raise ValueError(f"first (rhombus start) must be <= N - 4 = {N - 4}, got {first}")
    z = 0.5 + np.arange(N, dtype=float)
    z[first + 1:] += SQRT3 - 3.0
    z[first + 1] = z[first + 2] = z[first] + 0.5 * SQRT3
    pos = np.column_stack([np.zeros(N), np.zeros(N), z])
    pos[first + 1, 0], pos[first + 2, 0] = 0.5, -0.5
    return _finish(pos, "doublet", compression, as_atoms)


def zipper_geometry(twist=0.0):
    """Radius r and spacing s (D) of a (twisted) zig-zag with i±1 and i±2 touching.

    Sphere j at angle j(π + τ): |i − (i±1)|² = 4r²cos²(τ/2) + s² = 1 and
    |i − (i±2)|² = 4r²sin²τ + 4s² = 1, so 4r² = 3/(4cos²(τ/2) − sin²τ).
    τ = 0 gives the planar zipper r = √3/4, s = 1/2.
    """
    tau = check_number("twist (rad per sphere)", twist, low=-np.pi / 2, high=np.pi / 2)
    u = 3.0 / (4.0 * math.cos(tau / 2) ** 2 - math.sin(tau) ** 2)
    s2 = 1.0 - u * math.cos(tau / 2) ** 2
    if s2 <= 0.0:
        raise ValueError(f"twist {tau:g} rad per sphere admits no touching zig-zag")
    return 0.5 * math.sqrt(u), math.sqrt(s2)


def zipper(N, twist=0.0, end_corrected=True, compression=1.0, as_atoms=False):
    """Zipper (2-1-1): uniform zig-zag in which i touches i±1 and i±2.

    Planar for ``twist = 0``: x = ±√3/4, spacing 1/2 (D).  A twist τ rotates
    the zig-zag direction by τ per sphere (radius and spacing from
    :func:`zipper_geometry`).  With ``end_corrected`` the two end spheres sit
    on the axis, touching only their zipped neighbour (the closed zipper of the
    paper's simulations, L = (√13 − 1 + N)/2 at τ = 0); otherwise all N spheres
    are in the zig-zag (the "full zipper", L = (1 + N)/2).

    Parameters
    ----------
    N : int
        Number of spheres (≥ 3 with ``end_corrected``, else ≥ 1).
    twist : float
        Twist τ per sphere in rad, |τ| ≤ π/2 (0: planar).
    end_corrected : bool
        Put the end spheres on the axis.
    """
    N = check_int("N (number of bubbles)", N, low=3 if end_corrected else 1)
    r, s = zipper_geometry(twist)
    m = N - 2 if end_corrected else N
    j = np.arange(m)
    z0 = 0.5 + (math.sqrt(1.0 - r * r) if end_corrected else 0.0)
    pos = _ring(r, j * (np.pi + twist), z0 + j * s)
    if end_corrected:
        pos = np.vstack([[0.0, 0.0, 0.5], pos, [0.0, 0.0, pos[-1, 2] + math.sqrt(1.0 - r * r)]])
    return _finish(pos, "twisted zipper" if twist else "zipper", compression, as_atoms)


def twisted_zipper(N, twist=DEFAULT_TWIST, end_corrected=True, compression=1.0, as_atoms=False):
    """Twisted zipper (2-1-1): :func:`zipper` with a twist τ per sphere (rad, default 0.25)."""
    return zipper(N, twist=twist, end_corrected=end_corrected, compression=compression, as_atoms=as_atoms)


def tetrahedral_220(N, variant="B", compression=1.0, as_atoms=False):
    """Tetrahedral structure 2-2-0: dimers at radius 1/2 rotated 90°, layer gap 1/√2 (D).

    A dimer touches its partner and both spheres of the layers above and below
    (5 contacts).  ``variant='B'``: all N spheres in N/2 dimers, the end dimers
    on the caps, L = 1 − 1/√2 + N/(2√2).  ``variant='A'``: one sphere on the
    axis at each end, a height √3/2 from the end dimer and touching both its
    spheres, L = 1 + √3 − √2 + N/(2√2).

    Parameters
    ----------
    N : int
        Number of spheres, even (≥ 2 for B, ≥ 4 for A).
    variant : {'A', 'B'}
    """
    check_choice("variant", variant, ("A", "B"))
    N = check_int("N (number of bubbles)", N, low=2 if variant == "B" else 4)
    if N % 2:
        raise ValueError(f"2-2-0 needs an even number of spheres, got N = {N}")
    if variant == "B":
        pos = _layers(N, 2, 0.5, 1.0 / math.sqrt(2.0), np.pi / 2)
    else:
        core = _layers(N - 2, 2, 0.5, 1.0 / math.sqrt(2.0), np.pi / 2, z0=0.5 + 0.5 * SQRT3)
        pos = np.vstack([[0.0, 0.0, 0.5], core, [0.0, 0.0, core[-1, 2] + 0.5 * SQRT3]])
    return _finish(pos, f"2-2-0-{variant}", compression, as_atoms)


def _edge_ends(c0, c1, down, count):
    """``count`` (1 or 2) spheres touching both c0 and c1 (and each other), as low (or high) as possible.

    The spheres touching c0 and c1 lie on a circle of radius √3/2 about their
    midpoint, perpendicular to c1 − c0.  One sphere goes to the circle's lowest
    point; two touching spheres go symmetrically about it (half angle
    arcsin(1/√3)), which puts them at the same height.
    """
    mid, u = 0.5 * (c0 + c1), c1 - c0
    vertical = np.array([0.0, 0.0, -1.0 if down else 1.0])
    e1 = vertical - np.dot(vertical, u) * u
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    half = 0.0 if count == 1 else math.asin(1.0 / SQRT3)
    return [mid + 0.5 * SQRT3 * (math.cos(half) * e1 + sign * math.sin(half) * e2)
            for sign in ((1.0,) if count == 1 else (1.0, -1.0))]


def boerdijk_coxeter(N, ends="helix", compression=1.0, as_atoms=False):
    """Three-spiral 3-2-1: the Boerdijk–Coxeter helix, i touching i±1, i±2, i±3.

    Helix sphere j at radius 3√3/10, height j/√10, angle j·arccos(−2/3) (D,
    rad; right-handed).  The end spheres (the paper leaves them open):

    ``'helix'``
        all N on the helix, one sphere on each cap (Table A1,
        L = 1 + (N − 1)/√10).
    ``'edge'``
        one sphere at each end, touching the two end spheres of an (N − 2)-
        sphere helix, as low (high) as it goes: L = 1 + (N − 4 + 3√3)/√10.
        This is the end seen in soft-sphere sweeps after 2-2-0-A.
    ``'pair'``
        two touching spheres at each end, both on the cap, each touching the
        two end spheres of an (N − 4)-sphere helix (a regular tetrahedron with
        an edge on the cap): L = 1 + (N − 6 + 3√2)/√10.  The end seen after
        2-2-0-B, labelled '3-2-1-B' (two bubbles on each cap, as 2-2-0-B).
        One of a family (the pair may turn about the helix edge): the one with
        both spheres on the cap, as low as possible.

    Parameters
    ----------
    N : int
        Number of spheres (≥ 1 for 'helix', ≥ 4 for 'edge', ≥ 6 for 'pair').
    ends : {'helix', 'edge', 'pair'}
    """
    check_choice("ends", ends, ("helix", "edge", "pair"))
    extra = {"helix": 0, "edge": 1, "pair": 2}[ends]
    N = check_int("N (number of bubbles)", N, low=2 * extra + 2 if extra else 1)
    j = np.arange(N - 2 * extra)
    core = _ring(BC_RADIUS, j * BC_TWIST, j * BC_RISE)
    if extra:
        core = np.vstack(_edge_ends(core[0], core[1], True, extra) + [core]
                         + _edge_ends(core[-1], core[-2], False, extra))
    core[:, 2] += 0.5 - core[:, 2].min()
    return _finish(core, "3-2-1-B" if ends == "pair" else "3-2-1", compression, as_atoms)


def four_pillar_422(N, compression=1.0, as_atoms=False):
    """Four-pillar 4-2-2: dimers at radius √(3/8) rotated 90°, layer gap 1/2 (D).

    Each sphere touches both spheres of layers ±1 and the sphere right above
    and below it in layers ±2 (6 contacts); dimer partners are √(3/2) apart.
    Odd N ends in a single sphere.  L = 1 + floor((N − 1)/2)/2.
    """
    N = check_int("N (number of bubbles)", N, low=1)
    return _finish(_layers(N, 2, math.sqrt(3.0 / 8.0), 0.5, np.pi / 2), "4-2-2", compression, as_atoms)


def triangular_330(N, compression=1.0, as_atoms=False):
    """Layered triangular 3-3-0: triangles of side 1 rotated 60°, layer gap √(2/3) (D).

    Each sphere touches the two others of its triangle and two in each
    neighbouring layer (6 contacts).  N must be a multiple of 3;
    L = 1 + √(2/3)(N/3 − 1).
    """
    N = check_int("N (number of bubbles)", N, low=3)
    if N % 3:
        raise ValueError(f"3-3-0 needs N divisible by 3, got N = {N}")
    return _finish(_layers(N, 3, 1.0 / SQRT3, math.sqrt(2.0 / 3.0), np.pi / 3), "3-3-0", compression, as_atoms)


#: Builders of the N → ∞ structures (a segment of N spheres, no end correction), by notation.
UNIFORM = {
    "1-1-0": straight_chain,
    "2-1-1": partial(zipper, end_corrected=False),
    "2-2-0": partial(tetrahedral_220, variant="B"),
    "3-2-1": partial(boerdijk_coxeter, ends="helix"),
    "3-3-0": triangular_330,
    "4-2-2": four_pillar_422,
}

#: Builders by classifier label (:mod:`ase_bubbles.structures`), defaults as above.
BUILDERS = {
    "straight": straight_chain,
    "buckled": buckled_chain,
    "doublet": doublet,
    "zipper": zipper,
    "twisted zipper": twisted_zipper,
    "2-2-0-A": partial(tetrahedral_220, variant="A"),
    "2-2-0-B": partial(tetrahedral_220, variant="B"),
    "3-2-1": partial(boerdijk_coxeter, ends="helix"),
    "3-2-1-B": partial(boerdijk_coxeter, ends="pair"),
    "4-2-2": four_pillar_422,
    "3-3-0": triangular_330,
}


def stack(*segments, as_atoms=False):
    """One column of ideal segments stacked along z, each resting on the one below.

    Each segment (an (n, 3) array of a builder, lowest sphere at z = 1/2) is
    lifted, as a whole, to the lowest height at which it overlaps no sphere
    below and starts no lower than the highest of them: the closest pair
    across the interface then touches (distance 1 D) unless the segments are
    transversely apart.
    A sphere a below and b above with transverse distance ρ < 1 need
    z_b − z_a ≥ √(1 − ρ²), so the lift is the largest such bound.  The column
    is returned sorted by z with the lower cap at z = 0; the caller knows the
    interfaces from the segment sizes.

    Parameters
    ----------
    *segments : (n, 3) arrays
        Sphere centres in D (x, y from the axis), lowest segment first.
    as_atoms : bool
        Return an :class:`ase.Atoms` as the builders do (L: the upper cap
        touching the highest sphere).
    """
    if not segments:
        raise ValueError("stack needs at least one segment")
    column = np.asarray(segments[0], dtype=float)
    for seg in segments[1:]:
        seg = np.asarray(seg, dtype=float)
        rho2 = np.sum((column[:, None, :2] - seg[None, :, :2]) ** 2, axis=-1)
        rise = column[:, None, 2] + np.sqrt(np.clip(1.0 - rho2, 0.0, None)) - seg[None, :, 2]
        lift = np.max(np.where(rho2 < 1.0, rise, -np.inf), initial=column[:, 2].max() - seg[:, 2].min())
        column = np.vstack([column, seg + [0.0, 0.0, lift]])
    return _finish(column, "stack", 1.0, as_atoms)


def uniform(notation, N, compression=1.0, as_atoms=False):
    """N spheres of the infinite structure ``notation`` ('1-1-0', '2-1-1', ...), no end effects."""
    check_choice("notation", notation, tuple(UNIFORM))
    return UNIFORM[notation](N, compression=compression, as_atoms=as_atoms)


def build(label, N, **kwargs):
    """Ideal structure by classifier label ('straight', ..., '3-3-0'); kwargs go to its builder."""
    check_choice("label", label, tuple(BUILDERS))
    return BUILDERS[label](N, **kwargs)
