"""Hard-sphere lengths of the homogeneous line structures (source paper, Table A1).

Units: lengths in bubble diameters D, so every length returned here reads
directly as L/D.  N is the number of spheres.

The closed forms are those of the paper's Table A1 (all checked against its
printed N = 10, 12 columns, docs/theory.md: Analytic results).  Each is the cap separation of an
explicit hard-sphere packing at contact; :mod:`ase_bubbles.ideal` builds those
packings and the tests check the formulas against them, including odd N.

Not applicable
--------------
:func:`hard_sphere_length` raises ``ValueError`` when the structure cannot be
built with N spheres (never NaN): the 2-2-0 structures are stacks of dimers and
need even N, 3-3-0 is a stack of triangles and needs N mod 3 = 0, and every
structure has a smallest N.  The paper restricts Table A1 to even N "for
simplicity"; the doublet, zipper, 3-2-1 and 4-2-2 formulas are nevertheless
exact for odd N too (4-2-2 then ends in a single sphere, with the same L), so
they are accepted.  :func:`table_a1` reports a not-applicable entry as ``None``
(the paper's "N/A").

Ends of 3-2-1 (beyond Table A1)
-------------------------------
Table A1's "3-2-1 (Boerdijk–Coxeter)" is the *uniform* helix; the paper notes
that its simulated 3-2-1 does not match this length, "presumably due to some
end effect".  Two other ends are offered (:func:`ase_bubbles.ideal.boerdijk_coxeter`),
both seen in this package's soft-sphere sweeps: '3-2-1-edge', one sphere on
each end edge of an (N − 2)-sphere helix (after 2-2-0-A), and '3-2-1-B', a
touching pair on each cap (after 2-2-0-B):

    L/D = 1 + (N − 4 + 3√3)/√10   ('3-2-1-edge'; 4.54 at N = 10, 5.17 at N = 12)
    L/D = 1 + (N − 6 + 3√2)/√10   ('3-2-1-B';    3.61 at N = 10, 4.24 at N = 12)

They fall between 2-2-0-A and 2-2-0-B, and below 2-2-0-B, as in the paper's
sequence 2-2-0-A → 3-2-1 → 2-2-0-B → 3-2-1-B for N = 12.  They are not part
of :data:`STRUCTURES` or :func:`table_a1`.
"""

import math
from collections import namedtuple

from .validation import check_int

SQRT2 = math.sqrt(2.0)
SQRT3 = math.sqrt(3.0)

#: N → ∞ limit of each phyllotactic structure: (axial spacing per sphere,
#: centre distance from the axis), both in D (docs/theory.md: Analytic results; Winkelmann et al.).
INFINITE_N = {
    "1-1-0": (1.0, 0.0),
    "2-1-1": (0.5, SQRT3 / 4.0),
    "2-2-0": (1.0 / (2.0 * SQRT2), 0.5),
    "3-2-1": (1.0 / math.sqrt(10.0), 3.0 * SQRT3 / 10.0),
    "3-3-0": (math.sqrt(2.0 / 3.0) / 3.0, 1.0 / SQRT3),
    "4-2-2": (0.25, math.sqrt(3.0 / 8.0)),
}

# name: (formula text, L(N), smallest N, divisor of N, phyllotactic notation)
_TABLE = {
    "doublet": ("1 + sqrt(3) + (N - 4)", lambda n: 1.0 + SQRT3 + (n - 4), 4, 1, "1-1-0"),
    "zipper_end_corrected": ("(sqrt(13) - 1 + N)/2", lambda n: 0.5 * (math.sqrt(13.0) - 1.0 + n), 3, 1, "2-1-1"),
    "zipper": ("(1 + N)/2", lambda n: 0.5 * (1.0 + n), 1, 1, "2-1-1"),
    "2-2-0-A": ("1 + sqrt(3) - sqrt(2) + N/(2 sqrt(2))",
                lambda n: 1.0 + SQRT3 - SQRT2 + n / (2.0 * SQRT2), 4, 2, "2-2-0"),
    "3-2-1": ("1 + (N - 1)/sqrt(10)", lambda n: 1.0 + (n - 1) / math.sqrt(10.0), 1, 1, "3-2-1"),
    "2-2-0-B": ("1 - 1/sqrt(2) + N/(2 sqrt(2))", lambda n: 1.0 - 1.0 / SQRT2 + n / (2.0 * SQRT2), 2, 2, "2-2-0"),
    "3-3-0": ("1 + sqrt(2/3) (N/3 - 1)", lambda n: 1.0 + math.sqrt(2.0 / 3.0) * (n / 3.0 - 1.0), 3, 3, "3-3-0"),
    "4-2-2": ("1 + floor((N - 1)/2)/2", lambda n: 1.0 + 0.5 * ((n - 1) // 2), 1, 1, "4-2-2"),
    "3-2-1-edge": ("1 + (N - 4 + 3 sqrt(3))/sqrt(10)",
                   lambda n: 1.0 + (n - 4 + 3.0 * SQRT3) / math.sqrt(10.0), 4, 1, "3-2-1"),
    "3-2-1-B": ("1 + (N - 6 + 3 sqrt(2))/sqrt(10)",
                lambda n: 1.0 + (n - 6 + 3.0 * SQRT2) / math.sqrt(10.0), 6, 1, "3-2-1"),
}

#: Structures of Table A1, in the paper's row order.
STRUCTURES = tuple(_TABLE)[:8]
#: Further structures accepted by :func:`hard_sphere_length` (see the module notes).
OTHER_STRUCTURES = tuple(_TABLE)[8:]

#: One row of :func:`table_a1`: ``lengths[k]`` is L/D for ``N_values[k]`` or None (N/A);
#: ``limit`` is L/(N D) for N → ∞.
TableA1Row = namedtuple("TableA1Row", "structure formula lengths limit")


def _entry(structure):
    try:
        return _TABLE[structure]
    except KeyError:
        raise ValueError(f"structure must be one of {', '.join(map(repr, _TABLE))}, got {structure!r}") from None


def notation(structure):
    """Phyllotactic notation ('1-1-0', '2-1-1', ...) of a Table A1 structure."""
    return _entry(structure)[4]


def applicable(structure, N):
    """True if ``structure`` can be built from ``N`` hard spheres (see module notes)."""
    _, _, n_min, divisor, _ = _entry(structure)
    N = check_int("N (number of spheres)", N, low=1)
    return N >= n_min and N % divisor == 0


def hard_sphere_length(structure, N):
    """Cap separation L/D of N hard spheres of diameter D in ``structure`` (Table A1).

    =======================  ==================================  =============
    structure                L/D                                 needs
    =======================  ==================================  =============
    'doublet'                1 + √3 + (N − 4)                    N ≥ 4
    'zipper_end_corrected'   (√13 − 1 + N)/2                     N ≥ 3
    'zipper'                 (1 + N)/2                           N ≥ 1
    '2-2-0-A'                1 + √3 − √2 + N/(2√2)               even N ≥ 4
    '3-2-1'                  1 + (N − 1)/√10                     N ≥ 1
    '2-2-0-B'                1 − 1/√2 + N/(2√2)                  even N ≥ 2
    '3-3-0'                  1 + √(2/3) (N/3 − 1)                N mod 3 = 0
    '4-2-2'                  1 + floor((N − 1)/2)/2              N ≥ 1
    '3-2-1-edge'             1 + (N − 4 + 3√3)/√10               N ≥ 4
    '3-2-1-B'                1 + (N − 6 + 3√2)/√10               N ≥ 6
    =======================  ==================================  =============

    The end-corrected zipper has its two end spheres on the axis (as in the
    paper's simulations); '3-2-1' is the uniform Boerdijk–Coxeter helix; the
    last two are not in Table A1 (module notes).

    Parameters
    ----------
    structure : str
        One of :data:`STRUCTURES` or :data:`OTHER_STRUCTURES`.
    N : int
        Number of spheres.

    Returns
    -------
    float
        L/D, the cap separation in units of the sphere diameter D.

    Raises
    ------
    ValueError
        Unknown structure, or the structure cannot be built with N spheres.
    """
    formula, length, n_min, divisor, _ = _entry(structure)
    N = check_int("N (number of spheres)", N, low=1)
    if N < n_min or N % divisor:
        need = f"N >= {n_min}" + (f" and N divisible by {divisor}" if divisor > 1 else "")
        raise ValueError(f"{structure!r} is not applicable to N = {N}: it needs {need}")
    return float(length(N))


def limit_length_per_sphere(structure):
    """L/(N D) for N → ∞: the axial spacing per sphere of the structure's notation, in D."""
    return INFINITE_N[notation(structure)][0]


def table_a1(N_values=(10, 12)):
    """Table A1 of the paper for the given N.

    Parameters
    ----------
    N_values : sequence of int
        Numbers of spheres (the paper uses 10 and 12).

    Returns
    -------
    list of TableA1Row
        One row per structure in :data:`STRUCTURES`: ``(structure, formula,
        lengths, limit)`` with ``lengths`` the L/D values (D = sphere diameter)
        aligned with ``N_values`` (``None`` where not applicable) and ``limit``
        = L/(N D) for N → ∞.
    """
    N_values = [check_int("N (number of spheres)", n, low=1) for n in N_values]
    rows = []
    for name in STRUCTURES:
        lengths = tuple(hard_sphere_length(name, n) if applicable(name, n) else None for n in N_values)
        rows.append(TableA1Row(name, _TABLE[name][0], lengths, limit_length_per_sphere(name)))
    return rows


def format_table_a1(N_values=(10, 12), digits=2):
    """Table A1 as text (L/D; 'N/A' where not applicable), as printed in the paper."""
    N_values = list(N_values)
    head = ["structure", "L/D"] + [f"N={n}" for n in N_values] + ["L/(ND), N->inf"]
    body = [[r.structure, r.formula] + ["N/A" if x is None else f"{x:.{digits}f}" for x in r.lengths]
            + [f"{r.limit:.{digits + 1}f}"] for r in table_a1(N_values)]
    widths = [max(len(row[k]) for row in [head] + body) for k in range(len(head))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in [head] + body)
