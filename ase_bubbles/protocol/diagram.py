"""Stability diagrams over (L/D, k): one compression sweep per trap strength.

The source paper's Figure 3: for each k/γ (or k/k_b) a chain is compressed from
straight, every step is labelled, and the changes of structure are located.
Columns run in parallel on any ``concurrent.futures`` executor (the default
uses a process per core; a ``dask.distributed`` client works too, through its
``get_executor()``).  Each finished column is written to the HDF5 file at once
(atomically: the file is rewritten to a temporary name and renamed), so a run
killed at any moment and started again skips the finished columns and loses
nothing.

HDF5 layout (schema version 3, the conventions of :mod:`ase_bubbles.storage`;
docs/files.md): root attributes ``kind = 'diagram'``, ``model``, ``n``,
``seed``, the sweep settings as in a sweep file (``sweep_start``, ``sweep_to``,
``sweep_step`` and ``sweep_<name>`` for every field of the columns'
:class:`~ase_bubbles.protocol.settings.SweepSettings`: ``sweep_fmax``,
``sweep_optimizer``, ``sweep_stability_tol``, ``sweep_transition_tol``,
``sweep_min_step``, ...), ``param_<name>`` for the calculator parameters,
``ks`` (all requested k, a numeric array), the units, ``schema_version``,
``package_version``, ``complete``; one group ``columns/k=<k>`` per finished
column with attribute ``k`` and the datasets of a sweep, each with its
``units``: ``length``, ``structure``, ``notation``, ``cap_force``,
``contacts``, ``converged``, ``energy``, ``positions`` and the
``transition_*`` and ``bifurcation_*`` datasets; with ``cycle``, the same
datasets of the decompression prefixed ``decompression_`` and
``hysteresis_length``; with ``branches``, a subgroup ``branches/<i>`` per branch
(:func:`ase_bubbles.protocol.branches.branch_groups`) and the main path's ``coexisting``,
``coexisting_count``, ``energy_above_lowest`` (root attributes ``cycle``,
``branches`` when used); one group ``failed/k=<k>`` per column that failed
(e.g. the Morse–Witten model cannot hold the compression at a strong trap),
with attributes ``k`` and ``reason`` and the datasets of the steps it recorded
before the failure.  Each column succeeds or fails on its own; ``complete`` is
True only when every requested column finished, and a resume recomputes the
failed ones.  A resume needs every stored setting to equal the run's (a flag the
file has and the run lacks included) and checks every stored column
(:func:`column_datasets`, rows, shapes, kinds, k): a damaged one is computed
again, with a :class:`DamagedColumnWarning` naming it (docs/files.md, "Resuming
a diagram").  Files of schema 1 (attributes ``schema``, ``fmax``, ...) are
still read.

Rows (``rows=``): for each cap separation L_i a sweep in k at fixed L_i (spin-up,
:func:`~ase_bubbles.protocol.sweep.sweep` with ``vary='k'``) over the range of ``ks``, the chain
first compressed from straight at the smallest k to L_i; stored as ``rows/L=<L>`` (attribute
``length``; the datasets of a sweep in k, :data:`ROW_DATASETS`; failed ones in ``failed_rows``), the
root attributes ``rows`` (all requested L) and ``row_step``.  :func:`shared_labels` compares the
labels of a row and the columns where their grids meet.

Parallel workers exit by themselves within about a second when the process
that started them dies (:func:`ase_bubbles.protocol.workers.exit_with_parent`).  With the default process
pool (the ``spawn`` start method) a *script* that calls :func:`diagram` must
do so under ``if __name__ == "__main__":`` — every worker imports the script
again — otherwise :class:`DiagramError` says so.

Units: lengths in D; k as the ratio k/γ (Morse–Witten) or k/k_b (soft spheres).
"""

import concurrent.futures as cf
import dataclasses
import numbers
import os
import warnings
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass, field

import h5py
import numpy as np

from .. import __version__
from ..calculators import MODELS
from .settings import as_settings
from .branches import branch_groups, branch_tree, check_branches
from .workers import Terminated, as_executor, default_executor, shut_down, sigterm_stops, spawned_ignore_sigint
from ..storage import (SCHEMA_VERSION, OutputError, hdf5_output, output_lock, read_group, same_value,
                       write_group)
from ..units import ENERGY_UNIT, FORCE_UNIT, LENGTH_UNIT
from ..validation import MAX_COLUMNS, check_choice, check_count, check_int, check_number, check_outputs, check_seed

#: Schema-1 root attributes that schema 2 names ``sweep_<name>``, as in a sweep file.
_SCHEMA1_SETTINGS = ("start", "to", "step", "fmax", "optimizer", "transition_tol", "min_step")
#: Datasets of a sweep kept in each column.
COLUMN_DATASETS = ("length", "structure", "notation", "cap_force", "contacts", "converged", "energy",
                   "positions", "transition_length", "transition_bracket", "transition_from", "transition_to",
                   "transition_reproduced", "bifurcation_length", "bifurcation_bracket", "bifurcation_kind",
                   "bifurcation_eigenvalue", "bifurcation_imag", "bifurcation_mode", "bifurcation_from", "bifurcation_to",
                   "bifurcation_symmetry", "local_structure", "local_notation")
#: Prefix of the datasets of a column's decompression (``cycle=True``): ``decompression_length``, ...
DECOMPRESSION = "decompression_"


def hysteresis_lengths(data):
    """Lengths (D) of the compression grid where the decompression's label differs from the compression's.

    ``data`` is a column's datasets with the ``decompression_*`` ones; the two sweeps share
    their grid of lengths (matched to 1e-9 D).  The first length (L = N, the chain just
    touching both caps) is left out: there no contact carries load, and the label
    depends on gaps of order the force tolerance.  Empty without a decompression.
    """
    if DECOMPRESSION + "length" not in data:
        return np.zeros(0)
    data = {**data, "length": data["length"][1:], "structure": data["structure"][1:]}
    back = {round(float(L), 9): label for L, label in zip(data[DECOMPRESSION + "length"],
                                                           data[DECOMPRESSION + "structure"])}
    return np.array([L for L, label in zip(data["length"], data["structure"])
                     if round(float(L), 9) in back and back[round(float(L), 9)] != label], dtype=float)


def parse_range(text, name="k"):
    """``'a:b:c'`` → the values a, a+c, ... up to b inclusive; ``'a,b,c'`` or ``'a'`` → those values
    (``name`` the option named in errors)."""
    try:
        if ":" in text:
            lo, hi, inc = (float(x) for x in text.split(":"))
            if not (np.isfinite([lo, hi, inc]).all() and inc > 0 and hi >= lo):
                raise ValueError
            count = int(np.floor((hi - lo) / inc + 1e-9))
            what, hint = ("columns", "use a larger k step") if name == "k" else ("values", "use a larger step")
            check_count(f"{name} {text!r} (number of {what})", count + 1, MAX_COLUMNS, hint)
            return np.round(lo + inc * np.arange(count + 1), 12)
        values = np.array([float(x) for x in text.split(",")])
    except ValueError as exc:
        if "allowed" in str(exc):
            raise
        raise ValueError(f"{name} must be 'start:stop:step' (step > 0, stop >= start) or a list 'a,b,c', got {text!r}")
    if not np.isfinite(values).all():
        raise ValueError(f"{name} values must be finite, got {text!r}")
    return values


#: Datasets of a sweep in k kept in each row (``diagram(rows=...)``).
ROW_DATASETS = ("k", "length", "structure", "notation", "cap_force", "contacts", "converged", "energy", "positions",
                "transition_k", "transition_k_bracket", "transition_from", "transition_to", "transition_reproduced",
                "bifurcation_k", "bifurcation_k_bracket", "bifurcation_kind", "bifurcation_eigenvalue",
                "bifurcation_imag", "bifurcation_mode", "bifurcation_from", "bifurcation_to", "bifurcation_symmetry",
                "local_structure", "local_notation")


class DiagramError(RuntimeError):
    """The diagram's workers could not run (a worker process died, or a script lacks its main guard)."""


@dataclass
class Column:
    """One sweep of a diagram: its trap ratio ``k``, its datasets and, if it failed, why.

    A failed column (``reason`` not empty) holds the steps recorded before the failure.
    """

    k: float
    data: dict
    reason: str = ""

    @property
    def failed(self):
        return bool(self.reason)


@dataclass
class Row:
    """One sweep in k of a diagram at the cap separation ``length`` (D): its datasets and, if it failed, why."""

    length: float
    data: dict
    reason: str = ""

    @property
    def failed(self):
        return bool(self.reason)


@dataclass
class Diagram:
    """A stability diagram: root attributes, the finished columns and the failed ones, sorted by k; the
    finished rows and the failed ones (``diagram(rows=...)``), sorted by L."""

    attrs: dict
    columns: list
    failed: list = field(default_factory=list)
    rows: list = field(default_factory=list)
    failed_rows: list = field(default_factory=list)

    @property
    def ks(self):
        return np.array([c.k for c in self.columns])


def column_name(k):
    """The HDF5 group of the column at trap ratio ``k`` (k/γ or k/k_b): ``'k=<k>'``, 10 significant digits."""
    return f"k={k:.10g}"


def row_name(length):
    """The HDF5 group of the row at cap separation ``length`` (D): ``'L=<L>'``, 10 significant digits."""
    return f"L={length:.10g}"


def read_diagram(path):
    """Read a diagram HDF5 file into a :class:`Diagram`; ``ValueError`` naming ``path`` if it is no HDF5
    file or holds no diagram."""
    with _open_diagram(path) as (h5, attrs):
        columns = [Column(float(g.attrs["k"]), read_group(g, nested=("branches",))[0])
                   for g in h5.get("columns", {}).values()]
        failed = [Column(float(g.attrs["k"]), read_group(g)[0], str(g.attrs["reason"]))
                  for g in h5.get("failed", {}).values()]
        rows, failed_rows = _stored_rows(h5)
    return Diagram(attrs, sorted(columns, key=lambda c: c.k), sorted(failed, key=lambda c: c.k),
                   sorted(rows.values(), key=lambda r: r.length), sorted(failed_rows.values(), key=lambda r: r.length))


def _stored_rows(h5):
    """The rows of an open diagram file: ``(finished, failed)``, dicts by L (rounded to 1e-12) of :class:`Row`."""
    found = ({}, {})
    for index, kind in enumerate(("rows", "failed_rows")):
        for group in h5.get(kind, {}).values():
            length = float(group.attrs["length"])
            found[index][round(length, 12)] = Row(length, read_group(group)[0], str(group.attrs.get("reason", "")))
    return found


@contextmanager
def _open_diagram(path):
    """The open diagram file ``path`` and its root attributes (schema 1 renamed as in schema 2);
    ``ValueError`` naming ``path`` if it is no HDF5 file or holds no diagram."""
    try:
        h5file = h5py.File(path, "r")
    except OSError as exc:
        if not os.path.isfile(path):
            raise
        raise ValueError(f"{path} is not an HDF5 file (a stability diagram file was expected): {exc}") from None
    with h5file as h5:
        _, attrs = read_group(h5)
        if attrs.get("schema") == "diagram-1":  # schema 1: the settings without the sweep_ prefix
            attrs = {f"sweep_{key}" if key in _SCHEMA1_SETTINGS else key: value
                     for key, value in attrs.items() if key != "schema"}
            attrs.update(kind="diagram", schema_version=1)
        if attrs.get("kind") != "diagram":
            raise ValueError(f"{path} is not a stability diagram file (kind {attrs.get('kind')!r})")
        yield h5, attrs


def write_diagram(path, attrs, columns, failed=(), rows=(), failed_rows=()):
    """Write ``attrs``, the finished ``columns`` and the ``failed`` ones (lists of :class:`Column`), and the
    ``rows`` and ``failed_rows`` (lists of :class:`Row`) to ``path`` atomically
    (:func:`ase_bubbles.storage.hdf5_output`)."""
    with hdf5_output(path) as h5:
        write_group(h5, {}, attrs)
        for name, items in (("columns", columns), ("failed", failed)):
            if name == "columns" or items:
                group = h5.create_group(name)
            for column in items:
                extra = {"reason": column.reason} if column.failed else {}
                # datasets in name order, the order a read gives back: a resumed file is byte-identical
                write_group(group.create_group(column_name(column.k)), dict(sorted(column.data.items())),
                            {"k": column.k, **extra}, model=attrs["model"])
        for name, items in (("rows", rows), ("failed_rows", failed_rows)):
            if items:
                group = h5.create_group(name)
            for row in items:
                extra = {"reason": row.reason} if row.failed else {}
                write_group(group.create_group(row_name(row.length)), dict(sorted(row.data.items())),
                            {"length": row.length, **extra}, model=attrs["model"])


def _computed(settings, k, compute, datasets):
    """``(data, reason)`` of one task of a diagram: ``compute(atoms, sweep_settings)`` (its datasets, a dict)
    on the diagram's system at trap ratio ``k`` and L = ``settings['start']``, model-validity warnings
    silenced; reason ''.  A task that fails (any ``Exception``) gives the ``datasets`` of the steps its
    sweep recorded before the failure (the error's ``partial``) and the reason."""
    from ..calculators import ModelValidityWarning
    from ..system import make_system

    try:
        atoms = make_system(settings["model"], settings["n"], k, length=settings["start"], seed=settings["seed"],
                            **settings["params"])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ModelValidityWarning)
            return compute(atoms, settings["sweep"]), ""
    except Exception as exc:
        partial = getattr(exc, "partial", None)
        data = {} if partial is None else {key: partial.data[key] for key in datasets if key in partial.data}
        return data, f"{type(exc).__name__}: {exc}"


def run_column(settings, k):
    """Compute one column (a top-level function, so that process pools can pickle it).

    ``settings``: ``model``, ``n``, ``start``, ``to``, ``step`` (D), ``seed``,
    ``params`` (calculator parameters) and ``sweep``, the
    :class:`~ase_bubbles.protocol.settings.SweepSettings` of the column (or, instead,
    some of its fields as keys: ``fmax``, ``optimizer``, ...).

    A column whose sweep fails (any ``Exception``, e.g. :class:`ase_bubbles.protocol.sweep.SweepError` where
    the Morse–Witten model cannot hold the compression) is returned as a failed :class:`Column`
    with the reason and the steps recorded before the failure; it does not stop the other columns.
    """
    from .settings import SweepSettings
    from .sweep import sweep

    if "sweep" not in settings:
        names = [f.name for f in dataclasses.fields(SweepSettings)]
        settings = {**settings, "sweep": SweepSettings(**{key: settings[key] for key in names if key in settings})}

    def compute(atoms, sweep_settings):
        result = sweep(atoms, to=settings["to"], step=settings["step"], settings=sweep_settings)
        data = {key: result.data[key] for key in COLUMN_DATASETS if key in result.data}
        if settings.get("cycle"):  # back from the most compressed state (where the sweep left atoms)
            # the way back records its labels on the grid (no transitions or bifurcations located:
            # a sweep from the compressed state does that, docs/structures.md); it runs before
            # the branches, so that it does not depend on whether they are followed
            back = sweep(atoms, to=settings["start"], step=settings["step"],
                         settings=sweep_settings.replace(bifurcation_tol=None, transition_tol=None))
            data.update({DECOMPRESSION + key: back.data[key] for key in COLUMN_DATASETS if key in back.data})
            data["hysteresis_length"] = hysteresis_lengths(data)
        if settings.get("branches"):
            tree = branch_tree(atoms, result, settings["to"], settings["step"], settings["branches"], sweep_settings)
            data.update(branch_groups(tree))
        return data

    return Column(float(k), *_computed(settings, k, compute, COLUMN_DATASETS))


def run_row(settings, length):
    """Compute one row (a top-level function, so that process pools can pickle it): the chain compressed
    from straight at k = ``settings['row_ks'][0]`` (the smallest k of the diagram) from ``start`` to
    ``length`` (D) in steps of ``step`` (D, neither transitions nor bifurcations located), then spun up
    (:func:`~ase_bubbles.protocol.sweep.sweep` with ``vary='k'``) to ``settings['row_ks'][1]`` in steps of
    ``settings['row_step']``, with the columns' sweep settings (their brackets as brackets in k); with
    ``settings['row_spin'] == 'down'`` compressed at the largest k and spun down to the smallest.

    A row whose sweep fails is returned as a failed :class:`Row` with the reason and the steps recorded
    before the failure, as :func:`run_column` does.
    """
    from .sweep import sweep

    low, high = settings["row_ks"]
    if settings.get("row_spin") == "down":
        low, high = high, low

    def compute(atoms, sweep_settings):
        sweep(atoms, to=length, step=settings["step"],
              settings=sweep_settings.replace(transition_tol=None, bifurcation_tol=None, min_step=None))
        result = sweep(atoms, vary="k", to=high, step=settings["row_step"], settings=sweep_settings)
        return {key: result.data[key] for key in ROW_DATASETS if key in result.data}

    return Row(float(length), *_computed(settings, low, compute, ROW_DATASETS))


def run_task(settings, task):
    """One task of a diagram's pool: a column (``task`` its k, :func:`run_column`) or a row (``('row', L)``,
    :func:`run_row`)."""
    if isinstance(task, tuple):
        return run_row(settings, task[1])
    return run_column(settings, task)


def _task_order(task):
    """Columns by k, then rows by L."""
    return (1, task[1]) if isinstance(task, tuple) else (0, task)


def shared_labels(result):
    """The grid points a row and a column of the :class:`Diagram` ``result`` share (L matched to 1e-9 D, k to
    1e-9): a list of ``(L, k, column label, row label)``."""
    shared = []
    for row in result.rows:
        row_labels = {round(float(k), 9): str(label) for k, label in zip(row.data["k"], row.data["structure"])}
        for column in result.columns:
            label = row_labels.get(round(float(column.k), 9))
            hit = np.flatnonzero(np.abs(np.asarray(column.data["length"], dtype=float) - row.length) <= 1e-9)
            if label is not None and hit.size:
                shared.append((row.length, column.k, str(column.data["structure"][hit[0]]), label))
    return shared


def diagram(model, n, ks, to, step, start=None, out=None, executor=None, workers=None, progress=False,
            transition_tol=None, fmax=None, optimizer=None, seed=0, min_step=None, stability_tol=None,
            settings=None, bifurcation_tol=None, cycle=False, branches=None, overwrite=False, rows=None,
            row_step=None, row_spin="up", **params):
    """Compute (or resume) a stability diagram: one compression sweep per value of ``ks``.

    Parameters
    ----------
    model : {'soft', 'mw'}
    n : int
        Number of bubbles.
    ks : sequence of float
        Trap ratios k/γ or k/k_b (≥ 0), one column each (at most
        :data:`ase_bubbles.validation.MAX_COLUMNS`).
    to, step, start :
        Sweep from ``start`` (default N, just touching) to ``to`` in steps of ``step`` (D).
    out : str, optional
        HDF5 file.  If it holds a diagram with the same settings (every stored
        one: a file made with ``cycle`` or ``branches`` needs them given), its
        intact finished columns are kept and skipped, its failed and damaged
        ones computed again (a :class:`DamagedColumnWarning` names each damaged
        one); any other existing file is an error unless ``overwrite``.
    executor : concurrent.futures.Executor or dask.distributed.Client, optional
        Where the columns run (default: a process pool of ``workers`` processes,
        ``os.cpu_count()`` by default; a script using it needs the
        ``if __name__ == "__main__":`` guard, see the module doc).
    progress : bool
        A progress bar over columns.
    transition_tol : float, optional
        Locate transitions to this bracket (D); see :func:`ase_bubbles.protocol.sweep.sweep`.
    bifurcation_tol : float, optional
        Locate the bifurcations to this bracket (D); see :func:`ase_bubbles.protocol.sweep.sweep`.
    cycle : bool
        Decompress each column from its most compressed state back to ``start``
        (hysteresis): ``decompression_*`` datasets and ``hysteresis_length``, the
        lengths where the two labels differ (:func:`hysteresis_lengths`).  The way
        back records its labels on the grid: it locates neither transitions nor
        bifurcations (a :func:`~ase_bubbles.protocol.sweep.sweep` from the compressed state does).
    branches : dict, optional
        Follow every stable branch from the bifurcations of each column
        (:func:`ase_bubbles.protocol.branches.follow_branches`), e.g. ``{'depth': 1, 'width': 8}``;
        needs ``bifurcation_tol``.  Stored as the ``branches`` subgroup of each column,
        with ``coexisting``, ``coexisting_count`` and ``energy_above_lowest``.
    fmax, optimizer, min_step, stability_tol :
        Sweep settings overriding those of ``settings`` (see :func:`ase_bubbles.protocol.sweep.sweep`).
    settings : ase_bubbles.protocol.settings.SweepSettings, optional
        The protocol options of every column (default ``SweepSettings()``).
    seed : int
        Seed of the symmetry-breaking perturbation of the straight start.
    overwrite : bool
        Replace an existing ``out`` that is not this diagram (another diagram,
        a sweep, any file); it is replaced once the first column is done.
    rows : sequence of float, optional
        Cap separations L/D (in (``to``, ``start``]) of rows: at each, a sweep in k at fixed L (spin-up) from
        the smallest to the largest of ``ks`` (:func:`run_row`), stored as ``rows/L=<L>``; they run in
        the same pool as the columns and are resumed likewise (a stored row is kept).
    row_step : float, optional
        |Δk| of the rows (default: the spacing of ``ks`` when it is even, so that rows and columns share
        their grid points, :func:`shared_labels`).
    row_spin : {'up', 'down'}
        'up' (default): each row compressed at the smallest k and spun up; 'down': compressed at the largest
        k and spun down (a straight chain then loses stability at a pitchfork the row locates, where a
        spin-up sees the buckle vanish without one).
    **params :
        Calculator parameters (misspelt names are refused).

    Returns
    -------
    Diagram
        ``columns`` the finished columns, ``failed`` those that failed (with
        their reason); ``attrs['complete']`` is True only if none failed.

    Raises
    ------
    DiagramError
        If the workers could not run (a worker process died); the finished
        columns are saved first.
    KeyboardInterrupt
        After saving every column finished before or during the shutdown wait.
    Terminated
        On SIGTERM, with the default pool: the unfinished columns stopped, the finished ones
        saved; a :class:`SystemExit` with code 143 (:func:`sigterm_stops`).
    """
    workers = None if workers is None else check_int("workers", workers, low=1)
    ks, settings, attrs = _checked(model, n, ks, to, step, start, settings, seed, cycle, branches, params,
                                   fmax=fmax, optimizer=optimizer, transition_tol=transition_tol, min_step=min_step,
                                   stability_tol=stability_tol, bifurcation_tol=bifurcation_tol)
    rows = _checked_rows(rows, row_step, row_spin, ks, settings, attrs)
    if out is not None:
        check_outputs({"out": out}, overwrite=True)  # the folder exists and is writable
    with output_lock(out):  # a second run writing ``out`` refuses at once
        done, failed, replacing, damaged, stored_complete = _resumed(out, attrs, overwrite)
        run = DiagramRun(out, attrs, done, failed, replacing)
        if not replacing and out is not None and os.path.exists(out):
            with _open_diagram(out) as (h5, _):
                run.rows, run.failed_rows = _stored_rows(h5)
        requested = {round(float(k), 12) for k in ks}
        again = sorted(damaged - requested)  # damaged columns of the file that this run does not name
        todo = [float(k) for k in ks if round(float(k), 12) not in run.done] + again
        todo += [("row", L) for L in rows if round(L, 12) not in run.rows]
        run.attrs["ks"] = sorted(requested | set(run.done) | set(run.failed) | damaged)
        if rows:
            run.attrs["rows"] = sorted({round(L, 12) for L in rows} | set(run.rows) | set(run.failed_rows))
        bar = None
        if progress:
            from tqdm.auto import tqdm

            total = len(ks) + len(again) + len(rows)
            bar = tqdm(total=total, initial=total - len(todo), unit="column", desc=f"{model} N={n} diagram",
                       disable=None)
        try:
            if todo or replacing or failed or run.failed_rows or not stored_complete:
                run.compute(settings, todo, executor, workers, bar)
            # else nothing to compute or to write: the file stays as it is (its boundaries included)
        finally:
            if bar is not None:
                bar.close()
        return run.result(ks)


def _checked(model, n, ks, to, step, start, settings, seed, cycle, branches, params, **given):
    """Every argument of :func:`diagram` checked before any work: ``(ks, column settings, root attributes)``."""
    check_choice("model", model, tuple(MODELS))
    n = check_int("n (number of bubbles)", n, low=1)
    ks = np.atleast_1d(np.asarray(ks, dtype=float))
    if ks.size == 0 or not np.isfinite(ks).all() or (ks < 0).any():
        raise ValueError(f"ks must be finite numbers >= 0 (trap ratios), got {ks.tolist()}")
    check_count("ks (number of columns)", ks.size, MAX_COLUMNS, "use a coarser k grid")
    start = float(n) if start is None else check_number("start (D)", start, low=0.0, high=float(n), low_open=True)
    to = check_number("to (D)", to, low=0.0, high=start, low_open=True)
    sweep_settings = as_settings(settings).merged(**given)
    step = sweep_settings.check_step(step, start, to)
    branches = check_branches(branches, sweep_settings)
    if not isinstance(cycle, (bool, np.bool_)):
        raise ValueError(f"cycle must be True or False, got {cycle!r}")
    seed = check_seed("seed", seed)
    MODELS[model](**params)  # parameter errors (misspelt names included) now, not in a worker
    settings = {"model": model, "n": n, "start": start, "to": to, "step": step, "seed": seed,
                "params": dict(params), "sweep": sweep_settings}
    # new options stored only when used, so that files written before them still resume
    extra = {key: value for key, value in (("cycle", bool(cycle)), ("branches", branches)) if value}
    settings.update(extra)
    attrs = {"kind": "diagram", "model": model, "n": n, "seed": seed,
             "sweep_start": start, "sweep_to": to, "sweep_step": step, **sweep_settings.attributes(), **extra,
             **{f"param_{key}": value for key, value in params.items()},
             "units_length": LENGTH_UNIT, "units_force": FORCE_UNIT[model], "units_energy": ENERGY_UNIT[model],
             "schema_version": SCHEMA_VERSION, "package_version": __version__}
    return ks, settings, attrs


def _checked_rows(rows, row_step, row_spin, ks, settings, attrs):
    """The rows' L (D) checked, each in (``to``, ``start``] and > 0, and their k range, step and direction
    (added to the column ``settings`` and to ``attrs``: ``row_step``, ``row_spin``); [] without rows."""
    row_spin = check_choice("row_spin", row_spin, ("up", "down"))
    if rows is None:
        if row_step is not None or row_spin != "up":
            raise ValueError("row_step and row_spin need rows (the cap separations of the sweeps in k)")
        return []
    rows = np.atleast_1d(np.asarray(rows, dtype=float))
    if rows.size == 0 or not np.isfinite(rows).all():
        raise ValueError(f"rows must be finite cap separations L/D, got {rows.tolist()}")
    check_count("rows (number of rows)", rows.size, MAX_COLUMNS, "use fewer rows")
    for length in rows:
        check_number("rows (cap separation of a row in D)", length, low=settings["to"], high=settings["start"])
    low, high = float(ks.min()), float(ks.max())
    if not low > 0 or high == low:
        raise ValueError(f"rows need ks spanning a range of trap ratios > 0 (the rows spin from the smallest k to the "
                         f"largest), got {ks.tolist()}")
    if row_step is None:
        spacing = np.diff(np.sort(ks))
        if np.abs(spacing - spacing[0]).max() > 1e-9 * max(1.0, high):
            raise ValueError("ks are not evenly spaced: give row_step (the |Δk| of the rows)")
        row_step = float(np.round(spacing[0], 12))
    row_step = check_number("row_step (|Δk| of the rows, trap ratio)", row_step, low=0.0, low_open=True)
    try:
        row_step = settings["sweep"].check_step(row_step, low, high)
    except ValueError as exc:  # the brackets are brackets in k in the rows
        raise ValueError(f"row_step {row_step:g} (|Δk| of the rows): {exc}") from None
    settings.update(row_ks=(low, high), row_step=row_step, row_spin=row_spin)
    attrs.update(row_step=row_step, row_spin=row_spin)
    return [float(length) for length in rows]


#: Root attributes that record the run, not its settings: not compared on a resume.
_RUN_RECORD = ("ks", "complete", "failed_ks", "package_version", "schema_version", "rows", "failed_rows")
#: The option of ``ase-bubbles diagram`` that gives each stored setting (named in messages).
_OPTIONS = {"model": "--model", "n": "--n", "seed": "--seed", "sweep_start": "--from", "sweep_to": "--to",
            "sweep_step": "--step", "sweep_fmax": "--fmax", "sweep_optimizer": "--optimizer",
            "sweep_stability_tol": "--stability-tol", "sweep_transition_tol": "--transition-tol",
            "sweep_min_step": "--min-step", "param_law": "--law", "param_forces": "--forces"}


class DamagedColumnWarning(UserWarning):
    """A column of a diagram file being resumed is damaged (a dataset missing, cut short, of the wrong
    kind, or a k that does not match its name): it is computed again."""


def _resumed(out, attrs, overwrite):
    """What an existing ``out`` contributes: ``(done, failed, replacing, damaged, complete)`` — the intact
    finished and failed columns of the same diagram (by k), whether ``out`` is to be replaced (another
    diagram or file, with ``overwrite``), the ks of its damaged columns (each named in a
    :class:`DamagedColumnWarning`), to be computed again, and whether the file says it is complete.  A ValueError for another file, or a diagram made with other settings (every
    stored setting is compared, flags included: a resume never mixes settings), without ``overwrite``."""
    if out is None or not os.path.exists(out):
        return {}, {}, False, set(), False
    try:
        with _open_diagram(out) as (_, old):
            pass
    except (OSError, ValueError, KeyError) as exc:
        if not overwrite:
            raise ValueError(f"{out} exists and is not a diagram file ({exc}); choose another output "
                             "file, or overwrite=True (--overwrite) to replace it") from None
        return {}, {}, True, set(), False
    differ = [key for key in sorted(set(attrs) | set(old))
              if key not in _RUN_RECORD and not same_value(old.get(key), attrs.get(key))]
    if differ and not overwrite:
        implied = {"model": "units_", "branches": "sweep_bifurcation_tol"}  # the units, --bifurcations follow
        differ = [key for key in differ
                  if not any(key.startswith(follows) for cause, follows in implied.items() if cause in differ)]
        made = [_setting_text(key, old.get(key)) for key in differ]
        given = ", ".join(_setting_text(key, attrs.get(key)) for key in differ)
        gives = [text for text in made if not text.startswith("no ")]
        leaves = [text.removeprefix("no ") for text in made if text.startswith("no ")]
        fix = " and ".join(([f"give {', '.join(gives)}"] if gives else [])
                           + ([f"leave out {', '.join(leaves)}"] if leaves else []))
        raise ValueError(f"{out} holds a diagram made with {', '.join(made)} (this run: {given}): {fix} to "
                         "resume it, choose another output file, or --overwrite (overwrite=True) to replace it")
    if differ:
        return {}, {}, True, set(), False
    done, failed, damaged = {}, {}, set()
    requested = {column_name(float(k)): round(float(k), 12)  # the file's ks by column name
                 for k in np.atleast_1d(old.get("ks", [])) if isinstance(k, numbers.Real)}
    with _open_diagram(out) as (h5, _):
        for kind in ("columns", "failed"):
            for name, group in h5.get(kind, {}).items():
                try:
                    k, problems = _column_problems(name, group, attrs if kind == "columns" else None, requested)
                    nested = ("branches",) if kind == "columns" else ()
                    data = None if problems else read_group(group, nested=nested)[0]
                except (OSError, ValueError, KeyError) as exc:  # HDF5 cannot read a part of it
                    k, problems = requested.get(name), [f"it cannot be read: {' '.join(str(exc).split())}"]
                if problems:
                    fate = "computing it again" if k is not None else "left out (no requested k has its name)"
                    what = "column" if kind == "columns" else "failed column"
                    warnings.warn(f"{out}: {what} {name} is damaged ({'; '.join(problems)}); {fate}",
                                  DamagedColumnWarning, stacklevel=3)
                    if k is not None:
                        damaged.add(k)
                elif kind == "columns":
                    done[k] = Column(k, data)
                else:
                    failed[k] = Column(k, data, str(group.attrs["reason"]))
    # failed columns are kept on record until computed again
    return (done, {k: c for k, c in failed.items() if k not in done}, False, damaged - set(done),
            bool(old.get("complete", False)))


def _setting_text(key, value):
    """The stored setting ``key = value`` as the option that gives it (``--step 0.1``, ``no --cycle``)."""
    if key == "cycle":
        return "--cycle" if value else "no --cycle"
    if key == "branches":
        if not isinstance(value, dict):
            return "no --branches"
        return f"--branches --branch-depth {value.get('depth')} --branch-width {value.get('width')}"
    if key == "sweep_bifurcation_tol":
        return "no --bifurcations" if value is None else f"--bifurcations (bifurcation_tol {value:g})"
    text = f"{value:g}" if isinstance(value, (float, np.floating)) else str(value)
    if key not in _OPTIONS:
        return f"{key.removeprefix('sweep_').removeprefix('param_')}={text}"
    return f"no {_OPTIONS[key]}" if value is None else f"{_OPTIONS[key]} {text}"


#: Datasets of a column that hold text labels (HDF5 strings); every other one holds numbers.
TEXT_DATASETS = ("structure", "notation", "local_structure", "local_notation", "transition_from", "transition_to",
                 "bifurcation_kind", "bifurcation_from", "bifurcation_to", "bifurcation_symmetry", "coexisting")
#: The shape of one row of a dataset ("N": the number of bubbles); one not listed has one value per row.
_ROW_SHAPE = {"positions": ("N", 3), "contacts": ("N",), "local_structure": ("N",), "local_notation": ("N",),
              "cap_force": (2,), "transition_bracket": (2,), "bifurcation_bracket": (2,),
              "bifurcation_eigenvalue": (2,), "bifurcation_mode": ("N", 3),
              "bifurcation_upper_positions": ("N", 3), "bifurcation_lower_positions": ("N", 3)}
#: The scalars of a branch (:func:`ase_bubbles.protocol.branches.branch_groups`).
_BRANCH_SCALARS = ("parent", "bifurcation", "side", "depth", "joined_into", "joined_at")


def column_datasets(attrs):
    """The datasets every finished column of a diagram with the root attributes ``attrs`` holds: what
    :func:`run_column` stores with those settings (a dataset of its own, or ``branches``, a group)."""
    sweep = [key for key in COLUMN_DATASETS if not key.startswith(("transition_", "bifurcation_"))]
    names = list(sweep)
    for family, setting in (("transition_", "sweep_transition_tol"), ("bifurcation_", "sweep_bifurcation_tol")):
        if attrs.get(setting) is not None:
            names += [key for key in COLUMN_DATASETS if key.startswith(family)]
    if attrs.get("cycle"):  # the way back locates neither transitions nor bifurcations
        names += [DECOMPRESSION + key for key in sweep] + ["hysteresis_length"]
    if attrs.get("branches"):
        names += ["branches", "coexisting", "coexisting_count", "energy_above_lowest"]
    return names


def _column_problems(name, group, attrs, requested):
    """``(k, problems)`` of the stored column ``group`` named ``name``: k (rounded to 1e-12) the requested
    ratio whose name it has (``requested``: column name → k, from the file's ``ks``; else its own
    attribute ``k`` if that matches the name, else None), and what is wrong with it, a list of phrases
    (empty: intact).

    With ``attrs`` (the diagram's root attributes; None for a failed column, whose datasets stop at the
    failure) its layout is checked too: the datasets of :func:`column_datasets`, text labels stored as text
    and numbers as numbers, every dataset with as many rows as the ``length`` of its sweep (or of its
    transitions, bifurcations or decompression), ``positions`` (S, N, 3) and the other per-bubble shapes, and
    the lengths running from ``sweep_start`` to ``sweep_to`` (the decompression back).
    """
    problems = []
    own = group.attrs.get("k")
    try:
        own = float(own)
    except (TypeError, ValueError):
        problems.append("no k attribute" if own is None else f"its k attribute {own!r} is not a number")
        own = None
    k = requested.get(name, round(own, 12) if own is not None and column_name(own) == name else None)
    if own is not None and column_name(own) != name:
        problems.append(f"its k attribute is {own:.10g}, not the {name[2:]} of its name")
    if attrs is None:
        if "reason" not in group.attrs:
            problems.append("no reason attribute")
        return k, problems
    problems += _layout_problems(group, int(attrs["n"]), column_datasets(attrs))
    for prefix, first, last in (("", attrs["sweep_start"], attrs["sweep_to"]),
                                (DECOMPRESSION, attrs["sweep_to"], attrs["sweep_start"])):
        lengths = group.get(prefix + "length")
        if not (isinstance(lengths, h5py.Dataset) and lengths.ndim == 1 and lengths.dtype.kind == "f"):
            continue
        lengths = lengths[()]
        if lengths.size == 0:
            problems.append(f"{prefix}length holds no step")
        elif not (abs(lengths[0] - first) < 1e-9 and abs(lengths[-1] - last) < 1e-9):
            problems.append(f"{prefix}length runs from {lengths[0]:g} to {lengths[-1]:g} D, "
                            f"not from {first:g} to {last:g} D")
    return k, problems


def _layout_problems(group, n, required, where=""):
    """What is wrong with the datasets of a column's ``group`` (or of one of its branches, ``where`` their
    path): the ``required`` ones missing, text and numbers swapped, rows or row shapes (:data:`_ROW_SHAPE`,
    N = ``n``) that do not match."""
    problems = [f"no {where}{name} dataset" for name in required if name not in group]
    rows = {}  # the dataset giving the rows -> {name: rows} of those that differ
    for name, item in group.items():
        if isinstance(item, h5py.Group):
            if name == "branches" and not where:
                for index, branch in item.items():
                    if isinstance(branch, h5py.Group):
                        problems += _layout_problems(branch, n, ("length",), f"branches/{index}/")
                    else:
                        problems.append(f"branches/{index} is not a group")
            continue
        if name == "branches" and not where:
            problems.append("branches is not a group")
            continue
        base = name.removeprefix(DECOMPRESSION)
        text = h5py.check_string_dtype(item.dtype) is not None
        if base in TEXT_DATASETS and not text:
            problems.append(f"{where}{name} holds {item.dtype} values, not text labels")
        elif base not in TEXT_DATASETS and (text or item.dtype.kind not in "biuf"):
            problems.append(f"{where}{name} holds {'text' if text else item.dtype}, not numbers")
        rows_of = _rows_of(name)
        if rows_of is None:
            continue
        if item.ndim == 0:
            problems.append(f"{where}{name} is a single value, not one per step")
            continue
        row = tuple(n if size == "N" else size for size in _ROW_SHAPE.get(base, ()))
        if item.shape[1:] != row:
            problems.append(f"{where}{name} has shape {item.shape}, not "
                            f"({', '.join(str(size) for size in (item.shape[0], *row))})")
        reference = group.get(rows_of)
        if isinstance(reference, h5py.Dataset) and reference.ndim == 1 and item.shape[0] != len(reference):
            rows.setdefault(rows_of, {})[name] = item.shape[0]
    for rows_of, others in rows.items():
        names = sorted(others)
        listed = ", ".join(names[:4]) + (f" and {len(names) - 4} more" if len(names) > 4 else "")
        counts = "/".join(str(count) for count in sorted(set(others.values())))
        problems.append(f"{where}{rows_of} has {len(group[rows_of])} rows but {listed} "
                        f"{'has' if len(names) == 1 else 'have'} {counts}")
    return problems


def _rows_of(name):
    """The dataset whose length is the number of rows of ``name`` (the ``length`` of its sweep, of its
    transitions or of its bifurcations); None for one without rows (a branch's scalars, the hysteresis lengths)."""
    if name in _BRANCH_SCALARS or name == "hysteresis_length":
        return None
    prefix = DECOMPRESSION if name.startswith(DECOMPRESSION) else ""
    for family in ("transition_", "bifurcation_"):
        if name[len(prefix):].startswith(family):
            return prefix + family + "length"
    return prefix + "length"


class DiagramRun:
    """The state of one :func:`diagram` run: the columns ``done`` and ``failed`` (by k, rounded to 1e-12),
    the root ``attrs``, the output ``out`` and whether it is still to be ``replacing`` an old file (it is
    written only once a column is finished then)."""

    def __init__(self, out, attrs, done, failed, replacing):
        self.out, self.attrs, self.done, self.failed, self.replacing = out, attrs, done, failed, replacing
        self.rows, self.failed_rows = {}, {}  # by L (rounded to 1e-12): diagram(rows=...)
        self.saved = None if replacing else len(done)  # columns in ``out`` at its last write
        self.write_failed = False

    def save(self, complete):
        """Write every column so far (atomically, :func:`write_diagram`).

        A write that fails (a full disk, a file size limit) raises :class:`~ase_bubbles.storage.OutputError`
        saying what ``out`` holds: the columns of the last write, resumable.
        """
        if self.out is None or self.write_failed:
            return
        try:
            write_diagram(self.out, {**self.attrs, "complete": complete, "failed_ks": sorted(self.failed),
                                     **({"failed_rows": sorted(self.failed_rows)} if self.failed_rows else {})},
                          sorted(self.done.values(), key=lambda c: c.k),
                          sorted(self.failed.values(), key=lambda c: c.k),
                          sorted(self.rows.values(), key=lambda r: r.length),
                          sorted(self.failed_rows.values(), key=lambda r: r.length))
        except OutputError as exc:
            self.write_failed = True
            kept = ("the old file kept, nothing of this run in it" if self.saved is None else
                    f"it holds the {self.saved} columns of its last write, complete = False: make room and run "
                    "the same command again to resume")
            raise OutputError(exc.path, f"{exc.cause}; {kept}", exc.errno) from None
        self.saved = len(self.done)

    def take(self, future, k):
        """Store a finished future's column at ``k`` (done or failed) — or its row, ``k`` then ``('row', L)``;
        False if it holds no column."""
        exc = future.exception()
        if isinstance(exc, (KeyboardInterrupt, SystemExit, BrokenProcessPool, cf.CancelledError)):
            return False
        if isinstance(k, tuple):
            row = Row(k[1], {}, f"{type(exc).__name__}: {exc}") if exc is not None else future.result()
            key = round(row.length, 12)
            (self.failed_rows if row.failed else self.rows)[key] = row
            (self.rows if row.failed else self.failed_rows).pop(key, None)
            return True
        column = Column(k, {}, f"{type(exc).__name__}: {exc}") if exc is not None else future.result()
        key = round(column.k, 12)
        (self.failed if column.failed else self.done)[key] = column
        (self.done if column.failed else self.failed).pop(key, None)
        return True

    def compute(self, settings, todo, executor, workers, bar=None):
        """Run the columns ``todo`` (:func:`run_task` with ``settings``: a column's k, or a row's ``('row', L)``)
        and save them as they finish; on
        an interruption, save what finished meanwhile too, then re-raise.

        A process pool is given one column per worker at a time, the next as soon as one finishes: more
        would wait in its call queue, where they count as running and can no longer be cancelled (a
        Ctrl-C would compute them all).  With the default pool, a SIGTERM stops the run at once
        (:func:`sigterm_stops`)."""
        if not self.replacing:
            self.save(complete=False)  # the file exists, with its settings, from the start
        if todo:
            with sigterm_stops(executor is None), \
                    (default_executor(workers) if executor is None else as_executor(executor)) as pool:
                waiting, futures, running = list(todo), {}, set()
                limit = pool._max_workers if isinstance(pool, cf.ProcessPoolExecutor) else len(todo)

                def feed():
                    with spawned_ignore_sigint(executor is None):  # the default pool spawns at submit
                        while waiting and len(running) < limit:
                            try:
                                future = pool.submit(run_task, settings, waiting[0])
                            except BrokenProcessPool as exc:  # a worker died since the last column
                                _raise_for_workers(exc)
                            futures[future] = waiting.pop(0)
                            running.add(future)

                try:
                    feed()
                    while running:
                        finished = sorted(cf.wait(running, return_when=cf.FIRST_COMPLETED)[0],
                                          key=lambda f: _task_order(futures[f]))
                        for future in finished:
                            _raise_for_workers(future.exception())
                        for future in finished:
                            running.discard(future)
                            self.take(future, futures[future])
                            self.replacing = False
                        feed()  # the next columns start before these are saved
                        self.save(complete=False)
                        if bar is not None:
                            bar.update(len(finished))
                except BaseException as exc:
                    # a failed write cannot save what the wait would bring: stop at once, as on SIGTERM
                    stop = shut_down(running, wait=not isinstance(exc, (Terminated, OutputError)))
                    late = [self.take(f, futures[f]) for f in running if f.done() and not f.cancelled()]
                    if any(late) or not self.replacing:
                        self.save(complete=False)
                    if stop is not None:
                        raise stop from exc
                    raise
        self.save(complete=not self.failed and not self.failed_rows)

    def result(self, ks):
        """The :class:`Diagram` of the columns of ``ks`` (and every row)."""
        wanted = {round(float(k), 12) for k in ks}
        return Diagram({**self.attrs, "complete": not self.failed and not self.failed_rows,
                        "failed_ks": sorted(self.failed)},
                       sorted((c for key, c in self.done.items() if key in wanted), key=lambda c: c.k),
                       sorted((c for key, c in self.failed.items() if key in wanted), key=lambda c: c.k),
                       sorted(self.rows.values(), key=lambda r: r.length),
                       sorted(self.failed_rows.values(), key=lambda r: r.length))


def _raise_for_workers(exc):
    """Re-raise an interruption of the workers; a dead worker process as :class:`DiagramError`."""
    if isinstance(exc, (KeyboardInterrupt, SystemExit)):
        raise exc
    if isinstance(exc, BrokenProcessPool):
        raise DiagramError(
            "a diagram worker process died (killed, out of memory, or a script that calls "
            "diagram() without an `if __name__ == \"__main__\":` guard, which every spawned "
            f"worker imports again): {exc}") from exc
