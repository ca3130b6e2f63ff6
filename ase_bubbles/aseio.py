"""Sweep files as ASE frames: the ``ase-bubbles`` read format and the extxyz export.

A sweep HDF5 file (docs/files.md) holds one relaxed state per recorded step.
:func:`sweep_frames` turns it into ASE frames — bubbles ``X`` with
``arrays['diameters']``, the cell ``diag(2 x_0, 2 y_0, L)`` around the stored
axis, the trap as a :class:`~ase_bubbles.trap.RadialConfinement`, a
single-point calculator holding the calculator's energy (the trap's is added back by the
constraint, as for frames ASE writes), and the step's data in
``info`` (``L``, ``structure``, ``notation``, ``cap_force``, ``converged``, ...).
ASE reads the file through the package's ``ase.ioformats`` entry point
(``ase.io.read('run.h5', ':')``, ``ase gui run.h5``; format name
``ase-bubbles``), and :func:`write_extxyz` writes the frames for OVITO and other
extended-XYZ readers with a per-particle ``radius``.

Units: lengths in D, forces in the model's unit (k_b·D or γD), energies in
k_b·D² or γD².
"""

import json
import os
import sys

import numpy as np
from ase import Atoms
from ase.calculators.singlepoint import SinglePointCalculator

from .storage import atomic_write, file_kind, output_lock, read_sweep
from .trap import RadialConfinement, record_trap
from .validation import check_outputs

#: Per-frame ``info`` keys taken from the sweep's datasets (the extxyz comment line).
FRAME_KEYS = ("structure", "notation", "converged", "fmax", "optimizer_steps",
              "lowest_eigenvalue", "max_radial")


def _plain(value):
    """A Python value of an HDF5 attribute (numpy scalars and arrays as int, float, bool, list)."""
    return value.tolist() if isinstance(value, (np.generic, np.ndarray)) else value


def _parameters(attrs):
    """Calculator parameters from the ``param_<name>`` attributes of a sweep file."""
    return {key[len("param_"):]: _plain(value) for key, value in attrs.items() if key.startswith("param_")}


def sweep_frames(path):
    """The recorded states of the sweep HDF5 file ``path`` as a list of :class:`ase.Atoms`.

    Raises ``ValueError`` naming the file and what it is if it is not a sweep
    file (:func:`ase_bubbles.storage.file_kind`: empty, a text file, an ASE
    trajectory, another program's HDF5 file, a diagram file, which holds one
    sweep per trap ratio), ``FileNotFoundError`` if it does not exist.
    """
    if file_kind(os.fspath(path)) != "sweep":
        raise ValueError(f"{path} is a diagram file, not a sweep file (a diagram holds one sweep per column: "
                         "use ase-bubbles plot)")
    data, attrs = read_sweep(path)
    missing = [key for key in ("length", "positions") if key not in data]
    if missing or "model" not in attrs:
        raise ValueError(f"{path} is not an ase_bubbles sweep file (no {', '.join(missing) or 'model'})")
    axis = np.asarray(attrs.get("axis", (1.5, 1.5)), dtype=float)
    diameters = np.asarray(attrs.get("diameters", np.ones(data["positions"].shape[1])), dtype=float)
    parameters = _parameters(attrs)
    frames = []
    for s, length in enumerate(data["length"]):
        atoms = Atoms(["X"] * len(diameters), positions=data["positions"][s],
                      cell=np.diag([2 * axis[0], 2 * axis[1], length]), pbc=False)
        atoms.new_array("diameters", diameters.copy())
        trap = RadialConfinement(float(attrs.get("k", 0.0)), axis=axis)
        atoms.set_constraint(trap)
        record_trap(atoms)
        atoms.info.update({"L": float(length), "model": attrs["model"], "k": float(attrs.get("k", 0.0)),
                           "parameters": json.dumps(parameters)})
        for key in FRAME_KEYS:
            if key in data:
                atoms.info[key] = _plain(data[key][s])
        for key in ("cap_force", "contacts"):
            if key in data:
                atoms.info[key] = np.asarray(data[key][s]).tolist()
        if "energy" in data:  # the stored energy is the total: the calculator's is that minus the trap's
            own = float(data["energy"][s]) - trap.adjust_potential_energy(atoms)
            atoms.calc = SinglePointCalculator(atoms, energy=own, free_energy=own)
        frames.append(atoms)
    return frames


def read_ase_bubbles(filename, index=slice(None)):
    """ASE reader of the ``ase-bubbles`` format (a sweep HDF5 file): yields the frames at ``index``."""
    frames = sweep_frames(filename)
    yield from (frames[index] if isinstance(index, slice) else [frames[index]])


def extxyz_frame(atoms):
    """A copy of ``atoms`` ready for extxyz: per-particle ``radius`` (D), scalar cap forces in ``info``."""
    frame = atoms.copy()
    record_trap(frame)  # extxyz keeps info, not constraints
    frame.set_constraint()
    frame.new_array("radius", 0.5 * np.asarray(atoms.arrays.get("diameters", np.ones(len(atoms))), dtype=float))
    if "cap_force" in atoms.info:
        bottom, top = atoms.info["cap_force"]
        frame.info.update({"cap_force_bottom": float(bottom), "cap_force_top": float(top)})
        del frame.info["cap_force"]
    if "contacts" in frame.info:
        frame.new_array("contacts", np.asarray(frame.info.pop("contacts"), dtype=int))
    if atoms.calc is not None:  # extxyz stores the calculator's results: make them the totals
        energy = atoms.get_potential_energy()
        frame.calc = SinglePointCalculator(frame, energy=energy, free_energy=energy)
    return frame


def write_extxyz(path, frames, overwrite=False):
    """Write ``frames`` (from :func:`sweep_frames`) to the extended-XYZ file ``path`` atomically.

    An existing ``path`` is refused (``ValueError``) unless ``overwrite``; the output is locked
    while it is written (:func:`ase_bubbles.storage.output_lock`).

    Per particle: ``species``, ``pos`` (D), ``radius`` (D, what OVITO draws),
    ``diameters``, ``contacts``; per frame (comment line): ``L``, ``structure``,
    ``cap_force_bottom``, ``cap_force_top``, the energy and the trap record.
    """
    from ase.io import write

    check_outputs({"path": path}, overwrite=overwrite)
    with output_lock(path), atomic_write(path) as tmp:
        write(tmp, [extxyz_frame(atoms) for atoms in frames], format="extxyz")


#: ``ase gui --rotations`` that shows the chain side-on, z (the tube axis) running left to right.
SIDE_VIEW = "90y"
def check_rotations(name, rotations):
    """``rotations`` if ase gui takes it (``ase.utils.rotate``: comma-separated angles in degrees, each with
    its axis, e.g. ``90y`` or ``-90x,30z``; '' for none), else ``ValueError`` naming ``name``."""
    from ase.utils import rotate

    try:
        ok = isinstance(rotations, str) and np.isfinite(rotate(rotations)).all()
    except (ValueError, IndexError):
        ok = False
    if not ok:
        raise ValueError(f"{name} {rotations!r} is not an ase gui rotation: give comma-separated angles in degrees, "
                         "each followed by its axis x, y or z (e.g. 90y or -90x,30z)")
    return rotations


def check_display():
    """Raise ``ValueError`` where ase gui cannot open its window: on X11 systems (POSIX but not macOS)
    without ``$DISPLAY``, where Tk fails after ASE's usage text."""
    if os.name == "posix" and sys.platform != "darwin" and not os.environ.get("DISPLAY"):
        raise ValueError("view needs a display for the ase gui window and $DISPLAY is not set: run it in a desktop "
                         "session (or ssh -X), print the command with --dry-run, or write extxyz for other viewers "
                         "with ase-bubbles export")


#: Diameters (D) closer than this are drawn as one size (one element) in ase gui.
SIZE_DECIMALS = 3


def frame_diameters(atoms):
    """Diameters in D of a frame: ``arrays['diameters']``, else ``info['diameters']`` (.traj keeps only
    ``info``), else all 1."""
    if "diameters" in atoms.arrays:
        return np.asarray(atoms.arrays["diameters"], dtype=float)
    if "diameters" in atoms.info:
        return np.asarray(atoms.info["diameters"], dtype=float)
    return np.ones(len(atoms))


def gui_command(path, workdir, rotations=SIDE_VIEW):
    """The ``ase gui`` command that shows the file ``path`` side-on with bubbles at their true size.

    ase gui draws one radius per element (``covalent_radii`` × ``radii_scale``
    of its config), so equal bubbles (element ``X``) use the package's
    ``gui.ini``; for polydisperse frames a copy of the file with one element
    per diameter (rounded to :data:`SIZE_DECIMALS` decimals, at most 118 sizes)
    and a config giving each element its radius are written into ``workdir``.
    ``rotations`` is ase gui's (:func:`check_rotations`).  Returns the command as a list of arguments.
    """
    from importlib import resources

    from ase.data import chemical_symbols
    from ase.io import read, write

    check_rotations("rotations", rotations)
    try:
        first = read(path, 0)
    except Exception as exc:  # ASE raises many kinds (UnknownFileTypeError, StopIteration, ...)
        raise ValueError(f"{path}: ASE cannot read it ({type(exc).__name__}: {exc})") from exc
    sizes = np.unique(np.round(frame_diameters(first), SIZE_DECIMALS))
    base = [sys.executable, "-m", "ase", "gui", f"--rotations={rotations}"]  # '=': '-90x' is no option
    if len(sizes) == 1 and sizes[0] == 1.0:
        return base + ["--configfile", str(resources.files("ase_bubbles") / "data" / "gui.ini"), str(path)]
    if len(sizes) > len(chemical_symbols) - 1:
        raise ValueError(f"{path}: {len(sizes)} different bubble sizes, but ase gui draws one radius per "
                         f"element ({len(chemical_symbols) - 1} elements)")
    symbols = chemical_symbols[1:len(sizes) + 1]
    frames = read(path, ":")
    for atoms in frames:
        index = np.searchsorted(sizes, np.round(frame_diameters(atoms), SIZE_DECIMALS))
        atoms.set_chemical_symbols([symbols[i] for i in index])
    copy = os.path.join(workdir, "sizes_" + os.path.splitext(os.path.basename(path))[0] + ".traj")
    write(copy, frames)
    config = os.path.join(workdir, "gui.ini")
    radii = {symbol: 0.5 * float(d) for symbol, d in zip(symbols, sizes)}
    with open(config, "w", encoding="utf-8") as f:
        f.write(f"# one element per bubble size: radius d/2 in D\n[gui]\ncovalent_radii = {radii!r}\n"
                "radii_scale = 1.0\n")
    return base + ["--configfile", config, copy]
