"""Table A1 hard-sphere lengths, their N → ∞ limits, and the ideal packings behind them.

Lengths in D throughout.
"""

import math
from functools import partial

import numpy as np
import pytest

from ase_bubbles import hardspheres as hs
from ase_bubbles import ideal

# Table A1 of the source paper as printed (None = "N/A").
PRINTED = {
    "doublet": (8.73, 10.73),
    "zipper_end_corrected": (6.30, 7.30),
    "zipper": (5.50, 6.50),
    "2-2-0-A": (4.85, 5.56),
    "3-2-1": (3.85, 4.48),
    "2-2-0-B": (3.83, 4.54),
    "3-3-0": (None, 3.45),
    "4-2-2": (3.0, 3.5),
}
PRINTED_LIMIT = {"doublet": 1.0, "zipper_end_corrected": 0.5, "zipper": 0.5, "2-2-0-A": 0.35,
                 "3-2-1": 0.32, "2-2-0-B": 0.354, "3-3-0": 0.27, "4-2-2": 0.25}

# docs/theory.md: Analytic results, typed in independently of the module: (spacing per sphere, centre radius).
PHYSICS_MD = {
    "1-1-0": (1.0, 0.0),
    "2-1-1": (0.5, math.sqrt(3) / 4),
    "2-2-0": (1 / (2 * math.sqrt(2)), 0.5),
    "3-2-1": (1 / math.sqrt(10), 3 * math.sqrt(3) / 10),
    "3-3-0": (math.sqrt(2 / 3) / 3, 1 / math.sqrt(3)),
    "4-2-2": (0.25, math.sqrt(3 / 8)),
}
# Source paper Table 1: contacts of a sphere in the middle section; spheres per layer.
TABLE1_CONTACTS = {"1-1-0": 2, "2-1-1": 4, "2-2-0": 5, "3-2-1": 6, "3-3-0": 6, "4-2-2": 6}
PER_LAYER = {"1-1-0": 1, "2-1-1": 1, "2-2-0": 2, "3-2-1": 1, "3-3-0": 3, "4-2-2": 2}

# The packing each Table A1 formula describes.
PACKINGS = {
    "doublet": ideal.doublet,
    "zipper_end_corrected": partial(ideal.zipper, end_corrected=True),
    "zipper": partial(ideal.zipper, end_corrected=False),
    "2-2-0-A": partial(ideal.tetrahedral_220, variant="A"),
    "3-2-1": partial(ideal.boerdijk_coxeter, ends="helix"),
    "2-2-0-B": partial(ideal.tetrahedral_220, variant="B"),
    "3-3-0": ideal.triangular_330,
    "4-2-2": ideal.four_pillar_422,
    "3-2-1-edge": partial(ideal.boerdijk_coxeter, ends="edge"),
    "3-2-1-B": partial(ideal.boerdijk_coxeter, ends="pair"),
}
ALL = hs.STRUCTURES + hs.OTHER_STRUCTURES


def distances(pos):
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
    d[np.diag_indices(len(pos))] = np.inf
    return d


@pytest.mark.parametrize("structure", hs.STRUCTURES)
def test_printed_table_a1(structure):
    (row,) = [r for r in hs.table_a1((10, 12)) if r.structure == structure]
    for value, printed in zip(row.lengths, PRINTED[structure]):
        if printed is None:
            assert value is None
        else:
            assert round(value, 2) == pytest.approx(printed, abs=1e-12)
    digits = len(str(PRINTED_LIMIT[structure]).split(".")[1])
    assert round(row.limit, digits) == pytest.approx(PRINTED_LIMIT[structure], abs=1e-12)


def test_table_order_and_text():
    assert hs.STRUCTURES == tuple(PRINTED)
    text = hs.format_table_a1()
    assert "N/A" in text and "8.73" in text and "3.45" in text


def test_n12_column_is_not_monotonic():
    # docs/theory.md: Analytic results: 3-2-1 is shorter than 2-2-0-B at N = 12 although it comes first.
    L = dict((r.structure, r.lengths[0]) for r in hs.table_a1((12,)))
    assert L["3-2-1"] < L["2-2-0-B"]


def test_other_ends_of_the_helix():
    """3-2-1 with one sphere on each end edge lies between 2-2-0-A and 2-2-0-B, with pairs below
    2-2-0-B: the paper's N = 12 sequence 2-2-0-A, 3-2-1, 2-2-0-B, 3-2-1-B."""
    L = {s: hs.hard_sphere_length(s, 12) for s in ALL}
    assert L["2-2-0-A"] > L["3-2-1-edge"] > L["2-2-0-B"] > L["3-2-1-B"] > L["3-3-0"]
    assert (round(L["3-2-1-edge"], 2), round(L["3-2-1-B"], 2)) == (5.17, 4.24)
    assert [r.structure for r in hs.table_a1()] == list(hs.STRUCTURES)


def test_limits_match_physics_md():
    assert hs.INFINITE_N.keys() == PHYSICS_MD.keys()
    for key, (spacing, radius) in PHYSICS_MD.items():
        assert hs.INFINITE_N[key] == pytest.approx((spacing, radius), abs=1e-15)


@pytest.mark.parametrize("structure", ALL)
def test_large_n_limit(structure):
    spacing = PHYSICS_MD[hs.notation(structure)][0]
    assert hs.limit_length_per_sphere(structure) == pytest.approx(spacing, abs=1e-15)
    for n in (600, 6000, 60000):
        # L = N·spacing + O(1): the per-sphere length converges like 1/N.
        assert abs(hs.hard_sphere_length(structure, n) / n - spacing) < 3.0 / n


@pytest.mark.parametrize("structure, n", [("2-2-0-A", 11), ("2-2-0-B", 9), ("3-3-0", 10), ("3-3-0", 14),
                                          ("doublet", 3), ("2-2-0-A", 2), ("zipper_end_corrected", 2)])
def test_not_applicable_raises(structure, n):
    assert not hs.applicable(structure, n)
    with pytest.raises(ValueError, match="not applicable"):
        hs.hard_sphere_length(structure, n)


@pytest.mark.parametrize("bad", [0, -2, 2.5, True, "10"])
def test_bad_n(bad):
    with pytest.raises(ValueError):
        hs.hard_sphere_length("zipper", bad)


def test_unknown_structure():
    with pytest.raises(ValueError, match="structure must be one of"):
        hs.hard_sphere_length("2-1-1", 10)


@pytest.mark.parametrize("structure", ALL)
def test_formula_is_the_length_of_a_hard_packing(structure):
    """Each formula is the cap separation of an explicit packing, for odd N too where accepted."""
    for n in range(1, 26):
        if not hs.applicable(structure, n):
            continue
        pos = PACKINGS[structure](n)
        L = hs.hard_sphere_length(structure, n)
        assert pos[:, 2].min() == pytest.approx(0.5, abs=1e-12)
        assert pos[:, 2].max() == pytest.approx(L - 0.5, abs=1e-12)
        if n > 1:
            assert distances(pos).min() > 1 - 1e-12


@pytest.mark.parametrize("notation", list(PHYSICS_MD))
def test_infinite_structure_is_a_valid_hard_sphere_packing(notation):
    """Independent check of the N → ∞ column: a long uniform segment from :mod:`ideal`."""
    n = 60
    pos = ideal.uniform(notation, n)
    spacing, radius = PHYSICS_MD[notation]
    d = distances(pos)
    assert d.min() == pytest.approx(1.0, abs=1e-12)  # hard, and touching
    z = pos[:, 2]
    middle = np.abs(z - 0.5 * (z.min() + z.max())) < 0.3 * (z.max() - z.min())
    touching = np.sum(np.abs(d - 1.0) < 1e-9, axis=1)
    assert np.all(touching[middle] == TABLE1_CONTACTS[notation])
    # nothing else nearly touching: the contacts are robust to small perturbations
    assert np.all((np.abs(d - 1.0) < 1e-9) | (d > 1.2))
    assert np.hypot(pos[:, 0], pos[:, 1]) == pytest.approx(np.full(n, radius), abs=1e-12)
    m = PER_LAYER[notation]
    zs = np.sort(z)
    assert zs[m:] - zs[:-m] == pytest.approx(np.full(n - m, m * spacing), abs=1e-12)


@pytest.mark.parametrize("notation", list(PHYSICS_MD))
def test_infinite_structure_length_per_sphere(notation):
    for n in (60, 600):
        L = ideal.ideal_length(ideal.uniform(notation, n))
        assert abs(L / n - PHYSICS_MD[notation][0]) < 1.0 / n
