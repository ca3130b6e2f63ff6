"""Input checks that run before any work, each naming the parameter and its allowed range."""

import math
import numbers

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
