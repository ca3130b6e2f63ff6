"""The thread limit of the BLAS libraries for the package's small dense linear algebra.

The package's dense algebra works on small matrices (the 3N × 3N force Jacobian of a chain of
tens of bubbles, its eigenvalues, Newton solves): a multi-threaded BLAS spends more time starting
and synchronising its threads than computing, and on a 2-core machine the demo sweep took 21 s
with OpenBLAS's default threads against 13 s with one.  Parallel work is done by processes
instead (:mod:`ase_bubbles.protocol.diagram`, whose workers get one BLAS thread each).

:func:`blas_threads` limits the BLAS to :data:`BLAS_THREADS` thread(s) with ``threadpoolctl``
(the scientific-Python ecosystem's way) while the command line runs a command and while
:func:`ase_bubbles.protocol.sweep.sweep` runs — unless the user has chosen the threads with one of
:data:`THREAD_VARIABLES` in the environment, which is then left to act alone.
"""

import os
from contextlib import nullcontext

#: Environment variables by which a user sets the threads of the BLAS (OpenBLAS, MKL, BLIS, Accelerate)
#: or of OpenMP; if any is set, the package does not limit the threads.
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS",
                    "VECLIB_MAXIMUM_THREADS")
#: Threads of the BLAS while the package works (unless the user set :data:`THREAD_VARIABLES`).
BLAS_THREADS = 1


#: The variables a diagram's worker processes get set to one thread (:mod:`ase_bubbles.protocol.workers`).
WORKER_THREAD_VARIABLES = THREAD_VARIABLES[:3]


def user_set_threads():
    """The first of :data:`THREAD_VARIABLES` set (non-empty) in the environment, or None."""
    return next((name for name in THREAD_VARIABLES if os.environ.get(name)), None)


def blas_threads():
    """A context manager limiting the BLAS to :data:`BLAS_THREADS` thread(s) while it is open, and
    restoring the previous limits on exit; it does nothing if the user set one of :data:`THREAD_VARIABLES`.

    Returns
    -------
    contextlib.AbstractContextManager
    """
    if user_set_threads() is not None:
        return nullcontext()
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=BLAS_THREADS, user_api="blas")
