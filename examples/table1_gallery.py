"""The source paper's Table 1 gallery: one picture per structure.

    python examples/table1_gallery.py [outdir]

Morse–Witten bubbles, N = 10, k/γ = 0.4 (the paper's Table 1 images), compressed from L = 10
to 2.8 D in steps of 0.05 D; for each structure label the first step that shows it is drawn with
the theory's bubble shapes.  The twisted zipper comes, as in the paper, from soft spheres at
k/k_b = 0.1 (drawn as spheres).  Writes table1_gallery.png.  Lengths in D.
"""

import os
import sys
import warnings

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ase_bubbles.calculators import ModelValidityWarning  # noqa: E402
from ase_bubbles.caps import set_cap_separation  # noqa: E402
from ase_bubbles.shapes import bubble_mesh, chain_meshes, plot_meshes  # noqa: E402
from ase_bubbles.protocol.sweep import sweep  # noqa: E402
from ase_bubbles.system import make_system  # noqa: E402

outdir = sys.argv[1] if len(sys.argv) > 1 else "out"
os.makedirs(outdir, exist_ok=True)


def first_of_each(model, k):
    atoms = make_system(model, 10, k)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelValidityWarning)
        result = sweep(atoms, to=2.8, step=0.05, progress=True)
    picks = {}
    for s, label in enumerate(result.structure):
        if label != "inhomogeneous" and label not in picks:
            picks[label] = s
    return atoms, result, picks


panels = []
atoms, result, picks = first_of_each("mw", 0.4)
for label, s in picks.items():
    atoms.positions = result.positions[s]
    set_cap_separation(atoms, result.length[s])
    panels.append((f"{label}\nL/D = {result.length[s]:.2f} (MW, k/γ = 0.4)", chain_meshes(atoms, resolution=1500)))
soft, soft_result, soft_picks = first_of_each("soft", 0.1)
if "twisted zipper" in soft_picks and "twisted zipper" not in picks:
    s = soft_picks["twisted zipper"]
    meshes = [bubble_mesh(p, np.zeros((0, 3)), [], [], resolution=800) for p in soft_result.positions[s]]
    panels.append((f"twisted zipper\nL/D = {soft_result.length[s]:.2f} (soft, k/k_b = 0.1)", meshes))

columns = (len(panels) + 1) // 2
fig = plt.figure(figsize=(3.2 * columns, 7.4))
for i, (title, meshes) in enumerate(panels):
    ax = fig.add_subplot(2, columns, i + 1, projection="3d")
    plot_meshes(meshes, ax=ax, elev=10, scale=1.0 if i == 0 else 0)  # one scale bar: the scales are equal
    ax.set_title(title, fontsize=9)
path = os.path.join(outdir, "table1_gallery.png")
fig.savefig(path, dpi=110, bbox_inches="tight")
print(f"wrote {path}")
