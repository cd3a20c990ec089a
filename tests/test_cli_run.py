"""The servo-cosim command line on the toy loop: files written, overrides, parallel runs, exit status."""
import io
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from servo_cosim.scenarios import bundled_scenarios
from servo_cosim.scenarios.cli.main import main
from servo_cosim.scenarios.output.progress import Progress
from servo_cosim.scenarios.output.results import read_csv

ROOT = Path(__file__).resolve().parents[1]


def test_list_shows_every_bundled_scenario_on_one_line(capsys):
    assert main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == bundled_scenarios()
    assert {"paper", "reversal", "step", "load_disturbance"} <= set(bundled_scenarios())
    paper = next(line for line in lines if line.startswith("paper "))
    assert "100 s" in paper and "6 runs" in paper


def test_run_writes_csv_summary_and_figures(toy_scenario, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(toy_scenario()), "--out", str(out), "--jobs", "1"]) == 0
    stdout = capsys.readouterr().out
    assert "toy: 2 runs in this process, 100 steps of 0.01 s each" in stdout
    assert "RMS(slow)/RMS" in stdout and "wrote 2 CSV files, summary.json, 3 figures" in stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"] == "toy" and summary["complete"] is True
    assert [r["name"] for r in summary["runs"]] == ["slow", "fast"]
    for entry in summary["runs"]:
        assert {"name", "mode", "rms_error", "max_error", "reversal_peak_error", "improvement_over_baseline"} <= set(entry)
    slow, fast = summary["runs"]
    assert (slow["mode"], fast["mode"]) == (1.0, 5.0)
    assert slow["improvement_over_baseline"] == 1.0
    assert fast["improvement_over_baseline"] == pytest.approx(slow["rms_error"] / fast["rms_error"], rel=1e-12)
    columns, data = read_csv(out / "fast.csv")
    assert columns[0] == "time" and columns[1:3] == ["clock.r", "plant.y"]
    assert data.shape == (101, 8) and data[-1, 0] == pytest.approx(1.0)
    assert sorted(p.name for p in out.glob("*.png")) == ["comparison.png", "fast.png", "slow.png"]
    # the metrics come from the full-rate error, reproduced here from the (undecimated) CSV
    e = data[:, 1] - data[:, 2]
    assert fast["rms_error"] == pytest.approx(np.sqrt(np.mean(e * e)), rel=1e-9)


def test_overrides_of_stop_step_and_ordering(toy_scenario, tmp_path):
    out = tmp_path / "out"
    assert main(["run", str(toy_scenario()), "--out", str(out), "--stop-time", "0.5", "--step", "0.005",
                 "--ordering", "jacobi", "--runs", "fast", "--no-plots"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["experiment"] == {"start": 0.0, "stop": 0.5, "step": 0.005, "ordering": "jacobi",
                                     "decimation": 1}
    assert [r["name"] for r in summary["runs"]] == ["fast"]
    assert read_csv(out / "fast.csv")[1].shape == (101, 8)
    assert not list(out.glob("*.png"))


def test_parallel_runs_equal_the_serial_ones(toy_scenario, tmp_path, capsys):
    path = toy_scenario()
    assert main(["run", str(path), "--out", str(tmp_path / "serial"), "--jobs", "1", "--no-plots"]) == 0
    assert main(["run", str(path), "--out", str(tmp_path / "parallel"), "--jobs", "2", "--no-plots"]) == 0
    assert "toy: 2 runs in 2 parallel processes" in capsys.readouterr().out
    for run in ("slow", "fast"):
        assert (tmp_path / "serial" / f"{run}.csv").read_bytes() == (tmp_path / "parallel" / f"{run}.csv").read_bytes()


def test_a_failed_simulation_exits_1_and_names_the_fmu(toy_scenario, tmp_path, capsys):
    path = toy_scenario(extra="parameters = { plant.fail_mode = 2, plant.fail_time = 0.5 }")
    assert main(["run", str(path), "--out", str(tmp_path), "--jobs", "1", "--no-plots"]) == 1
    err = capsys.readouterr().err
    assert "servo-cosim: run 'fast': FMU 'plant' (ToyPlant, ToyPlant.fmu) returned fmi2Discard from fmi2DoStep " \
           "at t = 0.5 s; its log: Error: toy plant gives up at t = 0.500" in err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [r["status"] for r in summary["runs"]] == ["ok", "failed"] and summary["complete"] is False


def test_ctrl_c_writes_partial_results_marked_incomplete(toy_scenario, tmp_path, capsys):
    out = tmp_path / "out"
    path = toy_scenario(stop=1000.0)  # 100 000 steps: far longer than the 0.5 s before Ctrl-C
    handler_before = signal.getsignal(signal.SIGINT)  # SIG_IGN when pytest runs in a background job
    timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    try:
        status = main(["run", str(path), "--out", str(out), "--jobs", "1", "--no-plots"])
    finally:
        timer.cancel()
    assert status == 130
    assert "interrupted: stopping the runs and writing partial results" in capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    slow, fast = summary["runs"]
    assert summary["complete"] is False
    assert slow["status"] == "interrupted" and not slow["complete"] and 0 < slow["steps_done"] < 100000
    assert slow["rms_error"] is not None  # over the part that ran
    assert fast["status"] == "interrupted" and fast["steps_done"] == 0 and fast["csv"] is None
    assert len(read_csv(out / "slow.csv")[1]) == slow["steps_done"] + 1
    # the handler is gone again: the test process gets its usual Ctrl-C back
    assert signal.getsignal(signal.SIGINT) is handler_before


def test_ctrl_c_stops_parallel_workers(toy_scenario, tmp_path):
    out = tmp_path / "out"
    path = toy_scenario(stop=6000.0)  # 600 000 steps: still running when Ctrl-C comes 2 s after the first line
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    process = subprocess.Popen([sys.executable, "-m", "servo_cosim.scenarios.cli.main", "run", str(path), "--out", str(out),
                                "--jobs", "2", "--no-plots"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, env=env, start_new_session=True)
    try:
        assert "2 parallel processes" in process.stdout.readline()
        time.sleep(2.0)
        os.killpg(process.pid, signal.SIGINT)  # what Ctrl-C on a terminal does: the whole group
        stdout, stderr = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False
    for entry in summary["runs"]:
        assert entry["status"] == "interrupted" and entry["steps_done"] < entry["n_steps"]
        if entry["steps_done"]:
            assert len(read_csv(out / entry["csv"])[1]) == entry["steps_done"] + 1


class FakeTerminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_is_a_bar_on_a_terminal_and_plain_lines_elsewhere():
    terminal = FakeTerminal()
    bar = Progress("paper", 2, "run", stream=terminal, started=time.perf_counter() - 30.0, fractional=True)
    bar.update(1.5)
    bar.close()
    drawn = terminal.getvalue()
    assert "\r" in drawn and "paper:  75%" in drawn and "1.5/2" in drawn
    assert "[00:3" in drawn  # the clock counts from `started` (e.g. before the FMU build), not from the bar
    pipe = io.StringIO()
    plain = Progress("paper", 2, "run", stream=pipe, lines=4, started=time.perf_counter() - 30.0)
    for done in (0.1, 0.2, 0.5, 0.6, 1.0, 1.7, 2.0):
        plain.update(done)
    plain.close()
    lines = pipe.getvalue().splitlines()
    assert "\r" not in pipe.getvalue()
    assert [line.split(",")[0] for line in lines] == ["paper: 0.5/2 runs", "paper: 1/2 runs", "paper: 1.7/2 runs",
                                                      "paper: 2/2 runs"]  # a line per quarter done
    assert all(30.0 <= float(line.split(", ")[1].split()[0]) < 60.0 for line in lines)


def test_run_prints_plain_progress_lines_when_not_on_a_terminal(toy_scenario, tmp_path, capsys, monkeypatch):
    import servo_cosim.scenarios.engine.fmus as fmus
    real_locate = fmus.locate

    def slow_build(*args, **kwargs):  # as if the FMUs took 1 s to build
        time.sleep(1.0)
        return real_locate(*args, **kwargs)

    monkeypatch.setattr(fmus, "locate", slow_build)
    assert main(["run", str(toy_scenario()), "--out", str(tmp_path / "out"), "--jobs", "1", "--no-plots"]) == 0
    out = capsys.readouterr().out  # not a terminal, as in a CI log
    lines = [line for line in out.splitlines() if line.startswith("toy: ") and " runs, " in line]
    assert len(lines) >= 2 and lines[-1].startswith("toy: 2/2 runs, ") and "\r" not in out
    # the clock starts with the command, the FMU build included
    assert all(float(line.split(", ")[1].split()[0]) >= 1.0 for line in lines)


def test_ctrl_c_does_not_wait_for_the_figures(toy_scenario, tmp_path, capsys):
    out = tmp_path / "out"
    timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    try:
        status = main(["run", str(toy_scenario(stop=1000.0)), "--out", str(out), "--jobs", "1"])  # plots on
    finally:
        timer.cancel()
    assert status == 130
    assert json.loads((out / "summary.json").read_text())["complete"] is False
    assert not list(out.glob("*.png"))
    assert "wrote 1 CSV files, summary.json to" in capsys.readouterr().out


def test_build_command_builds_the_named_fmu(tmp_path, capsys):
    assert main(["build", "ReferenceTrajectory", "--fmu-dir", str(tmp_path)]) == 0
    assert capsys.readouterr().out == (f"FMUs: {tmp_path} (building into it)\n"
                                       f"built {tmp_path / 'ReferenceTrajectory.fmu'}\n")
    assert main(["build", "ReferenceTrajectroy", "--fmu-dir", str(tmp_path)]) == 2
    assert "unknown FMU 'ReferenceTrajectroy' (did you mean 'ReferenceTrajectory'?)" in capsys.readouterr().err
