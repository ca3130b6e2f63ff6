"""Recording a sweep: an ASE trajectory and an HDF5 file, both written atomically.

HDF5 conventions (schema version 3, shared by sweep and diagram files; the full
layout is in docs/files.md):

- root attribute ``kind`` (``'sweep'`` or ``'diagram'``) and ``schema_version``
  (:data:`SCHEMA_VERSION`);
- calculator parameters as ``param_<name>``, sweep settings as ``sweep_<name>``;
- every dataset carries a ``units`` attribute (:data:`DATASET_UNITS`: ``'D'``,
  the model's force or energy unit, ``'1'`` for counts, flags and labels);
- numeric lists (``axis``) are numeric attribute arrays; only None, dicts and
  mixed lists are JSON text; the arrays over bubbles or columns
  (:data:`ARRAY_ATTRIBUTES`: ``diameters``, ``ks``, ``failed_ks``) are root
  datasets (schema 3), read back as attributes by :func:`read_group`.

Sweep datasets (S recorded steps, N bubbles; lengths in D, forces and energies
in the model's unit — k_b·D, k_b·D² or γD, γD²):

=====================  =========  ==============================================
dataset                shape      meaning
=====================  =========  ==============================================
``length``             (S,)       cap separation L/D
``positions``          (S, N, 3)  relaxed centres (axis at the cell's xy centre)
``energy``             (S,)       total energy, trap included
``cap_force``          (S, 2)     force carried by the caps at z=0, z=L (compressive > 0)
``contacts``           (S, N)     contacts per bubble, caps included (int)
``converged``          (S,)       relaxation reached ``fmax`` (bool)
``fmax``               (S,)       largest residual force on a bubble
``optimizer_steps``    (S,)       optimiser steps spent on the step (retries included)
``lowest_eigenvalue``  (S,)       smallest real part of the force-Jacobian eigenvalues (force/D; NaN if unchecked)
``max_radial``         (S,)       largest distance of a centre from the axis (D)
``structure``          (S,)       structure label (:mod:`ase_bubbles.structures`)
``notation``           (S,)       phyllotactic notation ('' if none)
``local_structure``    (S, N)     structure label of each bubble (:mod:`ase_bubbles.local_structure`)
``local_notation``     (S, N)     notation of each bubble's local label ('' if none)
=====================  =========  ==============================================

With transitions located (``transition_tol``): ``transition_length`` (T,), the
bisected L of each change of structure; ``transition_bracket`` (T, 2), the
final bracket (uncompressed side first); ``transition_from``, ``transition_to``
(T,) the labels on either side; ``transition_reproduced`` (T,) bool, False where
the bisection from the upper state never reached the recorded lower label (a
branch choice: the length is then the bracket's lower end).  Where the default path
made a choice — a saddle left along its unstable mode (:mod:`ase_bubbles.protocol.default_path`):
``decision_length`` (C,) D, ``decision_kind`` (C,) ('symmetry broken', 'side of the
predictor', 'canonical side'), ``decision_detail`` (C,) the symmetry operations lost,
``decision_margin`` (C,) the relative size of the quantity whose sign decided,
``decision_eigenvalue`` (C,) the saddle's lowest eigenvalue (stiffness).

Root attributes: ``kind``, ``model``, ``n``, ``k`` (trap constant), every
calculator and sweep parameter, ``diameters`` (a dataset, see above), ``axis``, ``units_length``,
``units_force``, ``units_energy``, ``schema_version``, ``package_version``,
``complete`` (False while a sweep runs or after it was interrupted: the file
then holds every step finished so far).

Neither file is ever half written: each checkpoint writes a temporary file in
the same folder and renames it over the old one (``os.replace`` is atomic).
The trajectory frames keep their constraints (ASE reads the trap back through
:mod:`ase_bubbles.plugin`; docs/files.md), hold the calculator's own energy and
forces, and carry the trap's parameters and the step's data in ``atoms.info``.
"""

import itertools
import json
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from contextlib import contextmanager

import h5py
import numpy as np

from .units import ENERGY_UNIT, FORCE_UNIT

#: Version of the HDF5 layout of sweep and diagram files.  2: ``kind`` attribute, ``units``
#: on every dataset, numeric ``axis``/``diameters``; diagrams use the sweeps' attribute names.
#: 3: the per-bubble and per-column arrays of :data:`ARRAY_ATTRIBUTES` are datasets (HDF5 limits
#: an attribute to 64 KiB: N ≈ 8 200 bubbles), files in HDF5's 1.8 format (large attributes allowed).
SCHEMA_VERSION = 3

#: Root values that are arrays over the bubbles or the columns (unit): stored as datasets, read back
#: as attributes by :func:`read_group` (files before schema 3 hold them as attributes).
ARRAY_ATTRIBUTES = {"diameters": "D", "ks": "1", "failed_ks": "1"}

#: Units of every dataset name, written as its ``units`` attribute.  ``'force'``,
#: ``'energy'`` and ``'stiffness'`` stand for the model's unit (:func:`dataset_units`).
#: A module that stores a new dataset adds its name here.
DATASET_UNITS = {
    # boundaries of a diagram (ase_bubbles.protocol.boundaries): k is the ratio k/k_b or k/γ
    "boundary_k": "1", "boundary_curve": "1", "boundary_second": "stiffness", "boundary_label": "1",
    "boundary_kind": "1", "boundary_from": "1", "boundary_to": "1", "boundary_symmetry": "1", "boundary_pair": "1",
    "boundary_start": "D, 1", "name": "1", "detail": "1", "end_k": "1", "end_curve": "1",
    "switch_k": "1", "switch_curve": "1",
    # a sweep's trap constant k (force per D) per step, and the values and brackets of what a sweep in k
    # locates (transition_k, transition_k_bracket, bifurcation_k, ...: ase_bubbles.protocol.parameters)
    "k": "stiffness", "k_bracket": "stiffness",
    "length": "D", "positions": "D", "energy": "energy", "cap_force": "force", "contacts": "1",
    "converged": "1", "fmax": "force", "optimizer_steps": "1", "lowest_eigenvalue": "stiffness",
    "max_radial": "D", "structure": "1", "notation": "1", "local_structure": "1", "local_notation": "1",
    "transition_length": "D", "transition_bracket": "D", "transition_from": "1", "transition_to": "1",
    "transition_reproduced": "1",
    # bifurcations (ase_bubbles.protocol.bifurcations) and branches (ase_bubbles.protocol.branches)
    "bifurcation_length": "D", "bifurcation_bracket": "D", "bifurcation_kind": "1",
    "bifurcation_eigenvalue": "stiffness", "bifurcation_imag": "stiffness", "bifurcation_mode": "1",
    "bifurcation_from": "1", "bifurcation_to": "1", "bifurcation_symmetry": "1",
    "bifurcation_upper_positions": "D", "bifurcation_lower_positions": "D",
    # the choices of the default path (ase_bubbles.protocol.default_path)
    "decision_length": "D", "decision_kind": "1", "decision_detail": "1", "decision_margin": "1",
    "decision_eigenvalue": "stiffness",
    "parent": "1", "bifurcation": "1", "side": "1", "depth": "1", "joined_into": "1", "joined_at": "D",
    "coexisting": "1", "coexisting_count": "1", "energy_above_lowest": "energy", "hysteresis_length": "D",
}

DATASETS = ("length", "positions", "energy", "cap_force", "contacts", "converged", "fmax",
            "optimizer_steps", "lowest_eigenvalue", "max_radial", "structure", "notation",
            "local_structure", "local_notation", "k")


def _temporary_prefix(path, pid):
    return f".{os.path.basename(path)}.pid{pid}."


def remove_stale_temporaries(path):
    """Delete the temporary files of ``path`` left by writers that no longer run (a SIGKILL mid-write).

    Each temporary carries its writer's process id (``.<name>.pid<pid>.<random>.tmp``); one whose
    process is gone is removed.  POSIX only (``os.kill(pid, 0)`` probes a process there).
    """
    if os.name != "posix":
        return
    folder = os.path.dirname(os.path.abspath(path))
    head = f".{os.path.basename(path)}.pid"
    try:
        names = os.listdir(folder)
    except OSError:
        return
    for name in names:
        if not (name.startswith(head) and name.endswith(".tmp")):
            continue
        pid = name[len(head):].split(".", 1)[0]
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            try:
                os.unlink(os.path.join(folder, name))
            except OSError:
                pass
        except OSError:
            pass  # alive (another user's process): not ours to remove


class OutputError(OSError):
    """An output file could not be written (a full disk, a file size limit, a folder that went away).

    ``path`` is the user's file (never the hidden temporary), ``cause`` the system's reason
    (``'No space left on device'``, ``'File too large'``, ...).  The file that was at ``path``
    before is left as it was.
    """

    def __init__(self, path, cause, errno=None):
        super().__init__(errno, f"cannot write {path}: {cause}")
        self.path, self.cause = os.fspath(path), cause

    def __str__(self):
        return self.strerror


def _cause(exc):
    """The system's reason of a failed write, in words (``exc.strerror`` where there is one)."""
    return getattr(exc, "strerror", None) or str(exc) or type(exc).__name__


@contextmanager
def atomic_write(path):
    """Yield a temporary path beside ``path``; rename it over ``path`` only on success.

    The temporary is flushed to disk (``os.fsync``) before the rename, so that a crash never
    leaves a renamed but empty file.  Its name carries this process's id, so that the next
    write of ``path`` deletes one left behind by a killed writer (:func:`remove_stale_temporaries`).

    Raises
    ------
    OutputError
        If the temporary cannot be made, written or renamed (an ``OSError`` inside the block
        included): the message names ``path`` and the cause, not the temporary; the temporary
        is removed and the old ``path`` kept.
    """
    folder = os.path.dirname(os.path.abspath(path))
    remove_stale_temporaries(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=_temporary_prefix(path, os.getpid()), suffix=".tmp", dir=folder)
    except OSError as exc:
        raise OutputError(path, _cause(exc), exc.errno) from None
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; give it a normal file's mode
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except OutputError:
        raise
    except OSError as exc:
        raise OutputError(path, _cause(exc), exc.errno) from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


class OutputLockedError(ValueError):
    """Another run is writing the same output file (its advisory lock is held)."""


_HELD = {}  # real path of an output -> [lock file descriptor, depth] held by this process


def lock_path(path):
    """``run.h5`` → ``.run.h5.lock``: the lock file beside an output (there while a run writes it)."""
    return os.path.join(os.path.dirname(os.path.abspath(path)), f".{os.path.basename(path)}.lock")


def _holder(fd):
    """The process named in a lock file (``pid command``), or ``'unknown'``."""
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        text = os.read(fd, 4096).decode(errors="replace").strip()
    except OSError:
        text = ""
    return text or "unknown"


def _acquire(real, path):
    import fcntl

    lock = lock_path(real)
    umask = os.umask(0)
    os.umask(umask)
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666 & ~umask)
        except OSError as exc:
            raise OutputError(path, f"cannot make its lock file {lock} ({_cause(exc)})", exc.errno) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise OutputLockedError(
                f"{path} is being written by another run (process {holder}): wait for it to end or choose "
                "another output file") from None
        try:  # the last holder may have removed the lock file between our open and our lock
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    os.ftruncate(fd, 0)
    command = " ".join(os.path.basename(a) if i == 0 else a for i, a in enumerate(sys.argv))
    os.write(fd, f"{os.getpid()} {command}"[:4000].encode())
    return fd


def _release(path, fd):
    try:
        os.unlink(lock_path(path))  # while still holding the lock: see the inode check in _acquire
    except OSError:
        pass
    os.close(fd)


@contextmanager
def output_lock(*paths):
    """Hold an advisory lock (``fcntl.flock``) on each output in ``paths`` (None skipped) while the block runs.

    A second run that wants to write one of them refuses at once with
    :class:`OutputLockedError`, naming the file and the process that holds it, instead of
    both running and the last rename winning.  The lock is the file :func:`lock_path`
    beside the output, removed at the end; the kernel drops the lock of a killed process,
    so a stale lock file never blocks.  Re-entrant within a process.  On systems without
    ``fcntl`` (Windows) nothing is locked.
    """
    taken = []
    try:
        for shown in paths:
            path = os.path.realpath(shown) if shown else None
            if path is None or path in taken:
                continue
            if path in _HELD:
                _HELD[path][1] += 1
            elif os.name == "posix":
                _HELD[path] = [_acquire(path, os.fspath(shown)), 1]
            else:
                continue
            taken.append(path)
        yield
    finally:
        for path in reversed(taken):
            held = _HELD[path]
            held[1] -= 1
            if held[1] == 0:
                del _HELD[path]
                _release(path, held[0])


_IMAGES = itertools.count()


@contextmanager
def hdf5_output(path):
    """Yield a new, empty ``h5py.File`` that is written to ``path`` atomically on success.

    The file is built in memory (HDF5's ``core`` driver without a backing store) and its
    image written with Python's own I/O (:func:`atomic_write`): a full disk or a file size
    limit then raises one :class:`OutputError` instead of failing inside the HDF5 library
    (which printed a traceback per open object and crashed the interpreter at exit).
    """
    name = f"ase_bubbles-{os.getpid()}-{next(_IMAGES)}.h5"
    with h5py.File(name, "w", driver="core", backing_store=False, libver=("v108", "latest")) as h5:
        yield h5
        h5.flush()
        image = h5.id.get_file_image()
    with atomic_write(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(image)


def dataset_units(name, model):
    """The ``units`` attribute of dataset ``name`` in a file of ``model`` ('soft' or 'mw').

    Lengths in D; forces in k_b·D or γD, energies in k_b·D² or γD², stiffnesses
    (force per D) in k_b or γ; '1' for counts, flags and labels.  A name
    ``<prefix>_<dataset>`` (e.g. ``decompression_length``) is the same quantity
    as ``<dataset>`` and has its unit.
    """
    parts = name.split("_")
    for i in range(len(parts)):
        unit = DATASET_UNITS.get("_".join(parts[i:]))
        if unit is not None:
            break
    else:
        raise ValueError(f"dataset {name!r} has no unit: add it to ase_bubbles.storage.DATASET_UNITS")
    stiffness = {"soft": "k_b", "mw": "gamma"}.get(model, "model unit")
    return {"force": FORCE_UNIT.get(model, "model unit"), "energy": ENERGY_UNIT.get(model, "model unit"),
            "stiffness": stiffness}.get(unit, unit)


def _attr(value):
    """An HDF5-storable version of a parameter value.

    Non-empty lists of numbers become numeric arrays; None, dicts and other
    lists become JSON text.
    """
    if isinstance(value, (list, tuple)) and value:
        array = np.asarray(value)
        if array.dtype.kind in "biuf":
            return array
    if value is None or isinstance(value, (dict, list, tuple)):
        return json.dumps(value)
    return value


def write_group(group, data, attrs, model=None):
    """Write arrays (strings as HDF5 variable-length text) and attributes into an h5py group.

    Every dataset gets a ``units`` attribute (:func:`dataset_units` of ``model``,
    default ``attrs['model']``).  A value that is a dict becomes a subgroup of the
    same kind (e.g. the ``branches`` of a sweep).
    """
    model = attrs.get("model") if model is None else model
    for key, value in attrs.items():
        if key in ARRAY_ATTRIBUTES and not isinstance(value, str) and np.ndim(value) == 1:
            group.create_dataset(key, data=np.asarray(value, dtype=float)).attrs["units"] = ARRAY_ATTRIBUTES[key]
            continue
        group.attrs[key] = _attr(value)
    for key, value in data.items():
        if isinstance(value, dict):
            write_group(group.create_group(key), value, {}, model)
            continue
        value = np.asarray(value)
        if value.dtype.kind in "OUS":
            value = np.array([str(v) for v in value.ravel()], dtype=h5py.string_dtype()).reshape(value.shape)
        group.create_dataset(key, data=value).attrs["units"] = dataset_units(key, model)


def read_group(group, nested=()):
    """Datasets and attributes of an h5py group as ``(dict of arrays, dict)``; text as ``str``.

    Subgroups named in ``nested`` are read too, as dicts of their datasets (recursively).
    """
    data, attrs = {}, {}
    for key, item in group.items():
        if isinstance(item, h5py.Dataset) and key in ARRAY_ATTRIBUTES:
            attrs[key] = item[()]
        elif isinstance(item, h5py.Dataset):
            data[key] = item.asstr()[()] if h5py.check_string_dtype(item.dtype) else item[()]
        elif key in nested:
            data[key] = {name: _read_nested(sub) for name, sub in item.items()}
    for key, value in group.attrs.items():
        if isinstance(value, bytes):
            value = value.decode()
        if isinstance(value, str) and (value[:1] in "[{" or value == "null"):
            try:
                value = json.loads(value)
            except ValueError:
                pass
        attrs[key] = value
    return data, attrs


def same_value(a, b):
    """Equality of two attribute values as written and as read back (numeric arrays and lists included)."""
    if isinstance(a, (np.ndarray, list, tuple)) or isinstance(b, (np.ndarray, list, tuple)):
        try:
            return np.array_equal(np.asarray(a), np.asarray(b))
        except (TypeError, ValueError):
            return False
    return a == b


def _read_nested(item):
    if isinstance(item, h5py.Dataset):
        return item.asstr()[()] if h5py.check_string_dtype(item.dtype) else item[()]
    return {name: _read_nested(sub) for name, sub in item.items()}


def write_hdf5(path, data, attrs):
    """Write the arrays ``data`` and ``attrs`` to ``path`` atomically (:func:`hdf5_output`)."""
    with hdf5_output(path) as h5:
        write_group(h5, data, attrs)


def read_sweep(path):
    """Read a sweep HDF5 file: ``(datasets, attrs)`` as dicts of arrays and values (``branches`` as nested dicts)."""
    with h5py.File(path, "r") as h5:
        return read_group(h5, nested=("branches",))


def file_kind(path):
    """What an output file of ase_bubbles is: ``'sweep'`` or ``'diagram'``.

    Recognises schema 2 files by their ``kind`` attribute and schema 1 files
    by their attributes (sweeps: ``schema_version``; diagrams: ``schema``).

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    ValueError
        For anything else, saying what the file is: empty, not HDF5 (an ASE
        trajectory is named as such), an HDF5 file of another program, or an
        ase_bubbles file with nothing in it to plot (a sweep with no recorded
        step, a diagram with no finished column).
    """
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path}: no such file")
    if os.path.isdir(path):
        raise ValueError(f"{path} is a folder, not a sweep or diagram file")
    size = os.path.getsize(path)
    if size == 0:
        raise ValueError(f"{path} is empty (0 bytes), not a sweep or diagram file")
    if not h5py.is_hdf5(path):
        with open(path, "rb") as f:
            head = f.read(64)
        what = "an ASE trajectory (open it with ase gui)" if head.startswith(b"- of Ulm") else "not an HDF5 file"
        raise ValueError(f"{path} is {what}, not a sweep or diagram file ({size} bytes)")
    try:
        with h5py.File(path, "r") as h5:
            attrs = dict(h5.attrs)
            names = list(h5.keys())
            kind = attrs.get("kind")
            kind = kind.decode() if isinstance(kind, bytes) else kind
            if kind is None and "schema" in attrs:  # schema 1 diagram
                kind = "diagram"
            elif kind is None and "schema_version" in attrs and "length" in h5:  # schema 1 sweep
                kind = "sweep"
            if kind == "sweep":
                rows = h5["length"].shape[0] if "length" in h5 else 0
                if rows == 0:
                    raise ValueError(f"{path} is a sweep with no recorded step (complete = "
                                     f"{bool(attrs.get('complete', False))}): nothing to plot or export")
            elif kind == "diagram":
                if len(h5.get("columns", {})) == 0:
                    raise ValueError(f"{path} is a diagram with no finished column: nothing to plot")
    except OSError as exc:
        raise ValueError(f"{path} is an HDF5 file that cannot be read ({exc})") from None
    if kind not in ("sweep", "diagram"):
        held = ", ".join(names[:8]) + (", ..." if len(names) > 8 else "") if names else "nothing"
        raise ValueError(f"{path} is an HDF5 file but not an ase_bubbles sweep or diagram "
                         f"(no 'kind' attribute; it holds: {held})")
    return kind


class SweepRecorder:
    """Collects the relaxed steps of a sweep and checkpoints them to disk.

    Parameters
    ----------
    h5_path, traj_path : str or None
        Output files (either may be None).
    attrs : dict
        Root attributes of the HDF5 file (model, parameters, units, ...).
    checkpoint_seconds : float
        Rewrite the files at most this often while running (and always at the end).
    pictures : sequence of (str, callable)
        Pictures of the finished sweep, ``draw(data, attrs, path)``: drawn by the final
        write, after the trajectory and before the HDF5 file is marked complete.

    An output file that exists when the recorder is made is replaced only by the
    complete record (``write(complete=True)``): until then the checkpoints go to
    :func:`partial_path` beside it (removed at the end), so that an interrupted
    or failed run never replaces a good file, and a run that recorded no step
    writes nothing there.
    """

    def __init__(self, h5_path=None, traj_path=None, attrs=None, checkpoint_seconds=10.0, pictures=()):
        self.h5_path, self.traj_path = h5_path, traj_path
        self.pictures = [(path, draw) for path, draw in pictures if path]
        self.protected = {path for path in (h5_path, traj_path) if path and os.path.exists(path)}
        self.existing = {path for path, _ in self.pictures if os.path.exists(path)} | self.protected
        self.attrs = {"kind": "sweep", **(attrs or {})}
        self.checkpoint_seconds = checkpoint_seconds
        self.rows = {key: [] for key in DATASETS}
        self.extra = {}  # further datasets (e.g. transitions), written as they are
        self.frames = Frames()
        self.saved = {}  # path -> (steps, complete) of its last successful write
        self.failed = False  # a write failed: nothing more is tried
        self._last = time.monotonic()

    def __len__(self):
        return len(self.frames)

    def load(self, data, frames):
        """Take the steps of a stored record — ``data`` as read (:func:`read_sweep`), its trajectory
        ``frames`` (or none) — to complete it: its files are then this run's to replace."""
        for key in DATASETS:
            self.rows[key] = list(data[key])
        self.extra = {key: value for key, value in data.items() if key not in DATASETS}
        for s in range(len(data["length"])):
            self.frames.append(frames[s] if frames else None)
        self.protected -= {self.h5_path, self.traj_path}
        self.existing -= {self.h5_path, self.traj_path}

    def append(self, row, frame):
        """Add one step: ``row`` maps every name of :data:`DATASETS` to a value; ``frame`` is an
        ``ase.Atoms`` or a deferred one (an object whose ``build()`` returns it, built when first read)."""
        for key in DATASETS:
            self.rows[key].append(row[key])
        self.frames.append(frame)
        if time.monotonic() - self._last > self.checkpoint_seconds:
            self.write(complete=False)

    def arrays(self):
        """The recorded steps as arrays keyed by dataset name."""
        out = {key: np.asarray(self.rows[key]) for key in DATASETS}
        n = len(self.rows["positions"][0]) if self.frames else 0
        if not self.frames:
            out["positions"] = np.zeros((0, n, 3))
            out["cap_force"] = np.zeros((0, 2))
            out["contacts"] = np.zeros((0, n), dtype=int)
        out["contacts"] = out["contacts"].astype(np.int32)
        out["converged"] = out["converged"].astype(bool)
        out["structure"] = out["structure"].astype(object)
        out["notation"] = out["notation"].astype(object)
        for key in ("local_structure", "local_notation"):
            out[key] = np.asarray(self.rows[key], dtype=object).reshape(len(self.frames), n)
        return {**out, **self.extra}

    def target(self, path, complete):
        """Where a write of ``path`` goes now: ``path``, its :func:`partial_path`, or None (nothing to write)."""
        if not path or complete or path not in self.protected:
            return path
        return partial_path(path) if self.frames else None

    def write(self, complete):
        """Write both files now (atomically); ``complete`` marks a finished sweep.

        The trajectory (and, when complete, the pictures) are written first: an HDF5 file
        never says ``complete`` while a companion is missing.  A write that fails raises :class:`OutputError` saying what
        the files on disk hold (:meth:`on_disk`).
        """
        h5_path, traj_path = self.target(self.h5_path, complete), self.target(self.traj_path, complete)
        attrs = {**self.attrs, "complete": bool(complete)}
        arrays = self.arrays() if h5_path or (complete and self.pictures) else None
        writes = [(traj_path, self._write_trajectory)]
        if complete:
            writes += [(path, lambda p, draw=draw: draw(arrays, attrs, p)) for path, draw in self.pictures]
        writes.append((h5_path, lambda p: write_hdf5(p, arrays, attrs)))
        for path, write in writes:
            if not path:
                continue
            try:
                write(path)
            except OutputError as exc:
                self.failed = True
                raise OutputError(exc.path, f"{exc.cause}; the run stopped after {len(self)} steps "
                                            f"({self.on_disk()})", exc.errno) from None
            self.saved[path] = (len(self), bool(complete))
        if complete:
            for path in self.protected:
                if os.path.exists(partial_path(path)):
                    os.unlink(partial_path(path))
        self._last = time.monotonic()

    def _write_trajectory(self, path):
        from ase.io.trajectory import Trajectory  # not at import: ASE imports this package from ase.io

        with atomic_write(path) as tmp:
            with Trajectory(tmp, "w") as traj:
                for frame in self.frames:
                    traj.write(frame)

    def on_disk(self):
        """What the output files hold now, in words: the last checkpoint of each, or the old file kept."""
        parts = []
        for path in (self.h5_path, self.traj_path, *(p for p, _ in self.pictures)):
            if not path:
                continue
            written = [(p, self.saved[p]) for p in (path, partial_path(path)) if p in self.saved]
            if written and path not in (self.h5_path, self.traj_path):
                parts.append(f"{path} drawn")
            elif written:
                where, (steps, complete) = written[-1]
                parts.append(f"{where} holds {steps} steps" + ("" if complete else ", complete = False"))
            if path in self.existing and not any(where == path for where, _ in written):
                parts.append(f"the old {path} kept")
            elif not written:
                parts.append(f"{path} not written")
        return "; ".join(parts)


class Frames(Sequence):
    """The trajectory frames of a sweep: a read-only sequence of ``ase.Atoms``.

    A frame appended as a deferred one (``build()`` returns the Atoms) is built the first time
    it is read, and kept; reading a slice gives a list.
    """

    def __init__(self):
        self._items = []

    def append(self, frame):
        self._items.append(frame)

    def __len__(self):
        return len(self._items)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self._items)))]
        item = self._items[index]
        if hasattr(item, "build"):  # a deferred frame (ase.Atoms has no build)
            item = item.build()
            self._items[index] = item
        return item

    def __repr__(self):
        return f"Frames({len(self._items)} frames)"


def partial_path(path):
    """``run.h5`` → ``run.partial.h5``: where an unfinished run's record goes while ``path`` is kept."""
    root, ext = os.path.splitext(path)
    return f"{root}.partial{ext}"
