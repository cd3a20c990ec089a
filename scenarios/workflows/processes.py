"""Worker processes and Ctrl-C for the workflows that run things in parallel (run, sweep, design).

:func:`run_in_processes` is the one way to run tasks in worker processes:
*spawn* processes (no fork of a process that holds FMU libraries) started
with SIGINT held back and ignoring it (the parent handles Ctrl-C), a task
whose process died (an FMU crashed it) run again alone in a fresh process,
and every worker killed, never orphaned, when the parent leaves by an
exception (the abort of Ctrl-C). :func:`ctrl_c_sets` turns Ctrl-C into a
stop request that the tasks poll.
"""
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
import multiprocessing
import signal
import sys
import threading

__all__ = ["ctrl_c_sets", "ctrl_c_held", "run_in_processes", "ProcessDied", "NOT_STARTED"]

#: What :func:`run_in_processes` gives for a task that ``stop`` cancelled before it started.
NOT_STARTED = None


class ProcessDied:
    """What :func:`run_in_processes` gives for a task whose worker process died twice (once in a process of its own)."""

    def __repr__(self):
        return "ProcessDied()"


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


def _start_worker(initializer, initargs):
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    if initializer is not None:
        initializer(*initargs)


@contextmanager
def _worker_pool(context, jobs, initializer, initargs):
    """A pool of worker processes; left by an exception (the abort of Ctrl-C), it kills them, never orphans them."""
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=context, initializer=_start_worker,
                               initargs=(initializer, initargs))
    try:
        yield pool
    except BaseException:
        # the workers ignore SIGINT and may be busy in an FMU; Python < 3.14 has no public way to stop them
        for process in list((getattr(pool, "_processes", None) or {}).values()):
            process.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def run_in_processes(function, tasks, jobs, *, initializer=None, initargs=(), done=None, poll=None, stop=None,
                     interval=0.1, window=None):
    """Run ``function(task)`` for every task in ``jobs`` worker processes; return the results in task order.

    A worker that dies (an FMU crashed the process) takes the pool and every
    task still in it down: each of those tasks runs again, one by one, in a
    fresh process of its own, so the others complete and the culprit fails
    on its own (:class:`ProcessDied`); the tasks after them go on in a new pool.

    Parameters
    ----------
    function : callable
        A module-level function (it is pickled by name); runs in a worker.
    tasks : iterable
        Its arguments, one per call (picklable).
    jobs : int
        Worker processes (at most ``len(tasks)`` are started).
    initializer, initargs : optional
        Called in every worker process once, after SIGINT is ignored there;
        ``initargs`` is the way to hand workers shared memory or an event.
    done : callable, optional
        ``done(index, result)`` in this process as each task ends (a
        :class:`ProcessDied` result included), in the order they end.
    poll : callable, optional
        Called about every ``interval`` seconds while tasks run (a progress display).
    stop : callable, optional
        Polled as often; once true, the tasks not started yet are cancelled
        (their result is :data:`NOT_STARTED`).
    interval : float
        [s] between the calls of ``poll`` and ``stop``.
    window : int, optional
        Read ``tasks`` as they are needed, at most ``window`` in the pool at
        a time, and keep no results (they go to ``done`` only; None is
        returned): a long stream of tasks holds ``window`` at a time.
        Default: every task is sent at once.

    Returns
    -------
    list or None
        Per task: ``function``'s return value, :class:`ProcessDied` or :data:`NOT_STARTED`; None with ``window``.
    """
    context = multiprocessing.get_context("spawn")
    if window is None:
        tasks = list(tasks)
        results, window = [NOT_STARTED] * len(tasks), max(1, len(tasks))
        jobs = max(1, min(jobs, len(tasks)))
    else:
        results = None
    finish = done or (lambda index, result: None)
    stopped = stop if stop is not None else (lambda: False)
    stream = enumerate(tasks)
    exhausted = False
    while not exhausted and not stopped():
        broken, running = [], {}  # (index, task) of the tasks a dead worker took down; future -> (index, task)
        with _worker_pool(context, jobs, initializer, initargs) as pool:
            while True:
                while not broken and len(running) < window and not stopped():
                    item = next(stream, None)
                    if item is None:
                        exhausted = True
                        break
                    with ctrl_c_held():  # submit starts the worker processes
                        running[pool.submit(function, item[1])] = item
                if not running:
                    break
                finished, _ = wait(running, timeout=interval, return_when=FIRST_COMPLETED)
                for future in finished:
                    index, task = running.pop(future)
                    if future.cancelled():
                        continue
                    try:
                        result = future.result()
                    except BrokenProcessPool:
                        broken.append((index, task))
                        continue
                    if results is not None:
                        results[index] = result
                    finish(index, result)
                if poll is not None:
                    poll()
                if stopped():
                    for future in running:
                        future.cancel()  # those not started yet
        for index, task in sorted(broken, key=lambda item: item[0]):
            if stopped():
                continue
            result = _run_alone(context, function, task, initializer, initargs)
            if results is not None:
                results[index] = result
            finish(index, result)
    return results


def _run_alone(context, function, task, initializer, initargs):
    """One task in a process of its own; a crash of that process fails this task only."""
    with _worker_pool(context, 1, initializer, initargs) as pool:
        with ctrl_c_held():
            future = pool.submit(function, task)
        try:
            return future.result()
        except BrokenProcessPool:
            return ProcessDied()
