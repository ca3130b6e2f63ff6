"""The exact Morse–Witten contact problem (pure numpy/scipy, no ASE).

Units: radius R = 1, lengths in R, forces in γR, energies in γR².

Each contact c carries one force f_c ≥ 0 (Newton's third law built in).  Its
direction from a bubble's centre is the centre line (or minus the wall
normal), so all angles θ follow from the centres alone (physics.md §3.2).  The
forces minimise the convex potential

    Φ(f) = Σ_c n_c Ŝ(f_c) + ½ Σ_m Σ_{c≠c' on m} G(θ_cc') f_c f_c' − Σ_c o_c f_c,

with Ŝ(f) = (f²/8π)[ln(8π/f) − 1/3] = −∫₀^f s, n_c = 2 sides (bubble–bubble)
or 1 (wall), and the centre overlap o_c = 2 − |Y_m − Y_i| or o_c = 1 − h.
∂Φ/∂f_c is the surface gap along the centre line (bulge of other contacts
included), so the KKT conditions f ≥ 0, gap ≥ 0, f·gap = 0 are the contact
complementarity of physics.md §3.2.  At the minimum the stored energy of
physics.md §3.3 is E(Y) = −Φ*(Y), hence (envelope theorem) −∇E = ∇_Y Φ at
fixed f: contact forces along the centre lines plus the bending term from
∂G/∂Y.  Morse & Witten 1993; Lacasse, Grest & Levine 1996.

Contact convention: ``pairs[c] = (m, i)``; i ≥ 0 is a bubble (m < i), i < 0
is wall w = −1 − i (so −1 is the first wall).  Bubble–bubble contacts come
first, in lexicographic order.
"""

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.sparse as sp
from scipy.linalg.lapack import dpotrf, dpotrs
from scipy.sparse.linalg import splu
from scipy.spatial import cKDTree

from . import morse_witten as mw

_FOUR_PI = 4.0 * np.pi
_F_FLOOR = 1e-14      # Hessian of Ŝ is evaluated at max(f, floor): s′(0) = −inf
_COS_MAX = 1.0 - 1e-12  # keeps G finite for (ill-posed) coincident directions
_BRUTE_FORCE_MAX = 128  # bubbles; cKDTree above


class ContactSolveError(RuntimeError):
    """The contact problem could not be solved; ``.result`` holds what is known."""

    def __init__(self, message, result=None):
        super().__init__(message)
        self.result = result


class IllPosedContactsError(ContactSolveError):
    """Hessian of Φ not positive definite: no unique solution (physics.md §3.4, §6)."""


class ModelValidityError(ContactSolveError):
    """A contact force reached the model's limit (s not monotone beyond F_MAX_MONOTONE)."""


class NotConvergedError(ContactSolveError):
    """Projected Newton did not reach the KKT tolerance within max_iter."""


def cap_walls(length):
    """Flat caps at z = 0 and z = L (R units) as (2, 2, 3) [point, inward normal]."""
    return np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
                     [[0.0, 0.0, length], [0.0, 0.0, -1.0]]])


@lru_cache(maxsize=64)
def _triu(m):
    return np.triu_indices(m, 1)


@dataclass
class ContactGeometry:
    """Candidate contacts of a configuration (R units).

    ``pairs`` (C, 2), ``n_sides`` (C,) 2 or 1, ``distance`` (C,) centre
    distance or centre-to-wall distance h, ``direction`` (C, 3) unit vector
    from m towards the contact, ``overlap`` (C,) o_c.  Sides (one per bubble
    touching a contact): ``side_bubble``, ``side_contact``, ``side_other``
    (the other bubble, or the bubble itself for a wall), ``side_dir``,
    ``side_invd`` (1/distance, 0 for walls: a wall direction is fixed).
    Couplings (pairs of sides on one bubble): ``cpl_sides`` (P, 2),
    ``cpl_contacts`` (P, 2), ``cpl_cos`` (P,), ``cpl_green`` (P,).
    """

    n_bubbles: int
    n_walls: int
    pairs: np.ndarray
    n_sides: np.ndarray
    distance: np.ndarray
    direction: np.ndarray
    overlap: np.ndarray
    side_bubble: np.ndarray
    side_contact: np.ndarray
    side_other: np.ndarray
    side_dir: np.ndarray
    side_invd: np.ndarray
    cpl_sides: np.ndarray
    cpl_contacts: np.ndarray
    cpl_cos: np.ndarray
    cpl_green: np.ndarray

    @property
    def keys(self):
        """Integer key per contact, unique for (m, i) given M and the wall count."""
        return _pair_keys(self.pairs, self.n_bubbles, self.n_walls)

    def coupling_matrix(self, sparse=False):
        """K_cc' = G(θ_cc') for contacts sharing a bubble (zero diagonal)."""
        c = self.cpl_contacts
        n = len(self.pairs)
        if sparse:
            rows = np.concatenate([c[:, 0], c[:, 1]])
            cols = np.concatenate([c[:, 1], c[:, 0]])
            g = np.concatenate([self.cpl_green, self.cpl_green])
            return sp.csr_matrix((g, (rows, cols)), shape=(n, n))
        k = np.zeros((n, n))
        k[c[:, 0], c[:, 1]] = self.cpl_green
        k[c[:, 1], c[:, 0]] = self.cpl_green
        return k


def _pair_keys(pairs, n_bubbles, n_walls):
    i = pairs[:, 1]
    return pairs[:, 0] * (n_bubbles + n_walls) + np.where(i >= 0, i, n_bubbles - 1 - i)


def _as_walls(walls):
    w = np.asarray(walls, dtype=float).reshape(-1, 2, 3)
    if not np.isfinite(w).all():
        raise ValueError("wall planes must be finite")
    norm = np.linalg.norm(w[:, 1], axis=1)
    if np.any(np.abs(norm - 1.0) > 1e-9):
        raise ValueError("wall normals must be unit vectors")
    return w


def find_contacts(centres, walls=(), *, active=None, cutoff=2.5, wall_cutoff=None):
    """Candidate contacts from bubble centres and wall planes (R units).

    Parameters
    ----------
    centres : (M, 3) array, bubble centres in R.
    walls : (W, 2, 3) array-like of planes [point, unit normal into the
        domain], e.g. :func:`cap_walls`; any orientation is allowed.
    active : (M,) bool, optional; inactive bubbles get no contacts.
    cutoff : centre distance (R) below which a bubble pair is a candidate.
        A contact needs |Y_m − Y_i| ≤ 2 + b_m + b_i, the bulge b ≤ |G_min| Σf
        ≈ 0.047 Σf; 2.5 covers Σf ≈ 5 γR per bubble, beyond the model's
        validity.  :func:`solve_contacts` checks the bound and widens the
        cutoff when needed, so the cutoff only affects speed.
    wall_cutoff : centre-to-wall distance h below which a wall is a
        candidate; default cutoff / 2.

    Raises
    ------
    ValueError : non-finite input, wrong shapes, coincident centres.
    """
    y = np.asarray(centres, dtype=float)
    if y.ndim != 2 or y.shape[1] != 3:
        raise ValueError("centres must be an (M, 3) array")
    if not np.isfinite(y).all():
        raise ValueError("centres must be finite")
    w = _as_walls(walls)
    m_tot = len(y)
    wall_cutoff = 0.5 * cutoff if wall_cutoff is None else wall_cutoff
    idx = np.arange(m_tot) if active is None else np.flatnonzero(active)
    ya = y[idx]

    if len(idx) <= _BRUTE_FORCE_MAX:
        a, b = _triu(len(idx))
        diff = ya[b] - ya[a]
        d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        keep = d < cutoff
        a, b, diff, d = a[keep], b[keep], diff[keep], d[keep]
    else:
        ab = cKDTree(ya).query_pairs(cutoff, output_type="ndarray")
        ab = ab[np.lexsort((ab[:, 1], ab[:, 0]))] if len(ab) else ab.reshape(0, 2)
        a, b = ab[:, 0], ab[:, 1]
        diff = ya[b] - ya[a]
        d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    if np.any(d < 1e-9):
        raise ValueError("coincident bubble centres")
    bi, bj = idx[a], idx[b]
    u = diff / d[:, None]

    h = ya @ w[:, 1].T - np.einsum("wk,wk->w", w[:, 0], w[:, 1])
    wm, ww = np.nonzero(h < wall_cutoff)
    hw = h[wm, ww]
    wm = idx[wm]

    nb, nw = len(bi), len(wm)
    pairs = np.empty((nb + nw, 2), dtype=np.intp)
    pairs[:nb, 0], pairs[:nb, 1] = bi, bj
    pairs[nb:, 0], pairs[nb:, 1] = wm, -1 - ww
    direction = np.concatenate([u, -w[ww, 1]])
    distance = np.concatenate([d, hw])
    n_sides = np.concatenate([np.full(nb, 2.0), np.ones(nw)])
    overlap = np.concatenate([2.0 - d, 1.0 - hw])

    cb = np.arange(nb)
    side_bubble = np.concatenate([bi, bj, wm])
    side_contact = np.concatenate([cb, cb, nb + np.arange(nw)])
    side_other = np.concatenate([bj, bi, wm])
    side_dir = np.concatenate([u, -u, -w[ww, 1]])
    invd = 1.0 / d
    side_invd = np.concatenate([invd, invd, np.zeros(nw)])

    # all pairs of sides within each bubble: sort by bubble, pair each side
    # with the later sides of its group
    order = np.argsort(side_bubble, kind="stable")
    counts = np.bincount(side_bubble, minlength=m_tot)
    ends = np.cumsum(counts)[side_bubble[order]]
    pos = np.arange(len(order))
    later = ends - pos - 1
    first = np.repeat(pos, later)
    second = first + 1 + np.arange(len(first)) - np.repeat(np.cumsum(later) - later, later)
    s1, s2 = order[first], order[second]
    cos = np.minimum(np.einsum("ij,ij->i", side_dir[s1], side_dir[s2]), _COS_MAX)
    return ContactGeometry(
        n_bubbles=m_tot, n_walls=len(w), pairs=pairs, n_sides=n_sides,
        distance=distance, direction=direction, overlap=overlap,
        side_bubble=side_bubble, side_contact=side_contact, side_other=side_other,
        side_dir=side_dir, side_invd=side_invd,
        cpl_sides=np.stack([s1, s2], axis=1),
        cpl_contacts=np.stack([side_contact[s1], side_contact[s2]], axis=1),
        cpl_cos=cos, cpl_green=mw.green_cos(cos))


@dataclass
class ContactSolution:
    """Solved contact problem (R units: lengths R, forces γR, energies γR²).

    Fields
    ------
    geometry : :class:`ContactGeometry` of the candidates.
    pairs : (C, 2) contact pairs (m, i); i < 0 is wall −1 − i.
    forces : (C,) f_c ≥ 0.
    gaps : (C,) surface gap along the centre line, ∂Φ/∂f_c (≈ 0 where f > 0).
    x : (C, 2) displacements x_m(c), x_i(c) = s(f_c) − Σ G f (0 for a wall's side).
    points : (C, 3) contact points Y_m + (1 + x_m) u_c.
    p : (C,) the paper's p, point = p Y_m + (1 − p) Y_i (Y_i = foot on a wall).
    energy : stored energy −Φ* = Σ_bubbles E_bubble (physics.md §3.3).
    bubble_energies : (M,) E_bubble per bubble.
    iterations, residual, converged : Newton iterations, KKT residual
        max|f − clip(f − gap, 0, F_MAX)|, whether residual ≤ tol.
    """

    geometry: ContactGeometry
    pairs: np.ndarray
    forces: np.ndarray
    gaps: np.ndarray
    x: np.ndarray
    points: np.ndarray
    p: np.ndarray
    energy: float
    bubble_energies: np.ndarray
    iterations: int
    residual: float
    converged: bool

    @property
    def wall_loads(self):
        """(W,) total normal force each wall carries, γR."""
        g = self.geometry
        wall = self.pairs[:, 1] < 0
        return np.bincount(-1 - self.pairs[wall, 1], self.forces[wall], minlength=g.n_walls)

    def centre_forces(self, mode="contact"):
        """(M, 3) forces on the bubble centres, γR.

        mode='contact': the paper's sum of contact forces, f_c along the
        centre line away from the partner (wall: along its normal).
        mode='gradient': −∇E exactly, i.e. the above plus the many-body
        bending term Σ_{pairs on m} G′(cos θ) f f′ ∂cos θ/∂Y (physics.md §3.3).
        """
        g = self.geometry
        f = self.forces
        fs = f[g.side_contact]
        # on each side's bubble: −f u (u points from the bubble to the contact)
        vec = -fs[:, None] * g.side_dir
        if mode == "gradient":
            s1, s2 = g.cpl_sides[:, 0], g.cpl_sides[:, 1]
            w = mw.green_cos_derivative(g.cpl_cos) * fs[s1] * fs[s2]
            u1, u2, c = g.side_dir[s1], g.side_dir[s2], g.cpl_cos[:, None]
            a = (w * g.side_invd[s1])[:, None] * (u2 - c * u1)
            b = (w * g.side_invd[s2])[:, None] * (u1 - c * u2)
            idx = np.concatenate([g.side_bubble, g.side_other[s1], g.side_other[s2],
                                  g.side_bubble[s1]])
            vec = np.concatenate([vec, a, b, -(a + b)])
        elif mode != "contact":
            raise ValueError("mode must be 'contact' or 'gradient'")
        else:
            idx = g.side_bubble
        out = np.empty((g.n_bubbles, 3))
        for k in range(3):
            out[:, k] = np.bincount(idx, vec[:, k], minlength=g.n_bubbles)
        return out


def _warm_forces(geom, warm_start):
    """Initial forces: warm start matched by contact pair, else f(o/n) from the
    straight-chain inverse (exact for a straight chain)."""
    o, n = geom.overlap, geom.n_sides
    f = np.zeros(len(o))
    have = np.zeros(len(o), dtype=bool)
    if warm_start is not None:
        if isinstance(warm_start, ContactSolution):
            wp, wf = warm_start.pairs, warm_start.forces
        elif isinstance(warm_start, dict):
            wp = np.array(list(warm_start.keys()), dtype=np.intp).reshape(-1, 2)
            wf = np.array(list(warm_start.values()), dtype=float)
        else:
            wp, wf = (np.asarray(a) for a in warm_start)
        if len(wp):
            wk = _pair_keys(wp, geom.n_bubbles, geom.n_walls)
            srt = np.argsort(wk)
            wk, wf = wk[srt], np.asarray(wf, dtype=float)[srt]
            k = geom.keys
            j = np.minimum(np.searchsorted(wk, k), len(wk) - 1)
            have = wk[j] == k
            f[have] = np.clip(wf[j[have]], 0.0, mw.F_MAX_MONOTONE)
    cold = ~have & (o > 0)
    if cold.any():
        f[cold] = mw.chain_force(np.minimum(o[cold] / n[cold], 0.5))
    return f


def _factor_solve(h, k, free, rhs, sparse):
    """Solve (diag(h) + K)_FF x = rhs.  Returns (x, positive_definite)."""
    if sparse:
        hff = (k[free][:, free] + sp.diags(h[free])).tocsc()
        lu = splu(hff, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                  options=dict(SymmetricMode=True))
        # symmetric ordering without pivoting: U's diagonal holds the LDLᵀ pivots
        return lu.solve(rhs), bool(np.all(lu.U.diagonal() > 0))
    hff = k[np.ix_(free, free)] if not free.all() else k.copy()
    hff.flat[::len(hff) + 1] += h[free]
    c, info = dpotrf(hff, lower=0, clean=0, overwrite_a=1)
    return (dpotrs(c, rhs)[0], True) if info == 0 else (None, False)


def _newton(o, n, k, f, tol, max_iter, sparse):
    """Projected Newton for min Φ(f) on 0 ≤ f ≤ F_MAX (Bertsekas 1982).

    Returns (f, gap, iterations, residual, positive_definite).
    """
    cap = mw.F_MAX_MONOTONE
    wn = n / (24.0 * np.pi)

    def state(f):
        lf = np.log(np.maximum(f, _F_FLOOR) / mw.EIGHT_PI)
        kf = k @ f
        ff = f * f
        phi = -(n * (ff * lf + ff / 3.0)).sum() / mw.EIGHT_PI + 0.5 * (f @ kf) - o @ f
        return lf, kf, phi

    lf, kf, phi = state(f)
    pd = None
    for it in range(max_iter + 1):
        g = kf - o - wn * (5.0 * f + 6.0 * f * lf)
        r = np.abs(f - np.clip(f - g, 0.0, cap)).max()
        if r <= tol or it == max_iter:
            return f, g, it, r, pd
        eps = min(r, 1e-3)
        at_bound = ((f <= eps) & (g > 0)) | ((f >= cap - eps) & (g < 0))
        d = np.zeros_like(f)
        d[at_bound] = np.where(g[at_bound] > 0, 0.0, cap) - f[at_bound]
        free = ~at_bound
        h = -wn * (11.0 + 6.0 * lf)        # −n s′(f), floored at f = _F_FLOOR
        rhs = -(g + (k @ d if at_bound.any() else 0.0))[free]
        shift = 0.0
        while True:
            x, pd = _factor_solve(h + shift, k, free, rhs, sparse)
            if pd:
                break
            # not convex here: take a regularised descent step, report later
            shift = max(2.0 * shift, 1e-3 * (1.0 + np.abs(h).max()))
            if shift > 1e6:
                raise IllPosedContactsError("contact Hessian cannot be regularised")
        pd = shift == 0.0
        d[free] = x
        alpha = 1.0
        for _ in range(40):
            f_new = np.clip(f + alpha * d, 0.0, cap)
            lf_new, kf_new, phi_new = state(f_new)
            # Armijo on Φ (convex); slack for round-off near the solution
            if phi_new <= phi + 1e-4 * (g @ (f_new - f)) + 1e-15 * (1.0 + abs(phi)):
                break
            alpha *= 0.5
        f, lf, kf, phi = f_new, lf_new, kf_new, phi_new
    raise AssertionError("unreachable")


def solve_contacts(centres, walls=(), *, active=None, cutoff=2.5, wall_cutoff=None,
                   warm_start=None, tol=1e-12, max_iter=50, min_angle=np.pi / 6,
                   max_valid_force=mw.F_MAX_MONOTONE, sparse_threshold=200):
    """Solve the Morse–Witten contact problem exactly (physics.md §3.2).

    Minimises Φ(f) (module docstring) over f ≥ 0 by safeguarded projected
    Newton: ε-active set, Cholesky (dense) or symmetric sparse LU of the
    Hessian diag(−n_c s′(f_c)) + K, Armijo backtracking on Φ.  Φ is convex
    while the model is valid, so the answer is unique and independent of the
    warm start.  Lengths in R, forces in γR, energies in γR².

    Parameters
    ----------
    centres : (M, 3) bubble centres in R.
    walls : (W, 2, 3) planes [point, unit inward normal], e.g. :func:`cap_walls`.
    active, cutoff, wall_cutoff : candidate selection, see :func:`find_contacts`.
        The cutoffs are widened automatically if the bulge bound
        2 + b_m + b_i (b = |G_min| Σ_c f_c) shows a contact could lie beyond them.
    warm_start : previous :class:`ContactSolution`, dict {(m, i): f} or
        (pairs, forces); unmatched contacts start from the chain inverse f(o/n).
    tol : KKT tolerance on max|f − clip(f − gap, 0, F_MAX)| (R and γR ~ O(1)).
    max_iter : Newton iterations.
    min_angle : smallest angle (rad) between two loaded contacts of a bubble.
    max_valid_force : largest acceptable f (γR); None disables the check.
        Beyond :data:`~ase_bubbles.kernels.morse_witten.F_MAX_MONOTONE` the
        problem is not convex and the solver always refuses.
    sparse_threshold : number of candidate contacts above which scipy.sparse
        is used (a chain then costs O(M)).

    Returns
    -------
    ContactSolution

    Raises
    ------
    ValueError : NaN/inf input, coincident centres.
    IllPosedContactsError : two loaded contacts closer than min_angle, or Φ
        not convex at the solution (facets too close, or forces too large).
    ModelValidityError : a force reaches F_MAX_MONOTONE or max_valid_force.
    NotConvergedError : tolerance not met in max_iter iterations.
    All ContactSolveError carry ``.result`` (None if nothing was solved).
    """
    y = np.asarray(centres, dtype=float)
    walls = _as_walls(walls)
    wall_cutoff = 0.5 * cutoff if wall_cutoff is None else wall_cutoff
    while True:
        geom = find_contacts(y, walls, active=active, cutoff=cutoff,
                             wall_cutoff=wall_cutoff)
        sparse = len(geom.pairs) > sparse_threshold
        k = geom.coupling_matrix(sparse)
        f, gap, it, res, pd = _newton(geom.overlap, geom.n_sides, k,
                                      _warm_forces(geom, warm_start), tol, max_iter, sparse)
        b = np.sort(np.bincount(geom.side_bubble, f[geom.side_contact],
                                minlength=len(y)))[::-1] * -mw.GREEN_MIN
        b1, b2 = (b[0] if len(b) else 0.0), (b[1] if len(b) > 1 else 0.0)
        if 2.0 + b1 + b2 < cutoff and 1.0 + b1 < wall_cutoff:
            break
        cutoff = max(cutoff, 2.0 + b1 + b2 + 0.1)
        wall_cutoff = max(wall_cutoff, 1.0 + b1 + 0.05)
        warm_start = (geom.pairs, f)

    result = _assemble(y, geom, k, f, gap, it, res, tol)
    loaded = f > 0
    c1, c2 = geom.cpl_contacts[:, 0], geom.cpl_contacts[:, 1]
    close = loaded[c1] & loaded[c2] & (geom.cpl_cos > np.cos(min_angle))
    if close.any():
        j = np.flatnonzero(close)[0]
        raise IllPosedContactsError(
            f"contacts {geom.pairs[c1[j]].tolist()} and {geom.pairs[c2[j]].tolist()} "
            f"are {np.degrees(np.arccos(geom.cpl_cos[j])):.3g} deg apart "
            f"(min_angle {np.degrees(min_angle):.3g})", result)
    if res > tol:
        raise NotConvergedError(f"KKT residual {res:.3g} > tol {tol:.3g} after {it} "
                                "iterations", result)
    if np.any(f >= mw.F_MAX_MONOTONE * (1 - 1e-12)):
        raise ModelValidityError(
            f"a contact force reached F_MAX_MONOTONE = {mw.F_MAX_MONOTONE:.4g} gamma*R: "
            "overlap too large for the Morse-Witten model", result)
    if pd is not True:
        h = -geom.n_sides * mw.self_term_derivative(np.maximum(f, _F_FLOOR))
        pd = _factor_solve(h, k, loaded, np.zeros(loaded.sum()), sparse)[1] \
            if loaded.any() else True
    if not pd:
        raise IllPosedContactsError(
            "contact Hessian not positive definite at the solution (max f = "
            f"{f.max():.3g} gamma*R): the contact problem has no unique solution", result)
    if max_valid_force is not None and np.any(f > max_valid_force):
        raise ModelValidityError(f"max contact force {f.max():.4g} gamma*R exceeds "
                                 f"max_valid_force = {max_valid_force:.4g}", result)
    return result


def _assemble(y, geom, k, f, gap, it, res, tol):
    """Derived quantities of the solution (R units)."""
    nb = int((geom.pairs[:, 1] >= 0).sum())
    s1, s2 = geom.cpl_sides[:, 0], geom.cpl_sides[:, 1]
    c1, c2 = geom.cpl_contacts[:, 0], geom.cpl_contacts[:, 1]
    gf1, gf2 = geom.cpl_green * f[c1], geom.cpl_green * f[c2]
    ns = len(geom.side_bubble)
    fs = f[geom.side_contact]
    xs = mw.self_term(fs) - np.bincount(s1, gf2, minlength=ns) - np.bincount(s2, gf1, minlength=ns)
    x = np.zeros((len(f), 2))
    x[:nb, 0], x[:nb, 1], x[nb:, 0] = xs[:nb], xs[nb:2 * nb], xs[2 * nb:]
    m = geom.pairs[:, 0]
    points = y[m] + (1.0 + x[:, 0, None]) * geom.direction
    p = 1.0 - (1.0 + x[:, 0]) / geom.distance
    phi = (geom.n_sides * mw.self_potential(f)).sum() + 0.5 * f @ (k @ f) - geom.overlap @ f
    e_b = (np.bincount(geom.side_bubble, mw.contact_energy(fs), minlength=geom.n_bubbles)
           + np.bincount(geom.side_bubble[s1], gf1 * f[c2], minlength=geom.n_bubbles))
    return ContactSolution(geometry=geom, pairs=geom.pairs, forces=f, gaps=gap, x=x,
                           points=points, p=p, energy=float(-phi), bubble_energies=e_b,
                           iterations=it, residual=float(res), converged=bool(res <= tol))
