"""Shared helpers of the benchmark scripts: BLAS pinned to one thread, a machine line."""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import platform  # noqa: E402  (after pinning the BLAS threads)
import time  # noqa: E402


def machine():
    """One line describing the machine and the library versions."""
    import ase
    import numpy
    import scipy

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return (f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {numpy.__version__}, "
            f"scipy {scipy.__version__}, ase {ase.__version__}, BLAS threads {os.environ['OPENBLAS_NUM_THREADS']}")


def per_call(fn, min_time=0.5, min_reps=5):
    """Median-free simple timing: mean seconds per call over at least ``min_time`` seconds."""
    fn()
    reps, start = 0, time.perf_counter()
    while reps < min_reps or time.perf_counter() - start < min_time:
        fn()
        reps += 1
    return (time.perf_counter() - start) / reps


def sweep_table(model, k, step, optimizers, **params):
    """Markdown table of full N = 10 sweeps, L = 10 -> 3, one row per optimiser (with its fallback)."""
    import warnings

    from ase_bubbles.calculators import ModelValidityWarning
    from ase_bubbles.protocol.sweep import sweep
    from ase_bubbles.protocol.relaxation import FALLBACK_OPTIMIZER
    from ase_bubbles.system import make_system

    print("| optimiser (fallback) | wall time | relaxed steps | optimiser steps | all converged |")
    print("|---|---:|---:|---:|---|")
    for name in optimizers:
        atoms = make_system(model, 10, k, **params)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ModelValidityWarning)
            result = sweep(atoms, to=3.0, step=step, optimizer=name)
        elapsed = time.perf_counter() - t0
        print(f"| {name} ({FALLBACK_OPTIMIZER[name]}) | {elapsed:.1f} s | {len(result.length)} "
              f"| {int(result.optimizer_steps.sum())} | {bool(result.converged.all())} |")
