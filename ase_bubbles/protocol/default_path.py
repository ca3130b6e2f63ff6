"""The sweep's default path: which state a relaxation keeps, by rules that round-off cannot steer.

A compression step relaxes the chain from the predictor (the previous state, stretched
affinely in z).  Three things decide where it ends, and each is fixed here so that the
same input gives the same path on every machine, under any BLAS kernel, and with the
start moved by 1e-10 D (docs/structures.md, "The default path"):

1. **The branch keeps its symmetry.**  The symmetry group G of the state a step starts
   from (:func:`ase_bubbles.protocol.symmetry.group_of`, to :data:`SYMMETRY_TOL` D:
   rotations about the axis, mirror planes containing it, the reversal z → L − z) is
   imposed on the relaxation: the start is projected onto the G-symmetric states and so is
   every iterate (:func:`ase_bubbles.protocol.relaxation.relax`).  A symmetric branch
   therefore stays symmetric to round-off — it cannot drift off by the slow growth of
   round-off along a soft mode — and is followed while it exists, stable or not; only where
   the system has the chain's symmetry (:func:`symmetric_system`: the trap and flat caps,
   perhaps a coaxial cylinder; no gravity, no glued bubbles, no slanted caps) and the dense
   Jacobian is affordable (N ≤ 50 with an analytic Jacobian: a long column keeps its
   corrector's path, and saddles there are left by a kick).
2. **Symmetry breaks only at an instability, along a canonical mode.**  Where the relaxed
   state is a saddle (Re λ_min below the stability threshold), its unstable mode v is
   replaced by its canonical representative (:func:`ase_bubbles.protocol.symmetry.canonical_mode`:
   the fixed reference field projected onto the span of v's images under G — the same
   vector whichever sign or direction in a degenerate pair the eigensolver returned).  If
   some element of G maps v to −v (a symmetry-breaking pitchfork), the two sides are images
   of each other: the state moves along +v, and the group shrinks to v's stabiliser.
3. **Otherwise the side is the flow's.**  If v is even under all of G, the two sides are
   different states; the relaxation flow from the predictor p leaves the saddle x* on p's
   side, so the state moves along sign((p − x*)·v) v.  Where that projection is within
   :data:`~ase_bubbles.protocol.symmetry.TIE` of zero (p on the saddle's stable manifold),
   the canonical +v is taken.

Every such choice is a :class:`Decision`, stored with the sweep (``decision_*`` datasets),
with its margin — the size of the quantity whose sign it took — so a reader sees which
choices were close.  There is no threshold on "near a bifurcation" and no preference
between outcomes: the state kept is the one the continuation reaches.

Units: lengths in D; eigenvalues in force per D.
"""

from dataclasses import dataclass

import numpy as np

from ..caps import cell_axis
from ..chain import bubble_diameters
from ..gravity import Gravity
from ..trap import RadialConfinement
from ..walls import cap_planes, is_flat
from .stability import dense_affordable
from .symmetry import SYMMETRY_TOL, TIE, canonical_mode, group_of, trivial_group

#: Kinds of :class:`Decision`.
DECISION_KINDS = ("symmetry broken", "side of the predictor", "canonical side", "decided by the flow")


@dataclass
class Decision:
    """A choice of the default path at cap separation ``length`` (D).

    ``kind``: 'symmetry broken' (a saddle left along a mode that breaks ``detail``, the names of the
    operations lost; the image taken is the canonical one), 'side of the predictor' (an unstable
    mode even under the state's symmetry, left on the predictor's side), 'canonical side' (the same,
    with the predictor on the saddle's stable manifold: the canonical +v), 'decided by the flow' (a
    structural event inside the step where the relaxation flow from the predictor reached another state
    than the corrector, ``detail`` how far; :class:`ase_bubbles.protocol.continuation.Continuation`).
    ``margin``: the size,
    relative to its scale, of the quantity whose sign decided (1 at best; below
    :data:`~ase_bubbles.protocol.symmetry.TIE` a tie); ``eigenvalue`` the saddle's Re λ_min (force per D).
    """

    length: float
    kind: str
    detail: str
    margin: float
    eigenvalue: float


def symmetric_system(atoms):
    """Does the system's energy have the chain's symmetries (so that they may be imposed)?

    True for the trap about the cell's axis acting on every bubble (or no trap), flat caps (or
    caps slanted by 0°) and at most a cylinder coaxial with it — the scene of the paper — and
    gravity of strength 0; False with any other constraint (gravity, glued bubbles, a partial
    trap) or caps slanted by a nonzero angle.
    """
    caps = getattr(atoms.calc, "parameters", {}).get("caps")
    if not is_flat(caps):
        normals, ends = cap_planes(caps, 1.0, (0.0, 0.0))[0][:, 1], cap_planes(caps, 1.0, (0.0, 0.0))[1]
        if list(ends) != [0, 1] or not np.array_equal(normals, [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]):
            return False
    for constraint in atoms.constraints:
        if isinstance(constraint, Gravity) and constraint.g == 0:
            continue
        if not isinstance(constraint, RadialConfinement) or constraint.indices is not None:
            return False
        if constraint.axis is not None and np.abs(np.asarray(constraint.axis) - cell_axis(atoms)).max() > 0:
            return False
    return True


def branch_group(atoms, tol=SYMMETRY_TOL):
    """The symmetry group imposed on a relaxation that starts at the current state, or None.

    :func:`~ase_bubbles.protocol.symmetry.group_of` the current positions at ``tol`` (D) where
    :func:`symmetric_system`; None where ``tol`` is 0 (symmetry not imposed), the system lacks
    the symmetry, or it is a long column beyond the dense Jacobian
    (:func:`~ase_bubbles.protocol.stability.dense_affordable`; the group search matches bubbles by
    an O(N³) assignment, and long columns keep the corrector's own path).
    """
    if not tol or not dense_affordable(atoms) or not symmetric_system(atoms):
        return None
    return group_of(atoms.positions, float(atoms.cell[2, 2]), cell_axis(atoms), tol, bubble_diameters(atoms))


def impose_symmetry(atoms, tol=SYMMETRY_TOL):
    """Rule 1 at the start of a relaxation: project the current state onto its :func:`branch_group`
    (in place) and return the group (None: nothing imposed)."""
    group = branch_group(atoms, tol)
    if group is not None:
        atoms.positions = group.positions(atoms.positions, float(atoms.cell[2, 2]), cell_axis(atoms))
    return group


def leave_direction(mode, group, predictor, state, length, eigenvalue):
    """Rules 2 and 3: the direction (N, 3) along which the saddle ``state`` is left, the group
    imposed after it, and the :class:`Decision`.

    ``mode`` is the unstable mode (any sign), ``group`` the state's symmetry group (a
    :class:`~ase_bubbles.protocol.symmetry.Group`, or None: no symmetry imposed, the trivial
    group), ``predictor`` the positions the relaxation started from (D).
    """
    group = trivial_group(len(mode)) if group is None else group
    v, margin = canonical_mode(mode, group)
    kept = group.stabiliser(v)
    if kept.order < group.order:
        lost = [name for name in group.symmetric_names() if name not in kept.names]
        return v, kept, Decision(length, "symmetry broken", ", ".join(lost), margin, eigenvalue)
    offset = np.asarray(predictor, dtype=float) - np.asarray(state, dtype=float)
    size = float(np.linalg.norm(offset))
    along = float(np.vdot(offset, v))
    if size > 0 and abs(along) > TIE * size:
        return np.sign(along) * v, kept, Decision(length, "side of the predictor", "", abs(along) / size, eigenvalue)
    return v, kept, Decision(length, "canonical side", "", margin, eigenvalue)


def decision_arrays(decisions):
    """HDF5-ready ``decision_length`` (D), ``decision_kind``, ``decision_detail``, ``decision_margin``,
    ``decision_eigenvalue`` (force per D) of a list of :class:`Decision`; {} if there are none."""
    if not decisions:
        return {}
    return {"decision_length": np.array([d.length for d in decisions], dtype=float),
            "decision_kind": np.array([d.kind for d in decisions], dtype=object),
            "decision_detail": np.array([d.detail for d in decisions], dtype=object),
            "decision_margin": np.array([d.margin for d in decisions], dtype=float),
            "decision_eigenvalue": np.array([d.eigenvalue for d in decisions], dtype=float)}


def chirality(positions):
    """Chirality index χ of the chain (dimensionless, in [−1, 1]; 0 for any state with a mirror symmetry).

    With the bonds b_i = x_{i+1} − x_i along the chain (bubble order),

        χ = Σ_i b_i · (b_{i+1} × b_{i+2}) / Σ_i |b_i| |b_{i+1}| |b_{i+2}|,

    a pseudoscalar: unchanged by rotations (about the axis or any other) and by
    the reversal i → N−1−i combined with a half turn, sign-reversed by a mirror.
    It vanishes for planar states (straight, buckled, doublet, zipper) and for
    achiral ones (a zipper whose ends turn in opposite senses), and not for a
    helix or a twisted zipper.
    """
    x = np.asarray(positions, dtype=float)
    if len(x) < 4:
        return 0.0
    b = np.diff(x, axis=0)
    triple = np.einsum("ij,ij->i", b[:-2], np.cross(b[1:-1], b[2:]))
    norms = np.linalg.norm(b, axis=1)
    scale = float((norms[:-2] * norms[1:-1] * norms[2:]).sum())
    return float(triple.sum() / scale) if scale > 0 else 0.0
