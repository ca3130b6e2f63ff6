"""Optional compiled (numba) form of the small-system hot path of :mod:`ase_bubbles.kernels.contacts`.

The numpy solver stays the reference: these are the same computations,
step for step — the candidate geometry of a known candidate set
(:func:`ase_bubbles.kernels.contacts._candidates` with a reused topology) and
the projected Newton with the dense Hessian
(:func:`ase_bubbles.kernels.contacts._newton`) — written as loops, so that a
small contact problem (tens of contacts, a 3-D packing of ten bubbles) costs
a few microseconds instead of some hundred numpy calls.  Only the Cholesky factorisation differs (a plain
loop instead of LAPACK's), so results agree to round-off; the tests compare
the two.  Installed with the ``fast`` extra (``pip install "ase_bubbles[fast]"``);
without numba, or with the environment variable ``ASE_BUBBLES_COMPILED=0``,
:data:`AVAILABLE` is False and the numpy path runs.

Units as in :mod:`ase_bubbles.kernels.contacts`: forces γR, lengths R.
"""

import importlib.util
import math
import os

import numpy as np

#: Whether the compiled path can run (numba installed, not disabled).  numba itself is imported,
#: and the functions compiled (or loaded from numba's disk cache), at the first call only, so
#: that importing ase_bubbles for soft spheres does not pay for it.
AVAILABLE = os.environ.get("ASE_BUBBLES_COMPILED", "1") != "0" and importlib.util.find_spec("numba") is not None

#: Status codes of :func:`dense_newton` besides "converged" (0).
NOT_CONVERGED, NOT_REGULARISABLE = 1, 2


def _point(k, o, w5, w6, f, f_floor, f_cap, lf, kf, g):
    """Fill ln f, K f and the gaps g at f; return the KKT residual (loops of contacts._Phi.point)."""
    n = len(f)
    r = 0.0
    for i in range(n):
        lf[i] = math.log(max(f[i], f_floor))
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += k[i, j] * f[j]
        kf[i] = s
        g[i] = s - o[i] - f[i] * (w5[i] + w6[i] * lf[i])
        p = min(max(f[i] - g[i], 0.0), f_cap)
        r = max(r, abs(f[i] - p))
    return r


def _value(o, n8, c3, f, lf, kf):
    """Φ at a point (contacts._Phi.value)."""
    v = 0.0
    for i in range(len(f)):
        v += (0.5 * kf[i] - o[i]) * f[i] - n8[i] * f[i] * f[i] * (lf[i] + c3)
    return v


def _cholesky(a):
    """In-place lower Cholesky factor of the symmetric ``a``; False if not positive definite."""
    n = a.shape[0]
    for j in range(n):
        s = a[j, j]
        for p in range(j):
            s -= a[j, p] * a[j, p]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        a[j, j] = d
        for i in range(j + 1, n):
            s = a[i, j]
            for p in range(j):
                s -= a[i, p] * a[j, p]
            a[i, j] = s / d
    return True


def _cho_solve(c, b):
    """x = (C Cᵀ)⁻¹ b for the lower factor C."""
    n = len(b)
    x = b.copy()
    for i in range(n):
        s = x[i]
        for p in range(i):
            s -= c[i, p] * x[p]
        x[i] = s / c[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for p in range(i + 1, n):
            s -= c[p, i] * x[p]
        x[i] = s / c[i, i]
    return x


#: The residual floor of :data:`ase_bubbles.kernels.contacts.ROUNDOFF` (a compile-time constant here).
ROUNDOFF = 100 * np.finfo(np.float64).eps


def _dense_newton(k, o, w5, w6, w11, n8, c3, f0, tol, max_iter, f_floor, f_cap):
    """contacts._newton with the dense Hessian diag(h) + K, as loops.

    Returns ``(f, lf, kf, g, residual, steps, status, Φ(f))``; status 0,
    NOT_CONVERGED (max_iter reached: the caller reports it) or NOT_REGULARISABLE.
    """
    n = len(f0)
    f = f0.copy()
    lf, kf, g = np.empty(n), np.empty(n), np.empty(n)
    r = _point(k, o, w5, w6, f, f_floor, f_cap, lf, kf, g)
    r_best = r
    nf, nlf, nkf, ng = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    d, h = np.empty(n), np.empty(n)
    bound = np.zeros(n, dtype=np.bool_)
    for it in range(max_iter):
        f_max = 0.0
        for i in range(n):
            f_max = max(f_max, f[i])
        if r <= tol * f_max + ROUNDOFF:
            return f, lf, kf, g, r, it, 0, _value(o, n8, c3, f, lf, kf)
        eps = min(r, 1e-3)
        upper = f_max > f_cap - eps
        n_bound = 0
        h_abs = 0.0
        for i in range(n):
            bound[i] = f[i] <= eps and g[i] > 0.0
            if upper and f[i] >= f_cap - eps and g[i] < 0.0:
                bound[i] = True
            if bound[i]:
                n_bound += 1
            h[i] = -w11[i] - w6[i] * lf[i]
            h_abs = max(h_abs, abs(h[i]))
        free = np.empty(n - n_bound, dtype=np.int64)
        m = 0
        for i in range(n):
            if bound[i]:
                d[i] = ((0.0 if g[i] > 0.0 else f_cap) - f[i]) if upper else -f[i]
            else:
                d[i] = 0.0
                free[m] = i
                m += 1
        rhs = np.empty(m)
        for a in range(m):
            i = free[a]
            s = g[i]
            if n_bound:
                for j in range(n):
                    s += k[i, j] * d[j]
            rhs[a] = -s
        shift = 0.0
        c = np.empty((m, m))
        while True:
            for a in range(m):
                for b in range(m):
                    c[a, b] = k[free[a], free[b]]
                c[a, a] += h[free[a]] + shift
            if _cholesky(c):
                break
            shift = max(2.0 * shift, 1e-3 * (1.0 + h_abs))
            if shift > 1e12:
                return f, lf, kf, g, r, it, NOT_REGULARISABLE, 0.0
        x = _cho_solve(c, rhs)
        t = np.empty(m)
        for a in range(m):
            t[a] = 0.5 * w6[free[a]] / max(f[free[a]], f_floor) * x[a] * x[a]  # −½ (−n s″) x²
        x2 = _cho_solve(c, t)
        worst = -1.0
        for a in range(m):
            worst = max(worst, abs(x2[a]) - 0.5 * abs(x[a]))
        if worst <= 0.0:
            for a in range(m):
                x[a] += x2[a]
        for a in range(m):
            d[free[a]] = x[a]
        for i in range(n):
            nf[i] = min(max(f[i] + d[i], 0.0), f_cap)
        nr = _point(k, o, w5, w6, nf, f_floor, f_cap, nlf, nkf, ng)
        if nr > 0.5 * r_best:
            phi0 = _value(o, n8, c3, f, lf, kf)
            alpha = 1.0
            while alpha > 1e-10:
                slope = 0.0
                for i in range(n):
                    slope += g[i] * (nf[i] - f[i])
                if _value(o, n8, c3, nf, nlf, nkf) <= phi0 + 1e-4 * slope + 1e-15 * (1.0 + abs(phi0)):
                    break
                alpha *= 0.5
                for i in range(n):
                    nf[i] = min(max(f[i] + alpha * d[i], 0.0), f_cap)
                nr = _point(k, o, w5, w6, nf, f_floor, f_cap, nlf, nkf, ng)
        f, nf = nf, f
        lf, nlf = nlf, lf
        kf, nkf = nkf, kf
        g, ng = ng, g
        r = nr
        r_best = min(r_best, r)
    return f, lf, kf, g, r, max_iter, NOT_CONVERGED, _value(o, n8, c3, f, lf, kf)


def _dense_geometry(y, a, b, keep, sel, normals_t, offsets, wmask, wm, ww, wall_dirs, cut2, wall_cut,
                    c1, c2, sign, n_sides, cos_max):
    """The candidate geometry of a known candidate set (contacts._candidates with a reused topology).

    Checks first that the candidate set is the one recorded (``keep`` over the
    pairs ``a``, ``b``; ``wmask`` over bubbles × walls); returns ``ok = False``
    if not (or for coincident centres), and the caller searches afresh.
    Else fills distance, direction, overlap, cos θ and G(θ) of the couplings,
    the dense coupling matrix K and its absolute row sums.
    """
    m_bub, n_walls = y.shape[0], offsets.shape[0]
    nb, nw = sel.shape[0], wm.shape[0]
    n = nb + nw
    distance, direction = np.empty(n), np.empty((n, 3))
    overlap = np.empty(n)
    cos, green = np.empty(len(c1)), np.empty(len(c1))
    k, row_abs = np.zeros((n, n)), np.zeros(n)
    for p in range(a.shape[0]):
        dx, dy, dz = y[b[p], 0] - y[a[p], 0], y[b[p], 1] - y[a[p], 1], y[b[p], 2] - y[a[p], 2]
        d2 = dx * dx + dy * dy + dz * dz
        if d2 < 1e-18 or (d2 < cut2) != keep[p]:
            return False, distance, direction, overlap, cos, green, k, row_abs
    for m in range(m_bub):
        for w in range(n_walls):
            h = y[m, 0] * normals_t[0, w] + y[m, 1] * normals_t[1, w] + y[m, 2] * normals_t[2, w] - offsets[w]
            if (h < wall_cut) != wmask[m, w]:
                return False, distance, direction, overlap, cos, green, k, row_abs
    for q in range(nb):
        p = sel[q]
        d = 0.0
        for e in range(3):
            direction[q, e] = y[b[p], e] - y[a[p], e]
            d += direction[q, e] * direction[q, e]
        d = math.sqrt(d)
        distance[q] = d
        for e in range(3):
            direction[q, e] /= d
    for q in range(nw):
        m, w = wm[q], ww[q]
        distance[nb + q] = (y[m, 0] * normals_t[0, w] + y[m, 1] * normals_t[1, w]
                            + y[m, 2] * normals_t[2, w] - offsets[w])
        for e in range(3):
            direction[nb + q, e] = wall_dirs[w, e]
    for i in range(n):
        overlap[i] = n_sides[i] - distance[i]
    for q in range(len(c1)):
        i, j = c1[q], c2[q]
        c = sign[q] * (direction[i, 0] * direction[j, 0] + direction[i, 1] * direction[j, 1]
                       + direction[i, 2] * direction[j, 2])
        c = min(c, cos_max)
        cos[q] = c
        g = (0.5 + c * (4.0 / 3.0 + math.log(0.5 - 0.5 * c))) * (-0.25 / math.pi)  # morse_witten.green_cos_open
        green[q] = g
        k[i, j] = g
        k[j, i] = g
        row_abs[i] += abs(g)
        row_abs[j] += abs(g)
    return True, distance, direction, overlap, cos, green, k, row_abs


def _dense_centre_jacobian(m, f, sb, so, sc, side_dir, invd, c1, c2, s1, s2, cpl_cos, gp, green, h_diag):
    """dF/dY (3M, 3M) of the contact-mode centre forces, the contact set held fixed, for fixed walls
    (contacts.ContactSolution.centre_force_jacobian, dense): A − Dᵀ H⁻¹ B, with the four factors
    filled by loops over the sides and the couplings.  ``gp`` is G′(cos θ) of the couplings and
    ``h_diag`` the diagonal −n_c s′(f_c) of H on every contact (read on the loaded ones only)."""
    n_c = f.shape[0]
    row_of = np.full(n_c, -1)
    n_loaded = 0
    for c in range(n_c):
        if f[c] > 0.0:
            row_of[c] = n_loaded
            n_loaded += 1
    a = np.zeros((3 * m, 3 * m))
    d = np.zeros((n_loaded, 3 * m))
    b = np.zeros((n_loaded, 3 * m))
    for s in range(sb.shape[0]):
        w = f[sc[s]] * invd[s]
        i, j = sb[s], so[s]
        for x in range(3):
            for y in range(3):
                value = w * ((1.0 if x == y else 0.0) - side_dir[s, x] * side_dir[s, y])
                a[3 * i + x, 3 * j + y] -= value
                a[3 * i + x, 3 * i + y] += value
        r = row_of[sc[s]]
        if r >= 0:
            for x in range(3):
                d[r, 3 * i + x] -= side_dir[s, x]
                b[r, 3 * i + x] -= side_dir[s, x]
    h = np.zeros((n_loaded, n_loaded))
    for q in range(c1.shape[0]):
        t1, t2 = s1[q], s2[q]
        r1, r2 = row_of[c1[q]], row_of[c2[q]]
        for row, other in ((r1, c2[q]), (r2, c1[q])):
            if row < 0:
                continue
            w = gp[q] * f[other]
            for x in range(3):
                o1 = invd[t1] * (side_dir[t2, x] - cpl_cos[q] * side_dir[t1, x])  # ∂cos θ/∂Y, partner of side 1
                o2 = invd[t2] * (side_dir[t1, x] - cpl_cos[q] * side_dir[t2, x])  # ... partner of side 2
                b[row, 3 * so[t1] + x] += w * o1
                b[row, 3 * so[t2] + x] += w * o2
                b[row, 3 * sb[t1] + x] -= w * (o1 + o2)  # ... the shared bubble
        if r1 >= 0 and r2 >= 0:
            h[r1, r2] += green[q]
            h[r2, r1] += green[q]
    for c in range(n_c):
        if row_of[c] >= 0:
            h[row_of[c], row_of[c]] += h_diag[c]
    if n_loaded == 0:
        return a
    return a - d.T @ np.linalg.solve(h, b)


_JITTED = {}


def _jitted():
    """The compiled functions, built on first use (the helpers first: numba binds them by name)."""
    if not _JITTED:
        from numba import njit

        global _point, _value, _cholesky, _cho_solve
        _point, _value = njit(cache=True)(_point), njit(cache=True)(_value)
        _cholesky, _cho_solve = njit(cache=True)(_cholesky), njit(cache=True)(_cho_solve)
        _JITTED["newton"] = njit(cache=True)(_dense_newton)
        _JITTED["geometry"] = njit(cache=True)(_dense_geometry)
        _JITTED["jacobian"] = njit(cache=True)(_dense_centre_jacobian)
    return _JITTED


def dense_newton(*args):
    """Compiled :func:`_dense_newton`."""
    return (_JITTED or _jitted())["newton"](*args)


def dense_geometry(*args):
    """Compiled :func:`_dense_geometry`."""
    return (_JITTED or _jitted())["geometry"](*args)


def dense_centre_jacobian(*args):
    """Compiled :func:`_dense_centre_jacobian`."""
    return (_JITTED or _jitted())["jacobian"](*args)
