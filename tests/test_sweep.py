"""``servo-cosim sweep``: the study file, the cases, where they run, resume, lost workers, Ctrl-C.

The small study: the bundled ``step`` scenario cut to 0.4 s, a relative
friction axis of 4 values and an encoder-noise axis of 2 (8 cases, 2 runs
each). Its metrics are the same, bit for bit, in this process, in 2 worker
processes and on a 2-worker Dask LocalCluster.
"""
import csv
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

from servo_cosim.scenarios.cli.main import main
from servo_cosim.scenarios.language.study import load_study, case_values
from servo_cosim.scenarios.workflows.cases import torque_roughness
from servo_cosim.scenarios.workflows.sweep import prepare, sweep

ROOT = Path(__file__).resolve().parents[1]
METRICS = ("case", "friction", "noise", "run", "mode", "rms_error", "max_error", "reversal_peak_error",
           "improvement_over_baseline", "torque_roughness", "status")

SMALL = """
description = "friction levels x encoder noise on a short step"
scenario = "step"
runs = ["fuzzy_observer"]
stop = {stop}

[[axes]]
name = "friction"
variables = ["plant.Fc_pos", "plant.Fs_pos", "plant.Fc_neg", "plant.Fs_neg"]
values = [0.8, 1.0, 1.2, 1.4]
relative = true

[[axes]]
name = "noise"
variables = ["plant.position_noise_std"]
values = [0.0, 1e-5]
"""


def study_file(tmp_path, stop=0.4, text=SMALL):
    path = tmp_path / "small.toml"
    path.write_text(text.format(stop=stop))
    return path


def metric_rows(folder):
    with open(folder / "cases.csv", newline="") as stream:
        return [{k: row[k] for k in METRICS} for row in csv.DictReader(stream)]


def test_cases_are_the_grid_with_relative_values_and_the_baseline_is_added(tmp_path):
    prepared = prepare(load_study(study_file(tmp_path)))
    assert prepared.runs == ["pd_only", "fuzzy_observer"]  # the baseline comes first, always
    tasks = list(prepared.cases())
    assert prepared.count == len(tasks) == 8 and len({t["key"] for t in tasks}) == 8
    assert tasks[2]["labels"] == {"friction": 1.0, "noise": 0.0}
    settings = tasks[7]["scenario"].settings["plant"]
    assert settings["position_noise_std"] == 1e-5
    assert settings["Fs_neg"] == 1.4 * 0.08 and settings["Fc_pos"] == 1.4 * 0.015
    again = prepare(load_study(study_file(tmp_path)))
    assert [t["key"] for t in again.cases()] == [t["key"] for t in tasks]  # keys are content hashes


def test_samples_are_seeded_and_drawn_per_grid_point(tmp_path):
    text = SMALL.split("[[axes]]")[0] + """
[[axes]]
name = "sigma0"
variables = ["plant.sigma0"]
values = [0.5, 2.0]
relative = true

[samples]
count = 3
seed = 5
[[samples.variables]]
variable = "plant.J"
distribution = "normal"
mean = 1.0
std = 0.1
relative = true
"""
    study = load_study(study_file(tmp_path, text=text))
    cases = list(case_values(study, lambda name: {"plant.sigma0": 980.0, "plant.J": 0.001}[name]))
    assert len(cases) == 6 and [c[0]["sample"] for c in cases] == [0, 1, 2, 0, 1, 2]
    assert cases == list(case_values(study, lambda name: {"plant.sigma0": 980.0, "plant.J": 0.001}[name]))
    draws = [c[0]["plant.J"] for c in cases]
    assert len(set(draws)) == 6 and all(0.5 < d < 1.5 for d in draws)
    assert cases[4][1] == {"plant.sigma0": 2.0 * 980.0, "plant.J": draws[4] * 0.001}


@pytest.mark.parametrize("text, fragment", [
    ('scenario = "step"\n[[axes]]\nvariables = ["plant.sigma0"]\n', "give either values"),
    ('scenario = "step"\nrunz = 1\n', "runz"),
    ('scenario = "step"\n[[axes]]\nvariables = ["plant.sigma"]\nvalues = [1.0]\n', "did you mean 'sigma2'"),
    ('scenario = "step"\n[[axes]]\nvariables = ["plant.noise_seed"]\nvalues = [1.5]\n', "is an Integer"),
    ('scenario = "step"\nruns = ["fuzzy"]\n', "no run 'fuzzy'"),
    ('scenario = "step"\n[samples]\ncount = 2\n[[samples.variables]]\nvariable = "plant.J"\n'
     'distribution = "gaussian"\n', "unknown distribution 'gaussian'"),
    ('scenario = "step"\n[[axes]]\nvariables = ["experiment.start"]\nvalues = [1.0]\n',
     "a case can set experiment.step or experiment.stop of the experiment"),
    ('scenario = "step"\n[samples]\ncount = 2\n[[samples.variables]]\nvariable = "experiment.step"\n'
     'distribution = "uniform"\nlow = 0.001\nhigh = 0.002\n', "experiment.step cannot be drawn at random"),
    ('scenario = "step"\n[[conditions]]\nname = "odd step"\nvalues = { "experiment.step" = -0.001 }\n',
     "case 1 (condition = odd step)"),
    ('scenario = "step"\n[[conditions]]\nname = "tiny step"\nvalues = { "experiment.step" = 1.5e-10 }\n',
     "case 1 (condition = tiny step): (stop - start) / step = 2e+10 steps, more than the 1000000000 a run may have"),
])
def test_a_bad_study_exits_2_naming_the_key(tmp_path, capsys, text, fragment):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert fragment in err and len(err.strip().splitlines()) == 1, err


def test_torque_roughness_is_the_rms_about_the_moving_average():
    step = 1e-3
    t = np.arange(0, 1, step)
    smooth = 0.1 * np.sin(2 * np.pi * t)
    chatter = smooth + 0.01 * (-1.0) ** np.arange(t.size)
    assert torque_roughness(smooth, step) < 1e-3
    assert torque_roughness(chatter, step) == pytest.approx(0.01, rel=0.02)
    assert torque_roughness(smooth[:5], step) is None


@pytest.mark.slow
def test_serial_two_processes_and_dask_give_the_same_metrics_bit_for_bit(tmp_path, capsys):
    path = study_file(tmp_path)
    assert main(["sweep", str(path), "--out", str(tmp_path / "serial"), "--jobs", "1"]) == 0
    assert main(["sweep", str(path), "--out", str(tmp_path / "jobs"), "--jobs", "2", "--no-plots"]) == 0
    assert main(["sweep", str(path), "--out", str(tmp_path / "dask"), "--dask", "local:2", "--no-plots"]) == 0
    serial = metric_rows(tmp_path / "serial")
    assert len(serial) == 16 and {row["status"] for row in serial} == {"ok"}
    assert metric_rows(tmp_path / "jobs") == serial
    assert metric_rows(tmp_path / "dask") == serial
    assert float(serial[0]["improvement_over_baseline"]) == 1.0
    assert (tmp_path / "serial" / "heatmap_fuzzy_observer.png").is_file()
    study = json.loads((tmp_path / "serial" / "study.json").read_text())
    assert study["complete"] and len(study["cases"]) == 8 and study["runs"] == ["pd_only", "fuzzy_observer"]
    # the same study again: every case is in the folder, none runs
    capsys.readouterr()
    assert main(["sweep", str(path), "--out", str(tmp_path / "serial"), "--jobs", "1", "--no-plots"]) == 0
    assert "cases: 8 already in" in capsys.readouterr().out and metric_rows(tmp_path / "serial") == serial


@pytest.mark.slow
def test_a_killed_dask_worker_loses_no_case(tmp_path):
    from distributed import Client, LocalCluster
    prepared = prepare(load_study(study_file(tmp_path, stop=1.0)))
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        killed = []

        def kill_one():
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and len(list((tmp_path / "out" / "cases").glob("*.json"))) < 2:
                time.sleep(0.05)
            pids = client.run(os.getpid)
            pid = next(iter(pids.values()))
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)
        thread = threading.Thread(target=kill_one)
        thread.start()
        summary = sweep(prepared, tmp_path / "out", dask=cluster.scheduler_address, plots=False)
        thread.join()
    assert killed
    rows = metric_rows(tmp_path / "out")
    assert len(rows) == 16 and {row["status"] for row in rows} == {"ok"}, summary["statuses"]
    serial = sweep(prepared, tmp_path / "serial", jobs=1, plots=False)
    assert serial["complete"] and metric_rows(tmp_path / "serial") == rows


@pytest.mark.slow
def test_a_study_interrupted_with_ctrl_c_resumes_with_the_missing_cases_only(tmp_path):
    path = study_file(tmp_path, stop=1.0)
    out = tmp_path / "out"
    command = [sys.executable, "-m", "servo_cosim.scenarios.cli.main", "sweep", str(path), "--out", str(out), "--jobs", "1",
               "--no-plots"]
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and len(list((out / "cases").glob("*.json"))) < 3:
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    finished = len(list((out / "cases").glob("*.json")))
    assert 3 <= finished < 8
    rows = metric_rows(out)
    assert len(rows) == 16 and sum(row["status"] == "not run" for row in rows) == 2 * (8 - finished)
    again = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert f"cases: {finished} already in {out / 'cases'}, {8 - finished} run\n" in again.stdout
    assert {row["status"] for row in metric_rows(out)} == {"ok"}


def test_the_bundled_robustness_study_has_whole_periods_and_its_conditions():
    prepared = prepare(load_study("robustness"))
    assert prepared.warnings == []
    assert prepared.runs == ["pd_only", "fuzzy_observer", "lugre_observer", "fuzzy_observer_eso"]
    tasks = list(prepared.cases())
    conditions = {task["labels"]["condition"]: task["scenario"].settings for task in tasks}
    assert len(conditions) == 20 and conditions["nominal"] == {}
    assert conditions["sigma0 x0.5"] == {"plant": {"sigma0": 490.0}}
    # without a velocity sensor each run differentiates the encoder its own way
    assert conditions["encoder 16 bit, qd from encoder"] == {"plant": {"encoder_resolution": 2 * np.pi / 2 ** 16}}
    for task in tasks:
        labels = task["labels"]
        sources = {run.name: run.parameters["controller"].get("velocity_source") for run in task["scenario"].runs}
        encoder = labels["condition"].endswith("qd from encoder")
        assert sources["fuzzy_observer_eso"] == (3 if encoder else None)
        assert {sources[run] for run in ("pd_only", "fuzzy_observer", "lugre_observer")} == {2 if encoder else None}
        assert task["settings"] == {k: v for k, v in task["settings"].items() if not k.startswith("experiment.")}
    experiments = {task["labels"]["condition"]: task["scenario"].experiment for task in tasks}
    assert (experiments["nominal"].step, experiments["nominal"].stop) == (0.001, 100.0)
    assert (experiments["step 2 ms"].step, experiments["step 2 ms"].stop) == (0.002, 100.0)
    assert (experiments["step 0.5 ms"].step, experiments["step 0.5 ms"].stop) == (0.0005, 100.0)
    assert (experiments["slower motion (0.05 Hz)"].step, experiments["slower motion (0.05 Hz)"].stop) == (0.001, 200.0)
    assert conditions["slower motion (0.05 Hz)"] == {"reference": {"frequency": 0.05}}


def test_a_case_sets_the_experiments_step_and_stop_and_its_key_follows(tmp_path):
    text = SMALL.replace("[[axes]]\nname = \"noise\"", "[[axes]]\nname = \"step\"\nvariables = [\"experiment.step\"]\n"
                         "values = [1.0, 2.0]\nrelative = true\n\n[[axes]]\nname = \"noise\"")
    prepared = prepare(load_study(study_file(tmp_path, text=text)))
    tasks = list(prepared.cases())
    steps = [task["scenario"].experiment.step for task in tasks]
    assert steps == [0.001, 0.001, 0.002, 0.002] * 4  # step (relative to the base 1 ms) x noise, per friction
    assert all(task["scenario"].experiment.stop == 0.4 for task in tasks)
    assert all(task["scenario"].settings.get("experiment") is None for task in tasks)
    assert len({t["key"] for t in tasks}) == 16  # the experiment is part of each case's key


def test_a_stop_time_that_cuts_a_reference_period_is_warned_about(tmp_path, capsys):
    assert main(["run", "paper", "--stop-time", "0.2", "--runs", "pd_only,fuzzy_observer", "--no-plots",
                 "--out", str(tmp_path / "out")]) == 0
    warnings = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert warnings == [f"servo-cosim: warning: {ROOT / 'scenarios/bundled/paper.toml'}: 0.2 s is 0.002 periods of "
                        f"'reference' (period 100 s); metrics over a part of a period depend on which part: use a "
                        f"whole number of periods"]
    text = SMALL.replace('scenario = "step"', 'scenario = "paper"').replace("runs = [\"fuzzy_observer\"]", "")
    prepared = prepare(load_study(study_file(tmp_path, stop=40.0, text=text)))
    assert len(prepared.warnings) == 1 and prepared.warnings[0].startswith("every case: 40 s is 0.4 periods")


def test_a_conditions_values_for_one_run_win_over_its_values_for_that_run_only(tmp_path):
    text = """
scenario = "step"
runs = ["pd_only", "fuzzy_observer"]
stop = 0.2

[[conditions]]
name = "both"
values = { "controller.velocity_source" = 2, "plant.sigma0" = 490.0 }
runs = { fuzzy_observer = { "controller.velocity_source" = 1, "controller.K" = 0.2 } }

[[conditions]]
name = "plain"
"""
    path = tmp_path / "per_run.toml"
    path.write_text(text)
    prepared = prepare(load_study(path))
    both, plain = prepared.cases()
    assert both["scenario"].settings == {"plant": {"sigma0": 490.0}}
    assert both["run_settings"] == {"fuzzy_observer": {"controller.velocity_source": 1, "controller.K": 0.2}}
    runs = {run.name: run.parameters["controller"] for run in both["scenario"].runs}
    assert runs["pd_only"]["velocity_source"] == 2 and "K" not in runs["pd_only"]
    assert runs["fuzzy_observer"]["velocity_source"] == 1 and runs["fuzzy_observer"]["K"] == 0.2
    assert both["scenario"].run("fuzzy_observer").parameters["controller"]["K"] == 0.2  # no stale run index
    assert plain["run_settings"] == {} and plain["scenario"].settings == {}
    assert both["key"] != plain["key"]
    base = {run.name: run.parameters for run in plain["scenario"].runs}
    assert "velocity_source" not in base["fuzzy_observer"]["controller"]  # the base scenario is untouched


@pytest.mark.parametrize("runs, fragment", [
    ('{ fuzzy = { "controller.K" = 0.2 } }', "values for the run 'fuzzy', which the study does not run"),
    ('{ fuzzy_observer = { "experiment.step" = 0.002 } }', "experiment.step is the same for every run of a case"),
    ('{ fuzzy_observer = 2 }', "expected values for single runs"),
    ('{ fuzzy_observer = { "controller.Kx" = 0.2 } }', "Kx"),
])
def test_a_bad_run_value_of_a_condition_exits_2_naming_it(tmp_path, capsys, runs, fragment):
    path = tmp_path / "bad.toml"
    path.write_text(f'scenario = "step"\nruns = ["pd_only", "fuzzy_observer"]\n[[conditions]]\nname = "c"\nruns = {runs}\n')
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert fragment in err and len(err.strip().splitlines()) == 1, err
@pytest.mark.parametrize("address, fragment", [
    ("scheduler", "'scheduler' is no Dask address (missing port number"),
    ("http://scheduler:8786", "unknown protocol 'http'"),
    ("tcp://:8786", "needs a host and a port"),
    ("local:0", "expected local:N with N from 1 to 256"),
])
def test_a_dask_address_that_is_not_one_fails_at_once(tmp_path, capsys, address, fragment):
    assert main(["sweep", str(study_file(tmp_path)), "--out", str(tmp_path / "out"), "--dask", address]) == 2
    out, err = capsys.readouterr()
    assert fragment in err and "local:N" in err and len(err.strip().splitlines()) == 1, err
    assert out == "" and not (tmp_path / "out").exists()  # before any FMU is built or case bound


def test_a_case_is_bound_once(tmp_path, monkeypatch):
    import servo_cosim.scenarios.workflows.sweep as sweeping
    calls = []
    real_bind = sweeping.bind
    monkeypatch.setattr(sweeping, "bind", lambda *args: calls.append(args) or real_bind(*args))
    prepared = prepare(load_study(study_file(tmp_path)))
    assert len(calls) == 1 + 3 + 1  # up front: each value of each axis once (the first point has the first of each)
    calls.clear()
    tasks = list(prepared.cases())
    assert len(calls) == len(tasks) == 8
    assert all(task["system"].scenario is task["scenario"] for task in tasks)  # the task carries it bound
