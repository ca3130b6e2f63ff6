"""Ideal structures (ase_bubbles.ideal) and the structure classifier (ase_bubbles.structures).

Lengths in D.  The builders are checked against neighbour rules and geometric
facts stated independently here (docs/structures.md: Naming a structure); the classifier is checked on
the builders' output and on structures constructed in this file, after
rotation about the axis, reflection, relabelling, perturbation and compression,
and on relaxed frames of this package's sweeps (soft spheres; N = 10
Morse–Witten and soft-sphere frames with their calculators' contacts).
Twisted zipper means chiral (both halves of the zipper turn the same way);
the 4-2-2 of N = 10 may have closed dimers (see ase_bubbles.structures).
"""

import math
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ase_bubbles import ideal
from ase_bubbles.structures import LABELS, ClassifierParams, classify

SQ3 = math.sqrt(3.0)
# Perturbation amplitude (D), uniform per coordinate.  A contact distance moves by
# at most 2√3·eps: 0.0035 D at contact (below the default contact_tol, 0.005),
# ~0.014 D for a structure compressed by 3 % (its contacts sit at 0.97 D).
EPS = 0.001


def eps_for(compression):
    return EPS + 0.1 * (1.0 - compression)

# 3-3-0 needs N mod 3 = 0; 3-2-1-B with N = 10 has a core of 6 helix bubbles, none
# with all 6 contacts (see test_short_pair_ended_helix_is_not_homogeneous).
CASES = [(label, n) for label in ideal.BUILDERS for n in (10, 12) if not (label in ("3-3-0", "3-2-1-B") and n == 10)]
NOTATION = {"straight": "1-1-0", "buckled": "", "doublet": "", "zipper": "2-1-1", "twisted zipper": "2-1-1",
            "2-2-0-A": "2-2-0", "2-2-0-B": "2-2-0", "3-2-1": "3-2-1", "3-2-1-B": "3-2-1",
            "4-2-2": "4-2-2", "3-3-0": "3-3-0"}
# Source paper Table 1: contacts of a bubble in the middle section.
MIDDLE = {"straight": 2, "buckled": 2, "doublet": 3, "zipper": 4, "twisted zipper": 4, "2-2-0-A": 5,
          "2-2-0-B": 5, "3-2-1": 6, "3-2-1-B": 6, "4-2-2": 6, "3-3-0": 6}


# ---------------------------------------------------------------- helpers

def contact_set(pos, tol=1e-9):
    """Touching pairs of a hard packing; asserts that nothing overlaps."""
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    iu = np.triu_indices(len(pos), 1)
    assert d[iu].min() > 1 - tol, "overlapping spheres"
    return {(int(i), int(j)) for i, j in zip(*iu) if d[i, j] < 1 + tol}


def length_of(pos):
    return float(pos[:, 2].max() + 0.5)


def rotate(pos, angle):
    c, s = math.cos(angle), math.sin(angle)
    out = pos.copy()
    out[:, 0], out[:, 1] = c * pos[:, 0] - s * pos[:, 1], s * pos[:, 0] + c * pos[:, 1]
    return out


def reflect(pos, L):
    """z -> L - z, x -> -x (a rotation by π about the y axis)."""
    out = pos.copy()
    out[:, 2] = L - out[:, 2]
    out[:, 0] *= -1
    return out


def variants(pos, L, rng, eps=EPS):
    """The same structure seen in different ways: (name, positions, L)."""
    perm = rng.permutation(len(pos))
    noisy = lambda p: p + rng.uniform(-eps, eps, p.shape)  # noqa: E731
    squash = pos * [1, 1, 0.98]
    yield "identity", pos, L
    yield "rotated", rotate(pos, rng.uniform(0, 2 * np.pi)), L
    yield "reflected", reflect(pos, L), L
    yield "permuted", pos[perm], L
    yield "perturbed", noisy(pos), L
    yield "squashed 2%", noisy(rotate(squash, 1.0))[perm], 0.98 * L
    yield "everything", noisy(rotate(reflect(pos, L), rng.uniform(0, 2 * np.pi)))[perm], L


def zigzag(n_zip, z0, x0=SQ3 / 4):
    """n_zip spheres of a planar zipper (x = ±√3/4, spacing 1/2) from height z0."""
    j = np.arange(n_zip)
    return np.column_stack([x0 * (-1.0) ** j, np.zeros(n_zip), z0 + 0.5 * j])


def chain_with_rhombi(n, starts):
    """Straight chain with a planar rhombus (i, i+3 on the axis) starting at each index in ``starts``."""
    pos, z, i = [], 0.5, 0
    while i < n:
        if i in starts:
            pos += [[0, 0, z], [0.5, 0, z + SQ3 / 2], [-0.5, 0, z + SQ3 / 2]]
            z, i = z + SQ3, i + 3
        else:
            pos.append([0, 0, z])
            z, i = z + 1.0, i + 1
    return np.array(pos, dtype=float)


# Independent constructions from docs/structures.md: Naming a structure (not through ase_bubbles.ideal).

def own_zipper(n):
    """Closed zipper: end spheres on the axis, the rest a planar zig-zag."""
    body = zigzag(n - 2, 0.5 + math.sqrt(13) / 4)
    return np.vstack([[0, 0, 0.5], body, [0, 0, body[-1, 2] + math.sqrt(13) / 4]])


def own_layers(n, per_layer, radius, gap, turn):
    out = []
    for k in range(n // per_layer):
        for p in range(per_layer):
            a = k * turn + 2 * np.pi * p / per_layer
            out.append([radius * math.cos(a), radius * math.sin(a), 0.5 + k * gap])
    return np.array(out)


def own_helix(n):
    """Boerdijk–Coxeter helix by stacking regular tetrahedra face to face."""
    p = [np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.array([0.5, SQ3 / 2, 0.0]),
         np.array([0.5, SQ3 / 6, math.sqrt(2 / 3)])]
    while len(p) < n:
        a, b, c = p[-3:]
        normal = np.cross(b - a, c - a)
        normal /= np.linalg.norm(normal)
        p.append(p[-4] - 2 * np.dot(p[-4] - a, normal) * normal)
    return np.array(p)


OWN = {
    "straight": lambda n: np.column_stack([np.zeros(n), np.zeros(n), 0.5 + np.arange(n)]),
    "doublet": lambda n: chain_with_rhombi(n, {(n - 4) // 2}),
    "zipper": own_zipper,
    "2-2-0-B": lambda n: own_layers(n, 2, 0.5, 1 / math.sqrt(2), np.pi / 2),
    "4-2-2": lambda n: own_layers(n, 2, math.sqrt(3 / 8), 0.5, np.pi / 2),
    "3-3-0": lambda n: own_layers(n, 3, 1 / SQ3, math.sqrt(2 / 3), np.pi / 3),
}


def expected_contacts(label, n):
    """Touching pairs of the builders' output (rows in z order, layer-major), from the rules of docs/structures.md: Naming a structure."""
    path = {(i, i + 1) for i in range(n - 1)}
    if label in ("straight", "buckled"):
        return path
    if label == "doublet":
        k = (n - 4) // 2
        return path | {(k, k + 2), (k + 1, k + 3)}
    if label in ("zipper", "twisted zipper"):  # end spheres on the axis, inner i touches i±2
        return path | {(i, i + 2) for i in range(1, n - 3)}
    helix = lambda a, b: {(i, j) for i in range(a, b) for j in range(i + 1, min(i + 4, b))}  # noqa: E731
    if label == "3-2-1":  # uniform helix
        return helix(0, n)
    if label == "3-2-1-edge":  # one sphere on each end edge (i, i+1) of the helix
        return helix(1, n - 1) | {(0, 1), (0, 2), (n - 3, n - 1), (n - 2, n - 1)}
    if label == "3-2-1-B":  # a touching pair on each end edge: a regular tetrahedron
        bottom = {(0, 1), (0, 2), (0, 3), (1, 2), (1, 3)}
        return helix(2, n - 2) | bottom | {(n - 1 - j, n - 1 - i) for i, j in bottom}

    def layered(m, first, count, rule):
        idx = range(first, first + count)
        return {(i, j) for i in idx for j in idx if i < j and rule((i - first) // m, (i - first) % m,
                                                                  (j - first) // m, (j - first) % m)}

    dimer220 = lambda k, p, l, q: l == k or l == k + 1  # noqa: E731
    if label == "2-2-0-B":
        return layered(2, 0, n, dimer220)
    if label == "2-2-0-A":
        return layered(2, 1, n - 2, dimer220) | {(0, 1), (0, 2), (n - 3, n - 1), (n - 2, n - 1)}
    # Sphere p of layer k sits at angle k·turn + p·2π/m (the builders' documented order).
    if label == "4-2-2":  # layers ±1 both; two layers up (turned 180°) the sphere right above
        return layered(2, 0, n, lambda k, p, l, q: l == k + 1 or (l == k + 2 and q != p))
    if label == "3-3-0":  # own triangle; in the next layer the two at ±60°
        return layered(3, 0, n, lambda k, p, l, q: l == k or (l == k + 1 and (q - p) % 3 != 1))
    raise KeyError(label)


# ---------------------------------------------------------------- ideal builders

EDGE_ENDED = "3-2-1-edge"


def build(label, n, **kwargs):
    if label == EDGE_ENDED:
        return ideal.boerdijk_coxeter(n, ends="edge", **kwargs)
    return ideal.build(label, n, **kwargs)


@pytest.mark.parametrize("label, n", CASES + [(EDGE_ENDED, 10), (EDGE_ENDED, 12), ("3-2-1-B", 10)]
                         + [(lab, 9) for lab in ("straight", "doublet", "zipper", "3-2-1", "3-2-1-B", "4-2-2")])
def test_builder_neighbour_lists(label, n):
    pos = build(label, n)
    assert pos.shape == (n, 3)
    assert np.all(np.diff(pos[:, 2]) >= 0)
    assert pos[:, 2].min() == pytest.approx(0.5)
    assert contact_set(pos) == expected_contacts(label, n)


@pytest.mark.parametrize("label", ["straight", "doublet", "zipper", "2-2-0-B", "4-2-2", "3-3-0"])
def test_builder_matches_independent_construction(label):
    n = 12
    mine, theirs = OWN[label](n), ideal.build(label, n)
    d = np.linalg.norm(mine[:, None] - theirs[None], axis=-1)
    assert d.min(axis=1).max() < 1e-12 and d.min(axis=0).max() < 1e-12


def test_helix_is_a_stack_of_regular_tetrahedra():
    pos = ideal.boerdijk_coxeter(12)
    for i in range(len(pos) - 4):
        a, b, c = pos[i + 1:i + 4]
        normal = np.cross(b - a, c - a)
        normal /= np.linalg.norm(normal)
        mirrored = pos[i] - 2 * np.dot(pos[i] - a, normal) * normal
        assert mirrored == pytest.approx(pos[i + 4], abs=1e-12)
    own = own_helix(12)
    assert np.sort(np.linalg.norm(own[:, None] - own[None], axis=-1).ravel()) == pytest.approx(
        np.sort(np.linalg.norm(pos[:, None] - pos[None], axis=-1).ravel()), abs=1e-12)


def test_zipper_strip_of_equilateral_triangles():
    pos = ideal.zipper(12)
    assert np.abs(pos[:, 1]).max() < 1e-15 and pos[0, 0] == pos[-1, 0] == 0
    for i in range(1, 9):
        tri = pos[i:i + 3]
        sides = [np.linalg.norm(tri[a] - tri[b]) for a, b in ((0, 1), (1, 2), (0, 2))]
        assert sides == pytest.approx([1, 1, 1], abs=1e-12)


def test_layer_geometry():
    for label, m, turn in (("2-2-0-B", 2, 90), ("4-2-2", 2, 90), ("3-3-0", 3, 60)):
        pos = ideal.build(label, 12).reshape(-1, m, 3)
        assert np.ptp(pos[:, :, 2], axis=1) == pytest.approx(0, abs=1e-12)  # layers are flat
        phase = np.degrees(np.arctan2(pos[:, 0, 1], pos[:, 0, 0]))
        assert np.mod(np.diff(phase), 360) == pytest.approx(turn, abs=1e-9)


def test_compression_and_atoms():
    pos = ideal.build("4-2-2", 10, compression=0.97)
    assert min(np.linalg.norm(pos[:, None] - pos[None], axis=-1)[np.triu_indices(10, 1)]) == pytest.approx(0.97)
    atoms = ideal.build("4-2-2", 10, compression=0.97, as_atoms=True)
    assert atoms.cell[2, 2] == pytest.approx(0.97 * 3.0)
    assert atoms.info["structure"] == "4-2-2"
    assert classify(atoms).label == "4-2-2"


@pytest.mark.parametrize("call", [lambda: ideal.buckled_chain(10, amplitude=0.49),
                                  lambda: ideal.tetrahedral_220(9), lambda: ideal.triangular_330(10),
                                  lambda: ideal.doublet(10, first=7), lambda: ideal.zipper(10, twist=3.0),
                                  lambda: ideal.build("4-2-2", 10, compression=0)])
def test_builder_rejects(call):
    with pytest.raises(ValueError):
        call()


# ---------------------------------------------------------------- classifier on ideal structures

@pytest.mark.parametrize("label, n", CASES)
def test_classify_ideal_builders(label, n):
    rng = np.random.default_rng(zlib.crc32(f"{label}{n}".encode()))
    for compression in (1.0, 0.99, 0.97):
        pos = ideal.build(label, n, compression=compression)
        L = ideal.ideal_length(pos, compression)
        for name, p, length in variants(pos, L, rng, eps_for(compression)):
            res = classify(p, length)
            assert res.label == label, (name, compression, res.description)
            assert res.notation == NOTATION[label]
            assert res.homogeneous == (label != "doublet")
            assert res.middle_contacts == MIDDLE[label]


@pytest.mark.parametrize("label", list(OWN))
def test_classify_independent_constructions(label):
    rng = np.random.default_rng(7)
    for n in (10, 12):
        if label == "3-3-0" and n == 10:
            continue
        pos = OWN[label](n)
        for name, p, length in variants(pos, length_of(pos), rng):
            assert classify(p, length).label == label, name


def test_classify_tetrahedra_stack():
    """The face-to-face tetrahedra, put on the axis with the helix's own symmetry."""
    own = own_helix(12)
    built = ideal.boerdijk_coxeter(12)
    # Align: Kabsch fit of the independent helix onto the built one, then classify the fit.
    a, b = own - own.mean(0), built - built.mean(0)
    u, _, vt = np.linalg.svd(a.T @ b)
    rot = u @ np.diag([1, 1, np.sign(np.linalg.det(u @ vt))]) @ vt
    fitted = a @ rot + built.mean(0)
    assert fitted == pytest.approx(built, abs=1e-9)
    assert classify(fitted, length_of(fitted)).label == "3-2-1"


@settings(max_examples=60, deadline=None)
@given(label=st.sampled_from([c[0] for c in CASES]), big=st.booleans(), seed=st.integers(0, 2**32 - 1),
       compression=st.floats(0.97, 1.0))
def test_classify_random_views(label, big, seed, compression):
    n = 12 if big or label in ("3-3-0", "3-2-1-B") else 10
    rng = np.random.default_rng(seed)
    pos = ideal.build(label, n, compression=compression)
    L = ideal.ideal_length(pos, compression)
    p = rotate(pos, rng.uniform(0, 2 * np.pi))
    if rng.random() < 0.5:
        p = reflect(p, L)
    eps = eps_for(compression)
    p = (p + rng.uniform(-eps, eps, p.shape))[rng.permutation(n)]
    assert classify(p, L).label == label


def test_twist_is_chiral():
    pos = ideal.twisted_zipper(12, twist=0.2)
    L = ideal.ideal_length(pos)
    t = classify(pos, L).twist
    assert t == pytest.approx(0.2, abs=1e-9)
    assert classify(reflect(pos, L), L).twist == pytest.approx(t)  # proper rotation
    mirror = pos * [-1, 1, 1]
    assert classify(mirror, L).twist == pytest.approx(-t)
    assert classify(ideal.zipper(12)).twist == pytest.approx(0, abs=1e-12)
    assert classify(ideal.boerdijk_coxeter(12)).twist == pytest.approx(ideal.BC_TWIST - np.pi, abs=1e-9)


def test_planarity():
    pos = ideal.zipper(10)
    assert classify(rotate(pos, 0.7)).planarity == pytest.approx(0, abs=1e-12)
    r = classify(ideal.tetrahedral_220(12))
    assert r.planarity == pytest.approx(0.5 / math.sqrt(2), abs=1e-12)  # isotropic: radius/√2
    assert r.max_transverse == pytest.approx(0.5) and r.transverse_rms == pytest.approx(0.5)


def test_contacts_and_layers_reported():
    pos = ideal.tetrahedral_220(10, variant="A")
    r = classify(pos, ideal.ideal_length(pos))
    assert r.bubble_contacts.tolist() == [2, 4, 4, 5, 5, 5, 5, 4, 4, 2]
    assert r.cap_contacts.tolist() == [1] + [0] * 8 + [1]
    assert r.layer_sizes == (1, 2, 2, 2, 2, 1)
    assert r.core.tolist() == [False] + [True] * 8 + [False]
    assert r.environment[4] == "2-2-0" and r.environment[0] == ""
    assert r.ends_in_pattern is False
    assert len(r.pairs) == sum(r.bubble_contacts) // 2
    assert r.length == pytest.approx(ideal.ideal_length(pos))


# ---------------------------------------------------------------- contact lists, Atoms, axis

@pytest.mark.parametrize("label", ["zipper", "2-2-0-B", "3-2-1", "3-3-0"])
def test_contact_list_input(label):
    pos = ideal.build(label, 12, compression=0.98)
    L = ideal.ideal_length(pos, 0.98)
    pairs = sorted(contact_set(pos / 0.98))
    z = pos[:, 2]
    caps = [(i, -1) for i in np.flatnonzero(z < 0.5)] + [(-2, i) for i in np.flatnonzero(z > L - 0.5)]
    far = pos * [1, 1, 1.1]  # distances say nothing: only the list counts
    assert classify(far, 1.1 * L, contacts=pairs + caps).label == label
    assert classify(pos, L, contacts=pairs).label == label  # caps from z
    del pairs[len(pairs) // 2]  # one missing contact in the middle breaks the pattern
    assert classify(pos, L, contacts=np.array(pairs)).label == "inhomogeneous"


def test_axis_and_default_length():
    pos = ideal.build("3-2-1", 12)
    shifted = pos + [1.5, -0.25, 3.0]  # caps unknown: inferred from the outermost bubbles
    r = classify(shifted, axis=(1.5, -0.25))
    assert r.label == "3-2-1" and r.length == pytest.approx(ideal.ideal_length(pos))


@pytest.mark.parametrize("bad", [dict(positions=np.full((3, 3), np.nan)), dict(positions=np.zeros((3, 2))),
                                 dict(positions=np.zeros((2, 3))),
                                 dict(positions=ideal.straight_chain(3), contacts=[(0, 5)]),
                                 dict(positions=ideal.straight_chain(3), contacts=[(-1, -2)]),
                                 dict(positions=ideal.straight_chain(3), contacts=[(1, 1)]),
                                 dict(positions=ideal.straight_chain(3), L=-1.0),
                                 dict(positions=ideal.straight_chain(3), axis=(0, 0, 0))])
def test_bad_input(bad):
    with pytest.raises(ValueError):
        classify(**bad)


# ---------------------------------------------------------------- parameters

def test_params_are_explicit_and_checked():
    p = ClassifierParams()
    assert (p.contact_tol, p.cap_tol, p.layer_tol, p.straight_tol, p.planarity_tol, p.twist_tol,
            p.closed_dimers_422) == (0.005, 0.005, 0.15, 0.01, 0.02, 0.02, True)
    with pytest.raises(ValueError):
        ClassifierParams(contact_tol=-0.1)
    with pytest.raises(ValueError):
        ClassifierParams(closed_dimers_422="yes")
    buckled = ideal.buckled_chain(10, amplitude=0.02)
    assert classify(buckled).label == "buckled"
    assert classify(buckled, params=ClassifierParams(straight_tol=0.05)).label == "straight"
    twisted = ideal.twisted_zipper(10, twist=0.01)
    assert classify(twisted).label == "zipper"
    assert classify(twisted, params=ClassifierParams(twist_tol=0.005)).label == "twisted zipper"
    # a nearly touching i, i+2 pair counts as a contact only within contact_tol
    near = ideal.buckled_chain(12, amplitude=0.42)
    gap = min(np.linalg.norm(near[2:] - near[:-2], axis=1)) - 1
    assert 0.02 < gap < 0.2
    assert classify(near, params=ClassifierParams(contact_tol=0.9 * gap)).label == "buckled"
    assert classify(near, params=ClassifierParams(contact_tol=1.1 * gap)).label != "buckled"


# ---------------------------------------------------------------- mixtures and special cases

def test_half_zipper_half_chain():
    body = zigzag(6, 0.5 + math.sqrt(13) / 4)
    top = body[-1, 2] + math.sqrt(13) / 4 + np.arange(5)
    pos = np.vstack([[0, 0, 0.5], body, np.column_stack([np.zeros(5), np.zeros(5), top])])
    contact_set(pos)  # a valid hard packing
    rng = np.random.default_rng(3)
    for name, p, L in variants(pos, length_of(pos), rng):
        r = classify(p, L)
        assert r.label == "inhomogeneous" and not r.homogeneous and r.notation == "", name
        assert r.description == "partially closed zipper (6 of 10 zipped)", name
        assert r.n_zipped == 6


def test_two_rhombi_are_not_a_doublet():
    pos = chain_with_rhombi(12, {2, 7})
    r = classify(pos)
    assert r.label == "inhomogeneous"
    assert r.description == "partially closed zipper (8 of 10 zipped, 2 segments)"


def test_doublet_description():
    r = classify(ideal.doublet(10))
    assert r.label == "doublet" and "(4 of 8 zipped)" in r.description and not r.homogeneous


def test_mixture_of_environments():
    bottom = ideal.tetrahedral_220(6)
    top = zigzag(8, bottom[-1, 2] + 1.0)
    pos = np.vstack([bottom, top])
    r = classify(pos)
    assert r.label == "inhomogeneous"
    assert "2-2-0" in r.description and "2-1-1" in r.description, r.description


def test_loose_chain_has_gaps():
    n = 6
    pos = np.column_stack([np.zeros(n), np.zeros(n), 0.5 + 1.1 * np.arange(n)])
    r = classify(pos, L=1.1 * n)
    assert r.label == "inhomogeneous" and r.description == "chain with 5 gaps between consecutive bubbles"


def test_non_planar_buckled_chain():
    a, n = 0.2, 10
    phi = np.arange(n) * np.pi / 2
    pos = np.column_stack([a * np.cos(phi), a * np.sin(phi), 0.5 + np.arange(n) * math.sqrt(1 - 2 * a * a)])
    r = classify(pos)
    assert r.label == "buckled" and "non-planar" in r.description


def test_non_planar_doublet_is_inhomogeneous():
    pos = ideal.doublet(10)
    pos[:2, 1] += 0.3  # move the chain below the rhombus out of its plane, keeping contacts
    r = classify(pos, params=ClassifierParams(contact_tol=0.1))
    assert r.label == "inhomogeneous" and r.bubble_contacts[1] == 2


def test_short_chains():
    assert classify(np.array([[0.0, 0.0, 0.5]]), L=1.0).label == "straight"
    assert classify(np.array([[0.2, 0.0, 0.5]]), L=1.0).label == "inhomogeneous"
    assert classify(ideal.straight_chain(2)).label == "straight"
    assert classify(ideal.straight_chain(3), L=3.0).label == "straight"


def test_labels_listed():
    assert set(ideal.BUILDERS) | {"inhomogeneous"} == set(LABELS)


def test_strongly_buckled_pair_at_equal_height_is_still_buckled():
    """Before a doublet forms, two middle bubbles sit side by side at nearly equal z."""
    x, dz = 0.495, 0.14  # |B − C| ≈ 1, A–C and B–D still open
    h = math.sqrt(1 - x * x)
    z_b = 3.5 + h
    mid = [[0, 0, 3.5], [x, 0, z_b], [-x, 0, z_b + dz], [0, 0, z_b + dz + h]]
    below = [[0, 0, 0.5 + k] for k in range(3)]
    above = [[0, 0, mid[-1][2] + 1 + k] for k in range(3)]
    pos = np.array(below + mid + above)
    r = classify(pos)
    assert r.layer_sizes.count(2) == 1  # B and C share a height layer ...
    assert r.label == "buckled"  # ... but the chain pattern is matched in z order


def twisted_along(pos, angles):
    """Rotate sphere j of ``pos`` about the axis by ``angles[j]`` (keeps each sphere's radius and height)."""
    return np.array([rotate(p[None], a)[0] for p, a in zip(pos, angles)])


def test_opposite_twists_are_not_a_twisted_zipper():
    """Halves turned in opposite senses (the Morse–Witten path to 2-2-0-A): achiral, not a twisted zipper."""
    ideal_pos = ideal.zipper(12)
    contacts = sorted(contact_set(ideal_pos))
    pos = twisted_along(ideal_pos, 0.4 * np.abs(np.arange(12) - 5.5) / 5.5)
    r = classify(pos, contacts=contacts)
    assert r.label == "inhomogeneous" and not r.homogeneous and r.notation == ""
    assert abs(r.twist) < 1e-12 and r.max_local_twist == pytest.approx(0.4 / 5.5)
    lower, upper = r.half_twists  # 5 of the 9 core rotations in each half, the middle one (0) in both
    assert lower == pytest.approx(-upper) and upper == pytest.approx(0.4 / 5.5 * 4 / 5)
    assert "without a uniform twist (opposite senses" in r.description
    # unequal halves give a net twist, still achiral
    steps = np.where(np.arange(11) < 6, -0.05, 0.2)  # rotation between sphere j and j + 1
    r = classify(twisted_along(ideal_pos, np.concatenate([[0.0], np.cumsum(steps)])), contacts=contacts)
    assert r.half_twists == pytest.approx((-0.05, 0.15))
    assert r.twist > 0.05 and r.label == "inhomogeneous" and "opposite senses" in r.description


def test_one_turned_end_is_not_a_twisted_zipper():
    """Only the top end turned (the first Morse–Witten step out of the plane): net twist, not chiral."""
    ideal_pos = ideal.zipper(12)
    angle = np.concatenate([np.zeros(7), 0.3 * np.arange(1, 6)])
    r = classify(twisted_along(ideal_pos, angle), contacts=sorted(contact_set(ideal_pos)))
    assert abs(r.twist) > 0.02 and r.half_twists[0] == pytest.approx(0, abs=1e-12)
    assert r.label == "inhomogeneous" and "one half only" in r.description


def test_dimerised_twist_in_one_sense_is_a_twisted_zipper():
    """Pairs of the zig-zag turning against each other, all in one sense (soft spheres): chiral."""
    ideal_pos = ideal.zipper(12)
    steps = np.where(np.arange(11) % 2, 0.35, 0.05)  # rotation between sphere j and j + 1
    angle = np.concatenate([[0.0], np.cumsum(steps)])
    contacts = sorted(contact_set(ideal_pos))
    r = classify(twisted_along(ideal_pos, angle), contacts=contacts)
    assert r.label == "twisted zipper" and r.notation == "2-1-1" and r.homogeneous
    assert r.half_twists[0] > 0.1 and r.half_twists[1] > 0.1
    mirror = classify(twisted_along(ideal_pos, angle) * [-1, 1, 1], contacts=contacts)
    assert mirror.label == "twisted zipper" and mirror.half_twists[0] < -0.1 and mirror.half_twists[1] < -0.1


def test_closed_dimer_in_a_four_pillar():
    """N = 10 4-2-2 with its middle dimer squeezed shut (the trap's compressed four-pillar)."""
    pos = ideal.four_pillar_422(10, compression=0.98)
    L = ideal.ideal_length(pos, 0.98)
    pairs = sorted(contact_set(pos / 0.98))
    assert (4, 5) not in pairs  # the middle layer's partners are √(3/2) apart
    r = classify(pos, L, contacts=pairs + [(4, 5)])
    assert r.label == "4-2-2" and r.closed_dimers == 1 and r.middle_contacts == 7
    assert r.description == "four-pillar 4-2-2, 1 of 3 core dimers closed"
    assert r.environment[4] == "4-2-2"
    assert classify(pos, L, contacts=pairs).closed_dimers == 0
    strict = ClassifierParams(closed_dimers_422=False)
    assert classify(pos, L, contacts=pairs + [(4, 5)], params=strict).label == "inhomogeneous"
    assert classify(pos, L, contacts=pairs, params=strict).label == "4-2-2"
    # a closed dimer without its pillar contacts is not a four-pillar
    no_pillar = [p for p in pairs if not (p[0] < 2 and p[1] in (4, 5))] + [(4, 5)]  # layer 0 -- layer 2
    assert classify(pos, L, contacts=no_pillar).label == "inhomogeneous"
    # 2-2-0 (closed dimers, no pillars) is unaffected by the option
    tet = ideal.tetrahedral_220(10)
    assert classify(tet).label == classify(tet, params=strict).label == "2-2-0-B"


def test_soft_sphere_calculator_pairs():
    """The project's soft-sphere calculator reports overlapping pairs: usable as ``contacts``."""
    from ase_bubbles.calculators.softspheres import SoftSpheres

    for label in ("zipper", "2-2-0-B", "3-3-0"):
        atoms = ideal.build(label, 12, compression=0.98, as_atoms=True)
        atoms.calc = SoftSpheres()
        atoms.get_potential_energy()
        r = classify(atoms, contacts=atoms.calc.results["contact_pairs"])
        assert r.label == label
        assert np.array_equal(r.bubble_contacts + r.cap_contacts, atoms.calc.results["contacts"])


def test_end_bubbles_are_exempt_but_their_neighbours_are_not():
    """The paper's rule: bubbles on a cap may have any environment, the others may not."""
    pos = ideal.four_pillar_422(12, compression=0.98)
    L = ideal.ideal_length(pos, 0.98)
    pairs = sorted(contact_set(pos / 0.98))
    caps = [(0, -1), (1, -1), (10, -2), (11, -2)]
    squeezed = pairs + [(0, 1), (10, 11)]  # end dimers squeezed into contact
    r = classify(pos, L, contacts=squeezed + caps)
    assert r.label == "4-2-2" and r.ends_in_pattern is False
    assert classify(pos, L, contacts=pairs + caps).ends_in_pattern is True
    # A core bubble that lost its contact with an end bubble is not in the pattern.
    (lost,) = [p for p in pairs if p[0] == 0 and p[1] in (4, 5)]  # bubble 0 and the one two layers up
    assert classify(pos, L, contacts=[p for p in squeezed if p != lost] + caps).label == "inhomogeneous"


def test_short_core_does_not_hide_missing_contacts():
    """Two bubbles on each cap leave a core of 6 helix bubbles: none shows all 6 contacts."""
    pos = ideal.boerdijk_coxeter(10)
    pairs = [p for p in sorted(contact_set(pos)) if p != (1, 4)]  # rank 4 loses its i-3 contact
    caps = [(0, -1), (1, -1), (8, -2), (9, -2)]
    assert classify(pos, contacts=sorted(contact_set(pos)) + caps).notation == "3-2-1"
    assert classify(pos, contacts=pairs + caps).label == "inhomogeneous"


@pytest.mark.parametrize("n", [10, 12])
def test_edge_ended_helix_is_3_2_1(n):
    """The 3-2-1 of soft-sphere sweeps after 2-2-0-A: one bubble on each end edge."""
    rng = np.random.default_rng(n)
    for compression in (1.0, 0.98):
        pos = build(EDGE_ENDED, n, compression=compression)
        for name, p, L in variants(pos, ideal.ideal_length(pos, compression), rng, eps_for(compression)):
            r = classify(p, L)
            assert r.label == "3-2-1" and r.cap_bubbles == (1, 1) and r.ends_in_pattern is False, name


def test_b_variants_rest_on_the_caps_with_two_bubbles():
    for label, caps in (("2-2-0-A", (1, 1)), ("2-2-0-B", (2, 2)), ("3-2-1", (1, 1)), ("3-2-1-B", (2, 2))):
        r = classify(ideal.build(label, 12))
        assert r.label == label and r.cap_bubbles == caps
    assert classify(ideal.build("3-2-1", 12)).ends_in_pattern is True


def test_short_pair_ended_helix_is_not_homogeneous():
    """N = 10 with a pair on each cap: the 6 helix bubbles have 5 or 6 contacts, none all of its own."""
    pos = ideal.boerdijk_coxeter(10, ends="pair")
    r = classify(pos)
    assert r.label == "inhomogeneous" and "3-2-1" in r.description
    assert sorted(r.bubble_contacts[r.order][2:8].tolist()) == [5, 5, 5, 5, 6, 6]


# Relaxed soft spheres (this package's SoftSpheres + RadialConfinement, k_b = k_w = 1, Hooke):
# frames from the middle of each structure's range in compression sweeps from a straight chain
# (ase_bubbles.protocol.sweep, FIRE, fmax 1e-7, ΔL = 0.02 D), N = 12 except the last; centres in D to
# 1e-4, axis at x = y = 0.  Contacts are overlaps (≤ 0.995 D), non-contacts ≥ 1.11 D apart.
RELAXED = [  # (label, L/D, k/k_b, centres in D)
    ("straight", 11.54, 0.3, [
        0.0000, 0.0000, 0.4646, 0.0000, 0.0000, 1.4292,
        0.0000, 0.0000, 2.3938, 0.0000, 0.0000, 3.3585,
        0.0000, 0.0000, 4.3231, 0.0000, 0.0000, 5.2877,
        0.0000, 0.0000, 6.2523, 0.0000, 0.0000, 7.2169,
        0.0000, 0.0000, 8.1815, 0.0000, 0.0000, 9.1462,
        0.0000, 0.0000, 10.1108, 0.0000, 0.0000, 11.0754]),
    ("buckled", 10.78, 0.3, [
        0.0123, 0.0002, 0.4328, -0.0389, -0.0007, 1.3641,
        0.0709, 0.0012, 2.2899, -0.1098, -0.0019, 3.2037,
        0.1512, 0.0026, 4.0962, -0.1803, -0.0031, 4.9630,
        0.1803, 0.0031, 5.8170, -0.1512, -0.0026, 6.6838,
        0.1098, 0.0019, 7.5763, -0.0709, -0.0012, 8.4901,
        0.0389, 0.0007, 9.4159, -0.0123, -0.0002, 10.3472]),
    ("doublet", 9.90, 0.3, [
        -0.0085, -0.0001, 0.4348, 0.0281, 0.0005, 1.3689,
        -0.0559, -0.0010, 2.2997, 0.0979, 0.0017, 3.2209,
        -0.1567, -0.0027, 4.1177, -0.4419, -0.0076, 5.0520,
        0.4419, 0.0076, 4.8480, 0.1567, 0.0027, 5.7823,
        -0.0979, -0.0017, 6.6791, 0.0559, 0.0010, 7.6003,
        -0.0281, -0.0005, 8.5311, 0.0085, 0.0001, 9.4652]),
    ("zipper", 6.92, 0.3, [
        -0.1214, -0.0021, 0.4386, 0.3522, 0.0061, 1.2373,
        -0.4173, -0.0072, 1.7356, 0.3824, 0.0066, 2.2205,
        -0.3992, -0.0069, 2.7237, -0.3926, -0.0068, 3.7112,
        0.3926, 0.0068, 3.2088, 0.3992, 0.0069, 4.1963,
        -0.3824, -0.0066, 4.6995, 0.4173, 0.0072, 5.1844,
        -0.3522, -0.0061, 5.6827, 0.1214, 0.0021, 6.4814]),
    # Non-planar zippers whose two halves turn in opposite senses (half twists about -0.23 and +0.23
    # rad per bubble here, +0.56 and -0.14 in the N = 10 frame at the end): achiral, the compressed
    # zipper on its way to 2-2-0, not a twisted zipper (structures module notes, step 5).
    ("inhomogeneous", 6.24, 0.3, [
        -0.1767, -0.1306, 0.4318, 0.3862, 0.2658, 1.0282,
        -0.3826, -0.0935, 1.3994, 0.3987, -0.1156, 1.9185,
        -0.3619, 0.1453, 2.3647, -0.3453, 0.1941, 3.3502,
        0.3453, -0.1941, 2.8898, 0.3620, -0.1453, 3.8754,
        -0.3987, 0.1155, 4.3215, 0.3826, 0.0936, 4.8406,
        -0.3862, -0.2659, 5.2118, 0.1767, 0.1306, 5.8082]),
    ("2-2-0-A", 5.52, 0.3, [
        0.0000, 0.0000, 0.4325, 0.1891, 0.4101, 1.2816,
        -0.1891, -0.4101, 1.2816, 0.4112, -0.1896, 2.0212,
        -0.4112, 0.1896, 2.0212, 0.1896, 0.4112, 2.7600,
        -0.1896, -0.4112, 2.7600, 0.4112, -0.1896, 3.4988,
        -0.4112, 0.1896, 3.4988, 0.1891, 0.4101, 4.2384,
        -0.1891, -0.4101, 4.2384, 0.0000, 0.0000, 5.0875]),
    ("3-2-1", 4.82, 0.3, [
        0.1111, -0.1948, 0.4140, -0.1072, 0.4749, 0.9916,
        -0.2444, -0.4031, 1.2893, 0.4922, 0.0609, 1.6209,
        -0.3592, 0.3149, 1.9327, 0.3697, 0.3158, 2.5709,
        -0.0002, -0.4862, 2.2491, 0.2733, -0.4139, 3.1991,
        -0.4727, 0.0688, 2.8873, 0.1479, 0.4476, 3.5307,
        -0.4308, -0.2268, 3.8284, 0.2203, 0.0420, 4.4060]),
    ("2-2-0-B", 4.42, 0.3, [
        0.1371, -0.4283, 0.4454, -0.1371, 0.4283, 0.4454,
        -0.4439, -0.1421, 1.1582, 0.4439, 0.1421, 1.1582,
        -0.1422, 0.4442, 1.8595, 0.4442, 0.1422, 2.5605,
        0.1422, -0.4442, 1.8595, 0.1421, -0.4439, 3.2618,
        -0.4442, -0.1422, 2.5605, -0.1421, 0.4439, 3.2618,
        -0.4283, -0.1371, 3.9746, 0.4283, 0.1371, 3.9746]),
    ("3-2-1-B", 3.96, 0.3, [
        -0.0480, -0.4891, 0.3904, -0.1652, 0.4162, 0.4588,
        -0.4172, -0.1790, 1.1934, 0.5148, -0.0163, 0.9405,
        0.0483, 0.5291, 1.5428, 0.4026, 0.3467, 2.4172,
        0.2902, -0.3758, 1.8035, 0.0967, -0.4436, 2.7666,
        -0.4744, 0.0179, 2.1565, -0.3124, 0.4096, 3.0195,
        -0.3702, -0.3232, 3.5696, 0.4347, 0.1074, 3.5012]),
    ("3-3-0", 3.38, 0.3, [
        0.0256, -0.5280, 0.4608, -0.4701, 0.2418, 0.4608,
        -0.4478, -0.2883, 1.2807, 0.4445, 0.2862, 0.4608,
        -0.0258, 0.5320, 1.2807, 0.4478, 0.2883, 2.0993,
        0.4736, -0.2436, 1.2807, 0.0258, -0.5320, 2.0993,
        -0.4736, 0.2436, 2.0993, -0.0256, 0.5280, 2.9192,
        -0.4445, -0.2862, 2.9192, 0.4701, -0.2418, 2.9192]),
    ("4-2-2", 3.38, 0.05, [
        -0.2669, 0.4173, 0.4539, 0.2669, -0.4173, 0.4539,
        -0.5639, -0.3607, 0.9748, 0.3140, -0.4909, 1.4226,
        0.5639, 0.3607, 0.9748, 0.4909, 0.3140, 1.9574,
        -0.3140, 0.4909, 1.4226, -0.4909, -0.3140, 1.9574,
        -0.3607, 0.5639, 2.4052, 0.3607, -0.5639, 2.4052,
        -0.4173, -0.2669, 2.9261, 0.4173, 0.2669, 2.9261]),
    ("inhomogeneous", 8.50, 0.3, [
        -0.0198, -0.0003, 0.4438, 0.0792, 0.0014, 1.3821,
        -0.2055, -0.0036, 2.2790, 0.3655, 0.0063, 3.0113,
        -0.4082, -0.0071, 3.5111, -0.3892, -0.0067, 4.5024,
        0.3892, 0.0067, 3.9976, 0.4082, 0.0071, 4.9889,
        -0.3655, -0.0063, 5.4887, 0.2055, 0.0036, 6.2210,
        -0.0792, -0.0014, 7.1179, 0.0198, 0.0003, 8.0562]),
    ("inhomogeneous", 5.24, 0.05, [
        -0.0890, -0.1143, 0.4913, 0.3154, 0.4198, 1.2189,
        -0.1327, -0.4265, 1.4396, -0.3135, 0.3803, 1.9885,
        -0.4347, -0.0032, 2.9010, 0.3182, -0.2944, 2.3220,
        0.4847, 0.0494, 3.2435, -0.2626, 0.3725, 3.8113,
        0.1435, -0.5024, 3.9973, -0.0291, 0.1188, 4.7487]),
]


@pytest.mark.parametrize("label, L, k, flat", RELAXED, ids=[f"{r[0]}-{r[1]}" for r in RELAXED])
def test_relaxed_soft_spheres(label, L, k, flat):
    pos = np.reshape(flat, (-1, 3))
    rng = np.random.default_rng(len(flat))
    exact = ClassifierParams(contact_tol=0.0, cap_tol=0.0)  # soft spheres touch iff they overlap
    for name, p, length in variants(pos, L, rng):
        assert classify(p, length).label == label, name
        assert classify(p, length, params=exact).label == label, name
    if label == "inhomogeneous":
        expected = ("partially closed zipper (6 of 10 zipped)" if L == 8.50 else
                    "non-planar zipper without a uniform twist (opposite senses")
        assert classify(pos, L).description.startswith(expected)


# Relaxed N = 10 states from this package's compression sweeps (ase_bubbles.protocol.sweep, defaults, ΔL = 0.05 D,
# seed 0): Morse–Witten k/γ = 0.4 and soft spheres k/k_b = 0.1, centres in D to 1e-4 (axis at x = y = 0)
# and the calculator's contacts (MW: loaded contacts, i < 0 a cap; soft: overlapping pairs, caps from z).
# Morse–Witten contacts form at centre distances up to ~1.003 D, so distances cannot stand in for them.
SWEEP_FRAMES = [  # (label, model, k, L/D, centres in D, contacts)
    # one end turned (the first step out of the plane)
    ("inhomogeneous", "mw", 0.4, 5.55, [
        0.2004, 0.0340, 0.4687, -0.4353, -0.0737, 1.1390,
        0.3859, 0.0656, 1.5811, -0.4012, -0.0687, 2.1125,
        0.3988, 0.0689, 2.5772, -0.3955, -0.0718, 3.0996,
        0.4082, 0.0771, 3.5574, -0.3380, -0.1819, 4.0957,
        0.3615, 0.3126, 4.5014, -0.1848, -0.1621, 5.0804,
    ], [(0, 1), (1, 2), (1, 3), (2, 3), (2, 4), (3, 4), (3, 5), (4, 5), (4, 6), (5, 6), (5, 7), (6, 7), (6, 8),
        (7, 8), (7, 9), (8, 9), (0, -1), (9, -2)]),
    # both ends turned, in opposite senses (achiral)
    ("inhomogeneous", "mw", 0.4, 5.40, [
        0.1784, 0.1464, 0.4692, -0.3766, -0.3012, 1.0653,
        0.3592, 0.1521, 1.4477, -0.4223, 0.0191, 1.9860,
        0.3990, -0.0268, 2.4312, -0.3990, 0.0270, 2.9688,
        0.4223, -0.0195, 3.4139, -0.3594, -0.1516, 3.9523,
        0.3771, 0.3006, 4.3347, -0.1787, -0.1461, 4.9308,
    ], [(0, 1), (0, 2), (1, 2), (1, 3), (2, 3), (2, 4), (3, 4), (3, 5), (4, 5), (4, 6), (5, 6), (5, 7), (6, 7),
        (6, 8), (7, 8), (7, 9), (8, 9), (0, -1), (9, -2)]),
    # 2-2-0-B -> 4-2-2: one layer-0--layer-2 pillar pair still open
    ("inhomogeneous", "mw", 0.4, 3.00, [
        0.4063, -0.2569, 0.4680, -0.4063, 0.2569, 0.4680,
        0.3324, 0.5257, 1.0121, -0.4347, 0.2749, 1.5296,
        -0.3324, -0.5257, 1.0121, -0.3456, -0.5466, 2.0161,
        0.4347, -0.2749, 1.5296, 0.4063, -0.2569, 2.5317,
        0.3456, 0.5466, 2.0161, -0.4064, 0.2569, 2.5317,
    ], [(0, 1), (0, 2), (0, 4), (1, 2), (1, 4), (2, 3), (2, 6), (2, 8), (3, 4), (3, 5), (3, 8), (3, 9), (4, 5),
        (4, 6), (5, 6), (5, 7), (5, 9), (6, 7), (6, 8), (7, 8), (7, 9), (8, 9), (0, -1), (1, -1), (7, -2), (9,
        -2)]),
    # 4-2-2, end and middle dimers closed
    ("4-2-2", "mw", 0.4, 2.85, [
        0.4129, -0.2611, 0.4555, -0.4129, 0.2611, 0.4555,
        0.3544, 0.5605, 0.9309, -0.4250, 0.2687, 1.4250,
        -0.3544, -0.5605, 0.9309, -0.3544, -0.5605, 1.9191,
        0.4250, -0.2687, 1.4250, 0.4129, -0.2611, 2.3945,
        0.3544, 0.5605, 1.9191, -0.4129, 0.2611, 2.3945,
    ], [(0, 1), (0, 2), (0, 4), (0, 6), (1, 2), (1, 3), (1, 4), (2, 3), (2, 6), (2, 8), (3, 4), (3, 5), (3, 6),
        (3, 8), (3, 9), (4, 5), (4, 6), (5, 6), (5, 7), (5, 9), (6, 7), (6, 8), (7, 8), (7, 9), (8, 9), (0, -1),
        (1, -1), (7, -2), (9, -2)]),
    # twisted zipper of the soft-sphere sweep
    ("twisted zipper", "soft", 0.1, 5.30, [
        -0.0707, -0.1705, 0.4809, 0.2028, 0.4735, 1.1585,
        -0.2922, -0.3086, 1.4451, 0.4693, -0.0006, 1.9850,
        0.3245, -0.2676, 2.9319, -0.4173, 0.0529, 2.3681,
        -0.3220, 0.3413, 3.3150, -0.0245, -0.4243, 3.8549,
        0.2059, 0.4722, 4.1415, -0.0757, -0.1683, 4.8191,
    ], [(0, 1), (0, 2), (1, 2), (1, 3), (2, 3), (2, 5), (3, 4), (3, 5), (4, 5), (4, 6), (4, 7), (5, 6), (6, 7),
        (6, 8), (7, 8), (7, 9), (8, 9)]),
    # 4-2-2, end and middle dimers closed
    ("4-2-2", "soft", 0.1, 2.85, [
        -0.1612, -0.4629, 0.4481, 0.1613, 0.4629, 0.4481,
        0.6478, -0.2257, 0.9296, 0.1629, 0.4676, 1.4250,
        -0.1629, -0.4676, 1.4250, -0.6478, 0.2257, 0.9295,
        -0.6478, 0.2257, 1.9204, -0.1613, -0.4629, 2.4019,
        0.6478, -0.2257, 1.9205, 0.1612, 0.4629, 2.4019,
    ], [(0, 1), (0, 2), (0, 4), (0, 5), (1, 2), (1, 3), (1, 5), (2, 3), (2, 4), (2, 8), (3, 4), (3, 5), (3, 6),
        (3, 8), (3, 9), (4, 5), (4, 6), (4, 7), (4, 8), (5, 6), (6, 7), (6, 9), (7, 8), (7, 9), (8, 9)]),
    # chiral: the soft twisted zipper at 5.40 relaxed as MW, compressed to 5.30
    ("twisted zipper", "mw", 0.4, 5.30, [
        -0.0904, -0.1649, 0.4695, 0.2430, 0.4223, 1.1186,
        -0.3051, -0.2709, 1.4349, 0.4395, 0.0035, 1.9810,
        0.3228, -0.2535, 2.9260, -0.4059, 0.0613, 2.3740,
        -0.2986, 0.3225, 3.3190, 0.0118, -0.4078, 3.8651,
        0.1410, 0.4664, 4.1814, -0.0581, -0.1788, 4.8305,
    ], [(0, 1), (0, 2), (1, 2), (1, 3), (2, 3), (2, 5), (3, 4), (3, 5), (4, 5), (4, 6), (4, 7), (5, 6), (6, 7),
        (6, 8), (7, 8), (7, 9), (8, 9), (0, -1), (9, -2)]),
]
SWEEP_FRAME_DESCRIPTIONS = {
    ("mw", 5.55): "non-planar zipper without a uniform twist (one half only",
    ("mw", 5.40): "non-planar zipper without a uniform twist (opposite senses",
    ("mw", 3.00): "no homogeneous environment",
    ("mw", 2.85): "four-pillar 4-2-2, 1 of 3 core dimers closed",
    ("soft", 5.30): "twisted zipper, twist",
    ("soft", 2.85): "four-pillar 4-2-2, 1 of 3 core dimers closed",
    ("mw", 5.30): "twisted zipper, twist",
}


@pytest.mark.parametrize("label, model, k, L, flat, contacts", SWEEP_FRAMES,
                         ids=[f"{r[1]}-{r[0]}-{r[3]}" for r in SWEEP_FRAMES])
def test_relaxed_sweep_frames(label, model, k, L, flat, contacts):
    pos = np.reshape(flat, (-1, 3))
    rng = np.random.default_rng(int(100 * L))
    r = classify(pos, L, contacts=contacts)
    assert r.label == label and r.description.startswith(SWEEP_FRAME_DESCRIPTIONS[(model, L)]), r.description
    if label == "twisted zipper":
        assert np.sign(r.half_twists[0]) == np.sign(r.half_twists[1]) and min(np.abs(r.half_twists)) > 0.3
    if label == "4-2-2":
        assert r.closed_dimers == 1 and r.middle_contacts == 7
        assert classify(pos, L, contacts=contacts, params=ClassifierParams(closed_dimers_422=False)).label \
            == "inhomogeneous"
    perm = rng.permutation(len(pos))
    new = np.argsort(perm)  # new index of old bubble i
    relabelled = [(int(new[a]) if a >= 0 else a, int(new[b]) if b >= 0 else b) for a, b in contacts]
    for name, p, length, cp in (("rotated", rotate(pos, rng.uniform(0, 2 * np.pi)), L, contacts),
                                ("reflected", reflect(pos, L), L, contacts),
                                ("permuted", pos[perm], L, relabelled),
                                ("perturbed", pos + rng.uniform(-EPS, EPS, pos.shape), L, contacts)):
        assert classify(p, length, contacts=cp).label == label, name
