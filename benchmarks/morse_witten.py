"""Morse–Witten: time per force+energy call and per force Jacobian against N, and full N = 10 sweeps.

    python benchmarks/morse_witten.py [--quick]

Prints Markdown tables (copied into docs/performance.md with the machine line).
"""

import sys

import numpy as np

from _common import machine, per_call, sweep_table

from ase_bubbles.calculators.base import BubbleCalculator
from ase_bubbles.ideal import boerdijk_coxeter
from ase_bubbles.kernels import contacts as ct
from ase_bubbles.system import make_system


def force_calls(sizes):
    print("| N | candidate contacts | kernel solve (warm) | calculator call (energy + forces, trap) "
          "| force Jacobian: analytic | forward differences (3N probes) |")
    print("|---:|---:|---:|---:|---:|---:|")
    rng = np.random.default_rng(0)
    for n in sizes:
        if n == 10:  # a 3-D packing with many contacts: the Boerdijk–Coxeter helix, 1 % squeezed
            pos = boerdijk_coxeter(10, compression=0.99)
        else:  # a long buckled chain
            pos = np.zeros((n, 3))
            pos[:, 2] = 0.5 + 0.97 * np.arange(n)
            pos[:, 0] = 0.05 * rng.standard_normal(n)
        length = pos[:, 2].max() + 0.49
        atoms = make_system("mw", n, 0.4, length=length)
        atoms.positions[:] = pos + np.r_[atoms.cell[0, 0] / 2, atoms.cell[1, 1] / 2, 0]
        atoms.get_forces()
        sol = atoms.calc._solution
        y, walls = atoms.positions / 0.5, ct.Walls(ct.cap_walls(length / 0.5))
        jitter = 1e-4 * rng.standard_normal(y.shape)
        kernel = per_call(lambda: ct.solve_contacts(y + jitter, walls, warm_start=sol))

        def call():
            atoms.positions[0, 0] += 1e-12
            atoms.get_potential_energy()
            atoms.get_forces()

        calc = per_call(call)
        analytic = per_call(lambda: atoms.calc.force_jacobian(atoms), min_reps=3)
        probes = (f"{per_call(lambda: BubbleCalculator.force_jacobian(atoms.calc, atoms), min_reps=2) * 1e3:.1f} ms"
                  if n <= 100 else "—")
        print(f"| {n} | {len(sol.forces)} | {kernel * 1e3:.3f} ms | {calc * 1e3:.3f} ms | {analytic * 1e3:.2f} ms "
              f"| {probes} |")


def full_sweep(step, optimizers, mode="contact"):
    print()
    print(f"Full sweep N = 10, k/γ = 0.4, L = 10 -> 3, ΔL = {step}, fmax = 1e-6, forces = {mode}, stability on:")
    print()
    sweep_table("mw", 0.4, step, optimizers, forces=mode)

if __name__ == "__main__":
    quick = "--quick" in sys.argv
    print(machine())
    print()
    force_calls([10, 100] if quick else [10, 100, 1000])
    full_sweep(0.05, ["newton"] if quick else ["newton", "fire", "bfgs", "lbfgs"])
