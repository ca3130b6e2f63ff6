"""Local structure along a column: ideal columns stacked from ideal segments with known interfaces."""

import os
from collections import Counter

import numpy as np
import pytest

from ase_bubbles import ideal
from ase_bubbles.hardspheres import INFINITE_N
from ase_bubbles.local_structure import LOCAL_LABELS, LOCAL_NOTATION, local_labels, local_structure, reach
from ase_bubbles.scene import Scene, load_scene, run_scene
from ase_bubbles.storage import read_sweep
from ase_bubbles.structures import classify

#: (segment builder, expected local label, notation) -- lowest segment first.
HELIX_ZIPPER_STRAIGHT = [(lambda: ideal.uniform("1-1-0", 8), "straight", "1-1-0"),
                         (lambda: ideal.uniform("2-1-1", 12), "zipper", "2-1-1"),
                         (lambda: ideal.uniform("3-2-1", 14), "3-2-1", "3-2-1")]
LAYERED = [(lambda: ideal.uniform("3-3-0", 15), "3-3-0", "3-3-0"),
           (lambda: ideal.uniform("4-2-2", 14), "4-2-2", "4-2-2"),
           (lambda: ideal.uniform("2-2-0", 12), "2-2-0", "2-2-0"),
           (lambda: ideal.twisted_zipper(12, end_corrected=False), "twisted zipper", "2-1-1"),
           (lambda: ideal.buckled_chain(9, amplitude=0.3), "buckled", "")]


def column(spec):
    """Stacked positions, the expected label per bubble (z order) and the bubbles whose label is exact.

    A bubble's contacts reach at most :func:`reach` bubbles along the column, so
    it is exact when at least the larger reach of the two structures of an
    interface lies between it and that interface.
    """
    segments = [build() for build, _, _ in spec]
    pos = ideal.stack(*segments)
    sizes = [len(s) for s in segments]
    want, exact = [], []
    for k, (n, (_, label, notation)) in enumerate(zip(sizes, spec)):
        r = [reach(notation or "1-1-0")]
        below = max(r + [reach(spec[k - 1][2] or "1-1-0")]) if k > 0 else 0
        above = max(r + [reach(spec[k + 1][2] or "1-1-0")]) if k + 1 < len(spec) else 0
        p = np.arange(n)
        want += [label] * n
        exact += list((p >= below) & (n - 1 - p >= above))
    return pos, np.array(want, dtype=object), np.array(exact)


@pytest.mark.parametrize("spec", [HELIX_ZIPPER_STRAIGHT, LAYERED], ids=["helix-zipper-straight", "layered"])
def test_labels_are_right_away_from_the_interfaces(spec):
    pos, want, exact = column(spec)
    c, loc = local_structure(pos)
    order = np.argsort(pos[:, 2], kind="stable")  # stack() returns the column sorted by z: order is 0..N-1
    assert (order == np.arange(len(pos))).all()
    assert exact.sum() >= 0.5 * len(pos)
    np.testing.assert_array_equal(loc.label[exact], want[exact])
    np.testing.assert_array_equal(loc.notation[exact], [LOCAL_NOTATION[w] for w in want[exact]])
    assert set(loc.label) <= set(LOCAL_LABELS)
    assert c.label == "inhomogeneous"  # a mixture is no whole-chain structure


@pytest.mark.parametrize("notation", ["1-1-0", "2-1-1", "2-2-0", "3-2-1", "4-2-2", "3-3-0"])
def test_homogeneous_chain_agrees_with_the_whole_chain_classifier(notation):
    """One uniform segment between caps: every bubble has the classifier's notation, the ends too."""
    pos = ideal.uniform(notation, 18, compression=0.99)
    c, loc = local_structure(pos, L=ideal.ideal_length(pos, 0.99))
    assert c.notation == notation
    assert set(loc.notation) == {notation}
    np.testing.assert_array_equal(loc.environment[np.array(c.environment) != ""],
                                  np.array(c.environment)[np.array(c.environment) != ""])


def _rotate(pos, angle):
    c, s = np.cos(angle), np.sin(angle)
    return pos @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("spec", [HELIX_ZIPPER_STRAIGHT, LAYERED], ids=["helix-zipper-straight", "layered"])
def test_labels_invariant_under_rotation_mirror_reversal_and_relabelling(spec):
    """Rotations about the axis and mirrors keep every label.  Reversal and relabelling keep every
    label of a column without ties in z; with ties (the dimers and triangles of the layered
    structures) the z order of tied bubbles is arbitrary, which may move a label at an interface,
    so there only the labels away from the interfaces are compared."""
    pos, _, exact = column(spec)
    ties = np.any(np.diff(np.sort(pos[:, 2])) < 1e-9)
    assert ties == (spec is LAYERED)
    length = ideal.ideal_length(pos)
    base = local_structure(pos, L=length)[1].label
    for moved in (_rotate(pos, 0.7), _rotate(pos, -2.1), pos * [-1.0, 1.0, 1.0], pos * [1.0, -1.0, 1.0]):
        np.testing.assert_array_equal(local_structure(moved, L=length)[1].label, base)
    shifted = pos + [0.3, -0.2, 0.0]  # the axis moves with the column
    np.testing.assert_array_equal(local_structure(shifted, L=length, axis=(0.3, -0.2))[1].label, base)
    keep = exact if ties else np.ones(len(pos), bool)
    reversed_ = pos * [1.0, 1.0, -1.0] + [0.0, 0.0, length]
    np.testing.assert_array_equal(local_structure(reversed_, L=length)[1].label[keep], base[keep])
    perm = np.random.default_rng(3).permutation(len(pos))
    labels = local_structure(pos[perm], L=length)[1].label
    back = np.empty_like(labels)
    back[perm] = labels  # bubble perm[j] of the original column is bubble j of the permuted one
    np.testing.assert_array_equal(back[keep], base[keep])


def test_window_fills_interfaces_and_keeps_long_stretches():
    pos, want, exact = column(HELIX_ZIPPER_STRAIGHT)
    c = classify(pos)
    plain = local_labels(c, pos).label
    smooth = local_labels(c, pos, window=3).label
    assert (plain == "inhomogeneous").sum() > (smooth == "inhomogeneous").sum()
    np.testing.assert_array_equal(smooth[exact], want[exact])


def test_twisted_zipper_sense_does_not_matter():
    for twist in (0.3, -0.3):
        pos = ideal.twisted_zipper(16, twist=twist, end_corrected=False)
        loc = local_structure(pos)[1]
        assert set(loc.label[3:-3]) == {"twisted zipper"}
        np.testing.assert_allclose(loc.twist[3:-3], twist, atol=1e-12)


def test_bad_input():
    pos = ideal.uniform("2-1-1", 6)
    c = classify(pos)
    with pytest.raises(ValueError, match="window"):
        local_labels(c, pos, window=-1)
    with pytest.raises(ValueError, match="positions"):
        local_labels(c, pos[:4])


def test_stack_touches_across_the_interface():
    low, high = ideal.uniform("1-1-0", 3), ideal.uniform("2-1-1", 4)
    pos = ideal.stack(low, high)
    across = np.linalg.norm(pos[:3, None] - pos[None, 3:], axis=-1)
    assert across.min() == pytest.approx(1.0, abs=1e-12)
    # on the axis below, at radius √3/4 above: the lift makes the pair 1 D apart, Δz = √(1 − 3/16)
    assert pos[3, 2] - pos[2, 2] == pytest.approx(np.sqrt(13.0) / 4.0, abs=1e-12)
    with pytest.raises(ValueError, match="segment"):
        ideal.stack()


FOAM_COLUMN = os.path.join(os.path.dirname(__file__), "..", "examples", "scenes", "foam_column_gravity.toml")


def test_foam_column_scene_is_more_compact_at_the_bottom(tmp_path):
    """The foam-column scene, shortened to 40 spheres with the same weight on the bottom cap
    (N g = 0.15 k_b D), shows what its header says: loose structures at the top, the three-spiral
    below them, the densest layered structures at the bottom, and every sphere's weight on the cap."""
    scene = load_scene(FOAM_COLUMN)
    full = scene.bubbles.n
    assert full >= 500 and scene.gravity.g * full == pytest.approx(0.15)
    d = scene.to_dict()
    n = 40
    d["bubbles"]["n"], d["caps"]["length"], d["gravity"]["g"] = n, n + 2.0, 0.15 / n
    short = Scene.from_dict(d)
    (run,) = run_scene(short, outdir=str(tmp_path))
    data, attrs = read_sweep(str(tmp_path / "foam_column_gravity.h5"))
    assert data["converged"].all() and data["lowest_eigenvalue"][0] > 0
    assert data["local_structure"].shape == (1, n)
    assert (tmp_path / "foam_column_gravity-local.png").read_bytes()[:4] == b"\x89PNG"
    # force balance: the bottom cap carries the whole weight (frictionless wall), to the residual forces
    bottom, top = data["cap_force"][0]
    assert top == 0.0 and abs(bottom - n * short.gravity.g) <= n * short.protocol.fmax
    z = data["positions"][0][:, 2]
    order = np.argsort(z)
    labels = data["local_structure"][0][order]
    third = n // 3
    low, high = order[:third], order[-third:]
    # denser packing at the bottom: height per sphere, and the hard-sphere spacing of the local labels
    assert np.ptp(z[low]) < 0.9 * np.ptp(z[high])

    def spacing(label):
        return INFINITE_N[LOCAL_NOTATION[label]][0] if LOCAL_NOTATION[label] else np.nan

    bottom_labels, top_labels = Counter(labels[:third]), Counter(labels[-third:])
    dense = sum(c for lab, c in bottom_labels.items() if lab in ("3-3-0", "4-2-2"))
    assert dense >= 0.6 * third
    loose = sum(c for lab, c in top_labels.items() if lab in ("zipper", "twisted zipper", "2-2-0", "3-2-1"))
    assert loose >= 0.5 * third
    assert np.nanmean([spacing(lab) for lab in labels[:third]]) < np.nanmean([spacing(lab) for lab in labels[-third:]])
    assert "3-2-1" in set(labels[third:-third]) | set(labels[-third:])


def test_sweep_records_local_structure_per_step_and_bubble(tmp_path):
    """(S, N) datasets in the file; a step the whole-chain classifier calls straight or a zipper
    has that local label on every bubble (straight), or on every bubble away from the end
    bubbles, which a closed zipper leaves unzipped (zipper)."""
    from ase_bubbles.protocol.sweep import sweep
    from ase_bubbles.system import make_system

    out = str(tmp_path / "s.h5")
    result = sweep(make_system("soft", 8, 0.2), to=4.4, step=0.2, h5=out)
    data, _ = read_sweep(out)
    assert data["local_structure"].shape == data["local_notation"].shape == (len(data["length"]), 8)
    np.testing.assert_array_equal(data["local_structure"], result.data["local_structure"].astype(str))
    seen = set(data["structure"])
    assert {"straight", "zipper"} <= seen
    for labels, notations, whole, pos in zip(data["local_structure"], data["local_notation"],
                                             data["structure"], data["positions"]):
        assert all(LOCAL_NOTATION[lab] == nota for lab, nota in zip(labels, notations))
        if whole == "straight":
            assert set(labels) == {"straight"}
        if whole == "zipper":
            # the end bubbles are off the pattern (the closed zipper: not zipped), an interface
            # of their own: exact beyond reach('2-1-1') = 2 bubbles from them
            inner = np.argsort(pos[:, 2])[1 + reach("2-1-1"):-1 - reach("2-1-1")]
            assert len(inner) and set(labels[inner]) == {"zipper"}
