"""Worker processes and Ctrl-C for the workflows that run things in parallel (run, sweep).

A parent process handles Ctrl-C (:func:`ctrl_c_sets`); worker processes are
started with SIGINT held back (:func:`ctrl_c_held`) and live in a pool that
kills them when left by an exception (:func:`worker_pool`).
"""
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
import signal
import sys
import threading

__all__ = ["ctrl_c_sets", "ctrl_c_held", "worker_pool"]


@contextmanager
def ctrl_c_sets(flag):
    """While inside, Ctrl-C calls ``flag()`` instead of raising; the third one raises KeyboardInterrupt.

    Yields a one-element list: the number of Ctrl-C presses so far.
    """
    presses = [0]
    if threading.current_thread() is not threading.main_thread():
        yield presses
        return
    previous = signal.getsignal(signal.SIGINT)

    def handler(signum, frame):
        presses[0] += 1
        if presses[0] == 1:
            print("\ninterrupted: stopping the runs and writing partial results", file=sys.stderr, flush=True)
            flag()
        elif presses[0] == 2:
            print("still stopping: each run stops at its next stop check (a fraction of a second); "
                  "Ctrl-C once more to abort without waiting", file=sys.stderr, flush=True)
        else:
            signal.signal(signal.SIGINT, previous)
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)
    try:
        yield presses
    finally:
        signal.signal(signal.SIGINT, previous)


@contextmanager
def ctrl_c_held():
    """Hold SIGINT back while inside: worker processes started here inherit the mask and never see it.

    (A worker still importing when a terminal's Ctrl-C reaches the whole
    process group would otherwise die with a KeyboardInterrupt traceback
    before its initializer can ignore SIGINT.) A Ctrl-C meanwhile reaches
    this process's handler on the way out.
    """
    if not hasattr(signal, "pthread_sigmask"):  # not POSIX: the initializer's SIG_IGN must do
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


@contextmanager
def worker_pool(context, jobs, initializer, initargs):
    """A pool of worker processes; left by an exception (the abort of Ctrl-C), it kills them, never orphans them."""
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=context, initializer=initializer, initargs=initargs)
    try:
        yield pool
    except BaseException:
        # the workers ignore SIGINT and may be busy in an FMU; Python < 3.14 has no public way to stop them
        for process in list((getattr(pool, "_processes", None) or {}).values()):
            process.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
