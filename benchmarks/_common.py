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
