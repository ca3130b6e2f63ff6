"""Every stable branch of a compression: a tree of sweeps started at the bifurcations of their parent.

A plain sweep follows one path: at a symmetric pitchfork it keeps one side, at a fold
it lands in one of the states reachable from the end of the branch.  Here, from each
bifurcation located on a branch (:mod:`ase_bubbles.protocol.bifurcations`: pitchfork, fold,
complex pair or crossing), both sides are followed: the state just above the
bifurcation pushed by ± ``kick`` D along the critical mode (for a fold, the
unstable direction past its end), relaxed with the sweep's stability test at the next
length of the parent's grid, and compressed on as a sweep of its own.  A new branch
is kept only if its first state differs from the parent's and from every branch
already known at that length *up to the chain's symmetries*
(:func:`ase_bubbles.protocol.symmetry.equivalent_distance` ≤ ``same_tol``: rotation about the
axis, mirror planes containing it, the reversal i → N − 1 − i, z → L − z) — so the
two mirror images of a symmetric pitchfork count once.  A branch whose state becomes
equivalent to another branch's at a later length is joined to it there (its sweep
stops at the join, ``until`` of :func:`~ase_bubbles.protocol.sweep.sweep`).  Branches are
followed in path order, ``width`` per parent at most, to ``depth`` generations (the
main path is generation 0).

Energies: for soft spheres and for Morse–Witten with ``forces='gradient'`` the total
energy is a Lyapunov function of the relaxation dynamics ẋ ∝ F: of two coexisting
stable branches, the lower one is the more stable, and any path that moves between them
loses energy.  The paper's contact forces (``forces='contact'``) are not the gradient of
the MW stored energy (docs/theory.md, "Two force definitions"): the relaxation need not
lower it, and the energy difference of coexisting branches is then only the difference
of their stored surface (plus trap) energies, not a statement about which state is
reached or more robust — that is decided by the basins of the dynamics.

Units: lengths in D, energies in k_b·D² or γD².
"""

import warnings
from dataclasses import dataclass, field

import numpy as np

from ..caps import cell_axis, set_cap_separation
from ..chain import bubble_diameters
from .symmetry import equivalent_distance
from ..validation import check_int, check_number

#: Default push (D, on the bubble that moves most) along the critical mode from the state above a bifurcation.
DEFAULT_KICK = 0.01
#: Default: two states closer than this (D, after the best symmetry operation) are the same state.
DEFAULT_SAME_TOL = 5e-3
#: Datasets of a sweep kept for each branch.
BRANCH_DATASETS = ("length", "structure", "notation", "energy", "lowest_eigenvalue", "converged", "cap_force",
                   "positions", "bifurcation_length", "bifurcation_kind")
#: Labels that name no homogeneous structure (not counted as coexisting structures).
NOT_HOMOGENEOUS = ("inhomogeneous",)


@dataclass
class Branch:
    """One branch of the tree.

    ``index`` 0 is the main path; ``parent`` the index of the branch it leaves (−1 for
    the main path) at that branch's bifurcation number ``bifurcation`` (an index into the
    parent's ``bifurcation_*`` datasets; −1, with ``side`` 0, for a state the default path
    set aside), along ``side`` (+1 or −1 times the critical mode);
    ``data`` the sweep's datasets from ``start_length`` (D) on; ``joined_into`` and
    ``joined_at`` the branch and length (D) where it merged into another (−1, NaN if never).
    """

    index: int
    parent: int
    bifurcation: int
    side: int
    depth: int
    data: dict = field(repr=False)
    joined_into: int = -1
    joined_at: float = float("nan")

    @property
    def start_length(self):
        return float(self.data["length"][0])


def _state_at(branch, length):
    """The recorded state of ``branch`` at ``length`` (matched to 1e-9 D), or None."""
    lengths = np.asarray(branch.data["length"])
    hit = np.flatnonzero(np.abs(lengths - length) <= 1e-9)
    return None if hit.size == 0 else int(hit[0])


#: Energies (energy unit) of two states equal up to symmetry agree to this (plus 1e-6 relative): a quick
#: necessary test before the symmetry matching.
ENERGY_TOL = 1e-7


def _same(atoms, a, b, length, tol, energies=None):
    """Are states ``a`` and ``b`` at ``length`` equal up to the chain's symmetries (to ``tol`` D)?"""
    if energies is not None and abs(energies[0] - energies[1]) > ENERGY_TOL + 1e-6 * max(map(abs, energies)):
        return False  # symmetric images have the same energy
    return equivalent_distance(a, b, length, cell_axis(atoms), bubble_diameters(atoms)) <= tol


#: Branch generations and branches per parent followed by default (``branches={}``).
BRANCH_DEFAULTS = {"depth": 1, "width": 8}


def follow_branches(atoms, to, step, depth=BRANCH_DEFAULTS["depth"], width=BRANCH_DEFAULTS["width"],
                    kick=DEFAULT_KICK, same_tol=DEFAULT_SAME_TOL, bifurcation_tol=1e-6, main=None, **sweep_options):
    """Compress ``atoms`` to ``to`` and follow every branch that leaves the path at a bifurcation.

    Parameters
    ----------
    atoms : ase.Atoms
        The chain with calculator and trap, at its first cap separation (D).
    to, step :
        Last cap separation and |ΔL| (D) of every branch (all share the main path's grid).
    depth : int
        Generations of branches followed (≥ 0; 0: the main path only).
    width : int
        Branches followed from one parent at most (≥ 1), the first in path order.
    kick : float
        Push (D) along the critical mode from the state above a bifurcation.
    same_tol : float
        States closer than this (D) up to the chain's symmetries are the same.
    bifurcation_tol : float
        Bracket (D) of the bifurcations located on every branch but the last generation.
    main : SweepResult, optional
        The main path, if already computed with bifurcations (its ``bifurcation_*`` data);
        ``atoms`` then only provides the calculator and trap.
    **sweep_options :
        Further settings of :func:`ase_bubbles.protocol.sweep.sweep` (``fmax``, ``optimizer``, ...).

    Returns
    -------
    list of Branch
        The main path first, then the branches in the order they were found.  A branch
        whose sweep stops with :class:`~ase_bubbles.protocol.sweep.SweepError` (a state the
        model refuses) is left out with a ``RuntimeWarning``.
    """
    from ..calculators import ModelValidityWarning
    from .relaxation import relax_with_fallback
    from .sweep import SweepError, sweep

    depth = check_int("depth (branch generations)", depth, low=0)
    width = check_int("width (branches per parent)", width, low=1)
    kick = check_number("kick (D)", kick, low=0.0, low_open=True)
    same_tol = check_number("same_tol (D)", same_tol, low=0.0, low_open=True)
    bifurcation_tol = check_number("bifurcation_tol (D)", bifurcation_tol, low=0.0, high=step, low_open=True)
    if main is None:
        main = sweep(atoms, to=to, step=step, bifurcation_tol=bifurcation_tol, **sweep_options)
    elif "bifurcation_length" not in main.data:
        raise ValueError("main must be a sweep run with bifurcation_tol (it has no bifurcation_* datasets)")
    # a branch records its labels on the grid (BRANCH_DATASETS), so its sweeps do not locate transitions
    from .settings import as_settings

    sweep_options = dict(sweep_options)
    branch_settings = as_settings(sweep_options.pop("settings", None)).replace(bifurcation_tol=None,
                                                                               transition_tol=None)
    sweep_options["settings"] = branch_settings
    grid = np.asarray(main.data["length"], dtype=float)
    tree = [Branch(0, -1, -1, 0, 0, dict(main.data))]
    todo = [0]
    while todo:
        parent = tree[todo.pop(0)]
        if parent.depth >= depth:
            continue
        started = 0
        for b, side, start, x in _seeds(parent.data, grid, kick):
            if started >= width:
                break
            what = (f"branch from bifurcation {b} of branch {parent.index} ({side:+d} mode)" if b >= 0 else
                    f"branch set aside by the default path at L = {start:.6g} D")
            atoms.positions = x
            set_cap_separation(atoms, start)
            # relax at the first length only (the sweep's relaxation, stability test included), and
            # keep the side if it is a state not known there
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ModelValidityWarning)  # a trial state; the sweep warns
                outcome, _ = relax_with_fallback(atoms, branch_settings)
            if not outcome.converged:
                warnings.warn(f"{what} not followed: its first state at L = {start:.6g} D did not converge "
                              f"({outcome.reason})", RuntimeWarning, stacklevel=2)
                continue
            if _known(atoms, tree, atoms.positions, float(atoms.get_potential_energy()), start, same_tol) is not None:
                continue  # the parent's own path, or a symmetric image of a known branch
            last = parent.depth + 1 == depth

            def joined(rows, tree=tuple(tree)):
                """Has the branch reached a state of a known branch (then it is joined there)?"""
                return len(rows["length"]) > 1 and _known(atoms, tree, rows["positions"][-1], float(rows["energy"][-1]),
                                                          float(rows["length"][-1]), same_tol) is not None

            try:
                result = sweep(atoms, to=to, step=step, start=start, until=joined,
                               bifurcation_tol=None if last else bifurcation_tol, **sweep_options)
            except SweepError as exc:  # e.g. a state the model refuses: the branch is not recorded
                warnings.warn(f"{what} abandoned: {exc}", RuntimeWarning, stacklevel=2)
                continue
            child = {key: result.data[key] for key in result.data
                     if key in BRANCH_DATASETS or key.startswith("bifurcation_")}
            branch = Branch(len(tree), parent.index, b, side, parent.depth + 1, child)
            _join(atoms, branch, tree, same_tol)
            tree.append(branch)
            todo.append(branch.index)
            started += 1
    atoms.positions = main.data["positions"][-1]
    set_cap_separation(atoms, float(grid[-1]))
    return tree


def _seeds(data, grid, kick):
    """The first states of the branches that may leave a path (its datasets ``data``), in path order:
    ``(bifurcation index, side, L, positions)``.

    From each bifurcation both sides: the state above it pushed by ± ``kick`` along the critical
    mode, stretched affinely to the next length of ``grid`` below it (the + side only where the
    mode breaks a symmetry of that state, ``bifurcation_symmetry``: the − side is its image).
    """
    direction = np.sign(grid[-1] - grid[0])
    seeds = []
    symmetry = data.get("bifurcation_symmetry", [""] * len(data.get("bifurcation_length", [])))
    for b, length in enumerate(data.get("bifurcation_length", [])):
        below = grid[(grid - length) * direction > 1e-12]
        if below.size == 0:
            continue
        start = float(below[0])
        upper = np.asarray(data["bifurcation_upper_positions"][b])
        upper_length = float(data["bifurcation_bracket"][b][0])
        mode = np.asarray(data["bifurcation_mode"][b])
        mode = mode / np.abs(mode).max()
        # at a pitchfork whose mode is odd under a symmetry of the state, the − push is the image of
        # the + push under that symmetry, so it relaxes to the image of the + side: one side suffices
        for side in (+1,) if str(symmetry[b]) else (+1, -1):
            x = upper + side * kick * mode
            x[:, 2] *= start / upper_length
            seeds.append((b, side, start, x))
    return sorted(seeds, key=lambda seed: direction * seed[2])  # path order


def _known(atoms, tree, positions, energy, length, tol):
    """Index of the first branch of ``tree`` whose state at ``length`` (D) equals ``positions`` (energy
    ``energy``) up to the chain's symmetries (:func:`_same`, to ``tol`` D), or None."""
    for other in tree:
        t = _state_at(other, length)
        if t is not None and _same(atoms, positions, other.data["positions"][t], length, tol,
                                   (energy, other.data["energy"][t])):
            return other.index
    return None


def _join(atoms, branch, tree, same_tol):
    """Cut ``branch`` where its state becomes one of another branch's at the same length."""
    lengths = branch.data["length"]
    for s in range(1, len(lengths)):
        other = _known(atoms, tree, branch.data["positions"][s], branch.data["energy"][s], lengths[s], same_tol)
        if other is not None:
            branch.joined_into, branch.joined_at = other, float(lengths[s])
            keep = np.arange(s + 1)
            for key, value in branch.data.items():
                if not key.startswith("bifurcation_") and np.ndim(value) and len(value) == len(lengths):
                    branch.data[key] = np.asarray(value)[keep]
            bif = np.asarray(branch.data.get("bifurcation_length", []))
            inside = (bif - lengths[s]) * np.sign(lengths[-1] - lengths[0]) <= 0
            for key in [k for k in branch.data if k.startswith("bifurcation_")]:
                branch.data[key] = np.asarray(branch.data[key])[inside]
            return


def coexistence(tree):
    """On the main path's lengths: the distinct stable homogeneous structures of all branches.

    Returns ``(labels, count, energy_gap)``: per main-path length, the labels joined by
    '|' (the main path's first), their number, and the energy of the main path minus
    the lowest energy of a stable branch there (energy unit; 0 where the main path is
    the lowest or alone).  Stable: converged (the sweep's stability test passed).
    """
    main = tree[0].data
    labels, count, gap = [], [], []
    for s, length in enumerate(main["length"]):
        found, energies = [], []
        for branch in tree:
            t = _state_at(branch, length)
            if t is None or not bool(branch.data["converged"][t]):
                continue
            energies.append(float(branch.data["energy"][t]))
            label = str(branch.data["structure"][t])
            if label not in NOT_HOMOGENEOUS and label not in found:
                found.append(label)
        labels.append("|".join(found))
        count.append(len(found))
        gap.append(float(main["energy"][s]) - min(energies) if energies else 0.0)
    return np.array(labels, dtype=object), np.array(count, dtype=int), np.array(gap, dtype=float)


def check_branches(branches, settings):
    """``branches`` — None or a dict with ``depth`` (≥ 0) and ``width`` (≥ 1) — checked before any
    work against the sweep ``settings`` (the branches start at the bifurcations, so
    ``bifurcation_tol`` must be set); returns the complete dict or None."""
    if branches is None:
        return None
    if not isinstance(branches, dict):
        raise ValueError(f"branches must be None or a dict with 'depth' and 'width', got {branches!r}")
    if settings.bifurcation_tol is None:
        raise ValueError("branches needs bifurcation_tol (the branches start at the located bifurcations)")
    unknown = set(branches) - set(BRANCH_DEFAULTS)
    if unknown:
        raise ValueError(f"branches takes 'depth' and 'width', got {sorted(unknown)}")
    branches = {**BRANCH_DEFAULTS, **branches}
    return {"depth": check_int("branches depth", branches["depth"], low=0),
            "width": check_int("branches width", branches["width"], low=1)}


def branch_tree(atoms, main, to, step, branches, settings):
    """The tree of :func:`follow_branches` from a computed main path ``main`` (a SweepResult with
    bifurcations), with ``branches`` (:func:`check_branches`) and the main path's sweep
    ``settings``; lengths in D."""
    return follow_branches(atoms, to=to, step=step, main=main, depth=branches["depth"], width=branches["width"],
                           bifurcation_tol=settings.bifurcation_tol, settings=settings.replace(bifurcation_tol=None))


def branch_groups(tree):
    """The branches (all but the main path) as nested dicts for :func:`ase_bubbles.storage.write_group`.

    One entry ``'<index>'`` per branch: its datasets and the scalars ``parent``,
    ``bifurcation``, ``side``, ``depth``, ``joined_into``, ``joined_at``; plus the
    main-path ``coexisting`` labels, ``coexisting_count`` and ``energy_above_lowest``
    (:func:`coexistence`).
    """
    groups = {}
    for branch in tree[1:]:
        groups[str(branch.index)] = {**branch.data, "parent": branch.parent, "bifurcation": branch.bifurcation,
                                     "side": branch.side, "depth": branch.depth, "joined_into": branch.joined_into,
                                     "joined_at": branch.joined_at}
    labels, count, gap = coexistence(tree)
    return {"branches": groups, "coexisting": labels, "coexisting_count": count, "energy_above_lowest": gap}
