"""Symmetries of a confined chain (rotation about the axis, mirror planes, reversal) on ideal structures."""

import numpy as np
import pytest

from ase_bubbles import ideal
from ase_bubbles.protocol.symmetry import equivalent_distance, image, mode_parity, operation, symmetries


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
