"""Trajectory-based regression: a short Morse–Witten sweep against a stored reference.

The reference (tests/data/mw_n6_k0.4.traj) was produced by tests/data/regenerate.py; it guards
against unintended changes of the physics or the protocol, not against the analytic laws
(those are tested elsewhere).  The buckling direction is a free rotation about the axis, so the
comparison uses rotation-invariant quantities: heights, distances from the axis, all centre
distances, energies and cap forces.  The bubbles are identical and the caps make the problem
symmetric under the mirror z → L − z, so which bubbles form the doublet is a free choice at a
symmetric saddle (the numerical path decides it): the invariants do not depend on the numbering, and a
frame matches if it or its mirror image does.
Tolerances: 1e-6 D on lengths, 1e-7 relative on energies and cap forces (fmax is 1e-9 γD).
"""

import os
import sys

import numpy as np
import pytest
from ase.io import read

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "data"))
from regenerate import REFERENCE, run  # noqa: E402


def invariants(positions, axis):
    """Label-free, rotation-invariant description: (height, distance from the axis) rows sorted by
    height, and the sorted list of all centre distances."""
    radial = np.linalg.norm(positions[:, :2] - axis, axis=1)
    rows = np.column_stack([positions[:, 2], radial])
    dist = np.linalg.norm(positions[:, None] - positions[None], axis=-1)[np.triu_indices(len(positions), 1)]
    return rows[np.argsort(rows[:, 0])], np.sort(dist)


def same_state(new, old, axis, length):
    """Equal invariants, directly or after the mirror z → L − z."""
    mirror = new.copy()
    mirror[:, 2] = length - mirror[:, 2]
    return any(all(np.allclose(a, b, rtol=1e-7, atol=1e-6) for a, b in zip(invariants(c, axis), invariants(old, axis)))
               for c in (new, mirror))


def test_short_mw_sweep_matches_reference():
    reference = read(REFERENCE, ":")
    result = run()
    assert len(result.frames) == len(reference)
    for new, old in zip(result.frames, reference):
        assert new.info["L"] == pytest.approx(old.info["L"], abs=1e-12)
        assert new.info["converged"] and old.info["converged"]
        axis = np.asarray(old.info["axis"])
        assert same_state(new.positions, old.positions, axis, old.info["L"]), old.info["L"]
        np.testing.assert_allclose(new.get_potential_energy(), old.get_potential_energy(), rtol=1e-7, atol=1e-12)
        np.testing.assert_allclose(new.info["cap_force"], old.info["cap_force"], rtol=1e-7, atol=1e-12)
        assert sorted(new.info["contacts"]) == sorted(old.info["contacts"])
    # the reference itself went somewhere: it buckled and formed extra contacts
    assert max(max(f.info["contacts"]) for f in reference) >= 3
