"""Recording a sweep: an ASE trajectory and an HDF5 file, both written atomically.

HDF5 schema (version 1; S recorded steps, N bubbles; lengths in D, forces and
energies in the model's unit — k_b·D, k_b·D² or γD, γD²):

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
=====================  =========  ==============================================

With transitions located (``transition_tol``): ``transition_length`` (T,), the
bisected L of each change of structure; ``transition_bracket`` (T, 2), the
final bracket (uncompressed side first); ``transition_from``, ``transition_to``
(T,) the labels on either side; ``transition_reproduced`` (T,) bool, False where
the bisection from the upper state never reached the recorded lower label (a
branch choice: the length is then the bracket's lower end).

Root attributes: ``model``, ``n``, ``k`` (trap ratio), every calculator and sweep
parameter, ``axis``, ``units_length``, ``units_force``, ``units_energy``,
``schema_version``, ``package_version``, ``complete`` (False while a sweep runs
or after it was interrupted: the file then holds every step finished so far).

Neither file is ever half written: each checkpoint writes a temporary file in
the same folder and renames it over the old one (``os.replace`` is atomic).
The trajectory frames carry no custom constraint (ASE could not read them back,
ase-notes.md); the trap's parameters and the step's data are in ``atoms.info``
and the stored forces are the total ones.
"""

import json
import os
import tempfile
import time
from contextlib import contextmanager

import h5py
import numpy as np
from ase.io.trajectory import Trajectory

SCHEMA_VERSION = 1

DATASETS = ("length", "positions", "energy", "cap_force", "contacts", "converged", "fmax",
            "optimizer_steps", "lowest_eigenvalue", "max_radial", "structure", "notation")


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


@contextmanager
def atomic_write(path):
    """Yield a temporary path beside ``path``; rename it over ``path`` only on success.

    The temporary's name carries this process's id, so that the next write of ``path`` deletes
    one left behind by a killed writer (:func:`remove_stale_temporaries`).
    """
    folder = os.path.dirname(os.path.abspath(path))
    remove_stale_temporaries(path)
    fd, tmp = tempfile.mkstemp(prefix=_temporary_prefix(path, os.getpid()), suffix=".tmp", dir=folder)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; give it a normal file's mode
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _attr(value):
    """An HDF5-storable version of a parameter value (None and dicts become JSON text)."""
    if value is None or isinstance(value, (dict, list, tuple)):
        return json.dumps(value)
    return value


def write_group(group, data, attrs):
    """Write arrays (strings as HDF5 variable-length text) and attributes into an h5py group."""
    for key, value in attrs.items():
        group.attrs[key] = _attr(value)
    for key, value in data.items():
        value = np.asarray(value)
        if value.dtype.kind in "OUS":
            value = np.array([str(v) for v in value.ravel()], dtype=h5py.string_dtype()).reshape(value.shape)
        group.create_dataset(key, data=value)


def read_group(group):
    """Datasets and attributes of an h5py group as ``(dict of arrays, dict)``; text as ``str``."""
    data = {}
    for key, item in group.items():
        if isinstance(item, h5py.Dataset):
            data[key] = item.asstr()[()] if h5py.check_string_dtype(item.dtype) else item[()]
    attrs = {}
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


def write_hdf5(path, data, attrs):
    """Write the arrays ``data`` and ``attrs`` to ``path`` atomically."""
    with atomic_write(path) as tmp:
        with h5py.File(tmp, "w") as h5:
            write_group(h5, data, attrs)


def read_sweep(path):
    """Read a sweep HDF5 file: ``(datasets, attrs)`` as dicts of arrays and values."""
    with h5py.File(path, "r") as h5:
        return read_group(h5)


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

    An output file that exists when the recorder is made is replaced only by the
    complete record (``write(complete=True)``): until then the checkpoints go to
    :func:`partial_path` beside it (removed at the end), so that an interrupted
    or failed run never replaces a good file, and a run that recorded no step
    writes nothing there.
    """

    def __init__(self, h5_path=None, traj_path=None, attrs=None, checkpoint_seconds=10.0):
        self.h5_path, self.traj_path = h5_path, traj_path
        self.protected = {path for path in (h5_path, traj_path) if path and os.path.exists(path)}
        self.attrs = dict(attrs or {})
        self.checkpoint_seconds = checkpoint_seconds
        self.rows = {key: [] for key in DATASETS}
        self.extra = {}  # further datasets (e.g. transitions), written as they are
        self.frames = []
        self._last = time.monotonic()

    def __len__(self):
        return len(self.frames)

    def append(self, row, frame):
        """Add one step: ``row`` maps every name of :data:`DATASETS` to a value."""
        for key in DATASETS:
            self.rows[key].append(row[key])
        self.frames.append(frame)
        if time.monotonic() - self._last > self.checkpoint_seconds:
            self.write(complete=False)

    def arrays(self):
        """The recorded steps as arrays keyed by dataset name."""
        out = {key: np.asarray(self.rows[key]) for key in DATASETS}
        n = len(self.frames[0]) if self.frames else 0
        if not self.frames:
            out["positions"] = np.zeros((0, n, 3))
            out["cap_force"] = np.zeros((0, 2))
            out["contacts"] = np.zeros((0, n), dtype=int)
        out["contacts"] = out["contacts"].astype(np.int32)
        out["converged"] = out["converged"].astype(bool)
        out["structure"] = out["structure"].astype(object)
        out["notation"] = out["notation"].astype(object)
        return {**out, **self.extra}

    def target(self, path, complete):
        """Where a write of ``path`` goes now: ``path``, its :func:`partial_path`, or None (nothing to write)."""
        if not path or complete or path not in self.protected:
            return path
        return partial_path(path) if self.frames else None

    def write(self, complete):
        """Write both files now (atomically); ``complete`` marks a finished sweep."""
        h5_path, traj_path = self.target(self.h5_path, complete), self.target(self.traj_path, complete)
        if h5_path:
            write_hdf5(h5_path, self.arrays(), {**self.attrs, "complete": bool(complete)})
        if traj_path:
            with atomic_write(traj_path) as tmp:
                with Trajectory(tmp, "w") as traj:
                    for frame in self.frames:
                        traj.write(frame)
        if complete:
            for path in self.protected:
                if os.path.exists(partial_path(path)):
                    os.unlink(partial_path(path))
        self._last = time.monotonic()


def partial_path(path):
    """``run.h5`` → ``run.partial.h5``: where an unfinished run's record goes while ``path`` is kept."""
    root, ext = os.path.splitext(path)
    return f"{root}.partial{ext}"
