"""Worker processes (scenarios/workflows/processes.py): a task whose process dies fails alone, the others complete.

The tasks are Python expressions run by ``eval`` in the workers: a builtin
function, which a spawned process can unpickle without importing this file.
"""
import os
import signal
import sys

import pytest

from servo_cosim.scenarios.workflows.processes import ProcessDied, run_in_processes

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="a process that exits hard")


def test_a_task_whose_process_dies_fails_alone_and_the_others_complete():
    tasks = ["1 + 1", "__import__('os')._exit(3)", "2 * 3", "sum(range(4))", "__import__('os').getpid()"]
    finished = []
    results = run_in_processes(eval, tasks, 2, done=lambda index, result: finished.append(index))
    assert (results[0], results[2], results[3]) == (2, 6, 6)
    assert isinstance(results[1], ProcessDied)  # run again alone, it died again
    assert results[4] != os.getpid()  # in a worker, not here
    assert sorted(finished) == [0, 1, 2, 3, 4]  # every task reported once, the dead one included


def test_workers_ignore_ctrl_c():  # the parent handles it
    results = run_in_processes(eval, ["__import__('signal').getsignal(__import__('signal').SIGINT)"] * 2, 2)
    assert results == [signal.SIG_IGN, signal.SIG_IGN]


def test_a_worker_given_sigterm_asks_its_task_to_stop():
    # the task signals its own process, then reads the stop request its tasks poll
    task = ("(__import__('os').kill(__import__('os').getpid(), 15), __import__('time').sleep(0.2), "
            "__import__('servo_cosim.scenarios.workflows.processes', fromlist=['_']).stop_requested())[2]")
    assert run_in_processes(eval, [task, "1"], 2) == [True, 1]
