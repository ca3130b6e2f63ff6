"""ASE calculators of ase_bubbles, registered with ASE under their names."""

from ase.calculators.calculator import external_calculators, register_calculator_class

from .morsewitten import MorseWitten, MorseWittenFailed, ModelValidityWarning
from .softspheres import SoftSpheres

#: ASE registration names (never ASE's own, e.g. not ``morse``).
CALCULATORS = {"soft_spheres": SoftSpheres, "morse_witten": MorseWitten}
#: The project's short model names, as used by the CLI and the HDF5 ``model`` attribute.
MODELS = {"soft": SoftSpheres, "mw": MorseWitten}


def register():
    """Register every calculator with ASE (idempotent; never under ASE's own names)."""
    for name, cls in CALCULATORS.items():
        if name not in external_calculators:
            register_calculator_class(name, cls)


register()
