"""Near-hard continuation: Newton iterations per recorded step, fallbacks and CPU time (issue 22).

    python benchmarks/near_hard.py                 # the eight cases of the issue
    python benchmarks/near_hard.py --only soft     # the cases whose name contains 'soft'
    python benchmarks/near_hard.py --fmax 1e-6 --lathe   # + the lathe scene whole (N = 14 ... 23)

Each case is ``sweep(make_system(model, n, k), to=0.7 n, step=0.1, fmax=…)`` from L = N (just
touching): soft spheres at k/k_b = 1e-2, 2e-3, 1e-4 and Morse–Witten bubbles at k/γ = 0.01,
N = 10 and 20.  Per case it prints the distribution of the sweep's ``optimizer_steps`` dataset
(optimiser steps per recorded step, every attempt of the step counted: the corrector, its
fallbacks, the polish, the relaxations after a saddle, the sub-steps), the number of relaxations
that fell back to an ASE optimiser (BFGS or FIRE, counted by wrapping
:func:`ase_bubbles.protocol.relaxation.relax`), whether every step converged, and the process's
CPU time (``time.process_time``: the machine is shared, wall time is not a measure here).
``--lathe`` runs ``examples/scenes/lathe.toml`` as the CLI does and prints each N's final label,
energy and CPU time.

Units: lengths in D; k is k/k_b (soft) or k/γ (MW); energies in k_b·D² or γD².
"""

import argparse
import sys
import time
import warnings

import numpy as np

from _common import machine

#: (name, model, n, k) of the issue's near-hard continuation target.
CASES = [(f"{label} N={n} k={k:g}", model, n, k)
         for model, label, ks in (("soft", "soft", (1e-2, 2e-3, 1e-4)), ("mw", "MW", (0.01,)))
         for k in ks for n in (10, 20)]


class FallbackCounter:
    """Counts the relaxations run with one of ASE's optimisers (FIRE, BFGS, L-BFGS) while installed."""

    def __init__(self):
        from ase_bubbles.protocol import relaxation

        self.module, self.original, self.count = relaxation, relaxation.relax, 0

    def __enter__(self):
        original = self.original

        def counted(atoms, fmax=1e-6, optimizer="auto", *args, **kwargs):
            if self.module.resolve_optimizer(optimizer, atoms) in ("fire", "bfgs", "lbfgs"):
                self.count += 1
            return original(atoms, fmax, optimizer, *args, **kwargs)
        self.module.relax = counted
        return self

    def __exit__(self, *exc):
        self.module.relax = self.original


def run_case(model, n, k, fmax, step=0.1):
    """One sweep: (optimizer_steps array, fallbacks, all converged, CPU s, labels)."""
    from ase_bubbles import make_system, sweep

    atoms = make_system(model, n, k)
    with warnings.catch_warnings(), FallbackCounter() as fallbacks:
        warnings.simplefilter("ignore")
        t0 = time.process_time()
        result = sweep(atoms, to=round(0.7 * n, 6), step=step, fmax=fmax)
        cpu = time.process_time() - t0
    return (np.asarray(result.optimizer_steps), fallbacks.count, bool(np.all(result.converged)), cpu,
            [str(s) for s in result.structure])


def large_strains(models=("soft", "mw"), sizes=(10, 50), strains=(0.1, 0.2, 0.3), k=0.4, fmax=1e-8):
    """``relax()`` after one affine compression by ``strains`` of a straight chain (L = N) or of the chain
    swept to 0.9 N (buckled; the sweep with the default settings) (issue 22): the default optimiser
    against ASE's BFGS and FIRE (steps, converged; at most 2000 steps)."""
    from ase.calculators.calculator import CalculationFailed

    from ase_bubbles import make_system, sweep
    from ase_bubbles.caps import compress_to
    from ase_bubbles.protocol.relaxation import relax, resolve_optimizer

    print("| model | N | start | strain | default (steps, converged) | BFGS | FIRE |")
    print("|---|---:|---|---:|---|---|---|")
    for model in models:
        for n in sizes:
            for start in ("straight", "buckled"):
                for strain in strains:
                    cells = []
                    for name in ("auto", "bfgs", "fire"):
                        atoms = make_system(model, n, k)
                        if start == "buckled":  # the chain swept to L = 0.9 N: buckled in a plane
                            with warnings.catch_warnings():
                                warnings.simplefilter("ignore")
                                sweep(atoms, to=0.9 * n, step=0.1)
                        compress_to(atoms, (1.0 - strain) * atoms.cell[2, 2])
                        used = resolve_optimizer(name, atoms)
                        with warnings.catch_warnings():
                            warnings.simplefilter("ignore")
                            try:
                                result = relax(atoms, fmax=fmax, optimizer=name, max_steps=2000)
                            except CalculationFailed:
                                cells.append("a step the model refuses (CalculationFailed)")
                                continue
                        cells.append(f"{result.steps}, {result.converged}" + (f" ({used})" if name == "auto" else ""))
                    print(f"| {model} | {n} | {start} | {strain:.0%} | " + " | ".join(cells) + " |", flush=True)


def lathe():
    """The lathe scene (examples/scenes/lathe.toml) relaxed as ``ase-bubbles run`` does, no files written."""
    import pathlib

    from ase_bubbles.scene import Scene

    path = pathlib.Path(__file__).resolve().parent.parent / "examples" / "scenes" / "lathe.toml"
    scene = Scene.from_toml(path.read_text(), str(path))
    settings = scene.protocol.sweep_settings()
    print("| N | final label | energy (k_b D²) | steps | median | max | fallbacks | CPU s |")
    print("|---:|---|---:|---:|---:|---:|---:|---:|")
    total = 0.0
    from ase_bubbles import sweep
    for n in scene.bubbles.sizes():
        atoms = scene.build(n)
        with warnings.catch_warnings(), FallbackCounter() as fallbacks:
            warnings.simplefilter("ignore")
            t0 = time.process_time()
            result = sweep(atoms, to=scene.protocol.to, step=scene.protocol.step, settings=settings)
            cpu = time.process_time() - t0
        total += cpu
        steps = np.asarray(result.optimizer_steps)
        print(f"| {n} | {result.structure[-1]} | {result.energy[-1]:.10f} | {len(steps)} | {np.median(steps):g} "
              f"| {steps.max()} | {fallbacks.count} | {cpu:.1f} |", flush=True)
    print(f"\nlathe whole: {total:.1f} CPU s")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", help="run only the cases whose name contains this text")
    parser.add_argument("--fmax", type=float, default=1e-7, help="force tolerance (default 1e-7, the lathe's)")
    parser.add_argument("--lathe", action="store_true", help="also the lathe scene, N = 14 ... 23")
    parser.add_argument("--no-cases", action="store_true", help="skip the eight sweeps")
    parser.add_argument("--strains", action="store_true", help="also relax() after 10-30 %% compressions")
    args = parser.parse_args(argv)
    print(machine())
    print(f"fmax = {args.fmax:g}, L = N -> 0.7 N, step 0.1 D\n")
    if not args.no_cases:
        print("| case | steps | median | p90 | max | fallbacks | converged | CPU s |")
        print("|---|---:|---:|---:|---:|---:|---|---:|")
        for name, model, n, k in CASES:
            if args.only and args.only not in name:
                continue
            steps, fallbacks, converged, cpu, _ = run_case(model, n, k, args.fmax)
            print(f"| {name} | {len(steps)} | {np.median(steps):g} | {np.percentile(steps, 90):.0f} | {steps.max()} "
                  f"| {fallbacks} | {converged} | {cpu:.1f} |", flush=True)
    if args.strains:
        large_strains()
    if args.lathe:
        lathe()
    return 0


if __name__ == "__main__":
    sys.exit(main())
