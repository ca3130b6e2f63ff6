"""One answer on every machine: sweeps and diagrams repeated under other BLAS kernels and perturbed starts.

Each case is run once as given (the reference) and then again in a fresh process
under each other OpenBLAS kernel (``OPENBLAS_CORETYPE``; OpenBLAS reads it when it loads,
so every run is its own process) and with the start moved by 1e-10 D (a seeded random
displacement, several seeds); every run is compared step by step with the reference:
the structure label at each recorded length, the located transitions (to their
tolerance) and the located bifurcations (to 1e-6 D).  The sweeps in k at fixed L (``vary='k'``,
spin-up and spin-down, the chain first compressed at the first k) are compared likewise, their
transitions and bifurcations in k (to 1e-3 and 1e-6).  Prints a table; exit status 1 if
any run differs.

    OPENBLAS_NUM_THREADS=1 python benchmarks/reproducibility.py            # the sequences
    OPENBLAS_NUM_THREADS=1 python benchmarks/reproducibility.py --diagrams # + the two 16-column diagrams

Units: lengths in D; k is k/k_b (soft) or k/γ (MW).
"""

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

KERNELS = ("Haswell", "SandyBridge", "Prescott")
SEEDS = (1, 2, 3)
NOISE = 1e-10  # D
#: (name, model, n, k, to, step, extra sweep keywords)
SEQUENCES = [
    ("soft N=10 k=0.1 ΔL=0.05", "soft", 10, 0.1, 4.9, 0.05, {}),
    ("soft N=10 k=0.4 ΔL=0.05", "soft", 10, 0.4, 3.0, 0.05, {}),
    ("soft N=10 k=0.05 ΔL=0.01", "soft", 10, 0.05, 4.0, 0.01, {}),
    ("soft N=10 k=0.8 ΔL=0.05", "soft", 10, 0.8, 3.0, 0.05, {}),
    ("MW N=10 k=0.05 ΔL=0.05", "mw", 10, 0.05, 2.8, 0.05, {}),
    ("MW N=10 k=0.4 ΔL=0.05", "mw", 10, 0.4, 2.8, 0.05, {"transition_tol": 0.002, "bifurcation_tol": 1e-6}),
    ("MW N=10 k=0.8 ΔL=0.01", "mw", 10, 0.8, 4.0, 0.01, {}),
    ("MW N=12 k=0.085 ΔL=0.05", "mw", 12, 0.085, 3.5, 0.05, {}),
    # sweeps in k at fixed L (vary='k'): compressed at the first k to L = prepare, then spun to ``to`` (k)
    ("MW N=10 L=5 spin-up k 0.05→0.8", "mw", 10, 0.05, 0.8, 0.01,
     {"vary": "k", "prepare": 5.0, "transition_tol": 1e-3, "bifurcation_tol": 1e-6}),
    ("MW N=10 L=5 spin-down k 0.8→0.05", "mw", 10, 0.8, 0.05, 0.01,
     {"vary": "k", "prepare": 5.0, "transition_tol": 1e-3, "bifurcation_tol": 1e-6}),
    ("soft N=10 L=8 spin-down k 0.8→0.02", "soft", 10, 0.8, 0.02, 0.01,
     {"vary": "k", "prepare": 8.0, "transition_tol": 1e-3, "bifurcation_tol": 1e-6}),
]
#: The two 16-column diagrams (k = 0.05, 0.10, ..., 0.80), each as its columns' sweeps
#: (:func:`ase_bubbles.protocol.diagram.run_column` makes the same ones).
COLUMNS = [round(0.05 * i, 2) for i in range(1, 17)]
DIAGRAMS = [
    ("soft 16 columns ΔL=0.01", "soft", 10, COLUMNS, 3.0, 0.01, {"transition_tol": 0.002}),
    ("MW 16 columns ΔL=0.05", "mw", 10, COLUMNS, 2.8, 0.05, {"transition_tol": 0.002}),
]

_SWEEP = """
import json, sys, warnings
import numpy as np
warnings.simplefilter("ignore")
from ase_bubbles import make_system, sweep
model, n, ks, to, step, extra, seed, noise = json.loads(sys.argv[1])
out = {"length": [], "structure": [], "transition": [], "bifurcation": []}
prepare = extra.pop("prepare", None)
for k in ks:
    atoms = make_system(model, n, k)
    if seed is not None:
        atoms.positions += noise * np.random.default_rng(seed).standard_normal(atoms.positions.shape)
    if prepare is not None:  # a sweep in k: first compressed at k to L = prepare
        sweep(atoms, to=prepare, step=0.05)
    d = sweep(atoms, to=to, step=step, **extra).data
    value = "length" if extra.get("vary", "L") == "L" else "k"
    out["length"] += d[value].tolist()
    out["structure"] += [str(s) for s in d["structure"]]
    out["transition"] += [float(x) for x in d.get(f"transition_{value}", [])]
    out["bifurcation"] += [float(x) for x in d.get(f"bifurcation_{value}", [])]
print(json.dumps(out))
"""


def run(code, args, kernel=None):
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    if kernel is not None:
        env["OPENBLAS_CORETYPE"] = kernel
    done = subprocess.run([sys.executable, "-c", code, json.dumps(args)], env=env, capture_output=True, text=True,
                          check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def differences(a, b, tol):
    """(labels that differ, transitions that differ beyond ``tol`` or in number, bifurcations beyond 1e-6 D)."""
    labels = sum(x != y for x, y in zip(a["structure"], b["structure"])) + abs(len(a["structure"]) -
                                                                               len(b["structure"]))

    def located(key, within):
        x, y = np.array(a[key]), np.array(b[key])
        if len(x) != len(y):
            return abs(len(x) - len(y)) + int(np.sum(np.abs(x[:len(y)] - y[:len(x)]) > within))
        return int(np.sum(np.abs(x - y) > within))
    return labels, located("transition", tol), located("bifurcation", 1e-6)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--diagrams", action="store_true", help="also the two 16-column diagrams (minutes)")
    parser.add_argument("--only", help="run only the cases whose name contains this text")
    args = parser.parse_args(argv)
    rows, failed = [], False
    cases = SEQUENCES + (DIAGRAMS if args.diagrams else [])
    print(f"{'case':34s} {'run':22s} {'labels':>6s} {'trans.':>6s} {'bif.':>5s} {'steps':>6s} {'time':>6s}")
    for case in cases:
        name, model, n, k, to, step, extra = case
        if args.only and args.only not in name:
            continue
        tol = extra.get("transition_tol", 0.0)
        ks = k if isinstance(k, list) else [k]

        def params(seed, model=model, n=n, ks=ks, to=to, step=step, extra=extra):
            return [model, n, ks, to, step, extra, seed, NOISE]
        t0 = time.perf_counter()
        reference = run(_SWEEP, params(None))
        print(f"{name:34s} {'reference (default BLAS)':22s} {'':>6s} {'':>6s} {'':>5s} "
              f"{len(reference['structure']):6d} {time.perf_counter() - t0:5.1f}s", flush=True)
        variants = [(f"OPENBLAS_CORETYPE={c}", None, c) for c in KERNELS] + \
                   [(f"start + 1e-10 D, seed {s}", s, None) for s in SEEDS]
        for label, seed, kernel in variants:
            t0 = time.perf_counter()
            other = run(_SWEEP, params(seed), kernel)
            diff = differences(reference, other, tol + 1e-12)
            failed |= any(diff)
            rows.append((name, label, diff))
            print(f"{'':34s} {label:22s} {diff[0]:6d} {diff[1]:6d} {diff[2]:5d} {len(other['structure']):6d} "
                  f"{time.perf_counter() - t0:5.1f}s", flush=True)
    total = [sum(r[2][i] for r in rows) for i in range(3)]
    print(f"\ndiffering in all: {total[0]} labels, {total[1]} transitions, {total[2]} bifurcations "
          f"over {len(rows)} repeated runs")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
