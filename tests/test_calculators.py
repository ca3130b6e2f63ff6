"""The ASE contract of both calculators: properties by name, one contact-pairs key, names and files."""

import numpy as np
import pytest
from ase.calculators.calculator import get_calculator_class

from ase_bubbles import MorseWitten, SoftSpheres, make_system
from ase_bubbles.caps import compress_to

CLASSES = {"soft": SoftSpheres, "mw": MorseWitten}


def compressed(model):
    atoms = make_system(model, 6, 0.4, perturbation=0.05, seed=1)
    compress_to(atoms, 5.8)
    return atoms


@pytest.mark.parametrize("model", ["soft", "mw"])
@pytest.mark.parametrize("name", ["cap_forces", "contacts", "contact_pairs"])
def test_extra_results_are_properties_ase_computes_on_request(model, name):
    atoms = compressed(model)
    assert name in atoms.calc.implemented_properties
    value = atoms.calc.get_property(name, atoms)          # no force call before: computed on request
    assert "forces" in atoms.calc.results and np.array_equal(value, atoms.calc.results[name])


@pytest.mark.parametrize("model", ["soft", "mw"])
def test_contact_pairs_agree_with_contact_numbers(model):
    """Counting the ends of every listed contact, plus the cap contacts from the geometry for soft
    spheres (which list bubble pairs only), gives ``contacts`` bubble by bubble."""
    atoms = compressed(model)
    pairs = atoms.calc.get_property("contact_pairs", atoms)
    contacts = atoms.calc.get_property("contacts", atoms)
    n = len(atoms)
    bubbles = pairs[pairs[:, 1] >= 0]
    counted = np.bincount(bubbles.ravel(), minlength=n)
    if model == "mw":
        counted += np.bincount(pairs[pairs[:, 1] < 0, 0], minlength=n)
        assert set(pairs[pairs[:, 1] < 0, 1].tolist()) == {-1, -2}   # both caps loaded, labelled −1, −2
    else:
        assert np.all(bubbles[:, 0] < bubbles[:, 1])
        z, L = atoms.positions[:, 2], atoms.cell[2, 2]
        counted += (z < 0.5).astype(int) + (z > L - 0.5).astype(int)
    np.testing.assert_array_equal(counted, contacts)
    assert contacts.sum() >= 2 * (n - 1) + 2                  # compressed: a chain of contacts at least


@pytest.mark.parametrize("model, ase_name", [("soft", "soft_spheres"), ("mw", "morse_witten")])
def test_name_is_the_ase_registration_and_todict_keeps_every_parameter(model, ase_name):
    calc = CLASSES[model]()
    assert calc.name == ase_name and get_calculator_class(ase_name) is CLASSES[model]
    assert calc.todict() == dict(calc.parameters) and set(calc.todict()) == set(calc.default_parameters)
    rebuilt = get_calculator_class(calc.name)(**calc.todict())
    assert rebuilt.parameters == calc.parameters
