"""Symmetries of a confined chain (rotation about the axis, mirror planes, reversal) on ideal structures."""

import numpy as np
import pytest

from ase_bubbles import ideal
from ase_bubbles.protocol.symmetry import equivalent_distance, group_of, image, mode_parity, operation, symmetries


def state(positions):
    positions = np.asarray(positions, dtype=float)
    return positions, float(positions[:, 2].max() + 0.5)


def names(positions):
    pos, length = state(positions)
    return [op.name for op, _ in symmetries(pos, length, (0.0, 0.0))]


def test_planar_zipper_has_its_plane_as_mirror_and_the_twisted_zipper_none():
    zipper = names(ideal.zipper(10))
    assert any(n.startswith("mirror") and "reversal" not in n for n in zipper)
    twisted = names(ideal.twisted_zipper(10))
    assert not any(n.startswith("mirror") and "reversal" not in n for n in twisted)  # chiral
    assert twisted  # but the two-fold axis across the tube (mirror × reversal) remains


def test_layered_330_has_the_threefold_axis():
    found = names(ideal.triangular_330(12))
    assert "rotation 120°" in found and "rotation 240°" in found


@pytest.mark.parametrize("build", [lambda: ideal.zipper(10), lambda: ideal.boerdijk_coxeter(10),
                                   lambda: ideal.twisted_zipper(10)])
def test_images_under_the_group_are_equivalent_and_a_deformation_is_not(build):
    pos, length = state(build())
    for op in (operation("rotation", 0.7), operation("mirror", 1.1, reversal=True), operation("rotation", 2.0, True)):
        x = pos.copy()
        x[:, 2] -= 0.5 * length
        img = x @ op.matrix.T
        img[:, 2] += 0.5 * length
        assert equivalent_distance(pos, img[::-1], length, (0.0, 0.0)) < 1e-9
    bent = pos.copy()
    bent[3, 0] += 0.02
    assert abs(equivalent_distance(pos, bent, length, (0.0, 0.0)) - 0.02) < 0.011


def test_transverse_mode_of_the_straight_chain_is_odd_and_the_axial_one_even():
    pos, length = state(ideal.straight_chain(6))
    transverse = np.zeros_like(pos)
    transverse[:, 0] = (-1.0) ** np.arange(6)
    parity, op = mode_parity(transverse, pos, length, (0.0, 0.0))
    assert parity == pytest.approx(-1.0) and op is not None
    axial = np.zeros_like(pos)
    axial[:, 2] = np.linspace(-1, 1, 6) ** 3  # the ends move apart symmetrically: reversal-even
    assert mode_parity(axial, pos, length, (0.0, 0.0))[0] == pytest.approx(1.0)


def test_image_permutes_and_rotates_a_field():
    pos, length = state(ideal.zipper(6))
    for op, perm in symmetries(pos, length, (0.0, 0.0)):
        x = pos.copy()
        x[:, 2] -= 0.5 * length
        # the state itself, as a field of offsets, is invariant
        assert np.allclose(image(op, perm, x), x, atol=1e-9)


@pytest.mark.parametrize("build, order", [(lambda: ideal.straight_chain(6), 16), (lambda: ideal.zipper(10), 4),
                                          (lambda: ideal.triangular_330(12), 12),
                                          (lambda: ideal.boerdijk_coxeter(10), 2)])
def test_group_of_a_state_is_a_group_whose_average_projects_onto_its_symmetric_states(build, order):
    """The closure of the symmetries found: every product of two elements is an element (the on-axis chain's
    group is the square's eight xy operations times the reversal); the group average P is a projector
    (P² = P) whose image is invariant under every element, and it leaves the symmetric state itself alone."""
    pos, length = state(build())
    group = group_of(pos, length, (0.0, 0.0))
    assert group.order == order and group.contains(group)
    for m1, p1 in zip(group.matrices, group.perms):
        for m2, p2 in zip(group.matrices, group.perms):
            assert any(np.array_equal(p2[p1], p) and np.allclose(m2 @ m1, m, atol=1e-9)
                       for m, p in zip(group.matrices, group.perms))
    noisy = pos + 1e-3 * np.random.default_rng(0).standard_normal(pos.shape)
    once = group.positions(noisy, length, (0.0, 0.0))
    assert np.abs(group.positions(once, length, (0.0, 0.0)) - once).max() < 1e-14
    centred = once - [0.0, 0.0, 0.5 * length]
    for g in group.images(centred):
        assert np.abs(g - centred).max() < 1e-14
    assert np.abs(group.positions(pos, length, (0.0, 0.0)) - pos).max() < 1e-14


def test_a_state_without_symmetry_has_the_trivial_group_and_a_stabiliser_is_a_subgroup():
    """A generic state: the identity alone.  The zipper's stabiliser of a mode odd under its plane's mirror
    and even under the half turn + reversal keeps exactly the elements that leave the mode unchanged."""
    pos, length = state(ideal.zipper(10))
    generic = pos + 0.05 * np.random.default_rng(1).standard_normal(pos.shape)
    assert group_of(generic, length, (0.0, 0.0)).order == 1
    group = group_of(pos, length, (0.0, 0.0))
    mirror = next(i for i, name in enumerate(group.names) if name.startswith("mirror") and "reversal" not in name)
    field = np.random.default_rng(2).standard_normal(pos.shape)
    odd = 0.5 * (field - group.images(field)[mirror])  # odd under that mirror
    half_turn = next(i for i, name in enumerate(group.names) if name == "rotation 180° + reversal")
    odd = 0.5 * (odd + group.images(odd)[half_turn])  # and even under the half turn + reversal
    kept = group.stabiliser(odd)
    assert kept.contains(kept) and group.contains(kept)
    assert set(kept.names) == {"identity", "rotation 180° + reversal"}
    assert np.allclose(group.overlaps(odd)[mirror], -1.0)


@pytest.mark.parametrize("azimuth", [0.0, 0.3, np.pi / 2, 2.0])
@pytest.mark.parametrize("n, expected", [(10, "rotation 180°, reversal"), (9, "rotation 180°, rotation 180° + reversal")])
def test_the_zig_zag_buckling_has_one_name_whatever_its_azimuth(n, expected, azimuth):
    """v_i = (−1)^i ê(α) on the straight chain: v → −v under the half turn; under the reversal
    i → N − 1 − i, v_i → (−1)^(N−1) v_i, odd for even N and even for odd N (then the half turn with the
    reversal is odd).  No mirror is named: whether the mirror listed as the axis's representative
    is odd depends on α, which a degenerate pair leaves to round-off."""
    from ase_bubbles.protocol.symmetry import broken_symmetry

    pos, length = state(ideal.straight_chain(n))
    mode = np.zeros_like(pos)
    mode[:, 0], mode[:, 1] = np.cos(azimuth), np.sin(azimuth)
    mode *= ((-1.0) ** np.arange(n))[:, None]
    assert broken_symmetry(mode, pos, length, (0.0, 0.0)) == expected
    axial = np.zeros_like(pos)
    axial[:, 2] = np.linspace(-1, 1, n) ** 3                  # even under every operation: breaks none
    assert broken_symmetry(axial, pos, length, (0.0, 0.0)) == ""


def test_operation_names_are_canonical():
    assert operation("rotation", 0.0, True).name == "reversal"
    assert operation("rotation", -1e-13).name == "rotation 0°"             # not 360° from round-off
    assert operation("mirror", np.radians(210.0)).name == "mirror at 30°"  # the same line as 30°
    assert operation("mirror", np.radians(-60.0), True).name == "mirror at 120° + reversal"
    assert operation("rotation", np.radians(-90.0)).name == "rotation 270°"


GROUP_STATES = [lambda: ideal.straight_chain(6), lambda: ideal.zipper(10), lambda: ideal.triangular_330(12),
                lambda: ideal.boerdijk_coxeter(10)]


def plain_closure(n, generators):
    """The closure by the plain queue (last in, first out; one product at a time), as a reference."""
    elements = [(np.eye(3), np.arange(n))]
    queue = [(op.matrix, np.asarray(perm)) for op, perm in generators]
    while queue:
        matrix, perm = queue.pop()
        if any(np.array_equal(p, perm) and np.abs(m - matrix).max() < 1e-6 for m, p in elements):
            continue
        elements.append((matrix, perm))
        for m2, p2 in list(elements):
            queue.append((m2 @ matrix, p2[perm]))
            queue.append((matrix @ m2, perm[p2]))
    return elements


@pytest.mark.parametrize("build", GROUP_STATES)
def test_the_closure_finds_the_elements_of_the_plain_queue_in_its_order(build):
    """The batched closure keeps the same elements, in the same order and with the same matrices, as taking
    the queued products one by one: the order sets the summation order of the group average."""
    from ase_bubbles.protocol.symmetry import _closure

    pos, length = state(build())
    found = symmetries(pos, length, (0.0, 0.0), 1e-5)
    if np.hypot(pos[:, 0], pos[:, 1]).max() < 1e-5:
        found = found + [(operation("rotation", 0.5 * np.pi), np.arange(len(pos)))]
    group, plain = _closure(len(pos), found), plain_closure(len(pos), found)
    assert group.order == len(plain)
    for m, p, (m_ref, p_ref) in zip(group.matrices, group.perms, plain):
        assert np.array_equal(m, m_ref) and np.array_equal(p, p_ref)


@pytest.mark.parametrize("build", GROUP_STATES)
def test_the_group_average_adds_the_images_one_by_one_and_a_stack_is_each_state_alone(build):
    """P v = (1/|G|) Σ_g g v with the images added in the order of the elements, to the bit (the average of
    forces and displacements along a relaxation must not depend on how it is evaluated); a stack of states
    projected at once gives each state's projection; the projection matrix built from a stack is the one
    built column by column, and it is the group average as a matrix."""
    from ase_bubbles.protocol.optimize import projection_matrix

    pos, length = state(build())
    group = group_of(pos, length, (0.0, 0.0))
    rng = np.random.default_rng(5)
    fields = [pos, rng.standard_normal(pos.shape), 1e-7 * rng.standard_normal(pos.shape)]
    for v in fields:
        total = np.zeros_like(v)
        for matrix, perm in zip(group.matrices, group.perms):
            total[perm] += v @ matrix.T
        assert np.array_equal(group.vectors(v), total / group.order)
    stack = pos + 1e-3 * rng.standard_normal((4,) + pos.shape)
    together = group.positions(stack, length, (0.0, 0.0))
    for x, projected in zip(stack, together):
        assert np.array_equal(projected, group.positions(x, length, (0.0, 0.0)))

    def project(x):
        return group.positions(x, length, (0.0, 0.0))

    one_by_one = projection_matrix(project, stack[0])
    direct = group.projector()
    assert np.abs(direct - one_by_one).max() < 1e-12
    assert np.abs(direct @ direct - direct).max() < 1e-12 and np.abs(direct - direct.T).max() < 1e-12
    project.projector = group.projector
    assert np.array_equal(projection_matrix(project, stack[0]), direct)
    v = rng.standard_normal(pos.shape)
    assert np.abs(direct @ v.ravel() - group.vectors(v).ravel()).max() < 1e-12


@pytest.mark.parametrize("build", [lambda: ideal.straight_chain(6), lambda: ideal.zipper(10),
                                   lambda: ideal.twisted_zipper(10)])
def test_parity_and_broken_symmetry_take_the_symmetries_already_found(build):
    """Passing ``operations=symmetries(...)`` gives what each function finds by itself."""
    from ase_bubbles.protocol.symmetry import broken_symmetry

    pos, length = state(build())
    rng = np.random.default_rng(3)
    ops = symmetries(pos, length, (0.0, 0.0))
    for mode in rng.normal(size=(4, *pos.shape)):
        parity, op = mode_parity(mode, pos, length, (0.0, 0.0))
        given = mode_parity(mode, pos, length, (0.0, 0.0), operations=ops)
        assert given[0] == parity and getattr(given[1], "name", None) == getattr(op, "name", None)
        assert broken_symmetry(mode, pos, length, (0.0, 0.0), operations=ops) == broken_symmetry(mode, pos, length,
                                                                                                  (0.0, 0.0))


def test_a_pitchfork_finds_the_symmetries_of_its_state_once(monkeypatch):
    """Soft N = 6, k/k_b = 0.1: one pitchfork (the zig-zag buckling of the straight chain, odd under the
    half turn and the reversal); its classification searches the state's symmetries once and passes
    them to the parity and to the name of what breaks."""
    from ase_bubbles.protocol import bifurcations
    from ase_bubbles.protocol.sweep import sweep
    from ase_bubbles.system import make_system

    found, passed = [], []
    real = bifurcations.symmetries
    monkeypatch.setattr(bifurcations, "symmetries", lambda *a, **k: found.append(real(*a, **k)) or found[-1])
    for name in ("mode_parity", "broken_symmetry"):
        wrapped = getattr(bifurcations, name)
        monkeypatch.setattr(bifurcations, name, lambda *a, _f=wrapped, _n=name, **k:
                            passed.append((_n, k.get("operations"))) or _f(*a, **k))
    l_c = 6 - 0.1 / (2 + 2 * np.cos(np.pi / 6) + 0.1) * 7  # docs/theory.md: the soft buckling length
    result = sweep(make_system("soft", 6, 0.1), start=l_c + 0.08, to=l_c - 0.07, step=0.05, bifurcation_tol=1e-6)
    assert list(result.bifurcation_kind) == ["pitchfork"]
    assert list(result.data["bifurcation_symmetry"]) == ["rotation 180°, reversal"]
    assert len(found) == 1 and [n for n, _ in passed] == ["mode_parity", "broken_symmetry"]
    assert all(ops is found[0] for _, ops in passed)


def test_a_kept_closure_is_the_fresh_closure_of_the_new_state():
    """group_of keeps the closure for repeated exact generators: two on-axis chains of different lengths (the
    same generators) get the group a fresh closure of the second one's own symmetries gives, element by
    element, and the projector is built once per group and cannot be changed."""
    from ase_bubbles.protocol import symmetry

    n = 6
    first = np.zeros((n, 3))
    first[:, 2] = 0.5 + np.arange(n)
    second = first.copy()
    second[:, 2] = 0.5 + 0.9 * np.arange(n)  # shorter, still on the axis and reversal-symmetric
    a = group_of(first, float(n), (0.0, 0.0))
    b = group_of(second, 0.9 * (n - 1) + 1.0, (0.0, 0.0))
    found = symmetries(second, 0.9 * (n - 1) + 1.0, (0.0, 0.0), symmetry.SYMMETRY_TOL)
    fresh = symmetry._closure(n, found + [(operation("rotation", 0.5 * np.pi), np.arange(n))])
    assert b.order == fresh.order == a.order == 16
    assert np.array_equal(b.matrices, fresh.matrices) and np.array_equal(b.perms, fresh.perms)
    assert b.names == fresh.names
    assert b.projector() is b.projector()
    with pytest.raises(ValueError):
        b.projector()[0, 0] = 1.0
