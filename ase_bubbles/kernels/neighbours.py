"""Candidate contact pairs of spheres: brute force for short chains, a k-d tree beyond.

Units: lengths in whatever unit the caller uses (the calculators pass D).
"""

from functools import lru_cache

import numpy as np
from scipy.spatial import cKDTree

#: Below this many centres an all-pairs search is faster than building a tree.
BRUTE_FORCE_MAX = 64


def candidate_pairs(positions, cutoff):
    """Pairs (i, j), i < j, with centre distance below ``cutoff``.

    Parameters
    ----------
    positions : (N, 3) array
        Centres.
    cutoff : float
        Largest centre distance kept, same unit as ``positions``.

    Returns
    -------
    i, j : (P,) int arrays, sorted lexicographically
    vec : (P, 3) array, ``positions[j] - positions[i]``
    dist : (P,) array, ``|vec|``
    """
    n = len(positions)
    if n <= BRUTE_FORCE_MAX:
        i, j = _upper_pairs(n)
        vec = positions[j] - positions[i]
        dist = np.sqrt(np.einsum("ij,ij->i", vec, vec))
        keep = np.flatnonzero(dist < cutoff)
        return i[keep], j[keep], vec[keep], dist[keep]
    pairs = cKDTree(positions).query_pairs(cutoff, output_type="ndarray")
    if len(pairs) == 0:
        empty = np.zeros(0, dtype=int)
        return empty, empty, np.zeros((0, 3)), np.zeros(0)
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    i, j = pairs[:, 0], pairs[:, 1]
    vec = positions[j] - positions[i]
    return i, j, vec, np.sqrt(np.einsum("ij,ij->i", vec, vec))


@lru_cache(maxsize=64)
def _upper_pairs(n):
    i, j = np.triu_indices(n, 1)
    i.flags.writeable = j.flags.writeable = False
    return i, j


def scatter_pair_forces(n, i, j, fvec):
    """Sum pair forces: ``-fvec`` on atom ``i``, ``+fvec`` on atom ``j``; (n, 3) array.

    ``np.bincount`` with weights is several times faster than ``np.add.at``.
    """
    out = np.empty((n, 3))
    for a in range(3):
        out[:, a] = np.bincount(j, fvec[:, a], n) - np.bincount(i, fvec[:, a], n)
    return out
