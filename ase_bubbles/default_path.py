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
2. **Both sides.** The step is relaxed from the predictor; if the outcome has
   moved along that soft mode v (scaled so that its largest component is 1,
   the sign fixed so that that component is positive) by more than a quarter
   of :data:`BRANCH_KICK`, the predictor displaced by :data:`BRANCH_KICK` to the
   other side is relaxed too (:func:`relax_both_sides`).
3. **Choice.** Of the converged, stable outcomes the sweep keeps the one that
   keeps more symmetry — the smaller chirality |χ| (:func:`chirality`), when the
   two differ by more than :data:`CHIRALITY_TOL` (0.002): at a symmetric pitchfork
   where the symmetric (achiral) state stays stable, the main path keeps it; if
   equally chiral, the lower energy, when the energies differ by more than
   :data:`ENERGY_TOL` (relative); else the + side (positive amplitude along v).

Mirror images (the two sides of a buckling pitchfork) have equal |χ| and
energy: the + side is kept, so the path is the same for every optimiser.  The
stable outcome not kept is recorded (the sweep's ``alternative_*`` datasets), and
the branch tree (:func:`ase_bubbles.branches.follow_branches`) follows it when it is
not a symmetric image of a known state.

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
#: Outcomes whose centres differ by less than this (D) are one state.
SAME_STATE = 1e-3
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


def relax_both_sides(atoms, mode, relax, memo=None, kick=BRANCH_KICK, set_aside=None):
    """Steps 2 and 3: the outcomes on both sides of the soft ``mode``; keep the preferred stable one.

    First a plain relaxation from the predictor.  Its side is its amplitude
    a = Δx·v / v·v along v (the oriented mode); if |a| < ``kick`` / 4 it took
    no side and is kept.  Otherwise the predictor is displaced by ``kick`` to
    the other side, −sign(a) ``kick`` v, and relaxed too, and the rule chooses
    between the two (the side with a > 0 counting as the + side): the same
    outcome whichever side the optimiser fell to first, at the price of one
    relaxation where a branch is taken.  If the plain relaxation does not
    converge, both sides are kicked.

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
    kick : float
        Displacement (D) of the bubble that moves most.
    set_aside : list, optional
        Receives ``(positions (N, 3), energy)`` of every converged, stable outcome that is
        not kept (and not the kept state): the other branch at this step, for the branch
        tree (:func:`ase_bubbles.branches.follow_branches`).

    Returns
    -------
    (RelaxResult, float, int) or None
        The kept outcome and its side (+1 or −1; 0 if no side was taken); None if nothing converged.
    """
    x0 = atoms.positions.copy()
    v = oriented(mode)
    start_memo = None if memo is None else dict(memo)
    found = []

    def attempt(displacement):
        atoms.positions = x0 + displacement * v
        if memo is not None:
            memo.clear()
            memo.update(start_memo)
        result, value = relax()
        side = float(np.vdot(atoms.positions - x0, v) / np.vdot(v, v))
        if result.converged:
            found.append((side, result, value, atoms.positions.copy(), chirality(atoms.positions),
                          float(atoms.get_potential_energy()), None if memo is None else dict(memo)))
        return result.converged, side

    converged, side = attempt(0.0)
    if converged and abs(side) < 0.25 * kick:
        return found[0][1], found[0][2], 0
    if converged:
        attempt(-np.sign(side) * kick)
    else:
        attempt(kick)
        attempt(-kick)
    if not found:
        atoms.positions = x0
        return None
    if len(found) == 2 and np.abs(found[0][3] - found[1][3]).max() < SAME_STATE:
        found = found[:1]  # both sides relaxed to one state: the first found stands
    found.sort(key=lambda item: -item[0])  # the + side first
    k = preferred([(chi, energy) for _, _, _, _, chi, energy, _ in found])
    side, result, value, positions, _, _, saved = found[k]
    result.steps += sum(other[1].steps for j, other in enumerate(found) if j != k)
    if set_aside is not None:
        set_aside.extend((other[3], other[5]) for j, other in enumerate(found) if j != k)
    atoms.positions = positions
    if memo is not None:
        memo.clear()
        memo.update(saved)
    return result, value, int(np.sign(side))
