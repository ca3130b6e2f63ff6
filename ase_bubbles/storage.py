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
``local_structure``    (S, N)     structure label of each bubble (:mod:`ase_bubbles.local_structure`)
``local_notation``     (S, N)     notation of each bubble's local label ('' if none)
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
            "optimizer_steps", "lowest_eigenvalue", "max_radial", "structure", "notation",
            "local_structure", "local_notation")


@contextmanager
def atomic_write(path):
    """Yield a temporary path beside ``path``; rename it over ``path`` only on success."""
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=folder)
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
    """

    def __init__(self, h5_path=None, traj_path=None, attrs=None, checkpoint_seconds=10.0):
        self.h5_path, self.traj_path = h5_path, traj_path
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
        for key in ("local_structure", "local_notation"):
            out[key] = np.asarray(self.rows[key], dtype=object).reshape(len(self.frames), n)
        return {**out, **self.extra}

    def write(self, complete):
        """Write both files now (atomically); ``complete`` marks a finished sweep."""
        if self.h5_path:
            write_hdf5(self.h5_path, self.arrays(), {**self.attrs, "complete": bool(complete)})
        if self.traj_path:
            with atomic_write(self.traj_path) as tmp:
                with Trajectory(tmp, "w") as traj:
                    for frame in self.frames:
                        traj.write(frame)
        self._last = time.monotonic()
