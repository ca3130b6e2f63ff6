"""Units and conventions used throughout ase_bubbles.

Lengths are in bubble diameters D, so positions and the cap separation L read
directly as L/D.  Forces are in k_b·D (soft spheres) or γD (Morse–Witten);
energies in k_b·D² or γD².  The trap constant is the paper's dimensionless
ratio k/k_b (soft spheres) or k/γ (Morse–Witten).

The Morse–Witten formulas are written, as in the literature, in units of the
radius R = D/2 with forces in γR and energies in γR²; the kernels in
:mod:`ase_bubbles.kernels` use those units and the calculators convert at
their boundary with the factors below.
"""

#: Bubble radius in units of the diameter D.
RADIUS = 0.5
#: Multiply a length in R by this to get it in D.
R_TO_D = 0.5
#: Multiply a force in γR by this to get it in γD.
FORCE_R_TO_D = 0.5
#: Multiply an energy in γR² by this to get it in γD².
ENERGY_R_TO_D = 0.25

LENGTH_UNIT = "D (bubble diameter)"
FORCE_UNIT = {"soft": "k_b*D", "mw": "gamma*D"}
ENERGY_UNIT = {"soft": "k_b*D^2", "mw": "gamma*D^2"}
