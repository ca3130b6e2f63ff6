"""Regenerate the source paper's Figure 3: MW stability diagrams for N = 10 and N = 12, with exact boundaries.

    python examples/figure3.py [outdir] [--quick] [--no-boundaries]

Each diagram: 16 values of k/γ from 0.05 to 0.8, compression from L = N to 2.8 D in steps of
0.05 D, transitions located to ±0.002 D and bifurcations to 1e-6 D, columns in parallel on all
cores; resumable (run it again after an interruption).  Then every fold, pitchfork and contact
event is continued in (L, k) (:func:`ase_bubbles.protocol.boundaries.boundary_curves`) and drawn
over the sampled diagram (pitchforks solid, folds dashed, contact events dotted).  For N = 10 the
soft-sphere transitions (k/k_b = 2 k/γ, the paper's k_b = γ/2) are overlaid for k/γ < 0.1 as
black lines, as in the paper.  Writes figure3_n10.h5/.png, figure3_n12.h5/.png and prints the
times.  Lengths in D.
"""

import os
import sys
import time
import warnings

import numpy as np

from ase_bubbles.plotting import plot_diagram
from ase_bubbles.protocol.boundaries import boundary_arrays, boundary_curves, write_boundaries
from ase_bubbles.protocol.diagram import diagram


def main():
    outdir = next((a for a in sys.argv[1:] if not a.startswith("--")), "out")
    quick = "--quick" in sys.argv
    os.makedirs(outdir, exist_ok=True)
    ks = np.round(np.arange(1, 17) * 0.05, 10) if not quick else np.array([0.1, 0.4])
    for n in (10, 12):
        t0 = time.perf_counter()
        out = os.path.join(outdir, f"figure3_n{n}.h5")
        with warnings.catch_warnings():  # brackets the bifurcation search cannot resolve are named, not errors
            warnings.filterwarnings("ignore", message="bifurcation", category=RuntimeWarning)
            mw = diagram("mw", n, ks, to=2.8, step=0.05, transition_tol=0.002, bifurcation_tol=1e-6, progress=True,
                         out=out)
        curves = None
        if "--no-boundaries" not in sys.argv:
            t1 = time.process_time()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # starts that cannot be traced are named in the log
                found = boundary_curves(mw)
            write_boundaries(out, found)
            curves = boundary_arrays(found)
            print(f"N = {n}: {len(found)} boundary curves in {time.process_time() - t1:.0f} s CPU")
        overlay = None
        if n == 10:
            overlay = diagram("soft", n, [0.04, 0.08, 0.12, 0.16], to=2.8, step=0.05, transition_tol=0.002,
                              progress=True, out=os.path.join(outdir, "figure3_n10_soft.h5"))
        path = plot_diagram(mw, os.path.join(outdir, f"figure3_n{n}.png"), overlay=overlay, boundaries=curves)
        print(f"N = {n}: {len(mw.columns)} columns in {time.perf_counter() - t0:.0f} s on {os.cpu_count()} cores "
              f"-> {path}")


if __name__ == "__main__":  # the diagram's process pool re-imports this file in each worker
    main()
