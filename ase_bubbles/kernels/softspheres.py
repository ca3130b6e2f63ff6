"""Soft-sphere ("bubble model") energy and forces between two flat caps.

Durian's bubble model as used by the source paper (§3.1) and physics.md §2:

    E = Σ_pairs V(δ_ij; k_b) + Σ_i V(δ_iw; k_w),
    δ_ij = (d_i + d_j)/2 − |Y_i − Y_j|  (only if > 0),
    δ_iw = d_i/2 − z_i  or  z_i + d_i/2 − L,

with V(δ; k) = k δ²/2 (``law='hooke'``) or V(δ; k) = (2/5) k δ^{5/2}
(``law='hertz'``, force k δ^{3/2}).  The radial trap is not part of this kernel
(see :mod:`ase_bubbles.trap`).

Units: lengths in D, stiffnesses in units of the reference k_b (so forces in
k_b·D, energies in k_b·D² for the Hookean law).
"""

import numpy as np

from ..validation import check_no_coincident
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


def soft_sphere_forces(positions, diameters, length, k_b=1.0, k_w=1.0, law="hooke"):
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

    Returns
    -------
    energy : float
        Overlap energy in k_b·D² (Hooke).
    forces : (N, 3) array
        Force on each centre in k_b·D.
    cap_forces : (2,) array
        Force carried by the caps at z = 0 and z = L, compressive positive.
    contacts : (N,) int array
        Contacts per sphere, caps included.
    pairs : (P, 2) int array
        Overlapping pairs (i < j).
    """
    n = len(positions)
    radii = 0.5 * diameters
    if n <= DENSE_MAX:
        forces, e_pair, contacts, pairs = _dense_pairs(positions, radii, k_b, law)
    else:
        forces, e_pair, contacts, pairs = _sparse_pairs(positions, radii, k_b, law)

    z = positions[:, 2]
    d_caps = np.maximum(np.stack([radii - z, z + radii - length]), 0.0)  # (2, N): bottom, top
    e_caps, f_caps = overlap_energy_force(d_caps, k_w, law)
    forces[:, 2] += f_caps[0] - f_caps[1]
    contacts = contacts + (d_caps > 0).sum(axis=0)
    return e_pair + e_caps.sum(), forces, f_caps.sum(axis=1), contacts, pairs


def _sparse_pairs(positions, radii, k_b, law):
    """Pair forces, energy, contact numbers and pair list from a neighbour search."""
    n = len(positions)
    i, j, vec, dist = candidate_pairs(positions, 2.0 * radii.max())
    check_no_coincident(i, j, dist)
    delta = radii[i] + radii[j] - dist
    touching = np.flatnonzero(delta > 0.0)
    i, j, vec, dist, delta = i[touching], j[touching], vec[touching], dist[touching], delta[touching]
    e_pair, f_pair = overlap_energy_force(delta, k_b, law)
    forces = scatter_pair_forces(n, i, j, (f_pair / dist)[:, None] * vec)
    contacts = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
    return forces, e_pair.sum(), contacts, np.column_stack([i, j])


def _dense_pairs(positions, radii, k_b, law):
    """The same as :func:`_sparse_pairs` with (N, N) arrays: fewer, larger numpy calls for short chains."""
    diff = positions[:, None, :] - positions[None, :, :]
    dist = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    np.fill_diagonal(dist, np.inf)
    if dist.min() < 1e-9:
        i, j = np.unravel_index(np.argmin(dist), dist.shape)
        check_no_coincident(np.array([min(i, j)]), np.array([max(i, j)]), np.array([dist[i, j]]))
    delta = np.maximum(radii[:, None] + radii[None, :] - dist, 0.0)
    e_pair, f_pair = overlap_energy_force(delta, k_b, law)
    forces = np.einsum("ij,ijk->ik", f_pair / dist, diff)
    touching = delta > 0.0
    return forces, 0.5 * e_pair.sum(), touching.sum(axis=1), np.argwhere(np.triu(touching))



def soft_sphere_hessian(positions, diameters, length, k_b=1.0, k_w=1.0, law="hooke"):
    """Dense Hessian (3N, 3N) of the soft-sphere energy, in k_b (force per D).

    For a pair at distance d with overlap δ and V(δ): the block in the relative
    coordinate is V″ n nᵀ + (V′/d)(1 − n nᵀ) with V′ = dV/dd = −f(δ); caps add
    V″ to zz.  Lengths in D, stiffness in units of the reference k_b.
    """
    n = len(positions)
    radii = 0.5 * diameters
    i, j, vec, dist = candidate_pairs(positions, 2.0 * radii.max())
    delta = radii[i] + radii[j] - dist
    keep = np.flatnonzero(delta > 0.0)
    i, j, vec, dist, delta = i[keep], j[keep], vec[keep], dist[keep], delta[keep]
    _, force = overlap_energy_force(delta, k_b, law)
    curvature = k_b * (np.ones_like(delta) if law == "hooke" else 1.5 * np.sqrt(delta))
    unit = vec / dist[:, None]
    nn = unit[:, :, None] * unit[:, None, :]
    blocks = curvature[:, None, None] * nn - (force / dist)[:, None, None] * (np.eye(3) - nn)
    hess = np.zeros((n, 3, n, 3))
    for a, b, blk in zip(i, j, blocks):
        hess[a, :, a, :] += blk
        hess[b, :, b, :] += blk
        hess[a, :, b, :] -= blk
        hess[b, :, a, :] -= blk
    z = positions[:, 2]
    for d_w in (radii - z, z + radii - length):
        on = d_w > 0
        hess[on, 2, on, 2] += k_w * (1.0 if law == "hooke" else 1.5 * np.sqrt(d_w[on]))
    return hess.reshape(3 * n, 3 * n)
