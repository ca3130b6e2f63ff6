"""Structures along a sweep, and the cap separations where they change.

Each relaxed state is named by :func:`ase_bubbles.structures.classify` using the
calculator's own contact list (Morse–Witten contacts can form beyond D and end
before it; soft-sphere contacts are the overlapping pairs).

The transitions of a sweep (:func:`locate_transitions`) are found by
refining every recorded step across which anything changes *underneath* the
label too: the :func:`signature` of a state is its label and its contact
numbers (sorted: the contact graph's degree sequence, blind to relabelling),
so a window of a homogeneous structure hidden inside an inhomogeneous stretch,
or inside a step whose two ends carry the same label, is looked for wherever
contacts form or break.  A step [L_a, L_b] whose end signatures differ is
split at its midpoint, relaxed there *from the state on the uncompressed side*
(so the quasi-static path, hysteresis included, is respected), and both halves
are refined in turn, until the halves whose ends still differ are no longer
than ``tol`` (:func:`refine_step`).  If relaxing at the step's lower end from
the last refined state does not give the recorded label, the refinement has
followed another branch than the sweep (e.g. past a pitchfork, the twisted
zipper where the sweep kept the achiral one): its states with labels other
than the step's two ends are dropped.  The transitions are the label changes
along the resulting sequence of states, recorded and refined — so the list is
a chain: each entry's ``after`` is the next entry's ``before``, the first
``before`` is the first step's label and the last ``after`` the last step's
(:func:`check_chain`, applied to every sweep).  A window narrower than ``tol``,
or one entered and left between two states of equal signature, can still be
missed.

Units: lengths in D.
"""

from dataclasses import dataclass

import numpy as np

from ..caps import cap_separation, cell_axis
from ..chain import bubble_diameters
from ..kernels.neighbours import candidate_pairs
from ..structures import classify
from .parameters import CAP_SEPARATION


def calculator_contacts(atoms):
    """Contact pairs ``results['contact_pairs']`` of the last calculation (None if absent)."""
    results = atoms.calc.results if atoms.calc is not None else {}
    return results.get("contact_pairs")


def classify_atoms(atoms, params=None):
    """:func:`~ase_bubbles.structures.classify` of ``atoms`` with its calculator's contacts.

    Pairs that touch exactly without load (centre distance equal to the sum of
    the radii, to 1e-9 relative — e.g. the chain at L = N) are counted as
    contacts too: the calculator lists only loaded ones.
    """
    atoms.get_forces()
    contacts = calculator_contacts(atoms)
    if contacts is not None:
        radii = 0.5 * bubble_diameters(atoms)
        i, j, _, dist = candidate_pairs(atoms.positions, 2.0 * radii.max() * (1 + 1e-9))
        touching = np.column_stack([i, j])[dist <= (radii[i] + radii[j]) * (1 + 1e-9)]
        # duplicates are fine: classify keeps each pair once
        contacts = np.concatenate([np.asarray(contacts, dtype=int).reshape(-1, 2), touching])
    return classify(atoms.positions, L=cap_separation(atoms), contacts=contacts, axis=cell_axis(atoms),
                    params=params)


@dataclass
class Transition:
    """A change of structure: ``before`` at ``bracket[0]``, ``after`` at ``bracket[1]`` (D).

    ``reproduced`` is False when relaxing from the state before the bracket does
    not give the recorded lower label — the sweep step and the refinement took
    different branches (e.g. at a symmetric pitchfork); ``after`` is then the
    sweep's label and ``length`` the lower end of the bracket
    (:func:`locate_transitions`).
    """

    length: float
    bracket: tuple
    before: str
    after: str
    reproduced: bool = True


def transition_arrays(transitions):
    """HDF5-ready arrays of a list of :class:`Transition` (lengths in D)."""
    return {
        "transition_length": np.array([t.length for t in transitions], dtype=float),
        "transition_bracket": np.array([t.bracket for t in transitions], dtype=float).reshape(-1, 2),
        "transition_from": np.array([t.before for t in transitions], dtype=object),
        "transition_to": np.array([t.after for t in transitions], dtype=object),
        "transition_reproduced": np.array([t.reproduced for t in transitions], dtype=bool),
    }


@dataclass
class Sample:
    """A relaxed state along a sweep: cap separation (D), positions (N, 3), label, :func:`signature`."""

    length: float
    positions: np.ndarray
    label: str
    signature: tuple
    recorded: bool = True
    #: For a recorded state: relaxing at its L from the state before it (recorded or refined) gives its label.
    reached: bool = True


def signature(label, contacts):
    """What refinement compares between states: the label and the sorted contact numbers."""
    return label, tuple(sorted(int(c) for c in np.asarray(contacts).ravel()))


def _relaxed_sample(atoms, upper, target, relax_at, params, parameter=CAP_SEPARATION):
    """Relax at ``target`` from the ``upper`` sample; the new Sample, or None if it did not converge.
    ``parameter``: what the sweep varies (:mod:`ase_bubbles.protocol.parameters`; a Sample's ``length`` is
    its value)."""
    atoms.positions = upper.positions
    parameter.set(atoms, upper.length)
    if not relax_at(target):
        return None
    label = classify_atoms(atoms, params).label
    return Sample(float(target), atoms.positions.copy(), label,
                  signature(label, atoms.calc.results["contacts"]), recorded=False)


def refine_step(atoms, upper, lower, relax_at, tol, params=None, parameter=CAP_SEPARATION):
    """The states inside the step ``upper`` → ``lower`` (two :class:`Sample`) needed to resolve it to ``tol``.

    Parameters
    ----------
    atoms : ase.Atoms
        Calculator and trap attached; its positions are overwritten.
    upper, lower : Sample
        The recorded states at the step's ends (``upper`` on the uncompressed side).
    relax_at : callable(target_length) -> bool
        Moves the cap of ``atoms`` to the target and relaxes from its current
        state; returns convergence.
    tol : float
        Length (D) below which a step whose ends differ is not split further.
    parameter : parameter object
        What the sweep varies (:mod:`ase_bubbles.protocol.parameters`, default L); ``tol``, the targets and
        the samples' ``length`` are then values of it (k in force per D).

    Returns
    -------
    list of Sample
        The interior states, ordered from ``upper`` to ``lower``.  A midpoint whose
        relaxation does not converge is left out and its interval not refined.
    """
    if upper.signature == lower.signature or abs(upper.length - lower.length) <= tol * (1 + 1e-9):
        return []
    middle = _relaxed_sample(atoms, upper, 0.5 * (upper.length + lower.length), relax_at, params, parameter)
    if middle is None:
        return []
    return (refine_step(atoms, upper, middle, relax_at, tol, params, parameter) + [middle]
            + refine_step(atoms, middle, lower, relax_at, tol, params, parameter))


def transitions_along(samples):
    """The label changes along ``samples`` (ordered along the sweep) as a chain of :class:`Transition`.

    Each change between consecutive samples a → b is a Transition at the
    bracket's midpoint; where b is a recorded state that relaxing from a does
    not reach (``b.reached`` False), it is marked ``reproduced = False`` (the
    sweep took another branch there than a relaxation from the upper side
    does), its length then b's L.
    """
    found = []
    for a, b in zip(samples[:-1], samples[1:]):
        if a.label != b.label:
            length = 0.5 * (a.length + b.length) if b.reached else b.length
            found.append(Transition(length, (a.length, b.length), a.label, b.label, b.reached))
    return found


def check_chain(transitions, first_label, last_label):
    """Raise ``RuntimeError`` unless ``transitions`` chain from ``first_label`` to ``last_label``.

    Chain: each entry's ``after`` is the next entry's ``before``; the first
    ``before`` is ``first_label`` and the last ``after`` is ``last_label`` (no
    entries: the two labels are equal).
    """
    labels = [first_label] + [x for t in transitions for x in (t.before, t.after)] + [last_label]
    pairs = list(zip(labels[::2], labels[1::2]))
    broken = [k for k, (end, start) in enumerate(pairs) if end != start]
    if broken:
        raise RuntimeError(f"transition list is not a chain (from {first_label!r} to {last_label!r}): "
                           + "; ".join(f"{t.length:.4g}: {t.before} -> {t.after}" for t in transitions))


def locate_transitions(atoms, lengths, positions, labels, contacts, relax_at, tol, params=None,
                       parameter=CAP_SEPARATION):
    """Every change of structure along recorded steps, hidden ones included; restores the last state.

    ``lengths`` (D; or the values of ``parameter``, e.g. k for a sweep in k at fixed L), ``positions``,
    ``labels`` and ``contacts`` are the recorded steps in sweep order; ``relax_at``, ``tol`` and
    ``parameter`` as in :func:`refine_step`.
    Returns the chain of :class:`Transition` (checked by :func:`check_chain`).
    """
    recorded = [Sample(float(L), np.asarray(p), str(lab), signature(lab, c))
                for L, p, lab, c in zip(lengths, positions, labels, contacts)]
    samples = recorded[:1]
    for upper, lower in zip(recorded[:-1], recorded[1:]):
        interior = refine_step(atoms, upper, lower, relax_at, tol, params, parameter)
        last = interior[-1] if interior else upper
        if last.signature != lower.signature:  # else the refinement stopped on a state like the recorded one
            check = _relaxed_sample(atoms, last, lower.length, relax_at, params, parameter)
            lower.reached = check is not None and check.label == lower.label
            if not lower.reached:
                # the refinement followed another branch than the sweep: keep only its states that carry
                # the step's own labels, not structures of that other branch
                interior = [x for x in interior if x.label in (upper.label, lower.label)]
        samples.extend(interior)
        samples.append(lower)
    found = transitions_along(samples)
    if recorded:
        check_chain(found, recorded[0].label, recorded[-1].label)
        atoms.positions = recorded[-1].positions
        parameter.set(atoms, recorded[-1].length)
    return found
