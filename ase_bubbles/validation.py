"""Input checks that run before any work, each naming the parameter and its allowed range."""

import math
import numbers
import os
import tempfile

import numpy as np


def check_number(name, value, low=None, high=None, low_open=False, high_open=False):
    """Return ``float(value)`` or raise ``ValueError`` naming ``name`` and the allowed range."""
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    lo = "-inf" if low is None else f"{low:g}"
    hi = "inf" if high is None else f"{high:g}"
    allowed = f"{'(' if low_open or low is None else '['}{lo}, {hi}{')' if high_open or high is None else ']'}"
    bad = not math.isfinite(value)
    if low is not None:
        bad |= value <= low if low_open else value < low
    if high is not None:
        bad |= value >= high if high_open else value > high
    if bad:
        raise ValueError(f"{name} must lie in {allowed}, got {value:g}")
    return value


def check_int(name, value, low=None):
    """Return ``int(value)`` or raise ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (numbers.Integral, np.integer)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if low is not None and value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value}")
    return int(value)


def check_choice(name, value, choices):
    """Return ``value`` if it is one of ``choices``, else raise ``ValueError``."""
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}")
    return value


def check_positions(positions):
    """Raise ``ValueError`` for NaN or infinite centres; return them as a float array.

    Coincident centres are caught by the kernels, which compute pair distances anyway.
    """
    positions = np.asarray(positions, dtype=float)
    finite = np.all(np.isfinite(positions), axis=1)
    if not finite.all():
        raise ValueError(
            f"positions must be finite; bubbles {np.flatnonzero(~finite).tolist()} "
            "have NaN or infinite coordinates"
        )
    return positions


def check_no_coincident(i, j, dist, min_distance=1e-9):
    """Raise ``ValueError`` if any candidate pair is closer than ``min_distance`` (D)."""
    close = dist < min_distance
    if close.any():
        k = np.flatnonzero(close)[0]
        raise ValueError(
            f"positions: bubbles {i[k]} and {j[k]} have coincident centres "
            f"(distance {dist[k]:.3g} D < {min_distance:g} D)"
        )


#: Most recorded steps one sweep may have (``|to - start| / step + 1``): beyond it the run would
#: not fit in memory or finish in a working day; the model's own error is ~1e-3 D anyway.
MAX_STEPS = 1_000_000
#: Most columns (trap ratios) one diagram may have.
MAX_COLUMNS = 10_000


def check_count(name, count, limit, hint):
    """Raise ``ValueError`` if ``count`` (of steps, columns, ...) exceeds ``limit``."""
    if not count <= limit:
        raise ValueError(f"{name}: {count:.3g} is more than the {limit:,} allowed; {hint}")
    return count


def check_sweep_size(start, to, step, name="step (D)"):
    """Raise ``ValueError`` if a sweep from ``start`` to ``to`` by ``step`` (D) has more than
    :data:`MAX_STEPS` steps; computed without building the list of lengths."""
    count = abs(float(to) - float(start)) / float(step) + 1
    return check_count(f"{name} {step:g} from L = {start:g} to {to:g} D (number of steps)", count, MAX_STEPS,
                       "choose a larger step")


def check_seed(name, seed):
    """Return ``int(seed)`` if it is a valid NumPy seed (an integer in [0, 2**32)), else ``ValueError``."""
    if isinstance(seed, bool) or not isinstance(seed, (numbers.Integral, np.integer)) or not 0 <= seed < 2 ** 32:
        raise ValueError(f"{name} must be an integer in [0, 2**32), got {seed!r}")
    return int(seed)


def check_parameter_names(what, given, allowed):
    """Raise ``ValueError`` for keyword names in ``given`` that are not in ``allowed`` (a misspelling)."""
    unknown = sorted(set(given) - set(allowed))
    if unknown:
        raise ValueError(f"{what}: unknown parameter{'s' if len(unknown) > 1 else ''} "
                         f"{', '.join(map(repr, unknown))}; allowed: {', '.join(sorted(allowed))}")


def check_relax_settings(fmax, max_steps):
    """Return ``(fmax, max_steps)`` of a relaxation checked: fmax a finite number > 0 (force
    unit), max_steps an integer ≥ 1."""
    return (check_number("fmax (force tolerance)", fmax, low=0.0, low_open=True),
            check_int("max_steps (optimiser steps)", max_steps, low=1))


def make_folder(name, path):
    """Create the output folder ``path`` (and its parents) unless it exists; return it.

    Raises ``ValueError`` naming the option ``name`` if ``path`` is a file, or if
    the folder cannot be created (the reason, e.g. permission denied).
    """
    if os.path.exists(path) and not os.path.isdir(path):
        raise ValueError(f"{name} {path} is a file, not a folder")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{name} {path}: cannot create the folder ({exc.strerror})") from None
    return path


#: File suffixes matplotlib writes (``Figure.savefig`` decides the format from them).
IMAGE_SUFFIXES = (".png", ".pdf", ".svg", ".svgz", ".eps", ".ps", ".jpg", ".jpeg", ".tif", ".tiff", ".webp",
                  ".pgf")


#: Suffixes of the files an HDF5 output must not be named like: pictures, ASE's and other text formats.
NOT_HDF5_SUFFIXES = IMAGE_SUFFIXES + (".traj", ".extxyz", ".xyz", ".json", ".db", ".csv", ".txt", ".toml", ".obj")


def check_outputs(paths, overwrite=False, images=(), hdf5=()):
    """Check output files before any work; raise ``ValueError`` naming the option.

    Parameters
    ----------
    paths : dict
        Option name → path (None entries are skipped).
    overwrite : bool
        Allow existing files to be replaced.
    images : sequence of str
        The option names whose files are pictures (suffix in :data:`IMAGE_SUFFIXES`).
    hdf5 : sequence of str
        The option names whose files are HDF5 (a suffix of another format, :data:`NOT_HDF5_SUFFIXES`,
        is refused: ``--out x.png`` would be an HDF5 file named as a picture).

    Refused: two options naming the same file; an existing file without
    ``overwrite``; a folder that does not exist or cannot be written; a
    picture with a suffix matplotlib cannot write.
    """
    seen = {}
    for name, path in paths.items():
        if path is None:
            continue
        path = os.fspath(path)
        real = os.path.realpath(path)
        if real in seen:
            raise ValueError(f"{seen[real]} and {name} name the same file {path!r}: give them different paths")
        seen[real] = name
        if name in images and os.path.splitext(path)[1].lower() not in IMAGE_SUFFIXES:
            raise ValueError(f"{name} {path!r}: a picture needs one of the suffixes {', '.join(IMAGE_SUFFIXES)}")
        if name in hdf5 and os.path.splitext(path)[1].lower() in NOT_HDF5_SUFFIXES:
            raise ValueError(f"{name} {path!r} would be an HDF5 file named as a {os.path.splitext(path)[1]} file: "
                             "give it the suffix .h5")
        if os.path.isdir(path):
            raise ValueError(f"{name} {path!r} is a folder: give a file name")
        folder = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(folder):
            raise ValueError(f"{name} {path!r}: the folder {folder!r} does not exist")
        try:  # a real probe: permission bits do not tell for root, read-only mounts, quotas
            tempfile.TemporaryFile(dir=folder).close()
        except OSError as exc:
            raise ValueError(f"{name} {path!r}: cannot write in the folder {folder!r} ({exc.strerror})") from None
        if not overwrite:
            check_existing({name: path})


def check_existing(paths):
    """Refuse (``ValueError`` naming the option) an output of ``paths`` (option name → path, None
    skipped) that exists: replacing it needs ``overwrite`` (:func:`check_outputs`)."""
    for name, path in paths.items():
        if path is not None and os.path.exists(path):
            how = "pass --overwrite" if name.startswith("--") else \
                "pass overwrite=True (on the command line: --overwrite)"
            raise ValueError(f"{name} {os.fspath(path)!r} exists: choose another file or {how} to replace it")
