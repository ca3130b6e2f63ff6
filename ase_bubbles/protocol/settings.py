"""The settings of a sweep, validated once: :class:`SweepSettings`.

One frozen dataclass holds every option of the quasi-static protocol that is
not the range of L itself — the relaxation at one L (force tolerance,
optimiser, step budget, stability test and its tolerance) and the sweep
around it (sub-step refinement, failure policy, transition location, adaptive
steps).  It is built, and checked, in one place: :func:`ase_bubbles.protocol.sweep.sweep`,
:func:`ase_bubbles.protocol.diagram.diagram`, the CLI and the scenes' ``[protocol]`` all
construct one and pass it on, so a bad value is refused with the same message
(naming the parameter and its allowed range) before any work, wherever it
comes from.

Units: lengths in D, forces in k_b·D or γD; ``stability_tol`` is dimensionless
(relative to the system's stiffness, :mod:`ase_bubbles.protocol.relaxation`).
"""

from dataclasses import asdict, dataclass, field, fields, replace

from ..validation import check_choice, check_int, check_number, check_sweep_size
from .symmetry import SYMMETRY_TOL

#: Optimiser names accepted by :func:`ase_bubbles.protocol.relaxation.relax` and the sweeps (the keys of
#: :data:`ase_bubbles.protocol.relaxation.OPTIMIZERS`, and 'auto': :func:`~ase_bubbles.protocol.relaxation.resolve_optimizer`).
OPTIMIZER_CHOICES = ("fire", "bfgs", "lbfgs", "newton", "trust", "auto")
#: Default optimiser: see :func:`ase_bubbles.protocol.relaxation.resolve_optimizer` and docs/accuracy_cost.md.
DEFAULT_OPTIMIZER = "auto"
#: Default force tolerance (force unit): well below the smallest forces of interest.
DEFAULT_FMAX = 1e-6
#: Default optimiser steps per relaxation attempt.
DEFAULT_MAX_STEPS = 5000
#: Default relative stability tolerance ε: a state is a saddle if Re λ_min < −ε s
#: (:mod:`ase_bubbles.protocol.relaxation`).
DEFAULT_STABILITY_TOL = 1e-6
#: Default number of saddles a relaxation leaves before it gives up.
DEFAULT_MAX_KICKS = 6
#: Largest relative stability tolerance accepted: beyond, saddles with |λ| of 10 % of the stiffest
#: coordinate's stiffness would pass as stable.
MAX_STABILITY_TOL = 0.1
#: Largest symmetry tolerance accepted (D): beyond, states that differ visibly from their images would
#: be made symmetric.
MAX_SYMMETRY_TOL = 1e-3


#: Smallest force tolerance accepted (force unit): the round-off floor of the forces (≈ 100 machine
#: epsilons of a unit force) — a relaxation cannot reach a tolerance below it and would run for ever.
MIN_FMAX = 1e-14
#: Smallest length tolerance accepted (D) for transitions, bifurcations and adaptive steps: ~1e4 machine
#: epsilons of a chain of tens of D; a bisection below it never ends.
MIN_LENGTH_TOL = 1e-10


def _optional_length(name, value, high=None):
    if value is None:
        return None
    if high is None:  # on construction; the floor is checked with the step (check_step), after the step itself
        return check_number(f"{name} (D)", value, low=0.0, low_open=True)
    return check_number(f"{name} (D)", value, low=MIN_LENGTH_TOL, high=high)


def _boolean(name, value):
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return value


def check_setting(name, value):
    """Check one setting by name (the fields of :class:`SweepSettings`); return it normalised.

    Raises ``ValueError`` naming the parameter and its allowed range.  The
    range-dependent bounds (``transition_tol``, ``min_step``, ``bifurcation_tol`` ≤ step) are
    checked by :meth:`SweepSettings.check_step`.
    """
    if name == "fmax":
        return check_number("fmax (force tolerance, k_b*D or gamma*D)", value, low=MIN_FMAX)
    if name == "optimizer":
        return check_choice("optimizer", value, OPTIMIZER_CHOICES)
    if name == "max_steps":
        return check_int("max_steps (optimiser steps per relaxation)", value, low=1)
    if name == "stability":
        return _boolean("stability", value)
    if name == "stability_tol":
        return check_number("stability_tol (relative to the stiffness scale)", value, low=0.0,
                            high=MAX_STABILITY_TOL)
    if name == "symmetry_tol":
        return check_number("symmetry_tol (D; 0: symmetry not imposed)", value, low=0.0, high=MAX_SYMMETRY_TOL)
    if name == "max_kicks":
        return check_int("max_kicks (saddles left per relaxation)", value, low=0)
    if name == "refine":
        return check_int("refine (levels of sub-step halving)", value, low=0)
    if name == "on_failure":
        return check_choice("on_failure", value, ("flag", "raise"))
    if name in ("transition_tol", "min_step", "bifurcation_tol"):
        return _optional_length(name, value)
    if name == "options":
        if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
            raise ValueError(f"options (optimiser settings) must be a dict of keyword arguments, got {value!r}")
        return dict(value)  # the names are checked against the optimiser: check_options
    if name == "classifier_params":
        from ..structures import ClassifierParams

        if value is not None and not isinstance(value, ClassifierParams):
            raise ValueError(f"classifier_params must be an ase_bubbles.structures.ClassifierParams, got {value!r}")
        return value
    raise ValueError(f"unknown sweep setting {name!r} (allowed: {', '.join(f.name for f in fields(SweepSettings))})")


@dataclass(frozen=True)
class SweepSettings:
    """Options of a quasi-static sweep and of each relaxation in it (validated on construction).

    Attributes
    ----------
    fmax : float
        Force tolerance of each relaxation (k_b·D or γD), ≥ :data:`MIN_FMAX` = 1e-14.
    optimizer : {'auto', 'trust', 'newton', 'fire', 'bfgs', 'lbfgs'}
        ASE optimiser of each relaxation (:data:`ase_bubbles.protocol.relaxation.OPTIMIZERS`);
        'auto' is :func:`ase_bubbles.protocol.relaxation.resolve_optimizer`: 'trust' for soft spheres
        up to N = 50, 'newton' elsewhere where the Jacobian is analytic or N ≤ 200, 'fire' beyond.
    max_steps : int
        Optimiser steps per relaxation attempt, ≥ 1.
    stability : bool
        Test each relaxed state with the force Jacobian's eigenvalues and leave saddles.
    stability_tol : float
        Relative stability tolerance ε in [0, 0.1]: a state is a saddle if its
        lowest eigenvalue (real part) is below −ε s, s the largest diagonal
        element of the force Jacobian (:func:`ase_bubbles.protocol.relaxation.stability_threshold`).
    symmetry_tol : float
        Tolerance (D) in [0, 1e-3] of the symmetry imposed on each relaxation: the symmetry group of
        the state a step starts from, found to this tolerance, is kept exactly until an instability
        breaks it (:mod:`ase_bubbles.protocol.default_path`); 0: not imposed.
    max_kicks : int
        Saddles left per relaxation before it is reported unconverged, ≥ 0.
    refine : int
        Levels of sub-step halving tried when a step does not converge, ≥ 0.
    on_failure : {'flag', 'raise'}
        A step that still does not converge is recorded unconverged with a
        warning, or stops the sweep with :class:`ase_bubbles.protocol.sweep.SweepError`.
    transition_tol : float or None
        Locate every change of structure to this bracket (D, 0 < tol ≤ step); None: not located.
    min_step : float or None
        Adaptive stepping down to this step (D, 0 < min_step ≤ step); None: fixed steps.
    bifurcation_tol : float or None
        Locate every loss of stability to this bracket (D, 0 < tol ≤ step) by root finding on the
        lowest eigenvalue (:mod:`ase_bubbles.protocol.bifurcations`); None: not located.
    classifier_params : ase_bubbles.structures.ClassifierParams or None
        Thresholds of the structure classifier (None: its defaults).
    options : dict
        Overrides of the chosen optimiser's settings (e.g. ``maxstep`` in D).
    """

    fmax: float = DEFAULT_FMAX
    optimizer: str = DEFAULT_OPTIMIZER
    max_steps: int = DEFAULT_MAX_STEPS
    stability: bool = True
    stability_tol: float = DEFAULT_STABILITY_TOL
    symmetry_tol: float = SYMMETRY_TOL
    max_kicks: int = DEFAULT_MAX_KICKS
    refine: int = 3
    on_failure: str = "flag"
    transition_tol: float = None
    min_step: float = None
    bifurcation_tol: float = None
    classifier_params: object = None
    options: dict = field(default_factory=dict)

    def __post_init__(self):
        for f in fields(self):
            object.__setattr__(self, f.name, check_setting(f.name, getattr(self, f.name)))

    def replace(self, **changes):
        """A copy with ``changes`` (validated)."""
        return replace(self, **changes)

    def merged(self, options=None, **given):
        """A copy with every ``given`` setting that is not None, and ``options`` added to the optimiser options.

        How a function with one keyword per setting (``sweep(fmax=...)``) lets
        its explicit keywords override a settings object.
        """
        changes = {key: value for key, value in given.items() if value is not None}
        if options:
            changes["options"] = {**self.options, **options}
        return self.replace(**changes) if changes else self

    def check_step(self, step, start=None, to=None):
        """Check ``step`` (|ΔL| in D, > 0) against the settings' lengths and, given the range
        ``start`` → ``to`` (D), against the largest number of steps; return it as a float."""
        step = check_number("step (|ΔL| in D)", step, low=0.0, low_open=True)
        if start is not None and to is not None:
            check_sweep_size(start, to, step)
        for name in ("transition_tol", "min_step", "bifurcation_tol"):
            if getattr(self, name) is not None:
                _optional_length(name, getattr(self, name), high=step)
        return step

    def attributes(self, prefix="sweep_"):
        """HDF5-ready root attributes ``<prefix><name>`` (None kept as None; classifier and options left out)."""
        return {f"{prefix}{key}": value for key, value in asdict(self).items()
                if key not in ("classifier_params", "options")}


def optimizer_options(name):
    """The keyword arguments the optimiser ``name`` ('fire', 'bfgs', 'lbfgs', 'newton') takes, besides the
    atoms: its own and those of ASE's ``Optimizer`` (``logfile``, ``trajectory``, ...)."""
    import inspect

    from ase.optimize.optimize import Optimizer

    from .relaxation import OPTIMIZERS

    names = set()
    for cls in OPTIMIZERS[name][0].__mro__:
        if issubclass(cls, Optimizer) and "__init__" in vars(cls):
            names |= {p for p in inspect.signature(cls.__init__).parameters if p not in ("self", "atoms", "kwargs")}
    return sorted(names)


def check_options(name, options):
    """Refuse optimiser ``options`` that the optimiser ``name`` does not take, naming them and the allowed ones."""
    allowed = optimizer_options(name)
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"optimiser option(s) {', '.join(map(repr, unknown))} not taken by the {name!r} optimiser "
                         f"(allowed: {', '.join(allowed)})")
    return options


def as_settings(settings):
    """``settings`` if it is a :class:`SweepSettings`, the defaults for None; else a ValueError."""
    if settings is None:
        return SweepSettings()
    if not isinstance(settings, SweepSettings):
        raise ValueError(f"settings must be an ase_bubbles.protocol.settings.SweepSettings, got {settings!r}")
    return settings
