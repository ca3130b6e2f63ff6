"""Quasi-static compression (or expansion) sweeps between the caps.

The protocol of the source paper (§3.1–3.3): start from a straight chain, move
the upper cap by ΔL, relax, record, repeat — each step starting from the
previous relaxed configuration.  Each step is one move of the continuation
(:class:`ase_bubbles.protocol.continuation.Continuation`: the affine predictor, the
relaxation with its fallbacks, the stability test that leaves saddles, the flow
referee, sub-step refinement), on the default path of
:mod:`ase_bubbles.protocol.default_path` — the branch keeps its symmetry until an
instability breaks it, and every choice is recorded (``decision_*``).  The sweep
records every state (:class:`StepRecorder`: an HDF5 row and a trajectory frame), with
fixed steps or adaptive ones (:func:`adaptive_lengths`), and then locates what lies
between them: transitions of the structure label, losses of stability
(:func:`locate_between`).  All options are one
:class:`ase_bubbles.protocol.settings.SweepSettings`.

A step that does not reach ``fmax`` in ``max_steps`` optimiser steps (or whose
calculation fails) is retried with the fallback optimisers, then in 2, 4, ...
sub-steps (``refine`` levels).  If it still fails it is recorded with
``converged = False`` and a warning (``on_failure='flag'``, the default) or the sweep
stops with :class:`SweepError` after writing what it has (``on_failure='raise'``).
It is never recorded as converged.  A step whose final geometry the calculator
cannot evaluate at all (``CalculationFailed``) cannot be recorded: the sweep stops
with :class:`SweepError`, the files holding every step before it.

Units: lengths in D, forces in k_b·D or γD.
"""

import json
import os
import warnings
from dataclasses import dataclass

import numpy as np
from ase.calculators.calculator import CalculationFailed
from ase.calculators.singlepoint import SinglePointCalculator

from .. import __version__
from ..calculators import ModelValidityWarning
from ..caps import cap_separation, cell_axis
from ..aseio import without_empty_text
from ..chain import bubble_diameters
from ..local_structure import local_labels
from ..storage import SCHEMA_VERSION, SweepRecorder, output_lock, same_value
from ..system import model_name
from ..trap import record_trap, trap_of
from ..units import ENERGY_UNIT, FORCE_UNIT, LENGTH_UNIT
from ..validation import check_existing, check_number, check_outputs
from .bifurcations import bifurcation_arrays, locate_bifurcations
from .branches import branch_groups, branch_tree, check_branches
from .continuation import Continuation
from .default_path import decision_arrays
from .parameters import CAP_SEPARATION, TRAP_STIFFNESS, parameter_named, renamed
from .relaxation import resolve_optimizer
from .settings import as_settings, check_options
from .transitions import classify_atoms, locate_transitions, transition_arrays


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
    trap = trap_of(atoms)
    row = {"k": 0.0 if trap is None else float(trap.k),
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
        "k": row["k"],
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
        without_empty_text(frame.info)  # ASE's extxyz cannot write an empty text (ase_bubbles.aseio)
        return frame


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
    tree: list = None  #: with ``branches``: the :class:`~ase_bubbles.protocol.branches.Branch` list
    resumed: bool = False  #: the main path was read from an interrupted run's file (``branches``)

    def __getattr__(self, name):
        try:
            return self.__dict__["data"][name]
        except KeyError:
            raise AttributeError(name) from None


class StepRecorder:
    """Checks, labels and stores each relaxed state of a sweep (:func:`recorded_state`), with the
    default path's decisions of the recorded steps, the model-validity warning once, and the
    progress bar (``bar``, a tqdm bar or None)."""

    def __init__(self, atoms, settings, recorder, info, bar=None, parameter=CAP_SEPARATION):
        self.atoms, self.settings, self.recorder, self.info, self.bar = atoms, settings, recorder, info, bar
        self.parameter = parameter
        self.decisions = []
        self.warned = False

    @property
    def rows(self):
        return self.recorder.rows

    def record(self, at, result, value):
        """Store the relaxed state at ``at`` (the swept parameter's value: L in D, or k): ``result`` its
        RelaxResult, ``value`` its λ_min."""
        name = self.parameter.name
        length = at if name == "L" else cap_separation(self.atoms)
        where = f"L = {length:.6g} D" if name == "L" else f"k = {at:.6g} (L = {length:.6g} D)"
        message = (f"step at {where} did not converge ({result.reason}): max force "
                   f"{result.fmax:.3g}, fmax {self.settings.fmax:.3g}, {result.steps} optimiser steps")
        if not result.converged and self.settings.on_failure == "raise":
            raise SweepError(message)
        row, frame = recorded_state(self.atoms, length, result, value, self.info, self.settings.classifier_params)
        if not result.converged:  # after recorded_state, which stops the sweep if there is no state at all
            warnings.warn(message, RuntimeWarning, stacklevel=3)
        validity = getattr(self.atoms.calc, "validity_warning", None)
        message = validity and validity(f"in the recorded state at {where}")
        if message and not self.warned:
            self.warned = True
            warnings.warn(message, ModelValidityWarning, stacklevel=3)
        self.recorder.append(row, frame)
        self.decisions.extend(result.decisions)
        if self.bar is not None:
            self.bar.set_postfix(**{name: f"{at:.3f}", "contacts": int(row["contacts"].max())})
            self.bar.update()


def stops(until, rows):
    """Does ``until(rows)`` (the sweep's stopping rule, or None) end the sweep after the step just recorded?"""
    return until is not None and bool(until(rows))


def fixed_steps(continuation, steps, lengths, until=None):
    """Relax and record at every value of ``lengths`` (of the continuation's parameter: L in D, or k) in turn;
    returns the value where ``until`` ended the sweep early, or None."""
    for length in map(float, lengths):
        steps.record(length, *continuation.attempt(length))
        if stops(until, steps.rows):
            return length
    return None


def adaptive_steps(continuation, steps, start, to, step, min_step, until=None):
    """Steps that double (up to ``step``) while the structure label and the contact numbers stay the same,
    and are undone and halved (down to ``min_step``) where they change (D, or k for a sweep in k); ``until``
    and the return value as :func:`fixed_steps`."""
    atoms = continuation.atoms
    length, h, rejected = float(start), step, 0
    steps.record(length, *continuation.attempt(length))
    previous = (steps.rows["structure"][-1], tuple(steps.rows["contacts"][-1]))
    direction = np.sign(to - start)
    while (to - length) * direction > 1e-12:
        target = float(to if abs(to - length) <= h * (1 + 1e-9) else length + direction * h)
        saved = atoms.positions.copy()
        result, value = continuation.attempt(target)
        here = continuation.signature()
        if here != previous and h > min_step * (1 + 1e-9):
            atoms.positions = saved
            continuation.parameter.set(atoms, length)
            h = max(0.5 * h, min_step)
            rejected += result.steps  # charged to the next recorded step
            continue
        result.steps += rejected
        rejected = 0
        steps.record(target, result, value)
        if stops(until, steps.rows):
            return target
        h = min(2.0 * h, step) if here == previous else h
        length, previous = target, here
    return None


def show_phase(bar, phase):
    """Say on the sweep's progress bar (a tqdm bar, or None) what it does after its recorded steps
    (``'locating transitions'``, ...): the bar's count is final, the phase replaces its postfix."""
    if bar is not None:
        bar.set_postfix_str(phase, refresh=True)


def locate_between(continuation, steps, settings):
    """The datasets of what lies between the recorded steps: the transitions of the structure label
    (to ``settings.transition_tol``), the losses of stability (to ``settings.bifurcation_tol``), and the
    default path's decisions.  Leaves the chain at the last recorded state."""
    atoms, rows, params = continuation.atoms, steps.rows, settings.classifier_params
    parameter = continuation.parameter
    unit = "D" if parameter is CAP_SEPARATION else "in k"
    extra = {}
    if settings.transition_tol is not None:
        show_phase(steps.bar, f"locating the transitions to {settings.transition_tol:g} {unit}")
        # the bisection's relaxations are refereed by the flow only inside the steps the flow decided: where
        # the corrector and the flow agreed on a step, they agree between its ends
        lengths = np.asarray(rows[parameter.dataset], dtype=float)
        flow_decided = np.array([d.length for d in steps.decisions if d.kind == "decided by the flow"])
        brackets = [(min(lengths[s - 1], lengths[s]), max(lengths[s - 1], lengths[s]))
                    for s in range(1, len(lengths)) if np.any(np.abs(lengths[s] - flow_decided) < 1e-12)]

        def relax_at(target):
            referee = any(lo - 1e-12 <= target <= hi + 1e-12 for lo, hi in brackets)
            # from the affine predictor: the trials between two recorded states decide as the path's own rules
            # do, not by how far a branch tangent carries a state towards its fold
            return continuation.attempt(target, referee=referee, tangent=False)[0].converged
        extra.update(renamed(transition_arrays(locate_transitions(
            atoms, rows[parameter.dataset], rows["positions"], rows["structure"], rows["contacts"], relax_at,
            settings.transition_tol, params, parameter)), parameter))
    extra.update(renamed(decision_arrays(steps.decisions), parameter))
    if settings.bifurcation_tol is not None:
        show_phase(steps.bar, f"locating the bifurcations to {settings.bifurcation_tol:g} {unit}")
        extra.update(renamed(bifurcation_arrays(locate_bifurcations(
            atoms, rows[parameter.dataset], rows["positions"], tol=settings.bifurcation_tol, params=params,
            parameter=parameter), len(atoms)), parameter))
    return extra


def _check_range(atoms, start, to, parameter=CAP_SEPARATION):
    """``(start, to)`` in D, checked: 0 < start ≤ the sum of the diameters (beyond, the bubbles do not touch
    both caps), 0 < to ≤ that sum; finite positions.  For a sweep in k (``parameter``): a trap attached,
    0 < start, to (trap ratios; start by default the trap's k) and the fixed L ≤ the sum of the diameters."""
    if atoms.calc is None:
        raise ValueError("atoms has no calculator: attach SoftSpheres or MorseWitten first")
    total = float(bubble_diameters(atoms).sum())
    if parameter is TRAP_STIFFNESS:
        if trap_of(atoms) is None:
            raise ValueError("a sweep in k (vary='k') needs a RadialConfinement attached to atoms: its k is varied")
        length = cap_separation(atoms)
        if length > total + 1e-12:
            raise ValueError(f"L (atoms.cell[2, 2]) must lie in (0, {total:g}] D (the sum of the diameters) for a "
                             f"sweep in k at fixed L, got {length:g}")
        start = trap_of(atoms).k if start is None else start
        start = parameter.check("start (first trap ratio)", start)
        to = parameter.check("to (last trap ratio)", to)
        _check_atoms(atoms)
        return start, to
    start = cap_separation(atoms) if start is None else check_number(
        "start (first cap separation in D)", start, low=0.0, low_open=True)
    if start > total + 1e-12:
        raise ValueError(f"start must lie in (0, {total:g}] D (the sum of the diameters), got {start:g}")
    to = check_number("to (final cap separation in D)", to, low=0.0, high=total, low_open=True)
    _check_atoms(atoms)
    return start, to


def _check_atoms(atoms):
    """Finite positions and constraints whose indices fit the atoms."""
    if not np.all(np.isfinite(atoms.positions)):
        raise ValueError("atoms.positions must be finite (NaN or infinite coordinates found)")
    for constraint in atoms.constraints:
        if hasattr(constraint, "check_indices"):
            constraint.check_indices(len(atoms))


def sweep(atoms, to, step, start=None, fmax=None, optimizer=None, max_steps=None, stability=None, refine=None,
          on_failure=None, h5=None, traj=None, progress=False, checkpoint_seconds=10.0, extra_attrs=None,
          transition_tol=None, classifier_params=None, min_step=None, stability_tol=None, settings=None,
          bifurcation_tol=None, until=None, symmetry_tol=None, branches=None, plot=None, pictures=(),
          overwrite=False, vary="L", **options):
    """Compress (``to`` < ``start``) or expand a chain quasi-statically and record every step — or, with
    ``vary='k'``, spin the tube up (k rising) or down at fixed L.

    The protocol options are one :class:`ase_bubbles.protocol.settings.SweepSettings`
    (``settings``, default ``SweepSettings()``); each keyword of it given here
    (``fmax``, ``optimizer``, ...) overrides the settings' value.

    With ``vary='k'`` every length below (``to``, ``step``, ``start``, ``transition_tol``,
    ``bifurcation_tol``, ``min_step``) is a trap ratio instead (k/k_b or k/γ, force per D), L stays at
    ``atoms.cell[2, 2]``, and the continuation, its predictor (the positions kept, the branch tangent
    from J dx/dk = ∂F/∂k, ∂F/∂k = −(x − x_a, y − y_a, 0) per bubble), the stability test, the default
    path, the transitions and the bifurcations are those of a sweep in L
    (:mod:`ase_bubbles.protocol.parameters`).  The file then holds ``sweep_parameter = 'k'`` and the
    located events as ``transition_k``, ``transition_k_bracket``, ``bifurcation_k``, ... (docs/files.md).

    Parameters
    ----------
    atoms : ase.Atoms
        The chain with its calculator and (usually; for ``vary='k'`` necessarily) a :class:`RadialConfinement`.
    to : float
        Final cap separation L/D (> 0); with ``vary='k'`` the final trap ratio (> 0).
    step : float
        |ΔL| per recorded step in D (> 0); with ``vary='k'`` |Δk| (> 0).
    start : float, optional
        First cap separation in D (default: the current ``atoms.cell[2, 2]``).
        Must not exceed the sum of the diameters: beyond it the bubbles do not
        touch both caps and the chain is not held in z.  With ``vary='k'`` the first trap
        ratio (default: the attached trap's k).
    vary : {'L', 'k'}
        The control parameter: 'L' (default), the cap separation at fixed k (compression, expansion);
        'k', the trap ratio at fixed L (spin-up for ``to`` > ``start``, spin-down below).  ``branches``
        needs 'L'.
    fmax : float
        Force tolerance of each relaxation (force unit; default 1e-6).
    optimizer : {'auto', 'newton', 'fire', 'bfgs', 'lbfgs'}
        ASE optimiser of each relaxation (:data:`~ase_bubbles.protocol.relaxation.OPTIMIZERS`); 'auto' (the
        default) is 'newton' wherever the Jacobian is analytic or small
        (:func:`~ase_bubbles.protocol.relaxation.resolve_optimizer`).
    max_steps : int
        Optimiser steps per relaxation attempt (default 5000).
    stability : bool
        Test each relaxed state with the force Jacobian's eigenvalues and leave saddles (default True).
    stability_tol : float
        Relative stability tolerance (default 1e-6): a state is a saddle if its
        lowest eigenvalue is below −stability_tol × the largest diagonal element
        of the force Jacobian (:func:`ase_bubbles.protocol.relaxation.stability_threshold`).
    symmetry_tol : float
        Tolerance (D, default 1e-5) of the symmetry each relaxation keeps
        (:mod:`ase_bubbles.protocol.default_path`); 0: symmetry not imposed.
    refine : int
        Levels of sub-step halving tried when a step does not converge (default 3).
    on_failure : {'flag', 'raise'}
        What to do with a step that still does not converge (see module doc; default 'flag').
    h5, traj : str, optional
        HDF5 and ASE trajectory output paths.
    branches : dict, optional
        Follow every branch that leaves the path at a located bifurcation
        (:func:`ase_bubbles.protocol.branches.follow_branches`), ``{'depth': 1, 'width': 8}``
        (the defaults); needs ``bifurcation_tol``.  The tree is stored as the ``branches``
        group (and ``coexisting``, ``coexisting_count``, ``energy_above_lowest``) and returned
        as the result's ``tree``; the file says ``complete`` only once the tree is in it.
    plot : str, optional
        Picture of the finished sweep (:func:`ase_bubbles.plotting.plot_run`: the sweep picture, or with
        ``branches`` the bifurcation diagram of the tree; .png, .pdf, .svg, ...).
    pictures : sequence of (str, callable), optional
        Further pictures ``(path, draw)``, drawn as ``draw(data, attrs, path)``.  Every picture
        is drawn after the trajectory and before the HDF5 file is marked ``complete``.
    overwrite : bool
        Replace output files that exist (default False: refused before any work).  An existing
        file is replaced only by the finished run; until then the checkpoints go to
        ``NAME.partial.h5`` beside it.  Every output is locked while the sweep runs
        (:func:`ase_bubbles.storage.output_lock`): a second run writing one of them refuses.
    progress : bool
        Show a tqdm progress bar.
    checkpoint_seconds : float
        Interval of the atomic checkpoints of the output files.
    extra_attrs : dict, optional
        More root attributes for the HDF5 file.
    transition_tol : float, optional
        If given (D, > 0), every change of structure — hidden ones inside a
        step included, wherever the contacts change — is located to this
        bracket length (:func:`ase_bubbles.protocol.transitions.locate_transitions`)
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
        (:func:`ase_bubbles.protocol.bifurcations.locate_bifurcations`), and stored
        (``bifurcation_*`` datasets).
    settings : ase_bubbles.protocol.settings.SweepSettings, optional
        All of the above protocol options at once.
    until : callable, optional
        ``until(rows)`` is called after each recorded step with the datasets recorded so
        far (dict of lists: ``rows['length'][-1]``, ``rows['positions'][-1]``, ...); the
        sweep ends there, before ``to``, when it returns True (the result's ``attrs['stopped_at']``
        is that length in D; transitions and bifurcations cover the recorded steps).
    **options :
        Optimiser settings (see :func:`~ase_bubbles.protocol.relaxation.relax`), added to ``settings.options``.

    Returns
    -------
    SweepResult
    """
    # All checks before any work.
    parameter = parameter_named(vary)
    settings = as_settings(settings).merged(
        options, fmax=fmax, optimizer=optimizer, max_steps=max_steps, stability=stability, refine=refine,
        on_failure=on_failure, transition_tol=transition_tol, classifier_params=classifier_params,
        min_step=min_step, stability_tol=stability_tol, bifurcation_tol=bifurcation_tol, symmetry_tol=symmetry_tol)
    start, to = _check_range(atoms, start, to, parameter)
    settings = settings.replace(optimizer=resolve_optimizer(settings.optimizer, atoms))
    check_options(settings.optimizer, settings.options)
    if parameter is TRAP_STIFFNESS:
        step = parameter.check("step (|Δk|, trap ratio)", step)
    try:
        step = settings.check_step(step, start, to)  # against the settings' lengths and the number of steps
    except ValueError as exc:
        if parameter is CAP_SEPARATION:
            raise
        raise ValueError(f"{exc} (vary='k': the brackets and min_step are in k, at most step = {step:g})") from None
    checkpoint_seconds = check_number("checkpoint_seconds (s)", checkpoint_seconds, low=0.0, low_open=True)
    if until is not None and not callable(until):
        raise ValueError(f"until must be None or a callable until(rows) -> bool, got {until!r}")
    branches = check_branches(branches, settings)
    if branches is not None and parameter is not CAP_SEPARATION:
        raise ValueError("branches follows the branches of a sweep in L only: use vary='L' with branches")
    named = {"plot": (plot, _draw_sweep), **{f"pictures[{i}]": tuple(p) for i, p in enumerate(pictures)}}
    pictures = [(path, draw) for path, draw in named.values() if path]
    attrs = {**system_attributes(atoms), **settings.attributes(), "sweep_step": step, "sweep_start": start,
             "sweep_to": to, "sweep_parameter": parameter.name, "optimizer_options": dict(settings.options),
             **(extra_attrs or {})}
    if parameter is TRAP_STIFFNESS:
        attrs.update(k=start, sweep_length=cap_separation(atoms))
    if branches is not None:
        attrs.update(branch_depth=branches["depth"], branch_width=branches["width"])
    outputs = {"h5": h5, "traj": traj, **{name: p for name, (p, _) in named.items()}}
    check_outputs(outputs, overwrite=True, images=list(named), hdf5=("h5",))  # clashes, folders, suffixes
    from ..threads import blas_threads

    with output_lock(h5, traj, *(p for p, _ in pictures)), blas_threads():  # BLAS: ase_bubbles.threads
        main = _stored_main_path(h5, traj, attrs) if branches is not None else None
        if not overwrite:  # the folders were checked above: here only files that exist
            check_existing({name: path for name, path in outputs.items()
                            if main is None or name not in ("h5", "traj")})
        return _run(atoms, settings, start, to, step, h5, traj, pictures, checkpoint_seconds, attrs, until,
                    progress, branches, main, parameter)


#: Step (D) of :func:`compress_first`, the compression that prepares a sweep in k at fixed L.
PREPARE_STEP = 0.05


def compress_first(atoms, length, settings=None, step=PREPARE_STEP):
    """Prepare a sweep in k at L = ``length`` (D): the chain, straight and just touching (L = the sum of the
    diameters; its centres stretched there affinely from where they are), compressed at its current k to
    ``length`` in steps of ``step`` (D) — the default path, nothing recorded, neither transitions nor
    bifurcations located.  ``settings``: the relaxation settings (default ``SweepSettings()``).
    Returns the :class:`SweepResult` of the compression."""
    from ..caps import compress_to

    total = float(bubble_diameters(atoms).sum())
    settings = as_settings(settings).replace(transition_tol=None, bifurcation_tol=None, min_step=None)
    if cap_separation(atoms) != total:
        compress_to(atoms, total)
    return sweep(atoms, to=length, step=step, settings=settings)


def _stored_main_path(h5, traj, attrs):
    """The finished main path of an interrupted ``sweep(branches=...)`` in ``h5`` — ``(data, frames,
    stopped_at)`` — if that file holds this very sweep (every setting in ``attrs`` the same) without its
    tree; else None."""
    from ..storage import read_sweep

    if not h5 or not os.path.exists(h5) or (traj and not os.path.exists(traj)):
        return None
    try:
        data, stored = read_sweep(h5)
    except (OSError, ValueError, KeyError):
        return None
    same = all(same_value(stored.get(key), value) for key, value in attrs.items() if key != "package_version")
    if not (same and stored.get("main_path_complete") and not stored.get("complete")):
        return None
    if traj:
        from ase.io import read

        frames = read(traj, ":")
    else:
        from ..aseio import frames_of

        frames = frames_of(data, stored)
    return (data, frames, stored.get("stopped_at")) if len(frames) == len(data["length"]) else None


def _draw_sweep(data, attrs, path):
    from ..plotting import plot_run  # not at import: matplotlib only when a picture is asked for

    plot_run(data, attrs, path)  # a branch tree's bifurcation diagram, or the sweep picture


def _run(atoms, settings, start, to, step, h5, traj, pictures, checkpoint_seconds, attrs, until, progress,
         branches, main=None, parameter=CAP_SEPARATION):
    """The checked sweep of :func:`sweep`: continuation, records, checkpoints, the final write.

    ``main``: the stored main path ``(data, frames, stopped_at)`` of an interrupted run with ``branches``
    (:func:`_stored_main_path`): the tree is built from it, nothing else is computed.
    """
    lengths = sweep_lengths(start, to, step)
    recorder = SweepRecorder(h5, traj, attrs, checkpoint_seconds, pictures)
    if main is not None:
        recorder.load(*main[:2])
    attrs = recorder.attrs
    info = {"model": attrs["model"], "k": attrs["k"], "parameters": json.dumps(dict(atoms.calc.parameters)),
            "diameters": attrs["diameters"], "axis": attrs["axis"]}
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(lengths) if settings.min_step is None else None, unit="step",
                   desc=f"{attrs['model']} N={len(atoms)}", disable=None)
    if parameter is not CAP_SEPARATION:
        parameter.set(atoms, start)  # the first state is relaxed at the first value
    continuation = Continuation(atoms, settings, parameter)
    steps = StepRecorder(atoms, settings, recorder, info, bar, parameter)
    try:
        if main is None and settings.min_step is None:
            stopped = fixed_steps(continuation, steps, lengths, until)
        elif main is None:
            stopped = adaptive_steps(continuation, steps, start, to, step, settings.min_step, until)
        else:
            stopped = main[2]
        if stopped is not None:
            attrs["stopped_at"] = float(stopped)
        if main is None:
            recorder.extra = locate_between(continuation, steps, settings)
        tree = None
        if branches is not None:
            attrs["main_path_complete"] = True
            recorder.write(complete=False)  # the main path on disk before the tree is followed
            show_phase(bar, f"following the branches (depth {branches['depth']}, width {branches['width']})")
            tree = branch_tree(atoms, SweepResult(recorder.arrays(), dict(attrs), recorder.frames), to, step,
                               branches, settings)
            recorder.extra.update(branch_groups(tree))
    except BaseException as exc:
        if not recorder.failed:  # after a failed write, the files stay as the error says
            recorder.write(complete=False)
        if isinstance(exc, SweepError):
            exc.partial = SweepResult(recorder.arrays(), {**attrs, "complete": False}, recorder.frames)
        raise
    finally:
        if bar is not None:
            bar.close()
    recorder.write(complete=True)
    return SweepResult(recorder.arrays(), {**attrs, "complete": True}, recorder.frames, tree, main is not None)
