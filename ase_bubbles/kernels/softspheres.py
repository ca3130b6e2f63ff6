"""Soft-sphere ("bubble model") energy and forces between two flat caps.

Durian's bubble model as used by the source paper (§3.1) and docs/theory.md: Soft spheres:

    E = Σ_pairs V(δ_ij; k_b) + Σ_i V(δ_iw; k_w),
    δ_ij = (d_i + d_j)/2 − |Y_i − Y_j|  (only if > 0),
    δ_iw = d_i/2 − z_i  or  z_i + d_i/2 − L,

with V(δ; k) = k δ²/2 (``law='hooke'``) or V(δ; k) = (2/5) k δ^{5/2}
(``law='hertz'``, force k δ^{3/2}).  The radial trap is not part of this kernel
(see :mod:`ase_bubbles.trap`).

Other walls, each its own term with the wall stiffness k_w: any planes
[point P, inward unit normal n] (slanted caps, :func:`plane_overlaps`),
overlap δ = d/2 − (Y − P)·n, and a cylinder of diameter D_c coaxial with z
(:func:`cylinder_overlaps`), overlap δ = r_perp + d/2 − D_c/2.

Units: lengths in D, stiffnesses in units of the reference k_b (so forces in
k_b·D, energies in k_b·D² for the Hookean law).
"""

from functools import lru_cache

import numpy as np

from ..validation import check_no_coincident
from .jacobian import block_matrix
from .neighbours import candidate_pairs, scatter_pair_forces

LAWS = ("hooke", "hertz")

#: Up to this many spheres the pair terms are evaluated as dense (N, N) arrays.
DENSE_MAX = 48


def overlap_energy_force(delta, k, law):
    """Energy V(δ) and repulsive force magnitude dV/dδ of overlaps δ ≥ 0 (δ in D)."""
    if law == "hooke":
        return 0.5 * k * delta**2, k * delta
    root = np.sqrt(delta)
    return 0.4 * k * delta**2 * root, k * delta * root


def overlap_curvature(delta, k, law):
    """Stiffness d²V/dδ² of overlaps δ > 0: k (Hooke) or (3/2) k δ^{1/2} (Hertz), force per D."""
    return k * (np.ones_like(delta) if law == "hooke" else 1.5 * np.sqrt(delta))


def plane_overlaps(positions, radii, planes, k_w=1.0, law="hooke"):
    """Overlap term of spheres with planes: δ_iw = r_i − (Y_i − P_w)·n_w (only if > 0).

    Parameters
    ----------
    positions : (N, 3) array
        Centres in D.
    radii : (N,) array
        Sphere radii in D.
    planes : (W, 2, 3) array
        [point, inward unit normal] per plane, lengths in D.
    k_w : float
        Wall stiffness (k_b units).
    law : {'hooke', 'hertz'}

    Returns
    -------
    energy : float
    forces : (N, 3) array
        V′(δ) n on each sphere (k_b·D).
    loads : (W,) array
        Normal force each plane carries (k_b·D).
    contacts : (N,) int array
        Planes touched by each sphere.
    """
    normals = planes[:, 1]
    h = normals @ positions.T - np.einsum("wk,wk->w", planes[:, 0], normals)[:, None]   # (W, N)
    delta = np.maximum(radii - h, 0.0)
    energy, force = overlap_energy_force(delta, k_w, law)
    return float(energy.sum()), force.T @ normals, force.sum(axis=1), (delta > 0).sum(axis=0)


def _radial(positions, axis):
    """Distances r_perp from an axis parallel to z through ``axis`` (x, y), and unit radial
    vectors (N, 2) (zero on the axis, where the direction is undefined)."""
    rv = positions[:, :2] - axis
    r = np.sqrt(np.einsum("ij,ij->i", rv, rv))
    return r, rv / np.where(r > 0, r, 1.0)[:, None]


def cylinder_overlaps(positions, radii, axis, diameter, k_w=1.0, law="hooke"):
    """Overlap term of spheres with a cylinder wall coaxial with z: δ_i = r_perp,i + r_i − D_c/2.

    ``axis`` (x, y) and ``diameter`` D_c in D; forces −V′(δ) r̂ point to the axis.
    Returns ``(energy, forces (N, 3), load, contacts (N,))``, the load being the
    summed normal force on the wall (k_b·D).
    """
    r, rhat = _radial(positions, axis)
    delta = np.maximum(r + radii - 0.5 * diameter, 0.0)
    energy, force = overlap_energy_force(delta, k_w, law)
    forces = np.zeros_like(positions)
    forces[:, :2] = -force[:, None] * rhat
    return float(energy.sum()), forces, float(force.sum()), (delta > 0).astype(int)


def cylinder_hessian(positions, radii, axis, diameter, k_w=1.0, law="hooke"):
    """Per-sphere (N, 3, 3) Hessian blocks of the cylinder term, force per D.

    With ∇δ = r̂ and ∇²δ = (1_xy − r̂r̂ᵀ)/r_perp: V″ r̂r̂ᵀ + V′ (1_xy − r̂r̂ᵀ)/r_perp.
    """
    r, rhat = _radial(positions, axis)
    delta = r + radii - 0.5 * diameter
    on = delta > 0
    blocks = np.zeros((len(positions), 3, 3))
    _, force = overlap_energy_force(delta[on], k_w, law)
    u = rhat[on]
    uu = u[:, :, None] * u[:, None, :]
    blocks[on, :2, :2] = (overlap_curvature(delta[on], k_w, law)[:, None, None] * uu
                          + (force / np.maximum(r[on], 1e-300))[:, None, None] * (np.eye(2) - uu))
    return blocks


def soft_sphere_forces(positions, diameters, length, k_b=1.0, k_w=1.0, law="hooke", planes=None, details=True):
    """Energy, forces, cap forces and contact numbers of soft spheres between caps.

    Parameters
    ----------
    positions : (N, 3) array
        Centres in D; caps are the planes z = 0 and z = ``length``.
    diameters : (N,) array
        Sphere diameters in D.
    length : float
        Cap separation L in D.
    k_b, k_w : float
        Pair and wall stiffness, in units of the reference k_b.
    law : {'hooke', 'hertz'}
        Overlap law.
    planes : (W, 2, 3) array, optional
        Walls [point, inward unit normal] in D replacing the flat caps (e.g.
        slanted or absent caps, :func:`ase_bubbles.walls.cap_planes`);
        ``length`` is then unused.  Default: the caps z = 0 and z = L.
    details : bool
        False: return ``(energy, forces)`` only, skipping the bookkeeping
        (cap forces, contacts, pairs) that a force probe does not need.

    Returns
    -------
    energy : float
        Overlap energy in k_b·D² (Hooke).
    forces : (N, 3) array
        Force on each centre in k_b·D.
    cap_forces : (2,) array (or (W,) with ``planes``)
        Force carried by the caps at z = 0 and z = L, compressive positive.
    contacts : (N,) int array
        Contacts per sphere, caps included.
    pairs : (P, 2) int array
        Overlapping pairs (i < j).
    """
    n = len(positions)
    radii = 0.5 * diameters
    pair_terms = _dense_pairs if n <= DENSE_MAX else _sparse_pairs
    forces, e_pair, contacts, pairs = pair_terms(positions, radii, k_b, law, details)

    if planes is not None:
        e_w, f_w, loads, c_w = plane_overlaps(positions, radii, planes, k_w, law)
        if not details:
            return e_pair + e_w, forces + f_w
        return e_pair + e_w, forces + f_w, loads, contacts + c_w, pairs
    z = positions[:, 2]
    d_caps = np.empty((2, n))  # bottom, top; filled in place: np.stack costs more than the arithmetic
    np.subtract(radii, z, out=d_caps[0])
    np.add(z, radii - length, out=d_caps[1])
    np.maximum(d_caps, 0.0, out=d_caps)
    e_caps, f_caps = overlap_energy_force(d_caps, k_w, law)
    forces[:, 2] += f_caps[0] - f_caps[1]
    if not details:
        return e_pair + e_caps.sum(), forces
    contacts = contacts + (d_caps > 0).sum(axis=0)
    return e_pair + e_caps.sum(), forces, f_caps.sum(axis=1), contacts, pairs


def _sparse_pairs(positions, radii, k_b, law, details=True):
    """Pair forces, energy, contact numbers and pair list (the last two None without
    ``details``) from a neighbour search."""
    n = len(positions)
    i, j, vec, dist = candidate_pairs(positions, 2.0 * radii.max())
    check_no_coincident(i, j, dist)
    delta = radii[i] + radii[j] - dist
    touching = np.flatnonzero(delta > 0.0)
    i, j, vec, dist, delta = i[touching], j[touching], vec[touching], dist[touching], delta[touching]
    e_pair, f_pair = overlap_energy_force(delta, k_b, law)
    forces = scatter_pair_forces(n, i, j, (f_pair / dist)[:, None] * vec)
    if not details:
        return forces, e_pair.sum(), None, None
    contacts = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
    return forces, e_pair.sum(), contacts, np.column_stack([i, j])


def _dense_pairs(positions, radii, k_b, law, details=True):
    """The same as :func:`_sparse_pairs` with (N, N) arrays: fewer, larger numpy calls for short chains.

    The diagonal gets distance 1 and contact distance 0, so it never overlaps: no masking needed.
    """
    n = len(positions)
    diff = positions[:, None, :] - positions[None, :, :]
    dist = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff) + _identity(n))
    if dist.min() < 1e-9:
        off = dist + _identity(n)
        i, j = np.unravel_index(np.argmin(off), off.shape)
        check_no_coincident(np.array([min(i, j)]), np.array([max(i, j)]), np.array([off[i, j]]))
    reach = radii[:, None] + radii
    reach.flat[:: n + 1] = 0.0
    delta = np.maximum(reach - dist, 0.0)
    e_pair, f_pair = overlap_energy_force(delta, k_b, law)
    forces = np.einsum("ij,ijk->ik", f_pair / dist, diff)
    if not details:
        return forces, 0.5 * e_pair.sum(), None, None
    touching = delta > 0.0
    return forces, 0.5 * e_pair.sum(), touching.sum(axis=1), np.argwhere(np.triu(touching))


@lru_cache(maxsize=16)
def _identity(n):
    eye = np.eye(n)
    eye.flags.writeable = False
    return eye


def soft_sphere_hessian(positions, diameters, length, k_b=1.0, k_w=1.0, law="hooke", planes=None, sparse=False):
    """Hessian (3N, 3N) of the soft-sphere energy, in k_b (force per D): dense, or CSR with ``sparse``.

    For a pair at distance d with overlap δ and V(δ): the block in the relative
    coordinate is V″ n nᵀ + (V′/d)(1 − n nᵀ) with V′ = dV/dd = −f(δ); caps add
    V″ to zz (a plane with normal n: V″ n nᵀ; ``planes`` as in
    :func:`soft_sphere_forces`).  Lengths in D, stiffness in units of the reference k_b.
    The sparse matrix has one 3×3 block per touching pair and per sphere (O(N) memory).
    """
    n = len(positions)
    radii = 0.5 * diameters
    if n <= DENSE_MAX and not sparse:
        return _dense_hessian(positions, radii, length, k_b, k_w, law, planes)
    i, j, vec, dist = candidate_pairs(positions, 2.0 * radii.max())
    delta = radii[i] + radii[j] - dist
    keep = np.flatnonzero(delta > 0.0)
    i, j, vec, dist, delta = i[keep], j[keep], vec[keep], dist[keep], delta[keep]
    _, force = overlap_energy_force(delta, k_b, law)
    curvature = overlap_curvature(delta, k_b, law)
    unit = vec / dist[:, None]
    nn = unit[:, :, None] * unit[:, None, :]
    blocks = curvature[:, None, None] * nn - (force / dist)[:, None, None] * (np.eye(3) - nn)
    # (a, a), (b, b) get +block, (a, b), (b, a) get −block
    first, second = np.concatenate([i, j, i, j]), np.concatenate([i, j, j, i])
    values = np.concatenate([blocks, blocks, -blocks, -blocks])
    for d_w, direction in _wall_overlaps(positions, radii, length, planes):
        on = np.flatnonzero(d_w > 0)
        first, second = np.concatenate([first, on]), np.concatenate([second, on])
        values = np.concatenate([values, overlap_curvature(d_w[on], k_w, law)[:, None, None] * direction])
    return block_matrix(first, second, values, n, sparse)


def _wall_overlaps(positions, radii, length, planes=None):
    """Per wall: ``(overlap of each sphere with it (N,), n nᵀ (3, 3))`` in D — the planes given as
    ``(point, unit normal)``, or the flat caps z = 0 and z = ``length``; what the Hessians add."""
    if planes is not None:
        return [(radii - (positions - point) @ normal, np.outer(normal, normal)) for point, normal in planes]
    z, zz = positions[:, 2], np.diag([0.0, 0.0, 1.0])
    return [(radii - z, zz), (z + radii - length, zz)]


def _dense_hessian(positions, radii, length, k_b, k_w, law, planes=None):
    """:func:`soft_sphere_hessian` of a short chain, dense, from (N, N) arrays (as :func:`_dense_pairs`):
    the pair blocks of all pairs at once, zero where spheres do not overlap; force per D."""
    n = len(positions)
    diff = positions[None, :, :] - positions[:, None, :]  # [a, b] = x_b − x_a, the pair vector
    dist = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff) + _identity(n))
    reach = radii[:, None] + radii
    reach.flat[:: n + 1] = 0.0
    delta = reach - dist
    on = delta > 0.0
    overlap = np.where(on, delta, 0.0)
    _, force = overlap_energy_force(overlap, k_b, law)
    curvature = np.where(on, overlap_curvature(overlap, k_b, law), 0.0)
    unit = diff / dist[:, :, None]
    nn = unit[:, :, :, None] * unit[:, :, None, :]
    blocks = curvature[:, :, None, None] * nn - (force / dist)[:, :, None, None] * (np.eye(3) - nn)  # (N, N, 3, 3)
    hess = -blocks
    diagonal = blocks.sum(axis=1)
    for d_w, direction in _wall_overlaps(positions, radii, length, planes):
        on_w = d_w > 0
        if on_w.any():
            diagonal[on_w] += overlap_curvature(d_w[on_w], k_w, law)[:, None, None] * direction
    idx = np.arange(n)
    hess[idx, idx] = diagonal
    return hess.transpose(0, 2, 1, 3).reshape(3 * n, 3 * n)


def overlap_gradients(positions, diameters, length, reach, k_b=1.0, k_w=1.0, planes=None, cylinder=None):
    """Every contact within ``reach`` of touching: its overlap δ, gradient ∇δ and stiffness (Hooke's law).

    The contacts of :func:`soft_sphere_forces` (pairs, the caps z = 0 and z = ``length`` or the
    ``planes``, and a ``cylinder`` (axis (2,), D_c)) whose overlap exceeds −``reach`` — the ones
    touching and the ones a displacement of ``reach`` could close (|∇δ·p| ≤ √2 |p|).  With
    V = k δ²/2 their energy along any displacement p is Σ k max(0, δ + ∇δ·p)²/2 to first order
    in δ: the piecewise quadratic model of :class:`ase_bubbles.protocol.optimize.TrustRegion`.

    Parameters
    ----------
    positions : (N, 3) array
        Centres in D.
    diameters : (N,) array
        Diameters in D.
    length : float
        Cap separation L in D (unused with ``planes``).
    reach : float
        Largest gap (D) of a contact included.
    k_b, k_w : float
        Pair and wall stiffness (k_b units: force per D).
    planes : (W, 2, 3) array, optional
        [point, inward unit normal] (D) replacing the flat caps.
    cylinder : tuple, optional
        ``(axis (2,), D_c)`` in D.

    Returns
    -------
    rows : (M, N, 3) array
        ∇δ of each contact (dimensionless).
    overlaps : (M,) array
        δ (D; negative: a gap).
    stiffness : (M,) array
        k of each contact (force per D).
    """
    n = len(positions)
    radii = 0.5 * diameters
    i, j, vec, dist = candidate_pairs(positions, 2.0 * radii.max() + reach)
    delta = radii[i] + radii[j] - dist
    keep = np.flatnonzero(delta > -reach)
    i, j, vec, dist, delta = i[keep], j[keep], vec[keep], dist[keep], delta[keep]
    rows = np.zeros((len(i), n, 3))
    unit = vec / dist[:, None]  # δ = r_i + r_j − |x_j − x_i|: ∇_j δ = −u, ∇_i δ = u
    rows[np.arange(len(i)), i] = unit
    rows[np.arange(len(i)), j] = -unit
    parts, overlaps, stiffness = [rows], [delta], [np.full(len(i), float(k_b))]
    walls = [(radii - (positions - point) @ normal, normal) for point, normal in planes] if planes is not None \
        else [(radii - positions[:, 2], np.array([0.0, 0.0, 1.0])),
              (positions[:, 2] + radii - length, np.array([0.0, 0.0, -1.0]))]
    for d_w, normal in walls:  # δ = r − (Y − P)·n: ∇δ = −n
        on = np.flatnonzero(d_w > -reach)
        wall_rows = np.zeros((len(on), n, 3))
        wall_rows[np.arange(len(on)), on] = -normal
        parts.append(wall_rows)
        overlaps.append(d_w[on])
        stiffness.append(np.full(len(on), float(k_w)))
    if cylinder is not None:  # δ = r_perp + r − D_c/2: ∇δ = r̂
        r, rhat = _radial(positions, cylinder[0])
        d_c = r + radii - 0.5 * cylinder[1]
        on = np.flatnonzero(d_c > -reach)
        cyl_rows = np.zeros((len(on), n, 3))
        cyl_rows[np.arange(len(on)), on, :2] = rhat[on]
        parts.append(cyl_rows)
        overlaps.append(d_c[on])
        stiffness.append(np.full(len(on), float(k_w)))
    return np.concatenate(parts), np.concatenate(overlaps), np.concatenate(stiffness)
