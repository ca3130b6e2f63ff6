"""Hard walls of a scene: the two caps (flat, slanted or absent) and a coaxial cylinder.

The caps are defined relative to the cell's caps (the planes z = 0 and z = L,
``L = atoms.cell[2, 2]``): a slanted cap is tilted about the point where the
trap axis meets the cell's cap, its inward normal

    n = (sin α cos φ, sin α sin φ, ±cos α)      (+ bottom, − top)

tilted by the angle α from the axis towards the azimuth φ (from the x axis).
A bubble resting on either cap is pushed sideways towards φ; equal azimuths
at both ends make a wedge opening towards φ, azimuths 180° apart two parallel
planes (a sheared column).  The cylinder wall of diameter D_c is coaxial with
the trap axis.  Calculators take both as JSON-serialisable parameters::

    caps = None                                   # flat at both ends (the default)
    caps = {'bottom': {'angle': 10, 'azimuth': 0},   # degrees
            'top': 'flat'}                         # or 'none' (absent)
    cylinder_diameter = None | D_c                 # in D, wider than the largest bubble

Units: lengths in D, angles in degrees.
"""

import copy
import json
import math
from functools import lru_cache

import numpy as np

from .validation import check_choice, check_number

CAP_ENDS = ("bottom", "top")
#: Largest tilt (degrees) of a slanted cap: the cap must still face along the axis.
MAX_CAP_ANGLE = 80.0


def _cap_spec(end, value):
    """One end of ``caps`` as 'flat', 'none' or (angle, azimuth) in degrees, checked."""
    if value is None or isinstance(value, str):
        return check_choice(f"caps.{end}", "flat" if value is None else value, ("flat", "none"))
    if not isinstance(value, dict):
        raise ValueError(f"caps.{end} must be 'flat', 'none' or a dict with 'angle' and 'azimuth' (degrees), "
                         f"got {value!r}")
    unknown = sorted(set(value) - {"angle", "azimuth"})
    if unknown:
        raise ValueError(f"caps.{end}: unknown field {unknown[0]!r} (allowed: 'angle', 'azimuth')")
    angle = check_number(f"caps.{end}.angle (degrees)", value.get("angle", 0.0), low=0.0, high=MAX_CAP_ANGLE)
    azimuth = check_number(f"caps.{end}.azimuth (degrees)", value.get("azimuth", 0.0))
    return angle, azimuth


def check_caps(caps):
    """Validate the ``caps`` parameter; return ``{'bottom': spec, 'top': spec}``.

    Each spec is ``'flat'``, ``'none'`` or ``(angle, azimuth)`` in degrees.
    """
    if caps is None:
        return {"bottom": "flat", "top": "flat"}
    if not isinstance(caps, dict):
        raise ValueError(f"caps must be None or a dict with keys 'bottom', 'top', got {caps!r}")
    unknown = sorted(set(caps) - set(CAP_ENDS))
    if unknown:
        raise ValueError(f"caps: unknown end {unknown[0]!r} (allowed: 'bottom', 'top')")
    return {end: _cap_spec(end, caps.get(end)) for end in CAP_ENDS}


def check_cylinder_diameter(diameter, largest=None, name="cylinder_diameter"):
    """Validate ``cylinder_diameter``: D_c in D, or None for no wall.

    The cylinder must be wider than the largest bubble, D_c > ``largest`` (its
    diameter in D; > 0 while the bubbles are not known): a narrower one would
    squeeze every bubble from all sides, and a chain it holds stays straight.
    Raises ``ValueError`` naming ``name`` and the allowed range.
    """
    if diameter is None:
        return None
    what = "D_c in D" if largest is None else "D_c in D, wider than the largest bubble"
    return check_number(f"{name} ({what})", diameter, low=0.0 if largest is None else float(largest), low_open=True)


@lru_cache(maxsize=64)
def _cap_geometry(key):
    """Inward normals (W, 3), ends (W,) of the caps present, and whether both are flat (cached)."""
    specs = check_caps(json.loads(key))
    present = [(index, end, spec) for index, (end, spec) in enumerate(specs.items()) if spec != "none"]
    normals = np.array([cap_normal(end, *((0.0, 0.0) if spec == "flat" else spec)) for _, end, spec in present],
                       dtype=float).reshape(-1, 3)
    ends = np.array([index for index, _, _ in present], dtype=int)
    normals.flags.writeable = ends.flags.writeable = False
    return normals, ends, all(spec == "flat" for spec in specs.values())


_LAST = [None, None]  # the last (caps, geometry): a dict comparison is cheaper than the JSON key


def _geometry(caps):
    if caps != _LAST[0]:
        _LAST[:] = [copy.deepcopy(caps), _cap_geometry(json.dumps(caps, sort_keys=True))]
    return _LAST[1]


def is_flat(caps):
    """True for the default geometry: flat caps at both ends (the calculators' fast path)."""
    return caps is None or _geometry(caps)[2]


def cap_normal(end, angle, azimuth):
    """Inward unit normal of a cap tilted by ``angle`` towards ``azimuth`` (degrees)."""
    a, p = math.radians(angle), math.radians(azimuth)
    return np.array([math.sin(a) * math.cos(p), math.sin(a) * math.sin(p),
                     math.cos(a) if end == "bottom" else -math.cos(a)])


def cap_planes(caps, length, axis):
    """The caps that are present as planes [point, inward unit normal] in D.

    Parameters
    ----------
    caps : dict or None
        The calculators' ``caps`` parameter (see the module notes).
    length : float
        Cap separation L in D (the cell's caps at z = 0 and z = L).
    axis : (2,) array
        (x, y) of the trap axis in D: the pivot of a slanted cap.

    Returns
    -------
    planes : (W, 2, 3) array
        W ≤ 2 planes; a point on each plane, then its inward unit normal.
    ends : (W,) int array
        0 for the bottom cap, 1 for the top cap.
    """
    normals, ends, _ = _geometry(caps)
    planes = np.empty((len(ends), 2, 3))
    planes[:, 0, :2] = axis
    planes[:, 0, 2] = np.where(ends == 1, length, 0.0)
    planes[:, 1] = normals
    return planes, ends
