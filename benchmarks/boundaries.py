"""CPU time of every boundary of the MW N = 10 diagram as a curve, against the sampled diagram itself.

The sampled diagram (k/γ = 0.05:0.8:0.05, 16 columns, L 10 -> 2.8, ΔL = 0.05, transitions to
0.002 D and bifurcations to 1e-6 D, as ``benchmarks/branch_diagram.py`` without branches and
cycle) is computed in this process (one thread: ``time.process_time`` counts all of it), then
:func:`ase_bubbles.protocol.boundaries.boundary_curves` continues each distinct fold and
pitchfork in (L, k) over the same k range.  Prints the machine, both CPU times, the curves
(kind, points, ends) and, for every column's bifurcation on a curve, the largest |L_curve −
L_located|.  Usage: ``python benchmarks/boundaries.py [--diagram file.h5] [--k 0.05:0.8:0.05]``
(an existing ``--diagram`` file is reused: then only the curves are timed).
Units: lengths in D, k as k/γ.
"""

import argparse
import concurrent.futures as cf
import os
import time
import warnings

import numpy as np

from _common import machine

from ase_bubbles.protocol.boundaries import CONTACT_MATCH, boundary_curves, column_check, write_boundaries
from ase_bubbles.protocol.diagram import diagram, parse_range, read_diagram


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--k", default="0.05:0.8:0.05")
    parser.add_argument("--n", type=int, default=10)
    parser.add_argument("--to", type=float, default=2.8)
    parser.add_argument("--diagram", default="boundaries_diagram.h5")
    args = parser.parse_args()
    print(machine())
    ks = parse_range(args.k)
    if not os.path.exists(args.diagram):
        t0 = time.process_time()
        with cf.ThreadPoolExecutor(max_workers=1) as pool:
            diagram("mw", args.n, ks, to=args.to, step=0.05, transition_tol=0.002, bifurcation_tol=1e-6,
                    out=args.diagram, executor=pool)
        print(f"sampled diagram (MW N = {args.n}, k/γ = {args.k}, {len(ks)} columns, bifurcations): "
              f"{time.process_time() - t0:.1f} s CPU")
    diag = read_diagram(args.diagram)
    count = sum(len(c.data.get("bifurcation_length", [])) for c in diag.columns)
    t0 = time.process_time()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        curves = boundary_curves(diag)
    cpu = time.process_time() - t0
    write_boundaries(args.diagram, curves)
    for w in caught:
        print("warning:", w.message)
    matched = sum(len(c.matches) for c in curves)
    worst = max((abs(a - b) for c in curves for _, a, b in c.matches), default=np.nan)
    print(f"boundaries: {len(curves)} curves through {matched} of the {count} located bifurcations, "
          f"{time.process_time() - t0:.1f} s CPU ({cpu:.1f} s in boundary_curves); "
          f"largest |L_curve - L_located| at the columns {worst:.2e} D")
    for i, c in enumerate(curves):
        ends = "; ".join(f"{e.name} (L = {e.length:.6f}, k = {e.k:.6g})" for e in c.ends)
        print(f"{i:3d} {c.kind:9s} {c.pair or ''} {c.before} -> {c.after}: {len(c.ks)} points, L {c.lengths.min():.4f}-"
              f"{c.lengths.max():.4f}, k {c.ks.min():.4f}-{c.ks.max():.4f}, {len(c.matches)} columns, "
              f"{len(c.events)} events; ends: {ends}")
    # the "every sampled column" check: each column's fold, pitchfork and transition against the curves
    rows = column_check(curves, diag)
    print("| event | columns' events | on a curve of its kind to 1e-6 D | on a contact curve to 2e-3 D | "
          "within 2e-3 D of any curve | none |")
    print("|---|---:|---:|---:|---:|---:|")
    for what in ("pitchfork", "fold", "transition"):
        mine = [r for r in rows if r[1] == what]
        exact = sum(1 for r in mine if r[3] == what and r[4] <= 1e-6)
        contact = sum(1 for r in mine if r[3] == "contact" and r[4] <= CONTACT_MATCH)
        near = sum(1 for r in mine if r[4] <= CONTACT_MATCH)
        print(f"| {what} | {len(mine)} | {exact} | {contact} | {near} | {sum(1 for r in mine if r[4] > CONTACT_MATCH)} |")


if __name__ == "__main__":
    main()
