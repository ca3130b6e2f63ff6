"""The MW N = 10 stability diagram with every protocol feature: transitions, bifurcations, branches, --cycle.

Prints a markdown table (wall time of the plain diagram and of the full one, the counts
found) with the machine and its load (``os.getloadavg``): on a shared machine the times
scale with the load.  Usage: ``python benchmarks/branch_diagram.py [--workers 2] [--out full.h5]``.
Units: lengths in D, k as k/γ.
"""

import argparse
import os
import tempfile
import time

import numpy as np

from _common import machine

from ase_bubbles.protocol.diagram import diagram, parse_range


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--k", default="0.05:0.8:0.05")
    parser.add_argument("--to", type=float, default=2.8)
    parser.add_argument("--out", default=None, help="keep the full diagram in this HDF5 file")
    parser.add_argument("--skip-plain", action="store_true")
    args = parser.parse_args()
    ks = parse_range(args.k)
    common = dict(to=args.to, step=0.05, transition_tol=0.002, workers=args.workers)
    print(machine())
    print(f"MW N = 10, k/γ = {args.k} ({len(ks)} columns), L 10 -> {args.to}, ΔL = 0.05, {args.workers} workers")
    print("| run | wall time | load before / after | unconverged steps | bifurcations | branches | "
          "lengths with ≥ 2 homogeneous | hysteresis lengths |")
    print("|---|---:|---|---:|---:|---:|---:|---:|")
    runs = [] if args.skip_plain else [("plain (transitions)", {})]
    runs.append(("+ bifurcations, branches (depth 1, width 8), cycle",
                 dict(bifurcation_tol=1e-6, branches={"depth": 1, "width": 8}, cycle=True)))
    with tempfile.TemporaryDirectory() as tmp:
        for name, extra in runs:
            out = args.out if (args.out and extra) else os.path.join(tmp, f"{len(extra)}.h5")
            if os.path.exists(out):
                os.remove(out)
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            result = diagram("mw", 10, ks, out=out, progress=False, **common, **extra)
            elapsed = time.perf_counter() - t0
            cols = result.columns
            bad = sum(int((~c.data["converged"].astype(bool)).sum()) for c in cols)
            bif = sum(len(c.data.get("bifurcation_length", [])) for c in cols)
            br = sum(len(c.data.get("branches", {})) for c in cols)
            co = sum(int((np.asarray(c.data.get("coexisting_count", [0])) >= 2).sum()) for c in cols)
            hy = sum(len(c.data.get("hysteresis_length", [])) for c in cols)
            print(f"| {name} | {elapsed:.1f} s | {load:.1f} / {os.getloadavg()[0]:.1f} | {bad} | {bif} | {br} | {co} "
                  f"| {hy} |")


if __name__ == "__main__":
    main()
