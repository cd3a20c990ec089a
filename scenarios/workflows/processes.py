"""Worker processes, Ctrl-C and SIGTERM for the workflows that run things in parallel (run, sweep, design).

:func:`run_in_processes` is the one way to run tasks in worker processes:
*spawn* processes (no fork of a process that holds FMU libraries) started
with SIGINT held back and ignoring it (the parent handles Ctrl-C), a task whose process died (an FMU crashed it) run again alone in a
fresh process, and every worker stopped, never orphaned, when the parent
leaves by an exception (the abort of Ctrl-C).

Ctrl-C and SIGTERM (a CI job cancelled, ``timeout``, ``docker stop``) are
one thing: a request to stop. :func:`ctrl_c_sets` turns either into a stop
request that the tasks poll; outside it, :func:`sigterm_raises` makes
SIGTERM raise :class:`Terminated`, a KeyboardInterrupt, so that it unwinds
like Ctrl-C (temporary files removed, summaries marked). :func:`stopped_by`
tells which signal asked. A worker stops its task the same way when it gets
SIGTERM itself (its process group was signalled) and, watching its parent's
pid, when its parent dies, however it died (SIGKILL included): it then asks
its task to stop (:func:`stop_requested`) and exits, at once when no task
is :func:`finishing` (nobody is left to take a result), else once that task
has ended, :data:`STOP_GRACE` at most: no worker outlives its parent by more.
"""
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
import multiprocessing
import os
import signal
import sys
import threading
import time

__all__ = ["ctrl_c_sets", "ctrl_c_held", "sigterm_raises", "stop_signals_so_far", "stopped_by", "stop_requested", "finishing", "Terminated",
           "run_in_processes", "ProcessDied", "NOT_STARTED", "PARENT_CHECK", "STOP_GRACE"]

#: [s] between two checks of a worker that its parent is still alive.
PARENT_CHECK = 0.2
#: [s] a worker's task is given to stop after its parent died, or a worker to stop when the pool aborts,
#: before the process exits or is killed.
STOP_GRACE = 2.0

#: The signals that ask for a stop: Ctrl-C and a polite kill.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_SIGNAL_TEXT = {signal.SIGINT: "interrupted", signal.SIGTERM: "terminated (SIGTERM)"}

_stop_signals = []  # in this process: the signals that asked for a stop, in order
_worker_stopping = threading.Event()  # in a worker: SIGTERM came, or the parent died
_worker_finishing = threading.Event()  # in a worker: a task that stops cleanly (files to publish) runs

#: What :func:`run_in_processes` gives for a task that ``stop`` cancelled before it started.
NOT_STARTED = None


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where no stop request is polled (:func:`sigterm_raises`): it unwinds like Ctrl-C's abort."""


def stop_signals_so_far():
    """How many stop signals this process has had: pass it to :func:`stopped_by` as ``since``."""
    return len(_stop_signals)


def stopped_by(since=0):
    """The signal (``signal.SIGINT`` or ``signal.SIGTERM``) that last asked this process to stop, or None.

    ``since``: count only the signals after the first ``since`` ones (those
    of an earlier command run in the same process).
    """
    return _stop_signals[-1] if len(_stop_signals) > since else None


def stop_requested():
    """In a worker of :func:`run_in_processes`: True once it got SIGTERM or its parent died (stop the task)."""
    return _worker_stopping.is_set()


@contextmanager
def finishing():
    """In a worker: the task inside polls :func:`stop_requested` and has files to finish when it stops.

    A worker whose parent died waits for such a task to end
    (:data:`STOP_GRACE` at most) before it exits; any other task is cut short.
    """
    _worker_finishing.set()
    try:
        yield
    finally:
        _worker_finishing.clear()


@contextmanager
def sigterm_raises():
    """While inside, SIGTERM raises :class:`Terminated` (in the main thread; elsewhere nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        _stop_signals.append(signum)
        raise Terminated()

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


class ProcessDied:
    """What :func:`run_in_processes` gives for a task whose worker process died twice (once in a process of its own)."""

    def __repr__(self):
        return "ProcessDied()"


@contextmanager
def ctrl_c_sets(flag):
    """While inside, Ctrl-C or SIGTERM calls ``flag()`` instead of raising; the third one raises.

    The third raises KeyboardInterrupt (:class:`Terminated` when it is a
    SIGTERM). Yields a one-element list: the number of presses (either
    signal) so far.
    """
    presses = [0]
    if threading.current_thread() is not threading.main_thread():
        yield presses
        return
    previous = {number: signal.getsignal(number) for number in STOP_SIGNALS}

    def handler(signum, frame):
        presses[0] += 1
        _stop_signals.append(signum)
        if presses[0] == 1:
            print(f"\n{_SIGNAL_TEXT[signum]}: stopping the runs and writing partial results", file=sys.stderr,
                  flush=True)
            flag()
        elif presses[0] == 2:
            print("still stopping: each run stops at its next stop check (a fraction of a second); "
                  "Ctrl-C once more to abort without waiting", file=sys.stderr, flush=True)
        else:
            for number, action in previous.items():
                signal.signal(number, action)
            raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()

    for number in STOP_SIGNALS:
        signal.signal(number, handler)
    try:
        yield presses
    finally:
        for number, action in previous.items():
            signal.signal(number, action)


@contextmanager
def ctrl_c_held():
    """Hold SIGINT back while inside: worker processes started here inherit the mask and never see it.

    (A worker still importing when a terminal's Ctrl-C reaches the whole
    process group would otherwise die with a KeyboardInterrupt traceback
    before its initializer can ignore SIGINT; a SIGTERM then ends it
    quietly, before it took a task.) A Ctrl-C meanwhile reaches this
    process's handler on the way out.
    """
    if not hasattr(signal, "pthread_sigmask"):  # not POSIX: the initializer's SIG_IGN must do
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _worker_sigterm(signum, frame):
    _stop_signals.append(signum)
    _worker_stopping.set()  # the task stops at its next stop check; the pool then ends this process


def _watch_parent(parent):
    """In a worker: once ``parent`` is gone (however it died), ask the task to stop, let it finish, exit."""
    while os.getppid() == parent:
        time.sleep(PARENT_CHECK)
    _worker_stopping.set()
    deadline = time.monotonic() + STOP_GRACE
    while _worker_finishing.is_set() and time.monotonic() < deadline:
        time.sleep(0.01)
    os._exit(1)  # nobody is left to take a result; the pool's queue would keep this process waiting


def _start_worker(parent, initializer, initargs):
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    signal.signal(signal.SIGTERM, _worker_sigterm)
    threading.Thread(target=_watch_parent, args=(parent,), name="watch-parent", daemon=True).start()
    if initializer is not None:
        initializer(*initargs)


def _stop_workers(processes):
    """SIGTERM every worker (its task stops at its next check), then kill those still alive after the grace."""
    for process in processes:
        if process.is_alive():
            process.terminate()
    deadline = time.monotonic() + STOP_GRACE
    for process in processes:
        process.join(max(0.0, deadline - time.monotonic()))
        if process.is_alive():  # busy in an FMU that does not return
            process.kill()


@contextmanager
def _worker_pool(context, jobs, initializer, initargs):
    """A pool of worker processes; left by an exception (the abort of Ctrl-C), it stops them, never orphans them."""
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=context, initializer=_start_worker,
                               initargs=(os.getpid(), initializer, initargs))
    try:
        yield pool
    except BaseException:
        # Python < 3.14 has no public way to stop the workers
        _stop_workers(list((getattr(pool, "_processes", None) or {}).values()))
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
