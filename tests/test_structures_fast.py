"""The vectorised pattern search of :mod:`ase_bubbles.structures` against a straightforward one.

``classify`` and ``local_labels`` look up the contact-offset patterns through
per-bubble histograms (:func:`ase_bubbles.structures.environments`,
``_find_pattern``).  The reference below is the plain reading of the method
(module notes, step 4): for every bubble, a ``Counter`` of the layer offsets of
its contacts, compared offset by offset with the pattern.  Every classification
of many states (ideal structures of every label, perturbed, compressed,
rotated, with contacts removed or added, and the states of a soft-sphere
sweep) runs both and must agree exactly.
"""

import dataclasses
from collections import Counter

import numpy as np
import pytest

from ase_bubbles import ideal, structures
from ase_bubbles.local_structure import local_labels
from ase_bubbles.structures import OPTIONAL, PATTERNS, ClassifierParams, classify


# ------------------------------------------------------------------ the straightforward reference
def ref_match(pattern, layer, sizes, nbrs, lo, hi, window, complete=True, extra=None):
    m, offsets = PATTERNS[pattern]
    extra = extra or {}
    reach = max(offsets)
    a, b = window
    if lo > hi or any(s != m for s in sizes[lo:hi + 1]):
        return False
    if (max(lo, a + reach) > min(hi, b - reach)) if complete else (b - a < reach):
        return False
    for k in range(len(layer)):
        if not lo <= layer[k] <= hi:
            continue
        want = {d: c for d, c in offsets.items() if a <= layer[k] + d <= b}
        allowed = {d: c for d, c in extra.items() if a <= layer[k] + d <= b}
        got = Counter(int(layer[c] - layer[k]) for c in nbrs[k] if a <= layer[c] <= b)
        for d in set(got) | set(want):
            if not want.get(d, 0) <= got.get(d, 0) <= want.get(d, 0) + allowed.get(d, 0):
                return False
    return True


def ref_find_pattern(nbrs, by_rank, by_height, params):
    for name, (m, _) in PATTERNS.items():
        layer, sizes, bottom, top = by_rank if m == 1 else by_height
        last = len(sizes) - 1
        extra = OPTIONAL.get(name, {}) if params.closed_dimers_422 else {}
        if ref_match(name, layer, sizes, nbrs, 0, last, (0, last), complete=False):
            return name, True, (layer, bottom, top)
        for window in ((0, last), (bottom + 1, top - 1)):
            if ref_match(name, layer, sizes, nbrs, bottom + 1, top - 1, window, extra=extra):
                return name, False, (layer, bottom, top)
    return "", None, (by_height[0], by_height[2], by_height[3])


def ref_environments(nbrs, by_rank, by_height, params, truncate):
    out = []
    for k in range(len(nbrs)):
        found = ""
        for name, (m, offsets) in PATTERNS.items():
            layer, sizes = by_rank if m == 1 else by_height
            extra = OPTIONAL.get(name, {}) if params.closed_dimers_422 else {}
            got = Counter(int(layer[c] - layer[k]) for c in nbrs[k])
            want = {d: c for d, c in offsets.items() if not truncate or 0 <= layer[k] + d < len(sizes)}
            if sizes[layer[k]] == m and all(want.get(d, 0) <= got.get(d, 0) <= want.get(d, 0) + extra.get(d, 0)
                                             for d in set(got) | set(want)):
                found = name
                break
        out.append(found)
    return out


def neighbour_lists(pairs, n):
    nbrs = [[] for _ in range(n)]
    for a, b in np.asarray(pairs, dtype=int).reshape(-1, 2).tolist():
        nbrs[a].append(b)
        nbrs[b].append(a)
    return nbrs


@pytest.fixture
def checked(monkeypatch):
    """Run every pattern search of classify / local_labels through the reference too; count them."""
    real_hist, real_find, real_env = structures._histograms, structures._find_pattern, structures.environments
    seen = {"pairs": None, "find": 0, "env": 0}

    def hist(pairs, by_rank, by_height, params):
        seen["pairs"] = np.asarray(pairs, dtype=int).reshape(-1, 2)
        return real_hist(pairs, by_rank, by_height, params)

    def find(hists, by_rank, by_height, params):
        fast = real_find(hists, by_rank, by_height, params)
        ref = ref_find_pattern(neighbour_lists(seen["pairs"], len(by_rank[0])), by_rank, by_height, params)
        assert fast[:2] == ref[:2]
        assert np.array_equal(fast[2][0], ref[2][0]) and fast[2][1:] == ref[2][1:]
        seen["find"] += 1
        return fast

    def env(pairs, by_rank, by_height, params, truncate=False, hists=None):
        fast = real_env(pairs, by_rank, by_height, params, truncate=truncate, hists=hists)
        ref = ref_environments(neighbour_lists(pairs, len(by_rank[0])), by_rank, by_height, params, truncate)
        assert fast.tolist() == ref
        seen["env"] += 1
        return fast

    monkeypatch.setattr(structures, "_histograms", hist)
    monkeypatch.setattr(structures, "_find_pattern", find)
    monkeypatch.setattr(structures, "environments", env)
    monkeypatch.setattr(structures, "_topology", structures._Topology)  # every state searched afresh
    return seen


def contact_pairs(pos, tol=1e-9):
    i, j = np.triu_indices(len(pos), 1)
    d = np.linalg.norm(pos[i] - pos[j], axis=1)
    return np.column_stack([i, j])[d < 1 + tol]


def states(rng):
    """(positions, L, contacts or None, params) of many kinds: every ideal label and size, perturbed
    and compressed, with contacts dropped or added, and stacks of two structures."""
    params = (ClassifierParams(), ClassifierParams(closed_dimers_422=False), ClassifierParams(layer_tol=0.3))
    labels = [lab for lab in structures.LABELS if lab != "inhomogeneous"]
    for label in labels:
        for n in (4, 5, 7, 9, 10, 12, 14):
            try:
                pos = ideal.build(label, n)
            except ValueError:
                continue
            L = ideal.ideal_length(pos)
            pairs = contact_pairs(pos)
            for trial in range(4):
                x = pos + (0.0 if trial == 0 else 10.0 ** rng.uniform(-5, -2)) * rng.standard_normal(pos.shape)
                p = params[trial % len(params)]
                yield x, L, None, p
                yield x, L, pairs, p
                if len(pairs) > 1:  # a contact missing, or one extra
                    yield x, L, np.delete(pairs, rng.integers(len(pairs)), axis=0), p
                    a, b = sorted(rng.choice(n, 2, replace=False))
                    yield x, L, np.vstack([pairs, [[a, b]]]), p
                    yield x, L, np.vstack([pairs, [[a, -1]], [[-1, b]]]), p
    for first, second in [("zipper", "3-2-1"), ("buckled", "2-2-0-A"), ("straight", "zipper"),
                          ("2-2-0-B", "4-2-2"), ("doublet", "3-3-0")]:
        for n in (5, 8):
            try:
                x = ideal.stack(ideal.build(first, n), ideal.build(second, n))
            except ValueError:
                continue
            yield x, None, None, params[0]
            yield x + 1e-3 * rng.standard_normal(x.shape), None, contact_pairs(x), params[1]


def classify_both(x, L, contacts, params):
    c = classify(x, L=L, contacts=contacts, params=params)
    local_labels(c, x)
    return c


def test_fast_pattern_search_matches_reference_on_many_states(checked):
    rng = np.random.default_rng(13)
    labels = Counter()
    for x, L, contacts, params in states(rng):
        labels[classify_both(x, L, contacts, params).label] += 1
    assert checked["find"] > 1000 and checked["env"] == 2 * checked["find"]
    assert set(labels) == set(structures.LABELS)  # every label was met


def test_fast_pattern_search_matches_reference_along_a_sweep(checked):
    import warnings

    from ase_bubbles.protocol.sweep import sweep
    from ase_bubbles.system import make_system

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = sweep(make_system("soft", 10, 0.1, length=10.0), to=3.0, step=0.1, fmax=1e-6, stability=True)
    assert checked["find"] >= len(result.length)
    assert len(set(result.structure)) >= 5


def test_contact_list_pairs_sorted_unique():
    rng = np.random.default_rng(5)
    for _ in range(200):
        n = int(rng.integers(2, 30))
        raw = rng.integers(-2, n, size=(int(rng.integers(0, 60)), 2))
        raw = raw[(raw[:, 0] != raw[:, 1]) & ~(raw < 0).all(axis=1)]
        z = rng.uniform(0, n, n)
        pairs, caps = structures._contacts_from_list(raw.tolist(), z, n / 2, n)
        bub = raw[(raw >= 0).all(axis=1)]
        expected = np.unique(np.sort(bub, axis=1), axis=0).reshape(-1, 2)  # the plain way
        assert np.array_equal(pairs, expected)
        if (raw < 0).any():
            want = np.zeros((n, 2), dtype=int)
            for a, b in raw[(raw < 0).any(axis=1)]:
                i = max(a, b)
                want[i, int(z[i] > n / 2)] = 1
            assert np.array_equal(caps, want)
        else:
            assert caps is None


def test_layer_orientation_sums_match_a_loop():
    rng = np.random.default_rng(2)
    for _ in range(100):
        n = int(rng.integers(2, 20))
        u = rng.standard_normal(n) + 1j * rng.standard_normal(n)
        layer = np.sort(rng.integers(0, max(n // 2, 1), n))
        layer = np.unique(layer, return_inverse=True)[1]
        sizes = tuple(np.bincount(layer).tolist())
        twist, largest = structures._twist(u, layer, sizes, 0.01)
        m = Counter(sizes).most_common(1)[0][0]
        p = 2 if m <= 2 else m
        w = np.array([np.sum(u[layer == k] ** p) for k in range(len(sizes))])
        ok = (np.array(sizes) == m) & (np.abs(w) / m > 0.01 ** p)
        good = ok[:-1] & ok[1:]
        if not good.any():
            assert (twist, largest) == (0.0, 0.0)
            continue
        c = np.conj(w[:-1][good]) * w[1:][good]
        assert twist == pytest.approx(np.angle(c.sum()) / (p * m), abs=1e-12)
        assert largest == pytest.approx(np.abs(np.angle(c)).max() / (p * m), abs=1e-12)


# ------------------------------------------------------------------ the reused topology
def same_classification(a, b):
    for f in dataclasses.fields(structures.Classification):
        if f.compare:
            x, y = getattr(a, f.name), getattr(b, f.name)
            assert (np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y), f.name


def test_reused_topology_gives_what_a_fresh_search_gives(monkeypatch):
    """classify reuses the pattern search of a repeated contact graph and layering: every field of every
    classification (and local labels) equals the fresh search's, over many states each met twice and
    a sweep whose consecutive states share their contacts."""
    import warnings

    from ase_bubbles.protocol.sweep import sweep
    from ase_bubbles.system import make_system

    rng = np.random.default_rng(21)
    cases = list(states(rng))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run = sweep(make_system("soft", 10, 0.3, length=10.0), to=3.0, step=0.05, fmax=1e-6)
    cases += [(x, L, None, ClassifierParams(contact_tol=0.0)) for x, L in zip(run.positions, run.length)]
    structures._TOPOLOGIES.clear()
    reused = [[classify_both(x, L, contacts, params) for x, L, contacts, params in cases] for _ in range(2)]
    assert len(structures._TOPOLOGIES) <= structures._TOPOLOGIES.size
    monkeypatch.setattr(structures, "_topology", structures._Topology)
    structures._CLASSIFIED.clear()  # the last classifications kept would answer the last states again
    fresh = [classify_both(x, L, contacts, params) for x, L, contacts, params in cases]
    shared = sum(a.topology is b.topology for a, b in zip(reused[1][1:], reused[1][:-1]))
    assert shared > len(run.length) // 2  # the sweep's states did reuse their neighbours' search
    for (x, L, contacts, params), a, b, c in zip(cases, reused[0], reused[1], fresh):
        same_classification(a, c)
        same_classification(b, c)
        la, lc = local_labels(a, x), local_labels(c, x)
        for f in dataclasses.fields(la):
            assert np.array_equal(getattr(la, f.name), getattr(lc, f.name)), f.name


def test_a_classification_can_be_changed_without_touching_the_next():
    pos = ideal.build("zipper", 10)
    L = ideal.ideal_length(pos)
    first = classify(pos, L=L)
    labels = local_labels(first, pos).label.copy()
    first.bubble_contacts[:] = 99
    first.core[:] = False
    first.layer[:] = -1
    first.pairs[:] = 0
    local_labels(first, pos).label[:] = "x"
    again = classify(pos, L=L)
    assert again.topology is first.topology  # the same search, reused
    assert again.label == "zipper" and again.bubble_contacts.max() <= 4 and again.core.any()
    assert np.array_equal(local_labels(again, pos).label, labels) and "zipper" in labels


def test_a_repeated_classification_is_the_fresh_one_of_its_own_inputs():
    """classify keeps its last answers for exactly repeated inputs: the same state with other contacts,
    thresholds, L or axis, or moved by 1e-12 D, is classified afresh, and every answer equals a fresh
    classification (nothing kept) field by field."""
    pos = ideal.build("zipper", 10)
    L = ideal.ideal_length(pos)
    moved = pos.copy()
    moved[3, 0] += 1e-12
    pairs = np.array([(i, i + 1) for i in range(9)])  # a chain's contacts only: no zipper
    inputs = [dict(positions=pos, L=L), dict(positions=pos, L=L, contacts=pairs),
              dict(positions=pos, L=L, params=ClassifierParams(contact_tol=0.2)),
              dict(positions=pos, L=L + 0.5), dict(positions=pos, L=L, axis=(0.3, 0.0)),
              dict(positions=moved, L=L)]
    structures._CLASSIFIED.clear()
    kept = [classify(**kwargs) for kwargs in inputs for _ in range(2)]
    for kwargs, (a, b) in zip(inputs, zip(kept[::2], kept[1::2])):
        structures._CLASSIFIED.clear()
        want = classify(**kwargs)
        same_classification(a, want)
        same_classification(b, want)
    assert {c.label for c in kept} >= {"zipper", "inhomogeneous"}  # the inputs do change the answer
