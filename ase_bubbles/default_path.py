"""The sweep's default path where it meets a bifurcation: which stable branch it keeps.

Near a bifurcation the lowest eigenvalue of the force Jacobian of the state
being followed goes to zero, and which of the states beyond it a relaxation
reaches depends on the optimiser and on ΔL (Newton, FIRE and BFGS took
different sides at the MW N = 10, k/γ = 0.4 end turn, L ≈ 5.45).  The sweep
makes the choice itself, by one rule:

1. **Trigger.** The state the step starts from is *near a bifurcation* when its
   lowest eigenvalue λ (real part, :func:`ase_bubbles.stability.lowest_mode`),
   or λ extrapolated linearly to the target L from the previous recorded step,
   is below ``branch_tol`` × s, s the stiffness scale
   (:func:`ase_bubbles.relaxation.stiffness_scale`).
2. **Both sides.** The step is then relaxed twice, from the predictor displaced
   by ± :data:`BRANCH_KICK` along that soft mode v (scaled so that its largest
   component is 1, the sign fixed so that that component is positive).
3. **Choice.** Of the converged, stable outcomes the sweep keeps the one that
   keeps more symmetry — the smaller chirality |χ| (:func:`chirality`), when the
   two differ by more than :data:`CHIRALITY_TOL` (0.002): at a symmetric pitchfork
   where the symmetric (achiral) state stays stable, the main path keeps it; if
   equally chiral, the lower energy, when the energies differ by more than
   :data:`ENERGY_TOL` (relative); else the + side.

Mirror images (the two sides of a buckling pitchfork) have equal |χ| and
energy: the + side is kept, so the path is the same for every optimiser.

Units: lengths in D; eigenvalues in force per D; energies in k_b·D² or γD².
"""

import numpy as np

#: Displacement (D, of the bubble that moves most) along the soft mode at a branch point.
BRANCH_KICK = 0.02
#: Chiralities closer than this count as equal (χ is in [−1, 1]; a twisted MW zipper has |χ| ≈ 0.07, an
#: achiral state |χ| ≲ 1e-4 from the relaxation residual; close to the bifurcation the chiral side's |χ| is
#: small too, so the tolerance sits just above the noise).
CHIRALITY_TOL = 2e-3
#: Relative energy difference below which two outcomes count as equally low.
ENERGY_TOL = 1e-9
#: Default ``branch_tol`` of :class:`ase_bubbles.settings.SweepSettings` (relative to the stiffness scale).
DEFAULT_BRANCH_TOL = 2e-4


def chirality(positions):
    """Chirality index χ of the chain (dimensionless, in [−1, 1]; 0 for any state with a mirror symmetry).

    With the bonds b_i = x_{i+1} − x_i along the chain (bubble order),

        χ = Σ_i b_i · (b_{i+1} × b_{i+2}) / Σ_i |b_i| |b_{i+1}| |b_{i+2}|,

    a pseudoscalar: unchanged by rotations (about the axis or any other) and by
    the reversal i → N−1−i combined with a half turn, sign-reversed by a mirror.
    It vanishes for planar states (straight, buckled, doublet, zipper) and for
    achiral ones (a zipper whose ends turn in opposite senses), and not for a
    helix or a twisted zipper.
    """
    x = np.asarray(positions, dtype=float)
    if len(x) < 4:
        return 0.0
    b = np.diff(x, axis=0)
    triple = np.einsum("ij,ij->i", b[:-2], np.cross(b[1:-1], b[2:]))
    norms = np.linalg.norm(b, axis=1)
    scale = float((norms[:-2] * norms[1:-1] * norms[2:]).sum())
    return float(triple.sum() / scale) if scale > 0 else 0.0


def near_bifurcation(eigenvalue, scale, branch_tol, trend=None):
    """Step 1 of the rule: is λ (or λ + ``trend``, its linear extrapolation to the target) below branch_tol × s?"""
    if branch_tol <= 0 or not np.isfinite(eigenvalue):
        return False
    limit = branch_tol * scale
    return eigenvalue < limit or (trend is not None and np.isfinite(trend) and eigenvalue + trend < limit)


def oriented(mode):
    """The mode scaled so that its largest component is +1 (the sign convention of the rule)."""
    mode = np.asarray(mode, dtype=float)
    return mode / mode.ravel()[np.argmax(np.abs(mode))]


def preferred(outcomes):
    """Step 3 of the rule: index of the outcome kept among ``outcomes`` = [(chirality, energy), ...] (+ side first)."""
    best = 0
    for k in range(1, len(outcomes)):
        (chi_b, e_b), (chi_k, e_k) = outcomes[best], outcomes[k]
        if abs(abs(chi_k) - abs(chi_b)) > CHIRALITY_TOL:
            if abs(chi_k) < abs(chi_b):
                best = k
        elif e_k < e_b - ENERGY_TOL * max(abs(e_b), abs(e_k), 1e-300):
            best = k
    return best


def relax_both_sides(atoms, mode, relax, memo=None, kick=BRANCH_KICK):
    """Step 2 and 3: relax from x ± ``kick`` v and keep the preferred stable outcome.

    Parameters
    ----------
    atoms : ase.Atoms
        At the predictor (the cap already at the target L); left at the kept state.
    mode : ndarray (N, 3)
        The soft mode of the state the step starts from.
    relax : callable() -> (RelaxResult, float)
        Relaxes ``atoms`` in place (e.g. :func:`ase_bubbles.relaxation.relax_with_fallback`
        with the sweep's settings); returns the result and the lowest eigenvalue.
    memo : dict, optional
        The relaxations' Jacobian memo (:func:`ase_bubbles.relaxation.relax`):
        left holding the kept side's entries.

    Returns
    -------
    (RelaxResult, float, int) or None
        The kept outcome and its side (+1 or −1); None if neither side converged.
    """
    x0 = atoms.positions.copy()
    v = oriented(mode)
    found = []
    for sign in (1, -1):
        atoms.positions = x0 + sign * kick * v
        result, value = relax()
        if result.converged:
            found.append((sign, result, value, atoms.positions.copy(), chirality(atoms.positions),
                          float(atoms.get_potential_energy()), None if memo is None else dict(memo)))
    if not found:
        atoms.positions = x0
        return None
    k = preferred([(chi, energy) for *_, chi, energy, _ in found])
    sign, result, value, positions, _, _, saved = found[k]
    if memo is not None:
        memo.clear()
        memo.update(saved)
    result.steps += sum(other[1].steps for j, other in enumerate(found) if j != k)
    atoms.positions = positions
    return result, value, sign
