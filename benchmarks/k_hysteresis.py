"""Spin-up/spin-down hysteresis at fixed L against compression/decompression at fixed k (MW, N = 10).

The k loop: the chain compressed from straight (L = N) to ``--length`` at k/γ = ``--k-low``, the tube
spun up to ``--k-high`` and down again (``sweep(vary='k')``), both legs with their transitions (to
1e-3 in k) and bifurcations (1e-6 in k) located.  The L loop: compressed from L = N to ``--to`` at
k/γ = ``--k`` and decompressed back, transitions (0.002 D) and bifurcations (1e-6 D) located.  Prints
each leg's structures, transitions and bifurcations, the grid values where the two legs' labels differ
(the loop) and the CPU time, with the machine and its load; ``--plot`` draws both loops.
Usage: ``python benchmarks/k_hysteresis.py [--plot docs/figures/k_hysteresis.png]``.
Units: lengths in D, k as k/γ.
"""

import argparse
import os
import time
import warnings

import numpy as np

from _common import machine

from ase_bubbles.calculators import ModelValidityWarning
from ase_bubbles.protocol.sweep import sweep
from ase_bubbles.system import make_system


def leg(atoms, vary, to, step, tol, name):
    t0 = time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelValidityWarning)
        result = sweep(atoms, to=to, step=step, vary=vary, transition_tol=tol, bifurcation_tol=1e-6)
    cpu = time.process_time() - t0
    value = "k" if vary == "k" else "length"
    labels = list(result.structure)
    sequence = [lab for i, lab in enumerate(labels) if i == 0 or lab != labels[i - 1]]
    print(f"\n{name}: {len(labels)} steps, {int(result.converged.sum())} converged, {cpu:.1f} s CPU")
    print("  structures:", " -> ".join(sequence))
    print("  transitions:", "; ".join(f"{x:.4f}: {a} -> {b}" for x, a, b in zip(
        result.data[f"transition_{value}"], result.transition_from, result.transition_to)) or "(none)")
    print("  bifurcations:", "; ".join(f"{x:.6f}: {kind} ({a} -> {b})" for x, kind, a, b in zip(
        result.data[f"bifurcation_{value}"], result.bifurcation_kind, result.bifurcation_from,
        result.bifurcation_to)) or "(none)")
    return result, cpu


def loop(forward, back, value):
    """Grid values where the back leg's label differs from the forward one's (matched to 1e-9)."""
    there = {round(float(x), 9): lab for x, lab in zip(forward.data[value], forward.structure)}
    return np.array(sorted(float(x) for x, lab in zip(back.data[value], back.structure)
                           if round(float(x), 9) in there and there[round(float(x), 9)] != lab))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10)
    parser.add_argument("--length", type=float, default=5.0, help="L of the k loop (D)")
    parser.add_argument("--k-low", type=float, default=0.05)
    parser.add_argument("--k-high", type=float, default=0.8)
    parser.add_argument("--k-step", type=float, default=0.01)
    parser.add_argument("--k", type=float, default=0.4, help="k/γ of the L loop")
    parser.add_argument("--to", type=float, default=3.0, help="last L of the L loop (D)")
    parser.add_argument("--plot", default=None)
    args = parser.parse_args()
    print(machine())
    print(f"load before: {os.getloadavg()}")
    print(f"MW N = {args.n}; k loop at L = {args.length} D, k/γ {args.k_low} <-> {args.k_high} by {args.k_step}; "
          f"L loop at k/γ = {args.k}, L {args.n} <-> {args.to} by 0.05 D")
    atoms = make_system("mw", args.n, args.k_low)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelValidityWarning)
        prepared = sweep(atoms, to=args.length, step=0.05)
    print(f"\nprepared: compressed at k/γ = {args.k_low} to L = {args.length}: {prepared.structure[-1]}")
    up, cpu_up = leg(atoms, "k", args.k_high, args.k_step, 1e-3, "spin-up")
    down, cpu_down = leg(atoms, "k", args.k_low, args.k_step, 1e-3, "spin-down")
    k_loop = loop(up, down, "k")
    print(f"\nk loop: labels differ at {len(k_loop)} grid values"
          + (f", k/γ {k_loop.min():.2f} – {k_loop.max():.2f}" if len(k_loop) else ""))
    atoms = make_system("mw", args.n, args.k)
    compression, cpu_c = leg(atoms, "L", args.to, 0.05, 0.002, f"compression at k/γ = {args.k}")
    decompression, cpu_d = leg(atoms, "L", float(args.n), 0.05, 0.002, "decompression")
    l_loop = loop(compression, decompression, "length")
    print(f"\nL loop: labels differ at {len(l_loop)} grid values"
          + (f", L {l_loop.min():.2f} – {l_loop.max():.2f} D" if len(l_loop) else ""))
    print(f"load after: {os.getloadavg()}")
    if args.plot:
        import matplotlib.pyplot as plt

        from ase_bubbles.plotting import STRUCTURE_COLOURS

        fig, axes = plt.subplots(1, 2, figsize=(10, 3.2))
        for ax, legs, value, xlabel in ((axes[0], (up, down), "k", f"k/γ (L = {args.length} D)"),
                                        (axes[1], (compression, decompression), "length", f"L/D (k/γ = {args.k})")):
            labels = sorted({str(x) for result in legs for x in result.structure})
            colours = {lab: STRUCTURE_COLOURS.get(lab, '#ffffff') for lab in labels}
            for y, (result, name) in enumerate(zip(legs, ("forward", "back"))):
                x = np.asarray(result.data[value])
                ax.scatter(x, np.full(len(x), y), c=[colours[str(lab)] for lab in result.structure], s=12)
            for lab in labels:
                ax.scatter([], [], c=[colours[lab]], label=lab, s=12)
            ax.set_yticks([0, 1], ["spin-up" if value == "k" else "compression",
                                   "spin-down" if value == "k" else "decompression"])
            ax.set_ylim(-0.6, 1.6)
            ax.set_xlabel(xlabel)
            ax.legend(fontsize=6, ncol=2, loc="upper center", bbox_to_anchor=(0.5, -0.3))
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
