"""Scenes: one declarative description of a run, as dataclasses or as a TOML file.

A scene names the bubbles, the confinement (harmonic trap, cylinder wall),
the caps (flat, slanted, absent), gravity, glued bubbles, the protocol and the
outputs.  :meth:`Scene.build` assembles only the effects asked for — each is
its own small term: the trap (:class:`~ase_bubbles.trap.RadialConfinement`)
and gravity (:class:`~ase_bubbles.gravity.Gravity`) are ASE constraints that
add energy and forces, glued bubbles are :class:`~ase_bubbles.pins.GluedBubbles`
(a FixAtoms), the walls are calculator parameters (``caps``,
``cylinder_diameter``) whose terms are skipped when absent.
:func:`run_scene` runs the protocol with :func:`ase_bubbles.protocol.sweep.sweep`
(compress, expand, cycle) or :func:`ase_bubbles.protocol.relaxation.relax_with_fallback` (relax), with the
protocol's :class:`~ase_bubbles.protocol.settings.SweepSettings`.

TOML schema (every field optional unless marked; lengths in D, forces in the
model's unit k_b·D or γD, angles in degrees)::

    name = "figure3-n10"          # used in output paths as {name}
    description = "..."

    [bubbles]
    n = 10                        # required; or a list [13, 14, ...]: one run per N ({n} in paths)
    model = "mw"                  # 'soft' | 'mw' (default 'soft')
    diameters = [1.0, ...]        # soft only, n values (default all 1)
    perturbation = 1e-6           # seeded transverse kick of the straight start (D)
    seed = 0
    [bubbles.parameters]          # calculator parameters (SoftSpheres / MorseWitten), e.g.
    law = "hooke"                 # k_b, k_w, law | gamma, forces, validity, max_force, ...

    [confinement]
    trap = 0.4                    # k/k_b or k/γ; absent: no trap
    cylinder_diameter = 2.039     # D_c/D of a coaxial hard cylinder, > the largest diameter; absent: no wall

    [caps]
    length = 10.0                 # initial L/D (default: the sum of the diameters)
    [caps.bottom]                 # and [caps.top]
    kind = "slanted"              # 'flat' (default) | 'slanted' | 'none'
    angle = 10.0                  # tilt of the inward normal from the axis (degrees, slanted only)
    azimuth = 0.0                 # direction it leans towards (degrees from x)

    [gravity]                     # absent: no gravity
    g = 0.01                      # force per bubble (k_b·D or γD), at most 1
    direction = [0.0, 0.0, -1.0]  # unit vector (default −z)

    [[pins]]                      # one table per glued bubble
    index = 0                     # bubble (negative counts from the end)
    position = [0.1, 0.0, 0.5]    # x, y from the axis, z from the bottom cap (default: its start)
    anchor = "bottom"             # cap it is glued to: 'bottom' (fixed) | 'top' (moves with L)

    [protocol]
    kind = "compress"             # 'relax' (default) | 'compress' | 'expand' | 'cycle' | 'spin'
    to = 3.0                      # final L/D (compress, expand; cycle: the turning point); spin: final k ratio
    step = 0.05                   # |ΔL| per recorded step (D); spin: |Δk| (ratio)
    fmax = 1e-6                   # force tolerance (force unit)
    optimizer = "auto"            # 'auto' | 'trust' | 'newton' | 'fire' | 'bfgs' | 'lbfgs'
    max_steps = 5000
    stability = true              # leave saddles along unstable modes
    stability_tol = 1e-6          # saddle: lowest eigenvalue < -tol x largest diagonal of the Jacobian

    [outputs]                     # paths relative to the working directory (or --outdir)
    h5 = "{name}.h5"
    traj = "{name}.traj"
    plot = "{name}.png"
    local = "{name}-local.png"    # local structure against height (and L): plotting.plot_local_structure
    gallery = "{name}-gallery.png"  # one picture: the final state of every N, named (final_states)

A cycle compresses to ``to`` and expands back, writing each leg with
``-compress`` / ``-expand`` before the file extension.  A spin compresses the chain from just touching
to ``caps.length`` at the first k (not recorded), holds L there and sweeps the trap from ``confinement.trap`` to ``to`` (spin-up above it, spin-down below; ratios k/k_b or
k/γ) in steps of ``step`` (:func:`ase_bubbles.protocol.sweep.sweep` with ``vary='k'``).  Errors name the dotted
field (``caps.top.angle``) and, for files, the line.
"""

import json
import math
import os
import re
import sys
import warnings
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from .calculators import MODELS
from .calculators.base import WALL_PARAMETERS
from .caps import cap_separation, cell_axis
from .chain import bubble_diameters
from .gravity import Gravity, check_direction, check_g
from .pins import GluedBubbles
from .protocol.relaxation import relax_with_fallback
from .protocol.settings import (DEFAULT_FMAX, DEFAULT_MAX_STEPS, DEFAULT_OPTIMIZER, DEFAULT_STABILITY_TOL, SweepSettings,
                                check_setting)
from .protocol.sweep import SweepResult, compress_first, recorded_state, sweep, system_attributes
from .storage import SweepRecorder, output_lock
from .system import DEFAULT_PERTURBATION, make_system
from .trap import trap_of
from .validation import check_choice, check_int, check_number, check_outputs, make_folder
from .walls import MAX_CAP_ANGLE, check_cylinder_diameter

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

PROTOCOLS = ("relax", "compress", "expand", "cycle", "spin")


class SceneError(ValueError):
    """An invalid scene: the message names the dotted field and, for files, the line."""

    def __init__(self, message, path=None):
        super().__init__(message)
        self.path = path


def _check(path, fn, *args, **kwargs):
    """Run a :mod:`ase_bubbles.validation` check; re-raise its error as a SceneError at ``path``."""
    try:
        return fn(*args, **kwargs)
    except ValueError as exc:
        raise SceneError(str(exc), path) from None


def _prefixed(where, fn, *args, **kwargs):
    """Call ``fn``; prefix the message of a ValueError with ``where``."""
    try:
        return fn(*args, **kwargs)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def _prefixed_setting(path, name, value):
    """:func:`ase_bubbles.protocol.settings.check_setting`, its message starting with the dotted ``path``."""
    try:
        return check_setting(name, value)
    except ValueError as exc:
        raise ValueError(f"{path}.{exc}") from None


def _optional(path, value, low=0.0, low_open=True, units="D"):
    return None if value is None else _check(path, check_number, f"{path} ({units})", value,
                                             low=low, low_open=low_open)


@dataclass
class BubblesSpec:
    """The bubbles.

    Attributes
    ----------
    n : int or list of int
        Number of bubbles N (≥ 1); a list runs the scene once per N.
    model : {'soft', 'mw'}
        Soft spheres (forces in k_b·D) or Morse–Witten bubbles (forces in γD).
    parameters : dict
        Calculator parameters (``SoftSpheres``: k_b, k_w, law; ``MorseWitten``: gamma,
        forces, ...), walls excluded (they come from ``caps`` and ``confinement``).
    diameters : list of float, optional
        Soft spheres only: N diameters in D (default all 1).
    perturbation : float
        Amplitude (D) of the seeded transverse kick of the straight start.
    seed : int
        Seed of that kick.
    """

    n: object = None
    model: str = "soft"
    parameters: dict = field(default_factory=dict)
    diameters: list = None
    perturbation: float = DEFAULT_PERTURBATION
    seed: int = 0

    def sizes(self):
        """The N of every run, as a list."""
        return list(self.n) if isinstance(self.n, (list, tuple)) else [self.n]

    def validate(self, path="bubbles"):
        if self.n is None:
            raise SceneError(f"{path}.n is required (number of bubbles, or a list of them)", f"{path}.n")
        sizes = self.sizes()
        if not sizes:
            raise SceneError(f"{path}.n must not be an empty list", f"{path}.n")
        for value in sizes:
            _check(f"{path}.n", check_int, f"{path}.n (number of bubbles)", value, low=1)
        _check(f"{path}.model", check_choice, f"{path}.model", self.model, tuple(MODELS))
        if not isinstance(self.parameters, dict):
            raise SceneError(f"{path}.parameters must be a table of calculator parameters", f"{path}.parameters")
        cls = MODELS[self.model]
        for key in self.parameters:
            where = f"{path}.parameters.{key}"
            if key in WALL_PARAMETERS:
                raise SceneError(f"{where}: set walls in [caps] and [confinement], not as calculator parameters",
                                 where)
            if key not in cls.default_parameters:
                allowed = ", ".join(k for k in cls.default_parameters if k not in WALL_PARAMETERS)
                raise SceneError(f"{where}: unknown {cls.__name__} parameter (allowed: {allowed})", where)
        for key, value in self.parameters.items():  # one at a time, to name the bad one
            _check(f"{path}.parameters.{key}", _prefixed, f"{path}.parameters", cls, **{key: value})
        _check(f"{path}.parameters", _prefixed, f"{path}.parameters", cls, **self.parameters)
        if self.diameters is not None:
            if self.model != "soft":
                raise SceneError(f"{path}.diameters: only soft spheres may have diameters other than 1",
                                 f"{path}.diameters")
            d = np.asarray(self.diameters, dtype=float) if isinstance(self.diameters, (list, tuple)) else None
            if d is None or len(sizes) != 1 or d.shape != (sizes[0],) or not (np.isfinite(d).all() and (d > 0).all()):
                raise SceneError(f"{path}.diameters must be {sizes[0] if len(sizes) == 1 else 'n'} numbers > 0 (D) "
                                 "for a single n", f"{path}.diameters")
            self.diameters = d.tolist()
        self.perturbation = _check(f"{path}.perturbation", check_number, f"{path}.perturbation (D)",
                                   self.perturbation, low=0.0)
        self.seed = _check(f"{path}.seed", check_int, f"{path}.seed", self.seed)


@dataclass
class ConfinementSpec:
    """Transverse confinement.

    Attributes
    ----------
    trap : float, optional
        Trap ratio k/k_b (soft) or k/γ (MW), ≥ 0: energy ½ k r_⊥² per bubble.  None: no trap.
    cylinder_diameter : float, optional
        Diameter D_c (in D) of a hard cylinder coaxial with the trap axis, wider than the largest
        bubble (D_c > 1 for bubbles of diameter 1; checked by the scene).  None: no wall.
    """

    trap: float = None
    cylinder_diameter: float = None

    def validate(self, path="confinement"):
        self.trap = _optional(f"{path}.trap", self.trap, low=0.0, low_open=False, units="k/k_b or k/gamma")
        self.cylinder_diameter = _optional(f"{path}.cylinder_diameter", self.cylinder_diameter, units="D_c/D")


@dataclass
class CapSpec:
    """One cap.

    Attributes
    ----------
    kind : {'flat', 'slanted', 'none'}
    angle : float
        Slanted only (required): tilt α of the inward normal from the axis, degrees in [0, 80].
    azimuth : float
        Slanted only: direction φ (degrees from x) the normal leans towards (default 0),
        n = (sin α cos φ, sin α sin φ, ±cos α).
    """

    kind: str = "flat"
    angle: float = None
    azimuth: float = None

    def validate(self, path):
        _check(f"{path}.kind", check_choice, f"{path}.kind", self.kind, ("flat", "slanted", "none"))
        if self.kind != "slanted":
            for name in ("angle", "azimuth"):
                if getattr(self, name) is not None:
                    raise SceneError(f"{path}.{name} is only for kind = 'slanted' (this cap is {self.kind!r})",
                                     f"{path}.{name}")
            return
        if self.angle is None:
            raise SceneError(f"{path}.angle is required for a slanted cap (degrees)", f"{path}.angle")
        self.angle = _check(f"{path}.angle", check_number, f"{path}.angle (degrees)", self.angle,
                            low=0.0, high=MAX_CAP_ANGLE)
        self.azimuth = _check(f"{path}.azimuth", check_number, f"{path}.azimuth (degrees)",
                              0.0 if self.azimuth is None else self.azimuth)

    def parameter(self):
        """This end of the calculators' ``caps`` parameter."""
        return self.kind if self.kind != "slanted" else {"angle": self.angle, "azimuth": self.azimuth}


@dataclass
class CapsSpec:
    """The caps at z = 0 and z = L (tilted about the axis point for a slanted cap).

    Attributes
    ----------
    length : float, optional
        Initial cap separation L in D (default: the sum of the diameters).
    bottom, top : CapSpec
    """

    length: float = None
    bottom: CapSpec = field(default_factory=CapSpec)
    top: CapSpec = field(default_factory=CapSpec)

    def validate(self, path="caps"):
        self.length = _optional(f"{path}.length", self.length, units="L/D")
        for end in ("bottom", "top"):
            cap = getattr(self, end)
            if not isinstance(cap, CapSpec):
                raise SceneError(f"{path}.{end} must be a CapSpec / table", f"{path}.{end}")
            cap.validate(f"{path}.{end}")

    def parameter(self):
        """The calculators' ``caps`` parameter: None for flat caps at both ends."""
        if self.bottom.kind == self.top.kind == "flat":
            return None
        return {"bottom": self.bottom.parameter(), "top": self.top.parameter()}


@dataclass
class GravitySpec:
    """Gravity: a uniform body force g ĝ per bubble, energy −g ĝ·Y.

    Attributes
    ----------
    g : float
        Force per bubble in the model's force unit (k_b·D or γD), in [0, 1]
        (:data:`ase_bubbles.gravity.MAX_G`).
    direction : list of 3 float
        Unit vector ĝ (default [0, 0, −1]: a column resting on the bottom cap).
    """

    g: float = 0.0
    direction: list = field(default_factory=lambda: [0.0, 0.0, -1.0])

    def validate(self, path="gravity"):
        self.g = _check(f"{path}.g", check_g, f"{path}.g", self.g)
        self.direction = _check(f"{path}.direction", check_direction, f"{path}.direction",
                                self.direction).tolist()


@dataclass
class PinSpec:
    """A bubble glued to a cap (:class:`~ase_bubbles.pins.GluedBubbles`).

    Attributes
    ----------
    index : int
        The bubble (negative: counted from the end).
    position : list of 3 float, optional
        [x, y, z] in D: x, y from the axis, z from the bottom cap at the initial L
        (default: where the bubble starts).
    anchor : {'bottom', 'top'}
        'bottom': fixed in space; 'top': keeps z − L as the upper cap moves.
    """

    index: int = None
    position: list = None
    anchor: str = "bottom"

    def validate(self, path, sizes):
        if self.index is None:
            raise SceneError(f"{path}.index is required", f"{path}.index")
        self.index = _check(f"{path}.index", check_int, f"{path}.index", self.index)
        for n in sizes:
            if not -n <= self.index < n:
                raise SceneError(f"{path}.index must lie in [-{n}, {n - 1}] for n = {n}, got {self.index}",
                                 f"{path}.index")
        if self.position is not None:
            p = np.asarray(self.position, dtype=float) if isinstance(self.position, (list, tuple)) else None
            if p is None or p.shape != (3,) or not np.isfinite(p).all():
                raise SceneError(f"{path}.position must be three finite numbers [x, y, z] (D)", f"{path}.position")
            self.position = p.tolist()
        _check(f"{path}.anchor", check_choice, f"{path}.anchor", self.anchor, ("bottom", "top"))


@dataclass
class ProtocolSpec:
    """What to do: relax at L, or sweep L with :func:`ase_bubbles.protocol.sweep.sweep`.

    Attributes
    ----------
    kind : {'relax', 'compress', 'expand', 'cycle', 'spin'}
        A cycle compresses to ``to`` and expands back to the initial L; a spin sweeps the trap ratio at the
        initial L (spin-up or spin-down, :func:`~ase_bubbles.protocol.sweep.sweep` with ``vary='k'``).
    to : float
        Final cap separation L/D (not for relax); for a spin the final trap ratio k/k_b or k/γ (> 0).
    step : float
        |ΔL| per recorded step in D; for a spin |Δk| (a ratio).
    fmax : float
        Force tolerance in the model's force unit (k_b·D or γD).
    optimizer : {'auto', 'trust', 'newton', 'fire', 'bfgs', 'lbfgs'}
    max_steps : int
        Optimiser steps per relaxation.
    stability : bool
        Test each relaxed state and leave saddles along their unstable mode.
    stability_tol : float
        Relative stability tolerance (:class:`ase_bubbles.protocol.settings.SweepSettings`).
    """

    kind: str = "relax"
    to: float = None
    step: float = 0.05
    fmax: float = DEFAULT_FMAX
    optimizer: str = DEFAULT_OPTIMIZER
    max_steps: int = DEFAULT_MAX_STEPS
    stability: bool = True
    stability_tol: float = DEFAULT_STABILITY_TOL

    #: The fields that are :class:`~ase_bubbles.protocol.settings.SweepSettings` fields, checked there.
    SETTINGS = ("fmax", "optimizer", "max_steps", "stability", "stability_tol")

    def sweep_settings(self):
        """The :class:`~ase_bubbles.protocol.settings.SweepSettings` of this protocol."""
        return SweepSettings(**{name: getattr(self, name) for name in self.SETTINGS})

    def validate(self, path="protocol"):
        _check(f"{path}.kind", check_choice, f"{path}.kind", self.kind, PROTOCOLS)
        if self.kind == "relax":
            if self.to is not None:
                raise SceneError(f"{path}.to is only for compress, expand and cycle", f"{path}.to")
        elif self.to is None:
            what = "final trap ratio k/k_b or k/gamma" if self.kind == "spin" else "final L/D"
            raise SceneError(f"{path}.to is required for kind = {self.kind!r} ({what})", f"{path}.to")
        spin = self.kind == "spin"
        self.to = _optional(f"{path}.to", self.to, units="k/k_b or k/gamma" if spin else "L/D")
        self.step = _check(f"{path}.step", check_number, f"{path}.step ({'|Δk|, a ratio' if spin else 'D'})",
                           self.step, low=0.0, low_open=True)
        for name in self.SETTINGS:
            setattr(self, name, _check(f"{path}.{name}", _prefixed_setting, path, name, getattr(self, name)))


@dataclass
class OutputsSpec:
    """Output paths (HDF5, ASE trajectory, PNG, local-structure PNG); ``{name}`` and ``{n}`` are filled in.

    ``gallery`` is one picture for the whole scene (``{name}`` only): the side views of the final
    state of every N, named (:func:`final_states`, :func:`ase_bubbles.plotting.gallery_figure`).
    """

    h5: str = None
    traj: str = None
    plot: str = None
    local: str = None
    gallery: str = None

    def validate(self, path="outputs", several=False):
        if self.gallery is not None and "{n}" in str(self.gallery):
            raise SceneError(f"{path}.gallery is one picture of every N: it takes {{name}}, not {{n}}",
                             f"{path}.gallery")
        for key in ("h5", "traj", "plot", "local", "gallery"):
            value = getattr(self, key)
            if value is None:
                continue
            if not isinstance(value, str) or not value:
                raise SceneError(f"{path}.{key} must be a file name", f"{path}.{key}")
            try:
                value.format(name="x", n=1)
            except (KeyError, IndexError, ValueError) as exc:
                raise SceneError(f"{path}.{key}: only {{name}} and {{n}} may be filled in ({exc})",
                                 f"{path}.{key}") from None
            if several and "{n}" not in value and key != "gallery":
                raise SceneError(f"{path}.{key} must contain {{n}}: bubbles.n lists several sizes", f"{path}.{key}")


#: Sections of a scene and their dataclasses (``pins`` is a list of PinSpec).
SECTIONS = {"bubbles": BubblesSpec, "confinement": ConfinementSpec, "caps": CapsSpec,
            "gravity": GravitySpec, "pins": PinSpec, "protocol": ProtocolSpec, "outputs": OutputsSpec}
_NESTED = {(CapsSpec, "bottom"): CapSpec, (CapsSpec, "top"): CapSpec}


@dataclass
class Scene:
    """A run described declaratively; validated on construction (errors name the dotted field)."""

    bubbles: BubblesSpec = field(default_factory=BubblesSpec)
    name: str = "scene"
    description: str = ""
    confinement: ConfinementSpec = field(default_factory=ConfinementSpec)
    caps: CapsSpec = field(default_factory=CapsSpec)
    gravity: GravitySpec = None
    pins: list = field(default_factory=list)
    protocol: ProtocolSpec = field(default_factory=ProtocolSpec)
    outputs: OutputsSpec = field(default_factory=OutputsSpec)

    def __post_init__(self):
        for key, cls in SECTIONS.items():
            value = getattr(self, key)
            if key == "pins":
                if not isinstance(value, list) or not all(isinstance(v, cls) for v in value):
                    raise SceneError(f"pins must be a list of {cls.__name__}", key)
            elif not isinstance(value, cls) and not (key == "gravity" and value is None):
                raise SceneError(f"{key} must be a {cls.__name__}", key)
        for key in ("name", "description"):
            if not isinstance(getattr(self, key), str):
                raise SceneError(f"{key} must be a string", key)
        self.bubbles.validate()
        sizes = self.bubbles.sizes()
        self.confinement.validate()
        largest = max(self.bubbles.diameters) if self.bubbles.diameters else 1.0
        _check("confinement.cylinder_diameter", check_cylinder_diameter, self.confinement.cylinder_diameter,
               largest=largest, name="confinement.cylinder_diameter")
        self.caps.validate()
        if self.gravity is not None:
            self.gravity.validate()
        for i, pin in enumerate(self.pins):
            pin.validate(f"pins[{i}]", sizes)
        for n in sizes:
            if len({pin.index % n for pin in self.pins}) < len(self.pins):
                raise SceneError(f"pins: a bubble is glued twice for n = {n}", "pins")
        self.protocol.validate()
        self.outputs.validate(several=len(sizes) > 1)
        self._check_protocol(sizes)

    def _check_protocol(self, sizes):
        kind, to = self.protocol.kind, self.protocol.to
        if kind == "relax":
            return
        if self.caps.top.kind == "none":
            what = "holds L with the top cap" if kind == "spin" else "moves the top cap"
            raise SceneError(f"protocol.kind = {kind!r} {what}: caps.top.kind must not be 'none'",
                             "protocol.kind")
        if kind == "spin":
            trap = self.confinement.trap
            if not trap:
                raise SceneError("protocol.kind = 'spin' sweeps the trap: confinement.trap must be a ratio > 0 "
                                 "(the first k)", "confinement.trap")
            if to == trap:
                raise SceneError(f"protocol.to = {to:g} must differ from confinement.trap = {trap:g} for a spin",
                                 "protocol.to")
        for n in sizes:
            total = float(np.sum(self.bubbles.diameters)) if self.bubbles.diameters else float(n)
            start = total if self.caps.length is None else self.caps.length
            if start > total + 1e-12:
                raise SceneError(f"caps.length = {start:g} exceeds the sum of the diameters ({total:g} D) for "
                                 f"n = {n}: a sweep needs every bubble held between the caps", "caps.length")
            if kind == "spin":
                continue
            if to > total + 1e-12:
                raise SceneError(f"protocol.to must not exceed the sum of the diameters ({total:g} D), got {to:g}",
                                 "protocol.to")
            if (to >= start) if kind in ("compress", "cycle") else (to <= start):
                word = "below" if kind in ("compress", "cycle") else "above"
                raise SceneError(f"protocol.to = {to:g} must lie {word} the initial L = {start:g} D for "
                                 f"kind = {kind!r}", "protocol.to")

    # ------------------------------------------------------------------ conversion
    @classmethod
    def from_dict(cls, data):
        """A scene from nested dicts with the TOML's fields (unknown fields raise, naming them)."""
        return _build(cls, data, "")

    def to_dict(self):
        """Nested dicts with the TOML's fields (None values left out)."""
        return _prune(asdict(self))

    @classmethod
    def from_toml(cls, text, source="<scene>"):
        """Parse TOML text; errors carry ``source:line:`` where the line is known."""
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            at = re.search(r"\(at line (\d+), column (\d+)\)", str(exc))
            where = f"{source}:{at.group(1)}:{at.group(2)}" if at else source
            raise SceneError(f"{where}: invalid TOML: {exc}") from None
        try:
            return cls.from_dict(data)
        except SceneError as exc:
            line = _find_line(text, exc.path) if exc.path else None
            where = f"{source}:{line}" if line else source
            raise SceneError(f"{where}: {exc}", exc.path) from None

    def to_toml(self):
        """This scene as TOML text (read back by :meth:`from_toml` to an equal scene)."""
        return _to_toml(self.to_dict())

    # ------------------------------------------------------------------ assembly
    def build(self, n=None):
        """The ASE system of this scene for ``n`` bubbles (default: the only / first N).

        Calculator with the walls asked for; constraints only for the effects
        present: trap, gravity, glued bubbles.  Positions in the cell frame
        (axis at the centre of the xy face, bottom cap at z = 0).
        """
        n = self.bubbles.sizes()[0] if n is None else n
        b, c = self.bubbles, self.confinement
        params = dict(b.parameters)
        caps = self.caps.parameter()
        if caps is not None:
            params["caps"] = caps
        if c.cylinder_diameter is not None:
            params["cylinder_diameter"] = c.cylinder_diameter
        atoms = make_system(b.model, n, 0.0 if c.trap is None else c.trap, length=self.caps.length,
                            perturbation=b.perturbation, seed=b.seed, diameters=b.diameters, **params)
        constraints = [] if c.trap is None else [trap_of(atoms)]
        if self.gravity is not None:
            constraints.append(Gravity(self.gravity.g, self.gravity.direction))
        if self.pins:
            index = np.array([pin.index % n for pin in self.pins])
            anchors = atoms.positions[index].copy()
            for k, pin in enumerate(self.pins):
                if pin.position is not None:
                    anchors[k] = [*(cell_axis(atoms) + pin.position[:2]), pin.position[2]]
            atoms.positions[index] = anchors
            constraints.append(GluedBubbles(index, anchors, [pin.anchor == "top" for pin in self.pins],
                                            cap_separation(atoms)))
        atoms.set_constraint(constraints)
        return atoms


def _build(cls, data, path):
    """Dataclass ``cls`` from a dict, refusing unknown fields (named by their dotted path)."""
    if not isinstance(data, dict):
        raise SceneError(f"{path or 'scene'} must be a table", path or None)
    names = {f.name for f in fields(cls)}
    kwargs = {}
    for key, value in data.items():
        where = f"{path}.{key}" if path else key
        if key not in names:
            raise SceneError(f"unknown field {where} (allowed: {', '.join(sorted(names))})", where)
        if cls is Scene and key == "pins":
            if not isinstance(value, list):
                raise SceneError("pins must be an array of tables ([[pins]])", "pins")
            value = [_build(PinSpec, item, f"pins[{i}]") for i, item in enumerate(value)]
        elif cls is Scene and key in SECTIONS:
            value = _build(SECTIONS[key], value, where)
        elif (cls, key) in _NESTED:
            value = _build(_NESTED[cls, key], value, where)
        kwargs[key] = value
    return cls(**kwargs)


def _prune(value):
    if isinstance(value, dict):
        return {k: _prune(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_prune(v) for v in value]
    return value


def _toml_value(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"cannot write {value!r} to TOML")


def _to_toml(data):
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, (dict, list)) or
             (isinstance(v, list) and k != "pins")]

    def table(name, body):
        lines.extend(["", f"[{name}]"])
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in body.items() if not isinstance(v, dict))
        for k, v in body.items():
            if isinstance(v, dict):
                table(f"{name}.{k}", v)

    for key, value in data.items():
        if isinstance(value, dict):
            table(key, value)
        elif key == "pins":
            for pin in value:
                lines.extend(["", "[[pins]]"] + [f"{k} = {_toml_value(v)}" for k, v in pin.items()])
    return "\n".join(lines) + "\n"


_HEADER = re.compile(r"^\s*(\[\[?)\s*([^\]]+?)\s*\]\]?")
_KEY = re.compile(r"^\s*([A-Za-z0-9_\-.\"' ]+?)\s*=")


def _split_path(path):
    parts = []
    for piece in path.split("."):
        m = re.fullmatch(r"(.+)\[(\d+)\]", piece)
        parts.extend([m.group(1), int(m.group(2))] if m else [piece])
    return parts


def _find_line(text, path):
    """1-based line of the TOML key (or the deepest enclosing table) of a dotted ``path``."""
    target = _split_path(path)
    table, counts, best, best_len = [], {}, None, 0
    for number, line in enumerate(text.splitlines(), 1):
        header = _HEADER.match(line)
        if header:
            keys = [k.strip().strip("\"'") for k in header.group(2).split(".")]
            if header.group(1) == "[[":
                counts[tuple(keys)] = counts.get(tuple(keys), -1) + 1
                keys = keys + [counts[tuple(keys)]]
            table, here = keys, keys
        else:
            key = _KEY.match(line)
            if not key:
                continue
            here = table + [k.strip().strip("\"'") for k in key.group(1).split(".")]
        common = 0
        while common < min(len(here), len(target)) and here[common] == target[common]:
            common += 1
        if common == len(here) and common > best_len:
            best, best_len = number, common
    return best


def load_scene(path):
    """Read a scene TOML file (errors name the file, the line and the dotted field)."""
    with open(path, "rb") as f:
        raw = f.read()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SceneError(f"{path}: not UTF-8 text ({exc})") from None
    return Scene.from_toml(text, source=str(path))


# ---------------------------------------------------------------------- running
@dataclass
class SceneRun:
    """One run of a scene: its N, protocol leg, the recorded steps and the final state."""

    n: int
    leg: str
    result: SweepResult
    atoms: object
    files: list


def _paths(scene, n, leg, outdir):
    out = {}
    for key in ("h5", "traj", "plot", "local"):
        value = getattr(scene.outputs, key)
        if value is None:
            out[key] = None
            continue
        value = value.format(name=scene.name, n=n)
        if scene.protocol.kind == "cycle":
            root, ext = os.path.splitext(value)
            value = f"{root}-{leg}{ext}"
        out[key] = value if outdir is None or os.path.isabs(value) else os.path.join(outdir, value)
    return out


def gallery_path(scene, outdir=None):
    """The scene's ``outputs.gallery`` with ``{name}`` filled in (under ``outdir`` if relative), or None."""
    value = scene.outputs.gallery
    if value is None:
        return None
    value = value.format(name=scene.name)
    return value if outdir is None or os.path.isabs(value) else os.path.join(outdir, value)


def final_states(runs):
    """The last recorded state of each N of a scene's ``runs`` (:func:`run_scene`; a cycle's last leg),
    for :func:`ase_bubbles.plotting.gallery_figure`: positions, diameters, L, axis (D) and a label —
    the chain's name (:func:`ase_bubbles.local_structure.chain_name`: a zipper between doublet ends,
    which the classifier calls inhomogeneous, is named a zipper) and its number of spheres with four
    contacts or more (caps included)."""
    from .local_structure import chain_name

    last = {run.n: run for run in runs}
    states = []
    for n, run in sorted(last.items()):
        data, attrs = run.result.data, run.result.attrs
        local = data["local_structure"][-1]
        four = int((np.asarray(data["contacts"][-1]) >= 4).sum())
        name = chain_name(data["structure"][-1], local)
        count = f" ({four} sphere{'s' if four > 1 else ''} with four contacts)" if four else ""
        states.append({"positions": data["positions"][-1], "diameters": attrs["diameters"],
                       "length": float(data["length"][-1]), "axis": attrs["axis"], "name": name,
                       "label": name + count})
    return states


def _relax_at_rest(atoms, settings, observer=None):
    """Relax at the current L as the sweep does per step (:func:`ase_bubbles.protocol.relaxation.relax_with_fallback`:
    the optimiser, then its fallbacks in turn — a free fall under gravity stalls Newton and gives BFGS a
    zero curvature, while FIRE settles it); ``observer(atoms)`` is called after every optimiser step
    (a progress bar)."""
    result, value = relax_with_fallback(atoms, settings, observer=observer)
    if not result.converged:
        warnings.warn(f"relaxation at L = {cap_separation(atoms):.6g} D did not converge ({result.reason})",
                      RuntimeWarning, stacklevel=3)
    return result, value


@contextmanager
def _relax_bar(progress, n, settings):
    """A tqdm bar over optimiser steps, as an observer (None without progress): the total is the
    optimiser's ``settings.max_steps`` (a fallback optimiser counts on), the postfix the largest force
    against its target ``settings.fmax``."""
    if not progress:
        yield None
        return
    from tqdm.auto import tqdm

    from .protocol.optimize import largest_force

    with tqdm(desc=f"relax N={n}", total=settings.max_steps, unit="step", disable=None) as bar:
        def observer(atoms):
            bar.update()
            if bar.n % 100 == 1:
                bar.set_postfix_str(f"max force {largest_force(atoms.get_forces()):.2e} -> fmax {settings.fmax:.1e}")

        yield observer


def _record_state(atoms, result, value, attrs, paths, pictures=()):
    """Write one relaxed state in the sweep's formats (HDF5 schema of :mod:`ase_bubbles.storage`),
    and its ``pictures`` (``(path, draw)``, see :class:`~ase_bubbles.storage.SweepRecorder`)."""
    info = {"model": attrs["model"], "k": attrs["k"], "parameters": json.dumps(attrs["parameters"]),
            "diameters": attrs["diameters"], "axis": attrs["axis"], "scene": json.dumps(attrs["scene"])}
    row, frame = recorded_state(atoms, cap_separation(atoms), result, value, info)
    recorder = SweepRecorder(paths["h5"], paths["traj"],
                             {k: v for k, v in attrs.items() if k != "parameters"}, checkpoint_seconds=math.inf,
                             pictures=pictures)
    recorder.append(row, frame)
    recorder.write(complete=True)
    return SweepResult(recorder.arrays(), {**recorder.attrs, "complete": True}, recorder.frames)


def _state_attrs(atoms, scene):
    """Root attributes of a relaxed state's HDF5 file, as a sweep writes them, plus the scene."""
    return {**system_attributes(atoms), "parameters": dict(atoms.calc.parameters),
            **{f"protocol_{k}": v for k, v in asdict(scene.protocol).items() if v is not None},
            "scene": scene.to_dict()}


def _legs(protocol, start):
    """The legs of a protocol: (name, final L in D) — a cycle expands back to ``start``."""
    return {"relax": [("relax", None)], "compress": [("compress", protocol.to)], "expand": [("expand", protocol.to)],
            "cycle": [("compress", protocol.to), ("expand", start)], "spin": [("spin", protocol.to)]}[protocol.kind]


def run_scene(scene, outdir=None, progress=False, overwrite=False):
    """Run every N of ``scene`` with its protocol; write the outputs it names.

    Parameters
    ----------
    scene : Scene
    outdir : str, optional
        Folder for the scene's relative output paths (created; default: the working directory);
        a path that is a file is refused before any work.
    progress : bool
        tqdm progress bar of the sweeps.
    overwrite : bool
        Replace existing output files (each only by its finished run).  Without it
        an existing output is refused before any work, as are two outputs naming the
        same file and a folder that cannot be written.

    Returns
    -------
    list of SceneRun
        One per N (two per N for a cycle), in order.
    """
    p = scene.protocol
    settings = p.sweep_settings()
    runs = []
    if outdir is not None:
        make_folder("outdir", outdir)
    names = [leg for leg, _ in _legs(p, None)]
    gallery = gallery_path(scene, outdir)
    check_outputs({**{f"outputs.{key} (N = {n}, {leg})": path for n in scene.bubbles.sizes() for leg in names
                      for key, path in _paths(scene, n, leg, outdir).items()}, "outputs.gallery": gallery},
                  overwrite=overwrite, images=[f"outputs.{key} (N = {n}, {leg})" for key in ("plot", "local")
                                               for n in scene.bubbles.sizes() for leg in names] + ["outputs.gallery"])
    outputs = [path for n in scene.bubbles.sizes() for leg in names for path in _paths(scene, n, leg, outdir).values()]
    sizes = list(scene.bubbles.sizes())
    with output_lock(*outputs, gallery), _chain_bar(progress and len(sizes) > 1, scene.name, len(sizes)) as chains:
        for count, n in enumerate(sizes, 1):
            if chains is not None:
                chains.set_description(f"scene {scene.name}: chain {count} of {len(sizes)} (N = {n})")
            atoms = scene.build(n)
            for leg, to in _legs(p, cap_separation(atoms)):
                paths = _paths(scene, n, leg, outdir)
                pictures = _pictures(paths, atoms)
                if leg == "relax":
                    with _relax_bar(progress, n, settings) as observer:
                        relaxed = _relax_at_rest(atoms, settings, observer)
                    result = _record_state(atoms, *relaxed, _state_attrs(atoms, scene), paths, pictures)
                else:
                    if leg == "spin":  # at caps.length after a compression from just touching (not recorded)
                        compress_first(atoms, cap_separation(atoms), settings)
                    # a spin's ratios as trap constants (the ratio times the model's stiffness)
                    unit = atoms.calc.parameters.get("k_b", atoms.calc.parameters.get("gamma", 1.0)) \
                        if leg == "spin" else 1.0
                    result = sweep(atoms, to=to * unit, step=p.step * unit, settings=settings, h5=paths["h5"],
                                   traj=paths["traj"], pictures=pictures, overwrite=True, progress=progress,
                                   extra_attrs={"scene": scene.to_dict(), "scene_leg": leg},
                                   vary="k" if leg == "spin" else "L")
                runs.append(SceneRun(n, leg, result, atoms.copy(), [v for v in paths.values() if v]))
            if chains is not None:
                chains.update()
        if gallery is not None:
            from .plotting import plot_gallery

            plot_gallery(final_states(runs), gallery, title=f"scene '{scene.name}': the final state of every N")
    return runs


@contextmanager
def _chain_bar(show, name, total):
    """A tqdm bar over the chains of a scene with several sizes ('chain k of K'), or None."""
    if not show:
        yield None
        return
    from tqdm.auto import tqdm

    with tqdm(total=total, desc=f"scene {name}", unit="chain", disable=None) as bar:
        yield bar


def _pictures(paths, atoms):
    """The pictures of one leg, ``(path, draw(data, attrs, path))``, drawn before its HDF5 file is
    marked complete: :func:`plot_result` and the local structure
    (:func:`ase_bubbles.plotting.plot_local_structure`)."""
    def draw(data, attrs, path):
        plot_result(SweepResult(data, attrs, []), atoms, path)

    def local(data, attrs, path):
        from .plotting import plot_local_structure

        plot_local_structure(data, attrs, path)

    return [(paths["plot"], draw), (paths["local"], local)]


def plot_result(result, atoms, path):
    """A sweep's picture (:func:`ase_bubbles.plotting.plot_sweep`), or, for one relaxed state,
    side views (:func:`ase_bubbles.plotting.plot_state`) with the caps and the cylinder wall;
    both titled with the scene's name."""
    from .plotting import model_title, plot_state, plot_sweep

    if len(result.data["length"]) > 1:
        return plot_sweep(result.data, result.attrs, path)
    planes = atoms.calc.wall_planes(atoms)
    return plot_state(atoms.positions, bubble_diameters(atoms), cap_separation(atoms), path, axis=cell_axis(atoms),
                      title=f"{model_title(result.attrs)}: {result.data['structure'][0]}",
                      planes=None if planes is None else planes[0],
                      cylinder_diameter=atoms.calc.parameters.get("cylinder_diameter"))
