"""The source paper's iterative Morse–Witten scheme (seed paper §3.2), as a reference mode.

Pure numpy/scipy, arrays in, arrays out.  Units: radius R = 1 (lengths in R),
forces in γR, energies in γR², trap constant k in γR/R (the dimensionless k/γ).

This is a deliberately faithful re-implementation of what the paper describes,
kept as a baseline for the exact contact solve of :mod:`.contacts`:

* Variables are the bubble centres Y_m and, for every bubble–bubble contact
  (m, i), the contact point p Y_m + (1 − p) Y_i (a new contact starts at
  p = 1/2).  A bubble–wall contact lies on the cap, at the bubble's radial
  coordinate; its force is along the cap normal.
* Displacements from the geometry: x_mi = (1 − p)|Y_m − Y_i| − 1,
  x_im = p|Y_m − Y_i| − 1, x_mw = h_m − 1 (h = centre-to-cap distance).
  Initial contacts are the overlaps of the spheres (|Y_m − Y_i| < 2, h < 1).
* For every bubble, the corrected Eq. (1) (docs/theory.md: The displacement law)
  x_mi = s(f_mi) − Σ_{j≠i} G(θ_ij) f_mj is inverted for its contact forces with
  ``scipy.optimize.root(method='hybr')`` (MINPACK's Powell hybrid / dog-leg
  method, as in the paper), warm-started from the previous iteration.  s is
  continued to f < 0 as an odd function, s(−f) = −s(f) (still decreasing), so
  that a separating contact shows up as a negative force instead of a failed
  inversion.
* Eq. (1) does not enforce Newton's third law, f_mi = f_im: each contact point
  is moved along its centre line by ``contact_step``·(f_mi − f_im), towards the
  side with the smaller force.
* Each centre moves in proportion to its net force (the contact forces along the
  centre-to-contact directions, pushing it away from its contacts, plus the
  trap −k r_perp), with damping: v ← (1 − damping) v + step·F, Y ← Y + v
  (damping = 1 is plain proportional motion), the momentum being dropped
  whenever the total power Σ F·v turns negative.  The paper gives no numbers;
  the defaults below are measured.
* Contacts are checked only along the centre lines of nearby bubbles (and the cap
  normals): one is created when the surface gap along that line, bulge of the
  bubbles' other contacts included, closes (gap < 0); a bubble–bubble contact
  is removed when its force would be negative (f_mi + f_im < 0), a wall contact
  when f < 0.
* Equilibrium: |net force| < threshold on every bubble (default 1e-8 γR, the
  paper's), |f_mi − f_im| < threshold on every contact, all forces ≥ 0 and no
  contact to create.

One iteration inverts Eq. (1) once, at the current centres and contact points,
then moves contact points and centres simultaneously from the same forces (the
paper's text re-sums the forces after moving the contact points and before
moving the centres; merging the two sums into the next iteration's inversion
changes the path, not the fixed point).

At a converged state every bubble satisfies Eq. (1) with f_mi = f_im, which is
exactly the contact problem that :func:`.contacts.solve_contacts` solves in one
go (docs/theory.md: The contact problem), and the centres balance the paper's force (the sum of
contact forces; ``centre_forces(mode='contact')`` there, not −∇E).

Contact convention (as in :mod:`.contacts`): ``pairs[c] = (m, i)``; i ≥ 0 is a
bubble with m < i, i = −1 the cap at z = 0, i = −2 the cap at z = L.
Bubble–bubble contacts come first, in lexicographic order, then cap contacts by
bubble.

References: the seed paper, §3.2; Morse & Witten 1993, Europhys. Lett. 22, 549;
docs/theory.md: Analytic results.
"""

from dataclasses import dataclass

import numpy as np
from scipy.optimize import root

from . import morse_witten as mw
from .neighbours import candidate_pairs

#: Measured defaults (tests/test_paper_scheme.py; M = 10 compressions L/D = 10 → 9 in
#: steps of 0.05 with k/γ = 0.1, 0.4, 1, and k/γ = 0.4 on to L/D = 6, all converged;
#: 4–5 bubble clusters).  step = 0.15–0.2 converges a straight chain faster but
#: ends in limit cycles (contacts switching on and off) in those compressions;
#: damping 0.02 with restarts beats 0.05–0.2 by 1.3–2× on the soft buckled modes.
#: Linear stability needs roughly step, contact_step ≲ −s′(f) ≈ 0.2 at f ≈ 0.3 γR,
#: so larger forces may need smaller steps (an unstable run ends flagged, not wrong).
DEFAULT_STEP = 0.1            # R per γR: centre displacement per unit net force
DEFAULT_CONTACT_STEP = 0.1    # R per γR: contact-point displacement per unit f_mi − f_im
DEFAULT_DAMPING = 0.02        # 1 − momentum of the centre motion
DEFAULT_MAX_ITER = 20000

_COS_MAX = 1.0 - 1e-12       # keeps G finite for (ill-posed) coincident directions
_INNER_TOL = 1e-12           # residual of Eq. (1) (R) accepted from the inversion;
                             # f errors ≈ 3× that, ≪ the threshold (scaled below 1e-8)
_P_MIN, _P_MAX = 0.01, 0.99   # contact points stay strictly between the centres


class PaperSchemeNotConverged(RuntimeError):
    """Raised by :meth:`PaperSchemeResult.check`; ``.result`` holds the result."""

    def __init__(self, message, result=None):
        super().__init__(message)
        self.result = result


@dataclass
class PaperSchemeResult:
    """State reached by :func:`relax_paper_scheme` (R units, forces γR).

    Attributes
    ----------
    centres : (M, 3) bubble centres.
    length : cap separation L; caps at z = 0 and z = L.
    k : trap constant (γR/R).
    pairs : (C, 2) contacts (m, i): i ≥ 0 bubble (m < i), −1 cap z = 0, −2 cap z = L.
    f_mi, f_im : (C,) the force on either side of each contact from the
        per-bubble inversion of Eq. (1) (for a cap contact f_im = f_mi, the cap's
        reaction).
    p : (C,) contact point p Y_m + (1 − p) Y_i; 0 for a cap contact (the point is
        on the cap, Y_i read as the foot of Y_m on the cap).
    x_mi, x_im : (C,) displacements of the two sides (R; x_im = 0 at a cap).
    net_forces : (M, 3) net force on each centre (contacts + trap).
    cap_forces : (2,) total normal force on the caps at z = 0 and z = L.
    energy : stored energy Σ_m E_bubble(f_m·) + Σ ½ k r_perp² (docs/theory.md: Energy), γR².
    iterations : iterations performed (inversions of Eq. (1) for all bubbles).
    converged : equilibrium reached to ``threshold``.
    status : 'converged', 'max_iter', 'diverged', 'model_invalid' (a force beyond
        F_MAX_MONOTONE), 'ill_posed' (two contacts of a bubble closer than
        min_angle) or 'inversion_failed'.  For anything but 'converged' the
        fields hold the last finite state, not an equilibrium.
    max_net_force, max_mismatch : max |net force|, max |f_mi − f_im|.
    n_created, n_removed : contacts created / removed during the relaxation.
    """

    centres: np.ndarray
    length: float
    k: float
    pairs: np.ndarray
    f_mi: np.ndarray
    f_im: np.ndarray
    p: np.ndarray
    x_mi: np.ndarray
    x_im: np.ndarray
    net_forces: np.ndarray
    cap_forces: np.ndarray
    energy: float
    iterations: int
    converged: bool
    status: str
    threshold: float
    max_net_force: float
    max_mismatch: float
    n_created: int = 0
    n_removed: int = 0
    message: str = ""

    @property
    def forces(self):
        """(C,) contact forces ½(f_mi + f_im) (equal to the threshold at convergence)."""
        return 0.5 * (self.f_mi + self.f_im)

    def check(self):
        """Return self if converged, else raise :class:`PaperSchemeNotConverged`."""
        if not self.converged:
            raise PaperSchemeNotConverged(
                f"paper scheme: {self.status} after {self.iterations} iterations "
                f"(max |F| = {self.max_net_force:.3g}, max |f_mi - f_im| = "
                f"{self.max_mismatch:.3g}, threshold {self.threshold:.3g}) {self.message}",
                self)
        return self


# --------------------------------------------------------------------------
# Eq. (1) with s continued as an odd function


def invert_bubble(x, directions, f0=None, tol=_INNER_TOL):
    """Forces f (γR) of one bubble from its displacements x (R), Eq. (1).

    Solves x_i = s(f_i) − Σ_{j≠i} G(θ_ij) f_j with ``scipy.optimize.root``
    (method='hybr', analytic Jacobian diag(s′) − G), s continued oddly to f < 0
    (s′ is even; |f| is floored at 1e-300 so that s′(0) = −inf stays finite).
    ``directions`` (n, 3) unit vectors from the centre to the contacts; ``f0``
    warm start (default: the straight-chain inverse of −x).

    Returns (f, residual, success): residual = max |Eq. (1) − x| in R.
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(directions, dtype=float)
    g = mw.green_cos(np.minimum(u @ u.T, _COS_MAX))
    np.fill_diagonal(g, 0.0)
    if f0 is None:
        f0 = _chain_guess(x)
    return _invert(x, g, np.asarray(f0, dtype=float), tol)


def _chain_guess(x):
    d = np.clip(-np.asarray(x, dtype=float), 0.0, 0.5)
    return np.maximum(mw.chain_force(d), 1e-6)


def _invert(x, g, f0, tol):
    n = len(x)
    diag = slice(None, None, n + 1)

    def fun(f):
        return np.sign(f) * mw.self_term(np.abs(f)) - g @ f - x

    def jac(f):
        j = -g
        j.flat[diag] = mw.self_term_derivative(np.maximum(np.abs(f), 1e-300))
        return j

    r0 = np.abs(fun(f0)).max()
    if r0 <= tol:
        return f0, r0, True
    best = (f0, r0)
    # warm start first; then a tighter MINPACK tolerance; then the chain guess
    for attempt, xtol in ((0, 1e-10), (1, 1e-15), (2, 1e-15)):
        start = f0 if attempt == 0 else best[0] if attempt == 1 else _chain_guess(x)
        sol = root(fun, start, jac=jac, method="hybr", options=dict(xtol=xtol))
        f = sol.x
        if not np.all(np.isfinite(f)):
            continue
        r = np.abs(fun(f)).max()
        if r < best[1]:
            best = (f, r)
        if r <= tol:
            return f, r, True
    return best[0], best[1], False


# --------------------------------------------------------------------------
# state


class _State:
    """Contacts of the paper scheme: bubble–bubble (m, i, p) and cap (m, w)."""

    def __init__(self, n_bubbles):
        self.n = n_bubbles
        self.bm = np.zeros(0, dtype=np.intp)
        self.bi = np.zeros(0, dtype=np.intp)
        self.p = np.zeros(0)
        self.fm = np.zeros(0)       # side m
        self.fi = np.zeros(0)       # side i
        self.wm = np.zeros(0, dtype=np.intp)
        self.ww = np.zeros(0, dtype=np.intp)   # 0: cap z = 0, 1: cap z = L
        self.fw = np.zeros(0)
        self._groups = None

    def copy(self):
        s = _State(self.n)
        for a in ("bm", "bi", "p", "fm", "fi", "wm", "ww", "fw"):
            setattr(s, a, getattr(self, a).copy())
        return s

    def sort(self):
        o = np.lexsort((self.bi, self.bm))
        self.bm, self.bi, self.p, self.fm, self.fi = (
            self.bm[o], self.bi[o], self.p[o], self.fm[o], self.fi[o])
        o = np.lexsort((self.ww, self.wm))
        self.wm, self.ww, self.fw = self.wm[o], self.ww[o], self.fw[o]
        self._groups = None

    def keep(self, kb, kw):
        self.bm, self.bi, self.p, self.fm, self.fi = (
            self.bm[kb], self.bi[kb], self.p[kb], self.fm[kb], self.fi[kb])
        self.wm, self.ww, self.fw = self.wm[kw], self.ww[kw], self.fw[kw]
        self._groups = None

    def add(self, bm, bi, fb, wm, ww, fw):
        self.bm = np.concatenate([self.bm, bm])
        self.bi = np.concatenate([self.bi, bi])
        self.p = np.concatenate([self.p, np.full(len(bm), 0.5)])
        self.fm = np.concatenate([self.fm, fb])
        self.fi = np.concatenate([self.fi, fb])
        self.wm = np.concatenate([self.wm, wm])
        self.ww = np.concatenate([self.ww, ww])
        self.fw = np.concatenate([self.fw, fw])
        self.sort()

    @property
    def side_bubble(self):
        return np.concatenate([self.bm, self.bi, self.wm])

    @property
    def side_force(self):
        return np.concatenate([self.fm, self.fi, self.fw])

    def set_side_force(self, f):
        nb = len(self.bm)
        self.fm, self.fi, self.fw = f[:nb].copy(), f[nb:2 * nb].copy(), f[2 * nb:].copy()

    @property
    def groups(self):
        """Side indices of each bubble (list of arrays, empty for no contact)."""
        if self._groups is None:
            sb = self.side_bubble
            order = np.argsort(sb, kind="stable")
            ends = np.cumsum(np.bincount(sb, minlength=self.n))
            self._groups = np.split(order, ends[:-1])
        return self._groups


def _geometry(y, length, st):
    """Per side: direction from its bubble to the contact (S, 3) and x (S,)."""
    diff = y[st.bi] - y[st.bm]
    d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    u = diff / d[:, None] if len(d) else np.zeros((0, 3))
    h = np.where(st.ww == 0, y[st.wm, 2], length - y[st.wm, 2])
    uw = np.zeros((len(st.wm), 3))
    uw[:, 2] = np.where(st.ww == 0, -1.0, 1.0)
    dirs = np.concatenate([u, -u, uw])
    x = np.concatenate([(1.0 - st.p) * d - 1.0, st.p * d - 1.0, h - 1.0])
    return dirs, x, d


def _bulge(y, groups, dirs, f, m, v):
    """Outward displacement −Σ_j G(θ) f_mj of bubble m in direction v (unit)."""
    s = groups[m]
    if len(s) == 0:
        return 0.0
    c = np.minimum(dirs[s] @ v, _COS_MAX)
    return float(-(mw.green_cos(c) * f[s]).sum())


def _find_new(y, length, st, dirs, f, cutoff):
    """Non-contacts whose gap along the centre line (or cap normal) is < 0."""
    groups = st.groups
    sb = st.side_bubble
    load = np.bincount(sb, np.abs(f), minlength=st.n) if len(sb) else np.zeros(st.n)
    bmax = -mw.GREEN_MIN * load.max(initial=0.0)
    cut = max(cutoff, 2.0 + 2.0 * bmax + 0.1)
    i, j, vec, dist = candidate_pairs(y, cut)
    have = set(zip(st.bm.tolist(), st.bi.tolist()))
    new_b, gap_b = [], []
    for a, b, v, d in zip(i.tolist(), j.tolist(), vec, dist):
        if (a, b) in have:
            continue
        u = v / d
        gap = d - 2.0 - _bulge(y, groups, dirs, f, a, u) - _bulge(y, groups, dirs, f, b, -u)
        if gap < 0.0:
            new_b.append((a, b))
            gap_b.append(gap)
    haw = set(zip(st.wm.tolist(), st.ww.tolist()))
    new_w, gap_w = [], []
    for w, h in ((0, y[:, 2]), (1, length - y[:, 2])):
        nz = np.array([0.0, 0.0, -1.0 if w == 0 else 1.0])
        for m in np.flatnonzero(h < 1.0 + bmax + 0.05).tolist():
            if (m, w) in haw:
                continue
            gap = h[m] - 1.0 - _bulge(y, groups, dirs, f, m, nz)
            if gap < 0.0:
                new_w.append((m, w))
                gap_w.append(gap)
    return new_b, np.array(gap_b), new_w, np.array(gap_w)


def _validate(centres, length, k):
    y = np.array(centres, dtype=float)
    if y.ndim != 2 or y.shape[1] != 3 or len(y) < 1:
        raise ValueError("centres must be an (M, 3) array with M >= 1")
    if not np.all(np.isfinite(y)):
        raise ValueError("centres must be finite")
    length = float(length)
    k = float(k)
    if not np.isfinite(length) or length <= 0.0:
        raise ValueError("length must be finite and positive (R units)")
    if not np.isfinite(k) or k < 0.0:
        raise ValueError("k must be finite and >= 0")
    if np.any(y[:, 2] <= 0.0) or np.any(y[:, 2] >= length):
        raise ValueError("every centre must lie strictly between the caps 0 < z < L")
    if len(y) > 1:
        _, _, _, dist = candidate_pairs(y, 1e-6)
        if len(dist):
            raise ValueError("coincident bubble centres")
    return y, length, k


def _initial_state(y, length, p0):
    """Sphere overlaps, with p (and forces) from p0 where given."""
    m = len(y)
    st = _State(m)
    i, j, _, d = candidate_pairs(y, 2.0)
    known_p, known_f = {}, {}
    if isinstance(p0, PaperSchemeResult):
        for (a, b), p, fa, fb in zip(p0.pairs.tolist(), p0.p, p0.f_mi, p0.f_im):
            known_p[(a, b)] = p
            known_f[(a, b)] = (fa, fb)
    elif p0 is not None:
        known_p = {tuple(int(v) for v in key): float(val) for key, val in dict(p0).items()}
    # overlapping spheres, plus the contacts of a previous result (they may be
    # held by the bulge at |Y_m - Y_i| > 2)
    pairs = set(zip(i.tolist(), j.tolist()))
    pairs |= {key for key in known_f if key[1] >= 0 and key[1] < m and key[0] < key[1]}
    walls = {(a, 0) for a in np.flatnonzero(y[:, 2] < 1.0).tolist()}
    walls |= {(a, 1) for a in np.flatnonzero(length - y[:, 2] < 1.0).tolist()}
    walls |= {(key[0], -1 - key[1]) for key in known_f if key[1] in (-1, -2) and key[0] < m}
    bb = sorted(pairs)
    st.bm = np.array([a for a, _ in bb], dtype=np.intp)
    st.bi = np.array([b for _, b in bb], dtype=np.intp)
    st.p = np.array([np.clip(known_p.get(key, 0.5), _P_MIN, _P_MAX) for key in bb])
    wl = sorted(walls)
    st.wm = np.array([a for a, _ in wl], dtype=np.intp)
    st.ww = np.array([w for _, w in wl], dtype=np.intp)
    dirs, x, _ = _geometry(y, length, st)
    guess = _chain_guess(x)
    nb = len(bb)
    f = guess.copy()
    for c, key in enumerate(bb):
        if key in known_f:
            f[c], f[nb + c] = known_f[key]
    for c, (a, w) in enumerate(wl):
        key = (a, -1 - w)
        if key in known_f:
            f[2 * nb + c] = known_f[key][0]
    st.set_side_force(f)
    st.sort()
    return st


def relax_paper_scheme(centres, length, k, p0=None, threshold=1e-8, max_iter=DEFAULT_MAX_ITER,
                       step=DEFAULT_STEP, contact_step=DEFAULT_CONTACT_STEP,
                       damping=DEFAULT_DAMPING, restart=True,
                       cutoff=2.5, min_angle=np.pi / 6,
                       max_valid_force=mw.F_MAX_MONOTONE):
    """Relax M Morse–Witten bubbles between caps with the paper's iteration (§3.2).

    Parameters
    ----------
    centres : (M, 3) initial centres, R; caps at z = 0 and z = ``length`` (R).
    k : trap constant in γR/R (= k/γ); trap force −k (x, y, 0).
    p0 : contact points to start from: None (all p = ½), a dict {(m, i): p}, or
        a previous :class:`PaperSchemeResult` (its p, its contacts and its
        forces as warm start: the paper's continuation).  Initial contacts are
        the sphere overlaps (plus the previous result's contacts).
    threshold : equilibrium threshold on |net force| and |f_mi − f_im|, γR.
    max_iter : iterations before giving up with ``converged=False, status='max_iter'``.
    step : centre displacement per unit net force, R/(γR).
    contact_step : contact-point displacement along the centre line per unit
        f_mi − f_im, R/(γR).
    damping : the centre motion is v ← (1 − damping) v + step·F; 1 = no momentum.
    restart : drop the momentum (v = 0) whenever Σ F·v < 0, i.e. when the
        centres start to overshoot (prevents oscillations near equilibrium).
    cutoff : centre distance (R) within which bubbles are "nearby" for the contact
        check (widened automatically to 2 + 2·max bulge).
    min_angle : smallest angle between two contacts of one bubble (G → ∞ at 0);
        closer contacts stop the relaxation with status 'ill_posed'.
    max_valid_force : largest force (γR) accepted; beyond it status 'model_invalid'.

    Returns
    -------
    PaperSchemeResult (never NaN: on failure the last finite state, flagged).
    """
    y, length, k = _validate(centres, length, k)
    if not (threshold > 0 and step > 0 and contact_step >= 0 and 0 < damping <= 1):
        raise ValueError("need threshold > 0, step > 0, contact_step >= 0, 0 < damping <= 1")
    st = _initial_state(y, length, p0)
    v = np.zeros_like(y)
    cos_min_angle = np.cos(min_angle)
    inner_tol = min(_INNER_TOL, 1e-4 * threshold)
    n_created = n_removed = 0
    status, message = "max_iter", ""
    last = (y.copy(), st.copy(), 0)      # last finite state

    for it in range(max_iter + 1):
        dirs, x, d = _geometry(y, length, st)
        f = st.side_force
        for g_idx in st.groups:
            if len(g_idx) == 0:
                continue
            u = dirs[g_idx]
            c = u @ u.T
            np.fill_diagonal(c, -1.0)
            if c.max() > cos_min_angle:
                status = "ill_posed"
                message = "two contacts of one bubble closer than min_angle"
                break
            g = mw.green_cos(np.minimum(c, _COS_MAX))
            np.fill_diagonal(g, 0.0)
            fg, r, success = _invert(x[g_idx], g, f[g_idx], inner_tol)
            if not success and r > 1e-10:
                status = "inversion_failed"
                message = f"Eq. (1) inversion residual {r:.3g}"
                break
            f[g_idx] = fg
        if status != "max_iter":
            break
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(y))):
            status, message = "diverged", "non-finite state"
            break
        st.set_side_force(f)
        last = (y.copy(), st.copy(), it)
        if np.abs(f).max(initial=0.0) > max_valid_force:
            status = "model_invalid"
            message = f"a contact force exceeds {max_valid_force:.4g} gamma*R"
            break

        net = _net_forces(y, k, st, dirs)
        mismatch = st.fm - st.fi
        fnet = np.sqrt(np.einsum("ij,ij->i", net, net)).max()
        fmis = np.abs(mismatch).max(initial=0.0)
        neg_b = st.fm + st.fi < 0.0
        neg_w = st.fw < 0.0
        new_b, gap_b, new_w, gap_w = _find_new(y, length, st, dirs, f, cutoff)
        changed = neg_b.any() or neg_w.any() or bool(new_b) or bool(new_w)
        if fnet < threshold and fmis < threshold and not changed:
            status = "converged"
            break
        if it == max_iter:
            break

        # move contact points and centres from the same forces
        st.p = np.clip(st.p - contact_step * mismatch / d, _P_MIN, _P_MAX)
        if restart and np.einsum("ij,ij->", net, v) < 0.0:
            v[:] = 0.0     # moving against the force: drop the momentum
        v = (1.0 - damping) * v + step * net
        y = y + v
        # keep centres strictly between the caps (never reached with sane steps)
        y[:, 2] = np.clip(y[:, 2], 1e-6, length - 1e-6)

        if changed:
            n_removed += int(neg_b.sum() + neg_w.sum())
            st.keep(~neg_b, ~neg_w)
            if new_b or new_w:
                n_created += len(new_b) + len(new_w)
                fb = _chain_guess(0.5 * gap_b) if new_b else np.zeros(0)
                fw = _chain_guess(gap_w) if new_w else np.zeros(0)
                st.add(np.array([a for a, _ in new_b], dtype=np.intp),
                       np.array([b for _, b in new_b], dtype=np.intp), fb,
                       np.array([a for a, _ in new_w], dtype=np.intp),
                       np.array([w for _, w in new_w], dtype=np.intp), fw)

    y, st, it = last
    return _result(y, length, k, st, it, status == "converged", status, threshold,
                   n_created, n_removed, message)


_TRAP_MASK = np.array([1.0, 1.0, 0.0])


def _net_forces(y, k, st, dirs):
    """Contact forces along the centre-to-contact directions (pushing the centre
    away) plus the trap −k r_perp, (M, 3) γR."""
    f, sb = st.side_force, st.side_bubble
    net = -k * y * _TRAP_MASK
    for a in range(3):
        net[:, a] -= np.bincount(sb, f * dirs[:, a], minlength=len(y))
    return net


def _result(y, length, k, st, it, converged, status, threshold, n_created, n_removed,
            message):
    dirs, x, _ = _geometry(y, length, st)
    net = _net_forces(y, k, st, dirs)
    nb, nw = len(st.bm), len(st.wm)
    pairs = np.empty((nb + nw, 2), dtype=np.intp)
    pairs[:nb, 0], pairs[:nb, 1] = st.bm, st.bi
    pairs[nb:, 0], pairs[nb:, 1] = st.wm, -1 - st.ww
    f = st.side_force
    cap = np.bincount(st.ww, st.fw, minlength=2).astype(float)
    energy = 0.5 * k * float(np.einsum("ij,ij->", y[:, :2], y[:, :2]))
    for g_idx in st.groups:
        if len(g_idx):
            energy += mw.bubble_energy(np.maximum(f[g_idx], 0.0), dirs[g_idx])
    return PaperSchemeResult(
        centres=y, length=length, k=k, pairs=pairs,
        f_mi=np.concatenate([st.fm, st.fw]), f_im=np.concatenate([st.fi, st.fw]),
        p=np.concatenate([st.p, np.zeros(nw)]),
        x_mi=np.concatenate([x[:nb], x[2 * nb:]]),
        x_im=np.concatenate([x[nb:2 * nb], np.zeros(nw)]),
        net_forces=net, cap_forces=cap, energy=float(energy), iterations=int(it),
        converged=bool(converged), status=status, threshold=float(threshold),
        max_net_force=float(np.sqrt(np.einsum("ij,ij->i", net, net)).max()),
        max_mismatch=float(np.abs(st.fm - st.fi).max(initial=0.0)),
        n_created=n_created, n_removed=n_removed, message=message)


def straight_chain(n_bubbles, length):
    """M centres evenly spaced on the axis between caps at 0 and L (R units)."""
    z = (2.0 * np.arange(n_bubbles) + 1.0) * length / (2.0 * n_bubbles)
    return np.c_[np.zeros(n_bubbles), np.zeros(n_bubbles), z]


def compress_paper_scheme(n_bubbles, k, lengths, *, jitter=0.0, seed=None, symmetric=True,
                          stop_on_failure=True, **relax_kwargs):
    """The paper's compression protocol: straight chain, then shorten L step by step.

    The first relaxation starts from a straight chain evenly spaced between caps
    at ``lengths[0]`` (R); each later L starts from the previous equilibrium
    (centres, contacts, p and forces as warm start).  The caps are simply moved,
    never the bubbles rescaled: "the change in compression due to the new
    position of the hard walls is experienced at first by the outermost
    bubbles".  With ``symmetric`` both caps move by ΔL/2 (the configuration is
    translated rigidly by ΔL/2 along z, so that the cap at z = 0 stays at 0);
    otherwise only the cap at z = L moves.

    jitter : rms transverse displacement (R, Gaussian, ``seed``) added to every
        bubble at the start of each relaxation.  0 (default) is the protocol from
        an exactly straight chain, which then stays straight by symmetry even
        past its buckling threshold (a saddle, docs/theory.md: Hard cases); a small jitter
        (e.g. 1e-3) lets the chain buckle where the straight chain is unstable.

    Returns the list of :class:`PaperSchemeResult`, one per length; with
    ``stop_on_failure`` it ends at the first unconverged relaxation (included).
    ``relax_kwargs`` go to :func:`relax_paper_scheme`.
    """
    lengths = [float(v) for v in lengths]
    rng = np.random.default_rng(seed)
    results, prev, l_prev = [], None, None
    for length in lengths:
        if prev is None:
            y = straight_chain(n_bubbles, length)
        else:
            y = prev.centres.copy()
            if symmetric:
                y[:, 2] += 0.5 * (length - l_prev)
        if jitter:
            y[:, :2] += jitter * rng.standard_normal((n_bubbles, 2))
        res = relax_paper_scheme(y, length, k, p0=prev, **relax_kwargs)
        results.append(res)
        if stop_on_failure and not res.converged:
            break
        prev, l_prev = res, length
    return results
