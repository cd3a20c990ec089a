"""``servo-cosim sweep`` against careless input and a hostile machine.

Case files that are not results, a variable set in two places, counts too
large to run, writes that fail, a large study (made as it runs, progress from
the first case), a Dask cluster that loses every worker.
"""
import csv
import errno
import io
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

import pytest

from servo_cosim.scenarios.cli.main import main
from servo_cosim.scenarios.language.study import load_study
from servo_cosim.scenarios.output.results import LOCK_FILE
import servo_cosim.scenarios.workflows.sweep as sweeping
from servo_cosim.scenarios.workflows.sweep import prepare, sweep

TINY = """
scenario = "step"
runs = ["fuzzy_observer"]
stop = {stop}

[[axes]]
name = "friction"
variables = ["plant.Fc_pos"]
values = [0.8, 1.0, 1.2, 1.4, 1.6, 1.8]
relative = true
"""


def tiny_study(tmp_path, stop=0.01, text=TINY):
    path = tmp_path / "tiny.toml"
    path.write_text(text.format(stop=stop))
    return path


def statuses(folder):
    with open(folder / "cases.csv", newline="") as stream:
        return [row["status"] for row in csv.DictReader(stream)]


def hidden(folder):
    """The temporary files left in the output folder and its cases (not the lock by which a sweep holds it)."""
    return sorted(p.name for p in [*folder.glob(".*"), *(folder / "cases").glob(".*")] if p.name != LOCK_FILE)


# -- resume ------------------------------------------------------------------------------------------

def test_case_files_that_are_no_result_of_their_case_are_run_again_and_counted(tmp_path, capsys):
    path, out = tiny_study(tmp_path), tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--jobs", "1", "--no-plots"]) == 0
    files = sorted((out / "cases").glob("*.json"), key=lambda p: p.stat().st_mtime_ns)
    assert len(files) == 6
    other = files[5].read_text()
    damaged = {files[0]: "{}", files[1]: "null", files[2]: '{"key": "x", "runs": 3}',
               files[3]: other, files[4]: other[: len(other) // 2]}  # another case's result, a file cut short
    for file, text in damaged.items():
        file.write_text(text)
    capsys.readouterr()
    assert main(["sweep", str(path), "--out", str(out), "--jobs", "1", "--no-plots"]) == 0
    printed = capsys.readouterr().out
    assert "cases: 1 already in" in printed and "5 run, 5 case files that held no finished result" in printed
    assert set(statuses(out)) == {"ok"}
    study = json.loads((out / "study.json").read_text())
    assert study["case_files"] == {"kept": 1, "invalid_run_again": 5, "run": 5} and study["complete"]
    for file in damaged:  # each replaced by its own case's result
        assert json.loads(file.read_text())["key"] == file.stem


# -- a variable set twice ------------------------------------------------------------------------------

AXIS = '[[axes]]\nname = "{name}"\nvariables = {variables}\nvalues = [1.0, 2.0]\n'


def axis_range(num):
    return f'[[axes]]\nname = "a"\nvariables = ["plant.J"]\nrange = {{ start = 1.0, stop = 2.0, num = {num} }}\n'


@pytest.mark.parametrize("body, here, there", [
    (AXIS.format(name="a", variables='["plant.sigma0"]') + AXIS.format(name="b", variables='["plant.sigma0"]'),
     "axes[2].variables[1]", "axes[1].variables[1]"),
    (AXIS.format(name="a", variables='["plant.J", "plant.J"]'), "axes[1].variables[2]", "axes[1].variables[1]"),
    ('[[conditions]]\nname = "c"\nvalues = { "plant.J" = 0.001 }\n' + AXIS.format(name="a", variables='["plant.J"]'),
     "axes[1].variables[1]", "conditions[1].values.plant.J"),
    ('[[conditions]]\nname = "c"\nvalues = { "plant.J" = 0.001 }\nscale = { "plant.J" = 2.0 }\n',
     "conditions[1].scale.plant.J", "conditions[1].values.plant.J"),
    ('[[conditions]]\nname = "c"\nruns = { fuzzy_observer = { "plant.J" = 0.001 } }\n'
     + AXIS.format(name="a", variables='["plant.J"]'), "axes[1].variables[1]", "conditions[1].runs.fuzzy_observer.plant.J"),
    (AXIS.format(name="a", variables='["plant.J"]') + '[samples]\ncount = 2\n[[samples.variables]]\n'
     'variable = "plant.J"\ndistribution = "uniform"\nlow = 0.5\nhigh = 2.0\n', "samples.variables[1].variable",
     "axes[1].variables[1]"),
])
def test_a_variable_set_in_two_places_is_refused_naming_both(tmp_path, capsys, body, here, there):
    path = tmp_path / "twice.toml"
    path.write_text('scenario = "step"\nruns = ["fuzzy_observer"]\n' + body)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert f": {here}: " in err and f"set here and in {there}" in err, err


def test_conditions_that_set_the_same_variable_are_values_of_one_axis(tmp_path):
    path = tmp_path / "conditions.toml"
    path.write_text('scenario = "step"\n[[conditions]]\nname = "a"\nvalues = { "plant.J" = 0.001 }\n'
                    '[[conditions]]\nname = "b"\nscale = { "plant.J" = 2.0 }\n'
                    'runs = { fuzzy_observer = { "controller.K" = 0.2 } }\n'
                    '[[conditions]]\nname = "c"\nvalues = { "controller.K" = 0.3 }\n'
                    'runs = { fuzzy_observer = { "controller.K" = 0.2 } }\n')
    assert [axis.name for axis in load_study(path).axes] == ["condition"]


# -- bounds ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("body, options, fragment", [
    (axis_range(100001), [], "axes[1].range.num: expected a whole number from 2 to 100000"),
    ('[samples]\ncount = 1000001\n[[samples.variables]]\nvariable = "plant.J"\ndistribution = "normal"\n'
     'mean = 1.0\nstd = 0.1\n', [], "samples.count: expected the number of draws per grid point, 1 to 1000000"),
    ('[samples]\ncount = 2\nseed = 9223372036854775808\n[[samples.variables]]\nvariable = "plant.J"\ndistribution = "normal"\n'
     'mean = 1.0\nstd = 0.1\n', [], "samples.seed: expected the seed of the draws, 0 to"),
    (axis_range(2000) + '[samples]\ncount = 1000\n[[samples.variables]]\n'
     'variable = "plant.sigma0"\ndistribution = "normal"\nmean = 1.0\nstd = 0.1\n', [],
     "2000000 cases (2000 x 1000 draws); a study has at most 1000000"),
    ("", ["--jobs", "100000"], "--jobs: 100000 worker processes; give 1 to 256"),
    ("", ["--dask", "local:100000"], "expected local:N with N from 1 to 256"),
])
def test_a_count_beyond_its_bound_is_refused_before_anything_runs(tmp_path, capsys, body, options, fragment):
    path = tmp_path / "big.toml"
    path.write_text('scenario = "step"\n' + body)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), *options]) == 2
    err = capsys.readouterr().err
    assert fragment in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out").exists()


# -- writes that fail --------------------------------------------------------------------------------

def test_a_full_disk_stops_the_sweep_in_one_line_and_leaves_no_partial_file(tmp_path, capsys, monkeypatch):
    real = sweeping.atomic_write
    written = []

    def filling(path, *args, **kwargs):
        if Path(path).parent.name == "cases":
            if len(written) == 2:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
            written.append(path)
        return real(path, *args, **kwargs)
    monkeypatch.setattr(sweeping, "atomic_write", filling)
    out = tmp_path / "out"
    assert main(["sweep", str(tiny_study(tmp_path)), "--out", str(out), "--jobs", "1", "--no-plots"]) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert "cannot write" in err and "No space left on device" in err and "run the same command again" in err
    assert len(list((out / "cases").glob("*.json"))) == 2 and hidden(out) == []
    assert not (out / "cases.csv").exists()
    study = json.loads((out / "study.json").read_text())
    assert study["error"].startswith("cannot write") and not study["complete"]
    monkeypatch.setattr(sweeping, "atomic_write", real)  # room again: the resume runs the 4 others
    assert main(["sweep", str(tiny_study(tmp_path)), "--out", str(out), "--jobs", "1", "--no-plots"]) == 0
    assert "cases: 2 already in" in capsys.readouterr().out and set(statuses(out)) == {"ok"}


def test_a_study_summary_that_cannot_be_written_is_one_line_too(tmp_path, capsys, monkeypatch):
    real = sweeping.atomic_write

    def refusing(path, *args, **kwargs):
        if Path(path).name == "study.json":
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
        return real(path, *args, **kwargs)
    monkeypatch.setattr(sweeping, "atomic_write", refusing)
    out = tmp_path / "out"
    assert main(["sweep", str(tiny_study(tmp_path)), "--out", str(out), "--jobs", "2", "--no-plots"]) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and f"cannot write {out / 'study.json'}: Read-only file system" in err
    assert hidden(out) == [] and len(list((out / "cases").glob("*.json"))) == 6


class FullAtClose:
    """A file whose buffered rest the disk refuses when it is closed (what a full disk does to buffered writes)."""

    def __init__(self, handle):
        self.handle, self.name = handle, handle.name

    def write(self, text):
        return self.handle.write(text)

    def close(self):
        self.handle.close()
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_a_disk_that_fills_while_the_rows_are_buffered_is_one_line_and_no_file_stays(tmp_path, capsys, monkeypatch):
    real = sweeping.tempfile.NamedTemporaryFile
    monkeypatch.setattr(sweeping.tempfile, "NamedTemporaryFile", lambda *a, **k: FullAtClose(real(*a, **k)))
    out = tmp_path / "out"
    assert main(["sweep", str(tiny_study(tmp_path)), "--out", str(out), "--jobs", "1", "--no-plots"]) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and f"cannot write {out / 'cases.csv'}: No space left on device" in err
    assert hidden(out) == [] and not (out / "cases.csv").exists()
    assert json.loads((out / "study.json").read_text())["error"].startswith(f"cannot write {out / 'cases.csv'}")


def test_a_cases_folder_that_cannot_be_made_is_one_line(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "cases").write_text("a file where the folder goes")
    assert main(["sweep", str(tiny_study(tmp_path)), "--out", str(out), "--jobs", "1", "--no-plots"]) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and f"cannot write {out / 'cases'}" in err, err


# -- a large study -----------------------------------------------------------------------------------

LARGE = """
scenario = "step"
runs = ["pd_only"]
stop = 0.001
[[axes]]
name = "sigma0"
variables = ["plant.sigma0"]
range = { start = 0.5, stop = 2.0, num = 300 }
relative = true
[[axes]]
name = "noise"
variables = ["plant.position_noise_std"]
range = { start = 0.0, stop = 1e-5, num = 1000 }
"""


def test_a_large_study_is_checked_per_value_and_made_as_it_runs(tmp_path, monkeypatch):
    calls = []
    real_bind = sweeping.bind
    monkeypatch.setattr(sweeping, "bind", lambda *args: calls.append(args) or real_bind(*args))
    path = tmp_path / "large.toml"
    path.write_text(LARGE)
    prepared = prepare(load_study(path))
    assert prepared.count == 300_000 and len(calls) == 1 + 299 + 999  # each value once, not each case
    calls.clear()
    cases = prepared.cases()
    first, second = next(cases), next(cases)
    assert len(calls) == 2 and (first["index"], second["index"]) == (0, 1)
    assert second["labels"] == {"sigma0": 0.5, "noise": 1e-5 / 999}


def test_progress_shows_from_the_first_case(tmp_path):
    text = TINY.replace("values = [0.8, 1.0, 1.2, 1.4, 1.6, 1.8]", "range = {{ start = 0.5, stop = 2.0, num = 40 }}")
    prepared = prepare(load_study(tiny_study(tmp_path, stop=0.001, text=text)))
    stream = io.StringIO()
    sweep(prepared, tmp_path / "out", jobs=1, plots=False, stream=stream)
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("sweep: 1/40 cases"), lines  # not at 2/40, the first 5 %


# -- Dask workers that die -------------------------------------------------------------------------

@pytest.mark.slow
def test_a_cluster_that_loses_every_worker_gets_them_back_and_loses_no_case(tmp_path):
    from distributed import Client, LocalCluster
    prepared = prepare(load_study(tiny_study(tmp_path, stop=1.0)))
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        killed = []

        def kill_all():  # the nannies start new workers
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and len(list((tmp_path / "out" / "cases").glob("*.json"))) < 1:
                time.sleep(0.05)
            for pid in client.run(os.getpid).values():
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
        thread = threading.Thread(target=kill_all)
        thread.start()
        summary = sweep(prepared, tmp_path / "out", dask=cluster.scheduler_address, plots=False)
        thread.join()
    assert len(killed) == 2
    assert summary["statuses"] == {"ok": 12} and summary["complete"], summary["statuses"]


@pytest.mark.slow
def test_a_cluster_with_no_worker_left_fails_in_one_line_and_keeps_the_cases(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(sweeping, "WORKER_WAIT", 3.0)
    dask = Path(sys.executable).with_name("dask")
    scheduler = subprocess.Popen([str(dask), "scheduler", "--port", "0", "--no-dashboard"], stderr=subprocess.PIPE,
                                 text=True)
    worker = None
    try:
        address = None
        for line in scheduler.stderr:
            if "Scheduler at:" in line:
                address = line.split("Scheduler at:", 1)[1].strip()
                break
        worker = subprocess.Popen([str(dask), "worker", address, "--no-nanny", "--nthreads", "1"],
                                  stderr=subprocess.DEVNULL)
        out = tmp_path / "out"

        def kill_worker():
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and len(list((out / "cases").glob("*.json"))) < 1:
                time.sleep(0.05)
            worker.kill()
        thread = threading.Thread(target=kill_worker)
        thread.start()
        status = main(["sweep", str(tiny_study(tmp_path, stop=0.5)), "--out", str(out), "--dask", address,
                       "--no-plots"])
        thread.join()
    finally:
        for process in (worker, scheduler):
            if process is not None:
                process.kill()
                process.wait()
    assert status == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "has no worker (none came within 3 s)" in err, err
    rows = statuses(out)
    assert len(rows) == 12 and "lost" not in rows and "not run" in rows
    study = json.loads((out / "study.json").read_text())
    assert "has no worker" in study["error"] and not study["complete"]


@pytest.mark.slow
@pytest.mark.parametrize("jobs", ["1", "2"])
def test_a_sweep_stopped_by_sigterm_resumes_with_nothing_lost_or_run_twice(tmp_path, jobs):
    path, out = tiny_study(tmp_path, stop=20.0), tmp_path / "out"  # 6 cases of about 1 s or more each
    command = [sys.executable, "-m", "servo_cosim.scenarios.cli.main", "sweep", str(path), "--out", str(out),
               "--jobs", jobs, "--no-plots"]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(3.0)
    process.send_signal(signal.SIGTERM)
    stdout, stderr = process.communicate(timeout=120)
    finished = {p.name for p in (out / "cases").glob("*.json")}
    if process.returncode == 0:  # a quick machine: it ended before the signal came
        pytest.skip("the sweep ended within 3 s")
    assert process.returncode == 143, stderr
    assert hidden(out) == [] and statuses(out).count("not run") == 2 * (6 - len(finished))
    again = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert f"cases: {len(finished)} already in {out / 'cases'}, {6 - len(finished)} run\n" in again.stdout
    rows = statuses(out)
    assert rows == ["ok"] * 12  # every case once, each of its two runs once
    assert finished <= {p.name for p in (out / "cases").glob("*.json")} and len(list((out / "cases").glob("*.json"))) == 6


# -- one command per output folder -------------------------------------------------------------------

def test_a_sweep_into_a_folder_another_command_holds_is_refused_and_changes_nothing(tmp_path, capsys):
    from folder_holder import held_by_another_process

    path, out = tiny_study(tmp_path), tmp_path / "out"
    with held_by_another_process(out) as [pid]:
        assert main(["sweep", str(path), "--out", str(out), "--jobs", "1", "--no-plots"]) == 2
        assert f"{out} is in use: process {pid}" in capsys.readouterr().err
        assert sorted(p.name for p in out.iterdir()) == [LOCK_FILE]  # nothing of the sweep


def test_the_temporary_files_of_a_killed_sweep_are_removed_by_the_next(tmp_path):
    path, out = tiny_study(tmp_path), tmp_path / "out"
    (out / "cases").mkdir(parents=True)
    leftovers = [out / ".cases.csv.abc123.tmp", out / ".study.json.def456.tmp", out / "cases" / ".x.json.g7.tmp"]
    for leftover in leftovers:
        leftover.write_text("half")
    assert main(["sweep", str(path), "--out", str(out), "--jobs", "1", "--no-plots"]) == 0
    assert hidden(out) == [] and set(statuses(out)) == {"ok"}
