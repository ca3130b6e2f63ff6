"""The exact Morse–Witten contact problem (pure numpy/scipy, no ASE).

Units: radius R = 1, lengths in R, forces in γR, energies in γR².

Each contact c carries one force f_c ≥ 0 (Newton's third law built in).  Its
direction from a bubble's centre is the centre line (or minus the wall
normal), so all angles θ follow from the centres alone (docs/theory.md: The contact problem).  The
forces minimise the potential

    Φ(f) = Σ_c n_c Ŝ(f_c) + ½ Σ_m Σ_{c≠c' on m} G(θ_cc') f_c f_c' − Σ_c o_c f_c,

with Ŝ(f) = (f²/8π)[ln(8π/f) − 1/3] = −∫₀^f s, n_c = 2 sides (bubble–bubble)
or 1 (wall), and the centre overlap o_c = 2 − |Y_m − Y_i| or o_c = 1 − h.
∂Φ/∂f_c is the surface gap along the centre line (bulge of the other contacts
included), so the KKT conditions f ≥ 0, gap ≥ 0, f·gap = 0 are the contact
complementarity of docs/theory.md: The contact problem.  The Hessian diag(−n_c s′(f_c)) + K,
K_cc' = G(θ_cc') for contacts sharing a bubble, is positive definite while the
model is valid, so Φ is convex and the solution unique.  At the minimum the
stored energy of docs/theory.md: Energy is E(Y) = −Φ*(Y), hence (envelope theorem)
−∇E = ∇_Y Φ at fixed f: contact forces along the centre lines plus a bending
term from ∂G/∂Y.  Morse & Witten 1993; Lacasse, Grest & Levine 1996.

Contact convention: ``pairs[c] = (m, i)``; i ≥ 0 is a bubble (m < i), i < 0
is wall w = −1 − i (so −1 is the first wall).  Bubble–bubble contacts come
first, in lexicographic order, then wall contacts by bubble.

Besides planes fixed in space (``walls``), a wall can give every bubble its own
plane (``bubble_walls``, :class:`BubbleWalls`): a curved wall enters as its
tangent plane at the point nearest to each bubble, e.g. a cylinder
(:func:`cylinder_walls`), whose contact direction is the bubble's radial
direction.  Such families are numbered after the fixed walls.  Body forces
(trap, gravity) do not enter here: ∫G cos θ dΩ = 0, so a net force does not
deform a bubble at this order.
"""

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from scipy.linalg.lapack import dpbtrf, dpbtrs, dpotrf, dpotrs
from scipy.sparse.csgraph import reverse_cuthill_mckee
from scipy.spatial import cKDTree

from . import compiled
from . import morse_witten as mw
from .jacobian import SparseJacobian, block_matrix, triplet_matrix

_INV_8PI = 1.0 / mw.EIGHT_PI
_F_CAP = mw.F_MAX_MONOTONE
_F_FLOOR = 1e-14        # Ŝ″ is evaluated at max(f, floor): s′(0) = −inf
_COS_MAX = 1.0 - 1e-12  # keeps G finite for (ill-posed) coincident directions
_BRUTE_FORCE_MAX = 50   # bubbles; cKDTree above (measured crossover ≈ 55)
_DENSE_SCATTER_MAX = 4096  # bubbles × contacts up to which the centre forces are one dense product
try:  # the ufunc itself: np.clip's Python wrapper costs microseconds
    from numpy._core.umath import clip as _clip
except ImportError:  # numpy < 2
    from numpy.core.umath import clip as _clip


class ContactSolveError(RuntimeError):
    """The contact problem could not be solved; ``.result`` holds what is known."""

    def __init__(self, message, result=None):
        super().__init__(message)
        self.result = result


class IllPosedContactsError(ContactSolveError):
    """Loaded contacts of one bubble too close, or Φ not convex: the solution
    need not be unique (docs/theory.md: Validity, Hard cases)."""


class ModelValidityError(ContactSolveError):
    """A contact force reached the model's limit (s not monotone beyond F_MAX_MONOTONE)."""


class NotConvergedError(ContactSolveError):
    """Projected Newton did not reach the KKT tolerance within max_iter."""


def cap_walls(length):
    """Flat caps at z = 0 and z = L (R units) as (2, 2, 3) [point, inward normal]."""
    return np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
                     [[0.0, 0.0, length], [0.0, 0.0, -1.0]]])


def _finite(a):
    # one reduction; the exact test only if the sum is not finite
    return math.isfinite(a.sum()) or bool(np.isfinite(a).all())


class Walls:
    """Validated wall planes (R units); h(Y) = Y·n − P·n is the centre-to-wall
    distance.  Build once and pass to :func:`solve_contacts` to skip the checks.

    walls : (W, 2, 3) array-like of [point, unit normal into the domain].
    """

    def __init__(self, walls):
        w = np.asarray(walls, dtype=float).reshape(-1, 2, 3)
        if not _finite(w):
            raise ValueError("wall planes must be finite")
        n = w[:, 1]
        if np.abs(np.einsum("wk,wk->w", n, n) - 1.0).max(initial=0.0) > 1e-9:
            raise ValueError("wall normals must be unit vectors")
        self.count = len(w)
        self.normals_t = np.ascontiguousarray(n.T)
        self.offsets = np.einsum("wk,wk->w", w[:, 0], n)
        self.directions = -n    # from a bubble's centre towards the wall


class BubbleWalls:
    """Per-bubble wall planes (R units): family k gives bubble m its own plane.

    Parameters
    ----------
    planes : (K, M, 2, 3) or (M, 2, 3) array-like of [point P_km, unit inward
        normal n_km]; h_km = (Y_m − P_km)·n_km.
    turn : optional (K, M, 3, 3) Jacobians J = ∂u/∂Y_m of the contact direction
        u = −n as the bubble moves (a tangent plane turns with it); the
        exact-gradient forces and :meth:`ContactSolution.centre_force_jacobian`
        use it.  None: planes fixed while Y moves.
    check : validate (finite, unit normals); False for planes built here.

    The plane is taken as tangent at the nearest point, so h(Y) has gradient n
    (the turning does not change h to first order) and the contact force is
    along n, as for a fixed plane.
    """

    def __init__(self, planes, turn=None, check=True):
        p = np.asarray(planes, dtype=float)
        if p.ndim == 3:
            p = p[None]
        if p.ndim != 4 or p.shape[2:] != (2, 3):
            raise ValueError("bubble wall planes must be a (K, M, 2, 3) array")
        n = p[:, :, 1]
        if check and not _finite(p):
            raise ValueError("bubble wall planes must be finite")
        if check and np.abs(np.einsum("kmj,kmj->km", n, n) - 1.0).max(initial=0.0) > 1e-9:
            raise ValueError("bubble wall normals must be unit vectors")
        self.count, self.n_bubbles = p.shape[0], p.shape[1]
        self.normals = n
        self.offsets = np.einsum("kmj,kmj->km", p[:, :, 0], n)
        if turn is not None:
            turn = np.asarray(turn, dtype=float).reshape(self.count, self.n_bubbles, 3, 3)
        self.turn = turn


def cylinder_walls(centres, radius, axis=(0.0, 0.0), turn=True):
    """A cylinder of ``radius`` (R) about the line (x, y) = ``axis`` parallel to z,
    as per-bubble tangent planes (:class:`BubbleWalls`, one family).

    For a bubble at distance r from the axis in radial direction r̂, the plane
    touches the cylinder at azimuth of r̂ with inward normal −r̂, so h = radius − r.
    The contact direction u = r̂ turns with the bubble: ∂u/∂Y = φ̂φ̂ᵀ / r
    (built only with ``turn``, for the exact-gradient forces and the force
    Jacobian).  A bubble exactly
    on the axis gets r̂ = x̂ and J = 0 (no preferred direction).
    """
    y = np.asarray(centres, dtype=float)
    dx, dy = y[:, 0] - axis[0], y[:, 1] - axis[1]
    r = np.sqrt(dx * dx + dy * dy)
    on_axis = r < 1e-12
    inv_r = np.where(on_axis, 0.0, 1.0 / np.where(on_axis, 1.0, r))
    cx, cy = np.where(on_axis, 1.0, dx * inv_r), dy * inv_r
    planes = np.zeros((1, len(y), 2, 3))
    planes[0, :, 0, 0] = axis[0] + radius * cx
    planes[0, :, 0, 1] = axis[1] + radius * cy
    planes[0, :, 0, 2] = y[:, 2]
    planes[0, :, 1, 0], planes[0, :, 1, 1] = -cx, -cy
    jac = None
    if turn:
        jac = np.zeros((1, len(y), 3, 3))
        jac[0, :, 0, 0], jac[0, :, 1, 1] = inv_r * cy * cy, inv_r * cx * cx
        jac[0, :, 0, 1] = jac[0, :, 1, 0] = -inv_r * cx * cy
    return BubbleWalls(planes, jac, check=False)


@lru_cache(maxsize=64)
def _triu(m):
    return np.triu_indices(m, 1)


def _pair_keys(pairs, n_bubbles, n_walls):
    i = pairs[:, 1]
    return pairs[:, 0] * (n_bubbles + n_walls) + np.where(i >= 0, i, n_bubbles - 1 - i)


class ContactTopology:
    """Index arrays that depend only on which contacts are candidates.

    ``pairs`` (C, 2); ``n_sides`` (C,) 2 or 1; ``n_bb`` bubble–bubble count;
    ``wall_index`` wall of each wall contact; sides (one per bubble touching
    a contact: m sides of the bubble–bubble contacts, then their i sides,
    then wall sides): ``side_bubble``, ``side_contact``, ``side_sign`` (+1 if
    the side's direction is the contact's ``direction``, −1 for i sides),
    ``side_other`` (partner bubble; the bubble itself for a wall);
    ``cpl_sides`` / ``cpl_contacts`` (P, 2): pairs of sides on one bubble and
    their contacts; ``band``: banded-Cholesky ordering, built on first use.
    Reused between calls while the candidate set is unchanged.
    """

    def __init__(self, n_bubbles, n_walls, bi, bj, wm, ww, signature):
        nb, nw = len(bi), len(wm)
        self.n_bubbles, self.n_walls, self.n_bb = n_bubbles, n_walls, nb
        self.signature, self.wall_index = signature, ww
        self.pairs = np.empty((nb + nw, 2), dtype=np.intp)
        self.pairs[:nb, 0], self.pairs[:nb, 1] = bi, bj
        self.pairs[nb:, 0], self.pairs[nb:, 1] = wm, -1 - ww
        self.n_sides = np.concatenate([np.full(nb, 2.0), np.ones(nw)])
        cb = np.arange(nb)
        self.side_bubble = np.concatenate([bi, bj, wm])
        self.side_contact = np.concatenate([cb, cb, nb + np.arange(nw)])
        self.side_sign = np.concatenate([np.ones(nb), -np.ones(nb), np.ones(nw)])
        self.side_other = np.concatenate([bj, bi, wm])
        # all pairs of sides within each bubble: sort by bubble, pair every
        # side with the later sides of its group
        order = np.argsort(self.side_bubble, kind="stable")
        ends = np.cumsum(np.bincount(self.side_bubble, minlength=n_bubbles))
        pos = np.arange(len(order))
        later = ends[self.side_bubble[order]] - pos - 1
        first = np.repeat(pos, later)
        second = first + 1 + np.arange(len(first)) - np.repeat(np.cumsum(later) - later, later)
        self.cpl_sides = np.stack([order[first], order[second]], axis=1)
        self.cpl_contacts = self.side_contact[self.cpl_sides]
        self.cpl_sign = self.side_sign[self.cpl_sides].prod(axis=1)
        self.cpl_first, self.cpl_second = (np.ascontiguousarray(self.cpl_contacts[:, k]) for k in (0, 1))
        self.pair_select = self.wall_local = None  # set by _candidates: which searched pairs/walls these are
        self.phi_weights = None  # set by solve_contacts
        # contact forces on the centres, F = S (f u): S_mc = −1 on bubble m, +1 on its partner i
        self.scatter = None
        if n_bubbles * (nb + nw) <= _DENSE_SCATTER_MAX:
            self.scatter = np.zeros((n_bubbles, nb + nw))
            self.scatter[self.pairs[:, 0], np.arange(nb + nw)] = -1.0
            self.scatter[bj, np.arange(nb)] = 1.0
        c, n = self.cpl_contacts, nb + nw
        self.k_flat = np.concatenate([c[:, 0] * n + c[:, 1], c[:, 1] * n + c[:, 0]])
        self.band = None

    @property
    def keys(self):
        """Integer key per contact, unique for (m, i) given M and the wall count."""
        return _pair_keys(self.pairs, self.n_bubbles, self.n_walls)


@dataclass
class ContactGeometry:
    """Candidate contacts of one configuration (R units).

    ``topology`` (:class:`ContactTopology`); per contact ``distance`` (centre
    distance, or centre-to-wall distance h), ``direction`` (unit vector from m
    towards the contact), ``overlap`` o_c = 2 − distance or 1 − h; per
    coupling ``cpl_cos`` = cos θ and ``cpl_green`` = G(θ).  Per side:
    ``side_dir`` (from the side's bubble to the contact) and ``side_invd``
    (1/distance; 0 for a wall, whose direction is fixed).  ``wall_turn``
    (C_wall, 3, 3), only with turning per-bubble walls: ∂u/∂Y_m of each wall
    contact's direction (zero for fixed planes), see :class:`BubbleWalls`.
    """

    topology: ContactTopology
    distance: np.ndarray
    direction: np.ndarray
    overlap: np.ndarray
    cpl_cos: np.ndarray
    cpl_green: np.ndarray
    wall_turn: np.ndarray = None

    @property
    def pairs(self):
        return self.topology.pairs

    @property
    def side_dir(self):
        t = self.topology
        return t.side_sign[:, None] * self.direction[t.side_contact]

    @property
    def side_invd(self):
        t = self.topology
        return np.where(t.side_other != t.side_bubble, 1.0 / self.distance[t.side_contact], 0.0)

    def coupling_matrix(self):
        """Dense K_cc' = G(θ_cc') for contacts sharing a bubble (zero diagonal)."""
        t = self.topology
        n = len(t.pairs)
        k = np.zeros(n * n)
        k[t.k_flat] = np.concatenate([self.cpl_green, self.cpl_green])
        return k.reshape(n, n)


def find_contacts(centres, walls=(), *, active=None, cutoff=2.5, wall_cutoff=None,
                  topology=None, bubble_walls=None):
    """Candidate contacts from bubble centres and wall planes (R units).

    Parameters
    ----------
    centres : (M, 3) array, bubble centres in R.
    walls : (W, 2, 3) array-like of planes [point, unit normal into the
        domain], e.g. :func:`cap_walls`, any orientation; or a :class:`Walls`.
    active : (M,) bool, optional; inactive bubbles get no contacts.
    cutoff : centre distance (R) below which a bubble pair is a candidate.
        A contact needs |Y_m − Y_i| ≤ 2 + b_m + b_i with the bulge
        b ≤ |G_min| Σ_c f_c ≈ 0.047 Σ_c f_c; 2.5 covers Σf ≈ 5 γR per bubble,
        beyond the model's validity.  :func:`solve_contacts` checks this bound
        and widens the cutoff when needed, so the cutoff only affects speed.
    wall_cutoff : centre-to-wall distance h below which a wall contact is a
        candidate; default cutoff / 2.
    topology : a previous :class:`ContactTopology`, reused if the candidate
        set is unchanged.
    bubble_walls : :class:`BubbleWalls`, optional; per-bubble planes (e.g.
        :func:`cylinder_walls`), numbered as walls W, W + 1, ... after ``walls``.

    Raises
    ------
    ValueError : non-finite input, wrong shapes, non-unit normals,
        coincident centres.
    """
    w = walls if isinstance(walls, Walls) else Walls(walls)
    return _candidates(centres, w, active, cutoff,
                       0.5 * cutoff if wall_cutoff is None else wall_cutoff, topology, bubble_walls)


def _candidates(centres, w, active, cutoff, wall_cutoff, topology, bw=None):
    y = np.asarray(centres, dtype=float)
    if y.ndim != 2 or y.shape[1] != 3:
        raise ValueError("centres must be an (M, 3) array")
    if not _finite(y):
        raise ValueError("centres must be finite")
    m_tot = len(y)
    idx = None if active is None else np.flatnonzero(active)
    ya = y if idx is None else y[idx]

    sel = None
    if len(ya) <= _BRUTE_FORCE_MAX:
        a, b = _triu(len(ya))
        diff = ya.take(b, axis=0) - ya.take(a, axis=0)
        d2 = np.einsum("ij,ij->i", diff, diff)
        if len(d2) and d2.min() < 1e-18:
            raise ValueError("coincident bubble centres")
        keep = d2 < cutoff * cutoff
    else:
        ab = cKDTree(ya).query_pairs(cutoff, output_type="ndarray").reshape(-1, 2)
        ab = ab[np.lexsort((ab[:, 1], ab[:, 0]))]
        a, b = ab[:, 0], ab[:, 1]
        diff = ya[b] - ya[a]
        d2 = np.einsum("ij,ij->i", diff, diff)
        if len(d2) and d2.min() < 1e-18:
            raise ValueError("coincident bubble centres")
        keep = ab
    h = np.dot(ya, w.normals_t) - w.offsets
    n_walls = w.count
    if bw is not None:
        if bw.n_bubbles != m_tot:
            raise ValueError(f"bubble_walls has planes for {bw.n_bubbles} bubbles, not {m_tot}")
        bn = bw.normals if idx is None else bw.normals[:, idx]
        bo = bw.offsets if idx is None else bw.offsets[:, idx]
        h = np.concatenate([h, (np.einsum("kmj,mj->km", bn, ya) - bo).T], axis=1)
        n_walls += bw.count
    wmask = h < wall_cutoff

    t = topology
    if not (t is not None and t.n_bubbles == m_tot and t.n_walls == n_walls
            and _same(t.signature, (keep, wmask, idx))):
        # a new candidate set: build its index arrays (reused while the set stays the same)
        wm, ww = np.nonzero(wmask)
        if len(ya) <= _BRUTE_FORCE_MAX:
            sel = np.flatnonzero(keep)
            a, b = a[sel], b[sel]
        bi, bj, wmi = (a, b, wm) if idx is None else (idx[a], idx[b], idx[wm])
        t = ContactTopology(m_tot, n_walls, bi, bj, wmi, ww, (keep, wmask, idx))
        t.pair_select, t.wall_local = sel, wm
    sel, wm, ww = t.pair_select, t.wall_local, t.wall_index
    if sel is not None:
        diff, d2 = diff.take(sel, axis=0), d2.take(sel)
    d = np.sqrt(d2)
    hw = h[wm, ww]
    turn = None
    if bw is None:
        wall_dir = w.directions.take(ww, axis=0)
    else:
        per = ww >= w.count
        wall_dir = w.directions.take(np.where(per, 0, ww), axis=0) if w.count else np.zeros((len(ww), 3))
        wall_dir[per] = -bn[ww[per] - w.count, wm[per]]
        if bw.turn is not None:
            turn = np.zeros((len(ww), 3, 3))
            bt = bw.turn if idx is None else bw.turn[:, idx]
            turn[per] = bt[ww[per] - w.count, wm[per]]
    distance = np.concatenate([d, hw])
    direction = np.concatenate([diff / d[:, None], wall_dir])
    cos = np.minimum(t.cpl_sign * np.einsum("ij,ij->i", direction.take(t.cpl_first, axis=0),
                                            direction.take(t.cpl_second, axis=0)), _COS_MAX)
    # overlap: radii meeting at the contact (2, or 1 at a wall) minus the distance
    return ContactGeometry(topology=t, distance=distance, direction=direction,
                           overlap=t.n_sides - distance, cpl_cos=cos,
                           cpl_green=mw.green_cos_open(cos), wall_turn=turn)


def _compiled_geometry(centres, w, cutoff, wall_cutoff, t, band_threshold):
    """(geometry, dense Hessian) for the candidate set of topology ``t`` by the compiled kernel
    (:func:`ase_bubbles.kernels.compiled.dense_geometry`), or (None, None) if it does not apply
    or the candidate set has changed: then :func:`_candidates` searches afresh."""
    y = np.asarray(centres, dtype=float)
    if (t.pair_select is None or len(t.pairs) > band_threshold or y.shape != (t.n_bubbles, 3)
            or t.n_walls != w.count or not _finite(y)):
        return None, None
    keep, wmask, _ = t.signature
    a, b = _triu(t.n_bubbles)
    ok, distance, direction, overlap, cos, green, k, row_abs = compiled.dense_geometry(
        y, a, b, keep, t.pair_select, w.normals_t, w.offsets, wmask, t.wall_local, t.wall_index,
        w.directions, cutoff * cutoff, wall_cutoff, t.cpl_first, t.cpl_second, t.cpl_sign, t.n_sides, _COS_MAX)
    if not ok:
        return None, None
    geom = ContactGeometry(topology=t, distance=distance, direction=direction, overlap=overlap,
                           cpl_cos=cos, cpl_green=green)
    return geom, _DenseHessian(geom, k, row_abs)


def _same(sig_a, sig_b):
    for x, y in zip(sig_a, sig_b):
        if (x is None) != (y is None) or (x is not None and (
                x.shape != y.shape or not (x == y).all())):
            return False
    return True


@dataclass
class ContactSolution:
    """Solved contact problem (R units: lengths R, forces γR, energies γR²).

    Attributes
    ----------
    geometry : :class:`ContactGeometry` of the candidate contacts.
    centres : (M, 3) the centres solved for.
    forces : (C,) f_c ≥ 0 per candidate contact (``pairs``).
    gaps : (C,) surface gap along the centre line, ∂Φ/∂f_c (0 where f > 0).
    energy : stored energy −Φ* = Σ_bubbles E_bubble (docs/theory.md: Energy).
    iterations, residual, converged : Newton steps, KKT residual
        max|f − clip(f − gap, 0, F_MAX)|, whether residual ≤ tol · max f.

    Derived (computed on first access): ``pairs``, ``x``, ``points``, ``p``,
    ``bubble_energies``, ``wall_loads``, :meth:`centre_forces`.
    """

    geometry: ContactGeometry
    centres: np.ndarray
    forces: np.ndarray
    gaps: np.ndarray
    energy: float
    iterations: int
    residual: float
    converged: bool

    @property
    def pairs(self):
        """(C, 2) contact pairs (m, i); i < 0 is wall −1 − i."""
        return self.geometry.topology.pairs

    @cached_property
    def _side_x(self):
        g, t, f = self.geometry, self.geometry.topology, self.forces
        s, c = t.cpl_sides, t.cpl_contacts
        ns = len(t.side_bubble)
        bulge = (np.bincount(s[:, 0], g.cpl_green * f[c[:, 1]], minlength=ns)
                 + np.bincount(s[:, 1], g.cpl_green * f[c[:, 0]], minlength=ns))
        return mw.self_term(f[t.side_contact]) - bulge

    @cached_property
    def x(self):
        """(C, 2) displacements x_m(c), x_i(c) = s(f_c) − Σ_{c'} G f_c' in R
        (column 1 is 0 for a wall).  docs/theory.md: The displacement law."""
        nb, xs = self.geometry.topology.n_bb, self._side_x
        x = np.zeros((len(self.forces), 2))
        x[:nb, 0], x[:nb, 1], x[nb:, 0] = xs[:nb], xs[nb:2 * nb], xs[2 * nb:]
        return x

    @property
    def points(self):
        """(C, 3) contact points Y_m + (1 + x_m) u_c (R)."""
        g = self.geometry
        return self.centres[self.pairs[:, 0]] + (1.0 + self.x[:, :1]) * g.direction

    @property
    def p(self):
        """(C,) the paper's p: point = p Y_m + (1 − p) Y_i, p = 1 − (1 + x_m)/|Y_m − Y_i|
        (= (1 + x_i)/|Y_m − Y_i| in contact); for a wall Y_i is the foot on the wall."""
        return 1.0 - (1.0 + self.x[:, 0]) / self.geometry.distance

    @property
    def bubble_energies(self):
        """(M,) E_bubble = Σ (f²/8π)[ln(8π/f) − 4/3] + ½ Σ G f f′ per bubble, γR²."""
        g, t, f = self.geometry, self.geometry.topology, self.forces
        c = t.cpl_contacts
        m = t.n_bubbles
        return (np.bincount(t.side_bubble, mw.contact_energy(f[t.side_contact]), minlength=m)
                + np.bincount(t.side_bubble[t.cpl_sides[:, 0]],
                              g.cpl_green * f[c[:, 0]] * f[c[:, 1]], minlength=m))

    @property
    def wall_loads(self):
        """(W,) total normal force each wall carries, γR (= −∂E/∂(wall offset))."""
        t = self.geometry.topology
        return np.bincount(t.wall_index, self.forces[t.n_bb:], minlength=t.n_walls)

    def centre_force_jacobian(self, sparse=False, compiled_kernel=None):
        """dF/dY of the contact-mode centre forces (γR per R), the contact set held fixed.

        Implicit differentiation of the KKT conditions on the loaded contacts A:
        g_A(f, Y) = ∂Φ/∂f_A = 0 gives H_AA df_A = −(∂g_A/∂Y) dY with H the
        Hessian of Φ (diag(−n_c s′) + K), and F_b = −Σ_sides f u_side, so

            dF/dY = ∂F/∂Y|_f − Dᵀ_A H_AA⁻¹ (D_A + f·∂K/∂Y),   D = −∂o/∂Y,

        where ∂u/∂Y_partner = (I − u uᵀ)/d and ∂cos θ/∂Y as in the gradient
        forces.  Unloaded contacts stay unloaded (a touching, unloaded contact
        makes F non-differentiable; this is the derivative on the side where it
        stays open).  Per-bubble walls (a cylinder) enter with the turning of
        their direction, ∂u/∂Y_m = ``wall_turn``, which they must then carry
        (:func:`cylinder_walls` with ``turn=True``); without it they count as
        fixed planes.

        ``sparse=False``: the dense (3M, 3M) array.  ``sparse=True``: the four factors
        ∂F/∂Y|_f, D_A, B_A = D_A + f·∂K/∂Y, H_AA as a
        :class:`ase_bubbles.kernels.jacobian.SparseJacobian` (O(M) memory; H⁻¹ makes the
        matrix itself dense).  ``compiled_kernel`` (default: where numba is installed,
        :data:`ase_bubbles.kernels.compiled.AVAILABLE`): the dense matrix for fixed walls by
        the compiled loops of :func:`ase_bubbles.kernels.compiled.dense_centre_jacobian`
        (the same factors; equal to round-off, tested).
        """
        g, t, f = self.geometry, self.geometry.topology, self.forces
        use_compiled = compiled.AVAILABLE if compiled_kernel is None else bool(compiled_kernel)
        if use_compiled and not compiled.AVAILABLE:
            raise ValueError("compiled_kernel=True needs numba (pip install 'ase_bubbles[fast]')")
        if use_compiled and not sparse and g.wall_turn is None:
            loaded = f > 0
            h_diag = np.zeros(len(f))
            h_diag[loaded] = -t.n_sides[loaded] * mw.self_term_derivative(f[loaded])
            s1, s2 = (np.ascontiguousarray(t.cpl_sides[:, k]) for k in (0, 1))
            return compiled.dense_centre_jacobian(
                t.n_bubbles, f, t.side_bubble, t.side_other, t.side_contact, np.ascontiguousarray(g.side_dir),
                g.side_invd, t.cpl_first, t.cpl_second, s1, s2, g.cpl_cos, mw.green_cos_derivative(g.cpl_cos),
                g.cpl_green, h_diag)
        m3, n_c = 3 * t.n_bubbles, len(f)
        side_dir, invd = g.side_dir, g.side_invd
        sb, so, sc = t.side_bubble, t.side_other, t.side_contact
        loaded = np.flatnonzero(f > 0)
        row_of = np.full(n_c, -1)
        row_of[loaded] = np.arange(len(loaded))
        xyz = np.arange(3)
        # D = −∂o/∂Y: row c, the columns of each side's bubble get −u_side
        d_rows, d_cols, d_vals = [np.repeat(sc, 3)], [(3 * sb[:, None] + xyz).ravel()], [-side_dir.ravel()]
        # B = D + Σ_c' f_c' ∂K_cc'/∂Y over the couplings (s1, s2) on one bubble
        b_rows, b_cols, b_vals = list(d_rows), list(d_cols), list(d_vals)
        s1, s2 = t.cpl_sides[:, 0], t.cpl_sides[:, 1]
        c1, c2 = t.cpl_contacts[:, 0], t.cpl_contacts[:, 1]
        gp = mw.green_cos_derivative(g.cpl_cos)
        u1, u2, cos = side_dir[s1], side_dir[s2], g.cpl_cos[:, None]
        a_o1 = invd[s1][:, None] * (u2 - cos * u1)   # ∂cos θ/∂Y of the partner of side 1
        a_o2 = invd[s2][:, None] * (u1 - cos * u2)   # ... of side 2
        a_b = -(a_o1 + a_o2)                         # ... of the shared bubble
        turn = None
        if g.wall_turn is not None:  # wall directions that turn with their bubble: ∂u/∂Y_m = J
            turn = np.zeros((len(sb), 3, 3))
            turn[2 * t.n_bb:] = g.wall_turn
            a_b = a_b + np.einsum("sij,si->sj", turn[s1], u2) + np.einsum("sij,si->sj", turn[s2], u1)
        for row, other in ((c1, c2), (c2, c1)):
            w = (gp * f[other])[:, None]
            for bubble, value in ((so[s1], a_o1), (so[s2], a_o2), (sb[s1], a_b)):
                b_rows.append(np.repeat(row, 3))
                b_cols.append((3 * bubble[:, None] + xyz).ravel())
                b_vals.append((w * value).ravel())
        # ∂F/∂Y at fixed f: −f (I − u uᵀ)/d (dY_partner − dY_self) per bubble side; −f J for a turning wall
        proj = (np.eye(3)[None] - side_dir[:, :, None] * side_dir[:, None, :]) * (f[sc] * invd)[:, None, None]
        if turn is not None:
            self_block = proj - f[sc][:, None, None] * turn
        else:
            self_block = proj
        a = block_matrix(np.concatenate([sb, sb]), np.concatenate([so, sb]), np.concatenate([-proj, self_block]),
                         t.n_bubbles, sparse)

        def loaded_rows(rows, cols, vals):
            rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
            keep = row_of[rows] >= 0
            return triplet_matrix(row_of[rows[keep]], cols[keep], vals[keep], (len(loaded), m3), sparse)

        if not len(loaded):
            return SparseJacobian(a) if sparse else a
        da, ba = loaded_rows(d_rows, d_cols, d_vals), loaded_rows(b_rows, b_cols, b_vals)
        both = (row_of[c1] >= 0) & (row_of[c2] >= 0)
        r1, r2 = row_of[c1[both]], row_of[c2[both]]
        diag = np.arange(len(loaded))
        hess = triplet_matrix(np.concatenate([r1, r2, diag]), np.concatenate([r2, r1, diag]),
                              np.concatenate([g.cpl_green[both], g.cpl_green[both],
                                              -t.n_sides[loaded] * mw.self_term_derivative(f[loaded])]),
                              (len(loaded), len(loaded)), sparse)
        if sparse:
            return SparseJacobian(a, da, ba, hess)
        return a - da.T @ scipy.linalg.solve(hess, ba, assume_a="pos")

    def centre_forces(self, mode="contact"):
        """(M, 3) forces on the bubble centres, γR.

        mode='contact': the paper's sum of contact forces, f_c along the
        centre line away from the partner (wall: along its normal); Newton's
        third law holds contact by contact.
        mode='gradient': −∇E exactly = the above plus the many-body bending
        term Σ_{pairs on m} G′(cos θ) f f′ ∂cos θ/∂Y (docs/theory.md: Energy).
        """
        g, t = self.geometry, self.geometry.topology
        if mode == "contact" and t.scatter is not None:
            return np.dot(t.scatter, self.forces[:, None] * g.direction)
        fs = self.forces[t.side_contact]
        side_dir = g.side_dir
        vec = -fs[:, None] * side_dir
        idx = t.side_bubble
        if mode == "gradient":
            s1, s2 = t.cpl_sides[:, 0], t.cpl_sides[:, 1]
            w = mw.green_cos_derivative(g.cpl_cos) * fs[s1] * fs[s2]
            u1, u2, c = side_dir[s1], side_dir[s2], g.cpl_cos[:, None]
            invd = g.side_invd
            a = (w * invd[s1])[:, None] * (u2 - c * u1)
            b = (w * invd[s2])[:, None] * (u1 - c * u2)
            idx = np.concatenate([idx, t.side_other[s1], t.side_other[s2], t.side_bubble[s1]])
            vec = np.concatenate([vec, a, b, -(a + b)])
            if g.wall_turn is not None:
                # a wall direction that turns with its bubble: ∂cos θ/∂Y_m = Jᵀ u_other
                turn = np.zeros((len(side_dir), 3, 3))
                turn[2 * t.n_bb:] = g.wall_turn
                tw = (w[:, None] * (np.einsum("sij,si->sj", turn[s1], u2)
                                    + np.einsum("sij,si->sj", turn[s2], u1)))
                idx = np.concatenate([idx, t.side_bubble[s1]])
                vec = np.concatenate([vec, tw])
        elif mode != "contact":
            raise ValueError("mode must be 'contact' or 'gradient'")
        out = np.empty((t.n_bubbles, 3))
        for k in range(3):
            out[:, k] = np.bincount(idx, vec[:, k], minlength=t.n_bubbles)
        return out


def _initial_forces(geom, warm_start):
    """Warm start matched by contact pair; other contacts start from the
    straight-chain inverse f(o/n), exact for a straight chain."""
    t, o = geom.topology, geom.overlap
    if isinstance(warm_start, ContactSolution) and warm_start.geometry.topology is t:
        return warm_start.forces.copy()
    f = np.zeros(len(o))
    have = np.zeros(len(o), dtype=bool)
    if warm_start is not None:
        if isinstance(warm_start, ContactSolution):
            wp, wf = warm_start.pairs, warm_start.forces
        elif isinstance(warm_start, dict):
            wp, wf = list(warm_start.keys()), list(warm_start.values())
        else:
            wp, wf = warm_start
        wp = np.asarray(wp, dtype=np.intp).reshape(-1, 2)
        wf = np.asarray(wf, dtype=float).reshape(-1)
        ok = ((wp[:, 0] >= 0) & (wp[:, 0] < t.n_bubbles) & (wp[:, 1] < t.n_bubbles)
              & (wp[:, 1] >= -t.n_walls))
        wp, wf = wp[ok], wf[ok]
        if len(wp):
            wk = _pair_keys(wp, t.n_bubbles, t.n_walls)
            srt = np.argsort(wk)
            wk, wf = wk[srt], wf[srt]
            k = t.keys
            j = np.minimum(np.searchsorted(wk, k), len(wk) - 1)
            have = wk[j] == k
            f[have] = np.clip(wf[j[have]], 0.0, _F_CAP)
    cold = ~have & (o > 0)
    if cold.any():
        f[cold] = mw.chain_force(np.minimum(o[cold] / t.n_sides[cold], 0.5))
    return f


class _DenseHessian:
    """H = diag(h) + K with dense K; Cholesky (LAPACK potrf) of the free block."""

    def __init__(self, geom, k=None, row_abs=None):
        self.k = geom.coupling_matrix() if k is None else k
        self.row_abs = np.abs(self.k).sum(axis=1) if row_abs is None else row_abs

    def matvec(self, f):
        return np.dot(self.k, f)

    def factor(self, h, free):
        """Solver x = H_FF⁻¹ b (free: index array, None for all), or None if
        H_FF is not positive definite."""
        if free is None:
            hff = self.k.copy()
            hff.flat[::len(hff) + 1] += h
        elif len(free) == 0:  # every contact at its bound (e.g. all unloaded): nothing to solve
            return lambda rhs: np.zeros(0)
        else:
            hff = self.k[free[:, None], free]
            hff.flat[::len(hff) + 1] += h[free]
        c, info = dpotrf(hff, lower=0, clean=0, overwrite_a=1)
        return (lambda rhs: dpotrs(c, rhs)[0]) if info == 0 else None


class _BandHessian:
    """H = diag(h) + K as a band matrix after reverse Cuthill–McKee ordering;
    Cholesky (LAPACK pbtrf).  A line of bubbles has a small bandwidth, so a
    step costs O(C).  Bound contacts are pinned (identity rows)."""

    def __init__(self, geom):
        t = geom.topology
        if t.band is None:
            t.band = _band_structure(t)
        self.perm, self.u, self.diag_at, self.cpl_at = t.band
        c, n = t.cpl_contacts, len(t.pairs)
        self.c1, self.c2, self.g, self.n = c[:, 0], c[:, 1], geom.cpl_green, n
        self.off = np.zeros((self.u + 1) * n)
        self.off[self.cpl_at] = self.g
        ag = np.abs(self.g)
        self.row_abs = np.bincount(self.c1, ag, n) + np.bincount(self.c2, ag, n)

    def matvec(self, f):
        gf2, gf1 = self.g * f[self.c2], self.g * f[self.c1]
        return np.bincount(self.c1, gf2, self.n) + np.bincount(self.c2, gf1, self.n)

    def factor(self, h, free):
        if free is not None and len(free) == 0:
            return lambda rhs: np.zeros(0)
        buf = self.off.copy()
        if free is None:
            buf[self.diag_at] = h
        else:
            pinned = np.ones(self.n, dtype=bool)
            pinned[free] = False
            buf[self.cpl_at[pinned[self.c1] | pinned[self.c2]]] = 0.0
            buf[self.diag_at] = np.where(pinned, 1.0, h)
        ab = buf.reshape((self.u + 1, self.n), order="F")
        c, info = dpbtrf(ab, lower=0, overwrite_ab=1)
        if info != 0:
            return None
        perm, n = self.perm, self.n

        def solve(rhs):
            b = np.zeros(n)
            b[perm if free is None else perm[free]] = rhs
            x = dpbtrs(c, b[:, None], lower=0)[0][:, 0]
            return x[perm] if free is None else x[perm[free]]
        return solve


def _band_structure(t):
    """RCM position of each contact, bandwidth u, and flat (Fortran) indices of
    the diagonal and of each coupling in LAPACK upper band storage."""
    c, n = t.cpl_contacts, len(t.pairs)
    graph = sp.csr_matrix((np.ones(len(c)), (c[:, 0], c[:, 1])), shape=(n, n))
    order = reverse_cuthill_mckee(graph + graph.T, symmetric_mode=True)
    pos = np.empty(n, dtype=np.intp)
    pos[order] = np.arange(n)
    i, j = np.minimum(pos[c[:, 0]], pos[c[:, 1]]), np.maximum(pos[c[:, 0]], pos[c[:, 1]])
    u = int((j - i).max(initial=0))
    # element (row i, column j ≥ i) lives at ab[u + i − j, j]
    return pos, u, u + pos * (u + 1), (u + i - j) + j * (u + 1)


_LN_8PI = math.log(mw.EIGHT_PI)


def _phi_weights(n):
    """The per-contact weights of :class:`_Phi` (they depend on the side counts n only)."""
    wn = n / (24.0 * np.pi)
    return 6.0 * wn, (5.0 - 6.0 * _LN_8PI) * wn, (11.0 - 6.0 * _LN_8PI) * wn, n * _INV_8PI


class _Phi:
    """Φ(f), its gradient (the gaps) and the KKT residual on 0 ≤ f ≤ F_MAX.

    With ℓ = ln f:  n s(f) = n f (5 + 6ℓ − 6 ln 8π)/24π,
    −n s′(f) = −n (11 + 6ℓ − 6 ln 8π)/24π,  n Ŝ(f) = −n f² (ℓ + 1/3 − ln 8π)/8π.
    """

    def __init__(self, o, n, hess, weights=None):
        self.o, self.n, self.hess = o, n, hess
        self.w6, self.w5, self.w11, self.n8 = _phi_weights(n) if weights is None else weights
        self.c3 = 1.0 / 3.0 - _LN_8PI

    def point(self, f):
        lf = np.log(np.maximum(f, _F_FLOOR))
        kf = self.hess.matvec(f)
        g = kf - self.o - f * (self.w5 + self.w6 * lf)
        r = np.maximum.reduce(np.abs(f - _clip(f - g, 0.0, _F_CAP)), initial=0.0)
        return f, lf, kf, g, r

    def value(self, pt):
        f, lf, kf = pt[:3]
        return (0.5 * kf - self.o) @ f - (self.n8 * f * f) @ (lf + self.c3)

    def hess_diag(self, pt):
        return -self.w11 - self.w6 * pt[1]     # −n s′(f), at max(f, floor)

    def third_diag(self, f, free):
        w6 = self.w6 if free is None else self.w6[free]
        return -w6 / np.maximum(f if free is None else f[free], _F_FLOOR)  # −n s″ = −n/4πf


#: Absolute floor of the KKT residual (γR, or R for the gaps): 100 machine epsilons of the O(1)
#: centre distances, the round-off of a gap however small the forces are.
ROUNDOFF = 100 * np.finfo(float).eps


def _newton(phi, f, tol, max_iter):
    """Safeguarded projected Newton (Bertsekas 1982) for min Φ, 0 ≤ f ≤ F_MAX.

    Converged when the KKT residual max|f − clip(f − gap, 0, F_MAX)| ≤ tol·max f + ROUNDOFF
    (the floor: the gaps of barely touching bubbles carry the round-off of their centre distances,
    which no Newton step removes).
    ε-active set: contacts with f ≤ ε and gap > 0 (or at the cap with gap < 0)
    are sent to their bound; Newton on the rest.  A full step is taken if it
    halves the best residual so far, otherwise Armijo backtracking on Φ
    (convex) along the projected path.  Returns (point, steps).
    """
    pt = phi.point(f)
    r_best, hess = pt[4], phi.hess
    for it in range(max_iter):
        f, lf, kf, g, r = pt
        f_max = np.maximum.reduce(f, initial=0.0)
        if r <= tol * f_max + ROUNDOFF:
            return pt, it
        eps = min(r, 1e-3)
        bound = (f <= eps) & (g > 0)
        upper = f_max > _F_CAP - eps
        if upper:
            bound |= (f >= _F_CAP - eps) & (g < 0)
        h = phi.hess_diag(pt)
        if np.logical_or.reduce(bound):
            d = (np.where(g > 0, 0.0, _F_CAP) - f) * bound if upper else -f * bound
            free = np.flatnonzero(~bound)
            rhs = -(g + hess.matvec(d))[free]
        else:
            d, free, rhs = None, None, -g
        shift = 0.0
        while (solve := hess.factor(h + shift if shift else h, free)) is None:
            # Φ not convex here: regularise to get a descent step (the convexity
            # of Φ is certified after convergence, in solve_contacts)
            shift = max(2.0 * shift, 1e-3 * (1.0 + np.abs(h).max()))
            if shift > 1e12:
                raise IllPosedContactsError("contact Hessian cannot be regularised")
        x = solve(rhs)
        # Chebyshev correction with the same factor: Φ is quadratic but for the
        # diagonal Ŝ, so g(f + x) ≈ g + Hx + ½ Ŝ‴ x²; kept only if small
        x2 = solve(-0.5 * phi.third_diag(f, free) * x * x)
        if np.maximum.reduce(np.abs(x2) - 0.5 * np.abs(x), initial=-1.0) <= 0.0:
            x += x2
        if d is None:
            d = x
        else:
            d[free] = x
        new = phi.point(_clip(f + d, 0.0, _F_CAP))
        if new[4] > 0.5 * r_best:
            phi0, alpha = phi.value(pt), 1.0
            while (phi.value(new) > phi0 + 1e-4 * (g @ (new[0] - f)) + 1e-15 * (1.0 + abs(phi0))
                   and alpha > 1e-10):
                alpha *= 0.5
                new = phi.point(_clip(f + alpha * d, 0.0, _F_CAP))
        pt = new
        r_best = min(r_best, pt[4])
    return pt, max_iter


def _convex_up_to(phi, f_max):
    """Whether Φ is convex on the box [0, f_max]^C, i.e. H(f_max) ≻ 0.

    −s′ decreases with f, so H(f) ⪰ H(f_max) on the box; then no other KKT
    point has all forces ≤ f_max.  Gershgorin first, Cholesky if needed.
    """
    h = -phi.w11 - phi.w6 * math.log(f_max)
    if (h > phi.hess.row_abs).all():
        return True
    return phi.hess.factor(h, None) is not None


def _locally_unique(phi, pt, f_max, near_gap):
    """Second-order test at the solution: H ≻ 0 on the loaded and nearly touching contacts.

    Loaded contacts enter with their own curvature −n s′(f_c); unloaded ones
    whose gap is below ``near_gap`` (R) could take load at once and enter at the
    most compliant value, that of f_max.  Contacts with a clear gap cannot
    change a nearby solution, so they are left out: this accepts the strict,
    isolated minimum that a quasi-static path follows even where the global
    box certificate :func:`_convex_up_to` is too conservative (large forces
    with many candidate contacts), and still refuses coincident facets.
    """
    f, gaps = pt[0], pt[3]
    relevant = np.flatnonzero((f > 0) | (gaps < near_gap))
    h = np.where(f > 0, phi.hess_diag(pt), -phi.w11 - phi.w6 * math.log(f_max))
    return phi.hess.factor(h, relevant) is not None


def solve_contacts(centres, walls=(), *, active=None, cutoff=2.5, wall_cutoff=None,
                   warm_start=None, tol=1e-12, max_iter=50, min_angle=np.pi / 6,
                   max_valid_force=mw.F_MAX_MONOTONE, band_threshold=64, near_gap=0.1,
                   bubble_walls=None, compiled_newton=None):
    """Solve the Morse–Witten contact problem exactly (docs/theory.md: The contact problem).

    Minimises Φ(f) (module docstring) over f ≥ 0 by safeguarded projected
    Newton: ε-active set, Cholesky of the Hessian diag(−n_c s′(f_c)) + K
    (dense, or banded after reverse Cuthill–McKee ordering for large
    systems), Chebyshev correction, Armijo backtracking on Φ.  Φ is convex
    while the model is valid, so the answer is unique and independent of the
    warm start.  Lengths in R, forces in γR, energies in γR².

    Parameters
    ----------
    centres : (M, 3) bubble centres in R.
    walls : (W, 2, 3) planes [point, unit inward normal], e.g. :func:`cap_walls`,
        or a prepared :class:`Walls`.
    active, cutoff, wall_cutoff : candidate selection, see :func:`find_contacts`.
        The cutoffs are widened automatically if the bulge bound
        2 + 2 max_m b_m (b_m = |G_min| Σ_{c on m} f_c) shows that a contact
        could lie beyond them.
    warm_start : previous :class:`ContactSolution` (fastest: its topology is
        reused), dict {(m, i): f} or (pairs, forces); other contacts start
        from the chain inverse f(o/n).
    tol : relative KKT tolerance: max|f − clip(f − gap, 0, F_MAX)| ≤ tol · max f
        (forces γR and gaps R are both O(f); relative, so that the hard-sphere
        limit f → 0 is resolved as well).
    max_iter : Newton steps.
    min_angle : smallest angle (rad) between two loaded contacts of a bubble.
        Facets have angular radius ≈ (f/2π)^½; 30° keeps them apart up to f ≈ 0.4
        and is never reached by non-overlapping neighbours (≥ 60°).
    max_valid_force : largest acceptable f (γR); None disables the check.
        The solver always refuses f ≥ F_MAX_MONOTONE, where Φ stops being convex.
    band_threshold : number of candidate contacts above which the banded
        Cholesky is used (a line of bubbles then costs O(M)).
    near_gap : gap (R) below which an unloaded candidate counts as nearly
        touching in the local uniqueness test (see below).
    bubble_walls : :class:`BubbleWalls`, optional; per-bubble planes (a
        cylinder: :func:`cylinder_walls`), walls W, W + 1, ... after ``walls``.
        They enter Φ, the certificates and ``wall_loads`` as any wall.
    compiled_newton : bool or None
        Run the small-system hot path compiled (:mod:`ase_bubbles.kernels.compiled`,
        numba, the same algorithm; the ``fast`` extra): the candidate geometry
        when the warm start's candidate set still holds (flat walls, no
        ``active``, no ``bubble_walls``) and the dense Newton iterations.
        None (default): when numba is installed; False: the numpy reference.
        The banded path is always numpy.

    Returns
    -------
    ContactSolution

    Raises
    ------
    ValueError : NaN/inf input, coincident centres, bad walls.
    IllPosedContactsError : two loaded contacts of a bubble closer than
        min_angle, or neither of two uniqueness certificates holds: Φ convex
        on the whole box [0, max f]^C (global), or the Hessian positive
        definite at the solution on the loaded and nearly touching contacts
        (local: a strict, isolated minimum, the one a quasi-static path
        follows).
    ModelValidityError : a force reaches F_MAX_MONOTONE or exceeds max_valid_force.
    NotConvergedError : tolerance not met in max_iter steps.
    Each ContactSolveError carries ``.result`` (the unconverged/invalid solution).
    """
    w = walls if isinstance(walls, Walls) else Walls(walls)
    wall_cutoff = 0.5 * cutoff if wall_cutoff is None else wall_cutoff
    use_compiled = compiled.AVAILABLE if compiled_newton is None else bool(compiled_newton)
    if use_compiled and not compiled.AVAILABLE:
        raise ValueError("compiled_newton=True needs numba (pip install 'ase_bubbles[fast]')")
    topo = warm_start.geometry.topology if isinstance(warm_start, ContactSolution) else None
    while True:
        geom = None
        if use_compiled and topo is not None and active is None and bubble_walls is None:
            geom, hess = _compiled_geometry(centres, w, cutoff, wall_cutoff, topo, band_threshold)
        if geom is None:
            geom = _candidates(centres, w, active, cutoff, wall_cutoff, topo, bubble_walls)
            hess = (_BandHessian if len(geom.topology.pairs) > band_threshold else _DenseHessian)(geom)
        t = geom.topology
        if t.phi_weights is None:
            t.phi_weights = _phi_weights(t.n_sides)
        phi = _Phi(geom.overlap, t.n_sides, hess, t.phi_weights)
        f0 = _initial_forces(geom, warm_start)
        if use_compiled and isinstance(hess, _DenseHessian):
            *pt, it, status, phi_min = compiled.dense_newton(hess.k, phi.o, phi.w5, phi.w6, phi.w11, phi.n8,
                                                             phi.c3, f0, tol, max_iter, _F_FLOOR, _F_CAP)
            if status == compiled.NOT_REGULARISABLE:
                raise IllPosedContactsError("contact Hessian cannot be regularised")
        else:
            pt, it = _newton(phi, f0, tol, max_iter)
            phi_min = None
        f = pt[0]
        b = -mw.GREEN_MIN * np.bincount(t.side_bubble, f[t.side_contact],
                                        minlength=t.n_bubbles).max(initial=0.0)
        if 2.0 + 2.0 * b < cutoff and 1.0 + b < wall_cutoff:
            break
        cutoff = max(cutoff, 2.0 + 2.0 * b + 0.1)
        wall_cutoff = max(wall_cutoff, 1.0 + b + 0.05)
        warm_start, topo = (t.pairs, f), None

    res = float(pt[4])
    f_max = f.max(initial=0.0)
    result = ContactSolution(geometry=geom, centres=np.asarray(centres, dtype=float),
                             forces=f, gaps=pt[3],
                             energy=-float(phi.value(pt) if phi_min is None else phi_min),
                             iterations=it, residual=res, converged=res <= tol * f_max + ROUNDOFF)
    close = geom.cpl_cos > math.cos(min_angle)
    if close.any():
        c = t.cpl_contacts
        close &= (f[c[:, 0]] > 0) & (f[c[:, 1]] > 0)
        if close.any():
            j = np.flatnonzero(close)[0]
            raise IllPosedContactsError(
                f"loaded contacts {t.pairs[c[j, 0]].tolist()} and {t.pairs[c[j, 1]].tolist()} "
                f"are {np.degrees(np.arccos(geom.cpl_cos[j])):.3g} deg apart on one bubble "
                f"(min_angle {np.degrees(min_angle):.3g} deg)", result)
    if not result.converged:
        raise NotConvergedError(f"KKT residual {res:.3g} > tol * max f + round-off = {tol * f_max + ROUNDOFF:.3g} "
                                f"after {it} Newton steps", result)
    if f_max >= _F_CAP * (1.0 - 1e-12):
        raise ModelValidityError(
            f"a contact force reached F_MAX_MONOTONE = {_F_CAP:.4g} gamma*R: the overlap "
            "is too large for the Morse-Witten model", result)
    if f_max > 0 and not _convex_up_to(phi, f_max) and not _locally_unique(phi, pt, f_max, near_gap):
        raise IllPosedContactsError(
            f"the contact Hessian is not positive definite at max f = {f_max:.3g} gamma*R: the "
            "contact problem has no unique solution (facets too close, or forces too large)", result)
    if max_valid_force is not None and f_max > max_valid_force:
        raise ModelValidityError(f"max contact force {f_max:.4g} gamma*R exceeds "
                                 f"max_valid_force = {max_valid_force:.4g}", result)
    return result
