"""The process pools of a diagram: workers that end with their parent, and signals handled.

A diagram's columns run in fresh interpreters (the ``spawn`` start method, one BLAS thread each).
Here is what makes that safe to interrupt (docs/reliability.md, "Diagrams"): workers exit within
about a second when the process that started them dies (:func:`exit_with_parent`), start with
Ctrl-C ignored without losing one meant for the parent (:func:`spawned_ignore_sigint`), are
ended by the parent after an interruption (:func:`default_executor`), and a SIGTERM of the
parent becomes :class:`Terminated` while the pool runs (:func:`sigterm_stops`).
"""

import concurrent.futures as cf
import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from contextlib import contextmanager

from ..threads import WORKER_THREAD_VARIABLES


#: Seconds between two checks of a worker's watchdog that its parent is alive.
WATCHDOG_SECONDS = 0.5
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def exit_with_parent(parent_pid, poll=WATCHDOG_SECONDS, kernel=True):
    """Make this (worker) process end when the process ``parent_pid`` dies: a pool initializer.

    Two guards, because a worker blocked on its task queue would otherwise wait forever for a
    parent killed by SIGKILL or SIGTERM (holding its memory and the caller's output pipes):
    on Linux the kernel sends SIGTERM on the parent's death (``prctl(PR_SET_PDEATHSIG)``), and
    everywhere a daemon thread polls ``os.getppid()`` every ``poll`` seconds and calls
    ``os._exit`` once the worker has been re-parented.  ``kernel=False`` leaves out the first
    (to test the second alone).
    """
    if kernel and sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):
            pass  # no prctl: the watchdog thread alone
    if os.getppid() != parent_pid:  # the parent died before the guard was set
        os._exit(1)

    def watch():
        while os.getppid() == parent_pid:
            time.sleep(poll)
        os._exit(1)

    threading.Thread(target=watch, name="ase-bubbles-parent-watchdog", daemon=True).start()


def init_worker(parent_pid):
    """Initializer of the default pool's workers: exit with the parent; leave Ctrl-C to the parent,
    which cancels the columns not started and waits for the running ones (a second Ctrl-C ends them)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})  # blocked while the parent spawned us
    exit_with_parent(parent_pid)


@contextmanager
def spawned_ignore_sigint(active):
    """Spawn the pool's workers with SIGINT ignored, without losing a Ctrl-C meant for this process.

    The workers must start with SIGINT ignored (a Ctrl-C of the process group during their
    start-up, before :func:`init_worker` runs, would kill them with a traceback): an ignored
    disposition survives exec.  Here SIGINT is also *blocked* meanwhile, so that a Ctrl-C arriving
    while the workers are spawned stays pending (Linux never discards a blocked signal, ignored or
    not) and is delivered to this process's own handler — a KeyboardInterrupt — once it is
    restored.  The workers inherit the mask and unblock SIGINT in :func:`init_worker`, still
    ignoring it.  SIGTERM is blocked too (not ignored): one arriving in the middle of a spawn is
    raised (:func:`sigterm_stops`) once the worker is started and known to the pool, which then ends it.
    """
    if not active or threading.current_thread() is not threading.main_thread():
        yield
        return
    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        signal.pthread_sigmask(signal.SIG_SETMASK, blocked)  # a pending Ctrl-C is raised here


@contextmanager
def default_executor(workers):
    """A process pool of fresh interpreters, one BLAS thread each (tiny matrices, 2 cores),
    whose workers exit when this process dies (:func:`exit_with_parent`)."""
    saved = {var: os.environ.get(var) for var in WORKER_THREAD_VARIABLES}
    for var, value in saved.items():
        if value is None:
            os.environ[var] = "1"
    pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                  initializer=init_worker, initargs=(os.getpid(),))
    try:
        yield pool
    except BaseException:
        # the running columns were waited for (or a second Ctrl-C stopped the wait): end the workers now
        for process in list(getattr(pool, "_processes", {}).values()):
            process.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    else:
        pool.shutdown(wait=True)
    finally:
        for var, value in saved.items():
            if value is None:
                os.environ.pop(var, None)


def shut_down(running, wait=True):
    """Cancel the columns ``running`` that have not started; with ``wait``, say how many are left and wait
    for them (a second Ctrl-C stops the wait).  Returns the :class:`Terminated` that stopped the wait, if one did."""
    for future in running:
        future.cancel()
    left = [future for future in running if not future.done()]
    if not (wait and left):
        return None
    print(f"diagram: stopping; waiting for the {len(left)} running column{'s' if len(left) != 1 else ''} to "
          "finish and be saved (Ctrl-C again to stop them now)", file=sys.stderr, flush=True)
    try:
        cf.wait(left)
    except KeyboardInterrupt:
        pass
    except Terminated as exc:
        return exc
    return None


class Terminated(SystemExit):
    """A SIGTERM while a diagram runs on the default process pool (:func:`sigterm_stops`): the
    columns not finished are stopped at once (a resume computes them), the finished ones are saved,
    the pool is closed; uncaught, it ends the program with exit status 143 (128 + SIGTERM)."""

    def __init__(self):
        super().__init__(128 + signal.SIGTERM)


@contextmanager
def sigterm_stops(active):
    """While the default process pool runs, turn SIGTERM (a ``kill``, a batch system's stop) into
    :class:`Terminated`, so that the finished columns are saved and the workers and the pool are shut
    down by this process (no "leaked semaphore" warning of the resource tracker).  Only in the main
    thread, and only where SIGTERM still has its default action (a program's own handler is kept).
    Further SIGTERMs are ignored while that clean-up runs; SIGKILL still ends it at once."""
    if not active or threading.current_thread() is not threading.main_thread() \
            or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return

    def stop(signum, frame):
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise Terminated()

    signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


@contextmanager
def as_executor(executor):
    """Yield a concurrent.futures executor: a dask client's own adapter, or the executor itself."""
    yield executor.get_executor() if hasattr(executor, "get_executor") else executor
