"""Long columns: time per checked sweep step and peak memory against N (issue 13).

    python benchmarks/scaling.py [--model mw|soft|both] [--sizes 100,300,1000,3000] [--state chain|buckled|both]

``chain``: the issue's measurement, ``make_system(model, n, 0.4, length=0.97 n)`` swept with
``sweep(to=0.97 n − 0.2, step=0.1)`` (three checked steps of a straight chain, the first one
relaxing the seeded perturbation).  ``buckled``: the ideal zig-zag (amplitude 0.3 D, 1 %
compression, L ≈ 0.89 N) relaxed once (not timed), then swept by two more steps of 0.1 D (three
checked steps: the first one re-checks the relaxed state).  Every step is a relaxation ('auto' optimiser) and a stability test.  Prints a Markdown
table: seconds per checked step, its ratio to N = 100 divided by N/100 (1 = linear growth), the
optimiser steps per step and the peak resident memory of the process (ru_maxrss, grows
monotonically, so the sizes run in increasing order).
"""

import argparse
import resource
import time
import warnings

from _common import machine

from ase_bubbles.calculators import ModelValidityWarning
from ase_bubbles.ideal import buckled_chain, ideal_length
from ase_bubbles.protocol.sweep import sweep
from ase_bubbles.system import make_system


def chain_step(model, n):
    """Seconds per checked step of the issue's straight-chain sweep, and optimiser steps per step."""
    atoms = make_system(model, n, 0.4, length=0.97 * n)
    t0 = time.perf_counter()
    result = sweep(atoms, to=0.97 * n - 0.2, step=0.1)
    elapsed = time.perf_counter() - t0
    steps = len(result.length)
    return elapsed / steps, result.optimizer_steps.sum() / steps, result


def buckled_step(model, n):
    """Seconds per checked step of a buckled chain swept by 2 × 0.1 D.

    Built as the ideal zig-zag of amplitude 0.3 D at 1 % compression
    (:func:`ase_bubbles.ideal.buckled_chain`, L ≈ 0.89 N) and relaxed once there (not timed).
    """
    pos = buckled_chain(n, amplitude=0.3, compression=0.99)
    length = ideal_length(pos, 0.99)
    atoms = make_system(model, n, 0.4, length=length)
    atoms.positions[:] = pos + atoms.cell.diagonal() * [0.5, 0.5, 0.0]
    sweep(atoms, to=length, step=0.1)  # relax once (not timed)
    t0 = time.perf_counter()
    result = sweep(atoms, to=length - 0.2, step=0.1)
    elapsed = time.perf_counter() - t0
    steps = len(result.length)  # the first row, the relaxed state again, is checked as well
    return elapsed / steps, result.optimizer_steps.sum() / steps, result


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", choices=("mw", "soft", "both"), default="both")
    parser.add_argument("--sizes", default="100,300,1000,3000")
    parser.add_argument("--state", choices=("chain", "buckled", "both"), default="both")
    args = parser.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    models = ("mw", "soft") if args.model == "both" else (args.model,)
    states = ("chain", "buckled") if args.state == "both" else (args.state,)
    print(machine())
    with open("/proc/loadavg") as f:
        print("load average at start:", " ".join(f.read().split()[:3]))
    print()
    with warnings.catch_warnings():  # imports and first-call costs out of the first row
        warnings.simplefilter("ignore", ModelValidityWarning)
        for model in models:
            chain_step(model, 20)
    print("| model | state | N | s per checked step | (t/t₁₀₀)/(N/100) | optimiser steps per step "
          "| lowest eigenvalue | structure | peak RSS |")
    print("|---|---|---:|---:|---:|---:|---:|---|---:|")
    for model in models:
        for state in states:
            first = None
            for n in sizes:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", ModelValidityWarning)
                    per, opt_steps, result = (chain_step if state == "chain" else buckled_step)(model, n)
                first = (per, n) if first is None else first
                growth = (per / first[0]) / (n / first[1])
                rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
                print(f"| {model} | {state} | {n} | {per:.3f} | {growth:.2f} | {opt_steps:.1f} "
                      f"| {result.lowest_eigenvalue[-1]:.3g} | {result.structure[-1]} | {rss:.0f} MB |", flush=True)
    with open("/proc/loadavg") as f:
        print("\nload average at end:", " ".join(f.read().split()[:3]))


if __name__ == "__main__":
    main()
