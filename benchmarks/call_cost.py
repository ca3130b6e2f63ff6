"""What one N = 10 energy + forces call costs: ASE's Calculator machinery against the kernel.

    python benchmarks/call_cost.py [--repeats R]

The system is the 3-2-1 Boerdijk–Coxeter helix of 10 bubbles squeezed by 1 %
(:func:`ase_bubbles.ideal.boerdijk_coxeter`, 26 contacts: 24 bubble pairs and the
two caps), k = 0.4, for both models.  Every call sees a new geometry (the
positions alternate between two configurations 1e-7 D apart, as the late
steps of a relaxation do), so nothing is served from ASE's cache and the
Morse–Witten warm start needs a Newton step, as in a sweep.  Each number is
the minimum over ``R`` rounds of the mean time per call (the machine is
shared: the minimum is the least disturbed round).

Prints a Markdown table (copied into docs/performance.md with the machine line
and the load).
"""

import os
import sys
import time

import numpy as np

from _common import machine

from ase_bubbles.ideal import boerdijk_coxeter
from ase_bubbles.kernels import contacts as ct
from ase_bubbles.kernels.softspheres import soft_sphere_forces
from ase_bubbles.protocol.stability import hessian
from ase_bubbles.system import make_system
from ase_bubbles.units import RADIUS


def best_per_call(fn, repeats, calls=300):
    """Minimum over ``repeats`` rounds of the mean CPU seconds per call (``calls`` calls a round).

    CPU time of this process (``time.process_time``), not wall time: on a shared
    machine it leaves out the time the process waits for a core, and it equals
    the wall time on a quiet one (one BLAS thread, no other threads here).
    """
    fn()
    best = float("inf")
    for _ in range(repeats):
        start = time.process_time()
        for _ in range(calls):
            fn()
        best = min(best, (time.process_time() - start) / calls)
    return best


def helix_system(model):
    """The squeezed 3-2-1 helix as a ready system (calculator and trap), and its two geometries."""
    pos = boerdijk_coxeter(10, compression=0.99)
    length = pos[:, 2].max() + 0.49
    atoms = make_system(model, 10, 0.4, length=length)
    atoms.positions[:] = pos + np.r_[atoms.cell[0, 0] / 2, atoms.cell[1, 1] / 2, 0.0]
    x0 = atoms.positions.copy()
    x1 = x0 + 1e-7 * np.random.default_rng(0).standard_normal(x0.shape)
    return atoms, (x0, x1), length


def alternating(fn, geometries):
    """A call of ``fn(x)`` on the two geometries in turn."""
    state = [0]

    def call():
        state[0] ^= 1
        return fn(geometries[state[0]])
    return call


def rows(model, repeats):
    atoms, geometries, length = helix_system(model)
    calc = atoms.calc
    atoms.get_forces()
    out = []
    if model == "mw":
        walls = ct.Walls(ct.cap_walls(length / RADIUS))
        sol = [calc._solution]

        def kernel(x):
            sol[0] = ct.solve_contacts(x / RADIUS, walls, warm_start=sol[0])
            return sol[0].energy, sol[0].centre_forces()
        out.append(("kernel: `solve_contacts` + `centre_forces` (R units, warm start)", kernel))
    else:
        diameters = np.ones(len(atoms))
        out.append(("kernel: `soft_sphere_forces`",
                    lambda x: soft_sphere_forces(x, diameters, length, 1.0, 1.0, "hooke")))
    out.append(("calculator `compute` (kernel + all results)", lambda x: calc.compute(x, length)))
    if hasattr(calc, "probe"):
        out.append(("fast path `calc.probe(x)` (energy + forces)", lambda x: calc.probe(x, length)))

    def ase_call(x):
        atoms.positions = x
        return atoms.get_potential_energy(), atoms.get_forces()
    out.append(("ASE call: `get_potential_energy` + `get_forces` (trap included)", ase_call))
    table = [(name, best_per_call(alternating(fn, geometries), repeats)) for name, fn in out]
    # the pieces of ASE's machinery, at a state already calculated
    atoms.positions = geometries[0]
    atoms.get_forces()
    trap = atoms.constraints[0]
    forces = np.zeros((len(atoms), 3))
    pieces = [
        ("`Calculator.check_state` (the bubble calculators' exact comparison)", lambda: calc.check_state(atoms)),
        ("`Atoms.copy` (ASE `Calculator.calculate` stores one per call)", atoms.copy),
        ("trap `adjust_forces` + `adjust_potential_energy`",
         lambda: (trap.adjust_forces(atoms, forces), trap.adjust_potential_energy(atoms))),
        ("cached `get_forces` (state check, copy of the result, constraints)", atoms.get_forces),
        ("cached `get_potential_energy`", atoms.get_potential_energy),
    ]
    if model == "mw":  # the dense force Jacobian (Newton steps, stability test) at the same state
        from ase_bubbles.kernels import compiled

        solution = calc._solution
        pieces = [("force Jacobian `centre_force_jacobian` (dense), numpy",
                   lambda: solution.centre_force_jacobian(compiled_kernel=False))]
        if compiled.AVAILABLE:
            pieces.append(("force Jacobian `centre_force_jacobian` (dense), compiled (`fast` extra)",
                           lambda: solution.centre_force_jacobian(compiled_kernel=True)))
    else:
        pieces = []
    pieces.append(("`stability.hessian` (J of the calculator + trap, as Newton and the stability test use it)",
                   lambda: hessian(atoms)))
    table += [(name, best_per_call(fn, repeats)) for name, fn in pieces]
    return table


def main(repeats):
    print(machine())
    print(f"load average: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}")
    for model, title in (("mw", "Morse–Witten"), ("soft", "soft spheres (Hooke)")):
        print()
        print(f"{title}, N = 10, squeezed 3-2-1 helix, min of {repeats} rounds:")
        print()
        print("| what | µs per call |")
        print("|---|---:|")
        for name, seconds in rows(model, repeats):
            print(f"| {name} | {seconds * 1e6:.1f} |")


if __name__ == "__main__":
    main(int(sys.argv[sys.argv.index("--repeats") + 1]) if "--repeats" in sys.argv else 20)
