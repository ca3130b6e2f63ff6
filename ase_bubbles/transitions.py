"""Structures along a sweep, and the cap separations where they change.

Each relaxed state is named by :func:`ase_bubbles.structures.classify` using the
calculator's own contact list (Morse–Witten contacts can form beyond D and end
before it; soft-sphere contacts are the overlapping pairs).  A transition
between two recorded steps is located by bisection on L: every trial
relaxes at the midpoint *from the state on the uncompressed side* (so the
quasi-static path, hysteresis included, is respected) and moves the bracket
end whose label it shares, until the bracket is shorter than ``tol``.

Units: lengths in D.
"""

from dataclasses import dataclass

import numpy as np

from .caps import cap_separation, cell_axis, set_cap_separation
from .chain import bubble_diameters
from .kernels.neighbours import candidate_pairs
from .structures import classify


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
        contacts = np.unique(np.concatenate([np.asarray(contacts, dtype=int).reshape(-1, 2), touching]), axis=0)
    return classify(atoms.positions, L=cap_separation(atoms), contacts=contacts, axis=cell_axis(atoms),
                    params=params)


@dataclass
class Transition:
    """A change of structure: ``before`` at ``bracket[0]``, ``after`` at ``bracket[1]`` (D).

    ``reproduced`` is False when relaxing from the upper state never gave the
    recorded lower label inside the bracket — the sweep step and the bisection
    took different branches (e.g. at a symmetric pitchfork); ``after`` is then
    the sweep's label and ``length`` the lower end of the bracket.
    """

    length: float
    bracket: tuple
    before: str
    after: str
    reproduced: bool = True


def bisect_transition(atoms, upper_positions, upper_length, lower_length, relax_at, tol, params=None,
                      lower_label=None):
    """Locate the label change between ``upper_length`` (state given) and ``lower_length``.

    Parameters
    ----------
    atoms : ase.Atoms
        Calculator and trap attached; its positions are overwritten.
    upper_positions, upper_length :
        The relaxed state on the uncompressed side of the bracket (D).
    lower_length : float
        The other end of the bracket (D), whose label differs.
    relax_at : callable(target_length) -> bool
        Moves the cap of ``atoms`` to the target and relaxes; returns convergence.
    tol : float
        Bracket length (D) at which to stop.
    lower_label : str, optional
        The label recorded at ``lower_length``, reported (with
        ``reproduced=False``) if no relaxation from the upper side gives a
        different label.

    Returns
    -------
    Transition
    """
    atoms.positions = upper_positions
    set_cap_separation(atoms, upper_length)
    before = classify_atoms(atoms, params).label
    hi, hi_pos, lo = upper_length, upper_positions.copy(), lower_length
    after = None
    while abs(hi - lo) > tol:
        mid = 0.5 * (hi + lo)
        atoms.positions = hi_pos
        set_cap_separation(atoms, hi)
        relax_at(mid)
        label = classify_atoms(atoms, params).label
        if label == before:
            hi, hi_pos = mid, atoms.positions.copy()
        else:
            lo, after = mid, label
    if after is None:  # never sampled inside: the label at the lower end stands
        atoms.positions = hi_pos
        set_cap_separation(atoms, hi)
        relax_at(lo)
        after = classify_atoms(atoms, params).label
        if after == before and lower_label is not None and lower_label != before:
            return Transition(lo, (hi, lo), before, lower_label, reproduced=False)
    return Transition(0.5 * (hi + lo), (hi, lo), before, after)


def transition_arrays(transitions):
    """HDF5-ready arrays of a list of :class:`Transition` (lengths in D)."""
    return {
        "transition_length": np.array([t.length for t in transitions], dtype=float),
        "transition_bracket": np.array([t.bracket for t in transitions], dtype=float).reshape(-1, 2),
        "transition_from": np.array([t.before for t in transitions], dtype=object),
        "transition_to": np.array([t.after for t in transitions], dtype=object),
        "transition_reproduced": np.array([t.reproduced for t in transitions], dtype=bool),
    }
