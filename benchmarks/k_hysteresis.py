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
from ase_bubbles.protocol.bifurcations import aligned_displacement
from ase_bubbles.protocol.sweep import compress_first, sweep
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
    """Grid values where the back leg's label differs from the forward one's, and those where its state does
    (by more than 1e-3 D after the best rotation about the axis; matched to 1e-9)."""
    there = {round(float(x), 9): s for s, x in enumerate(forward.data[value])}
    labels, states = [], []
    for s, x in enumerate(back.data[value]):
        t = there.get(round(float(x), 9))
        if t is None:
            continue
        if back.structure[s] != forward.structure[t]:
            labels.append(float(x))
        if aligned_displacement(back.positions[s], forward.positions[t], (1.5, 1.5)) > 1e-3:
            states.append(float(x))
    return np.array(sorted(labels)), np.array(sorted(states))


def span(values, unit=""):
    return f"{len(values)} grid values" + (f", {values.min():.3g} – {values.max():.3g}{unit}" if len(values) else "")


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
    for first in (args.k_low, args.k_high):
        atoms = make_system("mw", args.n, first)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ModelValidityWarning)
            prepared = compress_first(atoms, args.length)
        print(f"\nprepared: compressed at k/γ = {first} from L = N to {args.length}: {prepared.structure[-1]}")
        last = args.k_high if first == args.k_low else args.k_low
        names = ("spin-up", "spin-down") if first == args.k_low else ("spin-down", "spin-up")
        forward, _ = leg(atoms, "k", last, args.k_step, 1e-3, f"{names[0]} from k/γ = {first}")
        back, _ = leg(atoms, "k", first, args.k_step, 1e-3, f"{names[1]} back to {first}")
        labels, states = loop(forward, back, "k")
        print(f"\nk loop from k/γ = {first}: labels differ at {span(labels)}; states differ at {span(states)}")
        if first == args.k_low:
            up, down = forward, back
    atoms = make_system("mw", args.n, args.k)
    compression, cpu_c = leg(atoms, "L", args.to, 0.05, 0.002, f"compression at k/γ = {args.k}")
    decompression, cpu_d = leg(atoms, "L", float(args.n), 0.05, 0.002, "decompression")
    labels, states = loop(compression, decompression, "length")
    print(f"\nL loop: labels differ at {span(labels, ' D')}; states differ at {span(states, ' D')}")
    print(f"load after: {os.getloadavg()}")
    if args.plot:
        import matplotlib.pyplot as plt

        from ase_bubbles.plotting import STRUCTURE_COLOURS

        fig, axes = plt.subplots(1, 2, figsize=(10, 2.9))
        for ax, legs, value, xlabel in ((axes[0], (up, down), "k", f"k/γ (L = {args.length} D)"),
                                        (axes[1], (compression, decompression), "length", f"L/D (k/γ = {args.k})")):
            labels = sorted({str(x) for result in legs for x in result.structure})
            colours = {lab: STRUCTURE_COLOURS.get(lab, '#ffffff') for lab in labels}
            for y, (result, name) in enumerate(zip(legs, ("forward", "back"))):
                x = np.asarray(result.data[value])
                ax.scatter(x, np.full(len(x), y), c=[colours[str(lab)] for lab in result.structure], s=14,
                           edgecolors="0.35", linewidths=0.3)
                for t in result.data[f"transition_{value}"]:
                    ax.plot([t, t], [y - 0.25, y + 0.25], color="crimson", lw=0.8)
            for lab in labels:
                ax.scatter([], [], c=[colours[lab]], label=lab, s=14, edgecolors="0.35", linewidths=0.3)
            ax.set_yticks([0, 1], ["spin-up" if value == "k" else "compression",
                                   "spin-down" if value == "k" else "decompression"])
            ax.set_ylim(-0.6, 1.6)
            ax.set_xlabel(xlabel)
            ax.legend(fontsize=6, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.32), frameon=False)
        axes[0].set_title("spin-up / spin-down (red: located transitions)", fontsize=8)
        axes[1].set_title("compression / decompression", fontsize=8)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
