"""Building a line of bubbles on the axis between the caps.

Units: lengths in D.
"""

import numpy as np
from ase import Atoms

from .validation import check_int, check_number

#: Default width of the cell's xy face in D: wide enough for every packing (4-2-2 has
#: centre radius √(3/8) ≈ 0.61) to sit inside the box that ``ase gui`` draws.
DEFAULT_WIDTH = 3.0


def make_chain(n, length=None, diameters=None, perturbation=0.0, seed=None, width=DEFAULT_WIDTH, symbol="X"):
    """A straight chain of ``n`` bubbles on the axis, the caps given by the cell.

    Centres are spaced so that neighbouring surfaces and the caps share the
    free length equally; at ``length = sum(diameters)`` they just touch.

    Parameters
    ----------
    n : int
        Number of bubbles (≥ 1).
    length : float, optional
        Cap separation L in D (default: the sum of the diameters, just touching).
    diameters : sequence of float, optional
        Bubble diameters in D (default: all 1).  Stored as the per-atom array
        ``atoms.arrays['diameters']`` (so slicing and reordering keep them).
    perturbation : float
        Amplitude in D of a seeded random transverse displacement that breaks the
        symmetry of the straight chain (0 for an exactly straight chain).
    seed : int, optional
        Seed of the perturbation.
    width : float
        Width of the square xy face of the cell in D; the axis is at its centre.
    symbol : str
        Chemical symbol used for the bubbles (``'X'``; see the gui config).

    Returns
    -------
    ase.Atoms
        Cell ``diag(width, width, L)``, no periodicity.
    """
    n = check_int("n (number of bubbles)", n, low=1)
    if diameters is None:
        diameters = np.ones(n)
    diameters = np.asarray(diameters, dtype=float)
    if diameters.shape != (n,) or not np.all(np.isfinite(diameters)) or np.any(diameters <= 0):
        raise ValueError(f"diameters must be {n} finite numbers > 0 (in D), got {diameters!r}")
    total = float(diameters.sum())
    length = total if length is None else check_number("length (cap separation in D)", length, low=0.0, low_open=True)
    perturbation = check_number("perturbation (D)", perturbation, low=0.0)
    width = check_number("width (D)", width, low=0.0, low_open=True)

    gap = (length - total) / (n + 1)
    z = gap * np.arange(1, n + 1) + np.cumsum(diameters) - 0.5 * diameters
    positions = np.zeros((n, 3))
    positions[:, 0] = positions[:, 1] = 0.5 * width
    positions[:, 2] = z
    if perturbation > 0:
        positions[:, :2] += perturbation * np.random.default_rng(seed).uniform(-1, 1, (n, 2))
    atoms = Atoms([symbol] * n, positions=positions,
                  cell=np.diag([width, width, length]), pbc=False)
    atoms.new_array("diameters", diameters)
    record_diameters(atoms)
    return atoms


#: ``atoms.info`` key of the diameters' record (a list, D), kept by formats that drop per-atom arrays (.traj).
INFO_KEY = "diameters"


def bubble_diameters(atoms):
    """Diameters in D of the bubbles of ``atoms`` (N,).

    ``atoms.arrays['diameters']`` if present; else the record ``atoms.info['diameters']``
    (:func:`record_diameters`: what a .traj keeps, which drops per-atom arrays) if there is one;
    else 1 for every bubble.  Raises ``ValueError`` for diameters that are not finite and > 0, and
    for a record whose length is not the number of bubbles (atoms sliced after it was written).
    """
    d = atoms.arrays.get("diameters")
    source = "atoms.arrays['diameters']"
    if d is None and INFO_KEY in atoms.info:
        d, source = np.asarray(atoms.info[INFO_KEY], dtype=float), f"atoms.info[{INFO_KEY!r}]"
        if d.shape != (len(atoms),):
            raise ValueError(f"{source} holds {d.size} diameters for {len(atoms)} bubbles (the atoms were sliced "
                             "after it was recorded): set atoms.arrays['diameters'] or call record_diameters")
    if d is None:
        return np.ones(len(atoms))
    if not (np.isfinite(d).all() and (d > 0).all()):
        raise ValueError(f"{source} must be finite numbers > 0 (D)")
    return d


def record_diameters(atoms):
    """Copy ``atoms.arrays['diameters']`` (D) into ``atoms.info['diameters']`` (a list).

    Equal bubbles of diameter 1 need no record (the default): a stale one is removed.  Atoms
    without the per-atom array keep their record as it is.  ASE's .traj keeps ``info`` but no
    per-atom array of a package, so the record carries a polydisperse chain's sizes through it
    (docs/files.md); :func:`bubble_diameters` reads it, :func:`restore_diameters` turns it back
    into the per-atom array.  Call it again after reordering or slicing the atoms.
    """
    d = atoms.arrays.get("diameters")
    if d is None:
        return
    if np.all(d == 1.0):
        atoms.info.pop(INFO_KEY, None)
    else:
        atoms.info[INFO_KEY] = np.asarray(d, dtype=float).tolist()


def restore_diameters(atoms):
    """Set ``atoms.arrays['diameters']`` (D) from the record (``info['diameters']``, or a database row's
    ``info['data']['diameters']``) if the atoms have no per-atom diameters; return them (N,).

    Raises ``ValueError`` (:func:`bubble_diameters`) for a record that does not fit the atoms.
    """
    if "diameters" not in atoms.arrays:
        data = atoms.info.get("data")
        if INFO_KEY not in atoms.info and isinstance(data, dict) and INFO_KEY in data:
            atoms.info[INFO_KEY] = np.asarray(data[INFO_KEY], dtype=float).tolist()
        if INFO_KEY in atoms.info:
            atoms.new_array("diameters", np.array(bubble_diameters(atoms), dtype=float))
    return bubble_diameters(atoms)
