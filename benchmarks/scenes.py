"""Scenes: what each effect costs, and that an absent effect costs nothing.

    python benchmarks/scenes.py [--quick]

For soft spheres and Morse–Witten bubbles, a chain compressed to L = 0.9 N D with a
transverse perturbation (trap k = 0.4, flat caps: the baseline) is timed with each effect
added alone, built through :class:`ase_bubbles.scene.Scene`:

* force call: ``atoms.get_forces()`` on a new geometry (calculator + constraints);
* relaxation: 100 FIRE steps (``ase_bubbles.protocol.sweep.relax``, fixed count, fmax unreachable);
* each term alone: the kernel function or constraint method that the effect adds.

The machine is shared, so a force call is the 10th percentile of single-call times and a
relaxation the fastest of ``ROUNDS`` rounds in which all variants are timed in turn (a slow
spell then hits every row alike); the terms alone are ``timeit`` minima.

"absent" rows are the baseline (the effect's code is never entered); "present, inactive"
rows add the effect at a strength or size where it does nothing, i.e. the price of its
evaluation alone.  Prints Markdown tables (copied into docs/scenes.md with the machine line).
"""

import copy
import sys
import time
import timeit

import numpy as np

from _common import machine

from ase_bubbles.scene import (BubblesSpec, CapSpec, CapsSpec, ConfinementSpec, GravitySpec, PinSpec, ProtocolSpec,
                               Scene)
from ase_bubbles.protocol.relaxation import relax

#: Rounds of interleaved timings; each reported time is the minimum over them.
ROUNDS = 7

SLANTED = CapsSpec(bottom=CapSpec("slanted", angle=10.0, azimuth=0.0), top=CapSpec("slanted", angle=10.0,
                                                                                  azimuth=180.0))


def variants(n):
    """(label, Scene keyword arguments) of the baseline and each effect alone."""
    length = 0.9 * n
    pins = [PinSpec(0, [0.05, 0.0, 0.5]), PinSpec(-1, [0.0, 0.05, length - 0.5], anchor="top")]
    return [
        ("baseline: trap, flat caps", {}),
        ("+ gravity g = 0.01", {"gravity": GravitySpec(g=0.01)}),
        ("+ glued end bubbles", {"pins": pins}),
        ("+ slanted caps 10°", {"caps": SLANTED}),
        ("+ cylinder D_c = 1.6 (touching)", {"confinement": ConfinementSpec(trap=0.4, cylinder_diameter=1.6)}),
        ("+ cylinder D_c = 50 (present, inactive)", {"confinement": ConfinementSpec(trap=0.4,
                                                                                      cylinder_diameter=50.0)}),
        ("+ gravity g = 0 (present, inactive)", {"gravity": GravitySpec(g=0.0)}),
        ("all effects", {"gravity": GravitySpec(g=0.01), "pins": pins, "caps": SLANTED,
                         "confinement": ConfinementSpec(trap=0.4, cylinder_diameter=1.6)}),
    ]


def build(model, n, extra):
    kwargs = {"confinement": ConfinementSpec(trap=0.4), "caps": CapsSpec(), "protocol": ProtocolSpec(),
              **extra}
    caps = kwargs["caps"]
    kwargs["caps"] = CapsSpec(length=0.9 * n, bottom=caps.bottom, top=caps.top)
    params = {"validity": "ignore"} if model == "mw" else {}
    scene = Scene(bubbles=BubblesSpec(n=n, model=model, parameters=params, perturbation=0.05, seed=1), **kwargs)
    return scene.build()


def force_call(atoms, calls=300):
    times = np.empty(calls)
    for k in range(calls):
        atoms.positions[1, 0] += 1e-12  # a new geometry each time: no cache hit
        t0 = time.perf_counter()
        atoms.get_forces()
        times[k] = time.perf_counter() - t0
    return float(np.percentile(times, 10))


def short_relaxation(atoms, steps=100):
    start = atoms.positions.copy()
    t0 = time.perf_counter()
    relax(atoms, fmax=1e-14, optimizer="fire", max_steps=steps)
    elapsed = time.perf_counter() - t0
    atoms.positions = start
    atoms.calc.reset()
    return elapsed / steps


def table(model, sizes):
    print(f"### {'soft spheres' if model == 'soft' else 'Morse-Witten'}")
    print()
    print("| N | scene | force call | vs baseline | FIRE step (of 100) | vs baseline |")
    print("|---:|---|---:|---:|---:|---:|")
    for n in sizes:
        rows = [(label, build(model, n, extra)) for label, extra in variants(n)]
        calls = np.full(len(rows), np.inf)
        steps = np.full(len(rows), np.inf)
        for _ in range(ROUNDS):
            for i, (_, atoms) in enumerate(rows):
                calls[i] = min(calls[i], force_call(atoms))
                steps[i] = min(steps[i], short_relaxation(atoms))
        for (label, _), t_call, t_step in zip(rows, calls, steps):
            print(f"| {n} | {label} | {t_call * 1e3:.3f} ms | {100 * (t_call / calls[0] - 1):+.0f} % "
                  f"| {t_step * 1e3:.3f} ms | {100 * (t_step / steps[0] - 1):+.0f} % |")
    print()


def best(fn, number=200, repeat=7):
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number


def terms(sizes):
    """Cost of each term alone (µs), on the compressed, perturbed chain of :func:`build`."""
    from ase_bubbles.caps import cell_axis
    from ase_bubbles.gravity import Gravity
    from ase_bubbles.kernels import contacts as ct
    from ase_bubbles.kernels.softspheres import cylinder_overlaps, plane_overlaps, soft_sphere_forces
    from ase_bubbles.pins import GluedBubbles
    from ase_bubbles.trap import RadialConfinement
    from ase_bubbles.walls import cap_planes

    print("### Each term alone")
    print()
    print("| N | soft: pairs + flat caps | + slanted-cap planes | + cylinder | MW: exact solve, flat caps "
          "| + cylinder planes (built + solved) | trap | gravity | glued bubbles (forces + deepcopy) |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n in sizes:
        atoms = build("soft", n, {})
        pos, d, length, axis = atoms.positions.copy(), np.ones(n), atoms.cell[2, 2], cell_axis(atoms)
        planes = cap_planes(SLANTED.parameter(), length, axis)[0]
        forces = np.zeros((n, 3))
        soft = best(lambda: soft_sphere_forces(pos, d, length))
        plane = best(lambda: plane_overlaps(pos, 0.5 * d, planes))
        cyl = best(lambda: cylinder_overlaps(pos, 0.5 * d, axis, 1.6))
        y, walls = (pos - [*axis, 0.0]) / 0.5, ct.cap_walls(length / 0.5)
        warm = ct.solve_contacts(y, walls)
        mw = best(lambda: ct.solve_contacts(y, walls, warm_start=warm), number=50)
        warm_c = ct.solve_contacts(y, walls, bubble_walls=ct.cylinder_walls(y, 1.6, turn=False))
        mw_c = best(lambda: ct.solve_contacts(y, walls, warm_start=warm_c,
                                              bubble_walls=ct.cylinder_walls(y, 1.6, turn=False)), number=50)
        trap, gravity = RadialConfinement(0.4, axis), Gravity(0.01)
        glue = GluedBubbles([0, n - 1], pos[[0, n - 1]], [False, True], length)
        t_trap = best(lambda: (trap.adjust_forces(atoms, forces), trap.adjust_potential_energy(atoms)))
        t_grav = best(lambda: (gravity.adjust_forces(atoms, forces), gravity.adjust_potential_energy(atoms)))
        t_glue = best(lambda: (glue.adjust_forces(atoms, forces), copy.deepcopy(glue)))
        print(f"| {n} | {soft * 1e6:.0f} µs | {plane * 1e6:.0f} µs | {cyl * 1e6:.0f} µs | {mw * 1e6:.0f} µs "
              f"| {(mw_c - mw) * 1e6:+.0f} µs | {t_trap * 1e6:.0f} µs | {t_grav * 1e6:.0f} µs "
              f"| {t_glue * 1e6:.0f} µs |")
    print()


if __name__ == "__main__":
    quick = "--quick" in sys.argv
    print(machine())
    print()
    terms([10] if quick else [10, 100])
    table("soft", [10] if quick else [10, 100])
    table("mw", [10] if quick else [10, 50])
