"""Scenes: what each effect costs, and that an absent effect costs nothing.

    python benchmarks/scenes.py [--quick]

For soft spheres and Morse–Witten bubbles, a chain compressed to L = 0.9 N D with a
transverse perturbation (trap k = 0.4, flat caps: the baseline) is timed with each effect
added alone, built through :class:`ase_bubbles.scene.Scene`:

* force call: ``atoms.get_forces()`` on a new geometry (calculator + constraints);
* relaxation: 100 FIRE steps (``ase_bubbles.sweep.relax``, fixed count, fmax unreachable).

The machine is shared, so every number is the minimum over ``ROUNDS`` rounds in which all
variants are timed in turn (a slow spell then hits every row alike).

"absent" rows are the baseline (the effect's code is never entered); "present, inactive"
rows add the effect at a strength or size where it does nothing, i.e. the price of its
evaluation alone.  Prints Markdown tables (copied into docs/scenes.md with the machine line).
"""

import sys
import time

import numpy as np

from _common import machine, per_call

from ase_bubbles.scene import (BubblesSpec, CapSpec, CapsSpec, ConfinementSpec, GravitySpec, PinSpec, ProtocolSpec,
                               Scene)
from ase_bubbles.sweep import relax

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


def force_call(atoms):
    def call():
        atoms.positions[1, 0] += 1e-12  # a new geometry each time: no cache hit
        atoms.get_forces()

    return per_call(call, min_time=0.1)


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


if __name__ == "__main__":
    quick = "--quick" in sys.argv
    print(machine())
    print()
    table("soft", [10] if quick else [10, 100])
    table("mw", [10] if quick else [10, 50])
