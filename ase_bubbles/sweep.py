"""Quasi-static compression (or expansion) sweeps between the caps.

The protocol of the source paper (§3.1–3.3): start from a straight chain, move
the upper cap by ΔL, relax, record, repeat — each step starting from the
previous relaxed configuration.  Here each relaxation is an ASE optimiser run
(by default :class:`ase_bubbles.optimize.PseudoTransient`, Newton steps that
start from the previous state's force Jacobian, up to N = 200; FIRE beyond)
with step sizes set for the project's reduced units, the new
step starts from the old configuration stretched affinely in z (so that the
caps' displacement is shared by the whole chain, not felt only by the end
bubbles), and every relaxed state is tested for stability: if the force
Jacobian has an eigenvalue with negative real part (a saddle such as the
straight chain past its buckling threshold), the configuration is moved along
that mode to where the force along it vanishes and relaxed again.

A step that does not reach ``fmax`` in ``max_steps`` optimiser steps (or whose
calculation fails, e.g. an optimiser step into a geometry the contact model
refuses) is retried from the last good state with the fallback optimiser
(:data:`FALLBACK_OPTIMIZER`), then in 2, 4, ... sub-steps (``refine`` levels).
If it still fails it is recorded with ``converged = False`` and a warning
(``on_failure='flag'``, the default) or the sweep stops with
:class:`SweepError` after writing what it has (``on_failure='raise'``).  It is
never recorded as converged.  A step whose final geometry the calculator
cannot evaluate at all (``CalculationFailed``) cannot be recorded: the sweep
stops with :class:`SweepError`, the files holding every step before it.

Units: lengths in D, forces in k_b·D or γD.
"""

import json
import warnings
from dataclasses import dataclass

import numpy as np
from ase.calculators.calculator import CalculationFailed
from ase.calculators.singlepoint import SinglePointCalculator
from ase.optimize import BFGS, FIRE, LBFGS
from scipy.optimize import brentq

from . import __version__
from .caps import cap_separation, cell_axis, set_cap_separation
from .chain import bubble_diameters
from .local_structure import local_labels
from .optimize import PseudoTransient, largest_force
from .stability import DENSE_MAX, dense_affordable, hessian, lowest_mode
from .storage import SCHEMA_VERSION, SweepRecorder
from .system import model_name
from .transitions import bisect_transition, classify_atoms, transition_arrays
from .trap import trap_of
from .units import ENERGY_UNIT, FORCE_UNIT, LENGTH_UNIT
from .validation import check_choice, check_int, check_number

#: ASE optimisers with settings for reduced units (stiffness ~1 force/D, lengths ~1 D),
#: not ASE's eV/Å defaults (BFGS alpha=70, maxstep=0.2 Å).
OPTIMIZERS = {
    "fire": (FIRE, {"dt": 0.1, "dtmax": 0.5, "maxstep": 0.05}),
    "bfgs": (BFGS, {"alpha": 1.0, "maxstep": 0.05}),
    "lbfgs": (LBFGS, {"alpha": 1.0, "maxstep": 0.05, "memory": 20}),
    "newton": (PseudoTransient, {"maxstep": 0.05}),
}

#: Optimiser tried when the chosen one fails on a step.  FIRE needs no curvature
#: estimate, so it copes with the non-convex stretches near transitions where
#: ASE's LBFGS and BFGS (no line search) can wander off; BFGS's curvature model
#: finishes the slow, nearly flat relaxations where FIRE runs out of steps, and
#: is the better rescue of a Newton run that stalled (measured: MW N = 12,
#: k/γ = 0.75, L 12 → 3.35 — with FIRE as newton's fallback one step stays
#: unconverged after 20 689 optimiser steps, with BFGS all converge, 1596 steps
#: in all).
FALLBACK_OPTIMIZER = {"fire": "bfgs", "bfgs": "fire", "lbfgs": "fire", "newton": "bfgs"}

#: Optimiser names accepted by :func:`sweep` ('auto': :func:`resolve_optimizer`).
OPTIMIZER_CHOICES = (*OPTIMIZERS, "auto")
#: Default optimiser: see :func:`resolve_optimizer` and docs/accuracy_cost.md.
DEFAULT_OPTIMIZER = "auto"


def resolve_optimizer(name, atoms):
    """The optimiser ``'auto'`` stands for: 'newton' while the dense Jacobian is affordable, else 'fire'.

    'newton' (:class:`ase_bubbles.optimize.PseudoTransient`) needs the force
    Jacobian, which the stability test computes densely anyway up to
    :data:`ase_bubbles.stability.DENSE_MAX` coordinates (N ≤ 200); beyond, each
    Jacobian costs 3N force calls that nothing else shares, and FIRE is used.
    """
    if name != "auto":
        return name
    return "newton" if atoms.positions.size <= DENSE_MAX else "fire"


#: Up to this many coordinates (N = 30) a sweep keeps the Jacobian of every relaxed state
#: (≤ 65 kB each) for the bisection trials that restart from them; beyond, only the latest.
KEEP_JACOBIANS_MAX = 90

#: Default force tolerance (force unit): well below the smallest forces of interest.
DEFAULT_FMAX = 1e-6


class SweepError(RuntimeError):
    """A sweep step could not be relaxed (raised with ``on_failure='raise'``)."""


@dataclass
class RelaxResult:
    """Outcome of one relaxation: converged flag, optimiser steps, largest residual force."""

    converged: bool
    steps: int
    fmax: float
    reason: str = ""


def max_force(atoms):
    """Largest total force (trap included) on any bubble, in the force unit."""
    return largest_force(atoms.get_forces())


def relax(atoms, fmax=DEFAULT_FMAX, optimizer=DEFAULT_OPTIMIZER, max_steps=5000, memo=None, observer=None,
          **options):
    """Relax ``atoms`` with an ASE optimiser set for reduced units.

    Parameters
    ----------
    fmax : float
        Force tolerance (k_b·D or γD).
    optimizer : {'auto', 'newton', 'fire', 'bfgs', 'lbfgs'}
        ASE optimiser ('newton': :class:`ase_bubbles.optimize.PseudoTransient`;
        'auto': :func:`resolve_optimizer`).
    max_steps : int
        Optimiser steps allowed.
    memo : dict, optional
        Holds the force Jacobian last computed (key ``'jacobian'``, force per D):
        'newton' starts from it and leaves its own there.
    observer : callable, optional
        Called as ``observer(atoms)`` after every optimiser step (e.g. to
        advance a progress bar).
    **options :
        Overrides of the optimiser's settings (e.g. ``maxstep`` in D, ``alpha``
        in force/D for BFGS).

    Returns
    -------
    RelaxResult
    """
    check_choice("optimizer", optimizer, OPTIMIZER_CHOICES)
    cls, defaults = OPTIMIZERS[resolve_optimizer(optimizer, atoms)]
    extra = {}
    if cls is PseudoTransient and memo is not None and memo.get("jacobian") is not None:
        if np.shape(memo["jacobian"]) == (atoms.positions.size,) * 2:
            extra["jacobian"] = memo["jacobian"]
    opt = cls(atoms, logfile=None, **{**defaults, **options, **extra})
    if observer is not None:
        opt.attach(observer, 1, atoms)
    converged = bool(opt.run(fmax=fmax, steps=max_steps))
    if cls is PseudoTransient and memo is not None:
        memo["jacobian"] = opt.jacobian
    return RelaxResult(converged, int(opt.nsteps), max_force(atoms), "" if converged else "fmax not reached")


def _leave_saddle(atoms, mode, largest=0.5):
    """Move along an unstable ``mode`` to where the force along it vanishes again.

    Along the mode the force projection g(a) = F(x + a v)·v grows from zero
    (negative curvature) and turns back once the structure has formed; its
    root (scipy's brentq) is the new state's amplitude, found whatever the
    curvature — a fixed kick would be too small for a barely unstable mode
    and too large for a strongly unstable one.  ``largest`` is the largest
    amplitude tried (D, on the bubble that moves most).
    """
    x0 = atoms.positions.copy()
    v = mode / np.abs(mode).max()

    def g(a):
        atoms.positions = x0 + a * v
        return float(np.vdot(atoms.get_forces(), v))

    lo, hi = 1e-4, 2e-3
    while g(hi) > 0 and hi < largest:
        lo, hi = hi, 2 * hi
    if g(hi) > 0:
        atoms.positions = x0 + hi * v
        return
    if g(lo) < 0:  # the restoring force starts at once: the smallest amplitude tried
        atoms.positions = x0 + lo * v
        return
    atoms.positions = x0 + brentq(g, lo, hi, xtol=1e-6) * v


def stabilise(atoms, fmax, optimizer, max_steps, eig_tol=1e-4, max_kicks=6, memo=None, observer=None, **options):
    """Relax, then leave saddles along their unstable mode until the lowest eigenvalue is ≥ −``eig_tol``.

    ``eig_tol`` (force/D) separates a saddle from a numerically flat direction
    (e.g. the rotation about the axis, exactly zero).  Each saddle is left by
    :func:`_leave_saddle` and relaxed again, at most ``max_kicks`` times.
    ``memo`` (see :func:`relax`) receives the Jacobian of the stability test;
    ``observer`` is passed on to :func:`relax`.
    Returns ``(RelaxResult, lowest_eigenvalue)``; the result is not converged
    if a saddle remains.
    """
    memo = {} if memo is None else memo
    result = relax(atoms, fmax, optimizer, max_steps, memo, observer, **options)
    steps, value = result.steps, float("nan")
    for attempt in range(max_kicks + 1):
        if not result.converged:
            return RelaxResult(False, steps, result.fmax, "fmax not reached"), value
        jacobian = hessian(atoms) if dense_affordable(atoms) else None
        value, mode = lowest_mode(atoms, jacobian=jacobian)
        memo["jacobian"] = jacobian
        if value >= -eig_tol:
            return RelaxResult(True, steps, result.fmax), value
        if attempt == max_kicks:
            break
        _leave_saddle(atoms, mode * np.sign(mode.ravel()[np.argmax(np.abs(mode))]))  # deterministic sign
        result = relax(atoms, fmax, optimizer, max_steps, memo, observer, **options)
        steps += result.steps
    return RelaxResult(False, steps, result.fmax, f"still a saddle (lowest eigenvalue {value:.3g})"), value


def _move_cap(atoms, length):
    """Set L and stretch the z coordinates affinely (the predictor of the next step)."""
    old = cap_separation(atoms)
    atoms.positions[:, 2] *= length / old
    set_cap_separation(atoms, length)


def recorded_state(atoms, length, result, value, info, classifier_params=None):
    """The HDF5 row (:data:`ase_bubbles.storage.DATASETS`) and trajectory frame of a relaxed state.

    The frame is a copy of ``atoms`` without constraints (ASE could not read a
    custom one back), with a single-point calculator holding the energy and the
    total forces, and ``info`` plus the step's data in ``frame.info``.  Raises
    :class:`SweepError` if the calculator cannot evaluate the state.
    """
    try:
        energy = float(atoms.get_potential_energy())
        forces = atoms.get_forces()
    except CalculationFailed as exc:  # no state to record: every retry ended where the model fails
        raise SweepError(f"step at L = {length:.6g} D: no valid state to record ({exc})") from exc
    res = atoms.calc.results
    radial = np.linalg.norm(atoms.positions[:, :2] - cell_axis(atoms), axis=1)
    structure = classify_atoms(atoms, classifier_params)
    local = local_labels(structure, atoms.positions, cell_axis(atoms))
    row = {
        "length": float(length), "positions": atoms.positions.copy(), "energy": energy,
        "cap_force": np.asarray(res["cap_forces"], dtype=float),
        "contacts": np.asarray(res["contacts"], dtype=int), "converged": result.converged,
        "fmax": result.fmax, "optimizer_steps": result.steps, "lowest_eigenvalue": value,
        "max_radial": float(radial.max()), "structure": structure.label, "notation": structure.notation,
        "local_structure": local.label, "local_notation": local.notation,
    }
    frame = atoms.copy()
    frame.set_constraint()
    frame.calc = SinglePointCalculator(frame, energy=energy, free_energy=energy, forces=forces)
    frame.info.update(info)
    frame.info.update({
        "L": float(length), "converged": result.converged, "optimizer_steps": result.steps,
        "fmax": result.fmax, "cap_force": row["cap_force"].tolist(), "contacts": row["contacts"].tolist(),
        "lowest_eigenvalue": value, "structure": structure.label, "notation": structure.notation,
    })
    return row, frame


def locate_transitions(atoms, recorder, tol, relax_at, params=None):
    """Bisect every change of structure between consecutive recorded steps; restores the last state."""
    rows = recorder.rows
    labels, lengths, positions = rows["structure"], rows["length"], rows["positions"]
    found = [bisect_transition(atoms, positions[s - 1], lengths[s - 1], lengths[s], relax_at, tol, params,
                               lower_label=labels[s])
             for s in range(1, len(labels)) if labels[s] != labels[s - 1]]
    atoms.positions = positions[-1]
    set_cap_separation(atoms, lengths[-1])
    return found


def sweep_lengths(start, to, step):
    """Cap separations from ``start`` to ``to`` (both included) in steps of ``step`` (D)."""
    count = int(np.floor(abs(to - start) / step + 1e-9))
    lengths = start + np.sign(to - start) * step * np.arange(count + 1)
    if abs(lengths[-1] - to) > 1e-9 * max(1.0, abs(to)):
        lengths = np.append(lengths, to)
    return lengths


@dataclass
class SweepResult:
    """What a sweep recorded, as arrays (see :mod:`ase_bubbles.storage` for the meaning)."""

    data: dict
    attrs: dict
    frames: list

    def __getattr__(self, name):
        try:
            return self.__dict__["data"][name]
        except KeyError:
            raise AttributeError(name) from None


def sweep(atoms, to, step, start=None, fmax=DEFAULT_FMAX, optimizer=DEFAULT_OPTIMIZER, max_steps=5000,
          stability=True, refine=3, on_failure="flag", h5=None, traj=None, progress=False,
          checkpoint_seconds=10.0, extra_attrs=None, transition_tol=None, classifier_params=None,
          min_step=None, **options):
    """Compress (``to`` < ``start``) or expand a chain quasi-statically and record every step.

    Parameters
    ----------
    atoms : ase.Atoms
        The chain with its calculator and (usually) a :class:`RadialConfinement`.
    to : float
        Final cap separation L/D (> 0).
    step : float
        |ΔL| per recorded step in D (> 0).
    start : float, optional
        First cap separation in D (default: the current ``atoms.cell[2, 2]``).
        Must not exceed the sum of the diameters: beyond it the bubbles do not
        touch both caps and the chain is not held in z.
    fmax : float
        Force tolerance of each relaxation (force unit).
    optimizer : {'auto', 'newton', 'fire', 'bfgs', 'lbfgs'}
        ASE optimiser of each relaxation (:data:`OPTIMIZERS`); 'auto' (the
        default) is 'newton' up to N = 200, 'fire' beyond (:func:`resolve_optimizer`).
    max_steps : int
        Optimiser steps per relaxation attempt.
    stability : bool
        Test each relaxed state with the force Jacobian's eigenvalues and leave saddles.
    refine : int
        Levels of sub-step halving tried when a step does not converge.
    on_failure : {'flag', 'raise'}
        What to do with a step that still does not converge (see module doc).
    h5, traj : str, optional
        HDF5 and ASE trajectory output paths.
    progress : bool
        Show a tqdm progress bar.
    checkpoint_seconds : float
        Interval of the atomic checkpoints of the output files.
    extra_attrs : dict, optional
        More root attributes for the HDF5 file.
    transition_tol : float, optional
        If given (D, > 0), every change of structure label between two steps
        is located by bisection to this bracket length
        (:func:`ase_bubbles.transitions.bisect_transition`) and stored.
    classifier_params : ase_bubbles.structures.ClassifierParams, optional
        Thresholds of the structure classifier that labels every step.
    min_step : float, optional
        Adaptive stepping (D, 0 < min_step ≤ step): ``step`` becomes the largest
        step; a step doubles (up to ``step``) while the structure label and the
        contact numbers stay the same, and a step that changes them is undone
        and halved, down to ``min_step``.  Recorded lengths are then uneven.
    **options :
        Optimiser settings (see :func:`relax`).

    Returns
    -------
    SweepResult
    """
    # All checks before any work.
    if atoms.calc is None:
        raise ValueError("atoms has no calculator: attach SoftSpheres or MorseWitten first")
    total = float(bubble_diameters(atoms).sum())
    start = cap_separation(atoms) if start is None else check_number(
        "start (first cap separation in D)", start, low=0.0, low_open=True)
    if start > total + 1e-12:
        raise ValueError(f"start must lie in (0, {total:g}] D (the sum of the diameters), got {start:g}")
    to = check_number("to (final cap separation in D)", to, low=0.0, high=total, low_open=True)
    step = check_number("step (|ΔL| in D)", step, low=0.0, low_open=True)
    fmax = check_number("fmax (force tolerance)", fmax, low=0.0, low_open=True)
    check_choice("optimizer", optimizer, OPTIMIZER_CHOICES)
    optimizer = resolve_optimizer(optimizer, atoms)
    check_choice("on_failure", on_failure, ("flag", "raise"))
    max_steps = check_int("max_steps", max_steps, low=1)
    refine = check_int("refine", refine, low=0)
    if transition_tol is not None:
        transition_tol = check_number("transition_tol (D)", transition_tol, low=0.0, high=step, low_open=True)
    if min_step is not None:
        min_step = check_number("min_step (D)", min_step, low=0.0, high=step, low_open=True)
    if not np.all(np.isfinite(atoms.positions)):
        raise ValueError("atoms.positions must be finite (NaN or infinite coordinates found)")

    lengths = sweep_lengths(start, to, step)
    trap = trap_of(atoms)
    model = model_name(atoms.calc)
    params = {key: value for key, value in atoms.calc.parameters.items()}
    run_params = {"fmax": fmax, "optimizer": optimizer, "max_steps": max_steps, "stability": stability,
                  "refine": refine, "step": step, "start": start, "to": to, "on_failure": on_failure,
                  "transition_tol": transition_tol, "min_step": min_step}
    attrs = {
        "model": model, "n": len(atoms), "k": 0.0 if trap is None else trap.k,
        **{f"param_{key}": value for key, value in params.items()},
        **{f"sweep_{key}": value for key, value in run_params.items()},
        "optimizer_options": dict(options),
        "diameters": bubble_diameters(atoms).tolist(),
        "axis": cell_axis(atoms).tolist(),
        "units_length": LENGTH_UNIT, "units_force": FORCE_UNIT.get(model, "model unit"),
        "units_energy": ENERGY_UNIT.get(model, "model unit"),
        "schema_version": SCHEMA_VERSION, "package_version": __version__,
        **(extra_attrs or {}),
    }
    recorder = SweepRecorder(h5, traj, attrs, checkpoint_seconds)
    info_common = {"model": model, "k": attrs["k"], "parameters": json.dumps(params),
                   "diameters": attrs["diameters"], "axis": attrs["axis"]}

    memo = {}  # the force Jacobian a 'newton' relaxation starts from, and leaves
    # Jacobians of relaxed states, so that a bisection trial starts from its own state's
    by_state = {} if atoms.positions.size <= KEEP_JACOBIANS_MAX else None

    def relax_at(target, name):
        """Move the cap to ``target`` and relax there with optimiser ``name`` (``options`` are the chosen one's)."""
        if by_state is not None and atoms.positions.tobytes() in by_state:
            memo["jacobian"] = by_state[atoms.positions.tobytes()]
        _move_cap(atoms, target)
        settings = options if name == optimizer else {}
        try:
            if stability:
                outcome = stabilise(atoms, fmax, name, max_steps, memo=memo, **settings)
            else:
                outcome = relax(atoms, fmax, name, max_steps, memo, **settings), float("nan")
        except CalculationFailed as exc:
            # e.g. an optimiser step into a geometry the contact model refuses
            return RelaxResult(False, 0, float("inf"), f"calculation failed: {exc}"), float("nan")
        if by_state is not None and memo.get("jacobian") is not None:
            by_state[atoms.positions.tobytes()] = memo["jacobian"]
        return outcome

    def attempt(target, level):
        """Relax at ``target`` from the current state; on failure try the fallback optimiser, then halve."""
        saved_positions, saved_length = atoms.positions.copy(), cap_separation(atoms)
        result, value = relax_at(target, optimizer)
        if not result.converged:
            atoms.positions = saved_positions
            set_cap_separation(atoms, saved_length)
            spent = result.steps
            result, value = relax_at(target, FALLBACK_OPTIMIZER[optimizer])
            result.steps += spent
        if result.converged or level >= refine or saved_length == target:
            return result, value
        atoms.positions = saved_positions
        set_cap_separation(atoms, saved_length)
        middle = 0.5 * (saved_length + target)
        first, _ = attempt(middle, level + 1)
        second, value = attempt(target, level + 1)
        # what is recorded is the state at ``target``: its convergence is the second half's
        return RelaxResult(second.converged, first.steps + second.steps + result.steps,
                           second.fmax, second.reason), value

    def record(length, result, value):
        """Check, label and store the relaxed state at ``length``."""
        if not result.converged:
            message = (f"step at L = {length:.6g} D did not converge ({result.reason}): max force "
                       f"{result.fmax:.3g}, fmax {fmax:.3g}, {result.steps} optimiser steps")
            if on_failure == "raise":
                raise SweepError(message)
            warnings.warn(message, RuntimeWarning, stacklevel=2)
        row, frame = recorded_state(atoms, length, result, value, info_common, classifier_params)
        recorder.append(row, frame)
        if bar is not None:
            bar.set_postfix(L=f"{length:.3f}", contacts=int(row["contacts"].max()))
            bar.update()

    def adaptive_steps():
        """Steps that double while nothing changes and halve (down to ``min_step``) where it does."""
        length, h, rejected = float(lengths[0]), step, 0
        record(length, *attempt(length, 0))
        previous = (recorder.rows["structure"][-1], tuple(recorder.rows["contacts"][-1]))
        direction = np.sign(to - start)
        while (to - length) * direction > 1e-12:
            target = float(to if abs(to - length) <= h * (1 + 1e-9) else length + direction * h)
            saved = atoms.positions.copy()
            result, value = attempt(target, 0)
            signature = (classify_atoms(atoms, classifier_params).label, tuple(atoms.calc.results["contacts"]))
            if signature != previous and h > min_step * (1 + 1e-9):
                atoms.positions = saved
                set_cap_separation(atoms, length)
                h = max(0.5 * h, min_step)
                rejected += result.steps  # charged to the next recorded step
                continue
            result.steps += rejected
            rejected = 0
            record(target, result, value)
            h = min(2.0 * h, step) if signature == previous else h
            length, previous = target, signature

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(lengths) if min_step is None else None, unit="step", desc=f"{model} N={len(atoms)}",
                   disable=None)
    try:
        for length in lengths if min_step is None else []:
            record(float(length), *attempt(float(length), 0))
        if min_step is not None:
            adaptive_steps()
        if transition_tol is not None:
            recorder.extra = transition_arrays(
                locate_transitions(atoms, recorder, transition_tol,
                                   lambda target: attempt(target, 0)[0].converged, classifier_params))
    except BaseException:
        recorder.write(complete=False)
        raise
    finally:
        if bar is not None:
            bar.close()
    recorder.write(complete=True)
    return SweepResult(recorder.arrays(), {**attrs, "complete": True}, recorder.frames)
