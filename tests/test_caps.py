"""The caps: the affine compression helper, and the README's first snippet with both models."""

import os
import re

import numpy as np
import pytest

from ase_bubbles import make_chain, make_system
from ase_bubbles.caps import cap_separation, compress_to, set_cap_separation

README = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "README.md")


def test_compress_to_scales_z_affinely_and_moves_the_cap():
    atoms = make_chain(5, length=6.0, perturbation=0.1, seed=3)
    before = atoms.positions.copy()
    compress_to(atoms, 4.5)
    assert cap_separation(atoms) == 4.5
    np.testing.assert_allclose(atoms.positions[:, 2], before[:, 2] * 0.75, rtol=1e-15)
    np.testing.assert_array_equal(atoms.positions[:, :2], before[:, :2])
    # each bubble keeps its fraction of the way between the caps
    np.testing.assert_allclose(atoms.positions[:, 2] / 4.5, before[:, 2] / 6.0, rtol=1e-15)


@pytest.mark.parametrize("length", [0.0, -1.0, float("nan")])
def test_compress_to_refuses_bad_lengths_before_moving_anything(length):
    atoms = make_chain(3)
    before = atoms.positions.copy()
    with pytest.raises(ValueError, match="length"):
        compress_to(atoms, length)
    np.testing.assert_array_equal(atoms.positions, before)


def first_readme_snippet():
    blocks = re.findall(r"```python\n(.*?)```", open(README, encoding="utf-8").read(), re.S)
    snippet = next(b for b in blocks if "compress_to" in b)
    assert '"soft"' in snippet
    return snippet


@pytest.mark.parametrize("model", ["soft", "mw"])
def test_readme_snippet_runs_with_both_models(model, capsys):
    """Changing "soft" to "mw" must work: the affine step keeps the MW overlaps small."""
    namespace = {}
    exec(first_readme_snippet().replace('"soft"', f'"{model}"'), namespace)
    atoms = namespace["atoms"]
    assert "converged=True" in capsys.readouterr().out
    caps = atoms.calc.get_property("cap_forces", atoms)
    # force balance along z of the relaxed chain: both caps carry the same load, and it is a compression
    assert caps[0] > 0 and caps[0] == pytest.approx(caps[1], rel=1e-6)


def test_moving_the_cap_alone_is_what_fails_for_bubbles():
    """Why the helper exists: from L = N (touching), set_cap_separation leaves the top bubble
    half a diameter inside the cap; the affine map shares the 5 % strain out (0.5 × 0.05 D each)."""
    moved, scaled = make_system("mw", 10, 0.4), make_system("mw", 10, 0.4)
    set_cap_separation(moved, 9.5)
    compress_to(scaled, 9.5)
    assert moved.positions[:, 2].max() + 0.5 - 9.5 == pytest.approx(0.5, abs=1e-12)
    assert scaled.positions[:, 2].max() + 0.5 - 9.5 == pytest.approx(0.025, abs=1e-12)
