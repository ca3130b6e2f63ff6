"""Soft spheres: time per force call against N, and a full N = 10 compression sweep.

    python benchmarks/soft_spheres.py [--quick]

Prints a Markdown table (copied into docs/performance.md with the machine line).
"""

import sys

import numpy as np

from _common import machine, per_call, sweep_table

from ase_bubbles.kernels.softspheres import soft_sphere_forces
from ase_bubbles.system import make_system


def force_calls(sizes):
    print("| N | kernel call | calculator call (ASE get_forces, trap included) |")
    print("|---:|---:|---:|")
    for n in sizes:
        atoms = make_system("soft", n, 0.4, length=0.95 * n, perturbation=1e-2, seed=1)
        pos, diam = atoms.positions.copy(), np.ones(n)
        kernel = per_call(lambda: soft_sphere_forces(pos, diam, 0.95 * n))

        def call():
            atoms.positions[0, 0] += 1e-12  # a new geometry each time: no cache hit
            atoms.get_forces()

        calc = per_call(call)
        print(f"| {n} | {kernel * 1e3:.3f} ms | {calc * 1e3:.3f} ms |")


def full_sweep(step, optimizers):
    print()
    print(f"Full sweep N = 10, k/k_b = 0.4, L = 10 -> 3, dL = {step}, fmax = 1e-6, stability check on:")
    print()
    sweep_table("soft", 0.4, step, optimizers)

if __name__ == "__main__":
    quick = "--quick" in sys.argv
    print(machine())
    print()
    force_calls([10, 100, 1000] if quick else [10, 100, 1000, 10000])
    full_sweep(0.05 if quick else 0.01, ["newton"] if quick else ["newton", "fire", "bfgs", "lbfgs"])
