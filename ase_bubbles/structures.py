"""Recognise the structure of a line of bubbles from its contact graph and geometry.

Units: lengths in bubble diameters D (positions and L read directly as L/D),
angles in radians.

Method (source paper §3.3: "homogeneous structures in which all bubbles, except
the ones in contact with a hard wall, are in the same environment";
docs/structures.md: Naming a structure)
---------------------------------------------------------------------------

1. **Contacts.**  Taken from ``contacts`` when given (the calculator's list),
   else from distances: bubbles i, j touch if |Y_i − Y_j| < D (1 + contact_tol);
   a bubble touches the lower cap if z < 1/2 + cap_tol, the upper one if
   z > L − 1/2 − cap_tol.
2. **Layers.**  Bubbles sorted by z are cut into layers wherever consecutive
   heights differ by more than ``layer_tol``: pairs for 2-2-0 and 4-2-2,
   triples for 3-3-0.  The single-bubble patterns (chain, zipper, helix) use
   the z order itself (every bubble its own layer), so that two consecutive
   bubbles at nearly equal height, as in a strongly buckled chain, do not
   merge.
3. **End layers and core.**  The end layers are those up to the highest layer
   holding a bubble on the lower cap, and from the lowest layer holding one on
   the upper cap; the core is everything in between.
4. **Pattern.**  Each pattern is a layer size m and the multiset of layer
   offsets of a bubble's neighbours:

   =======  ===  ============================================
   1-1-0    m=1  ±1 (straight or buckled chain)
   2-1-1    m=1  ±1, ±2 (zipper, twisted zipper)
   3-2-1    m=1  ±1, ±2, ±3 (Boerdijk–Coxeter helix)
   2-2-0    m=2  0 (partner), ±1 twice (5 contacts)
   4-2-2    m=2  ±1 twice, ±2 once (6 contacts); optionally 0 once
   3-3-0    m=3  0 twice, ±1 twice (6 contacts)
   =======  ===  ============================================

   The optional partner contact of 4-2-2 (``ClassifierParams.closed_dimers_422``,
   on by default; checked for core bubbles, in (b) and (c) below) is a *closed
   dimer*: the two bubbles of a layer touch.  It is
   what the trap does to a compressed four-pillar of N = 10 (five layers):
   relaxed Morse–Witten (k/γ = 0.4) and soft-sphere (k/k_b = 0.1) sweeps give,
   for L ≲ 2.95, layers rotated by 90° at gaps 0.49–0.50 with every pillar
   (±2) and ±1 contact of 4-2-2, the end and middle layers pulled in to radius
   ≈ 0.50 so that their partners touch, layers 1 and 3 pushed out to ≈ 0.65
   (ideal: all at √(3/8) ≈ 0.61, partners √(3/2) apart).  Both ends and the
   middle cannot be closed with uniform open layers in between, so for N = 10
   this alternation is the four-pillar structure the sweeps reach (the paper's
   "2-2-0-B morphs into 4-2-2"); the pillar contacts, absent from 2-2-0, keep
   it distinct from 2-2-0-B.  A dimer that is closed *and* touches layers ±1
   and ±2 cannot repeat in every layer (the ±1 contacts would overlap by
   ~13 %), so the option admits no uniform structure other than 4-2-2.

   A structure is homogeneous in a pattern if one of these holds (tried in
   this order; the checked layers must have size m):

   a. every bubble has the pattern, truncated at the chain ends -- the end
      bubbles join it (``ends_in_pattern = True``);
   b. every core bubble has it, counting all its contacts, truncated at the
      chain ends -- the paper's rule, end bubbles exempt;
   c. every core bubble has it among core bubbles, truncated at the core ends
      -- end bubbles off the pattern that also take contacts from their
      neighbours, e.g. on the axis touching the end dimer (2-2-0-A).

   In (b) and (c) at least one checked bubble must show the complete
   (untruncated) pattern, so a short core cannot hide missing contacts; (a)
   also accepts a whole chain shorter than that.  With N = 10 or 12 this means
   that 4-2-2 and 3-3-0 are found through (a) or (b) only.

   "-B" variants rest on each cap with two or more bubbles (``cap_bubbles``),
   "-A" (and plain 3-2-1) with one.  For 2-2-0 this is the paper's "the two
   bubbles at the end also adhere to it": the end dimers sit on the caps
   (2-2-0-B) instead of a single bubble on the axis (2-2-0-A).  The paper does
   not define the ends of its 3-2-1 and 3-2-1-B; this package's soft-sphere
   sweeps (N = 12) show 3-2-1 after 2-2-0-A with one bubble on each cap and
   3-2-1-B after 2-2-0-B with a touching pair on each cap, so the same rule is
   used (the uniform helix of Table A1, one bubble per cap, is '3-2-1').
   Whether the end bubbles also follow the pattern is reported separately
   (``ends_in_pattern``).
5. **Geometry.**  1-1-0 is 'straight' if every bubble is within
   ``straight_tol`` of the axis, else 'buckled'.  A 2-1-1 contact pattern is

   * 'twisted zipper' if it is *chiral*: the core (the bubbles outside the end
     layers, in z order) is cut into a lower and an upper half (the middle bond
     of an odd number in both), and the mean rotation per bubble of the
     zig-zag direction (``half_twists``) has the same sign in both halves and
     exceeds ``twist_tol`` in each -- the zig-zag turns one way all along the
     chain;
   * else 'zipper' if the line is planar (planarity ≤ ``planarity_tol``);
   * else 'inhomogeneous', described as a non-planar zipper without a
     uniform twist: the compressed zipper transforming towards 2-2-0 from its
     ends (source paper §3.3).

   Why chirality: the paper contrasts the soft-sphere *twisting* of the zipper
   with the Morse–Witten "gradual transformation of the compressed zipper
   into the tetrahedral structure 2-2-0-A", which starts "at each end".  In
   this package's sweeps both go through the same local motion -- pairs of
   the zig-zag turn against each other until they are the 90°-rotated dimers
   of 2-2-0 -- and they differ in its sense.  N = 10 Morse–Witten
   (k/γ = 0.4, ΔL = 0.05) first turns one end only (5.60–5.50 D, half twists
   0.00 and 0.10–0.14 rad), then the other end the opposite way (5.45–5.20 D,
   e.g. −0.19 and +0.19 rad at 5.40): an achiral distortion with a flat
   middle, the same for every seed of the initial perturbation.  Soft
   spheres (k/k_b = 0.1) turn both ends the same way, the middle following
   (5.60–5.00 D, half twists of one sign, 0.04–0.76 rad): a twisted zig-zag.
   A mean twist alone cannot tell these apart: one turned end, or two ends
   turned unequally in opposite senses, give net twists of 0.05–0.25 rad
   per bubble.
   4-2-2 and 3-3-0 are told apart by their layer size (pairs, triples) and
   offsets.
6. **Doublet.**  Not homogeneous, but recognised: consecutive bubbles (z order)
   all touch, the only other contacts are (r, r+2) and (r+1, r+3) -- one rhombus
   of 4 bubbles -- and the line is planar.
7. Anything else is 'inhomogeneous', with a short ``description``: a partially
   closed zipper (chain plus i±2 contacts), a chain with gaps, or a mixture of
   local environments (each bubble's own layer-offset multiset compared with the
   untruncated patterns).

Planarity is the RMS distance of the centres from the best-fitting plane that
contains the axis (smallest singular value of the transverse coordinates over
√N).  Twist is the mean rotation per bubble of the transverse direction along z:
each layer's orientation is arg Σ (x + iy)^p over its bubbles (p = 2 for layers
of one or two, p = m for m ≥ 3), and twist = arg Σ conj(w_k) w_{k+1} / (p m)
over consecutive layers of the commonest size m whose bubbles are off the axis
(the transverse direction is an undirected line, so a planar zig-zag has twist
0; the range is (−π/(p m), π/(p m)]).  For the achiral layered structures
(2-2-0, 4-2-2, 3-3-0) consecutive layers turn by exactly half the orientation
period, so their twist sits at ±π/(p m) with a meaningless sign.  The half
twists are the same mean over the consecutive core bubbles (z order, p = 2,
both off the axis) of each half of the core.
"""

from collections import Counter
from dataclasses import dataclass, field, replace
from typing import Optional

import numpy as np

from .kernels.neighbours import candidate_pairs
from .recent import Recent
from .validation import check_no_coincident, check_number, check_positions

#: Every label :func:`classify` can return.
LABELS = ("straight", "buckled", "doublet", "zipper", "twisted zipper", "2-2-0-A", "2-2-0-B",
          "3-2-1", "3-2-1-B", "4-2-2", "3-3-0", "inhomogeneous")

#: Phyllotactic patterns: notation -> (layer size m, {layer offset: number of contacts}).
PATTERNS = {
    "3-3-0": (3, {0: 2, -1: 2, 1: 2}),
    "4-2-2": (2, {-2: 1, -1: 2, 1: 2, 2: 1}),
    "2-2-0": (2, {0: 1, -1: 2, 1: 2}),
    "3-2-1": (1, {-3: 1, -2: 1, -1: 1, 1: 1, 2: 1, 3: 1}),
    "2-1-1": (1, {-2: 1, -1: 1, 1: 1, 2: 1}),
    "1-1-0": (1, {-1: 1, 1: 1}),
}

#: Contacts a pattern may have on top of its own: notation -> {layer offset: at most this many}
#: (used only with ``ClassifierParams.closed_dimers_422``): the partner of a closed 4-2-2 dimer.
OPTIONAL = {"4-2-2": {0: 1}}

_NAMES = {
    "2-1-1": "zipper", "2-2-0": "tetrahedral 2-2-0", "3-2-1": "three-spiral 3-2-1 (Boerdijk–Coxeter helix)",
    "4-2-2": "four-pillar 4-2-2", "3-3-0": "layered triangular 3-3-0",
}


@dataclass(frozen=True)
class ClassifierParams:
    """Thresholds of :func:`classify` (lengths in D, angles in rad).

    Attributes
    ----------
    contact_tol : float
        Bubbles i, j touch if |Y_i − Y_j| < D (1 + contact_tol) (default 0.005:
        absorbs rounding of exact hard-sphere contacts and Morse–Witten contacts
        that form just beyond D).  Soft spheres touch only if they overlap: use
        0, or pass the calculator's pairs, for their exact contact set; relaxed
        soft chains near a transition have gaps of 0.4–1.5 % that a larger
        tolerance would count as contacts.
    cap_tol : float
        A bubble touches a cap if its centre is closer than 1/2 + cap_tol (D)
        to it (default 0.005).
    layer_tol : float
        Heights closer than this (D) belong to one layer (default 0.15, well
        below the smallest single-bubble spacing, 1/√10 ≈ 0.32 of 3-2-1).
    straight_tol : float
        Largest distance from the axis (D) of any bubble of a straight chain
        (default 0.01).
    planarity_tol : float
        RMS distance (D) from the best plane through the axis below which the
        line is planar (default 0.02).
    twist_tol : float
        Mean rotation per bubble (rad) that each half of a 2-1-1 core must
        exceed, in one common sense, for a twisted zipper (default 0.02; see
        the module notes, step 5).
    closed_dimers_422 : bool
        Let a core dimer of 4-2-2 also touch its partner (a closed dimer, the
        squeezed N = 10 four-pillar of the module notes) (default True).
        False: 4-2-2 needs exactly its six contacts, as in the hard-sphere
        packing.
    """

    contact_tol: float = 0.005
    cap_tol: float = 0.005
    layer_tol: float = 0.15
    straight_tol: float = 0.01
    planarity_tol: float = 0.02
    twist_tol: float = 0.02
    closed_dimers_422: bool = True

    def __post_init__(self):
        for name in ("contact_tol", "cap_tol", "straight_tol", "planarity_tol", "twist_tol"):
            check_number(f"ClassifierParams.{name}", getattr(self, name), low=0.0)
        check_number("ClassifierParams.layer_tol (D)", self.layer_tol, low=0.0)
        if not isinstance(self.closed_dimers_422, (bool, np.bool_)):
            raise ValueError(f"ClassifierParams.closed_dimers_422 must be True or False, "
                             f"got {self.closed_dimers_422!r}")


_DEFAULT_PARAMS = ClassifierParams()


@dataclass
class Classification:
    """Result of :func:`classify`.  Per-bubble arrays are in the input order; lengths in D.

    Attributes
    ----------
    label : str
        One of :data:`LABELS`.
    notation : str
        Phyllotactic notation ('1-1-0', '2-1-1', '2-2-0', '3-2-1', '4-2-2',
        '3-3-0') or '' (buckled, doublet, inhomogeneous).
    homogeneous : bool
        One of the paper's homogeneous structures: every core bubble has the
        pattern's environment (the doublet and a non-planar zipper without a
        uniform twist are not).
    description : str
        Short text, e.g. 'partially closed zipper (4 of 8 zipped)'.
    bubble_contacts, cap_contacts : (N,) int arrays
        Bubble–bubble and bubble–cap contacts (0, 1 or 2) of each bubble.
    middle_contacts : int
        Bubble–bubble contacts in the middle section (source paper, Table 1):
        the largest number over the bubbles of the central layer (odd number
        of layers) or the two central layers (even number).
    pairs : (P, 2) int array
        Touching bubble pairs (i < j) used.
    order : (N,) int array
        Bubble indices sorted by z.
    layer : (N,) int array
        Layer index of each bubble (0 at the lower cap).
    layer_sizes : tuple of int
        Bubbles per layer.
    core : (N,) bool array
        Bubbles outside the end layers.
    environment : tuple of str
        Notation whose untruncated pattern each bubble has, or ''.
    ends_in_pattern : bool or None
        The pattern holds for all bubbles including the end layers (None: no pattern).
    cap_bubbles : (int, int)
        Bubbles touching the lower and the upper cap.
    n_zipped : int
        Bubbles touching the bubble two places away in z order (i±2 contacts).
    planarity : float
        RMS distance of the centres from the best plane through the axis (D).
    max_transverse, transverse_rms : float
        Largest and RMS distance of the centres from the axis (D).
    twist : float
        Mean rotation of the transverse direction per bubble (rad); 0 if no
        two consecutive layers are off the axis.
    max_local_twist : float
        Largest |rotation| per bubble between two consecutive layers (rad):
        large with ``twist`` ≈ 0 when two parts twist in opposite senses.
    half_twists : (float, float)
        Mean rotation per bubble (rad) of the zig-zag direction over the lower
        and the upper half of the core, bubble by bubble in z order (module
        notes); (0, 0) with fewer than two such rotations.  Same sign and
        both above ``twist_tol``: chiral (twisted zipper).
    closed_dimers : int
        Core layers of two bubbles that touch each other (4-2-2 only, else 0).
    length : float
        Cap separation used (D): ``L``, or inferred as the z span plus 1.
    params : ClassifierParams
    """

    label: str
    notation: str
    homogeneous: bool
    description: str
    bubble_contacts: np.ndarray
    cap_contacts: np.ndarray
    middle_contacts: int
    pairs: np.ndarray
    order: np.ndarray
    layer: np.ndarray
    layer_sizes: tuple
    core: np.ndarray
    environment: tuple
    ends_in_pattern: Optional[bool]
    cap_bubbles: tuple
    n_zipped: int
    planarity: float
    max_transverse: float
    transverse_rms: float
    twist: float
    max_local_twist: float
    half_twists: tuple
    closed_dimers: int
    length: float
    params: ClassifierParams = field(repr=False)
    #: What the contact graph and the layering alone decide (internal, :func:`_topology`; reused by
    #: :func:`ase_bubbles.local_structure.local_labels`, which looks at the same contacts).
    topology: Optional["_Topology"] = field(default=None, repr=False, compare=False)


def _contacts_from_list(contacts, z, z_mid, n):
    """Bubble pairs (i < j) and cap contacts (N, 2) from a list of pairs, j < 0 = a cap.

    The cap of an entry is the one nearer to the bubble.  Returns ``caps=None``
    if the list has no cap entries.  The pairs come sorted lexicographically,
    each once.
    """
    arr = np.asarray(contacts) if len(contacts) else np.zeros((0, 2), dtype=int)
    if arr.dtype.kind not in "iu":  # integers (a calculator's pairs) need no check; anything else must be whole
        arr = np.asarray(arr, dtype=float)
        if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
            raise ValueError("contacts must be integer pairs (i, j); j < 0 means a cap")
    arr = arr.reshape(-1, 2).astype(int, copy=False)
    if len(arr) and arr.max() >= n:
        raise ValueError(f"contacts: bubble index out of range for N = {n}")
    neg = arr < 0
    cap_rows = neg[:, 0] | neg[:, 1]
    if (neg[:, 0] & neg[:, 1]).any():
        raise ValueError("contacts: a pair needs at least one bubble index >= 0")
    bub = arr[~cap_rows]
    first, second = bub[:, 0], bub[:, 1]
    if (first == second).any():
        raise ValueError("contacts: a bubble cannot touch itself")
    # unique sorted pairs: (i, j) with 0 <= i < j < n sort lexicographically as the key i n + j
    key = np.sort(np.minimum(first, second) * n + np.maximum(first, second))
    key = np.concatenate((key[:1], key[1:][key[1:] != key[:-1]]))  # np.unique's result, without its front end
    pairs = np.empty((len(key), 2), dtype=key.dtype)
    np.floor_divide(key, n, out=pairs[:, 0])
    np.remainder(key, n, out=pairs[:, 1])
    if not cap_rows.any():
        return pairs, None
    caps = np.zeros((n, 2), dtype=int)
    b = np.where(neg[:, 0], arr[:, 1], arr[:, 0])[cap_rows]
    caps[b, (z[b] > z_mid).astype(int)] = 1
    return pairs, caps


def _layers(zs, tol):
    """Layer index of each height in sorted order ``zs``: a new layer after every gap > tol."""
    return np.concatenate([[0], np.cumsum(np.diff(zs) > tol)]).astype(int)


#: Largest layer offset of any pattern: the contact histograms hold offsets −R..R.
_REACH = max(max(offsets) for _, offsets in PATTERNS.values())
_WIDTH = 2 * _REACH + 1
_OFFSETS = np.arange(-_REACH, _REACH + 1)
_TABLES = {}


def _pattern_tables(closed_dimers):
    """Per pattern (in :data:`PATTERNS` order): names, layer sizes, and the contacts each offset
    −R..R needs (``low``) and may have on top (``extra``, :data:`OPTIONAL`), as (P, 2R + 1) arrays."""
    key = bool(closed_dimers)
    if key not in _TABLES:
        names = list(PATTERNS)
        low = np.zeros((len(names), _WIDTH), dtype=int)
        extra = np.zeros((len(names), _WIDTH), dtype=int)
        for row, name in enumerate(names):
            for off, c in PATTERNS[name][1].items():
                low[row, off + _REACH] = c
            for off, c in (OPTIONAL.get(name, {}) if key else {}).items():
                extra[row, off + _REACH] = c
        sizes = np.array([PATTERNS[name][0] for name in names])
        for a in (low, extra, sizes):
            a.setflags(write=False)
        _TABLES[key] = (names, sizes, low, extra)
    return _TABLES[key]


class _Histogram:
    """Contact layer offsets of every bubble under one layering (O(N + P) arrays).

    ``counts[k, d + R]``: contacts of bubble k with a bubble d layers away, |d| ≤ R;
    the rarer contacts farther away are listed (``far_src``: the bubble,
    ``far_layer``: its partner's layer).  ``src, dst``: both directions of every
    touching pair; ``layer`` (N,), ``sizes``: the layering; ``tables``:
    :func:`_pattern_tables`.  What :meth:`fits` finds is kept, for the several
    windows :func:`_find_pattern` asks about.
    """

    def __init__(self, src, dst, layer, sizes, tables):
        n = len(layer)
        self.layer, self.sizes, self.tables = layer, np.asarray(sizes), tables
        d = layer[dst] - layer[src]
        near = np.abs(d) <= _REACH
        self.counts = np.bincount(src[near] * _WIDTH + (d[near] + _REACH), minlength=n * _WIDTH).reshape(n, _WIDTH)
        self.far_src, self.far_layer = src[~near], layer[dst[~near]]
        self.far = np.bincount(self.far_src, minlength=n)
        self._fits, self._off_size = {}, {}

    def off_size(self, m):
        """Prefix counts (a list, one more than the layers) of the layers whose size is not m."""
        if m not in self._off_size:
            self._off_size[m] = [0] + np.cumsum(self.sizes != m).tolist()
        return self._off_size[m]

    def window_mask(self, a, b):
        """(N, 2R + 1) bool: the layer at each offset of each bubble lies in layers a..b."""
        target = self.layer[:, None] + _OFFSETS
        return (target >= a) & (target <= b)

    def fits(self, rows, a, b, with_extra):
        """Which bubbles have pattern rows[r] counting only contacts with layers a..b (the pattern
        truncated to them), plus at most its optional contacts if ``with_extra``: per pattern, the
        prefix counts over the layers (a list of len(sizes) + 1) of the bubbles that do not."""
        key = (tuple(rows), a, b, with_extra)
        if key not in self._fits:
            _, _, low, extra = self.tables
            inside = self.window_mask(a, b)
            got = np.where(inside, self.counts, 0)[None]
            want = np.where(inside[None], low[list(rows)][:, None, :], 0)
            top = want + (np.where(inside[None], extra[list(rows)][:, None, :], 0) if with_extra else 0)
            far = np.bincount(self.far_src[(self.far_layer >= a) & (self.far_layer <= b)], minlength=len(self.layer))
            ok = np.all((got >= want) & (got <= top), axis=2) & (far == 0)[None]
            # prefix counts over the layers of the bubbles that do not fit, one list per pattern
            n_layers = len(self.sizes)
            bad = np.bincount((np.arange(len(rows))[:, None] * n_layers + self.layer[None, :]).ravel(),
                              (~ok).ravel(), len(rows) * n_layers).reshape(len(rows), n_layers)
            self._fits[key] = np.concatenate([np.zeros((len(rows), 1)), np.cumsum(bad, axis=1)], axis=1).tolist()
        return self._fits[key]


def _histograms(pairs, by_rank, by_height, params):
    """:class:`_Histogram` of the z-order (rank) and of the height layering."""
    pairs = np.asarray(pairs, dtype=int).reshape(-1, 2)
    src = np.concatenate([pairs[:, 0], pairs[:, 1]])
    dst = np.concatenate([pairs[:, 1], pairs[:, 0]])
    tables = _pattern_tables(params.closed_dimers_422)
    return [_Histogram(src, dst, np.asarray(lay), sizes, tables) for lay, sizes in (by_rank[:2], by_height[:2])]


def _match(pattern, hist, lo, hi, window, complete=True, extra=False):
    """Do all bubbles in layers lo..hi have ``pattern``, counting contacts inside ``window``?

    ``window = (a, b)``: only contacts with layers a..b count and the pattern is
    truncated to them.  Layers lo..hi must all have the pattern's size, and
    (if ``complete``) one of them must see its complete pattern inside the
    window; else the window need only span reach + 1 layers.  ``extra``:
    allow the pattern's optional contacts (:data:`OPTIONAL`) on top.
    ``hist``: the :class:`_Histogram` of the pattern's layering.
    """
    m, offsets = PATTERNS[pattern]
    reach = max(offsets)
    a, b = window
    off_size = hist.off_size(m)
    if lo > hi or off_size[hi + 1] - off_size[lo] > 0:
        return False
    if (max(lo, a + reach) > min(hi, b - reach)) if complete else (b - a < reach):
        return False
    names = hist.tables[0]
    group = [i for i, name in enumerate(names) if PATTERNS[name][0] == m]
    bad = hist.fits(group, a, b, extra)[group.index(names.index(pattern))]
    return bad[hi + 1] - bad[lo] == 0


def _optional(name, params):
    """Optional contacts of pattern ``name`` under ``params``."""
    return OPTIONAL.get(name, {}) if params.closed_dimers_422 else {}


def _find_pattern(hists, by_rank, by_height, params):
    """First pattern of :data:`PATTERNS` that holds, and whether the end bubbles join it.

    Tried in turn: (1) every bubble, truncated at the chain ends (ends join;
    also a chain too short to show a complete environment);
    (2) the core bubbles with all their contacts, truncated at the chain ends
    (end bubbles exempt, the paper's rule); (3) the core bubbles among
    themselves, truncated at the core ends (end bubbles off the pattern that
    take contacts from their neighbours, e.g. on the axis).  The optional
    contacts (:data:`OPTIONAL`) are allowed in (2) and (3), for core bubbles.
    ``hists``: the (rank, height) :class:`_Histogram` pair of :func:`_histograms`.
    """
    for name, (m, _) in PATTERNS.items():
        layer, sizes, bottom, top = by_rank if m == 1 else by_height
        hist = hists[0] if m == 1 else hists[1]
        last = len(sizes) - 1
        extra = bool(_optional(name, params))  # core bubbles only: a closed end dimer is 'ends not in the pattern'
        if _match(name, hist, 0, last, (0, last), complete=False):
            return name, True, (layer, bottom, top)
        for window in ((0, last), (bottom + 1, top - 1)):
            if _match(name, hist, bottom + 1, top - 1, window, extra=extra):
                return name, False, (layer, bottom, top)
    return "", None, (by_height[0], by_height[2], by_height[3])


def environments(pairs, by_rank, by_height, params, truncate=False, hists=None):
    """Notation of the first pattern of :data:`PATTERNS` whose environment each bubble has, or ''.

    ``pairs``: (P, 2) touching bubbles.  ``by_rank = (rank, sizes)`` and
    ``by_height = (layer, sizes)``: the layer index of every bubble and the
    size of every layer for the single-bubble patterns (z order, every layer
    of size 1) and the layered ones (heights cut at ``layer_tol``).  A bubble
    has a pattern of layer size m if its layer has m bubbles and its contacts'
    layer offsets are the pattern's (plus its optional contacts,
    :data:`OPTIONAL`).  ``truncate``: drop the offsets that fall outside the
    chain (first to last layer), so that the end bubbles have the pattern
    truncated at the chain ends; otherwise the pattern is untruncated.
    ``hists``: the histograms of :func:`_histograms` for these arguments, if
    already built.  Vectorised over bubbles and patterns: a histogram of
    contact offsets per bubble, so the cost is O(N + P).

    Returns
    -------
    (N,) array of str
    """
    hists = _histograms(pairs, by_rank, by_height, params) if hists is None else hists
    names, sizes, low, extra = _pattern_tables(params.closed_dimers_422)
    n = len(by_rank[0])
    fits = np.zeros((n, len(names)), dtype=bool)
    for hist, rows in ((hists[0], np.flatnonzero(sizes == 1)), (hists[1], np.flatnonzero(sizes > 1))):
        counts = hist.counts[:, None, :]
        want = low[rows][None, :, :]
        if truncate:
            want = np.where(hist.window_mask(0, len(hist.sizes) - 1)[:, None, :], want, 0)
        top = want + extra[rows][None, :, :]
        fits[:, rows] = (np.all((counts >= want) & (counts <= top), axis=2) & (hist.far == 0)[:, None]
                         & (hist.sizes[hist.layer][:, None] == sizes[rows][None, :]))
    result = np.array(names + [""], dtype=object)[np.where(fits.any(axis=1), fits.argmax(axis=1), len(names))]
    return result


def _twist(u, layer, sizes, tol):
    """Mean and largest local rotation per bubble (rad) of the transverse direction of consecutive layers."""
    sizes = np.asarray(sizes)
    m = int(Counter(sizes.tolist()).most_common(1)[0][0])
    p = 2 if m <= 2 else m
    up = u**p
    w = np.bincount(layer, up.real, len(sizes)) + 1j * np.bincount(layer, up.imag, len(sizes))
    ok = (sizes == m) & (np.abs(w) / m > tol**p)
    good = ok[:-1] & ok[1:]
    if not good.any():
        return 0.0, 0.0
    c = np.conj(w[:-1][good]) * w[1:][good]
    return float(np.angle(c.sum()) / (p * m)), float(np.abs(np.angle(c)).max() / (p * m))


def _half_twists(u, core_order, tol):
    """Mean rotation per bubble (rad) of the zig-zag direction over the lower and upper half of the core.

    ``core_order``: the core bubbles in z order.  Rotations between consecutive
    core bubbles both farther than ``tol`` from the axis, angle of
    conj(u_k²) u_{k+1}² over 2; the middle rotation of an odd number counts
    in both halves.
    """
    v = u[core_order]
    ok = np.abs(v) > tol
    good = ok[:-1] & ok[1:]
    if good.sum() < 2:
        return 0.0, 0.0
    local = np.angle(np.conj(v[:-1] ** 2) * v[1:] ** 2)[good] / 2.0
    half = (len(local) + 1) // 2
    return float(local[:half].mean()), float(local[-half:].mean())


def _ends(layer, caps):
    """Layer sizes, highest layer on the lower cap (−1: none), lowest on the upper cap."""
    n_layers = int(layer.max()) + 1
    sizes = tuple(int(s) for s in np.bincount(layer, minlength=n_layers))
    bottom = int(layer[caps[:, 0] > 0].max()) if caps[:, 0].any() else -1
    top = int(layer[caps[:, 1] > 0].min()) if caps[:, 1].any() else n_layers
    return sizes, bottom, top


def _runs(ranks):
    """Number of runs of consecutive integers in a sorted sequence."""
    ranks = np.asarray(ranks)
    return 0 if len(ranks) == 0 else 1 + int(np.sum(np.diff(ranks) > 1))


class _Topology:
    """Everything :func:`classify` derives from the contacts and the layering alone, not from distances.

    ``pairs`` (P, 2), ``caps`` (N, 2), ``order`` (the z order) and ``layer`` (N,)
    decide the patterns, the environments and the bookkeeping of zippers and
    doublets; the geometry (planarity, twists, distances from the axis) is
    measured afresh for every state.  Of ``params`` only ``closed_dimers_422`` is
    read.  Read-only once built.
    """

    def __init__(self, pairs, caps, order, layer, params):
        n = len(order)
        pairs, layer = pairs.copy(), layer.copy()
        rank = np.empty(n, dtype=int)
        rank[order] = np.arange(n)
        # Patterns of single bubbles are matched in z order (ranks), so that two
        # consecutive bubbles at nearly equal height do not count as a layer.
        self.by_rank, self.by_height = (rank,) + _ends(rank, caps), (layer,) + _ends(layer, caps)
        self.params = params
        self.bubble_contacts = np.bincount(pairs.ravel(), minlength=n)
        # rank (z order) contact offsets: chain, zipper and doublet bookkeeping
        rank_list = rank.tolist()
        rank_pairs = {(min(rank_list[a], rank_list[b]), max(rank_list[a], rank_list[b])) for a, b in pairs.tolist()}
        self.offsets = Counter(q - p for p, q in rank_pairs)
        self.zip_starts = sorted(p for p, q in rank_pairs if q - p == 2)
        self.zipped = sorted(set(self.zip_starts) | {p + 2 for p in self.zip_starts})
        self.path_gaps = sum((k, k + 1) not in rank_pairs for k in range(n - 1))

        self.pairs = pairs
        self.histograms = _histograms(pairs, self.by_rank, self.by_height, params)
        self.environment = tuple(environments(pairs, self.by_rank[:2], self.by_height[:2], params,
                                              hists=self.histograms).tolist())
        n_layers = len(self.by_height[1])
        central = np.abs(layer - 0.5 * (n_layers - 1)) <= 0.5
        self.middle_contacts = int(self.bubble_contacts[central].max())

        self.notation, self.ends, (lay, self.bottom, self.top) = _find_pattern(
            self.histograms, self.by_rank, self.by_height, params)
        self.core = (lay > self.bottom) & (lay < self.top)
        self.closed_dimers = 0
        if self.notation == "4-2-2":
            touching = {tuple(p) for p in pairs.tolist()}
            self.closed_dimers = sum(tuple(int(b) for b in np.flatnonzero(lay == k)) in touching
                                     for k in range(self.bottom + 1, self.top))
        self.cap_bubbles = (int(caps[:, 0].sum()), int(caps[:, 1].sum()))
        self._truncated = None
        for a in (pairs, rank, layer, self.bubble_contacts, self.core):
            a.setflags(write=False)

    def truncated_environment(self):
        """:func:`environments` with the patterns truncated at the chain ends (what local labels use)."""
        if self._truncated is None:
            self._truncated = environments(self.pairs, (self.by_rank[0], (1,) * len(self.by_rank[0])),
                                           self.by_height[:2], self.params, truncate=True, hists=self.histograms)
            self._truncated.setflags(write=False)
        return self._truncated


#: The last topologies met (:func:`_topology`): a sweep's consecutive states mostly share theirs.
_TOPOLOGIES = Recent(64)


def _topology(pairs, caps, order, layer, params):
    """The :class:`_Topology` of these contacts and this layering, reused while they repeat.

    Keyed by the exact integer arrays and the one threshold the patterns read
    (``closed_dimers_422``), so a reused topology is the one a fresh build gives.
    """
    pairs, caps = np.ascontiguousarray(pairs, dtype=np.int64), np.ascontiguousarray(caps, dtype=np.int64)
    order, layer = np.ascontiguousarray(order, dtype=np.int64), np.ascontiguousarray(layer, dtype=np.int64)
    key = (len(order), pairs.tobytes(), caps.tobytes(), order.tobytes(), layer.tobytes(),
           bool(params.closed_dimers_422))
    return _TOPOLOGIES.get(key, lambda: _Topology(pairs, caps, order, layer, params))


def classify(positions, L=None, contacts=None, axis=None, params=None):
    """Classify a line of N bubbles between caps at z = 0 and z = L.

    Parameters
    ----------
    positions : (N, 3) array or ase.Atoms
        Bubble centres in D.  For Atoms, L defaults to ``cell[2, 2]`` and the
        axis to the centre of the cell's xy face (the project's conventions).
    L : float, optional
        Cap separation in D.  If None (and not from Atoms) the caps are taken to
        touch the outermost bubbles: at min z − 1/2 and max z + 1/2.
    contacts : sequence of (i, j), optional
        Touching pairs from the calculator; j < 0 (or i < 0) marks a contact of
        the other index with a cap (the nearer one).  If given, distances are not
        used for bubble pairs; if it holds no cap entry, cap contacts come from z.
    axis : (2,) sequence of float, optional
        (x, y) of the tube axis in D (default (0, 0), or the cell centre for Atoms).
    params : ClassifierParams, optional
        Thresholds (defaults documented there).

    Returns
    -------
    Classification
        See the module notes for the method.

    Raises
    ------
    ValueError
        Positions not finite or not (N, 3), coincident centres, bad contacts.
    """
    params = _DEFAULT_PARAMS if params is None else params
    if hasattr(positions, "get_positions"):
        from .caps import cap_separation, cell_axis

        atoms = positions
        positions = atoms.get_positions()
        if L is None and atoms.cell[2, 2] > 0:
            L = cap_separation(atoms)
        if axis is None:
            axis = cell_axis(atoms)
    key = _classify_key(positions, L, contacts, axis, params)
    if key is None:
        return _classify(positions, L, contacts, axis, params)
    return _fresh(_CLASSIFIED.get(key, lambda: _classify(positions, L, contacts, axis, params)))


#: The last classifications (:func:`classify`): a sweep classifies each state before and after its
#: step and again when it records it.
_CLASSIFIED = Recent(8)


def _classify_key(positions, L, contacts, axis, params):
    """The exact inputs of :func:`classify` as a key (bytes of the float centres, L, the contacts, the
    axis and the thresholds); None where an input is not an array of numbers (it goes uncached and
    is checked as usual)."""
    try:
        pos = np.ascontiguousarray(positions, dtype=float)
        pieces = [pos.shape, pos.tobytes(), None if L is None else float(L), params]
        for extra in (contacts, axis):
            if extra is None:
                pieces.append(None)
            else:
                array = np.ascontiguousarray(extra)
                if array.dtype.kind not in "iuf":
                    return None
                pieces += [array.dtype.str, array.shape, array.tobytes()]
    except (TypeError, ValueError):
        return None
    return tuple(pieces)


def _fresh(kept):
    """A copy of a kept :class:`Classification` whose arrays the caller may change without reaching it."""
    return replace(kept, **{name: getattr(kept, name).copy() for name in _ARRAY_FIELDS})


_ARRAY_FIELDS = ("bubble_contacts", "cap_contacts", "pairs", "order", "layer", "core")


def _classify(positions, L, contacts, axis, params):
    """:func:`classify` itself, computed (``params`` given, ``positions`` an array)."""
    pos = check_positions(positions)
    if pos.ndim != 2 or pos.shape[1] != 3 or len(pos) < 1:
        raise ValueError(f"positions must be an (N, 3) array with N >= 1, got shape {pos.shape}")
    axis = np.zeros(2) if axis is None else np.asarray(axis, dtype=float)
    if axis.shape != (2,) or not np.all(np.isfinite(axis)):
        raise ValueError(f"axis must be two finite numbers (x, y) in D, got {axis!r}")
    n = len(pos)
    z = pos[:, 2]
    xy = pos[:, :2] - axis
    r = np.hypot(xy[:, 0], xy[:, 1])

    if L is None:
        z_lo, z_hi = z.min() - 0.5, z.max() + 0.5
    else:
        z_lo, z_hi = 0.0, check_number("L (cap separation in D)", L, low=0.0, low_open=True)

    i, j, _, dist = candidate_pairs(pos, 1.0 + params.contact_tol)
    check_no_coincident(i, j, dist)
    caps = None
    if contacts is not None:
        pairs, caps = _contacts_from_list(contacts, z, 0.5 * (z_lo + z_hi), n)
    else:
        pairs = np.column_stack([i, j]).astype(int).reshape(-1, 2)
    if caps is None:
        caps = np.column_stack([z - z_lo < 0.5 + params.cap_tol, z_hi - z < 0.5 + params.cap_tol]).astype(int)

    order = np.argsort(z, kind="stable")
    layer = np.empty(n, dtype=int)
    layer[order] = _layers(z[order], params.layer_tol)
    top = _topology(pairs, caps, order, layer, params)
    sizes, notation, ends = top.by_height[1], top.notation, top.ends

    # geometry
    planarity = float(np.linalg.svd(xy, compute_uv=False)[-1] / np.sqrt(n)) if n > 1 else 0.0
    max_transverse = float(r.max())
    u = xy[:, 0] + 1j * xy[:, 1]
    twist, max_local_twist = _twist(u, layer, sizes, params.straight_tol)
    planar = planarity <= params.planarity_tol
    half_twists = _half_twists(u, order[top.core[order]], params.straight_tol)
    offsets, zip_starts, zipped, path_gaps = top.offsets, top.zip_starts, top.zipped, top.path_gaps
    environment, cap_bubbles, bottom, top_layer = top.environment, top.cap_bubbles, top.bottom, top.top
    homogeneous = bool(notation)
    tail = "end bubbles in the pattern" if ends else "end bubbles not part of it"
    if notation == "1-1-0":
        if max_transverse < params.straight_tol:
            label, description = "straight", "straight chain on the axis"
        else:
            label, notation = "buckled", ""
            description = (f"{'planar' if planar else 'non-planar'} buckled chain "
                           f"(max. transverse displacement {max_transverse:.3g} D)")
    elif notation == "2-1-1":
        lower, upper = half_twists
        if lower * upper > 0 and min(abs(lower), abs(upper)) > params.twist_tol:
            label = "twisted zipper"
            description = (f"twisted zipper, twist {twist:.3g} rad per bubble "
                           f"({lower:.3g} and {upper:.3g} in the lower and upper half)")
        elif planar:
            label = "zipper"
            description = "closed zipper, " + ("end bubbles zipped too" if ends else "all but the end bubbles zipped")
        else:
            label, notation, homogeneous = "inhomogeneous", "", False
            sense = ("opposite senses" if lower * upper < 0 and min(abs(lower), abs(upper)) > params.twist_tol
                     else "one half only" if max(abs(lower), abs(upper)) > params.twist_tol else "no twist")
            description = (f"non-planar zipper without a uniform twist ({sense}: {lower:.3g} and {upper:.3g} rad "
                           f"per bubble in the lower and upper half): compressed zipper transforming towards 2-2-0")
    elif notation in ("2-2-0", "3-2-1"):
        label = notation + ("-B" if min(cap_bubbles) >= 2 else ("-A" if notation == "2-2-0" else ""))
        description = f"{_NAMES[notation]}, {cap_bubbles[0]} + {cap_bubbles[1]} bubbles on the caps, {tail}"
    elif notation:
        label, description = notation, _NAMES[notation]
        if top.closed_dimers:
            description += f", {top.closed_dimers} of {top_layer - bottom - 1} core dimers closed"
    else:
        label = "inhomogeneous"
        inner = [k for k in zipped if 0 < k < n - 1]
        rhombus = (offsets.get(2, 0) == 2 and set(offsets) <= {1, 2} and path_gaps == 0
                   and len(zipped) == 4 and zipped[3] - zipped[0] == 3)
        if n == 1:
            label, notation, homogeneous = "straight", "1-1-0", True
            description = "single bubble on the axis"
            if max_transverse >= params.straight_tol:
                label, notation, homogeneous = "inhomogeneous", "", False
                description = "single bubble off the axis"
        elif rhombus and planar:
            label = "doublet"
            description = (f"doublet: one rhombus, bubbles {zipped[0]}-{zipped[3]} in z order "
                           f"({len(inner)} of {n - 2} zipped)")
        elif path_gaps == 0 and set(offsets) <= {1, 2}:
            segs = _runs(zip_starts)
            description = (f"partially closed zipper ({len(inner)} of {n - 2} zipped"
                           + (f", {segs} segments" if segs > 1 else "") + ")"
                           + ("" if planar else ", non-planar"))
        elif set(offsets) <= {1}:
            description = f"chain with {path_gaps} gap{'s' if path_gaps > 1 else ''} between consecutive bubbles"
        else:
            kinds = Counter(environment[b] for b in order)
            parts = [f"{k} x{c}" for k, c in kinds.items() if k]
            rest = kinds.get("", 0)
            description = ("mixture of " + ", ".join(parts) if parts else "no homogeneous environment") + (
                f"; {rest} bubbles in no pattern" if rest and parts else "")

    return Classification(
        label=label, notation=notation, homogeneous=homogeneous, description=description,
        bubble_contacts=top.bubble_contacts.copy(), cap_contacts=caps.sum(axis=1),
        middle_contacts=top.middle_contacts, pairs=pairs, order=order, layer=layer, layer_sizes=sizes,
        core=top.core.copy(), environment=environment, ends_in_pattern=ends, cap_bubbles=cap_bubbles,
        n_zipped=len(zipped), planarity=planarity, max_transverse=max_transverse,
        transverse_rms=float(np.sqrt(np.mean(r**2))), twist=twist, max_local_twist=max_local_twist,
        half_twists=half_twists, closed_dimers=top.closed_dimers, length=float(z_hi - z_lo), params=params,
        topology=top,
    )
