"""Sweep files as ASE frames: the ``ase-bubbles`` read format and the extxyz export.

A sweep HDF5 file (docs/files.md) holds one relaxed state per recorded step.
:func:`sweep_frames` turns it into ASE frames — bubbles ``X`` with
``arrays['diameters']``, the cell ``diag(2 x_0, 2 y_0, L)`` around the stored
axis, the trap as a :class:`~ase_bubbles.trap.RadialConfinement`, a
single-point calculator holding the calculator's energy (the trap's is added back by the
constraint, as for frames ASE writes), and the step's data in
``info`` (``L``, ``structure``, ``notation``, ``cap_force``, ``converged``, ...).

One energy convention in every file (docs/files.md, "Energies in files"): a frame's calculator
(single-point) holds the *calculator's* energy and forces, trap excluded — what ASE's optimisers
and ``ase.io.write`` store — and the trap, attached as a constraint or restored from
``info['trap']`` (:func:`restore`), adds its share, so that ``get_potential_energy()`` is the
sweep file's total.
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

from .chain import bubble_diameters, restore_diameters
from .storage import atomic_write, file_kind, output_lock, read_sweep
from .trap import RadialConfinement, record_trap, restore_trap
from .validation import check_outputs

#: Per-frame ``info`` keys taken from the sweep's datasets (the extxyz comment line).
FRAME_KEYS = ("structure", "notation", "converged", "fmax", "optimizer_steps",
              "lowest_eigenvalue", "max_radial")


def _plain(value):
    """A Python value of an HDF5 attribute (numpy scalars and arrays as int, float, bool, list)."""
    return value.tolist() if isinstance(value, (np.generic, np.ndarray)) else value


def without_empty_text(info):
    """``info`` without its empty-text values (in place; returned).

    ASE's extxyz writer (3.23 to 3.30) writes an empty text as a bare ``key=``, which its reader
    takes as the *next* pair's text (``notation= energy=0.59`` reads back as notation
    ``'energy=0.59'`` and no energy): a frame leaves such a key out instead (read it with
    ``info.get(key, '')``).
    """
    for key in [key for key, value in info.items() if isinstance(value, str) and value == ""]:
        del info[key]
    return info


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
    return frames_of(data, attrs)


def frames_of(data, attrs):
    """The recorded states of a sweep read as ``(data, attrs)`` (:func:`ase_bubbles.storage.read_sweep`)
    as a list of :class:`ase.Atoms` (D; the calculator's own energy, the trap attached)."""
    axis = np.asarray(attrs.get("axis", (1.5, 1.5)), dtype=float)
    diameters = np.asarray(attrs.get("diameters", np.ones(data["positions"].shape[1])), dtype=float)
    parameters = _parameters(attrs)
    frames = []
    for s, length in enumerate(data["length"]):
        atoms = Atoms(["X"] * len(diameters), positions=data["positions"][s],
                      cell=np.diag([2 * axis[0], 2 * axis[1], length]), pbc=False)
        atoms.new_array("diameters", diameters.copy())
        k = float(data["k"][s]) if "k" in data else float(attrs.get("k", 0.0))  # a sweep in k: each step its own
        trap = RadialConfinement(k, axis=axis)
        atoms.set_constraint(trap)
        record_trap(atoms)
        atoms.info.update({"L": float(length), "model": attrs["model"], "k": k,
                           "parameters": json.dumps(parameters)})
        for key in FRAME_KEYS:
            if key in data:
                atoms.info[key] = _plain(data[key][s])
        without_empty_text(atoms.info)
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
    """A copy of ``atoms`` ready for extxyz: per-particle ``radius`` and ``diameters`` (D), scalar cap
    forces in ``info``, the trap's record in ``info['trap']``, the calculator's energy and forces.

    The energy and forces are what ``ase.io.write`` stores for the same atoms: the calculator's,
    trap excluded; :func:`restore` after reading attaches the trap, which adds its share.
    """
    frame = atoms.copy()
    record_trap(frame)  # extxyz keeps info, not constraints
    frame.set_constraint()
    diameters = np.array(bubble_diameters(atoms), dtype=float)
    if "diameters" not in frame.arrays:  # a .traj frame: the record in info
        frame.new_array("diameters", diameters)
    frame.new_array("radius", 0.5 * diameters)
    if "cap_force" in atoms.info:
        bottom, top = atoms.info["cap_force"]
        frame.info.update({"cap_force_bottom": float(bottom), "cap_force_top": float(top)})
        del frame.info["cap_force"]
    if "contacts" in frame.info:
        frame.new_array("contacts", np.asarray(frame.info.pop("contacts"), dtype=int))
    if atoms.calc is not None:  # the calculator's share, as ase.io.write stores it (the trap is in info)
        results = {key: value for key, value in atoms.calc.results.items()
                   if key in ("energy", "free_energy", "forces")}
        frame.calc = SinglePointCalculator(frame, **results)
    without_empty_text(frame.info)
    return frame


def restore(atoms):
    """Attach what a file format dropped and ``info`` kept: the trap (:func:`ase_bubbles.trap.restore_trap`,
    from ``info['trap']``) and the per-atom diameters (:func:`ase_bubbles.chain.restore_diameters`, from
    ``info['diameters']`` or a database row's ``info['data']``).  Returns ``atoms``.

    After it, ``atoms.get_potential_energy()`` of a frame read from extxyz (the export's or
    ``ase.io.write``'s) is the total, trap included, in the model's energy unit.
    """
    restore_trap(atoms)
    restore_diameters(atoms)
    return atoms


def stored_calculator(atoms):
    """A new calculator rebuilt from what a frame stores about its own: the name and parameters ASE
    keeps with a .traj frame's results (``atoms.calc.name``, ``atoms.calc.parameters``), else the
    sweep's record ``info['model']`` and ``info['parameters']`` (JSON; sweep trajectories, sweep
    files, their extxyz export).  Returns None if the frame records no bubble calculator.
    """
    from ase.calculators.calculator import get_calculator_class

    from .calculators import CALCULATORS, MODELS

    calc = atoms.calc
    name = getattr(calc, "name", None)
    params = getattr(calc, "parameters", None) or {}
    if name in CALCULATORS and params:
        return get_calculator_class(name)(**dict(params))
    model, stored = atoms.info.get("model"), atoms.info.get("parameters")
    if model in MODELS and stored is not None:
        return MODELS[model](**(json.loads(stored) if isinstance(stored, str) else dict(stored)))
    return None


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
    sizes = np.unique(np.round(bubble_diameters(first), SIZE_DECIMALS))
    base = [sys.executable, "-m", "ase", "gui", f"--rotations={rotations}"]  # '=': '-90x' is no option
    if len(sizes) == 1 and sizes[0] == 1.0:
        return base + ["--configfile", str(resources.files("ase_bubbles") / "data" / "gui.ini"), str(path)]
    if len(sizes) > len(chemical_symbols) - 1:
        raise ValueError(f"{path}: {len(sizes)} different bubble sizes, but ase gui draws one radius per "
                         f"element ({len(chemical_symbols) - 1} elements)")
    symbols = chemical_symbols[1:len(sizes) + 1]
    frames = read(path, ":")
    for atoms in frames:
        index = np.searchsorted(sizes, np.round(bubble_diameters(atoms), SIZE_DECIMALS))
        atoms.set_chemical_symbols([symbols[i] for i in index])
    copy = os.path.join(workdir, "sizes_" + os.path.splitext(os.path.basename(path))[0] + ".traj")
    write(copy, frames)
    config = os.path.join(workdir, "gui.ini")
    radii = {symbol: 0.5 * float(d) for symbol, d in zip(symbols, sizes)}
    with open(config, "w", encoding="utf-8") as f:
        f.write(f"# one element per bubble size: radius d/2 in D\n[gui]\ncovalent_radii = {radii!r}\n"
                "radii_scale = 1.0\n")
    return base + ["--configfile", config, copy]
