"""One call from (model, N, k/γ) to a ready chain: bubbles, calculator, trap.

Units: lengths in D; ``k`` is the paper's dimensionless trap ratio k/k_b (soft
spheres) or k/γ (Morse–Witten).
"""

from .calculators import MODELS
from .caps import cell_axis
from .chain import make_chain
from .trap import RadialConfinement, record_trap
from .validation import check_choice, check_number

#: Default amplitude (D) of the seeded symmetry-breaking perturbation of a new chain.
DEFAULT_PERTURBATION = 1e-6


def model_name(calc):
    """The project's short name ('soft', 'mw') of a calculator instance."""
    for name, cls in MODELS.items():
        if isinstance(calc, cls):
            return name
    return type(calc).__name__


def make_system(model, n, k, length=None, perturbation=DEFAULT_PERTURBATION, seed=0, diameters=None, **params):
    """A chain of ``n`` bubbles with the model's calculator and the radial trap attached.

    Parameters
    ----------
    model : {'soft', 'mw'}
        Soft spheres or Morse–Witten bubbles.
    n : int
        Number of bubbles (≥ 1).
    k : float
        Trap ratio k/k_b or k/γ (≥ 0).  The trap constant is ``k`` times the
        model's stiffness unit (k_b or γ).
    length : float, optional
        Cap separation L in D (default: just touching, the sum of the diameters).
    perturbation, seed :
        Seeded transverse perturbation (D) of the straight chain.
    diameters : sequence of float, optional
        Bubble diameters in D (soft spheres only).
    **params :
        Calculator parameters (e.g. ``k_b``, ``law`` for soft spheres; ``cylinder_diameter``
        in D must exceed the largest bubble diameter).

    The trap is also recorded in ``atoms.info['trap']``
    (:func:`ase_bubbles.trap.record_trap`), which extxyz keeps.
    """
    check_choice("model", model, tuple(MODELS))
    k = check_number("k (trap ratio k/k_b or k/γ)", k, low=0.0)
    calc = MODELS[model](**params)
    atoms = make_chain(n, length=length, diameters=diameters, perturbation=perturbation, seed=seed)
    atoms.calc = calc
    calc.cylinder(atoms)  # a cylinder_diameter not wider than the largest bubble: refused before any work
    unit = calc.parameters.get("k_b", calc.parameters.get("gamma", 1.0))
    atoms.set_constraint(RadialConfinement(k * unit, axis=cell_axis(atoms)))
    record_trap(atoms)  # also in info, for formats that keep no constraint (extxyz)
    return atoms
