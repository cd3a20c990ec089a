"""Ctrl-C: a real SIGINT to a real `servo-cosim run` keeps what was written readable and frees everything.

The subprocess tests wait for an event (rows on disk, worker processes
started), never for a fixed time, so a loaded machine only makes them slower.
"""
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from servo_cosim.scenarios.engine.fmus import Unpacked, load_system
from servo_cosim.scenarios.engine.master import Master
from servo_cosim.scenarios.output.results import read_csv
from servo_cosim.scenarios.workflows.processes import ctrl_c_sets
from servo_cosim.scenarios.workflows.run import run_scenario
from servo_cosim.scenarios.language.scenario import load

from process_table import children, group_members

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc, sends POSIX signals")
PATIENCE = 120.0  # s: the longest any wait below may take on a very loaded machine


def start(path, out, *options):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    return subprocess.Popen([sys.executable, "-m", "servo_cosim.scenarios.cli.main", "run", str(path), "--out", str(out),
                             "--no-plots", *options], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, start_new_session=True)  # its own process group, as a terminal job


def wait_for(condition, what):
    deadline = time.monotonic() + PATIENCE
    while not condition():
        assert time.monotonic() < deadline, f"gave up waiting for {what}"
        time.sleep(0.02)


def streamed_rows(out, run):
    """Lines in the CSV a run is streaming (its temporary file), 0 when there is none yet."""
    for path in Path(out).glob(f".{run}.csv.*.tmp"):
        try:
            return path.read_text().count("\n")
        except FileNotFoundError:  # renamed into place meanwhile
            return 0
    return 0


def finish(process):
    """Wait for the process; kill its group if it hangs. Returns (stdout, stderr)."""
    try:
        return process.communicate(timeout=PATIENCE)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)


def check_partial_results(out):
    """summary.json marks the run incomplete; every CSV it names parses, with one row per step done."""
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False
    for entry in summary["runs"]:
        assert entry["status"] in ("ok", "interrupted"), entry
        if entry["csv"]:
            columns, data = read_csv(out / entry["csv"])
            assert columns[0] == "time" and data.shape == (entry["steps_done"] + 1, len(columns))
            assert np.all(np.diff(data[:, 0]) > 0) and np.isfinite(data[:-1]).all()
    assert not list(out.glob(".*.tmp"))  # every streamed CSV was renamed into place
    return summary


def test_sigint_to_a_serial_run_keeps_the_rows_and_exits_130(toy_scenario, tmp_path):
    out = tmp_path / "out"
    process = start(toy_scenario(stop=5000.0), out, "--jobs", "1")  # 500 000 steps: interrupted long before
    try:
        wait_for(lambda: streamed_rows(out, "slow") > 1, "the first streamed rows")
        os.killpg(process.pid, signal.SIGINT)  # what Ctrl-C on a terminal does
    finally:
        stdout, stderr = finish(process)
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr and "interrupted: stopping the runs and writing partial results" in stderr
    slow, fast = check_partial_results(out)["runs"]
    assert slow["status"] == "interrupted" and 0 < slow["steps_done"] < slow["n_steps"]
    assert fast["status"] == "interrupted" and fast["steps_done"] == 0 and fast["csv"] is None
    wait_for(lambda: not group_members(process.pid), "the end of every process of the run")


def test_a_second_ctrl_c_does_not_fail_the_run_in_the_fmu(toy_scenario, tmp_path):
    # each step sleeps 0.2 s in the plant's Python code: the presses land in the FMU, where a
    # KeyboardInterrupt would come back as fmi2Fatal (and the instance could not be freed);
    # with steps that slow the master checks for a stop after every step
    path = toy_scenario(stop=100.0, extra="parameters = { plant.step_delay = 0.2 }")
    out = tmp_path / "out"
    process = start(path, out, "--jobs", "1", "--runs", "fast")
    try:
        wait_for(lambda: streamed_rows(out, "fast") > 1, "the first streamed rows")
        os.killpg(process.pid, signal.SIGINT)
        time.sleep(0.02)  # far less than the 0.2 s the next stop check is away
        os.killpg(process.pid, signal.SIGINT)
    finally:
        stdout, stderr = finish(process)
    assert process.returncode == 130, stderr
    assert "fmi2Fatal" not in stderr and "Traceback" not in stderr
    assert "still stopping" in stderr
    [fast] = check_partial_results(out)["runs"]
    assert fast["status"] == "interrupted" and fast["steps_done"] > 0


def test_sigint_while_the_workers_start_leaves_no_traceback_and_no_process(toy_scenario, tmp_path):
    out = tmp_path / "out"
    process = start(toy_scenario(stop=5000.0), out, "--jobs", "2")
    try:
        # the worker processes exist but are still importing (spawn): a terminal's Ctrl-C reaches them too
        wait_for(lambda: len(children(process.pid, b"spawn_main")) == 2, "the two worker processes")
        os.killpg(process.pid, signal.SIGINT)
    finally:
        stdout, stderr = finish(process)
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr
    summary = check_partial_results(out)
    assert [entry["status"] for entry in summary["runs"]] == ["interrupted", "interrupted"]
    wait_for(lambda: not group_members(process.pid), "the end of every process of the run")


def test_sigint_to_parallel_runs_keeps_their_rows(toy_scenario, tmp_path):
    out = tmp_path / "out"
    process = start(toy_scenario(stop=5000.0), out, "--jobs", "2")
    try:
        wait_for(lambda: streamed_rows(out, "slow") > 1 and streamed_rows(out, "fast") > 1, "rows of both runs")
        os.killpg(process.pid, signal.SIGINT)
    finally:
        stdout, stderr = finish(process)
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr
    summary = check_partial_results(out)
    for entry in summary["runs"]:
        assert entry["status"] == "interrupted" and 0 < entry["steps_done"] < entry["n_steps"]
    wait_for(lambda: not group_members(process.pid), "the end of every process of the run")


def test_ctrl_c_handler_stops_first_and_aborts_on_the_third_press():
    requests = []
    handler_before = signal.getsignal(signal.SIGINT)  # SIG_IGN when pytest runs in a background job
    with pytest.raises(KeyboardInterrupt):
        with ctrl_c_sets(lambda: requests.append(time.monotonic())) as presses:
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGINT)
            assert presses[0] == 2 and len(requests) == 1  # no exception yet: the runs stop on their own
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)  # interrupted by the third press
    assert signal.getsignal(signal.SIGINT) is handler_before


def test_an_interrupted_master_frees_every_instance(toy_scenario):
    system = load_system(load(toy_scenario()))
    with Unpacked(system) as unpacked:
        result = Master(system, "fast", unpacked.dirs).run(should_stop=lambda: True, chunk=20)
    # stopped after the first chunk (its length follows the speed; at most 20 steps)
    assert result.status == "interrupted" and 0 < result.steps_done <= 20
    assert result.freed == {"controller": True, "plant": True, "clock": True}


@pytest.mark.parametrize("extra, status", [
    ("", "ok"),
    ("parameters = { plant.fail_mode = 2, plant.fail_time = 0.37 }", "failed"),
])
def test_streamed_rows_stack_up_to_the_recorded_data(toy_scenario, extra, status):
    path = toy_scenario(extra=extra)
    path.write_text(path.read_text().replace("[record]", "[record]\ndecimation = 3"))
    system = load_system(load(path))
    blocks = []
    with Unpacked(system) as unpacked:
        streamed = Master(system, "fast", unpacked.dirs).run(chunk=7, rows=lambda columns, data: blocks.append(data))
        kept = Master(system, "fast", unpacked.dirs).run(chunk=7)
    assert streamed.status == kept.status == status and streamed.data is None
    assert len(blocks) > 3 and all(np.isfinite(block).all() for block in blocks[:-1])  # finished rows only
    assert np.array_equal(np.vstack(blocks), kept.data, equal_nan=True)


def test_an_earlier_summary_is_replaced_before_the_runs(toy_scenario, tmp_path, monkeypatch):
    import servo_cosim.scenarios.workflows.run as runner
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text(json.dumps({"complete": True, "runs": []}))

    def process_dies(*args, **kwargs):  # as if the process were killed during the first run
        raise SystemExit(137)

    monkeypatch.setattr(runner, "execute_run", process_dies)
    with pytest.raises(SystemExit):
        run_scenario(load_system(load(toy_scenario())), out, jobs=1, plots=False)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False
    assert [(e["name"], e["status"]) for e in summary["runs"]] == [("slow", "running"), ("fast", "running")]


def test_a_ctrl_c_during_the_clean_up_still_removes_the_extracted_fmus(toy_scenario, monkeypatch):
    import servo_cosim.scenarios.engine.fmus as fmus
    system = load_system(load(toy_scenario()))
    unpacked = Unpacked(system)
    root = Path(unpacked.root)
    assert root.is_dir()
    real_rmtree, calls = fmus.shutil.rmtree, []

    def interrupted_once(path, **options):
        calls.append(path)
        if len(calls) == 1:
            raise KeyboardInterrupt  # Ctrl-C pressed again while the folder is being removed
        real_rmtree(path, **options)

    monkeypatch.setattr(fmus.shutil, "rmtree", interrupted_once)
    with pytest.raises(KeyboardInterrupt):
        unpacked.close()
    assert not root.exists() and len(calls) == 2


def test_sigterm_to_parallel_runs_stops_them_like_ctrl_c_and_exits_143(toy_scenario, tmp_path):
    # SIGTERM to the parent alone (CI cancellation, timeout, docker stop): the workers must stop too
    out = tmp_path / "out"
    process = start(toy_scenario(stop=5000.0), out, "--jobs", "2")
    try:
        wait_for(lambda: streamed_rows(out, "slow") > 1 and streamed_rows(out, "fast") > 1, "rows of both runs")
        os.kill(process.pid, signal.SIGTERM)
    finally:
        stdout, stderr = finish(process)
    assert process.returncode == 143, stderr
    assert "Traceback" not in stderr and "terminated (SIGTERM): stopping the runs" in stderr
    summary = check_partial_results(out)  # no .tmp file, every run marked
    for entry in summary["runs"]:
        assert entry["status"] == "interrupted" and 0 < entry["steps_done"] < entry["n_steps"]
    wait_for(lambda: not group_members(process.pid), "the end of every process of the run")


def test_sigterm_while_the_workers_start_leaves_no_traceback_and_no_process(toy_scenario, tmp_path):
    out = tmp_path / "out"
    process = start(toy_scenario(stop=5000.0), out, "--jobs", "2")
    try:
        wait_for(lambda: len(children(process.pid, b"spawn_main")) == 2, "the two worker processes")
        os.killpg(process.pid, signal.SIGTERM)  # the whole group, as `timeout` does
    finally:
        stdout, stderr = finish(process)
    assert process.returncode == 143, stderr
    assert "Traceback" not in stderr
    check_partial_results(out)
    wait_for(lambda: not group_members(process.pid), "the end of every process of the run")


def test_sigterm_before_the_runs_marks_the_summary_interrupted(toy_scenario, tmp_path, monkeypatch):
    import servo_cosim.scenarios.workflows.run as runner
    from servo_cosim.scenarios.workflows.processes import Terminated

    def terminated(*args, **kwargs):  # SIGTERM while the FMUs are extracted: no stop request polled yet
        raise Terminated()

    monkeypatch.setattr(runner, "Unpacked", terminated)
    out = tmp_path / "out"
    with pytest.raises(Terminated):
        run_scenario(load_system(load(toy_scenario())), out, jobs=1, plots=False)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False
    assert [e["status"] for e in summary["runs"]] == ["interrupted", "interrupted"]


def test_workers_exit_when_their_parent_is_killed_outright(toy_scenario, tmp_path):
    out = tmp_path / "out"
    process = start(toy_scenario(stop=5000.0), out, "--jobs", "2")
    try:
        wait_for(lambda: streamed_rows(out, "slow") > 1 and streamed_rows(out, "fast") > 1, "rows of both runs")
        assert len(children(process.pid, b"spawn_main")) == 2
        os.kill(process.pid, signal.SIGKILL)  # nothing can be handled: the workers must notice it themselves
        wait_for(lambda: not group_members(process.pid), "the end of every process of the run")
    finally:
        for orphan in group_members(process.pid):  # a failed test leaves no process behind (they hold its pipes)
            os.kill(orphan, signal.SIGKILL)
        finish(process)
    assert not list(out.glob(".*.tmp"))  # each worker stopped its run and published its rows


def test_ctrl_c_handler_takes_sigterm_as_a_stop_request_and_aborts_on_the_third():
    from servo_cosim.scenarios.workflows.processes import Terminated, stopped_by
    requests = []
    handler_before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(Terminated):
        with ctrl_c_sets(lambda: requests.append(time.monotonic())) as presses:
            os.kill(os.getpid(), signal.SIGTERM)
            assert presses[0] == 1 and len(requests) == 1 and stopped_by() == signal.SIGTERM
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1.0)  # interrupted by the third
    assert signal.getsignal(signal.SIGTERM) is handler_before


SIGTERM_WHILE_BUILDING = """
import os, signal, sys, time
import servo_cosim.scenarios.cli.run as run_command
from servo_cosim.scenarios.cli.main import main

def building(*args, **kwargs):  # SIGTERM arrives while the FMUs are built: no run has started
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(30)
run_command.bound_system = building
sys.exit(main(["run", sys.argv[1], "--out", sys.argv[2], "--no-plots"]))
"""


def test_sigterm_before_any_run_exits_143_without_a_traceback(toy_scenario, tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    out = tmp_path / "out"
    done = subprocess.run([sys.executable, "-c", SIGTERM_WHILE_BUILDING, str(toy_scenario()), str(out)],
                          capture_output=True, text=True, env=env, timeout=PATIENCE)
    assert done.returncode == 143, done.stderr
    assert done.stderr.strip().splitlines() == ["servo-cosim: terminated (SIGTERM)"]
    assert not out.exists()  # the folder it claimed, still empty, is removed again
