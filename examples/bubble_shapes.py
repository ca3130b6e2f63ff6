"""A Figure-2-like picture: Morse–Witten bubble shapes of a 12-bubble chain at k/γ = 0.75.

    python examples/bubble_shapes.py [outdir]

Compresses 12 Morse–Witten bubbles (k/γ = 0.75) from L = 12 to 3.35 D, then draws the bubbles
at L = 3.75 D (the paper: Boerdijk spiral) and L = 3.35 D (3-3-0) from the theory's own shapes,
and writes them as Wavefront OBJ files (Blender, ParaView) and one PNG.  Lengths in D.
"""

import os
import sys
import warnings

import numpy as np

from ase_bubbles.calculators import ModelValidityWarning
from ase_bubbles.caps import cell_axis, set_cap_separation
from ase_bubbles.shapes import chain_meshes, plot_meshes, write_obj
from ase_bubbles.structures import classify
from ase_bubbles.protocol.sweep import sweep
from ase_bubbles.protocol.relaxation import relax
from ase_bubbles.system import make_system

outdir = sys.argv[1] if len(sys.argv) > 1 else "out"
os.makedirs(outdir, exist_ok=True)
atoms = make_system("mw", 12, 0.75)
with warnings.catch_warnings():
    warnings.simplefilter("ignore", ModelValidityWarning)
    result = sweep(atoms, to=3.35, step=0.05, progress=True, h5=os.path.join(outdir, "n12_k0.75.h5"), overwrite=True)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

fig = plt.figure(figsize=(7, 7))
for panel, target in enumerate((3.75, 3.35)):
    s = int(np.argmin(np.abs(result.length - target)))
    atoms.positions = result.positions[s]
    set_cap_separation(atoms, result.length[s])
    relax(atoms, fmax=1e-8)
    label = classify(atoms.positions, L=result.length[s], contacts=atoms.calc.results["contact_pairs"]).label
    meshes = chain_meshes(atoms, resolution=2500)
    write_obj(os.path.join(outdir, f"bubbles_L{result.length[s]:.2f}.obj"), meshes)
    ax = fig.add_subplot(1, 2, panel + 1, projection="3d")
    plot_meshes(meshes, ax=ax, length=result.length[s], axis=cell_axis(atoms))
    ax.set_title(f"L/D = {result.length[s]:.2f}: {label}")
path = os.path.join(outdir, "figure2.png")
fig.savefig(path, dpi=130, bbox_inches="tight")
print(f"wrote {path}")
