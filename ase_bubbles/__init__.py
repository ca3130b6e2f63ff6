"""ase_bubbles: confined lines of bubbles and soft spheres as an ASE plugin.

Units: lengths in bubble diameters D; forces in k_b·D (soft spheres) or γD
(Morse–Witten); energies in k_b·D² or γD².  See :mod:`ase_bubbles.units`.
"""

__version__ = "0.1.0"
