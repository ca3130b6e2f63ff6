"""Local structure along a long column: a structure label for every bubble.

A column of hundreds of bubbles is not one structure: under gravity, or with
a defect, it holds a zipper in one stretch and a helix in another.  This
module labels each bubble by its own environment, with the labels and
notation of the whole-chain classifier (:mod:`ase_bubbles.structures`), and
stores them per recorded step as the (S, N) datasets ``local_structure`` and
``local_notation`` of a sweep file (docs/files.md).

Units: lengths in bubble diameters D, angles in radians.

Method
------
1. **Contacts and layers** are those of :func:`ase_bubbles.structures.classify`
   (the calculator's contacts in a sweep; z order for the single-bubble
   patterns, heights cut at ``layer_tol`` for the layered ones).
2. **Environment.**  A bubble has pattern P (:data:`~ase_bubbles.structures.PATTERNS`)
   if its layer has P's size and its contacts' layer offsets are P's
   (:func:`~ase_bubbles.structures.environments`), truncated at the
   chain ends -- so the end bubbles of an ideal segment on a cap keep their
   label.  The same test, untruncated, gives the classifier's ``environment``.
3. **Geometry**, as in the classifier but bubble by bubble: a 1-1-0 bubble is
   'straight' within ``straight_tol`` of the axis, else 'buckled'; a 2-1-1
   bubble is 'twisted zipper' if the mean rotation of the zig-zag direction
   over the consecutive (z order) 2-1-1 bubbles within two places of it
   exceeds ``twist_tol`` in magnitude (rotation between bubbles k, k+1:
   arg(conj(u_k²) u_{k+1}²)/2, u = x + iy from the axis), else 'zipper'.
4. **Labels.**  The classifier's labels without the end variants: -A/-B and
   the plain/-B 3-2-1 tell how a whole chain meets its caps, which is no
   property of a bubble, so locally the layered structures are named by their
   notation ('2-2-0', '3-2-1', '4-2-2', '3-3-0').  A bubble in no pattern is
   'inhomogeneous' (notation ''), as is a doublet's rhombus, which is a
   pattern of four bubbles, not of one.
5. **Window** (optional, ``window = w`` bubbles): the label of each bubble is
   the commonest among the 2w + 1 bubbles nearest to it in z order (its own
   label on a tie), which fills the interface bubbles of a noisy relaxed
   column with their neighbours' label.

A bubble's label depends on the bubbles it touches only, so it is exact (for
ideal stacked segments, ``tests/test_local_structure.py``) for every bubble
with at least r bubbles (z order) between it and an interface, r the larger
:func:`reach` of the two structures there.  It is invariant under rotations
about the axis and mirrors, and under the reversal z → L − z except next to
an interface where bubbles at equal height (a dimer, a triangle) make the z
order of the single-bubble patterns arbitrary.
"""

from collections import Counter
from dataclasses import dataclass

import numpy as np

from .structures import PATTERNS, classify
from .validation import check_int

#: Every label :func:`local_labels` can give, in the classifier's order (:data:`~ase_bubbles.structures.LABELS`).
LOCAL_LABELS = ("straight", "buckled", "zipper", "twisted zipper", "2-2-0", "3-2-1", "4-2-2", "3-3-0",
                "inhomogeneous")
#: Notation of each local label ('' for buckled and inhomogeneous, as in the classifier).
LOCAL_NOTATION = {"straight": "1-1-0", "buckled": "", "zipper": "2-1-1", "twisted zipper": "2-1-1",
                  "2-2-0": "2-2-0", "3-2-1": "3-2-1", "4-2-2": "4-2-2", "3-3-0": "3-3-0", "inhomogeneous": ""}


def reach(notation):
    """Bubbles (in z order) over which a bubble of ``notation`` has contacts: layer size × largest offset."""
    m, offsets = PATTERNS[notation]
    return m * max(offsets)


@dataclass
class LocalStructure:
    """Per-bubble result of :func:`local_labels`, in the input order of the bubbles.

    Attributes
    ----------
    label : (N,) array of str
        One of :data:`LOCAL_LABELS` (after the window, if any).
    notation : (N,) array of str
        :data:`LOCAL_NOTATION` of the label.
    environment : (N,) array of str
        Notation of the pattern the bubble has, truncated at the chain ends, or ''.
    twist : (N,) float array
        Mean rotation per bubble of the zig-zag direction about a 2-1-1 bubble (rad; 0 elsewhere).
    z : (N,) float array
        Heights above the lower cap (D).
    """

    label: np.ndarray
    notation: np.ndarray
    environment: np.ndarray
    twist: np.ndarray
    z: np.ndarray


def _zipper_twist(u, order, environment, tol):
    """Mean rotation (rad per bubble) of the zig-zag direction about every 2-1-1 bubble (module notes, 3)."""
    v, env = u[order], environment[order]
    ok = (env == "2-1-1") & (np.abs(v) > tol)
    if not ok.any():  # no zipper bubble off the axis: nothing turns
        return np.zeros(len(u))
    bond = ok[:-1] & ok[1:]
    rot = np.where(bond, np.angle(np.conj(v[:-1] ** 2) * v[1:] ** 2) / 2.0, 0.0)
    # bonds (j, j+1) with both ends within two places of k: j = k-2 .. k+1, by cumulative sums
    total = np.concatenate([[0.0], np.cumsum(rot)])
    count = np.concatenate([[0], np.cumsum(bond)])
    k = np.arange(len(v))
    lo, hi = np.maximum(k - 2, 0), np.minimum(k + 2, len(v) - 1)
    num, den = total[hi] - total[lo], count[hi] - count[lo]
    twist = np.zeros(len(u))
    twist[order] = np.where(ok & (den > 0), num / np.maximum(den, 1), 0.0)
    return twist


def _smooth(labels, order, window):
    """Commonest label among the 2·window + 1 nearest bubbles in z order (own label on a tie)."""
    ranked = labels[order]
    out = ranked.copy()
    for k in range(len(ranked)):
        counts = Counter(ranked[max(k - window, 0):k + window + 1])
        best = max(counts.values())
        if counts[ranked[k]] < best:
            out[k] = min((lab for lab, c in counts.items() if c == best), key=LOCAL_LABELS.index)
    result = np.empty_like(labels)
    result[order] = out
    return result


def local_labels(classification, positions, axis=None, window=0):
    """Local structure of every bubble of a classified state.

    Parameters
    ----------
    classification : ase_bubbles.structures.Classification
        The whole-chain result for these positions (its contacts, layers and
        thresholds are used, so that both labellings rest on one contact set).
    positions : (N, 3) array
        Bubble centres (D), as given to the classifier.
    axis : (2,) sequence of float, optional
        (x, y) of the tube axis (D; default (0, 0)).
    window : int
        Smoothing half-width in bubbles (≥ 0; 0: every bubble on its own).

    Returns
    -------
    LocalStructure
    """
    window = check_int("window (bubbles)", window, low=0)
    c, params = classification, classification.params
    pos = np.asarray(positions, dtype=float)
    if pos.shape != (len(c.order), 3):
        raise ValueError(f"positions must be the (N, 3) array that was classified (N = {len(c.order)}), "
                         f"got shape {pos.shape}")
    axis = np.zeros(2) if axis is None else np.asarray(axis, dtype=float)
    xy = pos[:, :2] - axis
    u = xy[:, 0] + 1j * xy[:, 1]
    environment = c.topology.truncated_environment().copy()
    twist = _zipper_twist(u, c.order, environment, params.straight_tol)

    label = np.where(environment == "", "inhomogeneous", environment).astype(object)
    label[environment == "1-1-0"] = np.where(np.abs(u) < params.straight_tol, "straight", "buckled")[
        environment == "1-1-0"]
    label[environment == "2-1-1"] = np.where(np.abs(twist) > params.twist_tol, "twisted zipper", "zipper")[
        environment == "2-1-1"]
    if window:
        label = _smooth(label, c.order, window)
    notation = np.array([LOCAL_NOTATION[lab] for lab in label], dtype=object)
    return LocalStructure(label=label, notation=notation, environment=environment, twist=twist, z=pos[:, 2].copy())


def local_structure(positions, L=None, contacts=None, axis=None, params=None, window=0):
    """Classify a column (:func:`ase_bubbles.structures.classify`) and label every bubble locally.

    Parameters are those of :func:`~ase_bubbles.structures.classify` (positions
    in D, or an ase.Atoms) and ``window`` of :func:`local_labels`.  For Atoms
    with a calculator, use :func:`ase_bubbles.protocol.transitions.classify_atoms` and
    :func:`local_labels` to take the calculator's contacts, as a sweep does.

    Returns
    -------
    (Classification, LocalStructure)
    """
    c = classify(positions, L=L, contacts=contacts, axis=axis, params=params)
    if hasattr(positions, "get_positions"):
        from .caps import cell_axis

        axis = cell_axis(positions) if axis is None else axis
        positions = positions.get_positions()
    return c, local_labels(c, positions, axis=axis, window=window)


def chain_name(structure, labels):
    """A name for a whole relaxed chain: its classifier label, or, for one the classifier calls
    'inhomogeneous', what its bubbles' local labels (:func:`local_labels`) make of it.

    A chain of doublet ends around a stretch of zipper bubbles (the paper's Figure 1 chains, whose
    ends keep them from being a homogeneous zipper) is a 'zipper' ('twisted zipper' if most of
    the stretch is twisted) when two or more bubbles are locally zipper, a 'partial zipper' when
    one is; any other inhomogeneous chain stays 'inhomogeneous'.

    Parameters
    ----------
    structure : str
        The whole chain's label (:func:`ase_bubbles.structures.classify`).
    labels : sequence of str
        The local label of every bubble (a sweep file's ``local_structure`` row).

    Returns
    -------
    str
    """
    if str(structure) != "inhomogeneous":
        return str(structure)
    counts = Counter(str(label) for label in labels)
    stretch = counts["zipper"] + counts["twisted zipper"]
    if stretch >= 2:
        return "twisted zipper" if counts["twisted zipper"] > counts["zipper"] else "zipper"
    return "partial zipper" if stretch == 1 else "inhomogeneous"
