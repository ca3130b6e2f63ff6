"""ASE calculators of ase_bubbles, registered with ASE under their names (:mod:`ase_bubbles.plugin`).

The classes are imported on first use (module ``__getattr__``, PEP 562): importing this package
imports neither the kernels nor scipy, so the command line's ``--help`` stays fast.
"""

from importlib import import_module

#: The project's short model names, as used by the CLI and the HDF5 ``model`` attribute, with the
#: calculator class of each (:data:`MODELS` holds the classes).
MODEL_CLASSES = {"soft": "SoftSpheres", "mw": "MorseWitten"}
#: ASE registration names (never ASE's own, e.g. not ``morse``), with the class of each
#: (:data:`CALCULATORS` holds the classes).
ASE_NAMES = {"soft_spheres": "SoftSpheres", "morse_witten": "MorseWitten"}
#: The module of each class (imported at the first access to the class).
_MODULES = {"MorseWitten": "morsewitten", "MorseWittenFailed": "morsewitten",
            "ModelValidityWarning": "morsewitten", "SoftSpheres": "softspheres"}


def __getattr__(name):
    if name in _MODULES:
        value = getattr(import_module(f".{_MODULES[name]}", __name__), name)
    elif name in ("MODELS", "CALCULATORS"):  # short model name or ASE name -> class
        value = {key: __getattr__(cls) for key, cls in (MODEL_CLASSES if name == "MODELS" else ASE_NAMES).items()}
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


__all__ = ["MorseWitten", "MorseWittenFailed", "ModelValidityWarning", "SoftSpheres", "MODELS", "CALCULATORS"]
