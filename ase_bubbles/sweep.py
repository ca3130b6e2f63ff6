"""Quasi-static compression (or expansion) sweeps between the caps.

The protocol of the source paper (§3.1–3.3): start from a straight chain, move
the upper cap by ΔL, relax, record, repeat — each step starting from the
previous relaxed configuration.  Here each relaxation is an ASE optimiser run
(by default :class:`ase_bubbles.optimize.PseudoTransient`, Newton steps that
start from the previous state's force Jacobian, sparse for long columns)
with step sizes set for the project's reduced units, the new
step starts from the old configuration stretched affinely in z (so that the
caps' displacement is shared by the whole chain, not felt only by the end
bubbles), and every relaxed state is tested for stability: if the force
Jacobian has an eigenvalue with negative real part (a saddle such as the
straight chain past its buckling threshold), the configuration is moved along
that mode to where the force along it vanishes and relaxed again
(:func:`ase_bubbles.relaxation.stabilise`; the criterion is relative to the
system's stiffness, :func:`ase_bubbles.relaxation.stability_threshold`).  All
options are one :class:`ase_bubbles.settings.SweepSettings`.

The default path is deterministic, the same for every optimiser and ΔL:

* near a bifurcation (the lowest eigenvalue of the state a step starts from,
  or its extrapolation to the target, below ``branch_tol`` × the stiffness
  scale) the step is relaxed on both sides of the soft mode and the branch kept
  by the rule of :mod:`ase_bubbles.default_path` — at a symmetric pitchfork
  where the symmetric (achiral) state stays stable, that state;
* a step near a bifurcation, or at which an optimiser other than Newton changes
  the structure label or the contact numbers, is relaxed again from the same predictor with Newton
  (:class:`~ase_bubbles.optimize.PseudoTransient`, the continuation of the
  previous state: a Newton corrector on the affine predictor), and Newton's
  state is kept if it converges — so FIRE, BFGS and LBFGS, which can hop into
  another basin near a fold, record the path Newton does (N ≤ 200).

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

from . import __version__
from .bifurcations import bifurcation_arrays, locate_bifurcations
from .calculators import ModelValidityWarning
from .caps import cap_separation, cell_axis, compress_to, set_cap_separation
from .chain import bubble_diameters
# Relaxation at one L lives in :mod:`ase_bubbles.relaxation`; re-exported here, where it used to be.
from .relaxation import (DEFAULT_FMAX, DEFAULT_MAX_STEPS, DEFAULT_OPTIMIZER, FALLBACK_OPTIMIZER,  # noqa: F401
                         OPTIMIZER_CHOICES, OPTIMIZERS, RelaxResult, leave_saddle, max_force, relax,
                         relax_with_fallback, resolve_optimizer, stabilise)
from .relaxation import leave_saddle as _leave_saddle  # noqa: F401  (old private name)
from .default_path import near_bifurcation, relax_both_sides
from .local_structure import local_labels
from .relaxation import stiffness_scale
from .settings import SweepSettings, as_settings  # noqa: F401
from .stability import dense_affordable, lowest_mode, stability_jacobian
from .storage import SCHEMA_VERSION, SweepRecorder
from .system import model_name
from .transitions import classify_atoms, transition_arrays
from .transitions import locate_transitions as find_transitions
from .trap import record_trap, trap_of
from .units import ENERGY_UNIT, FORCE_UNIT, LENGTH_UNIT
from .validation import check_number, check_outputs

#: Up to this many coordinates (N = 30) a sweep keeps the Jacobian of every relaxed state
#: (≤ 65 kB each) for the bisection trials that restart from them; beyond, only the latest.
KEEP_JACOBIANS_MAX = 90


class SweepError(RuntimeError):
    """A sweep step could not be relaxed (with ``on_failure='raise'``) or its state not evaluated.

    ``partial`` (set by :func:`sweep`) is the :class:`SweepResult` of the steps recorded before it.
    """

    partial = None


def system_attributes(atoms):
    """Root attributes describing the system of a run (model, N, k, calculator parameters, units, versions).

    Shared by every file a protocol writes (:func:`sweep`, the scenes' relaxed
    states): ``model``, ``n``, ``k`` (k/k_b or k/γ; 0 without a trap),
    ``param_<name>``, ``diameters`` and ``axis`` (D), ``units_*``,
    ``schema_version``, ``package_version``.
    """
    trap = trap_of(atoms)
    model = model_name(atoms.calc)
    params = dict(atoms.calc.parameters)
    return {
        "model": model, "n": len(atoms), "k": 0.0 if trap is None else trap.k,
        **{f"param_{key}": value for key, value in params.items()},
        "diameters": bubble_diameters(atoms).tolist(),
        "axis": cell_axis(atoms).tolist(),
        "units_length": LENGTH_UNIT, "units_force": FORCE_UNIT.get(model, "model unit"),
        "units_energy": ENERGY_UNIT.get(model, "model unit"),
        "schema_version": SCHEMA_VERSION, "package_version": __version__,
    }


def recorded_state(atoms, length, result, value, info, classifier_params=None):
    """The HDF5 row (:data:`ase_bubbles.storage.DATASETS`) and trajectory frame of a relaxed state.

    The frame (a :class:`DeferredFrame`, built into an ``ase.Atoms`` when first read) is a copy of
    ``atoms`` with its constraints (the trap and gravity
    are read back by ASE, :mod:`ase_bubbles.plugin`) and a single-point
    calculator holding the calculator's own energy and forces, as ASE's
    optimisers write them, so that ``frame.get_forces()`` and
    ``frame.get_potential_energy()`` give the totals again; ``info`` plus the
    step's data are in ``frame.info``.  Raises :class:`SweepError` if the
    calculator cannot evaluate the state.
    """
    try:
        energy = float(atoms.get_potential_energy())  # a bubble calculator computes the forces with it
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
    step_info = {
        "L": float(length), "converged": result.converged, "optimizer_steps": result.steps,
        "fmax": result.fmax, "cap_force": row["cap_force"].tolist(), "contacts": row["contacts"].tolist(),
        "lowest_eigenvalue": value, "structure": structure.label, "notation": structure.notation,
    }
    own = float(res["energy"])  # the calculator's own, as get_*(apply_constraint=False) give them
    return row, DeferredFrame(atoms.copy(), own, res["forces"].copy(), (info, step_info))


class DeferredFrame:
    """A recorded state's trajectory frame, built by :meth:`build` when first read.

    Holds what the frame is made of — a copy of the atoms (constraints included), the
    calculator's own energy (model's energy unit) and forces (its force unit), and the
    ``info`` dicts in the order they are applied — so that a sweep whose frames are
    neither written nor read (a diagram column) does not build 700 single-point
    calculators.  A :class:`~ase_bubbles.storage.SweepRecorder` builds each once.
    """

    __slots__ = ("atoms", "energy", "forces", "infos")

    def __init__(self, atoms, energy, forces, infos):
        self.atoms, self.energy, self.forces, self.infos = atoms, energy, forces, infos

    def build(self):
        """The frame: ``atoms`` with a single-point calculator and the step's data in ``info``."""
        frame = self.atoms
        frame.calc = SinglePointCalculator(frame, energy=self.energy, free_energy=self.energy, forces=self.forces)
        common, step = self.infos
        frame.info.update(common)
        record_trap(frame)
        frame.info.update(step)
        return frame


def locate_transitions(atoms, recorder, tol, relax_at, params=None):
    """:func:`ase_bubbles.transitions.locate_transitions` of the recorded steps; restores the last state."""
    rows = recorder.rows
    return find_transitions(atoms, rows["length"], rows["positions"], rows["structure"], rows["contacts"],
                            relax_at, tol, params)


def alternative_arrays(alternatives, lengths, n):
    """HDF5-ready ``alternative_length`` (A,), ``alternative_positions`` (A, N, 3), ``alternative_energy`` (A,)
    of the states the default path set aside at recorded lengths (D; energy unit); {} if none."""
    recorded = np.asarray(lengths, dtype=float)
    kept = [a for a in alternatives if np.any(np.abs(recorded - a[0]) <= 1e-9)]
    if not kept:
        return {}
    return {"alternative_length": np.array([a[0] for a in kept], dtype=float),
            "alternative_positions": np.array([a[1] for a in kept], dtype=float).reshape(-1, n, 3),
            "alternative_energy": np.array([a[2] for a in kept], dtype=float)}


def sweep_lengths(start, to, step):
    """Cap separations from ``start`` to ``to`` (both included) in steps of ``step`` (D)."""
    count = int(np.floor(abs(to - start) / step + 1e-9))
    lengths = start + np.sign(to - start) * step * np.arange(count + 1)
    if abs(lengths[-1] - to) > 1e-9 * max(1.0, abs(to)):
        lengths = np.append(lengths, to)
    return lengths


@dataclass
class SweepResult:
    """What a sweep recorded, as arrays (see :mod:`ase_bubbles.storage` for the meaning); ``frames``
    the trajectory frames, a sequence of ``ase.Atoms`` (each built when first read:
    :class:`~ase_bubbles.storage.Frames`)."""

    data: dict
    attrs: dict
    frames: list

    def __getattr__(self, name):
        try:
            return self.__dict__["data"][name]
        except KeyError:
            raise AttributeError(name) from None


def sweep(atoms, to, step, start=None, fmax=None, optimizer=None, max_steps=None, stability=None, refine=None,
          on_failure=None, h5=None, traj=None, progress=False, checkpoint_seconds=10.0, extra_attrs=None,
          transition_tol=None, classifier_params=None, min_step=None, stability_tol=None, settings=None,
          bifurcation_tol=None, until=None,
          **options):
    """Compress (``to`` < ``start``) or expand a chain quasi-statically and record every step.

    The protocol options are one :class:`ase_bubbles.settings.SweepSettings`
    (``settings``, default ``SweepSettings()``); each keyword of it given here
    (``fmax``, ``optimizer``, ...) overrides the settings' value.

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
        Force tolerance of each relaxation (force unit; default 1e-6).
    optimizer : {'auto', 'newton', 'fire', 'bfgs', 'lbfgs'}
        ASE optimiser of each relaxation (:data:`OPTIMIZERS`); 'auto' (the
        default) is 'newton' wherever the Jacobian is analytic or small (:func:`resolve_optimizer`).
    max_steps : int
        Optimiser steps per relaxation attempt (default 5000).
    stability : bool
        Test each relaxed state with the force Jacobian's eigenvalues and leave saddles (default True).
    stability_tol : float
        Relative stability tolerance (default 1e-6): a state is a saddle if its
        lowest eigenvalue is below −stability_tol × the largest diagonal element
        of the force Jacobian (:func:`ase_bubbles.relaxation.stability_threshold`).
    refine : int
        Levels of sub-step halving tried when a step does not converge (default 3).
    on_failure : {'flag', 'raise'}
        What to do with a step that still does not converge (see module doc; default 'flag').
    h5, traj : str, optional
        HDF5 and ASE trajectory output paths.
    progress : bool
        Show a tqdm progress bar.
    checkpoint_seconds : float
        Interval of the atomic checkpoints of the output files.
    extra_attrs : dict, optional
        More root attributes for the HDF5 file.
    transition_tol : float, optional
        If given (D, > 0), every change of structure — hidden ones inside a
        step included, wherever the contacts change — is located to this
        bracket length (:func:`ase_bubbles.transitions.locate_transitions`)
        and stored, as a chain from the first step's label to the last's.
    classifier_params : ase_bubbles.structures.ClassifierParams, optional
        Thresholds of the structure classifier that labels every step.
    min_step : float, optional
        Adaptive stepping (D, 0 < min_step ≤ step): ``step`` becomes the largest
        step; a step doubles (up to ``step``) while the structure label and the
        contact numbers stay the same, and a step that changes them is undone
        and halved, down to ``min_step``.  Recorded lengths are then uneven.
    bifurcation_tol : float, optional
        If given (D, > 0), every loss of stability between two steps is located
        to this bracket by root finding on the lowest eigenvalue and classified
        (:func:`ase_bubbles.bifurcations.locate_bifurcations`), and stored
        (``bifurcation_*`` datasets).
    settings : ase_bubbles.settings.SweepSettings, optional
        All of the above protocol options at once.
    until : callable, optional
        ``until(rows)`` is called after each recorded step with the datasets recorded so
        far (dict of lists: ``rows['length'][-1]``, ``rows['positions'][-1]``, ...); the
        sweep ends there, before ``to``, when it returns True (the result's ``attrs['stopped_at']``
        is that length in D; transitions and bifurcations cover the recorded steps).
    **options :
        Optimiser settings (see :func:`relax`), added to ``settings.options``.

    Returns
    -------
    SweepResult
    """
    # All checks before any work.
    settings = as_settings(settings).merged(
        options, fmax=fmax, optimizer=optimizer, max_steps=max_steps, stability=stability, refine=refine,
        on_failure=on_failure, transition_tol=transition_tol, classifier_params=classifier_params,
        min_step=min_step, stability_tol=stability_tol, bifurcation_tol=bifurcation_tol)
    if atoms.calc is None:
        raise ValueError("atoms has no calculator: attach SoftSpheres or MorseWitten first")
    total = float(bubble_diameters(atoms).sum())
    start = cap_separation(atoms) if start is None else check_number(
        "start (first cap separation in D)", start, low=0.0, low_open=True)
    if start > total + 1e-12:
        raise ValueError(f"start must lie in (0, {total:g}] D (the sum of the diameters), got {start:g}")
    to = check_number("to (final cap separation in D)", to, low=0.0, high=total, low_open=True)
    if not np.all(np.isfinite(atoms.positions)):
        raise ValueError("atoms.positions must be finite (NaN or infinite coordinates found)")
    settings = settings.replace(optimizer=resolve_optimizer(settings.optimizer, atoms))
    refine, min_step, classifier_params = settings.refine, settings.min_step, settings.classifier_params

    step = settings.check_step(step, start, to)  # against the settings' lengths and the number of steps
    check_outputs({"h5": h5, "traj": traj}, overwrite=True)  # not one file, and their folders writable
    lengths = sweep_lengths(start, to, step)
    attrs = {**system_attributes(atoms), **settings.attributes(), "sweep_step": step, "sweep_start": start,
             "sweep_to": to, "optimizer_options": dict(settings.options), **(extra_attrs or {})}
    model = attrs["model"]
    recorder = SweepRecorder(h5, traj, attrs, checkpoint_seconds)
    info_common = {"model": model, "k": attrs["k"], "parameters": json.dumps(dict(atoms.calc.parameters)),
                   "diameters": attrs["diameters"], "axis": attrs["axis"]}

    # the Newton continuation that decides steps where another optimiser changes the structure
    continuation = (settings.replace(optimizer="newton", options={})
                    if settings.optimizer != "newton" and dense_affordable(atoms) else None)
    memo = {}  # the force Jacobian a 'newton' relaxation starts from, and leaves
    # Jacobians of relaxed states, so that a bisection trial starts from its own state's
    by_state = {} if atoms.positions.size <= KEEP_JACOBIANS_MAX else None

    def lowest_here():
        """(eigenvalue, mode, stiffness scale) of the current (relaxed) state, from the memo or computed.

        NaN if the stability test fails here (the relaxation that follows reports it).
        """
        key = atoms.positions.tobytes()
        known = memo.get("lowest")
        if known is None or known[0] != key:
            try:
                jacobian = stability_jacobian(atoms)
                value, mode = lowest_mode(atoms, jacobian=jacobian)
            except CalculationFailed:
                return float("nan"), None, 1.0
            known = (key, value, mode, stiffness_scale(atoms, jacobian))
            memo["lowest"] = known
        return known[1:]

    def relax_at(target, trend=None, branch_rule=True):
        """Move the cap to ``target`` and relax there: :func:`ase_bubbles.relaxation.relax_with_fallback`,
        on both sides of the soft mode near a bifurcation (:mod:`ase_bubbles.default_path`).

        ``trend``: the lowest eigenvalue's expected change over the step (force per D), if known;
        ``branch_rule``: False for the transition refinement, which checks its own branch instead
        (:func:`ase_bubbles.transitions.locate_transitions`).
        """
        key = atoms.positions.tobytes()
        if by_state is not None and key in by_state:
            memo["jacobian"], memo["lowest"] = by_state[key]
        branch = None
        if branch_rule and settings.stability and settings.branch_tol > 0 and target != cap_separation(atoms):
            value, mode, scale = lowest_here()
            if near_bifurcation(value, scale, settings.branch_tol, trend):
                branch = mode
        arbiter = continuation is not None and target != cap_separation(atoms)
        before = signature() if arbiter else None
        compress_to(atoms, target)  # affine in z: the predictor of the next step
        predictor, memo_start = atoms.positions.copy(), dict(memo)
        outcome = relax_step(settings, branch)
        if arbiter and (branch is not None or signature() != before):
            # near a bifurcation, or the structure or the contacts changed: the Newton continuation
            # decides (module doc),
            # starting from the Jacobian of the state the step starts from
            kept, memo_kept = (atoms.positions.copy(), outcome), dict(memo)
            atoms.positions = predictor
            memo.clear()
            memo.update(memo_start)
            newton = relax_step(continuation, branch)
            if newton[0].converged:
                newton[0].steps += outcome[0].steps
                outcome = newton
            else:
                atoms.positions = kept[0]
                memo.clear()
                memo.update(memo_kept)
        if by_state is not None and memo.get("jacobian") is not None:
            by_state[atoms.positions.tobytes()] = (memo["jacobian"], memo.get("lowest"))
        return outcome

    def relax_step(with_settings, branch):
        """Relax at the current L with ``with_settings``, on both sides of ``branch`` (a mode) if given.

        Trial states are not recorded, so their model-validity warnings are silenced: ``record``
        warns about the recorded state.
        """
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ModelValidityWarning)
            if branch is not None:
                start = atoms.positions.copy()
                aside = []
                both = relax_both_sides(atoms, branch, lambda: relax_with_fallback(atoms, with_settings, memo),
                                        memo, set_aside=aside)
                if both is not None:
                    alternatives.extend((cap_separation(atoms), x, energy) for x, energy in aside)
                    return both[:2]
                atoms.positions = start
            return relax_with_fallback(atoms, with_settings, memo)

    def signature():
        """Structure label and contact numbers of the current state."""
        return classify_atoms(atoms, classifier_params).label, tuple(atoms.calc.results["contacts"])

    def attempt(target, level, trend=None, branch_rule=True):
        """Relax at ``target`` from the current state (optimiser, then fallback); on failure halve the step."""
        saved_positions, saved_length = atoms.positions.copy(), cap_separation(atoms)
        result, value = relax_at(target, trend, branch_rule)
        if result.converged or level >= refine or saved_length == target:
            return result, value
        atoms.positions = saved_positions
        set_cap_separation(atoms, saved_length)
        middle = 0.5 * (saved_length + target)
        first, _ = attempt(middle, level + 1, branch_rule=branch_rule)
        second, value = attempt(target, level + 1, branch_rule=branch_rule)
        # what is recorded is the state at ``target``: its convergence is the second half's
        return RelaxResult(second.converged, first.steps + second.steps + result.steps,
                           second.fmax, second.reason), value

    def trend_to(target):
        """Linear extrapolation of the recorded lowest eigenvalue from the last two steps to ``target``."""
        rows = recorder.rows
        if len(rows["length"]) < 2:
            return None
        (l0, l1), (v0, v1) = rows["length"][-2:], rows["lowest_eigenvalue"][-2:]
        return (v1 - v0) * abs(target - l1) / abs(l1 - l0) if l1 != l0 else None

    def record(length, result, value):
        """Check, label and store the relaxed state at ``length``."""
        message = (f"step at L = {length:.6g} D did not converge ({result.reason}): max force "
                   f"{result.fmax:.3g}, fmax {settings.fmax:.3g}, {result.steps} optimiser steps")
        if not result.converged and settings.on_failure == "raise":
            raise SweepError(message)
        row, frame = recorded_state(atoms, length, result, value, info_common, classifier_params)
        if not result.converged:  # after recorded_state, which stops the sweep if there is no state at all
            warnings.warn(message, RuntimeWarning, stacklevel=2)
        validity = getattr(atoms.calc, "validity_warning", None)
        message = validity and validity(f"in the recorded state at L = {length:.6g} D")
        if message and not warned:
            warned.append(length)
            warnings.warn(message, ModelValidityWarning, stacklevel=2)
        recorder.append(row, frame)
        if bar is not None:
            bar.set_postfix(L=f"{length:.3f}", contacts=int(row["contacts"].max()))
            bar.update()

    def stops_at(length):
        """Does ``until`` end the sweep after the step just recorded at ``length`` (D)?"""
        if until is None or not until(recorder.rows):
            return False
        attrs["stopped_at"] = float(length)
        return True

    def adaptive_steps():
        """Steps that double while nothing changes and halve (down to ``min_step``) where it does."""
        length, h, rejected = float(lengths[0]), step, 0
        record(length, *attempt(length, 0))
        previous = (recorder.rows["structure"][-1], tuple(recorder.rows["contacts"][-1]))
        direction = np.sign(to - start)
        while (to - length) * direction > 1e-12:
            target = float(to if abs(to - length) <= h * (1 + 1e-9) else length + direction * h)
            saved = atoms.positions.copy()
            result, value = attempt(target, 0, trend_to(target))
            here = signature()
            if here != previous and h > min_step * (1 + 1e-9):
                atoms.positions = saved
                set_cap_separation(atoms, length)
                h = max(0.5 * h, min_step)
                rejected += result.steps  # charged to the next recorded step
                continue
            result.steps += rejected
            rejected = 0
            record(target, result, value)
            if stops_at(target):
                return
            h = min(2.0 * h, step) if here == previous else h
            length, previous = target, here

    warned = []  # the model-validity warning, once per sweep
    alternatives = []  # (L, positions, energy) of the stable states the default path set aside
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(lengths) if min_step is None else None, unit="step", desc=f"{model} N={len(atoms)}",
                   disable=None)
    try:
        for length in lengths if min_step is None else []:
            record(float(length), *attempt(float(length), 0, trend_to(float(length))))
            if stops_at(float(length)):
                break
        if min_step is not None:
            adaptive_steps()
        if settings.transition_tol is not None:
            recorder.extra = transition_arrays(
                locate_transitions(atoms, recorder, settings.transition_tol,
                                   lambda target: attempt(target, 0, branch_rule=False)[0].converged,
                                   classifier_params))
        recorder.extra.update(alternative_arrays(alternatives, recorder.rows["length"], len(atoms)))
        if settings.bifurcation_tol is not None:
            recorder.extra.update(bifurcation_arrays(locate_bifurcations(
                atoms, recorder.rows["length"], recorder.rows["positions"], tol=settings.bifurcation_tol,
                params=classifier_params), len(atoms)))
    except BaseException as exc:
        recorder.write(complete=False)
        if isinstance(exc, SweepError):
            exc.partial = SweepResult(recorder.arrays(), {**attrs, "complete": False}, recorder.frames)
        raise
    finally:
        if bar is not None:
            bar.close()
    recorder.write(complete=True)
    return SweepResult(recorder.arrays(), {**attrs, "complete": True}, recorder.frames)
