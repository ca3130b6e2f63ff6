"""Stability diagrams over (L/D, k): one compression sweep per trap strength.

The source paper's Figure 3: for each k/γ (or k/k_b) a chain is compressed from
straight, every step is labelled, and the changes of structure are located.
Columns run in parallel on any ``concurrent.futures`` executor (the default
uses a process per core; a ``dask.distributed`` client works too, through its
``get_executor()``).  Each finished column is written to the HDF5 file at once
(atomically: the file is rewritten to a temporary name and renamed), so a run
killed at any moment and started again skips the finished columns and loses
nothing.

HDF5 layout (schema version 2, the conventions of :mod:`ase_bubbles.storage`;
docs/files.md): root attributes ``kind = 'diagram'``, ``model``, ``n``,
``seed``, the sweep settings as in a sweep file (``sweep_start``, ``sweep_to``,
``sweep_step`` and ``sweep_<name>`` for every field of the columns'
:class:`~ase_bubbles.settings.SweepSettings`: ``sweep_fmax``,
``sweep_optimizer``, ``sweep_stability_tol``, ``sweep_transition_tol``,
``sweep_min_step``, ...), ``param_<name>`` for the calculator parameters,
``ks`` (all requested k, a numeric array), the units, ``schema_version``,
``package_version``, ``complete``; one group ``columns/k=<k>`` per finished
column with attribute ``k`` and the datasets of a sweep, each with its
``units``: ``length``, ``structure``, ``notation``, ``cap_force``,
``contacts``, ``converged``, ``energy``, ``positions`` and the
``transition_*`` datasets.  Files of schema 1 (attributes ``schema``,
``fmax``, ...) are still read.

Units: lengths in D; k as the ratio k/γ (Morse–Witten) or k/k_b (soft spheres).
"""

import concurrent.futures as cf
import dataclasses
import multiprocessing
import os
import warnings
from contextlib import contextmanager
from dataclasses import dataclass

import h5py
import numpy as np

from . import __version__
from .calculators import MODELS
from .settings import as_settings
from .storage import SCHEMA_VERSION, atomic_write, read_group, write_group
from .units import ENERGY_UNIT, FORCE_UNIT, LENGTH_UNIT
from .validation import check_choice, check_int, check_number

#: Schema-1 root attributes that schema 2 names ``sweep_<name>``, as in a sweep file.
_SCHEMA1_SETTINGS = ("start", "to", "step", "fmax", "optimizer", "transition_tol", "min_step")
#: Datasets of a sweep kept in each column.
COLUMN_DATASETS = ("length", "structure", "notation", "cap_force", "contacts", "converged", "energy",
                   "positions", "transition_length", "transition_bracket", "transition_from", "transition_to",
                   "transition_reproduced", "local_structure", "local_notation")


def parse_range(text):
    """``'a:b:c'`` → the values a, a+c, ... up to b inclusive; ``'a,b,c'`` or ``'a'`` → those values."""
    try:
        if ":" in text:
            lo, hi, inc = (float(x) for x in text.split(":"))
            if not (np.isfinite([lo, hi, inc]).all() and inc > 0 and hi >= lo):
                raise ValueError
            count = int(np.floor((hi - lo) / inc + 1e-9))
            return np.round(lo + inc * np.arange(count + 1), 12)
        values = np.array([float(x) for x in text.split(",")])
    except ValueError:
        raise ValueError(f"k must be 'start:stop:step' (step > 0, stop >= start) or a list 'a,b,c', got {text!r}")
    if not np.isfinite(values).all():
        raise ValueError(f"k values must be finite, got {text!r}")
    return values


@dataclass
class Column:
    """One finished sweep of a diagram: its trap ratio ``k`` and its datasets."""

    k: float
    data: dict


@dataclass
class Diagram:
    """A stability diagram: root attributes and the finished columns, sorted by k."""

    attrs: dict
    columns: list

    @property
    def ks(self):
        return np.array([c.k for c in self.columns])


def column_name(k):
    return f"k={k:.10g}"


def read_diagram(path):
    """Read a diagram HDF5 file into a :class:`Diagram`."""
    with h5py.File(path, "r") as h5:
        _, attrs = read_group(h5)
        if attrs.get("schema") == "diagram-1":  # schema 1: the settings without the sweep_ prefix
            attrs = {f"sweep_{key}" if key in _SCHEMA1_SETTINGS else key: value
                     for key, value in attrs.items() if key != "schema"}
            attrs.update(kind="diagram", schema_version=1)
        columns = [Column(float(g.attrs["k"]), read_group(g)[0]) for g in h5.get("columns", {}).values()]
    return Diagram(attrs, sorted(columns, key=lambda c: c.k))


def write_diagram(path, attrs, columns):
    """Write ``attrs`` and the ``columns`` (list of :class:`Column`) to ``path`` atomically."""
    with atomic_write(path) as tmp, h5py.File(tmp, "w") as h5:
        write_group(h5, {}, attrs)
        group = h5.create_group("columns")
        for column in columns:
            write_group(group.create_group(column_name(column.k)), column.data, {"k": column.k},
                        model=attrs["model"])


def run_column(settings, k):
    """Compute one column (a top-level function, so that process pools can pickle it).

    ``settings``: ``model``, ``n``, ``start``, ``to``, ``step`` (D), ``seed``,
    ``params`` (calculator parameters) and ``sweep``, the
    :class:`~ase_bubbles.settings.SweepSettings` of the column (or, instead,
    some of its fields as keys: ``fmax``, ``optimizer``, ...).
    """
    from .calculators import ModelValidityWarning
    from .settings import SweepSettings
    from .sweep import sweep
    from .system import make_system

    if "sweep" not in settings:
        names = [f.name for f in dataclasses.fields(SweepSettings)]
        settings = {**settings, "sweep": SweepSettings(**{key: settings[key] for key in names if key in settings})}

    atoms = make_system(settings["model"], settings["n"], k, length=settings["start"], seed=settings["seed"],
                        **settings["params"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelValidityWarning)
        result = sweep(atoms, to=settings["to"], step=settings["step"], settings=settings["sweep"])
    return Column(float(k), {key: result.data[key] for key in COLUMN_DATASETS if key in result.data})


@contextmanager
def _default_executor(workers):
    """A process pool of fresh interpreters, one BLAS thread each (tiny matrices, 2 cores)."""
    saved = {var: os.environ.get(var) for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    for var, value in saved.items():
        if value is None:
            os.environ[var] = "1"
    try:
        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            yield pool
    finally:
        for var, value in saved.items():
            if value is None:
                os.environ.pop(var, None)


def diagram(model, n, ks, to, step, start=None, out=None, executor=None, workers=None, progress=False,
            transition_tol=None, fmax=None, optimizer=None, seed=0, min_step=None, stability_tol=None,
            settings=None, **params):
    """Compute (or resume) a stability diagram: one compression sweep per value of ``ks``.

    Parameters
    ----------
    model : {'soft', 'mw'}
    n : int
        Number of bubbles.
    ks : sequence of float
        Trap ratios k/γ or k/k_b (≥ 0), one column each.
    to, step, start :
        Sweep from ``start`` (default N, just touching) to ``to`` in steps of ``step`` (D).
    out : str, optional
        HDF5 file.  If it exists with the same settings, its finished columns
        are kept and skipped; with other settings it is an error.
    executor : concurrent.futures.Executor or dask.distributed.Client, optional
        Where the columns run (default: a process pool of ``workers`` processes,
        ``os.cpu_count()`` by default).
    progress : bool
        A progress bar over columns.
    transition_tol : float, optional
        Locate transitions to this bracket (D); see :func:`ase_bubbles.sweep.sweep`.
    fmax, optimizer, min_step, stability_tol :
        Sweep settings overriding those of ``settings`` (see :func:`ase_bubbles.sweep.sweep`).
    settings : ase_bubbles.settings.SweepSettings, optional
        The protocol options of every column (default ``SweepSettings()``).
    seed : int
        Seed of the symmetry-breaking perturbation of the straight start.
    **params :
        Calculator parameters.

    Returns
    -------
    Diagram
    """
    check_choice("model", model, tuple(MODELS))
    n = check_int("n (number of bubbles)", n, low=1)
    ks = np.atleast_1d(np.asarray(ks, dtype=float))
    if ks.size == 0 or not np.isfinite(ks).all() or (ks < 0).any():
        raise ValueError(f"ks must be finite numbers >= 0 (trap ratios), got {ks.tolist()}")
    start = float(n) if start is None else check_number("start (D)", start, low=0.0, high=float(n), low_open=True)
    to = check_number("to (D)", to, low=0.0, high=start, low_open=True)
    sweep_settings = as_settings(settings).merged(fmax=fmax, optimizer=optimizer, transition_tol=transition_tol,
                                                  min_step=min_step, stability_tol=stability_tol)
    step = sweep_settings.check_step(step)
    if workers is not None:
        workers = check_int("workers", workers, low=1)
    MODELS[model](**params)  # parameter errors now, not in a worker
    settings = {"model": model, "n": n, "start": start, "to": to, "step": step, "seed": int(seed),
                "params": dict(params), "sweep": sweep_settings}
    attrs = {"kind": "diagram", "model": model, "n": n, "seed": int(seed),
             "sweep_start": start, "sweep_to": to, "sweep_step": step, **sweep_settings.attributes(),
             **{f"param_{key}": value for key, value in params.items()},
             "units_length": LENGTH_UNIT, "units_force": FORCE_UNIT[model], "units_energy": ENERGY_UNIT[model],
             "schema_version": SCHEMA_VERSION, "package_version": __version__}

    done = {}
    if out is not None and os.path.exists(out):
        old = read_diagram(out)
        differ = [key for key in attrs if key not in ("package_version",)
                  and not _same_value(old.attrs.get(key), attrs[key])]
        if differ:
            raise ValueError(f"{out} holds a diagram with other settings ({', '.join(differ)}): "
                             "choose another output file or delete it")
        done = {round(c.k, 12): c for c in old.columns}
    todo = [k for k in ks if round(float(k), 12) not in done]
    attrs["ks"] = sorted({round(float(k), 12) for k in ks} | set(done))

    def save(complete):
        if out is not None:
            write_diagram(out, {**attrs, "complete": complete}, sorted(done.values(), key=lambda c: c.k))

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(ks), initial=len(ks) - len(todo), unit="column", desc=f"{model} N={n} diagram",
                   disable=None)
    try:
        save(complete=False)  # the file exists, with its settings, from the start
        if todo:
            with (_default_executor(workers) if executor is None else _as_executor(executor)) as pool:
                futures = [pool.submit(run_column, settings, float(k)) for k in todo]
                try:
                    for future in cf.as_completed(futures):
                        column = future.result()
                        done[round(column.k, 12)] = column
                        save(complete=False)
                        if bar is not None:
                            bar.update()
                except BaseException:
                    for future in futures:
                        future.cancel()
                    raise
        save(complete=True)
    finally:
        if bar is not None:
            bar.close()
    wanted = {round(float(k), 12) for k in ks}
    return Diagram({**attrs, "complete": True}, sorted((c for key, c in done.items() if key in wanted),
                                                       key=lambda c: c.k))


def _same_value(a, b):
    """Equality of two attribute values, numeric arrays and lists included."""
    if isinstance(a, (np.ndarray, list, tuple)) or isinstance(b, (np.ndarray, list, tuple)):
        try:
            return np.array_equal(np.asarray(a), np.asarray(b))
        except (TypeError, ValueError):
            return False
    return a == b


@contextmanager
def _as_executor(executor):
    """Yield a concurrent.futures executor: a dask client's own adapter, or the executor itself."""
    yield executor.get_executor() if hasattr(executor, "get_executor") else executor
